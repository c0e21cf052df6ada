"""``plaid status``: where a run stands, step by step, read from its store and lock."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import PlaidError
from .store import RunStore


def _last_row(artifact: Path) -> dict[str, Any] | None:
    """The last metrics row a (running or interrupted) trainer wrote beside ``artifact``."""
    stem = artifact.name[: -len(".pt")] if artifact.name.endswith(".pt") else artifact.name
    f = artifact.with_name(stem + ".metrics.jsonl")
    try:
        with open(f, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(size - 65536, 0))
            lines = fh.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            return row
    return None


def _evaluation(rec: dict) -> str:
    ev = rec.get("evaluation") or {}
    if not isinstance(ev, dict):
        return ""
    parts = []
    for k, v in ev.items():
        r = v.get("avg_reward") if isinstance(v, dict) else v
        if isinstance(r, (int, float)):
            parts.append(f"{k} {r:.3f}")
    return ", ".join(parts)


def run_status(run_dir: Path, planned: list | None = None) -> dict[str, Any]:
    """One run directory's steps: state (done, running, interrupted, pending, changed),
    samples, wall time, evaluation; its kept versions (finished results of other
    fingerprints, see :class:`.store.RunStore`); and who holds its lock."""
    store = RunStore(run_dir)
    holder = store.holder()
    order: list[str] = []
    reasons: dict[str, str] = {}
    for p in planned or []:
        order.append(p.step.id)
        reasons[p.step.id] = p.reason
    order += [s for s in store.records if s not in order]
    rows = []
    for sid in order:
        rec = store.record(sid)
        reason = reasons.get(sid)
        row: dict[str, Any] = {"step": sid, "kind": (rec or {}).get("kind", ""),
                               "samples": None, "wall_time_s": None, "evaluation": ""}
        if rec is None:
            row["state"] = "pending"
            row["kind"] = next((p.step.kind for p in planned or [] if p.step.id == sid), "")
        elif rec.get("finished"):
            problem = store.verify(sid)
            if problem:
                row["state"] = f"pending ({problem})"
            elif reason not in (None, "cached"):
                row["state"] = f"pending ({reason})"
            else:
                row["state"] = "done" + (f" (reused from {rec['reused_from']})"
                                         if rec.get("reused_from") else "")
            row.update(samples=rec.get("samples"), wall_time_s=rec.get("wall_time_s"),
                       evaluation=_evaluation(rec))
        else:
            last = _last_row(store.artifact_path(sid, rec.get("kind", "")))
            if last is not None:
                row.update(samples=last.get("samples"), wall_time_s=last.get("wall_s"))
            if holder is not None:
                row["state"] = (f"running (pid {holder.get('pid', '?')} on "
                                f"{holder.get('host', '?')})")
            else:
                row["state"] = "interrupted"
        rows.append(row)
    kept = []
    for sid, versions in store.versions.items():
        for fp, rec in versions.items():
            problem = store.verify(sid, rec)
            kept.append({"step": sid, "fingerprint": fp, "finished": rec.get("finished"),
                         "samples": rec.get("samples"), "wall_time_s": rec.get("wall_time_s"),
                         "evaluation": _evaluation(rec), "artifact": rec.get("artifact"),
                         "state": ("kept" if problem is None else f"kept ({problem})")
                         + (" (replaced by a retrain with the same settings)" if "@" in fp
                            else "")})
    return {"dir": str(store.dir), "holder": holder, "steps": rows, "versions": kept,
            "curriculum": store.meta.get("curriculum"), "seed": store.meta.get("seed")}


def _recorded_overrides(texts: Any) -> list:
    """The overrides a run was started with (``index.json`` keeps them as typed)."""
    from ..curriculum.overrides import parse_overrides

    if not isinstance(texts, list):
        return []
    budget, sets = None, []
    for t in texts:
        if isinstance(t, str) and t.startswith("--budget "):
            budget = t[len("--budget "):]
        elif isinstance(t, str) and t.startswith("--set "):
            sets.append(t[len("--set "):])
    return parse_overrides(sets, budget)


def status(target: Path, runs_dir: Path = Path("models"), overrides: list | None = None,
           ) -> list[dict[str, Any]]:
    """The status of a run directory, or of every seed of a curriculum file. Without
    ``overrides`` the ones each run was started with are used."""
    from .execute import prepare

    target = Path(target)
    if target.is_file() and target.suffix in (".yaml", ".yml"):
        _, runs = prepare(target, runs_dir, None, Path("."), overrides=overrides, reuse=False)
        out = []
        for r in runs:
            if not overrides and r.store.meta.get("overrides"):
                _, again = prepare(target, runs_dir, [r.seed], Path("."), reuse=False,
                                   overrides=_recorded_overrides(r.store.meta["overrides"]))
                r = again[0]
            out.append(run_status(r.store.dir, r.planned))
        return out
    if not (target / "index.json").exists():
        if (target / "lock").exists():
            return [run_status(target)]
        raise PlaidError(f"{target} is neither a curriculum file nor a run directory (no "
                         "index.json); give models/<curriculum>/<seed> or curricula/X.yaml")
    store = RunStore(target)
    planned = None
    cfile = store.meta.get("file")
    if isinstance(cfile, str) and Path(cfile).is_file() and isinstance(
            store.meta.get("seed"), int):
        try:
            _, runs = prepare(Path(cfile), target.parent.parent, [store.meta["seed"]],
                              Path("."), reuse=False, overrides=overrides or
                              _recorded_overrides(store.meta.get("overrides")))
            if runs and runs[0].store.dir.resolve() == target.resolve():
                planned = runs[0].planned
        except PlaidError:
            planned = None  # the file changed shape since: show the records alone
    return [run_status(target, planned)]
