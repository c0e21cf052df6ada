"""Execute a compiled curriculum: plan, run what must run, record it, resume after a crash.

Layout: ``<out>/<curriculum>/<seed>/`` holds one artifact per step (``<step>.pt``, or
``<step>.json`` for an evaluation), the learn steps' metrics and checkpoints beside them,
and ``index.json``: per step its kind, fingerprints, artifact and ``started`` /
``finished`` times. A step is marked started before it runs and finished only after its
artifact was renamed into place (artifacts are written atomically), so a Ctrl-C, a kill -9
or a power cut leaves no half artifact and no false "finished"; running the same command
again plans again, skips what is cached and resumes a learn step from its checkpoint.

Independent steps (the Parallel baseline, several seeds) run concurrently with
``jobs > 1`` in local processes; only this process writes the index.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from ..curriculum import compile_curriculum, load_curriculum, plan
from ..curriculum.plan import PlannedStep
from ..errors import PlaidError


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class RunStore:
    """The index of one run directory (one curriculum, one seed)."""

    def __init__(self, run_dir: Path):
        self.dir = Path(run_dir)
        self.index_path = self.dir / "index.json"
        self.records: dict[str, dict[str, Any]] = {}
        if self.index_path.exists():
            try:
                data = json.loads(self.index_path.read_text())
                self.records = dict(data["steps"])
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                raise PlaidError(
                    f"{self.index_path} is not a plaid run index ({e}); move it away to "
                    "start this run afresh"
                ) from None
        self.meta: dict[str, Any] = {}

    def record(self, step_id: str) -> dict[str, Any] | None:
        return self.records.get(step_id)

    def artifact_path(self, step_id: str, kind: str) -> Path:
        return self.dir / f"{step_id}{'.json' if kind == 'evaluate' else '.pt'}"

    def _save(self) -> None:
        _write_json_atomic(self.index_path, {"format": 1, **self.meta, "steps": self.records})

    def started(self, p: PlannedStep) -> None:
        self.records[p.step.id] = {
            "kind": p.step.kind, "fingerprint": p.fingerprint,
            "params_fingerprint": p.params_fingerprint,
            "parent_fingerprints": dict(p.parent_fingerprints),
            "parents": list(p.step.parents), "tasks": list(p.step.tasks),
            "artifact": str(self.artifact_path(p.step.id, p.step.kind)),
            "started": _now(),
        }
        self._save()

    def finished(self, step_id: str, summary: dict[str, Any]) -> None:
        rec = self.records[step_id]
        rec.update(summary)
        rec["finished"] = _now()
        self._save()


@dataclass
class StepJob:
    """Everything a step handler needs (picklable, for --jobs > 1)."""

    step_id: str
    kind: str
    params: dict[str, Any]
    refs: dict[str, str]  # reference key ("step:<id>" / "path:<p>") -> artifact file
    artifact: str
    resume: bool
    curriculum: str
    command: str
    checkpoint_every_s: float
    #: the curriculum's evaluation settings, for a learn step's own end-of-training figures
    #: (the forgetting table compares against them); metadata, not fingerprinted
    eval_episodes: int = 5
    eval_seconds: float = 10.0


def _ref(job: StepJob, ref: dict[str, str]) -> Path:
    key = f"step:{ref['step']}" if "step" in ref else f"path:{ref['path']}"
    return Path(job.refs[key])


def _task(t: dict):
    from ..sim.tasks import TaskSpec, get_task

    return get_task(TaskSpec(**t))


def run_step(job: StepJob) -> dict[str, Any]:
    """Run one step; returns the summary recorded in the index."""
    import torch

    from ..policy import artifact
    from ..sim.rewards import make_reward_config

    torch.set_num_threads(1)
    p, out = job.params, Path(job.artifact)
    lineage = {"step": job.step_id, "curriculum": job.curriculum}
    if job.kind in ("learn", "distill"):
        from ..learn.train import TrainConfig, paths, train

        cfg = TrainConfig(
            out=out, tasks=[_task(t) for t in p.get("tasks", [])],
            algo=p.get("learner", "ppo") if job.kind == "learn" else "distill",
            samples=int(p["samples"]), seed=int(p["seed"]),
            init=_ref(job, p["from"]) if job.kind == "learn" and p.get("from") else (
                _ref(job, p["init"]) if job.kind == "distill" and p.get("init") else None),
            settings=dict(p.get("settings") or {}),
            features=tuple(p["features"]) if job.kind == "learn" and not p.get("from")
            and p.get("features") else None,
            reward=make_reward_config(p.get("reward", "paper")),
            checkpoint_every_s=job.checkpoint_every_s, command=job.command, lineage=lineage,
            eval_episodes=job.eval_episodes, eval_seconds=job.eval_seconds,
        )
        if job.kind == "distill":
            cfg.experts = [(_task(e["task"]), _ref(job, e["policy"]))
                           for e in p["experts"].values()]
        ckpt = paths(out)["checkpoint"]
        # a checkpoint left by this very step (same fingerprint) resumes; any other is stale
        m = train(cfg, resume=job.resume and ckpt.exists(), force=not job.resume)
        return {"sha256": m["sha256"], "samples": m["samples"], "wall_time_s": m["wall_time_s"],
                "evaluation": m.get("evaluation", {})}
    if job.kind == "inject":
        from ..policy.inject import inject

        src = _ref(job, p["from"])
        pol, man = artifact.load_policy(src)
        new = inject(pol, p["features"], init=p.get("init", "zero"), seed=int(p.get("seed", 0)))
        m = artifact.save_policy(
            out, new, tasks=man["tasks"], learner=man["learner"], settings=man["settings"],
            samples=man["samples"], wall_time_s=man["wall_time_s"], command=job.command,
            evaluation=man.get("evaluation", {}),
            lineage={"parents": [man["sha256"]], "injected": list(p["features"]), **lineage},
        )
        return {"sha256": m["sha256"], "samples": 0, "wall_time_s": 0.0,
                "evaluation": man.get("evaluation", {})}
    if job.kind == "evaluate":
        from ..evaluate import evaluate

        t0 = time.monotonic()
        results = []
        for ref in p["policies"]:
            path = _ref(job, ref)
            pol, man = artifact.load_policy(path)
            for t in p["tasks"]:
                r = evaluate(pol, _task(t), episodes=int(p["episodes"]),
                             seconds=float(p["seconds"]),
                             reward=make_reward_config(p.get("reward", "paper")))
                r.update(policy=ref.get("step") or ref.get("path"), sha256=man["sha256"])
                results.append(r)
        _write_json_atomic(out, {"step": job.step_id, "results": results})
        return {"samples": 0, "wall_time_s": round(time.monotonic() - t0, 2),
                "evaluation": {f"{r['policy']}@{r['task']}": r["avg_reward"] for r in results}}
    raise PlaidError(f"step {job.step_id}: unknown kind {job.kind!r}")


def _interrupted(path: Path, step_id: str) -> PlaidError:
    from ..learn.train import Interrupted

    return Interrupted(
        f"interrupted in step {step_id!r}; its checkpoint (if it trains) and every finished "
        f"step are kept. Run `plaid run {path}` again to continue where it stopped."
    )


@dataclass
class SeedRun:
    seed: int
    store: RunStore
    planned: list[PlannedStep]


def prepare(path: Path, out_root: Path, seeds: list[int] | None, root: Path) -> tuple[Any, list[SeedRun]]:
    """Load, compile and plan a curriculum for each seed."""
    from ..learn.base import make_settings
    from ..learn.distill import DistillSettings
    from ..learn.ppo import PPOSettings
    from ..learn.ptd import PTDSettings
    from ..sim import terrain

    classes = {"ppo": PPOSettings, "ptd": PTDSettings, "distill": DistillSettings}

    def validate_settings(which: str, values: dict) -> None:
        if which in classes:
            make_settings(classes[which], values, which)

    cur = load_curriculum(path)
    runs = []
    for seed in seeds if seeds is not None else list(cur.defaults.seeds):
        compiled = compile_curriculum(cur, seed=seed, validate_params=terrain.make_params,
                                      validate_settings=validate_settings)
        store = RunStore(out_root / cur.name / str(seed))
        store.meta = {"curriculum": cur.name, "file": str(path), "seed": seed}
        runs.append(SeedRun(seed, store, plan(compiled, store, root=root)))
    return cur, runs


def run_curriculum(
    path: str | Path,
    out_root: str | Path = "models",
    seeds: list[int] | None = None,
    jobs: int = 1,
    root: str | Path = ".",
    checkpoint_every_s: float = 60.0,
    on_event: Callable[[str, dict], None] | None = None,
) -> list[SeedRun]:
    """Run every step that must run, for every seed; returns the (final) plans."""
    path, out_root, root = Path(path), Path(out_root), Path(root)
    cur, runs = prepare(path, out_root, seeds, root)
    emit = on_event or (lambda kind, info: None)
    blocked = [(r.seed, p) for r in runs for p in r.planned if p.status == "blocked"]
    if blocked:
        seed, p = blocked[0]
        raise PlaidError(
            f"{p.step.where}: step {p.step.id!r} (seed {seed}) cannot run: {p.detail or p.reason}"
        )
    pending: dict[tuple[int, str], tuple[SeedRun, PlannedStep]] = {
        (r.seed, p.step.id): (r, p) for r in runs for p in r.planned if p.runs
    }
    for r in runs:
        for p in r.planned:
            emit("plan", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                          "status": p.status, "reason": p.reason})

    def job_for(r: SeedRun, p: PlannedStep) -> StepJob:
        refs = {}
        for parent in p.step.parents:
            refs[f"step:{parent}"] = r.store.record(parent)["artifact"]
        for inp in p.step.inputs:
            refs[f"path:{inp}"] = str(root / inp)
        rec = r.store.record(p.step.id)
        resume = bool(rec and not rec.get("finished") and rec.get("fingerprint") == p.fingerprint)
        return StepJob(
            step_id=p.step.id, kind=p.step.kind, params=dict(p.step.params), refs=refs,
            artifact=str(r.store.artifact_path(p.step.id, p.step.kind)), resume=resume,
            curriculum=cur.name,
            command=f"plaid run {path} (step {p.step.id}, seed {r.seed})",
            checkpoint_every_s=checkpoint_every_s,
            eval_episodes=cur.defaults.eval.episodes, eval_seconds=cur.defaults.eval.seconds,
        )

    def ready(key) -> bool:
        r, p = pending[key]
        return all((r.seed, parent) not in pending for parent in p.step.parents)

    if jobs <= 1:
        while pending:
            key = next(k for k in pending if ready(k))
            r, p = pending[key]
            job = job_for(r, p)
            emit("start", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                           "reason": p.reason, "resume": job.resume})
            r.store.started(p)
            try:
                summary = run_step(job)
            except KeyboardInterrupt:  # between a step's checkpoints (inject, evaluate)
                raise _interrupted(path, p.step.id) from None
            except PlaidError as exc:
                if getattr(exc, "exit_code", 2) == 130:  # the trainer saved a checkpoint
                    raise _interrupted(path, p.step.id) from None
                raise
            r.store.finished(p.step.id, summary)
            del pending[key]
            emit("finish", {"seed": r.seed, "step": p.step.id, **summary})
        return runs

    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        running = {}
        while pending or running:
            for key in [k for k in pending if ready(k) and k not in running]:
                if len(running) >= jobs:
                    break
                r, p = pending[key]
                job = job_for(r, p)
                emit("start", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                               "reason": p.reason, "resume": job.resume})
                r.store.started(p)
                running[key] = pool.submit(run_step, job)
            done, _ = wait(list(running.values()), return_when=FIRST_COMPLETED)
            for key in [k for k, f in running.items() if f in done]:
                summary = running.pop(key).result()
                r, p = pending.pop(key)
                r.store.finished(p.step.id, summary)
                emit("finish", {"seed": r.seed, "step": p.step.id, **summary})
    return runs
