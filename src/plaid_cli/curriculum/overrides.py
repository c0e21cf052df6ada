"""Command-line overrides of a curriculum: ``--budget`` and ``--set KEY=VALUE``.

An override changes the parsed curriculum exactly as editing the file would, before it is
compiled, so a step's fingerprint with ``--budget hour`` is the fingerprint it has when the
file says ``budget: hour`` (a long run started one way resumes the other way; issue 11).

Keys (``--set``):

- ``budget``, ``reward``, ``learner``: the file's ``defaults:`` value;
- ``eval.episodes`` / ``episodes``, ``eval.seconds`` / ``seconds``: ``defaults.eval``;
- ``settings.K`` / ``distill_settings.K``: one key of ``defaults.settings`` /
  ``defaults.distill_settings``; a bare ``K`` goes to the default learner's settings if
  they have it, else to the distillation settings (``loss=kl``);
- ``STEP.KEY``: one step's own value (``budget``, ``reward``, ``learner``, ``episodes``,
  ``seconds``, ``init`` as that step's kind allows, or a setting ``K`` / ``settings.K``).
  Steps a strategy expands into are overridden after the expansion, as if the expanded
  steps had been written out with that value.

A step that gives its own value in the file keeps it under a ``defaults`` override (as it
would if the file's defaults were edited); override it by name with ``STEP.KEY``.

``--budget`` is the exception: it wins everywhere, as a command line's budget does in RL
Zoo (``-n``), so ``--budget smoke`` makes a smoke run even of a file whose steps give their
own budgets. It sets ``defaults.budget`` and every training step's budget, as if the file
said ``budget: X`` in its defaults and in each step (a preset gives each step its kind's
count: learn, transfer or distill); only a step's own ``--set STEP.budget=`` wins over it.
A step whose budget is a kind (``budget: transfer``: the default preset's transfer count)
keeps it, since it already follows the default budget, now the command line's.
``--set budget=X`` keeps the defaults' meaning. Without ``--budget`` nothing changes, so
the fingerprints of runs started without it stay as they were.

Every override is validated like the file: a bad key or value is one error naming the flag,
and a setting is checked with the settings it joins (``--set horizon=`` against the
file's ``num_envs``).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError

from ..errors import ConfigError
from .fields import BUDGET_KINDS
from .load import validate_curriculum
from .schema import Curriculum, presets_of
from .source import Site, SourceMap, did_you_mean, explain_validation
from .specs import SPECS, Step, unknown_budget

GLOBAL_KEYS: dict[str, tuple[str, ...]] = {
    "budget": ("defaults", "budget"),
    "reward": ("defaults", "reward"),
    "learner": ("defaults", "learner"),
    "eval.episodes": ("defaults", "eval", "episodes"),
    "eval.seconds": ("defaults", "eval", "seconds"),
    "episodes": ("defaults", "eval", "episodes"),
    "seconds": ("defaults", "eval", "seconds"),
}
STEP_KEYS: dict[str, tuple[str, ...]] = {kind: spec.override_keys for kind, spec in SPECS.items()}
"""The keys ``STEP.KEY`` may set for each kind of step (besides its settings)."""
_SETTING_KINDS = tuple(kind for kind, spec in SPECS.items() if spec.trains)

SettingFields = Mapping[str, Collection[str]]
"""``{"ppo": {...}, "ptd": {...}, "distill": {...}}``: the setting names of each learner."""


EVERY_STEP = "*"
"""Where :func:`apply_overrides` files ``--budget`` among the per-step overrides: it is
every training step's (no step id is ``*``)."""


@dataclass(frozen=True)
class Override:
    """One override: ``text`` is how the user wrote it (for errors), ``step`` is None for
    a curriculum-wide one; ``key`` is ``budget``, ``settings.lr``, ``lr``, ...;
    ``everywhere``: ``--budget``, which is also every training step's budget."""

    text: str
    key: str
    value: Any
    step: str | None = None
    everywhere: bool = False


