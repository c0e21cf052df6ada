"""The curriculum language's words: its literal lists, each given once, and the field types
built from them.

The lists name things that live in packages this one must not import (``plaid_cli.sim``
imports mujoco, ``plaid_cli.learn`` torch, and this package imports neither), so they are
repeated here once, and tests/test_schema.py checks them against those packages.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from pydantic_core import PydanticCustomError

from ..limits import NAME_LENGTH_MAX, NAME_PATTERN, SAMPLES_MAX, SEED_MAX, STEP_ID_LENGTH_MAX

TERRAIN_KINDS = ("flat", "incline", "steps", "slopes", "gaps", "mixed")
"""The terrain kinds of ``plaid_cli.sim.terrain`` (``TERRAINS``)."""

BUILTIN_TASK_NAMES = TERRAIN_KINDS
"""Every terrain kind is also a task of that name with the paper's parameters
(``plaid_cli.sim.tasks.BUILTIN_TASKS``)."""

FEATURE_GROUPS = ("character", "terrain")
"""Observation feature groups, in network input order
(``plaid_cli.sim.observations.GROUP_ORDER``)."""

LEARNERS = ("ppo", "ptd")
"""The reinforcement learners of ``plaid_cli.learn``."""

REWARDS = ("paper", "terrainrl")
"""The reward presets of ``plaid_cli.sim.rewards`` (``PRESETS``)."""

INJECT_INITS = ("zero", "small")
"""How ``plaid_cli.policy.inject`` initialises the new input weights."""

STRATEGIES = ("plaid", "multitasker", "parallel", "tl_only", "tl_only_distill")
"""The strategies of :mod:`.strategies`."""

STEP_KINDS = ("learn", "inject", "distill", "evaluate")
"""The kinds of step (the specs of :mod:`.specs`), in the order error messages list them."""

BUDGET_KINDS = ("learn", "transfer", "distill")
"""What a budget preset gives samples for: a learn step from scratch, one ``from`` a
policy, a distill step."""

BUILTIN_BUDGETS: dict[str, dict[str, int]] = {
    # `smoke` runs in seconds (tests); `quick` in minutes to an hour; `paper` is the order of
    # the paper's runs (its original code: flat 1,500 rounds of 10 episodes, transfers 400
    # rounds, distillation 100).
    "smoke": {"learn": 2048, "transfer": 2048, "distill": 2048},
    "quick": {"learn": 1_000_000, "transfer": 400_000, "distill": 300_000},
    # `hour`: the five-skill PLAID curriculum in about an hour on 2 cores (the shipped
    # models/plaid.pt); a hard terrain gets as many transfer samples as an easy one
    "hour": {"learn": 600_000, "transfer": 600_000, "distill": 250_000},
    "paper": {"learn": 20_000_000, "transfer": 5_000_000, "distill": 2_000_000},
}

# Names become path components (run directories, artifact files), so each starts with a
# letter or digit (not '.', '..', a hidden file or an option) and has a bounded length.
_NAME_RE = re.compile(NAME_PATTERN)
_ID_RE = re.compile(rf"[A-Za-z0-9][A-Za-z0-9_.+-]{{0,{STEP_ID_LENGTH_MAX - 1}}}")
_TASK_RE = re.compile(  # no '+': it joins task names in step ids
    rf"[A-Za-z0-9][A-Za-z0-9_.-]{{0,{NAME_LENGTH_MAX - 1}}}")


def is_path_ref(ref: str) -> bool:
    """A reference ending in ``.pt`` is a policy file; anything else is a step id."""
    return ref.endswith(".pt")


def _name(value: str) -> str:
    if not _NAME_RE.fullmatch(value):
        raise PydanticCustomError(
            "plaid_name", "a curriculum's name names its run directory, so it is a plain "
            f"name: a letter or digit, then at most {NAME_LENGTH_MAX - 1} letters, digits, "
            "'.', '_' or '-'; got {v}", {"v": repr(value)[:60]})
    return value


def _step_id(value: str) -> str:
    if not _ID_RE.fullmatch(value):
        raise PydanticCustomError(
            "plaid_id", "a step id is a letter or digit, then letters, digits and _ . + - "
            f"only, at most {STEP_ID_LENGTH_MAX} in all; got {{v}}", {"v": repr(value)[:60]})
    if is_path_ref(value):
        raise PydanticCustomError(
            "plaid_id", "a step id must not end in '.pt' (that reads as a policy file): {v}",
            {"v": repr(value)},
        )
    return value


def _task_name(value: str) -> str:
    if not _TASK_RE.fullmatch(value) or is_path_ref(value):
        raise PydanticCustomError(
            "plaid_task",
            "a task name is a letter or digit, then letters, digits and _ . - only, at most "
            f"{NAME_LENGTH_MAX} in all (and does not end in .pt); got {{v}}",
            {"v": repr(value)[:60]},
        )
    return value


def _budget(value: Any) -> Any:
    if isinstance(value, bool) or not (
        (isinstance(value, int) and 1 <= value <= SAMPLES_MAX)
        or (isinstance(value, str) and value)
    ):
        raise PydanticCustomError(
            "plaid_budget",
            f"expected a sample count (an integer 1 .. {SAMPLES_MAX:,}) or a budget name (a "
            f"preset such as smoke, quick, paper, or a kind: {', '.join(BUDGET_KINDS)}); "
            "got {t} {v}",
            {"t": type(value).__name__, "v": repr(value)[:40]},
        )
    return value


def unique(values: list[Any]) -> list[Any]:
    """``values`` if no entry repeats, else a validation error naming the repeats."""
    dup = sorted({str(v) for v in values if values.count(v) > 1})
    if dup:
        raise PydanticCustomError(
            "plaid_unique", "each entry may appear once; repeated: {d}", {"d": ", ".join(dup)}
        )
    return values


Name = Annotated[str, AfterValidator(_name)]
"""A curriculum's name (:data:`~plaid_cli.limits.NAME_PATTERN`)."""
StepId = Annotated[str, AfterValidator(_step_id)]
TaskName = Annotated[str, AfterValidator(_task_name)]
TaskList = Annotated[list[TaskName], Field(min_length=1), AfterValidator(unique)]
Ref = Annotated[str, Field(min_length=1)]
"""A policy reference: a step id, or a path ending in ``.pt`` (relative to the run root)."""
Budget = Annotated[Any, AfterValidator(_budget)]
Feature = Literal[FEATURE_GROUPS]  # type: ignore[valid-type]
FeatureList = Annotated[list[Feature], Field(min_length=1), AfterValidator(unique)]
Learner = Literal[LEARNERS]  # type: ignore[valid-type]
Reward = Literal[REWARDS]  # type: ignore[valid-type]
TerrainKind = Literal[TERRAIN_KINDS]  # type: ignore[valid-type]
InjectInit = Literal[INJECT_INITS]  # type: ignore[valid-type]
StrategyName = Literal[STRATEGIES]  # type: ignore[valid-type]


Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]
"""A random seed (:data:`~plaid_cli.limits.SEED_MAX`)."""
Samples = Annotated[int, Field(ge=1, le=SAMPLES_MAX)]
"""A sample count of a budget (:data:`~plaid_cli.limits.SAMPLES_MAX`)."""


class Strict(BaseModel):
    """Unknown keys are errors and types are not coerced (YAML already gives typed values,
    so ``"10"`` where a number belongs is a mistake to report); numbers are finite (YAML
    reads ``.inf`` and ``.nan`` as floats)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
