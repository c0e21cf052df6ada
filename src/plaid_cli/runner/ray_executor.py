"""``plaid run --executor ray``: the runner's step graph on a Ray cluster.

The scheduler (:func:`.execute._schedule`), the run store (its lock, its verified cache,
its index) and the step handlers (:func:`.steps.run_step`) are the local runner's; this
module is only a second executor: each (seed, step) becomes one Ray task, submitted as soon
as its parents are done, that declares its CPUs (``--step-cpus``, default 2).

Artifacts are **driver-writes**: a task gets its inputs (the parents' artifacts, the
curriculum's input files) as bytes, runs the handler in a scratch folder on its node, and
returns the artifact, its metrics files and its summary; the driver (the ``plaid run``
process, which holds the run directory's lock) writes them into the run store atomically
and records the step. No node but the driver's needs to see the run directory, so a run
does not depend on which node ran a step.

Faults. A task's scratch folder (``<run dir>/.ray/<step>``, or ``--work-dir``) holds its
periodic checkpoint. Ray retries a task whose worker process or node died
(``max_retries``); the retry finds the checkpoint there when it runs where that folder is
visible (the same machine, or a folder on storage every node mounts: ``--work-dir``) and
resumes; elsewhere it starts the step over from its parents (the same seed gives the same
result, only later). A stopped run (SIGINT / SIGTERM) returns each running step's
checkpoint to the driver, which keeps it in the run directory, so a rerun with either
executor resumes it. A node that leaves the cluster is reported by name, with the steps
that were on it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .. import fileio
from ..curriculum.specs import trains
from ..errors import PlaidError
from .steps import StepJob, run_step

INSTALL = 'pip install "plaid-cli[ray]" (or: pip install "ray[default]>=2.9")'
#: object store of a local Ray instance started by ``plaid run`` (artifacts are small)
LOCAL_OBJECT_STORE = 200 * 2**20
Key = tuple[int, str]


def require_ray():
    """The ``ray`` module, or a PlaidError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise PlaidError(
            "--executor ray needs Ray, which is not installed; install it with "
            f"{INSTALL}, or run with --executor local (the default)") from None
    return ray


def parse_step_cpus(values: list[str] | None, default: float = 2.0
                    ) -> tuple[float, dict[str, float]]:
    """``--step-cpus`` values: ``N`` (every step) or ``STEP=N`` (that step), repeatable;
    returns (default, per step)."""
    per: dict[str, float] = {}
    for v in values or []:
        name, eq, num = v.rpartition("=")
        try:
            n = float(num)
        except ValueError:
            n = -1.0
        if n <= 0 or (eq and not name):
            raise PlaidError(f"--step-cpus {v!r}: give a number of CPUs (N > 0) for every "
                             "step, or STEP=N for one step")
        if eq:
            per[name] = n
        else:
            default = n
    return default, per


@dataclass
class RayOptions:
    address: str | None = None  # None: start a local Ray instance
    cpus: float = 2.0
    step_cpus: dict[str, float] = field(default_factory=dict)
    work_dir: str | None = None  # None: <run dir>/.ray
    max_retries: int = 3


# ----------------------------------------------------------------------------------------
# the task (runs in a Ray worker process)
# ----------------------------------------------------------------------------------------
def _state_files(artifact: Path, kind: str) -> dict[str, Path]:
    """A step's files besides its artifact: checkpoint and metrics (learn / distill)."""
    if not trains(kind):
        return {}
    from ..learn.train import paths

    return paths(artifact)


def _read(files: dict[str, Path]) -> dict[str, bytes]:
    return {k: p.read_bytes() for k, p in files.items() if p.is_file()}


def _ckpt_samples(path: Path) -> int:
    from ..policy import artifact

    try:
        return int(artifact.read_manifest(path).get("samples", 0))
    except Exception:  # noqa: BLE001 - unreadable: not a usable checkpoint
        return -1


def _scratch(work: str) -> Path:
    w = Path(work)
    try:
        w.mkdir(parents=True, exist_ok=True)
        return w
    except OSError:  # the driver's path cannot be made on this node: node-local scratch
        w = Path(tempfile.gettempdir()) / "plaid-ray" / w.name
        w.mkdir(parents=True, exist_ok=True)
        return w


