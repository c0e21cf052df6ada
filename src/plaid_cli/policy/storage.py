"""Storing and reading artifact files, independently of what they hold: the content hash,
atomic writes, safe (``weights_only``) loading and the classification of refused files.

Nothing here knows about networks or manifests' fields (``artifact.py`` does); every
failure is an ``ArtifactError`` that names the file and says what to do.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import pickletools
import tempfile
import warnings
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ArtifactError


# --------------------------------------------------------------------------- hashing
def jsonable(value: Any) -> Any:
    """``json.dumps`` default: numpy scalars/arrays (common in figures) as plain python."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON-compatible")


def _canonical_json(manifest: Mapping[str, Any]) -> str:
    body = {k: v for k, v in manifest.items() if k != "sha256"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), default=jsonable)


def _tensor_bytes(t: torch.Tensor) -> bytes:
    # A uint8 view gives exactly numpy's ``tobytes()`` (C order, native byte order) but
    # also works for dtypes numpy lacks (bfloat16).
    flat = t.detach().contiguous().cpu().reshape(-1)
    return flat.view(torch.uint8).numpy().tobytes()


def content_hash(manifest: Mapping[str, Any], state_dict: Mapping[str, torch.Tensor]) -> str:
    """sha256 (hex) of a manifest and state_dict; the manifest's ``sha256`` key is ignored.

    Serialisation, each item prefixed by its length as 8 big-endian bytes so that no two
    different contents share a byte stream: the manifest as
    ``json.dumps(sort_keys=True, separators=(",", ":"))``; then, for each state_dict key in
    sorted order, the key, ``str(dtype)``, the shape as JSON and the tensor's raw bytes.
    """
    h = hashlib.sha256()

    def feed(data: bytes) -> None:
        h.update(len(data).to_bytes(8, "big"))
        h.update(data)

    feed(_canonical_json(manifest).encode())
    for key in sorted(state_dict):
        t = state_dict[key]
        feed(key.encode())
        feed(str(t.dtype).encode())
        feed(json.dumps(list(t.shape)).encode())
        feed(_tensor_bytes(t))
    return h.hexdigest()


def short_hash(manifest: Mapping[str, Any]) -> str:
    """The first 12 hex digits of the manifest's content hash (how plaid names policies)."""
    return str(manifest.get("sha256", ""))[:12]


# --------------------------------------------------------------------------- writing
def check_plain(value: Any, where: str) -> None:
    """Raise TypeError unless ``value`` is something ``weights_only`` loading accepts."""
    if value is None or isinstance(
        value, (bool, int, float, complex, str, bytes, torch.Tensor, torch.Size,
                torch.dtype, torch.device)
    ):
        return
    if isinstance(value, (dict, OrderedDict)):
        for k, v in value.items():
            if not isinstance(k, (str, int, float, bool, type(None), tuple)):
                raise TypeError(f"{where}: key {k!r} is a {type(k).__name__}")
            check_plain(v, f"{where}[{k!r}]")
        return
    if isinstance(value, (list, tuple, set, frozenset)):
        for i, v in enumerate(value):
            check_plain(v, f"{where}[{i}]")
        return
    raise TypeError(
        f"{where} is a {type(value).__module__}.{type(value).__name__}; artifacts hold only "
        "tensors and plain python (numbers, strings, lists, dicts) so they load safely"
    )


def _fsync_folder(folder: Path) -> None:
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


