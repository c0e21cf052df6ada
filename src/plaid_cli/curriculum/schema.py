"""The curriculum language: pydantic models of a curriculum YAML file.

Every model forbids unknown keys and is strict about types (YAML already gives typed
values, so ``"10"`` where a number belongs is a mistake to report, not to coerce).
Learner settings are kept as plain mappings here: their models live in ``plaid_cli.learn``,
which imports torch, and this package must not (DESIGN.md, one-way imports). The runner
(or a ``validate_settings`` hook given to :func:`~.compile.compile_curriculum`) validates
them against PPOSettings / PTDSettings / DistillSettings.

A step is a mapping with an ``id``, an optional ``description`` and exactly one kind key:

- ``learn``: reinforcement learning on ``task`` (or jointly on ``tasks``), from scratch or
  ``from`` a step or a ``.pt`` file (transfer learning);
- ``inject``: add feature groups (``terrain``) to a policy without changing its function;
- ``distill``: multi-task DAgger of ``experts`` (task -> policy) into a student
  initialised from ``init``;
- ``evaluate``: every policy of ``policies`` on every task of ``tasks``.

Or, instead of ``steps``, a ``strategy`` with a task ``order`` (see :mod:`.compile`).
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    model_validator,
)
from pydantic_core import PydanticCustomError

LANGUAGE_VERSION = 1
"""Version of the curriculum language (``version: 1``)."""

TERRAIN_KINDS = ("flat", "incline", "steps", "slopes", "gaps", "mixed")
"""The terrain kinds of ``plaid_cli.sim.terrain`` (listed here to avoid importing mujoco)."""

BUILTIN_TASK_NAMES = TERRAIN_KINDS
"""Every terrain kind is also a task of that name with the paper's parameters."""

FEATURE_GROUPS = ("character", "terrain")
"""Observation feature groups (``plaid_cli.sim.observations.GROUP_ORDER``)."""

STRATEGIES = ("plaid", "multitasker", "parallel", "tl_only", "tl_only_distill")
BUDGET_KINDS = ("learn", "transfer", "distill")

BUILTIN_BUDGETS: dict[str, dict[str, int]] = {
    # `smoke` runs in seconds (tests); `quick` in minutes to an hour; `paper` is the order of
    # the paper's runs (FACTS.md: flat 1,500 rounds, transfers 400, distillation 100).
    "smoke": {"learn": 2048, "transfer": 2048, "distill": 2048},
    "quick": {"learn": 1_000_000, "transfer": 400_000, "distill": 300_000},
    # `hour`: the five-skill PLAID curriculum in about an hour on 2 cores (the shipped
    # models/plaid.pt); a hard terrain gets as many transfer samples as an easy one
    "hour": {"learn": 600_000, "transfer": 600_000, "distill": 250_000},
    "paper": {"learn": 20_000_000, "transfer": 5_000_000, "distill": 2_000_000},
}

_ID_RE = re.compile(r"^[A-Za-z0-9_.+-]+$")
_TASK_RE = re.compile(r"^[A-Za-z0-9_.-]+$")  # no '+': it joins task names in step ids


def _step_id(value: str) -> str:
    if not _ID_RE.match(value):
        raise PydanticCustomError(
            "plaid_id", "a step id uses letters, digits and _ . + - only; got {v}", {"v": repr(value)}
        )
    if value.endswith(".pt"):
        raise PydanticCustomError(
            "plaid_id", "a step id must not end in '.pt' (that reads as a policy file): {v}",
            {"v": repr(value)},
        )
    return value


def _task_name(value: str) -> str:
    if not _TASK_RE.match(value) or value.endswith(".pt"):
        raise PydanticCustomError(
            "plaid_task",
            "a task name uses letters, digits and _ . - only (and does not end in .pt); "
            "got {v}",
            {"v": repr(value)},
        )
    return value


def _budget(value: Any) -> Any:
    if isinstance(value, bool) or not (
        (isinstance(value, int) and value >= 1) or (isinstance(value, str) and value)
    ):
        raise PydanticCustomError(
            "plaid_budget",
            "expected a sample count (a positive integer) or a budget name (a preset such "
            "as smoke, quick, paper, or a kind: learn, transfer, distill); got {t} {v}",
            {"t": type(value).__name__, "v": repr(value)[:40]},
        )
    return value


def _unique(values: list[Any]) -> list[Any]:
    dup = sorted({str(v) for v in values if values.count(v) > 1})
    if dup:
        raise PydanticCustomError(
            "plaid_unique", "each entry may appear once; repeated: {d}", {"d": ", ".join(dup)}
        )
    return values


