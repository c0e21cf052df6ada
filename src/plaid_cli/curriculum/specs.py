"""The four kinds of step, each a spec that knows its own references and how it compiles.

A step of a curriculum is a mapping with an ``id``, an optional ``description`` and exactly
one kind key, whose value is that kind's spec:

- ``learn`` (:class:`LearnSpec`): reinforcement learning on ``task`` (or jointly on
  ``tasks``), from scratch or ``from`` a step or a ``.pt`` file (transfer learning);
- ``inject`` (:class:`InjectSpec`): add feature groups to a policy without changing its
  function;
- ``distill`` (:class:`DistillSpec`): multi-task DAgger of ``experts`` (task -> policy)
  into a student initialised from ``init``;
- ``evaluate`` (:class:`EvaluateSpec`): every policy of ``policies`` on every task of
  ``tasks``.

Every spec answers the same questions, so no other code has to switch on the kind:
``policy_refs()`` and ``task_refs()`` (``(field, name)`` pairs, the field as error
messages name it), ``compile(scope)`` (the step's fingerprinted params, the feature groups
of the policy it makes and its tasks), and, as class attributes, ``kind``,
``makes_policy``, ``trains`` and ``start_param``. ``SPECS[kind]`` is the spec class of a
kind, for code that only has a kind (a run record, a runner job).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Annotated, Any, ClassVar, Literal, NamedTuple

from pydantic import AfterValidator, Field, model_validator
from pydantic_core import PydanticCustomError

from ..errors import ConfigError
from ..limits import (EVAL_EPISODES_MAX, EVAL_SECONDS_MAX, EVAL_SECONDS_MIN, HIDDEN_WIDTH_MAX,
                      STD_MAX)
from .fields import (
    BUDGET_KINDS,
    FEATURE_GROUPS,
    STEP_KINDS,
    Budget,
    FeatureList,
    InjectInit,
    Learner,
    Ref,
    Reward,
    StepId,
    Strict,
    TaskList,
    TaskName,
    is_path_ref,
    unique,
)
from .source import Locator, Site, did_you_mean

ValidateSettings = Callable[[str, dict], Any]
"""``(which, settings) -> anything`` with which in ppo, ptd, distill; raises ConfigError
(the runner builds PPOSettings / PTDSettings / DistillSettings from the dict)."""

Refs = list[tuple[str, str]]
"""``(field, name)`` pairs: ``("learn.from", "flat")``."""


class Compiled(NamedTuple):
    """What compiling a spec gives: the params that determine its result (fingerprinted),
    the feature groups of the policy it makes (None for evaluate, or when a ``.pt``
    input's are not known until it is read) and the tasks it is about."""

    params: dict[str, Any]
    features: tuple[str, ...] | None
    tasks: tuple[str, ...]


def unknown_budget(name: Any, presets: Mapping[str, Any]) -> str:
    """The message for a budget that is neither a count, a preset nor a kind."""
    return (f"unknown budget {name!r}{did_you_mean(name, [*presets, *BUDGET_KINDS])}; a "
            f"budget is a sample count, a preset ({', '.join(presets)}) or a kind "
            f"({', '.join(BUDGET_KINDS)})")


def ref_param(ref: str) -> dict[str, str]:
    """A reference as params hold it: ``{"path": p}`` for a file, ``{"step": id}``."""
    return {"path": str(PurePosixPath(ref))} if is_path_ref(ref) else {"step": ref}


def ordered_features(groups) -> tuple[str, ...]:
    """``groups`` in network input order."""
    return tuple(g for g in FEATURE_GROUPS if g in set(groups))


@dataclass
class Scope:
    """What compiling one step sees: the curriculum's defaults, budget presets and task
    table, the steps compiled before it (by id: ``.features``, ``.tasks``), the tasks
    trained so far (evaluate's default), the seed, and where to report a problem."""

    step: "Step"
    site: Site
    err: Locator
    defaults: Any  # schema.Defaults
    presets: Mapping[str, Mapping[str, int]]
    tasks: Mapping[str, dict]
    compiled: Mapping[str, Any]
    trained: Sequence[str]
    seed: int
    validate_settings: ValidateSettings | None = None

    def fail(self, fld: str, msg: str) -> ConfigError:
        """An error at this step's field ``fld`` (as ``learn.features``)."""
        return self.err.step(self.site, fld, msg)

    def task_def(self, name: str) -> dict:
        return {"name": name, **self.tasks[name]}

    def features_of(self, ref: str) -> tuple[str, ...] | None:
        return None if is_path_ref(ref) else self.compiled[ref].features

    def budget(self, own: Any, kind: str) -> int:
        """Samples for the step's own budget (or the default one) as a ``kind`` step."""
        d = self.defaults
        b = own if own is not None else d.budget
        if isinstance(b, int):
            return b
        if b in BUDGET_KINDS:
            # a kind picks that kind's count from the default preset
            return d.budget if isinstance(d.budget, int) else self.presets[d.budget][b]
        if b in self.presets:
            return self.presets[b][kind]
        if own is None:
            raise self.err.field(("defaults", "budget"), unknown_budget(b, self.presets))
        raise self.fail(f"{self.step.kind}.budget", unknown_budget(b, self.presets))

    def settings(self, which: str, base: dict, own: dict | None,
                 base_key: str | None = None) -> dict:
        """``base`` updated by the step's ``own`` settings, checked as ``which``'s; a bad
        value that is not the step's own is reported at ``defaults.<base_key>``
        (``settings`` or ``distill_settings`` by default)."""
        merged = {**base, **(own or {})}
        if self.validate_settings is not None:
            try:
                self.validate_settings(which, dict(merged))
            except ConfigError as exc:
                if own:
                    raise self.fail(f"{self.step.kind}.settings", str(exc)) from None
                key = base_key or ("distill_settings" if which == "distill" else "settings")
                raise self.err.field(("defaults", key),
                                     f"(used by step {self.step.id!r}) {exc}") from None
        return merged


class StepSpec(Strict):
    """What every kind of step says about itself (see the module docstring)."""

    kind: ClassVar[str]
    #: the step writes a policy that other steps may use (all but evaluate)
    makes_policy: ClassVar[bool] = True
    #: the step trains, so it has a sample budget, checkpoints and metrics files
    trains: ClassVar[bool] = False
    #: the params key of the policy the step starts from (None: it starts from none)
    start_param: ClassVar[str | None] = None
    #: the spec's own keys that ``--set STEP.KEY=VALUE`` may set (besides settings)
    override_keys: ClassVar[tuple[str, ...]] = ()

    def policy_refs(self) -> Refs:
        """``(field, reference)`` for every policy the step uses."""
        raise NotImplementedError

    def task_refs(self) -> Refs:
        """``(field, task name)`` for every task the step names."""
        return []

    def compile(self, scope: Scope) -> Compiled:
        """The step resolved against its scope; raises located ConfigErrors."""
        raise NotImplementedError


class NetworkOptions(Strict):
    """The design of a fresh network (a learn step from scratch): the NetworkSpec fields
    a curriculum may choose; each absent one keeps the network's default."""

    action_prior: Literal["none", "reference"] | None = Field(
        None, description="reference (default): the network outputs a correction to the "
        "reference pose; none: it outputs the action itself (the paper's form)")
    init_std: float | None = Field(None, gt=0, le=STD_MAX,
                                   description="initial exploration std, normalised units")
    hidden: Annotated[list[Annotated[int, Field(ge=1, le=HIDDEN_WIDTH_MAX)]],
                      Field(min_length=2, max_length=2)] | None = Field(
        None, description="the two hidden layer sizes (default [512, 256])")

    def given(self) -> dict[str, Any]:
        """The fields the file gives (absent ones contribute nothing to a fingerprint)."""
        return self.model_dump(exclude_none=True)


class LearnSpec(StepSpec):
    kind: ClassVar[str] = "learn"
    trains: ClassVar[bool] = True
    start_param: ClassVar[str | None] = "from"
    override_keys: ClassVar[tuple[str, ...]] = ("budget", "reward", "learner")

    task: TaskName | None = None
    tasks: TaskList | None = None
    from_: Ref | None = Field(None, alias="from")
    learner: Learner | None = None
    settings: dict[str, Any] | None = None
    budget: Budget | None = None
    reward: Reward | None = None
    features: FeatureList | None = None
    network: NetworkOptions | None = Field(
        None, description="a fresh network's design (from scratch only: a transfer "
        "inherits its network)")
    reset_std: float | None = Field(
        None, gt=0, le=STD_MAX, description="a transfer's exploration std, reset to this value "
        "(normalised units) before training (from a policy only)")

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

    def policy_refs(self) -> Refs:
        return [("learn.from", self.from_)] if self.from_ is not None else []

    def task_refs(self) -> Refs:
        if self.task is not None:
            return [("learn.task", self.task)]
        return [(f"learn.tasks[{i}]", t) for i, t in enumerate(self.tasks)]

    def _features(self, scope: Scope) -> tuple[str, ...] | None:
        if self.from_ is None:
            feats = ordered_features(self.features or ["character"])
            if "character" not in feats:
                raise scope.fail("learn.features", "every policy reads the 'character' "
                                 f"feature group; got {list(self.features or [])}")
            return feats
        inherited = scope.features_of(self.from_)
        if self.features is None:
            return inherited
        given = ordered_features(self.features)
        if inherited is not None and given != inherited:
            raise scope.fail("learn.features", f"a learn step from {self.from_!r} keeps its "
                             f"features {list(inherited)}; got {list(given)} (add features "
                             "with an inject step)")
        return given

    def compile(self, scope: Scope) -> Compiled:
        d = scope.defaults
        learner = self.learner or d.learner
        # defaults.settings are for defaults.learner: PPO keys would not fit PTD
        base = d.settings if learner == d.learner else {}
        base_key = None
        if self.from_ is not None and learner == d.learner and d.transfer_settings:
            # a transfer: defaults.transfer_settings over defaults.settings (only when
            # given, so curricula without it keep their steps' settings and fingerprints)
            base, base_key = {**base, **d.transfer_settings}, "transfer_settings"
        feats = self._features(scope)
        names = self.task_names
        if self.network is not None and self.from_ is not None:
            raise scope.fail("learn.network", f"a learn step from {self.from_!r} inherits "
                             "its network; `network:` belongs to a learn step from scratch "
                             "(no `from`)")
        if self.reset_std is not None and self.from_ is None:
            raise scope.fail("learn.reset_std", "`reset_std:` resets a transferred "
                             "policy's std; a learn step from scratch sets its std with "
                             "`network: {init_std: ...}`")
        params = {
            "tasks": [scope.task_def(t) for t in names],
            "from": None if self.from_ is None else ref_param(self.from_),
            "learner": learner,
            "settings": scope.settings(learner, base, self.settings, base_key),
            "reward": self.reward or d.reward,
            "samples": scope.budget(self.budget, "learn" if self.from_ is None else "transfer"),
            "features": list(feats) if feats is not None else None,
            "seed": scope.seed,
        }
        # only when given, so steps without them keep their fingerprints
        network = {} if self.from_ is not None or d.network is None else d.network.given()
        if self.network is not None:
            network.update(self.network.given())
        if network:
            params["network"] = network
        reset_std = self.reset_std
        if reset_std is None and self.from_ is not None:
            reset_std = d.reset_std  # defaults.reset_std: every transfer's
        if reset_std is not None:
            params["reset_std"] = float(reset_std)
        return Compiled(params, feats, tuple(names))


class InjectSpec(StepSpec):
    kind: ClassVar[str] = "inject"
    start_param: ClassVar[str | None] = "from"
    override_keys: ClassVar[tuple[str, ...]] = ("init",)

    from_: Ref = Field(alias="from")
    features: FeatureList
    init: InjectInit = Field(
        "zero", description="zero: exact (paper); small: 0.01 x random (original code)"
    )

    def policy_refs(self) -> Refs:
        return [("inject.from", self.from_)]

    def compile(self, scope: Scope) -> Compiled:
        have = scope.features_of(self.from_)
        added = ordered_features(self.features)
        if have is not None:
            present = [f for f in added if f in have]
            if present:
                raise scope.fail("inject.features", f"{self.from_!r} already reads "
                                 f"{present} (it reads {list(have)}); nothing to inject")
            feats = ordered_features([*have, *added])
        else:
            if "character" in added:
                raise scope.fail("inject.features", "every policy already reads "
                                 "'character'; nothing to inject")
            feats = ordered_features(["character", *added])
        src_tasks = () if is_path_ref(self.from_) else scope.compiled[self.from_].tasks
        params = {"from": ref_param(self.from_), "features": list(added), "init": self.init,
                  "seed": scope.seed}
        return Compiled(params, feats, src_tasks)


class DistillSpec(StepSpec):
    kind: ClassVar[str] = "distill"
    trains: ClassVar[bool] = True
    start_param: ClassVar[str | None] = "init"
    override_keys: ClassVar[tuple[str, ...]] = ("budget", "reward")

    experts: Annotated[dict[TaskName, Ref], Field(min_length=1)]
    init: Ref | None = Field(None, description="student's initial policy (default: last expert)")
    budget: Budget | None = None
    settings: dict[str, Any] | None = None
    reward: Reward | None = None

    def policy_refs(self) -> Refs:
        out = [(f"distill.experts.{t}", ref) for t, ref in self.experts.items()]
        if self.init is not None:
            out.append(("distill.init", self.init))
        return out

    def task_refs(self) -> Refs:
        return [(f"distill.experts.{t}", t) for t in self.experts]

    def _check_student(self, scope: Scope, init: str) -> tuple[str, ...] | None:
        """The student's features, once each expert's are known to be among them."""
        student = scope.features_of(init)
        if student is None:
            return None
        for t, ref in self.experts.items():
            need = scope.features_of(ref)
            lacking = [] if need is None else [f for f in need if f not in student]
            if lacking:
                fld = "distill.init" if self.init is not None else f"distill.experts.{t}"
                raise scope.fail(fld, f"the student (initialised from {init!r}) reads "
                                 f"{list(student)} but the expert {ref!r} for task {t!r} "
                                 f"reads {list(need)}; the student cannot see {lacking} "
                                 "(initialise it from a policy with those features, or "
                                 "inject them first)")
        return student

    def compile(self, scope: Scope) -> Compiled:
        d = scope.defaults
        init = self.init if self.init is not None else list(self.experts.values())[-1]
        student = self._check_student(scope, init)
        params = {
            "experts": {t: {"task": scope.task_def(t), "policy": ref_param(ref)}
                        for t, ref in self.experts.items()},
            "init": ref_param(init),
            "settings": scope.settings("distill", d.distill_settings, self.settings),
            "reward": self.reward or d.reward,
            "samples": scope.budget(self.budget, "distill"),
            "seed": scope.seed,
        }
        return Compiled(params, student, tuple(self.experts))


class EvaluateSpec(StepSpec):
    kind: ClassVar[str] = "evaluate"
    makes_policy: ClassVar[bool] = False
    override_keys: ClassVar[tuple[str, ...]] = ("episodes", "seconds", "reward")

    policies: Annotated[list[Ref], Field(min_length=1), AfterValidator(unique)]
    tasks: TaskList | None = None
    episodes: int | None = Field(None, ge=1, le=EVAL_EPISODES_MAX)
    seconds: float | None = Field(None, ge=EVAL_SECONDS_MIN, le=EVAL_SECONDS_MAX)
    reward: Reward | None = None

    def policy_refs(self) -> Refs:
        return [(f"evaluate.policies[{i}]", p) for i, p in enumerate(self.policies)]

    def task_refs(self) -> Refs:
        if self.tasks is None:
            return []
        return [(f"evaluate.tasks[{i}]", t) for i, t in enumerate(self.tasks)]

    def compile(self, scope: Scope) -> Compiled:
        d = scope.defaults
        names = list(self.tasks) if self.tasks is not None else list(scope.trained)
        if not names:
            raise scope.fail("evaluate.tasks", "no task to evaluate on: give `tasks:` "
                             "(no learn or distill step names one)")
        params = {
            "policies": [ref_param(p) for p in self.policies],
            "tasks": [scope.task_def(t) for t in names],
            "episodes": self.episodes if self.episodes is not None else d.eval.episodes,
            "seconds": float(self.seconds if self.seconds is not None else d.eval.seconds),
            "reward": self.reward or d.reward,
            "seed": scope.seed,
        }
        return Compiled(params, None, tuple(names))


SPECS: dict[str, type[StepSpec]] = {
    spec.kind: spec for spec in (LearnSpec, InjectSpec, DistillSpec, EvaluateSpec)
}
"""The spec class of each kind, in :data:`~.fields.STEP_KINDS` order."""


def trains(kind: str) -> bool:
    """Whether a step of ``kind`` trains (learn, distill): the one place that says so
    (an unknown kind, e.g. from a damaged record, does not)."""
    spec = SPECS.get(kind)
    return spec is not None and spec.trains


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
                f"a step has exactly one kind key, one of {', '.join(STEP_KINDS)}; "
                "{found}",
                {"found": found},
            )
        return self

    @property
    def kind(self) -> str:
        return next(k for k in STEP_KINDS if getattr(self, k) is not None)

    @property
    def spec(self) -> StepSpec:
        return getattr(self, self.kind)
