"""mpe2's particle physics with the O(E²) contact loop done in numpy.

`mpe2._mpe_utils.core.World.apply_environment_force` calls `get_collision_force` in a
Python double loop over all entity pairs; at 8g8r that loop is most of a step. This
subclass computes the same soft-contact forces (same formula, same constants) for all
pairs at once; everything else — action forces, damping, integration, max speed — is
mpe2's own code. `tests/test_physics.py` checks the forces match mpe2's to 1e-12.
"""

from __future__ import annotations

import numpy as np
from mpe2._mpe_utils.core import World


class VectorizedContactWorld(World):
    def apply_environment_force(self, p_force):
        entities = self.entities
        collide = np.array([e.collide for e in entities], dtype=bool)
        if collide.sum() < 2:
            return p_force
        idx = np.flatnonzero(collide)
        pos = np.stack([entities[i].state.p_pos for i in idx])
        size = np.array([entities[i].size for i in idx])
        delta = pos[:, None, :] - pos[None, :, :]                    # a - b
        dist = np.sqrt(np.sum(np.square(delta), axis=-1))
        np.fill_diagonal(dist, 1.0)                                  # no self-contact
        k = self.contact_margin
        penetration = np.logaddexp(0, -(dist - (size[:, None] + size[None, :])) / k) * k
        force = self.contact_force * delta / dist[..., None] * penetration[..., None]
        force[np.arange(len(idx)), np.arange(len(idx))] = 0.0
        total = force.sum(axis=1)                                    # on a, from every b
        for row, i in enumerate(idx):
            if entities[i].movable:
                p_force[i] = total[row] + (0.0 if p_force[i] is None else p_force[i])
        return p_force