StepId = Annotated[str, AfterValidator(_step_id)]
TaskName = Annotated[str, AfterValidator(_task_name)]
Ref = Annotated[str, Field(min_length=1)]
"""A policy reference: a step id, or a path ending in ``.pt`` (relative to the run root)."""
Budget = Annotated[Any, AfterValidator(_budget)]
Feature = Literal["character", "terrain"]
Learner = Literal["ppo", "ptd"]
Reward = Literal["paper", "terrainrl"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class EvalSettings(Strict):
    """How evaluation episodes run (FACTS.md: evaluation episodes up to 100 s)."""

    episodes: int = Field(10, ge=1, le=1024, description="episodes per policy and task")
    seconds: float = Field(20.0, gt=0, le=100, description="simulated seconds per episode")


class Defaults(Strict):
    """Settings every step uses unless it gives its own."""

    learner: Learner = "ppo"
    settings: dict[str, Any] = Field(
        default_factory=dict,
        description="learner settings for `learner` (a step with another learner starts empty)",
    )
    distill_settings: dict[str, Any] = Field(
        default_factory=dict, description="DistillSettings for every distill step"
    )
    reward: Reward = "paper"
    budget: Budget = "quick"
    seeds: Annotated[list[int], Field(min_length=1), AfterValidator(_unique)] = [0]
    eval: EvalSettings = Field(default_factory=EvalSettings)
    tensorboard: Annotated[str, Field(min_length=1)] | None = Field(
        None,
        description="write TensorBoard events of every learn and distill step under this "
        "folder (relative to the working directory), one run per step: "
        "DIR/<curriculum>/<seed>/<step>; `plaid run --tensorboard DIR` overrides it. Not "
        "part of any fingerprint",
    )


class BudgetPreset(Strict):
    """Samples per step kind; a preset named like a built-in one overrides only what it
    gives, a new preset gives all three."""

    learn: int | None = Field(None, ge=1, description="a learn step from scratch")
    transfer: int | None = Field(None, ge=1, description="a learn step `from` a policy")
    distill: int | None = Field(None, ge=1, description="a distill step")


class TaskDef(Strict):
    """A task: a terrain kind and parameter overrides (checked by the terrain module)."""

    terrain: Literal["flat", "incline", "steps", "slopes", "gaps", "mixed"]
    params: dict[str, Any] = Field(default_factory=dict)
    description: str | None = None


class LearnSpec(Strict):
    task: TaskName | None = None
    tasks: Annotated[list[TaskName], Field(min_length=1), AfterValidator(_unique)] | None = None
    from_: Ref | None = Field(None, alias="from")
    learner: Learner | None = None
    settings: dict[str, Any] | None = None
    budget: Budget | None = None
    reward: Reward | None = None
    features: Annotated[list[Feature], Field(min_length=1), AfterValidator(_unique)] | None = None

    @model_validator(mode="after")
    def _one_task_key(self) -> "LearnSpec":
        if (self.task is None) == (self.tasks is None):
            raise PydanticCustomError(
                "plaid_task_key",
                "a learn step needs exactly one of `task: <name>` or `tasks: [<names>]`",
            )
        return self

    @property
    def task_names(self) -> list[str]:
        return [self.task] if self.task is not None else list(self.tasks or [])


class InjectSpec(Strict):
    from_: Ref = Field(alias="from")
    features: Annotated[list[Feature], Field(min_length=1), AfterValidator(_unique)]
    init: Literal["zero", "small"] = Field(
        "zero", description="zero: exact (paper); small: 0.01 x random (original code)"
    )


class DistillSpec(Strict):
    experts: Annotated[dict[TaskName, Ref], Field(min_length=1)]
    init: Ref | None = Field(None, description="student's initial policy (default: last expert)")
    budget: Budget | None = None
    settings: dict[str, Any] | None = None
    reward: Reward | None = None


class EvaluateSpec(Strict):
    policies: Annotated[list[Ref], Field(min_length=1), AfterValidator(_unique)]
    tasks: Annotated[list[TaskName], Field(min_length=1), AfterValidator(_unique)] | None = None
    episodes: int | None = Field(None, ge=1, le=1024)
    seconds: float | None = Field(None, gt=0, le=100)
    reward: Reward | None = None


STEP_KINDS = ("learn", "inject", "distill", "evaluate")


class Step(Strict):
    """One step of an explicit curriculum: an id and exactly one kind."""

    id: StepId
    description: str | None = None
    learn: LearnSpec | None = None
    inject: InjectSpec | None = None
    distill: DistillSpec | None = None
    evaluate: EvaluateSpec | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> "Step":
        kinds = [k for k in STEP_KINDS if getattr(self, k) is not None]
        if len(kinds) != 1:
            found = f"found {' and '.join(kinds)}" if kinds else "found none"
            raise PydanticCustomError(
                "plaid_step_kind",
                "a step has exactly one kind key, one of learn, inject, distill, evaluate; "
                "{found}",
                {"found": found},
            )
        return self

    @property
    def kind(self) -> str:
        return next(k for k in STEP_KINDS if getattr(self, k) is not None)

    @property
    def spec(self) -> LearnSpec | InjectSpec | DistillSpec | EvaluateSpec:
        return getattr(self, self.kind)


class Curriculum(Strict):
    """A whole curriculum file (explicit ``steps`` or a ``strategy`` with an ``order``)."""

    version: Literal[1]
    name: str = Field(min_length=1)
    description: str | None = None
    defaults: Defaults = Field(default_factory=Defaults)
    budgets: dict[str, BudgetPreset] = Field(default_factory=dict)
    tasks: dict[TaskName, TaskDef] = Field(default_factory=dict)
    steps: Annotated[list[Step], Field(min_length=1)] | None = None
    strategy: Literal["plaid", "multitasker", "parallel", "tl_only", "tl_only_distill"] | None = (
        None
    )
    order: Annotated[list[TaskName], Field(min_length=1), AfterValidator(_unique)] | None = None
    start: Ref | None = Field(None, description="a .pt policy for the first task (strategies)")

    # Where each key is in the file and the raw document (set by the loader; used by the
    # compiler to report problems at their line).
    _source: Any = PrivateAttr(default=None)
    _raw: Any = PrivateAttr(default=None)