def _ray_step(job: StepJob, inputs: dict[str, bytes], state: dict[str, bytes], work: str,
              token: str, reporter, tensorboard: str | None) -> dict[str, Any]:
    """One step in a Ray worker: set up the scratch folder, run the handler, return the
    artifact's bytes (or, when stopped, the checkpoint's)."""
    import ray

    node_id = ray.get_runtime_context().get_node_id()
    w = _scratch(work)
    art = w / Path(job.artifact).name
    files = _state_files(art, job.kind)
    attempt = _prepare_scratch(w, files, job, state, token, node_id)
    info = {"node_id": node_id, "host": socket.gethostname(), "pid": os.getpid(),
            "attempt": attempt}
    ckpt = files.get("checkpoint")
    info["resumed_at"] = _ckpt_samples(ckpt) if ckpt is not None and ckpt.is_file() else 0
    key = (job.seed, job.step_id)
    if ray.get(reporter.hello.remote(key, info)):  # the run was stopped before we began
        return {"kind": "interrupted", "files": {}, **info}
    local = dataclasses.replace(job, refs=_write_inputs(w, job, inputs), artifact=str(art),
                                resume=bool(ckpt is not None and ckpt.is_file()))
    last = [0.0]

    def on_update(row: dict) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.25:
            last[0] = now
            if ray.get(reporter.progress.remote(key, row)):  # stop: checkpoint and return
                raise KeyboardInterrupt

    out = _run_in_worker(local, on_update, art, files, info, tensorboard)
    shutil.rmtree(w, ignore_errors=True)  # the driver now holds what it held
    return out


def _prepare_scratch(w: Path, files: dict[str, Path], job: StepJob, state: dict[str, bytes],
                     token: str, node_id: str) -> int:
    """This submission's attempt number (a retry after a killed worker finds its own
    token); a first attempt starts from the driver's state unless the scratch folder
    holds a newer checkpoint of the same step."""
    marker = w / "worker.json"
    try:
        prev = json.loads(marker.read_text())
    except (OSError, ValueError):
        prev = {}
    attempt = int(prev.get("attempt", 0)) + 1 if prev.get("token") == token else 1
    if attempt == 1:
        ckpt = files.get("checkpoint")
        keep = (job.resume and ckpt is not None and ckpt.is_file()
                and _ckpt_samples(ckpt) >= max(int(state.get("samples", b"0") or 0), 0))
        if not keep:  # fresh, or the driver's checkpoint is the newer one
            shutil.rmtree(w, ignore_errors=True)
            w.mkdir(parents=True, exist_ok=True)
            if job.resume:
                for k, data in state.items():
                    if k in files:
                        fileio.write_bytes(files[k], data)
    fileio.write_json(marker, {"token": token, "attempt": attempt, "pid": os.getpid(),
                               "node_id": node_id, "host": socket.gethostname()}, indent=None)
    return attempt


def _write_inputs(w: Path, job: StepJob, inputs: dict[str, bytes]) -> dict[str, str]:
    """The step's input files written into the scratch folder; ref -> local path."""
    refs = {}
    src = w / "inputs"
    src.mkdir(exist_ok=True)
    for i, (ref, data) in enumerate(sorted(inputs.items())):
        name = ref.split(":", 1)[1].replace("/", "_")
        p = src / (f"{name}{Path(job.refs[ref]).suffix}" if ref.startswith("step:")
                   else f"{i}-{name}")
        fileio.write_bytes(p, data)
        refs[ref] = str(p)
    return refs


def _run_in_worker(local: StepJob, on_update, art: Path, files: dict[str, Path], info: dict,
                   tensorboard: str | None) -> dict[str, Any]:
    """Run the step's handler; its outcome (done, interrupted, error) with the bytes the
    driver keeps."""
    from ..learn import tblog

    old_tb = os.environ.pop(tblog.ENV_VAR, None)
    if tensorboard:
        os.environ[tblog.ENV_VAR] = tensorboard
    try:
        summary = run_step(local, on_update)
        return {"kind": "done", "summary": summary,
                "files": _read({"artifact": art, **{k: v for k, v in files.items()
                                                    if k not in ("checkpoint", "previous")}}),
                **info}
    except KeyboardInterrupt:
        return {"kind": "interrupted", "files": _read(files), **info}
    except PlaidError as exc:
        if getattr(exc, "exit_code", 2) in (130, 143):
            return {"kind": "interrupted", "files": _read(files), **info}
        return {"kind": "error", "message": str(exc), "code": exc.exit_code, **info}
    except Exception as exc:  # noqa: BLE001 - reported by the driver as a bug
        return {"kind": "error", "code": 70, **info,
                "message": f"internal error in step {local.step_id!r}: {type(exc).__name__}: "
                           f"{exc}; this is a bug in plaid"}
    finally:
        os.environ.pop(tblog.ENV_VAR, None)
        if old_tb is not None:
            os.environ[tblog.ENV_VAR] = old_tb


