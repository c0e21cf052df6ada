"""Storing and reading artifact files, independently of what they hold: the content hash,
atomic writes, safe (``weights_only``) loading and the classification of refused files.

Nothing here knows about networks or manifests' fields (``artifact.py`` does); every
failure is an ``ArtifactError`` that names the file and says what to do.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
import pickletools
import re
import warnings
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import fileio
from ..errors import ArtifactError, EnvironmentFault


class ArtifactWriteFault(ArtifactError, EnvironmentFault):
    """A policy or checkpoint file the machine would not let plaid write (a full disk, a
    read-only or denied folder): an environment fault (exit code 4) that callers catching
    ArtifactError for a file also see; the earlier file is unchanged."""


class UnreadableArtifact(ArtifactError, EnvironmentFault):
    """A policy or checkpoint file the machine will not let plaid read (permissions):
    an ArtifactError for the callers that skip bad files, and an environment fault (exit
    code 4), not damage: it is never moved aside as a damaged checkpoint."""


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


def write_atomic(path: Path, payload: dict) -> None:
    """``torch.save`` to a temporary file beside ``path``, fsync, then rename over it
    (:func:`plaid_cli.fileio.atomic_write`).

    A crash or a full disk mid-write leaves the old file (if any) untouched and no partial
    file under the final name: readers see the old artifact or the new one, never half. A
    write the machine refuses (no space: torch reports it as a RuntimeError "file write
    failed"; a read-only or denied folder) is an EnvironmentFault naming ``path``.
    """
    try:
        fileio.atomic_write(Path(path), lambda f: torch.save(payload, f))
    except EnvironmentFault as e:
        raise ArtifactWriteFault(str(e)) from None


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


def _safe_global_names() -> set[str]:
    """The globals ``torch.load(weights_only=True)`` allows (torch's own allowlist and any
    added with ``torch.serialization.add_safe_globals``), as ``module.name``."""
    names: set[str] = set()
    try:  # torch's default allowlist; no public accessor exists for it
        from torch import _weights_only_unpickler as wou

        names |= set(wou._get_allowed_globals())
    except Exception:  # noqa: BLE001 - another torch version: fall back to the basics
        names |= {"collections.OrderedDict", "torch._utils._rebuild_tensor_v2",
                  "torch._utils._rebuild_parameter", "torch.Size", "torch.device"}
    for g in torch.serialization.get_safe_globals():  # public: the user-added ones
        obj, name = g if isinstance(g, tuple) else (g, None)
        names.add(name or f"{getattr(obj, '__module__', '')}.{getattr(obj, '__name__', '')}")
    return names


def unsafe_globals(path: Path, imported: list[str]) -> list[str]:
    """Of the globals a file's pickle imports, those ``weights_only`` loading refuses
    (what makes a file suspect; tensors' rebuild functions, storages and OrderedDict are
    harmless and not listed). ``?``: a global named by computed strings."""
    unsafe: set[str] = set()
    if zipfile.is_zipfile(path):
        try:  # torch's public check of a zip checkpoint, without unpickling it
            unsafe |= set(torch.serialization.get_unsafe_globals_in_checkpoint(path))
        except Exception:  # noqa: BLE001 - damaged: the opcode scan below decides
            pass
    safe = _safe_global_names()
    unsafe |= {g for g in imported if g not in safe and not re.fullmatch(
        r"torch(\.cuda)?\.\w+Storage", g)}
    return sorted(unsafe)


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
        raise UnreadableArtifact(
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
        unsafe = unsafe_globals(path, pickle_globals(path) or [])
        if unsafe:
            shown = ", ".join(unsafe[:5]) + (f" and {len(unsafe) - 5} more"
                                              if len(unsafe) > 5 else "")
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
