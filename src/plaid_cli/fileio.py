"""Writing files so that a reader never sees half of one: the one atomic-write helper.

Every writer of a file that a later command reads (policies, checkpoints, run indexes,
metrics rewritten on resume, reports, GIFs) goes through :func:`atomic_write`: the bytes
go to a temporary file in the same folder (``.<name>.<pid>.<random>.tmp``), are fsynced,
then renamed over the target, and the folder is fsynced. A crash, a kill or a full disk
leaves the old file (if any) untouched and no partial file under the target's name; the
temporary file is removed on failure, and one left by a ``kill -9`` is removed by
:func:`clean_stale_temps` the next time a writer holds that place. :func:`place_copy`
puts an existing file at a path the same way (a hard link renamed into place, or a copy
through :func:`atomic_write`).

Failures of the machine (no space, read-only file system, permission denied) become an
:class:`~plaid_cli.errors.EnvironmentFault` (exit code 4) naming the path and what to do.
"""

from __future__ import annotations

import errno
import json
import os
import re
import secrets
import shutil
import signal
import socket
import threading
import tempfile
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator, BinaryIO

from .errors import EnvironmentFault, PlaidError

TEMP_SUFFIX = ".tmp"


def _advice(e: BaseException) -> str:
    code = getattr(e, "errno", None)
    if code == errno.ENOSPC or "No space left" in str(e) or "file write failed" in str(e):
        return "the disk is full; free some space and run the same command again"
    if code in (errno.EROFS,):
        return "the file system is read-only; choose a writable place"
    if code in (errno.EACCES, errno.EPERM):
        return "permission denied; check the folder's permissions or choose another place"
    if code == errno.EISDIR:
        return "a folder has that name; give a file name"
    if code == errno.ENOTDIR:
        return "a part of the path is a file, not a folder"
    return "check the path, free disk space and permissions"


def fault(path: Path | str, action: str, e: BaseException) -> EnvironmentFault:
    """An EnvironmentFault for ``action`` ("write", "create the folder for", ...) on ``path``."""
    why = getattr(e, "strerror", None) or str(e) or type(e).__name__
    return EnvironmentFault(f"could not {action} {path}: {why}; {_advice(e)} (any earlier "
                            "file at that path was left unchanged)")


def fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (POSIX; folders cannot be opened on Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def ensure_folder(folder: Path, for_path: Path | None = None) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fault(folder, "create the folder" + (f" for {for_path}" if for_path else ""),
                    e) from None


_DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block ends, then deliver them as they came.

    A write must not be cut in the middle: a KeyboardInterrupt raised inside a library's
    writer callback (``torch.save`` calls the file's ``write`` from C++) comes out as a
    RuntimeError, which would read as a failed disk (exit 4) instead of an interrupt
    (exit 130). Off the main thread (where handlers cannot be set) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    old = {}
    try:
        for sig in _DEFERRED_SIGNALS:
            old[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    except ValueError:  # an interpreter without signal support here
        for sig, h in old.items():
            signal.signal(sig, h)
        yield
        return
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)  # the restored handler: KeyboardInterrupt, Terminated...


def atomic_write(path: Path | str, write: Callable[[BinaryIO], Any], mode: int = 0o644) -> None:
    """Write ``path`` atomically: ``write(f)`` fills a temporary binary file beside it,
    which is fsynced and renamed over ``path``. Any failure (an OSError, or a RuntimeError
    from a library's writer such as ``torch.save`` on a full disk) removes the temporary
    file and raises an EnvironmentFault; the previous file stays as it was. Ctrl-C and
    SIGTERM during the write are delivered when it has finished (:func:`signals_deferred`)."""
    with signals_deferred():
        _atomic_write(Path(path), write, mode)


def _atomic_write(path: Path, write: Callable[[BinaryIO], Any], mode: int) -> None:
    ensure_folder(path.parent, path)
    tmp_name: str | None = None
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                                         suffix=TEMP_SUFFIX, delete=False) as f:
            tmp_name = f.name
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp_name, mode)  # temp files are private; an artifact is for sharing
        os.replace(tmp_name, path)
        tmp_name = None
    except (OSError, RuntimeError) as e:
        raise fault(path, "write", e) from None
    finally:
        if tmp_name is not None:
            try:
                os.unlink(tmp_name)
            except OSError:
                pass
    fsync_folder(path.parent)


