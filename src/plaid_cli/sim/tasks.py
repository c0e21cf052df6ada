"""Tasks: a named terrain with its parameters, and the versioned Gymnasium ids.

A task is what a policy is trained and evaluated on. The six built-in tasks are the
paper's terrains with the paper's parameter ranges (the paper's appendix, Terrain Types);
a curriculum may define more tasks from the same terrain kinds with other parameters.

Env id version history:
- ``v0``: first release (pd-biped, 600 Hz PD, 30 Hz policy, 256-action episodes).
"""

from __future__ import annotations

import difflib
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from ..errors import ConfigError
from . import terrain as _terrain

ENV_VERSION = "v0"


class TaskSpec(BaseModel):
    """A terrain kind and parameter overrides (validated against that kind's ranges)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    terrain: str
    params: dict[str, Any] = Field(default_factory=dict)

    def terrain_params(self):
        """The validated, complete terrain parameter model."""
        return _terrain.make_params(self.terrain, self.params)

    @property
    def env_id(self) -> str:
        return env_id(self.terrain)


def env_id(terrain: str) -> str:
    return f"plaid/Biped2D-{terrain.capitalize()}-{ENV_VERSION}"


BUILTIN_TASKS: dict[str, TaskSpec] = {
    k: TaskSpec(name=k, terrain=k) for k in ("flat", "incline", "steps", "slopes", "gaps", "mixed")
}


def get_task(task: str | TaskSpec, params: dict[str, Any] | None = None) -> TaskSpec:
    """A built-in task by name (optionally with parameter overrides), validated."""
    if isinstance(task, TaskSpec):
        spec = task
    else:
        if task not in BUILTIN_TASKS:
            close = difflib.get_close_matches(task, list(BUILTIN_TASKS), n=1, cutoff=0.7)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown task {task!r}; the built-in tasks are "
                f"{', '.join(BUILTIN_TASKS)}.{hint}"
            )
        spec = BUILTIN_TASKS[task]
        if params:
            spec = TaskSpec(name=spec.name, terrain=spec.terrain, params=dict(params))
    spec.terrain_params()  # raises ConfigError naming the field if a parameter is bad
    return spec
