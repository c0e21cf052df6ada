"""The curriculum language: pydantic models of a curriculum YAML file.

Every model forbids unknown keys and is strict about types (YAML already gives typed
values, so ``"10"`` where a number belongs is a mistake to report, not to coerce).
Learner settings are kept as plain mappings here: their models live in ``plaid_cli.learn``,
which imports torch, and this package must not (it imports neither torch nor the packages
that do; the runner imports it). The runner (or a ``validate_settings`` hook given to
:func:`~.compile.compile_curriculum`) validates them against PPOSettings / PTDSettings /
DistillSettings.

A curriculum gives either explicit ``steps`` (each an id and one kind: ``learn``,
``inject``, ``distill`` or ``evaluate``; see :mod:`.specs`) or a ``strategy`` with a task
``order`` (see :mod:`.strategies`). The checks across keys (steps or strategy, what a
strategy takes, budget presets) are part of the model: :meth:`Curriculum._check_form`
raises a :class:`~.source.FormError` that the loader locates in the file.

The literal lists (terrain kinds, feature groups, strategies...) are in :mod:`.fields`,
each given once; the names below are re-exported from there.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, PrivateAttr, model_validator

from ..limits import EVAL_EPISODES_MAX, EVAL_SECONDS_MAX, EVAL_SECONDS_MIN, STD_MAX
from .fields import (
    BUDGET_KINDS,
    BUILTIN_BUDGETS,
    BUILTIN_TASK_NAMES,
    FEATURE_GROUPS,
    STEP_KINDS,
    STRATEGIES,
    TERRAIN_KINDS,
    Budget,
    Learner,
    Name,
    Ref,
    Reward,
    Samples,
    Seed,
    StrategyName,
    Strict,
    TaskList,
    TaskName,
    TerrainKind,
    unique,
)
from .source import FormError, did_you_mean
from .specs import DistillSpec, EvaluateSpec, InjectSpec, LearnSpec, NetworkOptions, Step

# re-exported: the lists and the step models were defined here before :mod:`.fields` and
# :mod:`.specs` took them
__all__ = ["BUDGET_KINDS", "BUILTIN_BUDGETS", "BUILTIN_TASK_NAMES", "FEATURE_GROUPS",
           "STEP_KINDS", "STRATEGIES", "TERRAIN_KINDS", "DistillSpec", "EvaluateSpec",
           "InjectSpec", "LearnSpec", "Step"]


class EvalSettings(Strict):
    """How evaluation episodes run (the paper's evaluation: at most 100 s of simulated time
    per episode, appendix, "Hyper Parameters and Training")."""

    episodes: int = Field(10, ge=1, le=EVAL_EPISODES_MAX,
                          description="episodes per policy and task")
    seconds: float = Field(20.0, ge=EVAL_SECONDS_MIN, le=EVAL_SECONDS_MAX,
                           description="simulated seconds per episode")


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
    transfer_settings: dict[str, Any] = Field(
        default_factory=dict,
        description="learner settings for every transfer (a learn step `from` a policy, "
        "with the default learner), over `settings`; learn steps from scratch keep "
        "`settings` alone (e.g. longer training episodes only where a skill is refined)",
    )
    reward: Reward = "paper"
    network: NetworkOptions | None = Field(
        None, description="a fresh network's design for every learn step from scratch "
        "(e.g. `{action_prior: none}`, the paper's form); a step's own `network:` fields "
        "win; transfers inherit their source's network")
    reset_std: float | None = Field(
        None, gt=0, le=STD_MAX, description="every transfer (a learn step `from` a policy) resets "
        "the exploration std to this value before training, unless the step gives its own "
        "`reset_std`; learn steps from scratch are not affected")
    budget: Budget = "quick"
    seeds: Annotated[list[Seed], Field(min_length=1), AfterValidator(unique)] = [0]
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

    learn: Samples | None = Field(None, description="a learn step from scratch")
    transfer: Samples | None = Field(None, description="a learn step `from` a policy")
    distill: Samples | None = Field(None, description="a distill step")


class TaskDef(Strict):
    """A task: a terrain kind and parameter overrides (checked by the terrain module)."""

    terrain: TerrainKind
    params: dict[str, Any] = Field(default_factory=dict)
    description: str | None = None


class Curriculum(Strict):
    """A whole curriculum file (explicit ``steps`` or a ``strategy`` with an ``order``)."""

    version: Literal[1]
    name: Name = Field(description="names the run directory <runs>/<name>/: a plain name")
    # `extends: base.yaml` is resolved by the loader (the base file merged under this one)
    # before validation, so it never reaches the model
    description: str | None = None
    defaults: Defaults = Field(default_factory=Defaults)
    budgets: dict[str, BudgetPreset] = Field(default_factory=dict)
    tasks: dict[TaskName, TaskDef] = Field(default_factory=dict)
    steps: Annotated[list[Step], Field(min_length=1)] | None = None
    strategy: StrategyName | None = None
    order: TaskList | None = None
    start: Ref | None = Field(None, description="a .pt policy for the first task (strategies)")
    overrides: dict[Annotated[str, Field(min_length=1)], dict[str, Any]] = Field(
        default_factory=dict,
        description="STEP: {KEY: VALUE} for the steps a `strategy:` expands into, as "
        "`--set STEP.KEY=VALUE` would set them (budget, reward, learner, a setting...); "
        "the command line's --set and --budget win over them")

    # Where each key is in the file and the raw document (set by the loader; used by the
    # compiler to report problems at their line).
    _source: Any = PrivateAttr(default=None)
    _raw: Any = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _check_form(self) -> "Curriculum":
        """Checks across keys that pydantic's per-field validation cannot express; each
        raises a FormError at the key it is about."""
        self._check_steps_or_strategy()
        for name in self.budgets:
            if name in BUDGET_KINDS:
                raise FormError(("budgets", name), f"{name!r} names a budget kind "
                                f"({', '.join(BUDGET_KINDS)}); call the preset something "
                                "else", key=True)
        presets = presets_of(self)
        for name in self.budgets:
            lacking = [k for k in BUDGET_KINDS if k not in presets[name]]
            if lacking:
                raise FormError(("budgets", name), "a new budget preset gives learn, "
                                f"transfer and distill; missing {', '.join(lacking)}")
        b = self.defaults.budget
        if isinstance(b, str) and b not in presets:
            raise FormError(("defaults", "budget"), f"unknown budget preset {b!r}"
                            f"{did_you_mean(b, presets)}; presets: {', '.join(presets)} "
                            "(or a sample count)")
        return self

    def _check_steps_or_strategy(self) -> None:
        if self.steps is None and self.strategy is None:
            raise FormError((), "give either `steps:` (a list of steps) or `strategy:` "
                            f"({', '.join(STRATEGIES)})")
        if self.steps is not None and self.strategy is not None:
            raise FormError(("strategy",), "give either `steps:` or `strategy:`, not both",
                            key=True)
        if self.strategy is None:
            if self.overrides:
                raise FormError(("overrides",), "`overrides:` changes the steps a "
                                "`strategy:` expands into; explicit steps say it in the "
                                "steps", key=True)
            for k in ("order", "start"):
                if getattr(self, k) is not None:
                    raise FormError((k,), f"`{k}:` belongs to a `strategy:`; explicit steps "
                                    "say it in the steps", key=True)
            return
        if self.order is None:
            raise FormError(("strategy",), "a strategy needs a task `order:` "
                            "(e.g. [flat, incline, steps, slopes, gaps])", key=True)
        if self.start is not None and self.strategy == "parallel":
            raise FormError(("start",), "the parallel strategy learns every task from "
                            "scratch, so it takes no `start:` policy", key=True)
        if self.start is not None and not self.start.endswith(".pt"):
            raise FormError(("start",), "`start:` is a policy file ending in .pt; got "
                            f"{self.start!r}")

    def task_table(self) -> dict[str, dict[str, Any]]:
        """Every task by name, ``{"terrain": kind, "params": {...}}``: the built-in ones,
        then the file's ``tasks:`` (which may redefine a built-in name)."""
        tasks = {n: {"terrain": n, "params": {}} for n in BUILTIN_TASK_NAMES}
        for name, t in self.tasks.items():
            tasks[name] = {"terrain": t.terrain, "params": dict(t.params)}
        return tasks


def presets_of(cur: Curriculum) -> dict[str, dict[str, int]]:
    """Built-in budget presets updated by the curriculum's ``budgets:``."""
    out = {k: dict(v) for k, v in BUILTIN_BUDGETS.items()}
    for name, preset in cur.budgets.items():
        given = {k: v for k, v in preset.model_dump().items() if v is not None}
        out[name] = {**out.get(name, {}), **given}
    return out
