"""Where a policy file came from: the library versions and plaid's own commit.

Every manifest written by this plaid holds a ``provenance`` section (older files have
none: readers use ``manifest.get("provenance")``)::

    {"python": "3.11.9", "plaid": "0.2.0", "torch": "2.13.0+cpu", "numpy": "2.4.6",
     "mujoco": "4.0.1",
     "commit": "f98bf1f…" | null,     # plaid's git commit, when it runs from its checkout
     "dirty": true | false | null,    # that checkout has uncommitted changes
     "src_dirty": true | false | null}  # ... under src/ (the code that ran)

The git fields are read only when plaid runs from its own source checkout (the package
is ``<root>/src/plaid_cli`` and ``<root>`` holds a ``.git``), never from an installed
copy or from a repository that merely contains the virtual environment. They are null
when git is missing, slow (each call is given :data:`GIT_TIMEOUT_S` seconds) or fails:
a save never fails for provenance's sake. Untracked files count as changes (a new
module under src/ changes what runs); ignored files do not.

The section is computed once per process (what was checked out when the first file was
saved is what this process imported) and is part of the manifest's content hash, like
every manifest field. It plays no part in fingerprints: those hash a step's settings
and its input files' bytes, so committed runs stay cached.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from .. import __version__

#: seconds one git call may take before its fields are recorded as null
GIT_TIMEOUT_S = 2.0
#: the libraries whose versions a manifest records (module name = distribution name)
LIBRARIES = ("torch", "numpy", "mujoco")
#: the keys of the section, in order
KEYS = ("python", "plaid", *LIBRARIES, "commit", "dirty", "src_dirty")


def _library_version(name: str) -> str | None:
    """The version of an imported module (its ``__version__``), else the installed one."""
    module = sys.modules.get(name)
    version = getattr(module, "__version__", None)
    if isinstance(version, str):
        return version
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def source_root(package_dir: Path | None = None) -> Path | None:
    """The root of plaid's own git checkout this package runs from, or None (installed,
    or not under git)."""
    pkg = Path(package_dir) if package_dir is not None else Path(__file__).resolve().parent.parent
    if pkg.parent.name != "src":
        return None
    root = pkg.parent.parent
    # .git is a folder in a clone and a file in a worktree
    return root if (root / ".git").exists() and (root / "pyproject.toml").is_file() else None


def git_state(root: Path, timeout: float = GIT_TIMEOUT_S) -> dict[str, Any]:
    """``commit``, ``dirty`` and ``src_dirty`` of the checkout at ``root``, from one
    ``git status --porcelain=v2 --branch``; all None if git is missing, slow or fails."""
    unknown: dict[str, Any] = {"commit": None, "dirty": None, "src_dirty": None}
    # no optional locks: a status never writes the index (so it cannot wait on, or
    # disturb, another git process); no prompt can ever wait for input
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0", "GIT_TERMINAL_PROMPT": "0"}
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain=v2", "--branch", "-z"],
            stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout, env=env,
            check=False)
    except (OSError, subprocess.SubprocessError, ValueError):
        return unknown
    if done.returncode != 0:
        return unknown
    commit, paths = None, []
    entries = done.stdout.decode("utf-8", "replace").split("\0")
    i = 0
    while i < len(entries):
        entry = entries[i]
        i += 1
        if entry.startswith("# branch.oid "):
            oid = entry.split(" ", 2)[2].strip()
            commit = oid if oid != "(initial)" else None
        elif entry[:2] in ("1 ", "u "):
            paths.append(entry.split(" ", 8 if entry[0] == "1" else 10)[-1])
        elif entry[:2] == "2 ":  # a rename: its new path here, the old one next
            paths.append(entry.split(" ", 9)[-1])
            if i < len(entries):
                paths.append(entries[i])
                i += 1
        elif entry[:2] == "? ":
            paths.append(entry[2:])
    return {"commit": commit, "dirty": bool(paths),
            "src_dirty": any(p == "src" or p.startswith("src/") for p in paths)}


def collect(root: Path | None = None, timeout: float = GIT_TIMEOUT_S) -> dict[str, Any]:
    """The provenance section now (not cached); ``root``: the checkout to read (default:
    :func:`source_root`)."""
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "plaid": __version__,
        **{name: _library_version(name) for name in LIBRARIES},
    }
    root = source_root() if root is None else root
    info.update(git_state(root, timeout) if root is not None else
                {"commit": None, "dirty": None, "src_dirty": None})
    return info


@functools.cache
def _cached() -> tuple[tuple[str, Any], ...]:
    return tuple(collect().items())


def provenance() -> dict[str, Any]:
    """This process's provenance section (computed at the first call, then reused)."""
    return dict(_cached())

