"""One handler per step kind, looked up by kind (``HANDLERS[kind](job, on_update)``).

Each calls the library function the matching command calls: ``learn`` and ``distill`` the
trainer of ``plaid train`` / ``plaid distill``, ``inject`` :func:`inject_file` (``plaid
inject``), ``evaluate`` :func:`evaluate_files` (the evaluation of ``plaid eval``). A
handler returns the summary the run store records for the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import PlaidError

OnUpdate = Callable[[dict], None] | None


@dataclass
class StepJob:
    """Everything a step handler needs (picklable, for ``--jobs`` > 1)."""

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
    #: a finished artifact with this step's fingerprint (another run's) to reuse
    reuse_from: str | None = None
    reuse_label: str | None = None
    seed: int = 0
    #: the step's fingerprint, recorded in its artifact's lineage
    fingerprint: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _ref(job: StepJob, ref: dict[str, str]) -> Path:
    key = f"step:{ref['step']}" if "step" in ref else f"path:{ref['path']}"
    return Path(job.refs[key])


def _task(t: dict):
    from ..sim.tasks import TaskSpec, get_task

    return get_task(TaskSpec(**t))


def _lineage(job: StepJob) -> dict[str, Any]:
    return {"step": job.step_id, "curriculum": job.curriculum, "fingerprint": job.fingerprint}


# ----------------------------------------------------------------------------------------
# library functions shared with the CLI commands
# ----------------------------------------------------------------------------------------
def inject_file(src: Path, out: Path, features: list[str], init: str = "zero", seed: int = 0,
                command: str | None = None, lineage: dict | None = None) -> tuple[dict, Any]:
    """``plaid inject``: ``src`` with feature groups added (its function kept), written to
    ``out``; returns (the new manifest, the source's manifest)."""
    from ..policy import artifact
    from ..policy.inject import inject

    pol, man = artifact.load_policy(src)
    new = inject(pol, list(features), init=init, seed=int(seed))
    m = artifact.save_policy(
        out, new, tasks=man["tasks"], learner=man["learner"], settings=man["settings"],
        samples=man["samples"], wall_time_s=man["wall_time_s"], command=command,
        evaluation=man.get("evaluation", {}),
        lineage={"parents": [man["sha256"]], "injected": list(features), **(lineage or {})},
    )
    return m, man


def evaluate_files(policies: list[tuple[str, Path]], tasks: list, episodes: int,
                   seconds: float, reward: str = "paper", seed: int | None = None
                   ) -> list[dict]:
    """``plaid eval``: every (label, policy file) on every task; one result row each."""
    from ..evaluate import EVAL_SEED, evaluate
    from ..policy import artifact
    from ..sim.rewards import make_reward_config

    results = []
    for label, path in policies:
        pol, man = artifact.load_policy(path)
        for t in tasks:
            r = evaluate(pol, t, episodes=int(episodes), seconds=float(seconds),
                         reward=make_reward_config(reward),
                         seed=EVAL_SEED if seed is None else seed)
            r.update(policy=label, sha256=man["sha256"])
            results.append(r)
    return results


# ----------------------------------------------------------------------------------------
# handlers
# ----------------------------------------------------------------------------------------
def _train(job: StepJob, on_update: OnUpdate) -> dict[str, Any]:
    from ..curriculum.specs import SPECS
    from ..learn.train import TrainConfig, train
    from ..sim.rewards import make_reward_config

    p, out = job.params, Path(job.artifact)
    learn = job.kind == "learn"
    init_ref = p.get(SPECS[job.kind].start_param)  # learn: "from", distill: "init"
    cfg = TrainConfig(
        out=out, tasks=[_task(t) for t in p.get("tasks", [])],
        algo=p.get("learner", "ppo") if learn else "distill",
        samples=int(p["samples"]), seed=int(p["seed"]),
        init=_ref(job, init_ref) if init_ref else None,
        settings=dict(p.get("settings") or {}),
        features=tuple(p["features"]) if learn and not p.get("from") and p.get("features")
        else None,
        network=dict(p["network"]) if learn and p.get("network") else None,
        reset_std=float(p["reset_std"]) if learn and p.get("reset_std") is not None else None,
        reward=make_reward_config(p.get("reward", "paper")),
        checkpoint_every_s=job.checkpoint_every_s, command=job.command, lineage=_lineage(job),
        eval_episodes=job.eval_episodes, eval_seconds=job.eval_seconds,
    )
    if not learn:
        cfg.experts = [(_task(e["task"]), _ref(job, e["policy"])) for e in p["experts"].values()]
    # a checkpoint left by this very step (same fingerprint) resumes (or its previous one,
    # if it is damaged); any other is stale. The step owns its artifact: it may replace it
    # (a finished version of other settings was kept aside by the run store first)
    m = train(cfg, resume=job.resume, force=not job.resume, overwrite=True,
              on_update=on_update)
    return {"sha256": m["sha256"], "samples": m["samples"], "wall_time_s": m["wall_time_s"],
            "evaluation": m.get("evaluation", {})}


def _inject(job: StepJob, on_update: OnUpdate) -> dict[str, Any]:
    from ..fileio import output_lock

    p = job.params
    with output_lock(job.artifact, job.command):
        m, src = inject_file(_ref(job, p["from"]), Path(job.artifact), p["features"],
                             init=p.get("init", "zero"), seed=int(p.get("seed", 0)),
                             command=job.command, lineage=_lineage(job))
    return {"sha256": m["sha256"], "samples": 0, "wall_time_s": 0.0,
            "evaluation": src.get("evaluation", {})}


def _evaluate(job: StepJob, on_update: OnUpdate) -> dict[str, Any]:
    from ..fileio import write_json

    p = job.params
    t0 = time.monotonic()
    pols = [(ref.get("step") or ref.get("path"), _ref(job, ref)) for ref in p["policies"]]
    results = evaluate_files(pols, [_task(t) for t in p["tasks"]], p["episodes"],
                             p["seconds"], p.get("reward", "paper"))
    write_json(Path(job.artifact), {"step": job.step_id, "results": results})
    return {"samples": 0, "wall_time_s": round(time.monotonic() - t0, 2),
            "evaluation": {f"{r['policy']}@{r['task']}": r["avg_reward"] for r in results}}


HANDLERS: dict[str, Callable[[StepJob, OnUpdate], dict[str, Any]]] = {
    "learn": _train, "distill": _train, "inject": _inject, "evaluate": _evaluate,
}


def _reuse(job: StepJob) -> dict[str, Any]:
    """Hard-link (or copy) another run's finished artifact with this fingerprint, and its
    metrics files, then check the bytes arrived intact."""
    import json

    from ..curriculum.plan import file_sha256
    from ..curriculum.specs import trains
    from ..fileio import place_copy

    src, out = Path(job.reuse_from), Path(job.artifact)
    rec = job.extra.get("origin_record", {})
    out.parent.mkdir(parents=True, exist_ok=True)
    pairs = []
    if trains(job.kind):  # learn, distill: metrics files too
        from ..learn.train import paths

        for key in ("jsonl", "csv"):
            if paths(src)[key].exists():
                pairs.append((paths(src)[key], paths(out)[key]))
    pairs.append((src, out))
    for a, b in pairs:  # metrics first, the artifact last (a finished step has it)
        try:  # a hard link renamed into place, or an atomic copy
            place_copy(a, b)
        except FileNotFoundError:  # the other run moved it (kept a version) meanwhile
            raise PlaidError(f"step {job.step_id}: the artifact to reuse from "
                             f"{job.reuse_label} moved while it was copied (that run "
                             "changed it); run again (or use --no-reuse)") from None
    want = rec.get("artifact_sha256")
    if want and file_sha256(out) != want:
        out.unlink(missing_ok=True)
        raise PlaidError(f"step {job.step_id}: the artifact reused from {job.reuse_label} "
                         "changed while it was copied; run again (or use --no-reuse)")
    if job.kind == "evaluate":
        json.loads(out.read_text())
    summary = {k: rec[k] for k in ("sha256", "samples", "wall_time_s", "evaluation")
               if k in rec}
    summary["reused_from"] = job.reuse_label
    return summary


def run_step(job: StepJob, on_update: OnUpdate = None) -> dict[str, Any]:
    """Run one step by its kind's handler; returns the summary recorded in the index."""
    import torch

    torch.set_num_threads(1)
    if job.reuse_from:
        return _reuse(job)
    handler = HANDLERS.get(job.kind)
    if handler is None:
        raise PlaidError(f"step {job.step_id}: unknown kind {job.kind!r}")
    return handler(job, on_update)
