"""Moved to `rllib_roma.core.entity_tokens` (0.5.0); this alias keeps 0.4's import path
working for users' envs and warns once."""

import warnings

from rllib_roma.core.entity_tokens import (  # noqa: F401
    EntityTokenSpec,
    find_spec_provider,
    read_spec,
    validate_spec,
)

warnings.warn("rllib_roma.entity_tokens moved to rllib_roma.core (0.5.0): import "
              "EntityTokenSpec from rllib_roma.core", DeprecationWarning, stacklevel=2)
