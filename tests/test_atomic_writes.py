"""One atomic write: every writer goes through plaid_cli.fileio (atomic_write and its
helpers, place_copy for a file put in place by a link); no module rolls its own."""

from __future__ import annotations

import errno
import os
import re
from pathlib import Path

import pytest

from plaid_cli import fileio, report
from plaid_cli.errors import EnvironmentFault

SRC = Path(__file__).resolve().parent.parent / "src" / "plaid_cli"
FIXTURE = Path(__file__).parent / "fixtures" / "report"


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(fileio.TEMP_SUFFIX))


def test_place_copy_links_into_place_and_leaves_no_temporary_file(tmp_path):
    src, dest = tmp_path / "a.pt", tmp_path / "out" / "b.pt"
    src.write_bytes(b"new")
    fileio.place_copy(src, dest)
    assert dest.read_bytes() == b"new" and os.path.samefile(src, dest)  # a link: no copy
    other = tmp_path / "c.pt"
    other.write_bytes(b"other")
    fileio.place_copy(other, dest)  # over an existing file
    assert dest.read_bytes() == b"other" and src.read_bytes() == b"new"
    fileio.place_copy(other, dest)  # already this very file: rename does nothing
    assert dest.read_bytes() == b"other"
    assert _temps(tmp_path) == [] and _temps(dest.parent) == []


def test_place_copy_of_a_missing_file_says_so_and_keeps_the_target(tmp_path):
    dest = tmp_path / "b.pt"
    dest.write_bytes(b"old")
    with pytest.raises(FileNotFoundError):
        fileio.place_copy(tmp_path / "gone.pt", dest)
    assert dest.read_bytes() == b"old" and _temps(tmp_path) == []


def test_place_copy_copies_atomically_where_links_are_refused(tmp_path, monkeypatch):
    src, dest = tmp_path / "a.pt", tmp_path / "b.pt"
    src.write_bytes(b"x" * 1000)
    dest.write_bytes(b"old")

    def no_links(a, b):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(os, "link", no_links)
    fileio.place_copy(src, dest)
    assert dest.read_bytes() == src.read_bytes() and not os.path.samefile(src, dest)

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    dest.write_bytes(b"old")
    monkeypatch.setattr(os, "fsync", no_space)  # the copy's write fails: a full disk
    with pytest.raises(EnvironmentFault, match="disk is full") as e:
        fileio.place_copy(src, dest)
    assert str(dest) in str(e.value)
    assert dest.read_bytes() == b"old" and _temps(tmp_path) == []


def test_a_link_the_folder_refuses_is_an_environment_fault(tmp_path, monkeypatch):
    src, dest = tmp_path / "a.pt", tmp_path / "b.pt"
    src.write_bytes(b"new")
    dest.write_bytes(b"old")

    def read_only(a, b):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(os, "replace", read_only)
    with pytest.raises(EnvironmentFault, match="read-only"):
        fileio.place_copy(src, dest)
    assert dest.read_bytes() == b"old" and _temps(tmp_path) == []


def test_the_report_plot_goes_through_the_atomic_writer(tmp_path, monkeypatch):
    runs = [report.load_run(d) for d in sorted(FIXTURE.glob("runs/*/*"))]
    png = tmp_path / "learning_curves.png"
    png.write_bytes(b"old")

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    with pytest.raises(EnvironmentFault):
        report.plot_curves(report._methods(runs), png)
    assert png.read_bytes() == b"old" and _temps(tmp_path) == []
    monkeypatch.undo()
    report.plot_curves(report._methods(runs), png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


#: what writing a file by hand looks like: a temporary file, a rename over a target, a
#: link into place, or a plain (non-atomic) write of a file's whole contents
HAND_ROLLED = re.compile(r"NamedTemporaryFile|mkstemp|os\.link\(|os\.rename\(|os\.replace\("
                         r"|(?<!fileio)\.write_bytes\(|(?<!fileio)\.write_text\("
                         r"|\.savefig\((?!f,)|torch\.save\((?!payload, f\))")
#: renames that move a file aside (not writes): the damaged checkpoint, a kept version
MOVES = {("learn/train.py", "os.replace(path, dest)"),
         ("runner/store.py", "os.replace(f, dest / f.name)")}


def test_no_module_but_fileio_rolls_its_own_atomic_write():
    found = []
    for f in sorted(SRC.rglob("*.py")):
        rel = f.relative_to(SRC).as_posix()
        if rel == "fileio.py":
            continue
        for n, line in enumerate(f.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if '"""' in line or code.strip().startswith(("``", "-")):
                continue
            for m in HAND_ROLLED.finditer(code):
                if not any(rel == r and snippet in code for r, snippet in MOVES):
                    found.append(f"{rel}:{n}: {line.strip()}")
    assert not found, "writes that bypass plaid_cli.fileio:\n" + "\n".join(found)
