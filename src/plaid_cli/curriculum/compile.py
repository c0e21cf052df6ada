"""Compile a curriculum into explicit steps in dependency order.

Compiling (1) expands a ``strategy`` into steps, (2) resolves every reference (step ids,
``.pt`` files, task names), (3) orders the steps topologically (a cycle is an error that
prints its path), (4) propagates the feature groups each policy reads, checking injections
and distillations against them, and (5) resolves defaults into each step: learner,
settings, reward, budget in samples, seed. What comes out, :class:`CompiledStep`, holds in
``params`` exactly what determines the step's result, which :mod:`.plan` fingerprints.

The strategies are the four curricula of the paper's Figure 2 (Berseth et al. 2018,
section 4, "Progressive Learning") for a task order ``t0, t1, ..., tn``:

- ``plaid``: learn t0 blind from scratch (or take ``start``), inject terrain; then for each
  new task ti: learn ti from the latest integrated policy (transfer), and distill all tasks
  so far into a student initialised from the new expert, the experts being the previous
  integrated policy for t0..t(i-1) and the new policy for ti (FACTS.md, "Distillation").
- ``multitasker``: learn t0 blind, inject terrain, then learn t0..ti jointly for each i, each
  from the previous multi-task policy (section 6: "initialized from the final MultiTasker
  model of the preceding task").
- ``parallel``: learn every task from scratch with terrain features, then one distillation.
- ``tl_only``: learn t0 blind, inject terrain, then a chain of transfers t1, t2, ...;
  ``tl_only_distill`` adds a final distillation of every task's transfer result
  (appendix, "TL-Only baseline").

Every strategy ends with an ``eval`` step: its final policy on every task of the order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import PurePosixPath
from typing import Any

from ..errors import ConfigError
from .graph import DAG
from .load import SourceMap, did_you_mean
from .schema import (
    BUDGET_KINDS,
    BUILTIN_BUDGETS,
    BUILTIN_TASK_NAMES,
    FEATURE_GROUPS,
    Curriculum,
    Step,
)

ValidateParams = Callable[[str, dict], Any]
"""``(terrain_kind, overrides) -> anything``; raises ConfigError for bad parameters
(the CLI passes ``plaid_cli.sim.terrain.make_params``)."""

ValidateSettings = Callable[[str, dict], Any]
"""``(which, settings) -> anything`` with which in ppo, ptd, distill; raises ConfigError
(the runner builds PPOSettings / PTDSettings / DistillSettings from the dict)."""


@dataclass(frozen=True)
class CompiledStep:
    """One step, resolved: everything the runner needs and the fingerprint covers.

    ``params`` determines the result (it is fingerprinted); policy references in it are
    ``{"step": <id>}`` or ``{"path": <.pt path>}``. ``parents`` are the ids of the steps
    it uses, ``inputs`` the external ``.pt`` files it reads. ``features`` are the feature
    groups of the policy it makes (None for evaluate, or when a ``.pt`` input's are not
    known until it is read). ``where`` is ``file:line:col`` of its definition.
    """

    id: str
    kind: str
    params: dict[str, Any]
    parents: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    description: str | None = None
    features: tuple[str, ...] | None = None
    tasks: tuple[str, ...] = ()
    where: str = ""


# ----------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------
@dataclass
class _Site:
    """Where a step came from: its id and the path of its definition in the file."""

    id: str
    loc: tuple  # ("steps", i) for an explicit step, ("order", i) / ("strategy",) expanded
    explicit: bool


class _Errors:
    def __init__(self, cur: Curriculum):
        self.src: SourceMap = cur._source or SourceMap(f"<{cur.name}>")

    def at(self, loc: tuple, label: str, msg: str, key: bool = False) -> ConfigError:
        return ConfigError(f"{self.src.where(loc, key)}: {label}: {msg}")

    def field(self, loc: tuple, msg: str, key: bool = False) -> ConfigError:
        label = "field " + repr(_dotted(loc)) if loc else "the curriculum"
        return self.at(loc, label, msg, key)

    def step(self, site: _Site, fld: str, msg: str) -> ConfigError:
        # An expanded step points at the strategy line that made it but still names the
        # step and field it would have in explicit form.
        loc = site.loc + tuple(_split(fld)) if site.explicit else site.loc
        label = f"step {site.id!r}" + (f" field {fld!r}" if fld else "")
        return self.at(loc, label, msg)


def _split(fld: str) -> list[Any]:
    out: list[Any] = []
    for part in fld.split("."):
        if "[" in part:
            name, _, idx = part.partition("[")
            out.append(name)
            out.append(int(idx.rstrip("]")))
        elif part:
            out.append(part)
    return out


def _dotted(loc: tuple) -> str:
    out = ""
    for p in loc:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


# ----------------------------------------------------------------------------------------
# form checks (run by the loader, after pydantic)
# ----------------------------------------------------------------------------------------
def presets_of(cur: Curriculum) -> dict[str, dict[str, int]]:
    """Built-in budget presets updated by the curriculum's ``budgets:``."""
    out = {k: dict(v) for k, v in BUILTIN_BUDGETS.items()}
    for name, preset in cur.budgets.items():
        given = {k: v for k, v in preset.model_dump().items() if v is not None}
        out[name] = {**out.get(name, {}), **given}
    return out


