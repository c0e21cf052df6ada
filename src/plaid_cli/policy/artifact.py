"""Policy and checkpoint files: one ``.pt`` per policy, safe to load from anyone.

A file is a ``torch.save``d plain dict::

    {"plaid_artifact": FORMAT_VERSION,        # int; refused when newer than this plaid
     "kind": "policy" | "checkpoint",
     "manifest": "<JSON string>",             # see save_policy
     "state_dict": {name: tensor},            # ActorCritic.state_dict(), incl. norm.mean/var
     "extra": {name: tensor | plain python}}  # checkpoints: optimizer state etc.

It holds only types ``torch.load(weights_only=True)`` accepts and is *always* read that
way (DESIGN.md "Policy artifacts"): a file from the internet cannot run code here. Every
failure (missing, truncated, foreign, malicious, too new, tampered, made for another
observation layout) is an ``ArtifactError`` that names the file and says what to do.

The manifest's ``sha256`` is a content hash over the manifest (minus ``sha256``) and the
state_dict (see ``content_hash``). It identifies a policy in lineage records (a student's
``lineage.parents`` are its experts' hashes) and detects tampering. It deliberately does
*not* cover a checkpoint's ``extra`` (optimizer state): two checkpoints of the same
weights are the same policy, whatever the optimizer's moments.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import pickletools
import shlex
import sys
import tempfile
import warnings
import zipfile
from collections import OrderedDict
from collections.abc import Callable, Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import ValidationError
from rich.table import Table

from .. import __version__
from ..errors import ArtifactError, PlaidError
from ..sim import biped, observations as obs_mod
from .networks import ActorCritic, NetworkSpec

FORMAT_VERSION = 1
KINDS = ("policy", "checkpoint")

#: Migrations of older formats: ``MIGRATIONS[n]`` takes the raw dict of a format-``n`` file
#: and returns an equivalent raw dict of format ``n + 1`` (with ``plaid_artifact`` and the
#: manifest's ``format_version`` set to ``n + 1``). Migrations run *before* the hash check,
#: so one that changes the manifest or the weights must first verify the old file's hash
#: under the old rules, then recompute ``sha256`` with ``content_hash``. Loading a format-n
#: file applies n, n+1, ... until FORMAT_VERSION. Format 1 is the first, so it is empty;
#: the first format change adds e.g. ``MIGRATIONS[1] = _migrate_1_to_2``.
MIGRATIONS: dict[int, Callable[[dict], dict]] = {}

#: manifest fields a caller may pass to save_policy / save_checkpoint, with defaults;
#: the rest (format, versions, network, observation, action, normalisation, hash) are
#: taken from the policy and this plaid, so they cannot disagree with the weights.
_CALLER_FIELDS: dict[str, Callable[[], Any]] = {
    "created": lambda: datetime.now(timezone.utc).isoformat(timespec="seconds"),
    "tasks": list,
    "learner": lambda: None,
    "settings": dict,
    "samples": lambda: 0,
    "wall_time_s": lambda: 0.0,
    "evaluation": dict,
    "lineage": dict,
    "command": lambda: shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]]),
}
#: parents: hashes of the policies this one was made from; step / curriculum: the run step
#: that made it; experts: {task: hash} of a distillation's experts; injected: the feature
#: groups an input injection added
_LINEAGE_KEYS = ("parents", "step", "curriculum", "experts", "injected")


# --------------------------------------------------------------------------- hashing
def _jsonable(value: Any) -> Any:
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
    return json.dumps(body, sort_keys=True, separators=(",", ":"), default=_jsonable)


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


# --------------------------------------------------------------------------- saving
def _policy_manifest(
    kind: str, policy: ActorCritic, fields: dict[str, Any]
) -> dict[str, Any]:
    unknown = sorted(set(fields) - set(_CALLER_FIELDS))
    if unknown:
        # a caller bug (a typo would silently drop a field), not a user error
        raise TypeError(
            f"unknown manifest field(s) {unknown}; callers may pass {sorted(_CALLER_FIELDS)}"
        )
    given = {k: (fields[k] if k in fields else make()) for k, make in _CALLER_FIELDS.items()}
    lineage = {"parents": [], "step": None, "curriculum": None, "experts": {}, "injected": [],
               **(given["lineage"] or {})}
    extra_lineage = sorted(set(lineage) - set(_LINEAGE_KEYS))
    if extra_lineage:
        raise TypeError(f"unknown lineage field(s) {extra_lineage}; known: {_LINEAGE_KEYS}")
    spec = policy.spec
    manifest: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "plaid_version": __version__,
        "kind": kind,
        "created": str(given["created"]),
        "network": spec.model_dump(mode="json"),
        "observation": {
            "groups": {g: obs_mod.GROUP_SIZE[g] for g in spec.features},
            "names": {g: list(obs_mod.GROUP_NAMES[g]) for g in spec.features},
        },
        "action": {
            "joints": list(biped.JOINTS),
            # the policy's action_mid/half buffers are float32 copies of these limits
            "low": biped.JOINT_LOW.tolist(),
            "high": biped.JOINT_HIGH.tolist(),
            "units": "rad PD targets",
        },
        "normalization": {
            "count": float(policy.norm.count.max()),  # per input: state_dict norm.count
            "clip": float(policy.norm.clip),
            "stats": "state_dict norm.mean / norm.var",
        },
        "tasks": [str(t) for t in given["tasks"]],
        "learner": None if given["learner"] is None else str(given["learner"]),
        "settings": dict(given["settings"]),
        "samples": int(given["samples"]),
        "wall_time_s": float(given["wall_time_s"]),
        "evaluation": dict(given["evaluation"]),
        "lineage": {
            "parents": [str(p) for p in lineage["parents"]],
            "step": None if lineage["step"] is None else str(lineage["step"]),
            "curriculum": None if lineage["curriculum"] is None else str(lineage["curriculum"]),
            "experts": {str(k): str(v) for k, v in dict(lineage["experts"]).items()},
            "injected": [str(f) for f in lineage["injected"]],
        },
        "command": str(given["command"]),
    }
    # A JSON round trip makes the returned manifest exactly what load returns (tuples
    # become lists, numpy scalars plain numbers) and fails early on non-JSON values.
    try:
        return json.loads(json.dumps(manifest, default=_jsonable))
    except (TypeError, ValueError) as e:
        raise TypeError(f"manifest is not JSON-compatible: {e}") from e


def _check_plain(value: Any, where: str) -> None:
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
            _check_plain(v, f"{where}[{k!r}]")
        return
    if isinstance(value, (list, tuple, set, frozenset)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    raise TypeError(
        f"{where} is a {type(value).__module__}.{type(value).__name__}; artifacts hold only "
        "tensors and plain python (numbers, strings, lists, dicts) so they load safely"
    )


def _write_atomic(path: Path, payload: dict) -> None:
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
    # make the rename itself durable (POSIX; directories cannot be opened on Windows)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _save(
    path: str | os.PathLike,
    kind: str,
    policy: ActorCritic,
    extra: dict[str, Any],
    fields: dict[str, Any],
) -> dict[str, Any]:
    path = Path(path)
    manifest = _policy_manifest(kind, policy, fields)
    state_dict = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    _check_plain(extra, "extra")
    manifest["sha256"] = content_hash(manifest, state_dict)
    payload = {
        "plaid_artifact": FORMAT_VERSION,
        "kind": kind,
        "manifest": json.dumps(manifest, sort_keys=True, indent=1),
        "state_dict": state_dict,
        "extra": extra,
    }
    _write_atomic(path, payload)
    return manifest


def save_policy(path: str | os.PathLike, policy: ActorCritic, **manifest_fields: Any) -> dict:
    """Write ``policy`` to ``path`` atomically; returns the manifest (with ``sha256``).

    ``manifest_fields`` (all optional): ``tasks`` (list of task names trained on),
    ``learner`` (name), ``settings`` (dict), ``samples`` (int), ``wall_time_s`` (float),
    ``evaluation`` (dict of figures), ``lineage`` (``parents``: content hashes, ``step``,
    ``curriculum``), ``command`` (default: this process's command line), ``created``
    (default: now, UTC ISO). Network, observation and action specs and the normalisation
    summary are taken from the policy itself.
    """
    return _save(path, "policy", policy, {}, manifest_fields)


def save_checkpoint(
    path: str | os.PathLike, policy: ActorCritic, extra: dict[str, Any], **manifest_fields: Any
) -> dict:
    """Like ``save_policy`` with ``kind="checkpoint"`` and an ``extra`` payload.

    ``extra`` holds what resuming needs (optimizer ``state_dict()``s, counters, RNG state
    as tensors): tensors and plain python only. The content hash does not cover it.
    """
    return _save(path, "checkpoint", policy, dict(extra), manifest_fields)


# --------------------------------------------------------------------------- loading
def _pickle_globals(path: Path) -> list[str] | None:
    """Globals a *well-formed* pickle in ``path`` imports, found without running it.

    Returns None when no complete pickle importing a global is found (corrupt, truncated
    or random bytes).
    torch's weights_only errors do not tell a malicious file from random bytes (both can
    be "Unsupported operand"), so the file is classified here with ``pickletools``,
    which only parses opcodes and never imports or calls anything.
    """
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if n.endswith("data.pkl")]
                if not names:
                    return None
                data = z.read(names[0])
        else:
            data = path.read_bytes()
    except (OSError, zipfile.BadZipFile, RuntimeError, ValueError):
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


def _load_raw(path: Path) -> Any:
    """``torch.load(weights_only=True)`` with every failure turned into an ArtifactError."""
    if not path.exists():
        raise ArtifactError(
            f"{path}: no such file; check the path (policy files end in .pt; "
            "`plaid models list` shows the ones plaid knows)"
        )
    if not path.is_file():
        raise ArtifactError(f"{path} is not a file (a folder?); give the path of a .pt file")
    try:
        # opened here so that an OSError from torch below means a damaged file (torch
        # reports a truncated zip as EINVAL), not an unreadable one
        f = open(path, "rb")
    except OSError as e:
        raise ArtifactError(
            f"could not read {path}: {e.strerror or e}; check its permissions"
        ) from e
    try:
        with f, warnings.catch_warnings():
            # torch warns about pickle protocols of foreign files; the error says enough
            warnings.simplefilter("ignore")
            return torch.load(f, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        imported = _pickle_globals(path)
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


def _migrate(path: Path, raw: dict) -> dict:
    version = raw["plaid_artifact"]
    while version < FORMAT_VERSION:
        step = MIGRATIONS.get(version)
        if step is None:
            raise ArtifactError(
                f"{path} is in artifact format {version}, which this plaid "
                f"(version {__version__}, format {FORMAT_VERSION}) cannot migrate; "
                "re-create it with this plaid, or read it with the plaid that wrote it"
            )
        try:
            raw = step(raw)
        except PlaidError:
            raise
        except Exception as e:  # noqa: BLE001 - a broken old file, reported as such
            raise ArtifactError(
                f"{path}: migrating it from format {version} to {version + 1} failed "
                f"({type(e).__name__}: {e}); the file may be corrupt; re-create it"
            ) from e
        version += 1
        if raw.get("plaid_artifact") != version:
            raise AssertionError(f"MIGRATIONS[{version - 1}] must return format {version}")
    return raw


def _read(path: str | os.PathLike) -> tuple[Path, dict, dict[str, Any]]:
    """Load, check and migrate a file; returns (path, raw dict, manifest). Hash-checked."""
    path = Path(path)
    raw = _load_raw(path)
    if not isinstance(raw, dict) or "plaid_artifact" not in raw:
        what = (
            f"a dict with keys {sorted(map(str, raw))[:6]}" if isinstance(raw, dict)
            else f"a {type(raw).__name__}"
        )
        raise ArtifactError(
            f"{path} is not a plaid artifact (it is a torch file holding {what}); "
            "give a policy file written by plaid"
        )
    version = raw["plaid_artifact"]
    # the version is checked before anything else: a newer format may differ in any way
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ArtifactError(
            f"{path} has an invalid artifact format {version!r}; it is corrupt or not "
            "written by plaid"
        )
    if version > FORMAT_VERSION:
        raise ArtifactError(
            f"{path} was written by a newer plaid (format {version}); this plaid "
            f"(version {__version__}) reads formats up to {FORMAT_VERSION}; upgrade plaid"
        )
    raw = _migrate(path, raw)

    kind, text = raw.get("kind"), raw.get("manifest")
    state_dict, extra = raw.get("state_dict"), raw.get("extra", {})
    problems = []
    if kind not in KINDS:
        problems.append(f"its kind is {kind!r}, not one of {list(KINDS)}")
    if not isinstance(text, str):
        problems.append("it has no manifest")
    if not isinstance(state_dict, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state_dict.items()
    ):
        problems.append("its state_dict is not a dict of named tensors")
    if not isinstance(extra, dict):
        problems.append("its extra payload is not a dict")
    manifest: Any = None
    if isinstance(text, str):
        try:
            manifest = json.loads(text)
        except ValueError as e:
            problems.append(f"its manifest is not valid JSON ({e})")
        else:
            if not isinstance(manifest, dict):
                problems.append("its manifest is not a JSON object")
            elif not isinstance(manifest.get("sha256"), str):
                problems.append("its manifest has no sha256")
    if problems:
        raise ArtifactError(
            f"{path} is a damaged plaid artifact: {'; '.join(problems)}; re-create it"
        )
    expected = content_hash(manifest, state_dict)
    if expected != manifest["sha256"]:
        raise ArtifactError(
            f"{path} is tampered or corrupt: content hash mismatch (the manifest says "
            f"{manifest['sha256'][:12]}, the contents hash to {expected[:12]}); "
            "do not use it; re-copy or re-create it"
        )
    if manifest.get("kind", kind) != kind:
        raise ArtifactError(
            f"{path} is inconsistent: its file says {kind!r}, its manifest "
            f"{manifest.get('kind')!r}; re-create it"
        )
    return path, raw, manifest


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a policy or checkpoint file, after the format and hash checks.

    Does not build the network and does not check the observation fit, so that
    ``plaid models show`` can describe a policy made for another observation layout.
    """
    return _read(path)[2]


