"""Where commands may write: checked before any work starts.

The rules (README, "What plaid guarantees"):

- no command writes over one of its own inputs (a policy it reads, an expert, ``--from``);
- an existing file at an output path (a policy, an evaluation JSON, a GIF) is refused
  unless the user asks with ``--force``;
- derived outputs that plaid itself made in that place are refreshed: a report folder
  whose page ``plaid report`` wrote (it starts with :data:`REPORT_MARK`), the files of a
  run directory (kept by fingerprint, see :mod:`plaid_cli.runner.store`);
- names that say where to write inside a folder (``--name``, a curriculum's ``name:``) are
  plain names: no folders, no ``..``, not absolute.

Plain Python (no torch): the CLI calls these before importing the heavy parts.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterable

from .errors import ConfigError, PlaidError

#: the first line of every page ``plaid report`` writes (older pages start with the title)
REPORT_MARK = "<!-- made by plaid report -->"
_REPORT_TITLE = "# plaid report"

PLAIN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$")


def plain_name(name: str, what: str) -> str:
    """``name`` if it is a plain file or folder name, else a ConfigError naming ``what``."""
    if not PLAIN_NAME.match(name or ""):  # its first character is never "." or "/"
        raise ConfigError(
            f"{what} {name!r} is not a plain name: it must start with a letter or digit and "
            "hold only letters, digits and . _ + - (no folders, no '..', not absolute), at "
            "most 100 characters; it names a file inside the folder you gave")
    return name


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (also through links and ``..``)."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_output(path: Path, inputs: Iterable[Path] = (), force: bool = False,
                 flag: str = "-o") -> Path:
    """Refuse ``path`` as an output if it is a folder, one of ``inputs``, or an existing
    file (unless ``force``); make sure its folder can be made. Returns ``path``."""
    path = Path(path)
    for src in inputs:
        if same_file(path, Path(src)):
            raise PlaidError(f"{flag} {path} is also an input of this command ({src}); "
                             "writing it would destroy that input. Give another output path.")
    if path.is_dir():
        raise PlaidError(f"{flag} {path} is a folder; give a file path inside it "
                         f"(e.g. {path / 'out'}{path.suffix or ''})")
    if path.exists() and not force:
        raise PlaidError(f"{flag} {path} exists; plaid does not overwrite a file without "
                         "being asked. Give another path, or add --force to replace it.")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise PlaidError(f"{flag} {path}: {parent} is a file, not a folder")
            break
    return path


def is_report_page(page: Path) -> bool:
    """Whether ``page`` was written by ``plaid report`` (so it may be refreshed)."""
    try:
        with open(page, encoding="utf-8", errors="replace") as f:
            head = f.readline().strip()
    except OSError:
        return False
    return head in (REPORT_MARK, _REPORT_TITLE)


def check_report(folder: Path, name: str, force: bool = False, flag: str = "-o") -> Path:
    """The page ``folder/name`` a report may write: ``name`` a plain name, ``folder`` not a
    file, and an existing page only if plaid made it (or ``force``)."""
    plain_name(name, "--name")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise PlaidError(f"{flag} {folder} is a file; a report is a folder (its page, "
                         "plots and GIFs). Give a folder path.")
    page = folder / name
    if page.is_dir():
        raise PlaidError(f"{page} is a folder; give another --name")
    if page.exists() and not force and not is_report_page(page):
        raise PlaidError(f"{page} exists and was not written by plaid report; plaid does "
                         "not overwrite it without being asked. Give another --name or "
                         f"{flag}, or add --force to replace it.")
    return page
