"""Reading the command line: ``--set key=value`` options and the command recorded in
manifests. Plain Python (no torch, no typer), so that the CLI and the benchmark scripts
share it."""

from __future__ import annotations

import json
import shlex
import sys
from typing import Any

from .errors import ConfigError


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """``key=value`` learner overrides; values parsed as JSON where they parse."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value, e.g. --set lr=1e-4")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def command_line() -> str:
    """This process's command, as ``plaid ...`` (what a manifest's ``command`` records)."""
    return " ".join(["plaid", *map(shlex.quote, sys.argv[1:])])