def check_form(cur: Curriculum) -> None:
    """Checks across keys that pydantic's per-field validation cannot express."""
    err = _Errors(cur)
    if cur.steps is None and cur.strategy is None:
        raise err.field((), "give either `steps:` (a list of steps) or `strategy:` "
                        "(plaid, multitasker, parallel, tl_only, tl_only_distill)")
    if cur.steps is not None and cur.strategy is not None:
        raise err.field(("strategy",), "give either `steps:` or `strategy:`, not both", key=True)
    if cur.strategy is None:
        for k in ("order", "start"):
            if getattr(cur, k) is not None:
                raise err.field((k,), f"`{k}:` belongs to a `strategy:`; explicit steps say "
                                "it in the steps", key=True)
    else:
        if cur.order is None:
            raise err.field(("strategy",), "a strategy needs a task `order:` "
                            "(e.g. [flat, incline, steps, slopes, gaps])", key=True)
        if cur.start is not None and cur.strategy == "parallel":
            raise err.field(("start",), "the parallel strategy learns every task from "
                            "scratch, so it takes no `start:` policy", key=True)
        if cur.start is not None and not cur.start.endswith(".pt"):
            raise err.field(("start",), f"`start:` is a policy file ending in .pt; got "
                            f"{cur.start!r}")
    for name in cur.budgets:
        if name in BUDGET_KINDS:
            raise err.field(("budgets", name), f"{name!r} names a budget kind (learn, "
                            "transfer, distill); call the preset something else", key=True)
    presets = presets_of(cur)
    for name in cur.budgets:
        lacking = [k for k in BUDGET_KINDS if k not in presets[name]]
        if lacking:
            raise err.field(("budgets", name), f"a new budget preset gives learn, transfer "
                            f"and distill; missing {', '.join(lacking)}")
    b = cur.defaults.budget
    if isinstance(b, str) and b not in presets:
        raise err.field(("defaults", "budget"), f"unknown budget preset {b!r}"
                        f"{did_you_mean(b, presets)}; presets: {', '.join(presets)} "
                        "(or a sample count)")


# ----------------------------------------------------------------------------------------
# strategies -> explicit steps
# ----------------------------------------------------------------------------------------
def _plus(names: list[str]) -> str:
    return "+".join(names)


