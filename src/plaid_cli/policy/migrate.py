"""Artifact format versions: refusing newer files and migrating older ones on load.

A file's ``plaid_artifact`` number is its format. Reading one:

1. a format newer than :data:`FORMAT_VERSION` is refused before anything else (a newer
   format may differ in any way): upgrade plaid;
2. the file is checked under its own format's rules, its content hash included (the
   layout and ``content_hash`` are the same in every format so far; a format that
   changes them gives that check a version branch);
3. ``MIGRATIONS[n]`` turns format ``n`` into ``n + 1``, until FORMAT_VERSION.

A migrated manifest keeps the file's ``sha256``: it names the contents *as written*, and
so a policy keeps its name (lineage parents, run records) whichever plaid reads it.
Nothing is written back: the file on disk stays as it was. The manifest records the
file's own format as ``migrated_from``.

Format history:

- 1: the first format. Later format-1 files gained ``lineage.experts`` and
  ``lineage.injected``; earlier ones (the shipped ``models/flat.pt``) lack them and hold
  one normalisation sample count for all inputs (a scalar ``norm.count``).
- 2: every manifest has ``lineage.experts`` and ``lineage.injected``, and ``norm.count``
  has one count per input.
- 3: every manifest has ``lineage.fingerprint``: the fingerprint of the curriculum step
  that made the file (``None`` outside ``plaid run``, and for files of format 2 or older,
  which did not record it; a run's ``index.json`` still has theirs).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from .. import __version__
from ..errors import ArtifactError, PlaidError

FORMAT_VERSION = 3

#: what a migration gets and returns: the file's raw dict (its ``manifest`` entry is
#: still the stored JSON text) and the parsed manifest
Contents = tuple[dict, dict[str, Any]]


def _1_to_2(raw: dict, manifest: dict[str, Any]) -> Contents:
    """Fill in the lineage keys format 2 requires and give every input its own count."""
    lineage = {"experts": {}, "injected": [], **(manifest.get("lineage") or {})}
    manifest = {**manifest, "lineage": lineage, "format_version": 2}
    sd = raw["state_dict"]
    count, mean = sd.get("norm.count"), sd.get("norm.mean")
    if isinstance(count, torch.Tensor) and count.dim() == 0 and isinstance(mean, torch.Tensor):
        # one sample count shared by every input, as each input's own
        sd = {**sd, "norm.count": count.expand_as(mean).clone()}
    return {**raw, "plaid_artifact": 2, "state_dict": sd}, manifest


def _2_to_3(raw: dict, manifest: dict[str, Any]) -> Contents:
    """Format 2 did not record the step's fingerprint: ``lineage.fingerprint`` is None."""
    lineage = {**(manifest.get("lineage") or {})}
    lineage.setdefault("fingerprint", None)
    return {**raw, "plaid_artifact": 3}, {**manifest, "lineage": lineage, "format_version": 3}


#: ``MIGRATIONS[n]`` takes the contents of a hash-checked format-``n`` file and returns
#: equivalent contents of format ``n + 1`` (``plaid_artifact`` and the manifest's
#: ``format_version`` set to ``n + 1``; ``sha256`` left alone).
MIGRATIONS: dict[int, Callable[[dict, dict[str, Any]], Contents]] = {1: _1_to_2, 2: _2_to_3}


def check_version(path: Path, version: Any) -> int:
    """The file's format number, or an ArtifactError if it is invalid or too new."""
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
    return version


def migrate(path: Path, raw: dict, manifest: dict[str, Any]) -> Contents:
    """The contents of a checked file brought up to FORMAT_VERSION (unchanged if there)."""
    first = version = raw["plaid_artifact"]
    while version < FORMAT_VERSION:
        step = MIGRATIONS.get(version)
        if step is None:
            raise ArtifactError(
                f"{path} is in artifact format {version}, which this plaid "
                f"(version {__version__}, format {FORMAT_VERSION}) cannot migrate; "
                "re-create it with this plaid, or read it with the plaid that wrote it"
            )
        try:
            raw, manifest = step(raw, manifest)
        except PlaidError:
            raise
        except Exception as e:  # noqa: BLE001 - a broken old file, reported as such
            raise ArtifactError(
                f"{path}: migrating it from format {version} to {version + 1} failed "
                f"({type(e).__name__}: {e}); the file may be corrupt; re-create it"
            ) from e
        version += 1
        if raw.get("plaid_artifact") != version or manifest.get("format_version") != version:
            raise AssertionError(f"MIGRATIONS[{version - 1}] must return format {version}")
    if version != first:
        manifest = {**manifest, "migrated_from": first}
    return raw, manifest