class _Reporter:
    """A Ray actor: the tasks' progress rows and where they run, and the stop flag."""

    def __init__(self):
        self.rows: list[tuple] = []
        self.stopped = False

    def hello(self, key, info) -> bool:
        self.rows.append(("node", key, info))
        return self.stopped

    def progress(self, key, row) -> bool:
        self.rows.append(("progress", key, row))
        return self.stopped

    def stop(self) -> None:
        self.stopped = True

    def drain(self) -> list[tuple]:
        rows, self.rows = self.rows, []
        return rows


# ----------------------------------------------------------------------------------------
# the executor (in the driver)
# ----------------------------------------------------------------------------------------
class RayExecutor:
    """The executor interface of :mod:`.execute` (``submit``, ``next_event``, ``stop``,
    ``close``) over Ray tasks."""

    inline = False
    unbounded = True  # Ray queues tasks by their declared CPUs; no --jobs cap

    def __init__(self, opts: RayOptions, step_ids: set[str], emit: Callable[[str, dict], None]):
        unknown = sorted(set(opts.step_cpus) - step_ids)
        if unknown:
            raise PlaidError(f"--step-cpus names no step of this curriculum: "
                             f"{', '.join(unknown)}; its steps: {', '.join(sorted(step_ids))}")
        ray = self.ray = require_ray()
        self.opts, self.emit = opts, emit
        import logging

        kw: dict[str, Any] = dict(log_to_driver=False, logging_level=logging.WARNING)
        if opts.address:
            ray.init(address=opts.address, **kw)
        else:
            ray.init(address="local", num_cpus=os.cpu_count() or 1,
                     object_store_memory=LOCAL_OBJECT_STORE, include_dashboard=False, **kw)
        try:
            self.fn = ray.remote(max_retries=opts.max_retries, retry_exceptions=False)(_ray_step)
            # on the driver's node, which a run cannot lose anyway
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            here = ray.get_runtime_context().get_node_id()
            self.reporter = ray.remote(num_cpus=0, max_restarts=-1, max_task_retries=-1)(
                _Reporter).options(scheduling_strategy=NodeAffinitySchedulingStrategy(
                    here, soft=True)).remote()
            self.nodes: dict[str, dict] = {}
            self._refresh_nodes()
        except BaseException:
            ray.shutdown()
            raise
        self.refs: dict[Any, tuple[Key, StepJob]] = {}
        self.where: dict[Key, dict] = {}
        self.events: list[tuple] = []
        self.stopped = False
        self.work_dirs: set[Path] = set()
        self._nodes_t = time.monotonic()

    # -- nodes -----------------------------------------------------------------------
    def _refresh_nodes(self) -> list[dict]:
        lost = []
        for n in self.ray.nodes():
            nid = n["NodeID"]
            name = f"{n.get('NodeName') or n.get('NodeManagerAddress')}:{nid[:8]}"
            old = self.nodes.get(nid)
            self.nodes[nid] = {"name": name, "alive": n["Alive"],
                               "cpus": float((n.get("Resources") or {}).get("CPU", 0))}
            if old is not None and old["alive"] and not n["Alive"]:
                lost.append(self.nodes[nid])
        return lost

    def node_name(self, node_id: str | None) -> str:
        if node_id and node_id not in self.nodes:
            self._refresh_nodes()
        n = self.nodes.get(node_id or "")
        return n["name"] if n else f"?:{(node_id or '?')[:8]}"

    def _watch_nodes(self) -> None:
        if time.monotonic() - self._nodes_t < 1.0:
            return
        self._nodes_t = time.monotonic()
        for n in self._refresh_nodes():
            steps = [f"{k[1]} (seed {k[0]})" for k, w in self.where.items()
                     if self.node_name(w.get("node_id")) == n["name"] and
                     any(k == key for key, _ in self.refs.values())]
            self.events.append(("event", (0, ""), ("log", {
                "text": f"node {n['name']} left the cluster"
                        + (f"; Ray retries {', '.join(steps)} elsewhere" if steps else "")})))

    # -- executor interface ----------------------------------------------------------
    def submit(self, key: Key, job: StepJob) -> None:
        if job.reuse_from:  # another run's finished artifact: a local copy, in the driver
            try:
                self.events.append(("done", key, run_step(job)))
            except PlaidError as exc:
                self.events.append(("error", key, exc))
            return
        cpus = float(self.opts.step_cpus.get(job.step_id, self.opts.cpus))
        biggest = max((n["cpus"] for n in self.nodes.values() if n["alive"]), default=0.0)
        if cpus > biggest:
            self.events.append(("error", key, PlaidError(
                f"step {job.step_id!r} asks for {cpus:g} CPUs, but the largest node of the "
                f"Ray cluster has {biggest:g}; give it fewer with --step-cpus "
                f"{job.step_id}={biggest:g} (or --step-cpus {biggest:g} for every step)")))
            return
        artifact = Path(job.artifact)
        inputs = {ref: Path(p).read_bytes() for ref, p in job.refs.items()}
        state: dict[str, bytes] = {}
        files = _state_files(artifact, job.kind)
        if job.resume and files.get("checkpoint") and files["checkpoint"].is_file():
            state = _read(files)
            state["samples"] = str(_ckpt_samples(files["checkpoint"])).encode()
        work = (Path(self.opts.work_dir) / job.curriculum / str(job.seed) if self.opts.work_dir
                else artifact.parent / ".ray") / job.step_id
        from ..learn import tblog

        ref = self.fn.options(num_cpus=cpus, name=f"plaid {job.step_id} seed {job.seed}").remote(
            job, inputs, state, str(work.absolute()), uuid.uuid4().hex, self.reporter,
            os.environ.get(tblog.ENV_VAR))
        self.refs[ref] = (key, job)
        self.work_dirs.add(work.parent)

    def _drain(self) -> None:
        for kind, key, payload in self.ray.get(self.reporter.drain.remote()):
            key = tuple(key)
            if kind == "node":
                self.where[key] = payload
                self.events.append(("event", key, ("node", {
                    "seed": key[0], "step": key[1], "node": self.node_name(payload["node_id"]),
                    "pid": payload["pid"], "attempt": payload["attempt"],
                    "resumed_at": payload["resumed_at"]})))
            else:
                self.events.append(("progress", key, payload))

    def _result(self, ref) -> tuple:
        key, job = self.refs.pop(ref)
        where = self.where.get(key, {})
        try:
            out = self.ray.get(ref)
        except self.ray.exceptions.RayError as exc:
            name = self.node_name(where.get("node_id")) if where else "?"
            what = type(exc).__name__
            return "error", key, PlaidError(
                f"step {key[1]!r} (seed {key[0]}): its Ray task failed ({what}; last on node "
                f"{name}, pid {where.get('pid', '?')}) after {self.opts.max_retries} "
                f"retries; run again to resume it. {str(exc).splitlines()[0] if str(exc) else ''}")
        artifact = Path(job.artifact)
        files = _state_files(artifact, job.kind)
        files["artifact"] = artifact
        if out["kind"] in ("done", "interrupted"):
            # metrics first, the artifact last: a step is finished only once it is there
            for k in sorted(out["files"], key=lambda k: k == "artifact"):
                fileio.write_bytes(files[k], out["files"][k])
        if out["kind"] == "done":
            for k in ("checkpoint", "previous"):  # stale local checkpoints of this step
                if k in files:
                    files[k].unlink(missing_ok=True)
            return "done", key, {**out["summary"], "node": self.node_name(out["node_id"]),
                                 "attempts": out["attempt"], "resumed_at": out["resumed_at"]}
        if out["kind"] == "interrupted":
            return "interrupted", key, "stopped"
        exc = PlaidError(out["message"])
        exc.exit_code = out["code"]
        return "error", key, exc

    def next_event(self) -> tuple[str, Key, Any]:
        while True:
            if self.events:
                return self.events.pop(0)
            if not self.refs:
                raise PlaidError("internal error: the Ray executor has nothing running")
            ready, _ = self.ray.wait(list(self.refs), num_returns=1, timeout=0.25)
            self._drain()  # progress rows before the step's result
            self._watch_nodes()
            if ready:
                self.events.append(self._result(ready[0]))

    def stop(self) -> None:
        if not self.stopped:
            self.stopped = True
            try:
                self.reporter.stop.remote()
            except Exception:  # noqa: BLE001 - Ray already gone
                pass

    def close(self) -> None:
        try:
            if self.refs:  # left early (an error in the driver): let them checkpoint
                self.stop()
                self.ray.wait(list(self.refs), num_returns=len(self.refs), timeout=60)
                for ref in self.refs:
                    self.ray.cancel(ref, force=True)
        finally:
            self.ray.shutdown()
            for d in self.work_dirs:  # left empty by finished tasks
                try:
                    d.rmdir()
                except OSError:
                    pass