def expand_strategy(cur: Curriculum) -> list[tuple[Step, _Site]]:
    """The explicit steps of ``cur.strategy`` over ``cur.order`` (see the module docstring)."""
    order = list(cur.order or [])
    strategy = cur.strategy
    raw: list[tuple[dict, tuple]] = []  # (step as YAML would spell it, where it came from)

    def add(step: dict, loc: tuple) -> str:
        raw.append((step, loc))
        return step["id"]

    def first_policy() -> str:
        """Blind t0 from scratch (or `start`), then terrain injected: the sighted π_1."""
        src = cur.start
        if src is None:
            src = add({"id": f"learn-{order[0]}", "learn": {"task": order[0]},
                       "description": f"learn {order[0]} blind, from scratch"}, ("order", 0))
        return add({"id": "inject-terrain", "inject": {"from": src, "features": ["terrain"]},
                    "description": "add terrain features to the walker (function unchanged)"},
                   ("strategy",))

    if strategy == "plaid":
        prev = first_policy()
        for i in range(1, len(order)):
            t = order[i]
            new = add({"id": f"learn-{t}", "learn": {"task": t, "from": prev},
                       "description": f"transfer: learn {t} from {prev}"}, ("order", i))
            experts = {old: prev for old in order[:i]}
            experts[t] = new
            prev = add({"id": f"distill-{_plus(order[: i + 1])}",
                        "distill": {"experts": experts, "init": new},
                        "description": f"integrate {t} with {_plus(order[:i])}"}, ("order", i))
        final = prev
    elif strategy == "multitasker":
        prev = first_policy()
        for i in range(1, len(order)):
            prev = add({"id": f"learn-{_plus(order[: i + 1])}",
                        "learn": {"tasks": order[: i + 1], "from": prev},
                        "description": f"learn {', '.join(order[: i + 1])} together"},
                       ("order", i))
        final = prev
    elif strategy == "parallel":
        learned = {}
        for i, t in enumerate(order):
            learned[t] = add({"id": f"learn-{t}",
                              "learn": {"task": t, "features": list(FEATURE_GROUPS)},
                              "description": f"learn {t} from scratch, sighted"}, ("order", i))
        final = learned[order[0]]
        if len(order) > 1:
            # the student starts from the first task's policy: the paper found only flat
            # learnt well from scratch (section 4)
            final = add({"id": f"distill-{_plus(order)}",
                         "distill": {"experts": learned, "init": learned[order[0]]},
                         "description": "combine the independently learned policies"},
                        ("strategy",))
    else:  # tl_only, tl_only_distill
        prev = first_policy()
        experts = {order[0]: prev}
        for i in range(1, len(order)):
            t = order[i]
            prev = add({"id": f"learn-{t}", "learn": {"task": t, "from": prev},
                        "description": f"transfer: learn {t} from {experts[order[i - 1]]}"},
                       ("order", i))
            experts[t] = prev
        final = prev
        if strategy == "tl_only_distill" and len(order) > 1:
            final = add({"id": f"distill-{_plus(order)}",
                         "distill": {"experts": experts, "init": prev},
                         "description": "combine every task's transfer result"},
                        ("strategy",))
    add({"id": "eval", "evaluate": {"policies": [final], "tasks": order},
         "description": "the final policy on every task"}, ("strategy",))
    out = []
    for step, loc in raw:
        out.append((Step.model_validate(step), _Site(step["id"], loc, explicit=False)))
    return out


# ----------------------------------------------------------------------------------------
# compile
# ----------------------------------------------------------------------------------------
def is_path_ref(ref: str) -> bool:
    """A reference ending in ``.pt`` is a policy file; anything else is a step id."""
    return ref.endswith(".pt")


@dataclass
class _Resolved:
    step: Step
    site: _Site
    refs: list[tuple[str, str]] = field(default_factory=list)  # (field, step id)


