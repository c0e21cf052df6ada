"""The run store: one run directory per curriculum and seed, its index, its lock.

``<runs>/<curriculum>/<seed>/`` holds one artifact per step (``<step>.pt``, or
``<step>.json`` for an evaluation), the learn steps' metrics and checkpoints beside them,
``index.json``, ``lock`` and ``versions/``. The index (format 2) is::

    {"format": 2, "curriculum": ..., "file": ..., "seed": ...,
     "steps": {<step id>: {"kind", "fingerprint", "params_fingerprint",
                           "parent_fingerprints", "parents", "tasks", "artifact",
                           "started", "finished", "sha256" (a policy's manifest hash),
                           "artifact_sha256" (the file's bytes), "samples",
                           "wall_time_s", "evaluation", "reused_from"}},
     "versions": {<step id>: {<fingerprint>: <a finished record like the above>}}}

**Paths are relative to the run directory** (``"artifact": "learn-flat.pt"``), so a copied
or moved run directory works on its own; format-1 indexes recorded them from where the run
was started (``models/plaid/0/learn-flat.pt``) and are migrated on read (an artifact always
lives in its run directory), their fingerprints untouched.

**A finished result is never destroyed.** When a step runs again with another fingerprint
(other settings, ``--budget``, ``--set``), its finished version (artifact, metrics and
record) first moves to ``versions/<step>/<fingerprint[:16]>/`` and into the index's
``versions``; running the earlier settings again finds that version (``restored``: its
files move back, verified by sha256, nothing is retrained). A step that reruns with its
own fingerprint (a parent was retrained, its artifact having gone) keeps its finished
version too, as ``<fingerprint>@<sha256[:12]>`` (listed, never restored by fingerprint).
``plaid prune`` removes kept versions, never the current one.

A step is marked started before it runs and finished only after its artifact was renamed
into place; a finished step counts as cached only while its artifact is there and hashes
as recorded (records from before ``artifact_sha256`` are checked by the policy's manifest
hash). A policy that was renamed into place but never recorded (a kill between the two)
is ``recovered`` from its manifest when its lineage names this step's fingerprint.

``lock`` is held with an exclusive ``flock`` by the one ``plaid run`` working in the
directory; the OS releases it when that process dies, so a kill -9 leaves no stale lock.
The holder removes temporary files that a killed writer left in the directory.
"""

from __future__ import annotations

import json
import os
import shutil
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .. import fileio
from ..curriculum.plan import PlannedStep, file_sha256
from ..errors import EnvironmentFault, PlaidError

INDEX_FORMAT = 2
VERSIONS = "versions"


class RunLocked(fileio.LockHeld):
    """Another process holds the run directory's lock (exit code 3)."""


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _bad_index(path: Path, why: str) -> PlaidError:
    return PlaidError(f"{path} is not a plaid run index ({why}); move it away to start this "
                      "run afresh (its finished artifacts will be rebuilt)")


#: the fields of a step record and the types they must have (None is allowed too)
_FIELDS: dict[str, type | tuple[type, ...]] = {
    "kind": str, "fingerprint": str, "artifact": str, "started": str, "finished": str,
    "sha256": str, "artifact_sha256": str, "samples": int, "wall_time_s": (int, float),
    "evaluation": dict, "reused_from": str, "parents": list, "tasks": list,
    "parent_fingerprints": dict, "params_fingerprint": str,
}


def _check_record(path: Path, where: str, rec: Any) -> None:
    if not isinstance(rec, dict):
        raise _bad_index(path, f"{where} is not a mapping")
    for key, typ in _FIELDS.items():
        val = rec.get(key)
        if val is None:
            continue
        if isinstance(val, bool) or not isinstance(val, typ):
            want = " or ".join(t.__name__ for t in (typ if isinstance(typ, tuple) else (typ,)))
            raise _bad_index(path, f"{where} field {key!r} is a {type(val).__name__} "
                             f"({val!r:.40}), not a {want}")


