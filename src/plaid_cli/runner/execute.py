"""Execute a compiled curriculum: plan, run what must run, record it, resume after a crash.

The run store (:mod:`.store`) keeps one directory per curriculum and seed; this module is
the local scheduler over the step handlers of :mod:`.steps`. One loop serves both modes:
``jobs == 1`` runs each step in this process, ``jobs > 1`` runs up to that many
independent steps (the Parallel baseline, several seeds) in their own processes, which
send their progress rows back on a queue; only this process writes the index. A second
executor, :class:`.ray_executor.RayExecutor` (``executor="ray"``), runs each step as a Ray
task through the same loop.

Each run directory is locked for the whole run (:meth:`RunStore.lock`). SIGINT and
SIGTERM stop the run cleanly in both modes: every running step checkpoints (a worker is
told once, with SIGTERM, and its own Ctrl-C is kept off it by its own process group), the
finished steps are recorded, and the run exits 130 (INT) or 143 (TERM) saying to run the
same command again, which resumes each step from its checkpoint.
"""

from __future__ import annotations

import os
import queue as queue_mod
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..curriculum import compile_curriculum, load_curriculum, plan
from ..curriculum.plan import NO_TRAINING, PlannedStep, select
from ..curriculum.specs import trains
from ..errors import PlaidError
from .steps import StepJob, run_step
from .store import RunStore, find_finished

__all__ = ["RunInterrupted", "SeedRun", "StepJob", "prepare", "run_curriculum", "run_step"]


class RunInterrupted(PlaidError):
    """The run was stopped by SIGINT / SIGTERM after its running steps checkpointed."""

    exit_code = 130


@dataclass
class SeedRun:
    seed: int
    store: RunStore
    planned: list[PlannedStep]


def _settings_hooks():
    from ..learn.registry import setting_names, validate_settings

    return validate_settings, setting_names()


class _Reuse:
    """``find_reuse(fingerprint)`` for a run store: a finished step of another run under
    the same runs root (one cache across curricula)."""

    def __init__(self, root: Path, own: Path):
        self.root, self.own = root, own
        self.found: dict[str, tuple[RunStore, str, dict]] = {}

    def __call__(self, fingerprint: str) -> str | None:
        hit = find_finished(self.root, fingerprint, exclude=self.own)
        if hit is None:
            return None
        self.found[fingerprint] = hit
        store, sid, _ = hit
        try:
            rel = store.dir.resolve().relative_to(self.root.resolve())
        except ValueError:
            rel = store.dir
        return f"{rel.as_posix()}/{sid}"


def _check_owner(store: RunStore, path: Path, name: str) -> None:
    """A run directory belongs to the curriculum file that made it (its index's ``file``).
    Another file with the same ``name:`` is refused while that file exists: running it
    would replace the first one's steps. (A file that moved or was renamed takes its run
    directory along: the recorded file is gone.)"""
    recorded = store.meta.get("file")
    if not isinstance(recorded, str) or not recorded:
        return
    first = Path(recorded)
    try:
        if not first.is_file() or first.samefile(path):
            return
    except OSError:
        return
    raise PlaidError(
        f"{path}: its curriculum name {name!r} is also the name of {recorded}, whose run "
        f"directory is {store.dir}. Two curriculum files cannot share a run directory "
        "(running one would replace the other's steps): give this file another `name:`, "
        "or run it under another --runs.")