def compile_curriculum(
    cur: Curriculum,
    seed: int | None = None,
    validate_params: ValidateParams | None = None,
    validate_settings: ValidateSettings | None = None,
    step_overrides: Mapping[str, list] | None = None,
    setting_fields: Mapping[str, Any] | None = None,
) -> list[CompiledStep]:
    """The curriculum's steps, resolved, in topological order (parents first).

    ``seed`` defaults to the first of ``defaults.seeds``; run one compile per seed.
    ``validate_params`` checks each used task's terrain parameters and
    ``validate_settings`` each step's learner/distill settings (both raise ConfigError;
    without them those checks are left to the runner). ``step_overrides`` (from
    :func:`.overrides.apply_overrides`) change single steps, after a strategy's expansion,
    as if the file said so. Raises ConfigError naming the file, line, step and field (or
    the command-line flag).
    """
    err = _Errors(cur)
    check_form(cur)
    seed = cur.defaults.seeds[0] if seed is None else seed
    presets = presets_of(cur)
    tasks = {n: {"terrain": n, "params": {}} for n in BUILTIN_TASK_NAMES}
    for name, t in cur.tasks.items():
        tasks[name] = {"terrain": t.terrain, "params": dict(t.params)}

    if cur.strategy is not None:
        for i, t in enumerate(cur.order or []):
            if t not in tasks:
                raise err.field(("order", i), f"unknown task {t!r}{did_you_mean(t, tasks)}; "
                                f"known tasks: {', '.join(tasks)}")
        items = expand_strategy(cur)
    else:
        items = [(s, _Site(s.id, ("steps", i), True)) for i, s in enumerate(cur.steps or [])]
    if step_overrides:
        items = _override_steps(items, cur, step_overrides, setting_fields, validate_settings)

    # ids are unique
    by_id: dict[str, _Resolved] = {}
    for step, site in items:
        if step.id in by_id:
            first = err.src.position(by_id[step.id].site.loc)[0]
            raise err.step(site, "id", f"duplicate step id {step.id!r} (first used at line "
                           f"{first}); give each step its own id")
        by_id[step.id] = _Resolved(step, site)

    # references -> graph
    dag: DAG[str] = DAG()
    for r in by_id.values():
        dag.add_node(r.step.id)
    for r in by_id.values():
        for fld, ref in _policy_refs(r.step):
            if is_path_ref(ref):
                continue
            if ref not in by_id:
                raise err.step(r.site, fld, f"unknown step {ref!r}{did_you_mean(ref, by_id)}; "
                               "a policy is a step id or a path ending in .pt")
            if by_id[ref].step.kind == "evaluate":
                raise err.step(r.site, fld, f"step {ref!r} is an evaluate step and makes no "
                               "policy; name a learn, inject or distill step")
            r.refs.append((fld, ref))
            dag.add_edge(ref, r.step.id)
        for fld, name in _task_refs(r.step):
            if name not in tasks:
                raise err.step(r.site, fld, f"unknown task {name!r}"
                               f"{did_you_mean(name, tasks)}; known tasks: "
                               f"{', '.join(tasks)} (define more under `tasks:`)")

    cycle = dag.find_cycle()
    if cycle is not None:
        uses = list(reversed(cycle))  # a -> b: a uses b
        r = by_id[uses[0]]
        fld = next(f for f, ref in r.refs if ref == uses[1])
        raise err.step(r.site, fld, "steps use each other in a cycle: " + " -> ".join(uses)
                       + " (each uses the next); a step can only use steps that come first")

    # terrain params of every used task, once each
    if validate_params is not None:
        checked: set[str] = set()
        for r in by_id.values():
            for fld, name in _task_refs(r.step):
                if name in checked:
                    continue
                checked.add(name)
                try:
                    validate_params(tasks[name]["terrain"], dict(tasks[name]["params"]))
                except ConfigError as exc:
                    if name in cur.tasks:
                        raise err.at(("tasks", name, "params"), f"task {name!r} field 'params'",
                                     str(exc)) from None
                    raise err.step(r.site, fld, str(exc)) from None

    compiled: dict[str, CompiledStep] = {}
    trained: list[str] = []  # tasks in order of first appearance, for evaluate's default
    for sid in dag.topological_order():
        r = by_id[sid]
        c = _compile_step(r, cur, seed, presets, tasks, compiled, trained, err,
                          validate_settings)
        for t in c.tasks:
            if c.kind != "evaluate" and t not in trained:
                trained.append(t)
        compiled[sid] = c
    return list(compiled.values())


def _override_steps(items, cur: Curriculum, step_overrides, setting_fields,
                    validate_settings) -> list:
    from .overrides import override_step

    ids = [s.id for s, _ in items]
    for sid, ovs in step_overrides.items():
        if sid not in ids:
            raise ConfigError(f"{ovs[0].text}: unknown step {sid!r}{did_you_mean(sid, ids)}; "
                              f"the steps are {', '.join(ids)}")
    presets = presets_of(cur)
    for ovs in step_overrides.values():
        for o in ovs:
            if o.key == "budget" and isinstance(o.value, str) and o.value not in presets \
                    and o.value not in BUDGET_KINDS:
                raise ConfigError(
                    f"{o.text}: unknown budget {o.value!r}"
                    f"{did_you_mean(o.value, [*presets, *BUDGET_KINDS])}; a budget is a "
                    f"sample count, a preset ({', '.join(presets)}) or a kind (learn, "
                    "transfer, distill)")
    out = []
    for step, site in items:
        if step.id in step_overrides:
            step = override_step(step, step_overrides[step.id], cur.defaults.learner,
                                 setting_fields, validate_settings)
        out.append((step, site))
    return out


