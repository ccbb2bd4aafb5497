"""docs/settings.md, made from the settings tables:
``python -m rllib_roma.algorithms.settings_doc > docs/settings.md``."""

from rllib_roma.algorithms.maac.maac import MAAC_SETTINGS
from rllib_roma.algorithms.roma.roma_settings import (
    DYNAMIC_AGENTS_SETTINGS,
    TRAINING_SETTINGS,
    markdown,
)

TABLES = [("`RoMAConfig.training(...)`", TRAINING_SETTINGS),
          ("`RoMAConfig.dynamic_agents(...)`", DYNAMIC_AGENTS_SETTINGS),
          ("`MAACConfig.training(...)`: MAAC's own, beside RoMA's", MAAC_SETTINGS)]


def settings_markdown() -> str:
    return markdown(TABLES)


if __name__ == "__main__":
    print(settings_markdown(), end="")
