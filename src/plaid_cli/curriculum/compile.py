"""Compile a curriculum into explicit steps in dependency order.

Compiling (1) expands a ``strategy`` into steps (:mod:`.strategies`), (2) resolves every
reference (step ids, ``.pt`` files, task names), (3) orders the steps topologically (a
cycle is an error that prints its path), (4) propagates the feature groups each policy
reads, checking injections and distillations against them, and (5) resolves defaults into
each step: learner, settings, reward, budget in samples, seed. Steps (4) and (5) are each
step spec's own :meth:`~.specs.StepSpec.compile`. What comes out, :class:`CompiledStep`,
holds in ``params`` exactly what determines the step's result, which :mod:`.plan`
fingerprints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .fields import is_path_ref
from .graph import DAG
from .overrides import Override, override_steps
from .schema import Curriculum, presets_of
from .source import Locator, Site, did_you_mean
from .specs import Scope, Step, ValidateSettings
from .strategies import expand_strategy

__all__ = ["CompiledStep", "ValidateParams", "ValidateSettings", "compile_curriculum",
           "expand_strategy", "is_path_ref"]

ValidateParams = Callable[[str, dict], Any]
"""``(terrain_kind, overrides) -> anything``; raises ConfigError for bad parameters
(the CLI passes ``plaid_cli.sim.terrain.make_params``)."""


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


@dataclass
class _Resolved:
    step: Step
    site: Site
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
    err = Locator.of(cur)
    tasks = cur.task_table()
    items = _explicit_steps(cur, tasks, err)
    if cur.overrides:  # the file's own, before the command line's (which win)
        items = override_steps(items, cur, _file_overrides(cur, err), setting_fields,
                               validate_settings)
    if step_overrides:
        items = override_steps(items, cur, step_overrides, setting_fields, validate_settings)
    by_id = _index(items, err)
    dag = _graph(by_id, tasks, err)
    if validate_params is not None:
        _check_params(by_id, cur, tasks, err, validate_params)

    compiled: dict[str, CompiledStep] = {}
    trained: list[str] = []  # tasks in order of first appearance, for evaluate's default
    presets = presets_of(cur)
    seed = cur.defaults.seeds[0] if seed is None else seed
    for sid in dag.topological_order():
        r = by_id[sid]
        spec = r.step.spec
        made = spec.compile(Scope(r.step, r.site, err, cur.defaults, presets, tasks, compiled,
                                  trained, seed, validate_settings))
        refs = spec.policy_refs()
        compiled[sid] = CompiledStep(
            id=sid, kind=spec.kind, params=made.params,
            parents=tuple(dict.fromkeys(ref for _, ref in refs if not is_path_ref(ref))),
            inputs=tuple(dict.fromkeys(ref for _, ref in refs if is_path_ref(ref))),
            description=r.step.description, features=made.features, tasks=made.tasks,
            where=err.src.where(r.site.loc))
        if spec.makes_policy:
            for t in made.tasks:
                if t not in trained:
                    trained.append(t)
    return list(compiled.values())


def _file_overrides(cur: Curriculum, err: Locator) -> dict[str, list[Override]]:
    """The file's ``overrides:`` as per-step Overrides, each named by its file position."""
    out: dict[str, list[Override]] = {}
    for sid, keys in cur.overrides.items():
        for k, v in keys.items():
            where = err.src.where(("overrides", sid, k), key=True)
            out.setdefault(sid, []).append(Override(f"{where}: overrides.{sid}.{k}", k, v, sid))
    return out


def _explicit_steps(cur: Curriculum, tasks: Mapping[str, dict],
                    err: Locator) -> list[tuple[Step, Site]]:
    """The file's steps, or its strategy's expansion, each with where it came from."""
    if cur.strategy is None:
        return [(s, Site(s.id, ("steps", i), True)) for i, s in enumerate(cur.steps or [])]
    for i, t in enumerate(cur.order or []):
        if t not in tasks:
            raise err.field(("order", i), f"unknown task {t!r}{did_you_mean(t, tasks)}; "
                            f"known tasks: {', '.join(tasks)}")
    return expand_strategy(cur)


def _index(items: list[tuple[Step, Site]], err: Locator) -> dict[str, _Resolved]:
    """The steps by id; a repeated id is an error."""
    by_id: dict[str, _Resolved] = {}
    for step, site in items:
        if step.id in by_id:
            first = err.src.position(by_id[step.id].site.loc)[0]
            raise err.step(site, "id", f"duplicate step id {step.id!r} (first used at line "
                           f"{first}); give each step its own id")
        by_id[step.id] = _Resolved(step, site)
    return by_id


def _graph(by_id: dict[str, _Resolved], tasks: Mapping[str, dict], err: Locator) -> DAG[str]:
    """Every step's references checked (policies, then tasks), as a DAG without cycles."""
    dag: DAG[str] = DAG()
    for r in by_id.values():
        dag.add_node(r.step.id)
    for r in by_id.values():
        for fld, ref in r.step.spec.policy_refs():
            if is_path_ref(ref):
                continue
            if ref not in by_id:
                raise err.step(r.site, fld, f"unknown step {ref!r}{did_you_mean(ref, by_id)}; "
                               "a policy is a step id or a path ending in .pt")
            if not by_id[ref].step.spec.makes_policy:
                raise err.step(r.site, fld, f"step {ref!r} is an {by_id[ref].step.kind} step "
                               "and makes no policy; name a learn, inject or distill step")
            r.refs.append((fld, ref))
            dag.add_edge(ref, r.step.id)
        for fld, name in r.step.spec.task_refs():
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
    return dag


def _check_params(by_id: dict[str, _Resolved], cur: Curriculum, tasks: Mapping[str, dict],
                  err: Locator, validate_params: ValidateParams) -> None:
    """The terrain params of every used task, once each."""
    checked: set[str] = set()
    for r in by_id.values():
        for fld, name in r.step.spec.task_refs():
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