def _policy_refs(step: Step) -> list[tuple[str, str]]:
    """``(field, reference)`` for every policy a step uses."""
    s = step.spec
    k = step.kind
    if k == "learn":
        return [("learn.from", s.from_)] if s.from_ is not None else []
    if k == "inject":
        return [("inject.from", s.from_)]
    if k == "distill":
        out = [(f"distill.experts.{t}", ref) for t, ref in s.experts.items()]
        if s.init is not None:
            out.append(("distill.init", s.init))
        return out
    return [(f"evaluate.policies[{i}]", p) for i, p in enumerate(s.policies)]


def _task_refs(step: Step) -> list[tuple[str, str]]:
    s = step.spec
    k = step.kind
    if k == "learn":
        if s.task is not None:
            return [("learn.task", s.task)]
        return [(f"learn.tasks[{i}]", t) for i, t in enumerate(s.tasks)]
    if k == "distill":
        return [(f"distill.experts.{t}", t) for t in s.experts]
    if k == "evaluate" and s.tasks is not None:
        return [(f"evaluate.tasks[{i}]", t) for i, t in enumerate(s.tasks)]
    return []


def _ref(ref: str) -> dict[str, str]:
    return {"path": str(PurePosixPath(ref))} if is_path_ref(ref) else {"step": ref}


def _features(ref: str, compiled: dict[str, CompiledStep]) -> tuple[str, ...] | None:
    return None if is_path_ref(ref) else compiled[ref].features


def _ordered(groups) -> tuple[str, ...]:
    return tuple(g for g in FEATURE_GROUPS if g in set(groups))


