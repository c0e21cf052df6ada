"""Fingerprints and plans: which compiled steps must run, and why.

A step's fingerprint is the sha256 of canonical JSON of what determines its result: its
kind, its ``params`` with every policy reference replaced by what it points at (a parent
step's fingerprint, or an input file's content sha256), and :data:`FINGERPRINT_VERSION`.
Step ids, descriptions and where a file lives are metadata and do not count, so renaming a
step or moving a file with the same bytes keeps every cache (sqlmesh's data/metadata split).

A store remembers what ran (see :class:`Store`); :func:`plan` compares each step against
its record and gives one reason per step: ``missing`` (never run), ``settings changed``
(its own params differ, parents the same), ``parent changed`` (a parent's fingerprint
differs, or a parent runs again), ``incomplete`` (started, never finished: it resumes),
``blocked`` (an input file is missing) or ``cached`` (skipped); and two that run without
training (:data:`NO_TRAINING`): ``restored`` (a kept version has this fingerprint) and
``recovered`` (its artifact was written but never recorded).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from .compile import CompiledStep

FINGERPRINT_VERSION = 1
"""Bump when the meaning of a fingerprinted param changes, so old results rerun (hashed as
``"format"``; not the policy file format, ``plaid_cli.policy.artifact.FORMAT_VERSION``)."""


class Store(Protocol):
    """Where a runner records steps. ``record(step_id)`` is None for a step never started,
    else a mapping; a finished record has ``finished``, ``fingerprint`` and ``artifact``, a
    started-but-unfinished one ``started`` and no ``finished``. Runners should also store
    ``params_fingerprint`` and ``parent_fingerprints`` (from :class:`PlannedStep`) so the
    plan can tell a settings change from a parent change."""

    def record(self, step_id: str) -> Mapping[str, Any] | None: ...

    # Optional (looked up with getattr): ``verify(step_id)`` -> None if a finished step's
    # artifact is intact, else "artifact missing" / "artifact changed on disk";
    # ``kept(step_id, fingerprint)`` -> an intact kept version's record or None and
    # ``recoverable(step_id, kind, fingerprint)`` -> a written, unrecorded result or None
    # (see NO_TRAINING); and
    # ``find_reuse(fingerprint)`` -> where a finished step with that fingerprint can be
    # reused from (e.g. "multitasker/0/learn-flat"), or None.


class MemoryStore:
    """A Store in a dict (tests, dry runs): ``MemoryStore({"learn-flat": {...}})``."""

    def __init__(self, records: Mapping[str, Mapping[str, Any]] | None = None):
        self.records: dict[str, dict[str, Any]] = {k: dict(v) for k, v in (records or {}).items()}

    def record(self, step_id: str) -> Mapping[str, Any] | None:
        return self.records.get(step_id)


@dataclass(frozen=True)
class Fingerprint:
    """The step's fingerprint and its parts: own params, and each parent's fingerprint."""

    value: str
    params: str
    parents: dict[str, str] = field(default_factory=dict)
    missing_inputs: tuple[str, ...] = ()


@dataclass(frozen=True)
class PlannedStep:
    step: CompiledStep
    fingerprint: str
    status: str  # "run" | "skip" | "blocked"
    # missing, settings changed, parent changed, incomplete, artifact missing, artifact
    # changed on disk, reused, blocked or cached
    reason: str
    detail: str = ""  # for people: what changed, which parent, which file
    params_fingerprint: str = ""
    parent_fingerprints: dict[str, str] = field(default_factory=dict)

    @property
    def runs(self) -> bool:
        return self.status == "run"


# ----------------------------------------------------------------------------------------
# fingerprints
# ----------------------------------------------------------------------------------------
def canonical_json(value: Any) -> str:
    # sorted keys, no spaces: the same data always gives the same bytes; odd YAML values
    # (dates) are hashed by their text rather than failing
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      default=str)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


_FILE_CACHE: dict[tuple[str, int, int], str] = {}


def file_sha256(path: str | Path) -> str | None:
    """sha256 of a file's bytes (None if it does not exist); cached by size and mtime."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return None
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_CACHE:
        h = hashlib.sha256()
        try:
            with p.open("rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
        except OSError:
            return None
        _FILE_CACHE[key] = h.hexdigest()
    return _FILE_CACHE[key]


def _substitute(value: Any, parents: Mapping[str, str], files: Mapping[str, str | None]) -> Any:
    """params with ``{"step": id}`` -> the parent's fingerprint and ``{"path": p}`` -> the
    file's content hash: results depend on what a reference holds, not its name."""
    if isinstance(value, dict):
        if set(value) == {"step"} and isinstance(value["step"], str):
            return {"step_fingerprint": parents.get(value["step"])}
        if set(value) == {"path"} and isinstance(value["path"], str):
            return {"file_sha256": files.get(value["path"]), "missing": files.get(value["path"])
                    is None}
        return {k: _substitute(v, parents, files) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_substitute(v, parents, files) for v in value]
    return value


def fingerprint_parts(
    step: CompiledStep,
    parent_fingerprints: Mapping[str, str],
    format_version: int = FINGERPRINT_VERSION,
    root: str | Path | None = None,
    hash_file: Callable[[Path], str | None] = file_sha256,
) -> Fingerprint:
    """The fingerprint of ``step`` given its parents' fingerprints (by step id).

    Input files are read (relative paths from ``root``, default the working directory);
    a missing file hashes as missing and is listed in ``missing_inputs``.
    """
    base = Path(root) if root is not None else Path(os.getcwd())
    files = {p: hash_file(base / p) for p in step.inputs}
    parents = {p: parent_fingerprints[p] for p in step.parents}
    # own params: parent references by id only, so a parent's change does not show here
    own = _sha(canonical_json({"kind": step.kind, "params": _substitute(
        step.params, {p: f"<{p}>" for p in parents}, files), "format": format_version}))
    full = _sha(canonical_json({"kind": step.kind,
                                "params": _substitute(step.params, parents, files),
                                "format": format_version}))
    missing = tuple(p for p, h in files.items() if h is None)
    return Fingerprint(full, own, parents, missing)


def fingerprint(
    step: CompiledStep,
    parent_fingerprints: Mapping[str, str],
    format_version: int = FINGERPRINT_VERSION,
    root: str | Path | None = None,
) -> str:
    """sha256 hex of (kind, result-determining params, parents' fingerprints, input file
    hashes, format version); not of the id, description or file locations."""
    return fingerprint_parts(step, parent_fingerprints, format_version, root).value


# ----------------------------------------------------------------------------------------
# plan
# ----------------------------------------------------------------------------------------
def plan(
    compiled: Iterable[CompiledStep],
    store: Store,
    root: str | Path | None = None,
    format_version: int = FINGERPRINT_VERSION,
) -> list[PlannedStep]:
    """Each step (in the given topological order) with its fingerprint, status and reason."""
    out: list[PlannedStep] = []
    fps: dict[str, str] = {}
    by_id: dict[str, PlannedStep] = {}
    for step in compiled:
        fp = fingerprint_parts(step, fps, format_version, root)
        fps[step.id] = fp.value
        status, reason, detail = _judge(step, fp, store.record(step.id), by_id,
                                        getattr(store, "verify", None))
        if status == "run" and not _parents_rerun(step, by_id):
            status, reason, detail = _without_training(store, step, fp.value,
                                                       (status, reason, detail))
        find_reuse = getattr(store, "find_reuse", None)
        if status == "run" and reason not in NO_TRAINING and find_reuse is not None:
            origin = find_reuse(fp.value)
            if origin:
                status, reason, detail = "run", "reused", f"reused from {origin}"
        p = PlannedStep(step, fp.value, status, reason, detail, fp.params, dict(fp.parents))
        by_id[step.id] = p
        out.append(p)
    return out


NO_TRAINING = ("restored", "recovered")
"""Reasons of a step that runs without training: the runner puts a kept version back
(``restored``) or records a policy that was written but never recorded (``recovered``);
either way the step's artifact is the one its fingerprint made."""


def _parents_rerun(step: CompiledStep, done: Mapping[str, PlannedStep]) -> bool:
    return any(done[p].status == "run" and done[p].reason not in NO_TRAINING
               for p in step.parents)


def _without_training(store: Store, step: CompiledStep, fp: str,
                      judged: tuple[str, str, str]) -> tuple[str, str, str]:
    """``restored`` or ``recovered`` where the store offers the step's result already
    (optional store methods ``kept(step_id, fingerprint)`` and ``recoverable(step_id,
    kind, fingerprint)``, looked up with getattr); else the judgement as it was."""
    kept = getattr(store, "kept", None)
    rec = kept(step.id, fp) if kept is not None else None
    if rec is not None:
        return ("run", "restored", f"its kept version of {rec.get('finished', '?')} has this "
                "fingerprint; its files move back, nothing is retrained")
    recoverable = getattr(store, "recoverable", None)
    if recoverable is not None and recoverable(step.id, step.kind, fp) is not None:
        return ("run", "recovered", "its policy was written but never recorded (a kill "
                "before the index was saved); recorded from its manifest, not retrained")
    return judged


def _judge(step: CompiledStep, fp: Fingerprint, rec: Mapping[str, Any] | None,
           done: Mapping[str, PlannedStep],
           verify: Callable[[str], str | None] | None = None) -> tuple[str, str, str]:
    if fp.missing_inputs:
        return "blocked", "blocked", "input file not found: " + ", ".join(fp.missing_inputs)
    waiting = [p for p in step.parents if done[p].status == "blocked"]
    if waiting:
        return "blocked", "blocked", f"waits on blocked step {waiting[0]!r}"
    if rec is None:
        return "run", "missing", "never run"
    finished = bool(rec.get("finished"))
    same = rec.get("fingerprint") == fp.value
    if not finished and (same or rec.get("fingerprint") is None):
        return "run", "incomplete", "started but not finished; resumes"
    if finished and same:
        problem = verify(step.id) if verify is not None else None
        if problem:
            return "run", problem, ("its artifact " + ("is gone" if problem == "artifact missing"
                                    else "no longer matches the recorded sha256"))
        rerun = [p for p in step.parents if done[p].status == "run"
                 and done[p].reason not in NO_TRAINING]
        if rerun:
            # the parent's definition is unchanged but it will write a new artifact
            return "run", "parent changed", f"parent {rerun[0]!r} runs ({done[rerun[0]].reason})"
        return "skip", "cached", "fingerprint matches the finished record"
    old_parents = rec.get("parent_fingerprints")
    if isinstance(old_parents, Mapping):
        changed = [p for p in step.parents if old_parents.get(p) != fp.parents.get(p)]
        changed += [p for p in old_parents if p not in fp.parents]
        if changed:
            return "run", "parent changed", f"parent {changed[0]!r} changed"
    if rec.get("params_fingerprint") not in (None, fp.params):
        return "run", "settings changed", "its own parameters changed"
    return "run", "settings changed", "fingerprint differs from the finished record"


# ----------------------------------------------------------------------------------------
# renderers
# ----------------------------------------------------------------------------------------
def _rows(items: Iterable[PlannedStep | CompiledStep]) -> list[tuple[CompiledStep, str]]:
    out = []
    for it in items:
        if isinstance(it, PlannedStep):
            out.append((it.step, it.reason))
        else:
            out.append((it, ""))
    return out


def mermaid(items: Iterable[PlannedStep | CompiledStep]) -> str:
    """A Mermaid flowchart of the plan: one node per step (id, kind, reason), files as
    stadium nodes, edges parent --> child; classes colour what runs and what is cached."""
    rows = _rows(items)
    ids = {s.id: f"s{i}" for i, (s, _) in enumerate(rows)}
    files: dict[str, str] = {}
    lines = ["flowchart TD"]

    def q(text: str) -> str:
        return text.replace('"', "#quot;")

    for s, reason in rows:
        label = f"{s.id}<br/>{s.kind}" + (f": {reason}" if reason else "")
        cls = {"cached": ":::cached", "blocked": ":::blocked"}.get(reason, ":::run" if reason else "")
        lines.append(f'  {ids[s.id]}["{q(label)}"]{cls}')
        for f in s.inputs:
            if f not in files:
                files[f] = f"f{len(files)}"
                lines.append(f'  {files[f]}(["{q(f)}"])')
    for s, _ in rows:
        for f in s.inputs:
            lines.append(f"  {files[f]} --> {ids[s.id]}")
        for p in s.parents:
            if p in ids:
                lines.append(f"  {ids[p]} --> {ids[s.id]}")
    lines += ["  classDef run fill:#fde2c8,stroke:#c0641a",
              "  classDef cached fill:#d9ecd9,stroke:#3d8b3d",
              "  classDef blocked fill:#f4c7c7,stroke:#b03030"]
    return "\n".join(lines) + "\n"


def dot(items: Iterable[PlannedStep | CompiledStep]) -> str:
    """A Graphviz digraph of the plan (same content as :func:`mermaid`)."""
    rows = _rows(items)
    colour = {"cached": "#d9ecd9", "blocked": "#f4c7c7"}

    def q(text: str) -> str:
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'

    lines = ["digraph plan {", "  rankdir=TB;", "  node [shape=box, style=filled];"]
    seen_files: set[str] = set()
    for s, reason in rows:
        label = f"{s.id}\\n{s.kind}" + (f": {reason}" if reason else "")
        fill = colour.get(reason, "#fde2c8" if reason else "#ffffff")
        # ids, kinds and reasons hold no quotes or backslashes (the id pattern), so the
        # label's \\n stays DOT's line break
        lines.append(f'  {q(s.id)} [label="{label}", fillcolor="{fill}"];')
        for f in s.inputs:
            if f not in seen_files:
                seen_files.add(f)
                lines.append(f"  {q('file:' + f)} [label={q(f)}, shape=note, fillcolor=white];")
            lines.append(f"  {q('file:' + f)} -> {q(s.id)};")
        for p in s.parents:
            lines.append(f"  {q(p)} -> {q(s.id)};")
    lines.append("}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------
# selecting part of a plan
# ----------------------------------------------------------------------------------------
def needed_by(planned: list[PlannedStep], only: Iterable[str]) -> set[str]:
    """The ids of the ``only`` steps and of every step they use, directly or not.

    Raises PlaidError naming an id that is not a step of the plan."""
    from ..errors import PlaidError
    from .source import did_you_mean

    by_id = {p.step.id: p for p in planned}
    todo = list(dict.fromkeys(only))
    for sid in todo:
        if sid not in by_id:
            raise PlaidError(f"--only {sid!r} is not a step of this curriculum"
                             f"{did_you_mean(sid, by_id)}; its steps are "
                             f"{', '.join(by_id)}")
    keep: set[str] = set()
    while todo:
        sid = todo.pop()
        if sid not in keep:
            keep.add(sid)
            todo.extend(by_id[sid].step.parents)
    return keep


def select(planned: list[PlannedStep], only: Iterable[str] | None) -> list[PlannedStep]:
    """The plan with the steps ``only`` does not need taken out: each of them that would
    run (or reuse, or is blocked) is skipped instead, reason "not selected"; cached ones
    stay as they are. ``only`` None: the whole plan."""
    if only is None:
        return planned
    keep = needed_by(planned, only)
    return [p if p.step.id in keep or p.status == "skip" else
            replace(p, status="skip", reason="not selected",
                    detail="not among --only's steps or the steps they use")
            for p in planned]