def parse_value(text: str) -> Any:
    """A value as ``--set`` reads it: JSON where it parses (numbers, true, null, lists),
    else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_overrides(sets: list[str] | None = None, budget: str | None = None) -> list[Override]:
    """``--budget`` and each ``--set KEY=VALUE`` as Overrides (errors name the flag)."""
    out: list[Override] = []
    if budget is not None:
        b = budget.strip().replace("_", "")
        out.append(Override(f"--budget {budget}", "budget", int(b) if b.isdigit() else budget,
                            everywhere=True))
    for item in sets or []:
        text = f"--set {item}"
        if "=" not in item:
            raise ConfigError(f"{text}: expected KEY=VALUE, e.g. --set budget=quick, "
                              "--set lr=1e-4 or --set incline.budget=200000")
        key, raw = (s.strip() for s in item.split("=", 1))
        if not key:
            raise ConfigError(f"{text}: the key before '=' is empty")
        value = parse_value(raw)
        if key in GLOBAL_KEYS or "." not in key or key.startswith(("settings.",
                                                                    "distill_settings.")):
            out.append(Override(text, key, value))
            continue
        if ".settings." in key:
            step, _, k = key.partition(".settings.")
            k = "settings." + k
        else:
            step, _, k = key.rpartition(".")
        if not step or not k or k == "settings.":
            raise ConfigError(f"{text}: expected STEP.KEY=VALUE with a step id and a key")
        out.append(Override(text, k, value, step))
    return out


class _FlagSource(SourceMap):
    """A source map that names the flag instead of a file position."""

    def __init__(self, text: str):
        super().__init__(text)

    def where(self, loc, key: bool = False) -> str:  # noqa: ARG002 - same signature
        return self.file


def _set(data: dict, path: tuple[str, ...], value: Any, text: str) -> None:
    node = data
    for i, part in enumerate(path[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"{text}: field {'.'.join(path[: i + 1])!r} in the file is not "
                              "a mapping, so it cannot take this key")
        node = nxt
    node[path[-1]] = value


def _validate(data: dict, src: SourceMap) -> Curriculum:
    return validate_curriculum(data, src)


def _setting_targets(o: Override, learner: str, fields: SettingFields | None,
                     kinds: tuple[str, ...]) -> list[str]:
    """Which settings (learner names or "distill") a setting override goes to."""
    if o.key.startswith("distill_settings."):
        return ["distill"]
    name = o.key.split(".", 1)[1] if o.key.startswith("settings.") else o.key
    if fields is None:
        return ["distill"] if kinds == ("distill",) else [learner]
    if o.key.startswith("settings."):
        known = [learner] if "learn" in kinds and name in fields.get(learner, ()) else []
    else:
        # the learner's settings first (lr is both a PPO and a distillation setting;
        # distill_settings.lr says the other)
        known = [w for w in (learner if "learn" in kinds else None,
                             "distill" if "distill" in kinds else None)
                 if w is not None and name in fields.get(w, ())][:1]
    if not known:
        cands = {w: sorted(fields.get(w, ())) for w in
                 ([learner] if "learn" in kinds else []) + (["distill"] if "distill" in kinds
                                                            else [])}
        allk = [k for ks in cands.values() for k in ks]
        listing = "; ".join(f"{w} settings: {', '.join(ks)}" for w, ks in cands.items())
        raise ConfigError(f"{o.text}: unknown setting {name!r}{did_you_mean(name, allk)}; "
                          f"{listing}")
    return known


def apply_overrides(
    cur: Curriculum,
    overrides: list[Override],
    setting_fields: SettingFields | None = None,
    validate_settings: Callable[[str, dict], Any] | None = None,
) -> tuple[Curriculum, dict[str, list[Override]]]:
    """The curriculum with the curriculum-wide overrides applied (a new object, validated
    like the file), and the per-step overrides by step id (for ``compile_curriculum``).

    ``setting_fields`` lets a bare setting name find its learner; ``validate_settings``
    checks each setting value (both come from the runner, which may import torch).
    ``--budget`` is also filed under :data:`EVERY_STEP`: every training step's budget.
    """
    if not overrides:
        return cur, {}
    base = copy.deepcopy(cur._raw) if isinstance(cur._raw, dict) else cur.model_dump(
        by_alias=True, exclude_none=True)
    src = cur._source or SourceMap(f"<{cur.name}>")
    data = copy.deepcopy(base)
    per_step: dict[str, list[Override]] = {}
    for o in overrides:
        if o.step is not None:
            per_step.setdefault(o.step, []).append(o)
            continue
        if o.key in GLOBAL_KEYS:
            path = GLOBAL_KEYS[o.key]
            single = copy.deepcopy(base)
            _set(single, path, o.value, o.text)
            _validate(single, _FlagSource(o.text))  # its own error, naming the flag
            _set(data, path, o.value, o.text)
            if o.everywhere:
                per_step.setdefault(EVERY_STEP, []).append(o)
            continue
        defaults = data.get("defaults") or {}
        learner = defaults.get("learner", cur.defaults.learner)
        name = o.key.split(".", 1)[1] if "." in o.key else o.key
        for which in _setting_targets(o, learner, setting_fields, _SETTING_KINDS):
            key = "distill_settings" if which == "distill" else "settings"
            if validate_settings is not None:
                _check_setting(o, which, name, defaults.get(key), validate_settings)
            _set(data, ("defaults", key, name), o.value, o.text)
    return _validate(data, src), per_step


def _check_setting(o: Override, which: str, name: str, joins: Any,
                   validate_settings: Callable[[str, dict], Any]) -> None:
    """``o``'s value checked as setting ``name`` of ``which`` together with the settings
    it joins (``--set horizon=`` against the file's ``num_envs``), so that the flag is
    refused exactly when writing it into the file would be; the error names the flag.
    Settings that are wrong without it are the file's (compiling reports them where the
    file gives them): then the value is checked alone."""
    rest = {k: v for k, v in joins.items() if k != name} if isinstance(joins, dict) else {}
    try:
        validate_settings(which, {**rest, name: o.value})
        return
    except ConfigError as exc:
        joined = exc
    try:
        validate_settings(which, rest)
    except ConfigError:
        try:
            validate_settings(which, {name: o.value})
        except ConfigError as exc:
            raise ConfigError(f"{o.text}: {exc}") from None
        return
    raise ConfigError(f"{o.text}: {joined}") from None


def override_steps(items: list[tuple[Step, Site]], cur: Curriculum,
                   step_overrides: Mapping[str, list[Override]],
                   setting_fields: SettingFields | None,
                   validate_settings: Callable[[str, dict], Any] | None
                   ) -> list[tuple[Step, Site]]:
    """The (explicit or expanded) steps with the per-step overrides of
    :func:`apply_overrides` applied; an unknown step or budget is an error naming the flag.
    ``--budget`` (under :data:`EVERY_STEP`) goes to every training step that has neither
    a ``--set STEP.budget`` of its own nor a kind for budget (which follows ``--budget``
    through the defaults)."""
    ids = [s.id for s, _ in items]
    for sid, ovs in step_overrides.items():
        if sid not in ids and sid != EVERY_STEP:
            raise ConfigError(f"{ovs[0].text}: unknown step {sid!r}{did_you_mean(sid, ids)}; "
                              f"the steps are {', '.join(ids)}")
    presets = presets_of(cur)
    for ovs in step_overrides.values():
        for o in ovs:
            if o.key == "budget" and isinstance(o.value, str) and o.value not in presets \
                    and o.value not in BUDGET_KINDS:
                raise ConfigError(f"{o.text}: {unknown_budget(o.value, presets)}")
    every = step_overrides.get(EVERY_STEP, [])
    out = []
    for step, site in items:
        own = list(step_overrides.get(step.id, []))
        if step.spec.trains and step.spec.budget not in BUDGET_KINDS \
                and not any(o.key == "budget" for o in own):
            own = [*every, *own]
        if own:
            step = override_step(step, own, cur.defaults, setting_fields, validate_settings)
        out.append((step, site))
    return out


def override_step(step: Step, overrides: list[Override], defaults: Any,
                  setting_fields: SettingFields | None,
                  validate_settings: Callable[[str, dict], Any] | None) -> Step:
    """``step`` (a schema Step) with its own overrides applied, validated like the file;
    ``defaults`` are the curriculum's (schema.Defaults, overrides applied)."""
    kind = step.kind
    learner = defaults.learner
    if kind == "learn" and step.spec.learner is not None:
        learner = step.spec.learner
    dump = step.model_dump(by_alias=True, exclude_none=True)
    spec = dump[kind]
    for o in overrides:
        if o.key in STEP_KEYS[kind]:
            spec[o.key] = o.value
            if o.key == "learner":
                learner = o.value
            continue
        if o.key in sum(STEP_KEYS.values(), ()) or kind not in _SETTING_KINDS:
            allowed = list(STEP_KEYS[kind]) + (["settings.KEY"] if kind in _SETTING_KINDS
                                               else [])
            raise ConfigError(f"{o.text}: step {step.id!r} is a{'n' if kind[0] in 'aeiou' else ''} "
                              f"{kind} step; its keys are "
                              f"{', '.join(allowed)}")
        name = o.key.split(".", 1)[1] if o.key.startswith("settings.") else o.key
        which = learner if kind == "learn" else "distill"
        if setting_fields is not None and name not in setting_fields.get(which, ()):
            ks = sorted(setting_fields.get(which, ()))
            raise ConfigError(f"{o.text}: unknown {which} setting {name!r}"
                              f"{did_you_mean(name, ks)}; {which} settings: {', '.join(ks)}")
        if validate_settings is not None:
            # the settings the step trains with, merged as the spec's compile merges them
            if kind == "distill":
                base = defaults.distill_settings
            else:
                base = defaults.settings if learner == defaults.learner else {}
            _check_setting(o, which, name, {**base, **spec.get("settings", {})},
                           validate_settings)
        spec.setdefault("settings", {})[name] = o.value
    try:
        return Step.model_validate(dump)
    except ValidationError as exc:
        text = "; ".join(o.text for o in overrides)
        raise explain_validation(exc, Step, dump, _FlagSource(f"{text}: step {step.id!r}")) \
            from None