def write_atomic(path: Path, payload: dict) -> None:
    """torch.save to a temp file beside ``path``, fsync, then rename over it.

    A crash or a full disk mid-write leaves the old file (if any) untouched and no partial
    file under the final name: readers see the old artifact or the new one, never half.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ArtifactError(
            f"could not create the folder {path.parent} for {path}: {e.strerror or e}; "
            "check the path and its permissions"
        ) from e
    tmp_name: str | None = None
    try:
        with tempfile.NamedTemporaryFile(
            dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False
        ) as f:
            tmp_name = f.name
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp_name, 0o644)  # temp files are private; an artifact is for sharing
        os.replace(tmp_name, path)
        tmp_name = None
    except OSError as e:
        raise ArtifactError(
            f"could not write {path}: {e.strerror or e}; check free disk space and "
            "permissions (any earlier file at that path was left unchanged)"
        ) from e
    finally:
        if tmp_name is not None:
            try:
                os.unlink(tmp_name)
            except FileNotFoundError:
                pass
    _fsync_folder(path.parent)


# --------------------------------------------------------------------------- reading
def _pickle_bytes(path: Path) -> bytes | None:
    """The pickle of a torch zip file (its ``data.pkl``), or the whole file otherwise."""
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if n.endswith("data.pkl")]
                return z.read(names[0]) if names else None
        return path.read_bytes()
    except (OSError, zipfile.BadZipFile, RuntimeError, ValueError):
        return None


def pickle_globals(path: Path) -> list[str] | None:
    """Globals a *well-formed* pickle in ``path`` imports, found without running it.

    Returns None when no complete pickle importing a global is found (corrupt, truncated
    or random bytes).
    torch's weights_only errors do not tell a malicious file from random bytes (both can
    be "Unsupported operand"), so the file is classified here with ``pickletools``,
    which only parses opcodes and never imports or calls anything.
    """
    data = _pickle_bytes(path)
    if data is None:
        return None
    stream = io.BytesIO(data)
    found: list[str] = []
    # A legacy (non-zip) torch file is several pickles in a row, then raw storage bytes;
    # a plain pickle is one. Only globals of pickles parsed through STOP count, so that
    # random bytes that happen to start like a GLOBAL opcode are still "corrupt".
    while stream.tell() < len(data) and len(found) < 100:
        current: list[str] = []
        strings: list[str] = []  # recent string pushes, the operands of STACK_GLOBAL
        try:
            for op, arg, _pos in pickletools.genops(stream):
                if op.name in ("GLOBAL", "INST"):
                    current.append(str(arg).replace(" ", "."))
                elif op.name == "STACK_GLOBAL":
                    current.append(".".join(strings) if len(strings) == 2 else "?")
                elif isinstance(arg, str):
                    strings = (strings + [arg])[-2:]
        except Exception:  # noqa: BLE001 - any parse failure ends the well-formed part
            break
        found += current
    return found or None


def _open(path: Path):
    """``path`` opened for reading, or an ArtifactError saying why it cannot be."""
    if not path.exists():
        raise ArtifactError(
            f"{path}: no such file; check the path (policy files end in .pt; "
            "`plaid models list` shows the ones plaid knows)"
        )
    if not path.is_file():
        raise ArtifactError(f"{path} is not a file (a folder?); give the path of a .pt file")
    try:
        # opened here so that an OSError from torch later means a damaged file (torch
        # reports a truncated zip as EINVAL), not an unreadable one
        return open(path, "rb")
    except OSError as e:
        raise ArtifactError(
            f"could not read {path}: {e.strerror or e}; check its permissions"
        ) from e


def load_raw(path: Path) -> Any:
    """``torch.load(weights_only=True)`` with every failure turned into an ArtifactError."""
    f = _open(path)
    try:
        with f, warnings.catch_warnings():
            # torch warns about pickle protocols of foreign files; the error says enough
            warnings.simplefilter("ignore")
            return torch.load(f, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        imported = pickle_globals(path)
        if imported:
            shown = ", ".join(sorted(set(imported))[:5])
            raise ArtifactError(
                f"{path}: refused to load: it contains Python objects other than tensors "
                f"({shown}); it may be malicious; nothing in it was run. Use only policy "
                "files written by plaid from sources you trust."
            ) from e
        raise ArtifactError(
            f"{path} is corrupt or truncated (it is not a readable torch file); "
            "re-copy or re-create it"
        ) from e
    except Exception as e:  # noqa: BLE001 - torch raises many types for damaged files
        raise ArtifactError(
            f"{path} is corrupt or truncated ({type(e).__name__} while reading it); "
            "re-copy or re-create it"
        ) from e