def prepare(path: Path, out_root: Path, seeds: list[int] | None, root: Path,
            overrides: list | None = None, reuse: bool = True,
            lock_command: str | None = None,
            only: list[str] | None = None) -> tuple[Any, list[SeedRun]]:
    """Load, override, compile and plan a curriculum for each seed. With ``lock_command``
    each seed's run directory is locked (before its index is read) for that command;
    with ``only`` (step ids) just those steps and the steps they use are planned to run."""
    from ..curriculum.overrides import apply_overrides
    from ..sim import terrain

    validate_settings, fields = _settings_hooks()
    cur = load_curriculum(path)
    cur, step_overrides = apply_overrides(cur, list(overrides or []), fields,
                                          validate_settings)
    runs: list[SeedRun] = []
    stores: list[RunStore] = []
    try:
        for seed in seeds if seeds is not None else list(cur.defaults.seeds):
            compiled = compile_curriculum(cur, seed=seed, validate_params=terrain.make_params,
                                          validate_settings=validate_settings,
                                          step_overrides=step_overrides, setting_fields=fields)
            d = out_root / cur.name / str(seed)
            store = RunStore(d, lock_command=lock_command)
            stores.append(store)
            _check_owner(store, path, cur.name)
            store.meta = {**store.meta, "curriculum": cur.name, "file": str(path), "seed": seed,
                          "overrides": [o.text for o in overrides or []]}
            if reuse:
                store.find_reuse = _Reuse(out_root, d)
            runs.append(SeedRun(seed, store, select(plan(compiled, store, root=root), only)))
    except BaseException:
        for st in stores:
            st.unlock()
        raise
    return cur, runs


# ----------------------------------------------------------------------------------------
# executors: where a step runs
# ----------------------------------------------------------------------------------------
Key = tuple[int, str]  # (seed, step id)


class _Inline:
    """Runs each step in this process when asked for the next event."""

    inline = True

    def __init__(self, emit: Callable[[str, dict], None]):
        self.emit = emit
        self.todo: list[tuple[Key, StepJob]] = []
        self.current: Key | None = None

    def submit(self, key: Key, job: StepJob) -> None:
        self.todo.append((key, job))

    def next_event(self) -> tuple[str, Key, Any]:
        key, job = self.todo.pop(0)
        self.current = key

        def on_update(row: dict) -> None:
            self.emit("progress", {"seed": key[0], "step": key[1], "row": row})

        try:
            return "done", key, run_step(job, on_update)
        except KeyboardInterrupt as exc:  # between a step's checkpoints (inject, evaluate)
            return "interrupted", key, exc
        except PlaidError as exc:
            if getattr(exc, "exit_code", 2) in (130, 143):  # the trainer saved a checkpoint
                return "interrupted", key, exc
            return "error", key, exc
        finally:
            self.current = None

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