def write_bytes(path: Path | str, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def write_text(path: Path | str, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: Path | str, data: Any, **dumps_kwargs: Any) -> None:
    dumps_kwargs.setdefault("indent", 2)
    write_text(path, json.dumps(data, **dumps_kwargs))


def place_copy(src: Path | str, path: Path | str) -> None:
    """Put the file ``src`` at ``path`` atomically, ``src`` left as it is: a hard link made
    under a temporary name beside ``path`` (no bytes copied) and renamed over it, or,
    where the file system refuses links, a copy written by :func:`atomic_write`.

    A missing ``src`` raises FileNotFoundError (the caller says what moved it); any other
    failure an EnvironmentFault naming ``path``, whose earlier file is left unchanged."""
    src, path = Path(src), Path(path)
    ensure_folder(path.parent, path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")
    try:
        try:
            os.link(src, tmp)
        except FileNotFoundError:
            raise
        except OSError:  # a file system without hard links (or across devices): copy
            with open(src, "rb") as f_in:
                atomic_write(path, lambda f: shutil.copyfileobj(f_in, f))
            return
        os.replace(tmp, path)
        fsync_folder(path.parent)
    except FileNotFoundError:
        raise
    except OSError as e:
        raise fault(path, "write", e) from None
    finally:
        # also left by the rename when ``path`` already was this very file (two links of
        # one file: rename does nothing)
        try:
            os.unlink(tmp)
        except OSError:
            pass


def temp_files_for(folder: Path, name: str | None = None) -> list[Path]:
    """Temporary files of :func:`atomic_write` (and of earlier plaid versions) in
    ``folder``: all of them, or those of the target ``name``."""
    # of this target only: ``.<name>.[<pid>.]<random>[.reuse].tmp``, so that the temporary
    # files of ``a.pt.v2`` are not taken for those of ``a.pt``
    own = re.compile(r"^\." + re.escape(name) + r"\.(\d+\.)?\w+(\.reuse)?\.tmp$") if name else None
    try:
        return sorted(p for p in folder.iterdir() if p.name.startswith(".")
                      and p.name.endswith(TEMP_SUFFIX) and p.is_file()
                      and (own is None or own.match(p.name)))
    except OSError:
        return []


def clean_stale_temps(folder: Path, name: str | None = None) -> list[Path]:
    """Remove the temporary files a killed writer left in ``folder`` (for target ``name``,
    or all). Call it only while holding the lock of that place, so no live writer's file
    is removed. Returns what was removed."""
    removed = []
    for p in temp_files_for(Path(folder), name):
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


@contextmanager
def reading(path: Path | str, what: str = "file") -> Iterator[None]:
    """Turn an OSError while reading ``path`` into an EnvironmentFault naming it."""
    try:
        yield
    except OSError as e:
        raise EnvironmentFault(f"could not read the {what} {path}: "
                               f"{e.strerror or e}; check its permissions") from None


def check_writable(folder: Path | str, for_path: Path | str | None = None) -> None:
    """Make ``folder`` and check that a file can be created in it (a temporary one,
    removed at once, named like :func:`atomic_write`'s); an EnvironmentFault naming the
    folder if not. Call it before long work whose result goes there."""
    folder = Path(folder)
    ensure_folder(folder, Path(for_path) if for_path else None)
    name = Path(for_path).name if for_path else "probe"
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{name}.{os.getpid()}.",
                                         suffix=TEMP_SUFFIX):
            pass
    except OSError as e:
        what = f"write in the folder {folder}" + (f" (for {for_path})" if for_path else "")
        raise EnvironmentFault(f"could not {what}: {e.strerror or e}; {_advice(e)}") from None


# --------------------------------------------------------------------------- locks
class LockHeld(PlaidError):
    """Another process holds a lock plaid needs (exit code 3)."""

    exit_code = 3


def lock_path(path: Path | str) -> Path:
    """The lock file of an output ``path``: ``PATH.lock`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


class FileLock:
    """An exclusive, non-blocking ``flock`` on a lock file that records its holder (pid,
    host, started, command) for the error another process reports.

    The OS releases a flock when its process dies, so a ``kill -9`` leaves no stale lock
    (at most a stale lock *file*, which the next holder simply takes). ``remove``: delete
    the lock file on release; a process that opened it just before is told to retry by
    the inode check in :meth:`acquire`, so two holders can never coexist.
    """

    def __init__(self, path: Path | str, remove: bool = True):
        self.path = Path(path)
        self.remove = remove
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self, command: str = "") -> dict[str, Any] | None:
        """Take the lock: None if taken, else what the holder wrote (possibly ``{}``).
        An EnvironmentFault if the lock file cannot be made or locked at all."""
        import fcntl

        ensure_folder(self.path.parent, self.path)
        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise fault(self.path, "create the lock file", e) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                info = _read_holder(fd)
                os.close(fd)
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    return info
                raise fault(self.path, "lock", e) from None
            try:  # the file we locked must still be the one at the path (see remove)
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except OSError:
                same = False
            if not same:
                os.close(fd)
                continue
            info = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                    "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps(info).encode(), 0)
            except OSError:
                pass  # the lock holds without its note; another process then says "?"
            self._fd = fd
            return None
        raise EnvironmentFault(f"could not lock {self.path}: it keeps being replaced; "
                               "is another program removing it?")

    def release(self) -> None:
        if self._fd is None:
            return
        import fcntl

        fd, self._fd = self._fd, None
        try:
            if self.remove:
                self.path.unlink(missing_ok=True)
            else:
                os.ftruncate(fd, 0)
        except OSError:
            pass
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def holder(self) -> dict[str, Any] | None:
        """Who holds the lock (what they wrote), or None if nobody does."""
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                return _read_holder(fd)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)

    def __enter__(self) -> "FileLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> dict[str, Any]:
    try:
        info = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def describe_holder(info: dict[str, Any]) -> str:
    """``pid 123 on host h, started T: command`` from a lock file's note."""
    return (f"pid {info.get('pid', '?')} on host {info.get('host', '?')}, started "
            f"{info.get('started', '?')}" + (f": {info['command']}" if info.get("command")
                                            else ""))


@contextmanager
def output_lock(path: Path | str, command: str = "") -> Iterator[FileLock]:
    """Hold the one-writer lock of the output ``path`` (``PATH.lock``) while inside; a
    second writer of the same output gets :class:`LockHeld` (exit code 3) at once, naming
    the holder. ``plaid train`` / ``plaid distill`` hold it for the whole run (``train()``
    takes it); ``plaid inject`` should hold it around its write."""
    lock = FileLock(lock_path(path))
    info = lock.acquire(command)
    if info is not None:
        raise LockHeld(
            f"{path} is being written by another plaid process ({describe_holder(info)}); "
            "one writer per output. Wait for it to finish, stop it, or give another -o.")
    try:
        yield lock
    finally:
        lock.release()