def read_index(path: Path) -> dict[str, Any]:
    """The index at ``path``, checked for shape and field types, migrated to the current
    format (paths relative to the run directory); a clear error if it is not one."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise EnvironmentFault(f"{path}: cannot read the run index ({e.strerror}); check "
                               "its permissions") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise _bad_index(path, f"not UTF-8 text: byte {e.start}") from None
    except json.JSONDecodeError as e:
        raise _bad_index(path, f"invalid JSON: {e.msg} at line {e.lineno}") from None
    if not isinstance(data, dict) or not isinstance(data.get("steps"), dict):
        raise _bad_index(path, "no 'steps' mapping")
    fmt = data.get("format", 1)
    if not isinstance(fmt, int) or isinstance(fmt, bool) or fmt > INDEX_FORMAT:
        raise _bad_index(path, f"format {fmt!r}; this plaid reads formats up to "
                         f"{INDEX_FORMAT} (a newer plaid wrote it? upgrade plaid)")
    for sid, rec in data["steps"].items():
        _check_record(path, f"step {sid!r}", rec)
    versions = data.get("versions", {})
    if not isinstance(versions, dict):
        raise _bad_index(path, "'versions' is not a mapping")
    for sid, kept in versions.items():
        if not isinstance(kept, dict):
            raise _bad_index(path, f"versions of step {sid!r} are not a mapping")
        for fp, rec in kept.items():
            _check_record(path, f"kept version {fp[:16]!r} of step {sid!r}", rec)
    for sid, rec in data["steps"].items():
        rec["artifact"] = _relative_artifact(rec.get("artifact"), sid, rec.get("kind", ""))
    data["versions"] = versions
    data["format"] = INDEX_FORMAT
    return data


def _own_name(step_id: str, kind: str) -> str:
    return f"{step_id}{'.json' if kind == 'evaluate' else '.pt'}"


def _relative_artifact(given: Any, step_id: str, kind: str) -> str:
    """A record's artifact path, relative to its run directory. Format 1 recorded it from
    the directory the run was started in (``models/plaid/0/learn-flat.pt``); the artifact
    itself always lives in its run directory, so such a path becomes its file name."""
    own = _own_name(step_id, kind)
    if not isinstance(given, str) or not given:
        return own
    p = Path(given)
    if not p.is_absolute() and ".." not in p.parts and p.parts[:1] == (VERSIONS,):
        return p.as_posix()
    return p.name if p.name else own


def _side_files(artifact: Path) -> list[Path]:
    """The files that belong to a step's artifact: its metrics (learn, distill)."""
    stem = artifact.name[: -len(".pt")] if artifact.name.endswith(".pt") else None
    if stem is None:
        return []
    return [artifact.with_name(stem + ".metrics.jsonl"), artifact.with_name(stem + ".metrics.csv")]