def _compile_step(r: _Resolved, cur: Curriculum, seed: int, presets, tasks, compiled,
                  trained, err: _Errors, validate_settings) -> CompiledStep:
    step, site = r.step, r.site
    s = step.spec
    d = cur.defaults
    refs = _policy_refs(step)
    parents = tuple(dict.fromkeys(ref for _, ref in refs if not is_path_ref(ref)))
    inputs = tuple(dict.fromkeys(ref for _, ref in refs if is_path_ref(ref)))

    def task_def(name: str) -> dict:
        return {"name": name, **tasks[name]}

    def budget(kind: str) -> int:
        b = s.budget if s.budget is not None else d.budget
        loc_fld = f"{step.kind}.budget" if s.budget is not None else None
        if isinstance(b, int):
            return b
        if b in BUDGET_KINDS:
            # a kind picks that kind's count from the default preset
            return d.budget if isinstance(d.budget, int) else presets[d.budget][b]
        if b in presets:
            return presets[b][kind]
        msg = (f"unknown budget {b!r}{did_you_mean(b, [*presets, *BUDGET_KINDS])}; a budget "
               f"is a sample count, a preset ({', '.join(presets)}) or a kind "
               "(learn, transfer, distill)")
        if loc_fld is None:
            raise err.field(("defaults", "budget"), msg)
        raise err.step(site, loc_fld, msg)

    def settings(which: str, base: dict, own: dict | None) -> dict:
        merged = {**base, **(own or {})}
        if validate_settings is not None:
            try:
                validate_settings(which, dict(merged))
            except ConfigError as exc:
                if own:
                    raise err.step(site, f"{step.kind}.settings", str(exc)) from None
                key = "distill_settings" if which == "distill" else "settings"
                raise err.field(("defaults", key), f"(used by step {step.id!r}) {exc}") from None
        return merged

    common = dict(id=step.id, kind=step.kind, parents=parents, inputs=inputs,
                  description=step.description, where=err.src.where(site.loc))

    if step.kind == "learn":
        learner = s.learner or d.learner
        # defaults.settings are for defaults.learner: PPO keys would not fit PTD
        base = d.settings if learner == d.learner else {}
        if s.from_ is None:
            feats = _ordered(s.features or ["character"])
            if "character" not in feats:
                raise err.step(site, "learn.features", "every policy reads the 'character' "
                               f"feature group; got {list(s.features or [])}")
        else:
            inherited = _features(s.from_, compiled)
            feats = inherited
            if s.features is not None:
                given = _ordered(s.features)
                if inherited is not None and given != inherited:
                    raise err.step(site, "learn.features", f"a learn step from {s.from_!r} "
                                   f"keeps its features {list(inherited)}; got "
                                   f"{list(given)} (add features with an inject step)")
                feats = given
        names = s.task_names
        params = {
            "tasks": [task_def(t) for t in names],
            "from": None if s.from_ is None else _ref(s.from_),
            "learner": learner,
            "settings": settings(learner, base, s.settings),
            "reward": s.reward or d.reward,
            "samples": budget("learn" if s.from_ is None else "transfer"),
            "features": list(feats) if feats is not None else None,
            "seed": seed,
        }
        return CompiledStep(params=params, features=feats, tasks=tuple(names), **common)

    if step.kind == "inject":
        have = _features(s.from_, compiled)
        added = _ordered(s.features)
        if have is not None:
            present = [f for f in added if f in have]
            if present:
                raise err.step(site, "inject.features", f"{s.from_!r} already reads "
                               f"{present} (it reads {list(have)}); nothing to inject")
            feats = _ordered([*have, *added])
        else:
            if "character" in added:
                raise err.step(site, "inject.features", "every policy already reads "
                               "'character'; nothing to inject")
            feats = _ordered(["character", *added])
        src_tasks = () if is_path_ref(s.from_) else compiled[s.from_].tasks
        params = {"from": _ref(s.from_), "features": list(added), "init": s.init, "seed": seed}
        return CompiledStep(params=params, features=feats, tasks=src_tasks, **common)

    if step.kind == "distill":
        init = s.init if s.init is not None else list(s.experts.values())[-1]
        student = _features(init, compiled)
        if student is not None:
            for t, ref in s.experts.items():
                need = _features(ref, compiled)
                lacking = [] if need is None else [f for f in need if f not in student]
                if lacking:
                    fld = "distill.init" if s.init is not None else f"distill.experts.{t}"
                    raise err.step(site, fld, f"the student (initialised from {init!r}) reads "
                                   f"{list(student)} but the expert {ref!r} for task {t!r} "
                                   f"reads {list(need)}; the student cannot see {lacking} "
                                   "(initialise it from a policy with those features, or "
                                   "inject them first)")
        params = {
            "experts": {t: {"task": task_def(t), "policy": _ref(ref)}
                        for t, ref in s.experts.items()},
            "init": _ref(init),
            "settings": settings("distill", d.distill_settings, s.settings),
            "reward": s.reward or d.reward,
            "samples": budget("distill"),
            "seed": seed,
        }
        if is_path_ref(init) and init not in inputs:
            common["inputs"] = inputs + (init,)
        return CompiledStep(params=params, features=student, tasks=tuple(s.experts), **common)

    # evaluate
    names = list(s.tasks) if s.tasks is not None else list(trained)
    if not names:
        raise err.step(site, "evaluate.tasks", "no task to evaluate on: give `tasks:` "
                       "(no learn or distill step names one)")
    params = {
        "policies": [_ref(p) for p in s.policies],
        "tasks": [task_def(t) for t in names],
        "episodes": s.episodes if s.episodes is not None else d.eval.episodes,
        "seconds": float(s.seconds if s.seconds is not None else d.eval.seconds),
        "reward": s.reward or d.reward,
        "seed": seed,
    }
    return CompiledStep(params=params, features=None, tasks=tuple(names), **common)


def step_graph(steps: list[CompiledStep]) -> DAG[str]:
    """The DAG of compiled steps (edge parent -> child)."""
    dag: DAG[str] = DAG()
    for s in steps:
        dag.add_node(s.id)
        for p in s.parents:
            dag.add_edge(p, s.id)
    return dag

