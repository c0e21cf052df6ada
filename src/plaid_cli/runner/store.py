"""The run store: one run directory per curriculum and seed, its index, its lock.

``<runs>/<curriculum>/<seed>/`` holds one artifact per step (``<step>.pt``, or
``<step>.json`` for an evaluation), the learn steps' metrics and checkpoints beside them,
``index.json`` and ``lock``. The index (format 1) is::

    {"format": 1, "curriculum": ..., "file": ..., "seed": ...,
     "steps": {<step id>: {"kind", "fingerprint", "params_fingerprint",
                           "parent_fingerprints", "parents", "tasks", "artifact",
                           "started", "finished", "sha256" (a policy's manifest hash),
                           "artifact_sha256" (the file's bytes), "samples",
                           "wall_time_s", "evaluation", "reused_from"}}}

A step is marked started before it runs and finished only after its artifact was renamed
into place; a finished step counts as cached only while its artifact is there and hashes
as recorded (records from before ``artifact_sha256`` are checked by the policy's manifest
hash). ``lock`` is held with an exclusive ``flock`` by the one ``plaid run`` working in the
directory; the OS releases it when that process dies, so a kill -9 leaves no stale lock.
"""

from __future__ import annotations

import json
import os
import socket
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ..curriculum.plan import PlannedStep, file_sha256
from ..errors import PlaidError

INDEX_FORMAT = 1


class RunLocked(PlaidError):
    """Another process holds the run directory's lock."""

    exit_code = 3


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _bad_index(path: Path, why: str) -> PlaidError:
    return PlaidError(f"{path} is not a plaid run index ({why}); move it away to start this "
                      "run afresh (its finished artifacts will be rebuilt)")


def read_index(path: Path) -> dict[str, Any]:
    """The index at ``path``, checked for shape; a clear error if it is not one."""
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise _bad_index(path, f"invalid JSON: {e.msg} at line {e.lineno}") from None
    except OSError as e:
        raise PlaidError(f"{path}: cannot read the run index ({e.strerror})") from None
    if not isinstance(data, dict) or not isinstance(data.get("steps"), dict):
        raise _bad_index(path, "no 'steps' mapping")
    fmt = data.get("format", 1)
    if not isinstance(fmt, int) or fmt > INDEX_FORMAT:
        raise _bad_index(path, f"format {fmt!r}; this plaid reads format {INDEX_FORMAT}")
    for sid, rec in data["steps"].items():
        if not isinstance(rec, dict):
            raise _bad_index(path, f"step {sid!r} is not a mapping")
        for key, typ in (("kind", str), ("fingerprint", str), ("artifact", str),
                         ("started", str), ("finished", str), ("sha256", str),
                         ("artifact_sha256", str)):
            if key in rec and rec[key] is not None and not isinstance(rec[key], typ):
                raise _bad_index(path, f"step {sid!r} field {key!r} is a "
                                 f"{type(rec[key]).__name__}, not a string")
    return data


