"""Policy and checkpoint files: one ``.pt`` per policy, safe to load from anyone.

A file is a ``torch.save``d plain dict::

    {"plaid_artifact": FORMAT_VERSION,        # int; refused when newer than this plaid
     "kind": "policy" | "checkpoint",
     "manifest": "<JSON string>",             # see save_policy
     "state_dict": {name: tensor},            # ActorCritic.state_dict(), incl. norm.mean/var
     "extra": {name: tensor | plain python}}  # checkpoints: optimizer state etc.

It holds only types ``torch.load(weights_only=True)`` accepts and is *always* read that
way, never unpickled as arbitrary objects: a file from the internet cannot run code here.
Every failure (missing, truncated, foreign, malicious, too new, tampered, made for another
observation layout) is an ``ArtifactError`` that names the file and says what to do.

The manifest's ``sha256`` is a content hash over the manifest (minus ``sha256``) and the
state_dict (see ``storage.content_hash``). It identifies a policy in lineage records (a
student's ``lineage.parents`` are its experts' hashes) and detects tampering. It
deliberately does *not* cover a checkpoint's ``extra`` (optimizer state): two checkpoints
of the same weights are the same policy, whatever the optimizer's moments.

This module knows what a policy file holds (the manifest's fields, the network it
describes); ``storage.py`` reads and writes the bytes, ``migrate.py`` handles older and
newer formats, and ``ui.manifest_table`` displays a manifest.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Callable, Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError

from .. import __version__
from ..errors import ArtifactError, PlaidError
from ..sim import biped, observations as obs_mod
from .migrate import FORMAT_VERSION, MIGRATIONS, check_version, migrate
from .networks import ActorCritic, NetworkSpec
from .provenance import provenance
from .storage import check_plain, content_hash, jsonable, load_raw, short_hash, write_atomic

__all__ = [
    "FORMAT_VERSION", "KINDS", "MIGRATIONS", "check_observation_fit", "content_hash",
    "load_checkpoint", "load_policy", "read_manifest", "save_checkpoint", "save_policy",
    "short_hash",
]

KINDS = ("policy", "checkpoint")

#: manifest fields a caller may pass to save_policy / save_checkpoint, with defaults;
#: the rest (format, versions, provenance, network, observation, action, normalisation,
#: hash) are taken from the policy and this plaid, so they cannot disagree with the weights.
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
#: that made it, and fingerprint: that step's fingerprint (its run's index.json has the same);
#: experts: {task: hash} of a distillation's experts; injected: the feature groups an input
#: injection added
_LINEAGE_KEYS = ("parents", "step", "curriculum", "fingerprint", "experts", "injected")


# --------------------------------------------------------------------------- saving
def _opt_str(value: Any) -> str | None:
    return None if value is None else str(value)


def _lineage(given: Mapping[str, Any] | None) -> dict[str, Any]:
    """The manifest's ``lineage``: every key of _LINEAGE_KEYS, as plain strings."""
    lineage = {"parents": [], "step": None, "curriculum": None, "fingerprint": None,
               "experts": {}, "injected": [], **(given or {})}
    extra_lineage = sorted(set(lineage) - set(_LINEAGE_KEYS))
    if extra_lineage:
        raise TypeError(f"unknown lineage field(s) {extra_lineage}; known: {_LINEAGE_KEYS}")
    return {
        "parents": [str(p) for p in lineage["parents"]],
        "step": _opt_str(lineage["step"]),
        "curriculum": _opt_str(lineage["curriculum"]),
        "fingerprint": _opt_str(lineage["fingerprint"]),
        "experts": {str(k): str(v) for k, v in dict(lineage["experts"]).items()},
        "injected": [str(f) for f in lineage["injected"]],
    }


def _interface(policy: ActorCritic) -> dict[str, Any]:
    """The manifest's sections taken from the policy: network, observation, action and
    normalisation (so they cannot disagree with the weights)."""
    spec = policy.spec
    return {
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
    }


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
    manifest: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "plaid_version": __version__,
        "kind": kind,
        "created": str(given["created"]),
        **_interface(policy),
        "tasks": [str(t) for t in given["tasks"]],
        "learner": _opt_str(given["learner"]),
        "settings": dict(given["settings"]),
        "samples": int(given["samples"]),
        "wall_time_s": float(given["wall_time_s"]),
        "evaluation": dict(given["evaluation"]),
        "lineage": _lineage(given["lineage"]),
        "command": str(given["command"]),
        # library versions and plaid's commit (provenance.py); absent in older files,
        # which still load: format 3 is unchanged, readers use manifest.get("provenance")
        "provenance": provenance(),
    }
    # A JSON round trip makes the returned manifest exactly what load returns (tuples
    # become lists, numpy scalars plain numbers) and fails early on non-JSON values.
    try:
        return json.loads(json.dumps(manifest, default=jsonable))
    except (TypeError, ValueError) as e:
        raise TypeError(f"manifest is not JSON-compatible: {e}") from e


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
    check_plain(extra, "extra")
    manifest["sha256"] = content_hash(manifest, state_dict)
    payload = {
        "plaid_artifact": FORMAT_VERSION,
        "kind": kind,
        "manifest": json.dumps(manifest, sort_keys=True, indent=1),
        "state_dict": state_dict,
        "extra": extra,
    }
    write_atomic(path, payload)
    return manifest


