"""What the curriculum tests share (test_schema, test_load, test_compile, test_plan): a
small explicit curriculum and helpers that compile YAML text and catch its error."""

from __future__ import annotations

from pathlib import Path

import pytest

from plaid_cli.curriculum import compile_curriculum, load_curriculum
from plaid_cli.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["plaid", "plaid_reset_std", "multitasker", "parallel", "tl_only", "quickstart"]

BASE = """\
version: 1
description: a small explicit curriculum
defaults:
  budget: smoke
tasks:
  steep: {terrain: incline, params: {angle_min_deg: 25, angle_max_deg: 30}}
steps:
  - id: flat
    learn: {task: flat}
  - id: flat-sighted
    inject: {from: flat, features: [terrain]}
  - id: incline
    learn: {task: steep, from: flat-sighted, budget: transfer}
  - id: flat+incline
    distill: {experts: {flat: flat-sighted, steep: incline}, init: incline}
  - id: eval
    evaluate: {policies: [flat+incline, flat], tasks: [flat, steep]}
"""


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def compile_text(tmp_path: Path, text: str, **kw):
    return compile_curriculum(load_curriculum(write(tmp_path, text)), **kw)


def error_of(tmp_path: Path, text: str, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        compile_text(tmp_path, text, **kw)
    msg = str(info.value)
    assert "\n" not in msg and "Traceback" not in msg, msg  # one paragraph
    return msg


def line_of(text: str, needle: str) -> int:
    """1-based line of the first line containing needle."""
    return next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)


def by_id(steps):
    return {s.id: s for s in steps}