def _die_with_parent() -> None:
    """Linux: get SIGTERM (and so checkpoint) if the runner dies, even by kill -9."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: the parent check in on_update remains
        pass


def _worker(key: Key, job: StepJob, q, parent: int) -> None:
    """A step in its own process: progress rows and the result go back on ``q``."""
    from ..learn.train import raise_terminated

    os.setpgrp()  # a terminal's Ctrl-C reaches the runner only; it stops us once, by TERM
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, raise_terminated)
    _die_with_parent()
    last = [0.0]

    def on_update(row: dict) -> None:
        if os.getppid() != parent:  # the runner is gone: stop, with a checkpoint
            raise KeyboardInterrupt
        now = time.monotonic()
        if now - last[0] >= 0.25:
            last[0] = now
            q.put(("progress", key, row))

    try:
        q.put(("done", key, run_step(job, on_update)))
    except KeyboardInterrupt:
        q.put(("interrupted", key, "stopped"))
    except PlaidError as exc:
        kind = "interrupted" if getattr(exc, "exit_code", 2) in (130, 143) else "error"
        q.put((kind, key, (str(exc), exc.exit_code)))
    except BaseException as exc:  # noqa: BLE001 - reported by the runner as a bug
        q.put(("error", key, (f"internal error in step {key[1]!r}: {type(exc).__name__}: "
                              f"{exc}; this is a bug in plaid (PLAID_DEBUG=1 plaid run ... "
                              "for a traceback in sequential mode)", 70)))


class _Processes:
    """Runs each step in a spawned process of its own."""

    inline = False

    def __init__(self):
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.q = self.ctx.Queue()
        self.procs: dict[Key, Any] = {}
        self.stopped: set[Key] = set()

    def submit(self, key: Key, job: StepJob) -> None:
        p = self.ctx.Process(target=_worker, args=(key, job, self.q, os.getpid()),
                             name=f"plaid-{key[1]}-{key[0]}", daemon=False)
        p.start()
        self.procs[key] = p

    def _finish(self, ev: tuple) -> tuple:
        kind, key, payload = ev
        if kind != "progress":
            p = self.procs.pop(key, None)
            if p is not None:
                p.join()
            if kind == "error" and isinstance(payload, tuple):
                exc = PlaidError(payload[0])
                exc.exit_code = payload[1]
                payload = exc
        return kind, key, payload

    def next_event(self) -> tuple[str, Key, Any]:
        while True:
            try:
                return self._finish(self.q.get(timeout=0.5))
            except queue_mod.Empty:
                pass
            for key, p in list(self.procs.items()):
                if p.exitcode is not None:
                    try:  # its last message may have arrived just now
                        return self._finish(self.q.get_nowait())
                    except queue_mod.Empty:
                        pass
                    self.procs.pop(key)
                    if key in self.stopped:
                        return "interrupted", key, "stopped"
                    return "error", key, PlaidError(
                        f"step {key[1]!r} (seed {key[0]}): its process ended with exit code "
                        f"{p.exitcode} before reporting; run again to resume it")

    def stop(self) -> None:
        for key, p in self.procs.items():
            if key not in self.stopped and p.pid is not None:
                self.stopped.add(key)
                try:
                    os.kill(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass

    def close(self) -> None:
        self.stop()
        for p in self.procs.values():
            p.join(timeout=60)
        self.q.close()


# ----------------------------------------------------------------------------------------
# the scheduler
# ----------------------------------------------------------------------------------------
def _job_for(cur, path: Path, root: Path, r: SeedRun, p: PlannedStep, checkpoint_every_s,
             command: str) -> StepJob:
    refs = {}
    for parent in p.step.parents:
        refs[f"step:{parent}"] = str(r.store.artifact_file(parent))
    for inp in p.step.inputs:
        refs[f"path:{inp}"] = str(root / inp)
    rec = r.store.record(p.step.id)
    resume = bool(rec and not rec.get("finished") and rec.get("fingerprint") == p.fingerprint)
    job = StepJob(
        step_id=p.step.id, kind=p.step.kind, params=dict(p.step.params), refs=refs,
        artifact=str(r.store.artifact_path(p.step.id, p.step.kind)), resume=resume,
        curriculum=cur.name, command=f"{command} (step {p.step.id}, seed {r.seed})",
        checkpoint_every_s=checkpoint_every_s,
        eval_episodes=cur.defaults.eval.episodes, eval_seconds=cur.defaults.eval.seconds,
        seed=r.seed, fingerprint=p.fingerprint,
    )
    reuse = getattr(r.store, "find_reuse", None)
    if p.reason == "reused" and reuse is not None and p.fingerprint in reuse.found:
        store, sid, rec = reuse.found[p.fingerprint]
        job.reuse_from = str(store.artifact_file(sid, rec))
        job.reuse_label = p.detail.removeprefix("reused from ")
        job.extra["origin_record"] = dict(rec)
    return job


def _samples(p: PlannedStep) -> int:
    if p.reason in NO_TRAINING:
        return 0
    return int(p.step.params.get("samples") or 0) if trains(p.step.kind) else 0


def run_curriculum(
    path: str | Path,
    out_root: str | Path = "models",
    seeds: list[int] | None = None,
    jobs: int = 1,
    root: str | Path = ".",
    checkpoint_every_s: float = 60.0,
    on_event: Callable[[str, dict], None] | None = None,
    overrides: list | None = None,
    reuse: bool = True,
    command: str | None = None,
    executor: str = "local",
    ray_options: Any = None,
    only: list[str] | None = None,
) -> list[SeedRun]:
    """Run every step that must run, for every seed; returns the (final) plans.

    ``executor``: ``"local"`` (this process, or ``jobs`` processes) or ``"ray"`` (a Ray
    task per step, :mod:`.ray_executor`, configured by ``ray_options``, a ``RayOptions``).

    ``only``: run just these step ids and the steps they use (the others are skipped).

    Events for ``on_event(kind, info)``: ``plan`` (one per step), ``start``, ``progress``
    (a trainer's metrics row), ``finish``. Raises :class:`RunInterrupted` (exit 130 / 143)
    after SIGINT / SIGTERM, RunLocked if another run holds a run directory.
    """
    path, out_root, root = Path(path), Path(out_root), Path(root)
    command = command or f"plaid run {path}"
    emit = on_event or (lambda kind, info: None)
    make_executor = None
    if executor == "ray":
        from .ray_executor import RayExecutor, RayOptions, require_ray

        require_ray()  # before any lock or plan: says how to install it
        opts = ray_options or RayOptions()

        def make_executor(runs):
            ids = {p.step.id for r in runs for p in r.planned}
            return RayExecutor(opts, ids, emit)
    elif executor != "local":
        raise PlaidError(f"unknown executor {executor!r}; choose local or ray")
    cur, runs = prepare(path, out_root, seeds, root, overrides, reuse, lock_command=command,
                        only=only)
    try:
        return _schedule(cur, path, root, runs, jobs, checkpoint_every_s, emit, command,
                         make_executor)
    finally:
        for r in runs:
            r.store.unlock()


def _schedule(cur, path, root, runs, jobs, checkpoint_every_s, emit, command,
              make_executor=None):
    """Run every pending step of ``runs`` in dependency order; see :class:`_Scheduler`."""
    return _Scheduler(cur, path, root, runs, jobs, checkpoint_every_s, emit, command,
                      make_executor).run()


class _Scheduler:
    """One scheduling loop over the runs' pending steps: start what is ready (up to
    ``jobs`` at a time), record what finishes, and on a signal or a failure stop the
    others cleanly (they checkpoint) before raising."""

    def __init__(self, cur, path, root, runs, jobs, checkpoint_every_s, emit, command,
                 make_executor=None):
        self.cur, self.path, self.root, self.runs = cur, path, root, runs
        self.jobs, self.every, self.emit, self.command = jobs, checkpoint_every_s, emit, command
        self.make_executor = make_executor
        self.pending: dict[Key, tuple[SeedRun, PlannedStep]] = {}
        self.running: set[Key] = set()
        self.stopped: list[Key] = []
        self.failure: PlaidError | None = None
        self.signal: int | None = None
        self.ex = None

    def run(self):
        self._check_blocked()
        for r in self.runs:
            r.store.backfill_hashes()
        self.pending = {(r.seed, p.step.id): (r, p) for r in self.runs for p in r.planned
                        if p.runs}
        self._announce()
        self.ex = self._executor()
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            while self.pending:
                if self.signal is None and self.failure is None:
                    self._start_ready()
                if not self.running:
                    break
                self._handle(*self.ex.next_event())
        finally:
            self.ex.close()
            for s, h in old.items():
                signal.signal(s, h)
        self._raise_if_stopped()
        return self.runs

    def _check_blocked(self) -> None:
        blocked = [(r.seed, p) for r in self.runs for p in r.planned if p.status == "blocked"]
        if blocked:
            seed, p = blocked[0]
            raise PlaidError(f"{p.step.where}: step {p.step.id!r} (seed {seed}) cannot run: "
                             f"{p.detail or p.reason}")

    def _announce(self) -> None:
        for r in self.runs:
            for p in r.planned:
                self.emit("plan", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                                   "status": p.status, "reason": p.reason, "detail": p.detail,
                                   "samples": _samples(p)})

    def _executor(self):
        if self.make_executor is not None:  # another executor (Ray): no --jobs cap of its own
            ex = self.make_executor(self.runs) if self.pending else _Inline(self.emit)
            if getattr(ex, "unbounded", False):
                self.jobs = len(self.pending)
            return ex
        return _Inline(self.emit) if self.jobs <= 1 else _Processes()

    def _on_signal(self, signum, frame):
        if self.signal is None:
            self.signal = signum
        if self.ex.inline:
            if self.ex.current is not None:  # stop the step in this process (it checkpoints)
                raise KeyboardInterrupt
        else:
            self.ex.stop()

    def _ready(self, key: Key) -> bool:
        r, p = self.pending[key]
        return all((r.seed, parent) not in self.pending for parent in p.step.parents)

    def _start_ready(self) -> None:
        # steps that need no training finish at once, which can make their children ready
        progress = True
        while progress:
            progress = False
            for key in [k for k in self.pending if self._ready(k) and k not in self.running]:
                r, p = self.pending[key]
                if p.reason in NO_TRAINING:
                    self._without_training(key, r, p)
                    progress = True
        for key in [k for k in self.pending if self._ready(k) and k not in self.running]:
            if len(self.running) >= max(self.jobs, 1):
                break
            r, p = self.pending[key]
            job = _job_for(self.cur, self.path, self.root, r, p, self.every, self.command)
            self.emit("start", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                                "reason": p.reason, "resume": job.resume,
                                "samples": _samples(p), "reused": job.reuse_label})
            r.store.started(p)
            self.running.add(key)
            self.ex.submit(key, job)

    def _without_training(self, key: Key, r: SeedRun, p: PlannedStep) -> None:
        """A kept version put back, or an unrecorded artifact recorded: in this process,
        which holds the run directory's lock and alone writes its index."""
        label = ("its kept version " if p.reason == "restored" else "its unrecorded "
                 "artifact ") + p.fingerprint[:12]
        self.emit("start", {"seed": r.seed, "step": p.step.id, "kind": p.step.kind,
                            "reason": p.reason, "resume": False, "samples": 0,
                            "reused": label})
        if p.reason == "restored":
            rec = r.store.restore(p.step.id, p.fingerprint)
        else:
            manifest = r.store.recoverable(p.step.id, p.step.kind, p.fingerprint)
            if manifest is None:  # it changed since the plan: train after all
                raise PlaidError(f"step {p.step.id!r} (seed {r.seed}): its artifact changed "
                                 "while the run started; run the same command again")
            rec = r.store.recover(p.step.id, manifest)
        self.pending.pop(key)
        self.emit("finish", {"seed": r.seed, "step": p.step.id, **{
            k: rec.get(k) for k in ("samples", "wall_time_s", "evaluation")},
            "reused_from": f"{p.reason} from {label}"})

    def _handle(self, kind: str, key: Key, payload) -> None:
        if kind == "progress":
            self.emit("progress", {"seed": key[0], "step": key[1], "row": payload})
            return
        if kind == "event":  # an executor's own news (Ray: a step's node, a lost node)
            self.emit(*payload)
            return
        self.running.discard(key)
        if kind == "done":
            r, p = self.pending.pop(key)
            r.store.finished(p.step.id, payload)
            self.emit("finish", {"seed": r.seed, "step": p.step.id, **payload})
        elif kind == "interrupted":
            self.stopped.append(key)
            if self.signal is None:
                # a trainer stopped by a signal this process did not see (SIGTERM in a
                # step, sequential mode): the same clean stop
                code = getattr(payload, "exit_code", 130)
                self.signal = signal.SIGTERM if code == 143 else signal.SIGINT
                self.ex.stop()
        elif self.failure is None:
            self.failure = payload
            self.ex.stop()  # the others checkpoint; a rerun resumes them
        else:
            self.stopped.append(key)

    def _raise_if_stopped(self) -> None:
        if self.failure is not None:
            raise self.failure
        if self.signal is None:
            return
        stopped = self.stopped
        exc = RunInterrupted(
            f"interrupted by {signal.Signals(self.signal).name}"
            + (f" in step{'s' if len(stopped) > 1 else ''} "
               + ", ".join(f"{s!r} (seed {seed})" for seed, s in stopped) if stopped else "")
            + "; running steps saved checkpoints and every finished step is kept. "
            f"Run `{self.command}` again to continue where it stopped."
        )
        exc.exit_code = 143 if self.signal == signal.SIGTERM else 130
        raise exc