def save_policy(path: str | os.PathLike, policy: ActorCritic, **manifest_fields: Any) -> dict:
    """Write ``policy`` to ``path`` atomically; returns the manifest (with ``sha256``).

    ``manifest_fields`` (all optional): ``tasks`` (list of task names trained on),
    ``learner`` (name), ``settings`` (dict), ``samples`` (int), ``wall_time_s`` (float),
    ``evaluation`` (dict of figures), ``lineage`` (``parents``: content hashes, ``step``,
    ``curriculum``, ``experts``: {task: hash}, ``injected``: feature groups), ``command``
    (default: this process's command line), ``created`` (default: now, UTC ISO).
    Network, observation and action specs and the normalisation summary are taken from
    the policy itself; ``provenance`` (python, plaid, torch, numpy and mujoco versions,
    plaid's git commit and whether its checkout was dirty) from this process.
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
def _structure_problems(raw: dict) -> tuple[list[str], Any]:
    """What is wrong with the layout of a plaid file's dict, and its parsed manifest."""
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
    return problems, manifest


def _verify(path: Path, raw: dict) -> dict[str, Any]:
    """Check a plaid file's layout and content hash as written; returns its manifest."""
    problems, manifest = _structure_problems(raw)
    if problems:
        raise ArtifactError(
            f"{path} is a damaged plaid artifact: {'; '.join(problems)}; re-create it"
        )
    expected = content_hash(manifest, raw["state_dict"])
    if expected != manifest["sha256"]:
        raise ArtifactError(
            f"{path} is tampered or corrupt: content hash mismatch (the manifest says "
            f"{manifest['sha256'][:12]}, the contents hash to {expected[:12]}); "
            "do not use it; re-copy or re-create it"
        )
    kind = raw["kind"]
    if manifest.get("kind", kind) != kind:
        raise ArtifactError(
            f"{path} is inconsistent: its file says {kind!r}, its manifest "
            f"{manifest.get('kind')!r}; re-create it"
        )
    return manifest


def _read(path: str | os.PathLike) -> tuple[Path, dict, dict[str, Any]]:
    """Load, check and migrate a file; returns (path, raw dict, manifest). Hash-checked."""
    path = Path(path)
    raw = load_raw(path)
    if not isinstance(raw, dict) or "plaid_artifact" not in raw:
        what = (
            f"a dict with keys {sorted(map(str, raw))[:6]}" if isinstance(raw, dict)
            else f"a {type(raw).__name__}"
        )
        raise ArtifactError(
            f"{path} is not a plaid artifact (it is a torch file holding {what}); "
            "give a policy file written by plaid"
        )
    # the version is checked before anything else: a newer format may differ in any way
    check_version(path, raw["plaid_artifact"])
    manifest = _verify(path, raw)
    raw, manifest = migrate(path, raw, manifest)
    return path, raw, manifest


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a policy or checkpoint file, after the format and hash checks
    (migrated to this plaid's format; see ``migrate.py``).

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


def _fit_problems(wanted: Mapping[str, torch.Tensor], state_dict: Mapping[str, Any]) -> list:
    """How a file's weights fail to fit the network built from its spec (empty: they fit)."""
    missing = sorted(set(wanted) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(wanted))
    parts = []
    if missing:
        parts.append(f"missing {missing[:5]}")
    if unexpected:
        parts.append(f"unexpected {unexpected[:5]}")
    parts += [
        f"{k} is {tuple(state_dict[k].shape)}, the network needs {tuple(wanted[k].shape)}"
        for k in sorted(set(wanted) & set(state_dict))
        if state_dict[k].shape != wanted[k].shape
    ][:5]
    return parts


def _check_finite(path: Path, state_dict: Mapping[str, torch.Tensor]) -> None:
    """Refuse weights holding NaN or inf (a diverged training): such a policy would only
    fail later, far from its file, as non-finite actions."""
    bad = [k for k, t in sorted(state_dict.items())
           if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad:
        raise ArtifactError(
            f"{path}: its weights hold NaN or inf ({', '.join(bad[:5])}"
            + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            + "); the training that made it diverged; do not use it: re-create it, or use "
            "an earlier policy or checkpoint"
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
    parts = _fit_problems(wanted, state_dict)
    if parts:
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
    _check_finite(path, state_dict)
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