class RunStore:
    """The index of one run directory (one curriculum, one seed), and its lock."""

    def __init__(self, run_dir: str | Path, lock_command: str | None = None):
        """Read the directory's index; with ``lock_command``, first take its lock for
        that command (RunLocked if another process holds it)."""
        self.dir = Path(run_dir)
        self.index_path = self.dir / "index.json"
        self.lock_path = self.dir / "lock"
        self.records: dict[str, dict[str, Any]] = {}
        self.meta: dict[str, Any] = {}
        self._lock_fd: int | None = None
        if lock_command is not None:
            self.lock(lock_command)
        try:
            if self.index_path.exists():
                data = read_index(self.index_path)
                self.records = {k: dict(v) for k, v in data["steps"].items()}
                self.meta = {k: v for k, v in data.items() if k not in ("steps", "format")}
        except BaseException:
            self.unlock()
            raise

    # -- records ---------------------------------------------------------------------
    def record(self, step_id: str) -> dict[str, Any] | None:
        return self.records.get(step_id)

    def artifact_path(self, step_id: str, kind: str) -> Path:
        return self.dir / f"{step_id}{'.json' if kind == 'evaluate' else '.pt'}"

    def save(self) -> None:
        write_json_atomic(self.index_path, {"format": INDEX_FORMAT, **self.meta,
                                            "steps": self.records})

    def started(self, p: PlannedStep) -> None:
        self.records[p.step.id] = {
            "kind": p.step.kind, "fingerprint": p.fingerprint,
            "params_fingerprint": p.params_fingerprint,
            "parent_fingerprints": dict(p.parent_fingerprints),
            "parents": list(p.step.parents), "tasks": list(p.step.tasks),
            "artifact": str(self.artifact_path(p.step.id, p.step.kind)),
            "started": now(),
        }
        self.save()

    def finished(self, step_id: str, summary: dict[str, Any]) -> None:
        rec = self.records[step_id]
        rec.update(summary)
        sha = file_sha256(self.artifact_file(step_id))
        if sha is not None:
            rec["artifact_sha256"] = sha
        rec["finished"] = now()
        self.save()

    def artifact_file(self, step_id: str) -> Path:
        """The step's artifact: as recorded, or beside the index (a recorded relative path
        is relative to where the run was started)."""
        rec = self.records.get(step_id) or {}
        own = self.artifact_path(step_id, rec.get("kind", ""))
        given = rec.get("artifact")
        if given and (Path(given).is_absolute() or Path(given).exists()):
            return Path(given)
        return own

    def verify(self, step_id: str) -> str | None:
        """None if the finished step's artifact is intact, else "artifact missing" or
        "artifact changed on disk" (the reasons :func:`~plaid_cli.curriculum.plan` gives)."""
        rec = self.records.get(step_id) or {}
        path = self.artifact_file(step_id)
        if not path.is_file():
            return "artifact missing"
        want = rec.get("artifact_sha256")
        if want:
            return None if file_sha256(path) == want else "artifact changed on disk"
        # a record from before artifact_sha256: a policy's manifest hash covers its contents
        if path.suffix == ".pt" and rec.get("sha256"):
            from ..errors import ArtifactError
            from ..policy import artifact

            try:
                ok = artifact.read_manifest(path)["sha256"] == rec["sha256"]
            except ArtifactError:
                ok = False
            return None if ok else "artifact changed on disk"
        if path.suffix == ".json":
            try:
                json.loads(path.read_text())
            except (OSError, ValueError):
                return "artifact changed on disk"
        return None

    def backfill_hashes(self) -> None:
        """Record ``artifact_sha256`` for verified finished steps that lack it (old
        indexes); only the lock holder writes."""
        changed = False
        for sid, rec in self.records.items():
            if rec.get("finished") and not rec.get("artifact_sha256") and \
                    self.verify(sid) is None:
                sha = file_sha256(self.artifact_file(sid))
                if sha:
                    rec["artifact_sha256"] = sha
                    changed = True
        if changed:
            self.save()

    # -- lock ------------------------------------------------------------------------
    def lock(self, command: str = "") -> None:
        """Take the directory's exclusive lock or raise :class:`RunLocked` at once."""
        import fcntl

        self.dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            h = self.holder() or {}
            raise RunLocked(
                f"{self.dir} is in use by another plaid run (pid {h.get('pid', '?')} on host "
                f"{h.get('host', '?')}, started {h.get('started', '?')}"
                + (f": {h['command']}" if h.get("command") else "")
                + "); one run at a time per run directory. Wait for it to finish, or stop "
                "it (Ctrl-C or kill; its steps resume) and run again."
            ) from None
        info = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                           "started": now(), "command": command})
        os.ftruncate(fd, 0)
        os.pwrite(fd, info.encode(), 0)
        self._lock_fd = fd

    def unlock(self) -> None:
        if self._lock_fd is not None:
            import fcntl

            os.ftruncate(self._lock_fd, 0)
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    def holder(self) -> dict[str, Any] | None:
        """Who holds the lock (pid, host, started, command), or None if nobody does."""
        import fcntl

        try:
            fd = os.open(self.lock_path, os.O_RDONLY)
        except OSError:
            return None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:  # held
                try:
                    info = json.loads(os.pread(fd, 4096, 0) or b"{}")
                except ValueError:
                    info = {}
                return info if isinstance(info, dict) else {}
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)


def resolve(ref: str, runs: str | Path = "models") -> Path:
    """The artifact of ``curriculum:step`` (seed 0) or ``curriculum:step@seed`` under
    ``runs``; raises PlaidError naming what is missing."""
    cur, _, step = ref.partition(":")
    seed = "0"
    if "@" in step:
        step, seed = step.rsplit("@", 1)
    if not cur or not step:
        raise PlaidError(f"{ref!r}: a run step is written curriculum:step or "
                         "curriculum:step@seed")
    d = Path(runs) / cur / seed
    if not (d / "index.json").exists():
        raise PlaidError(f"{ref!r}: no run of curriculum {cur!r} seed {seed} under {runs} "
                         f"(no {d / 'index.json'}); run it with `plaid run`")
    store = RunStore(d)
    rec = store.record(step)
    if rec is None:
        raise PlaidError(f"{ref!r}: the run {d} has no step {step!r}; its steps: "
                         f"{', '.join(store.records) or 'none'}")
    if not rec.get("finished"):
        raise PlaidError(f"{ref!r}: step {step!r} of {d} has not finished; run `plaid run` "
                         "again to finish it")
    return store.artifact_file(step)


def find_finished(runs_root: Path, fingerprint: str, exclude: Path | None = None
                  ) -> tuple[RunStore, str] | None:
    """A finished, verified step with this fingerprint in any run under ``runs_root``
    (``<runs>/<curriculum>/<seed>/index.json``), other than in ``exclude``."""
    root = Path(runs_root)
    if not root.is_dir():
        return None
    for idx in sorted(root.glob("*/*/index.json")):
        d = idx.parent
        if exclude is not None and d.resolve() == Path(exclude).resolve():
            continue
        try:
            store = RunStore(d)
        except PlaidError:
            continue  # another run's bad index is that run's problem
        for sid, rec in store.records.items():
            if rec.get("fingerprint") == fingerprint and rec.get("finished") and \
                    store.verify(sid) is None:
                return store, sid
    return None