class RunStore:
    """The index of one run directory (one curriculum, one seed), its kept versions and
    its lock."""

    def __init__(self, run_dir: str | Path, lock_command: str | None = None):
        """Read the directory's index; with ``lock_command``, first take its lock for
        that command (RunLocked if another process holds it) and clean up what a killed
        writer left (temporary files)."""
        self.dir = Path(run_dir)
        self.index_path = self.dir / "index.json"
        self.lock_path = self.dir / "lock"
        self.records: dict[str, dict[str, Any]] = {}
        self.versions: dict[str, dict[str, dict[str, Any]]] = {}
        self.meta: dict[str, Any] = {}
        self._lock: fileio.FileLock | None = None
        if lock_command is not None:
            self.lock(lock_command)
        try:
            if self.index_path.exists():
                data = read_index(self.index_path)
                self.records = {k: dict(v) for k, v in data["steps"].items()}
                self.versions = {k: {fp: dict(r) for fp, r in v.items()}
                                 for k, v in data["versions"].items()}
                self.meta = {k: v for k, v in data.items()
                             if k not in ("steps", "format", "versions")}
            if lock_command is not None:
                fileio.clean_stale_temps(self.dir)
        except BaseException:
            self.unlock()
            raise

    # -- records ---------------------------------------------------------------------
    def record(self, step_id: str) -> dict[str, Any] | None:
        return self.records.get(step_id)

    def artifact_path(self, step_id: str, kind: str) -> Path:
        return self.dir / _own_name(step_id, kind)

    def save(self) -> None:
        data: dict[str, Any] = {"format": INDEX_FORMAT, **self.meta, "steps": self.records}
        if any(self.versions.values()):
            data["versions"] = {k: v for k, v in self.versions.items() if v}
        fileio.write_json(self.index_path, data)

    def started(self, p: PlannedStep) -> None:
        """Record that ``p`` starts; a finished version of it with another fingerprint is
        kept first (see :meth:`keep`)."""
        sid = p.step.id
        old = self.records.get(sid)
        if old and old.get("finished"):
            if old.get("fingerprint") != p.fingerprint:
                self.keep(sid)
            else:  # the same settings, retrained because a parent was: kept too, under
                # its own bytes' name (never restored by fingerprint, listed and prunable)
                self.keep(sid, same_settings=True)
        self.records[sid] = {
            "kind": p.step.kind, "fingerprint": p.fingerprint,
            "params_fingerprint": p.params_fingerprint,
            "parent_fingerprints": dict(p.parent_fingerprints),
            "parents": list(p.step.parents), "tasks": list(p.step.tasks),
            "artifact": _own_name(sid, p.step.kind),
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

    def artifact_file(self, step_id: str, rec: dict[str, Any] | None = None) -> Path:
        """The step's artifact (or that of ``rec``, a kept version): in the run directory,
        where its record says."""
        rec = rec if rec is not None else (self.records.get(step_id) or {})
        return self.dir / _relative_artifact(rec.get("artifact"), step_id,
                                             rec.get("kind", ""))

    def verify(self, step_id: str, rec: dict[str, Any] | None = None) -> str | None:
        """None if the finished step's artifact (or kept version ``rec``'s) is intact, else
        "artifact missing" or "artifact changed on disk" (the reasons
        :func:`~plaid_cli.curriculum.plan` gives)."""
        rec = rec if rec is not None else (self.records.get(step_id) or {})
        path = self.artifact_file(step_id, rec)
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

    # -- kept versions ---------------------------------------------------------------
    def finished_records(self):
        """Every finished record of the directory, current and kept: (step id,
        fingerprint, record) in the index's order."""
        for sid, rec in self.records.items():
            if rec.get("finished"):
                yield sid, rec.get("fingerprint"), rec
        for sid, kept in self.versions.items():
            for fp, rec in kept.items():
                yield sid, fp, rec

    def kept(self, step_id: str, fingerprint: str) -> dict[str, Any] | None:
        """The kept version of ``step_id`` with ``fingerprint``, if its files are intact."""
        rec = self.versions.get(step_id, {}).get(fingerprint)
        if rec is None or self.verify(step_id, rec) is not None:
            return None
        return rec

    def keep(self, step_id: str, same_settings: bool = False) -> Path | None:
        """Move the step's finished version (artifact, metrics, record) aside into
        ``versions/<step>/<fingerprint[:16]>/``; None if there was nothing intact to keep.
        ``same_settings``: the step reruns with its fingerprint (a parent was retrained),
        so the version is kept as ``<fingerprint>@<sha256[:12]>`` in
        ``versions/<step>/<fingerprint[:16]>-<sha256[:12]>/``, apart from the new one.

        Crash-safe in this order: the index first names the version at its new place,
        then the files move (metrics first, the artifact last); a kill in between leaves
        either the current record valid or the kept one, never neither."""
        rec = self.records.get(step_id)
        if not rec or not rec.get("finished") or self.verify(step_id) is not None:
            return None
        fp = str(rec.get("fingerprint"))
        src = self.artifact_file(step_id)
        key, folder = fp, fp[:16]
        if same_settings:
            sha = str(rec.get("artifact_sha256") or file_sha256(src) or "")[:12]
            key, folder = f"{fp}@{sha}", f"{fp[:16]}-{sha}"
        dest = self.dir / VERSIONS / step_id / folder
        fileio.ensure_folder(dest)
        kept = dict(rec, artifact=f"{VERSIONS}/{step_id}/{folder}/{src.name}")
        self.versions.setdefault(step_id, {})[key] = kept
        self.save()
        self._move([*_side_files(src), src], dest)
        return dest / src.name

    def restore(self, step_id: str, fingerprint: str) -> dict[str, Any]:
        """Put the kept version with ``fingerprint`` back in place (the current finished
        version is kept first); returns its record."""
        rec = self.kept(step_id, fingerprint)
        if rec is None:
            raise PlaidError(f"{self.dir}: step {step_id!r} has no intact kept version "
                             f"{fingerprint[:16]}")
        cur = self.records.get(step_id)
        if cur and cur.get("finished") and cur.get("fingerprint") != fingerprint:
            self.keep(step_id)
        src = self.artifact_file(step_id, rec)
        self._move([*_side_files(src), src], self.dir)
        self.records[step_id] = dict(rec, artifact=src.name, restored=now())
        del self.versions[step_id][fingerprint]
        self.save()
        try:  # the emptied version folder
            src.parent.rmdir()
            src.parent.parent.rmdir()
        except OSError:
            pass
        return self.records[step_id]

    def recoverable(self, step_id: str, kind: str, fingerprint: str) -> dict[str, Any] | None:
        """A policy at the step's place that this step's fingerprint made but the index
        never recorded as finished (a kill between the artifact's rename and the index's):
        its manifest (content hash verified), else None."""
        if kind == "evaluate":
            return None
        path = self.artifact_path(step_id, kind)
        if not path.is_file():
            return None
        from ..errors import ArtifactError
        from ..policy import artifact

        try:
            m = artifact.read_manifest(path)
        except ArtifactError:
            return None
        lin = m.get("lineage") or {}
        if lin.get("fingerprint") != fingerprint or lin.get("step") != step_id:
            return None
        return m

    def recover(self, step_id: str, manifest: dict[str, Any]) -> dict[str, Any]:
        """Record a :meth:`recoverable` artifact as the step's finished version."""
        summary = {k: manifest[k] for k in ("sha256", "samples", "wall_time_s") if k in manifest}
        summary["evaluation"] = manifest.get("evaluation") or {}
        summary["recovered"] = now()
        self.finished(step_id, summary)
        return self.records[step_id]

    def prune(self, step_ids: list[str] | None = None, dry_run: bool = False) -> list[Path]:
        """Remove kept versions (of ``step_ids``, or all); never the current ones. Returns
        the folders removed (or that would be, ``dry_run``)."""
        gone, dropped = [], False
        root = (self.dir / VERSIONS).resolve()
        for sid in list(self.versions):
            if step_ids is not None and sid not in step_ids:
                continue
            for fp in list(self.versions[sid]):
                folder = self.artifact_file(sid, self.versions[sid][fp]).parent
                # only ever a folder inside versions/ (a hand-edited record could name the
                # run directory itself): otherwise the record goes, its files stay
                if folder.resolve().parent.parent == root:
                    gone.append(folder)
                if not dry_run:
                    del self.versions[sid][fp]
                    dropped = True
        if not dry_run and dropped:
            self.save()  # the index first: a kill leaves orphaned files, never dangling records
            for folder in gone:
                shutil.rmtree(folder, ignore_errors=True)
            for sid in {f.parent.name for f in gone}:
                try:
                    (self.dir / VERSIONS / sid).rmdir()
                except OSError:
                    pass
            try:
                (self.dir / VERSIONS).rmdir()
            except OSError:
                pass
        return gone

    @staticmethod
    def _move(files: list[Path], dest: Path) -> None:
        for f in files:
            if f.exists():
                try:
                    os.replace(f, dest / f.name)
                except OSError as e:
                    raise fileio.fault(f, f"move into {dest}", e) from None

    # -- lock ------------------------------------------------------------------------
    def lock(self, command: str = "") -> None:
        """Take the directory's exclusive lock or raise :class:`RunLocked` at once."""
        lock = fileio.FileLock(self.lock_path, remove=False)
        info = lock.acquire(command)
        if info is not None:
            raise RunLocked(
                f"{self.dir} is in use by another plaid run ({fileio.describe_holder(info)}); "
                "one run at a time per run directory. Wait for it to finish, or stop "
                "it (Ctrl-C or kill; its steps resume) and run again.")
        self._lock = lock

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def holder(self) -> dict[str, Any] | None:
        """Who holds the lock (pid, host, started, command), or None if nobody does."""
        return fileio.FileLock(self.lock_path, remove=False).holder()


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
                  ) -> tuple[RunStore, str, dict[str, Any]] | None:
    """A finished, verified step with this fingerprint in any run under ``runs_root``
    (``<runs>/<curriculum>/<seed>/index.json``), current or kept, other than in
    ``exclude``: (its store, step id, record).

    Safe beside other runs writing under the same root: an index is replaced atomically,
    so it reads whole or not at all, and a record counts only once its artifact hashes as
    recorded (a half-written or moving file does not)."""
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
        for sid, fp, rec in store.finished_records():
            if fp == fingerprint and store.verify(sid, rec) is None:
                return store, sid, rec
    return None
