"""The one registry of plaid's learners: name -> (Learner class, its settings class).

``plaid train``/``plaid distill`` build learners from it, and the runner validates a
curriculum's learner settings against it. The learners (torch) are imported only when it
is read, so that importing this module stays light.
"""

from __future__ import annotations

from typing import Any


def learners() -> dict[str, tuple[type, type]]:
    """name -> (Learner class, Settings class)."""
    from .distill import DistillSettings, Distiller
    from .ppo import PPO, PPOSettings
    from .ptd import PTD, PTDSettings

    return {"ppo": (PPO, PPOSettings), "distill": (Distiller, DistillSettings),
            "ptd": (PTD, PTDSettings)}


def validate_settings(which: str, values: dict[str, Any] | None) -> None:
    """Raise a ConfigError unless ``values`` are valid settings of learner ``which``
    (nothing to check for a name that is no learner)."""
    from .base import make_settings

    found = learners().get(which)
    if found is not None:
        make_settings(found[1], values, which)


def setting_names() -> dict[str, set[str]]:
    """Each learner's setting names."""
    return {name: set(settings.model_fields) for name, (_, settings) in learners().items()}
