"""mpe2's own renderer, pointed at our world.

`mpe2._mpe_utils.simple_env.SimpleEnv.draw` only reads a handful of attributes (world,
screen, sizes, font, camera range); this small canvas provides them, so frames look exactly
like mpe2's without copying its drawing code or building an AEC env around our world.
"""

from __future__ import annotations

import os

import numpy as np
import pygame
import pygame.freetype as pygame_freetype
from mpe2._mpe_utils import simple_env
from mpe2._mpe_utils.simple_env import SimpleEnv


class MPECanvas:
    draw = SimpleEnv.draw
    enable_render = SimpleEnv.enable_render

    def __init__(self, world, continuous_actions: bool):
        pygame_freetype.init()
        self.world = world
        self.continuous_actions = continuous_actions
        self.width = self.height = 700
        self.screen = pygame.Surface([self.width, self.height])
        self.game_font = pygame_freetype.Font(
            os.path.join(os.path.dirname(simple_env.__file__), "secrcode.ttf"), 24
        )
        self.renderOn = False
        self.dynamic_rescaling = False   # fixed body sizes; positions still auto-fit
        self.original_cam_range = 1.0

    def render(self, mode: str, fps: int):
        self.enable_render(mode)
        self.draw()
        if mode == "rgb_array":
            return np.transpose(np.array(pygame.surfarray.pixels3d(self.screen)), (1, 0, 2))
        pygame.event.pump()
        pygame.display.flip()
        self.clock.tick(fps)
        return None

    def close(self):
        if self.screen is not None:
            pygame.quit()
            self.screen = None