def check_observation_fit(manifest: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Raise ArtifactError unless this plaid's env provides what the policy reads."""
    try:
        groups = dict(manifest["observation"]["groups"])
    except (KeyError, TypeError, ValueError):
        raise ArtifactError(
            f"{path}: its manifest has no observation spec (observation.groups); "
            "it is damaged or not written by plaid; re-create it"
        ) from None
    unknown = sorted(g for g in groups if g not in obs_mod.GROUP_SIZE)
    if unknown:
        raise ArtifactError(
            f"policy {path} reads feature group(s) {unknown} that this plaid's env does not "
            f"provide (it provides {list(obs_mod.GROUP_ORDER)}); it was made for another "
            "observation layout"
        )
    for g, n in groups.items():
        if n != obs_mod.GROUP_SIZE[g]:
            raise ArtifactError(
                f"policy {path} reads {g} ({n} numbers) but this plaid's env provides {g} "
                f"({obs_mod.GROUP_SIZE[g]} numbers); it was made for another observation "
                "layout"
            )
    features = (manifest.get("network") or {}).get("features", ())
    missing = sorted(set(features) - set(groups))
    if missing:
        raise ArtifactError(
            f"{path} is inconsistent: its network reads {missing}, which its observation "
            "spec does not list; re-create it"
        )


def _check_action_fit(manifest: Mapping[str, Any], path: Path) -> None:
    joints = (manifest.get("action") or {}).get("joints")
    if joints != list(biped.JOINTS):
        raise ArtifactError(
            f"policy {path} drives joints {joints} but this plaid's character has "
            f"{list(biped.JOINTS)}; it was made for another character"
        )


def _build(path: Path, manifest: dict[str, Any], state_dict: dict) -> ActorCritic:
    """The ActorCritic the manifest describes, with the file's weights loaded strictly."""
    check_observation_fit(manifest, path)
    _check_action_fit(manifest, path)
    try:
        spec = NetworkSpec(**manifest["network"])
        policy = ActorCritic(spec)
    except (KeyError, TypeError, ValidationError, PlaidError) as e:
        raise ArtifactError(
            f"{path}: its network spec is not one this plaid can build ({e}); "
            "it was written by an incompatible plaid; re-create it"
        ) from e
    wanted = policy.state_dict()
    count = state_dict.get("norm.count")
    if isinstance(count, torch.Tensor) and count.dim() == 0 and "norm.count" in wanted:
        # files before per-input counts: one sample count shared by every input
        state_dict = {**state_dict, "norm.count": count.expand_as(wanted["norm.count"]).clone()}
    missing = sorted(set(wanted) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(wanted))
    misshapen = [
        f"{k} is {tuple(state_dict[k].shape)}, the network needs {tuple(wanted[k].shape)}"
        for k in sorted(set(wanted) & set(state_dict))
        if state_dict[k].shape != wanted[k].shape
    ]
    if missing or unexpected or misshapen:
        parts = []
        if missing:
            parts.append(f"missing {missing[:5]}")
        if unexpected:
            parts.append(f"unexpected {unexpected[:5]}")
        parts += misshapen[:5]
        raise ArtifactError(
            f"{path}: its weights do not fit its network spec ({'; '.join(parts)}); "
            "the file is inconsistent (made by an incompatible plaid?); re-create it"
        )
    # The stored index selects the policy's inputs from the observation; with equal
    # group sizes it can only differ if the group order changed, which is a new layout.
    if "index" in state_dict and not torch.equal(state_dict["index"], wanted["index"]):
        raise ArtifactError(
            f"policy {path} selects its inputs from another observation layout (its "
            "input index differs from this plaid's); it was made for another observation "
            "layout"
        )
    policy.load_state_dict(state_dict, strict=True)
    clip = (manifest.get("normalization") or {}).get("clip")
    if isinstance(clip, (int, float)):
        policy.norm.clip = float(clip)  # not a buffer, so it travels in the manifest
    return policy


def load_policy(
    path: str | os.PathLike, expect_kind: str | None = "policy"
) -> tuple[ActorCritic, dict[str, Any]]:
    """Load a policy file; returns (policy on CPU, manifest).

    ``expect_kind=None`` accepts a checkpoint too (its policy part). Raises ArtifactError
    for a missing, corrupt, malicious, foreign, too new or tampered file, and for one made
    for another observation layout.
    """
    p, raw, manifest = _read(path)
    if expect_kind is not None and raw["kind"] != expect_kind:
        raise ArtifactError(
            f"{p} is a {raw['kind']}, not a {expect_kind}; give a {expect_kind} file"
            + (" (a checkpoint resumes training; policies are what `plaid train` exports)"
               if raw["kind"] == "checkpoint" else "")
        )
    return _build(p, manifest, raw["state_dict"]), manifest


def load_checkpoint(
    path: str | os.PathLike,
) -> tuple[ActorCritic, dict[str, Any], dict[str, Any]]:
    """Load a checkpoint; returns (policy, manifest, extra). Same checks as load_policy."""
    p, raw, manifest = _read(path)
    if raw["kind"] != "checkpoint":
        raise ArtifactError(
            f"{p} is a {raw['kind']}, not a checkpoint; resuming needs a checkpoint file"
        )
    return _build(p, manifest, raw["state_dict"]), manifest, raw.get("extra", {})


# --------------------------------------------------------------------------- display
def _fmt(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "—"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_fmt(v) for v in value) if value else "—"
    return str(value)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k in d:
        v = d[k]
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            rows += _flatten(v, key + ".")
        else:
            rows.append((key, v))
    return rows


def manifest_table(
    manifest: Mapping[str, Any], path: str | os.PathLike | None = None
) -> Table:
    """A two-column rich table of a manifest, for ``plaid models show FILE``."""
    net = manifest.get("network") or {}
    lineage = manifest.get("lineage") or {}
    wall = manifest.get("wall_time_s")
    table = Table(title=f"policy {short_hash(manifest)}", show_header=False, box=None)
    table.add_column("field", style="bold")
    table.add_column("value", overflow="fold")
    rows: list[tuple[str, Any]] = [
        ("file", str(path) if path is not None else None),
        ("kind", manifest.get("kind")),
        ("sha256", manifest.get("sha256")),
        ("format", manifest.get("format_version")),
        ("plaid version", manifest.get("plaid_version")),
        ("created", manifest.get("created")),
        ("tasks", manifest.get("tasks")),
        ("learner", manifest.get("learner")),
        ("samples", f"{manifest['samples']:,}" if isinstance(manifest.get("samples"), int)
         else manifest.get("samples")),
        ("wall time", f"{wall:.1f} s" if isinstance(wall, (int, float)) else wall),
        ("features", net.get("features")),
        ("hidden", " x ".join(map(str, net.get("hidden", ()))) or None),
        ("action prior", net.get("action_prior")),
        ("parents", [str(p)[:12] for p in lineage.get("parents", [])]),
        ("step", lineage.get("step")),
        ("curriculum", lineage.get("curriculum")),
        ("command", manifest.get("command")),
    ]
    for key, value in rows:
        if key == "file" and value is None:
            continue
        table.add_row(key, _fmt(value))
    evaluation = manifest.get("evaluation") or {}
    if evaluation:
        table.add_section()
        for key, value in _flatten(evaluation):
            table.add_row(f"eval {key}", _fmt(value))
    return table
