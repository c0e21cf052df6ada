"""Loading a curriculum (issue 5): YAML and validation errors that name file:line:col, the
step and the field. Pure Python: no torch, no simulator."""

from __future__ import annotations

import re

import pytest

from plaid_cli.curriculum import loads
from plaid_cli.errors import ConfigError

from curriculum_helpers import BASE, error_of, line_of


def test_yaml_syntax_error(tmp_path):
    text = BASE.replace("learn: {task: flat}", "learn: {task: flat")
    msg = error_of(tmp_path, text)
    assert re.match(rf"{re.escape(str(tmp_path / 'c.yaml'))}:\d+:\d+: invalid YAML", msg)


def test_unknown_key(tmp_path):
    text = BASE.replace("learn: {task: flat}", "learn: {task: flat, lr: 3}")
    msg = error_of(tmp_path, text)
    line = line_of(text, "lr: 3")
    col = text.splitlines()[line - 1].index("lr") + 1
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{line}:{col}: step 'flat' field 'learn.lr'")
    assert "unknown key 'lr'" in msg and "task, tasks, from" in msg


def test_unknown_top_level_key_suggests(tmp_path):
    msg = error_of(tmp_path, BASE.replace("defaults:", "defualts:"))
    assert ":3:1: field 'defualts': unknown key" in msg and "did you mean 'defaults'" in msg


def test_missing_required_key(tmp_path):
    text = BASE.replace("inject: {from: flat, features: [terrain]}", "inject: {from: flat}")
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, 'inject: {from: flat}')}:" in msg
    assert "step 'flat-sighted' field 'inject'" in msg and "missing required key 'features'" in msg


def test_duplicate_yaml_key(tmp_path):
    text = BASE.replace("learn: {task: flat}", "learn: {task: flat, task: incline}")
    msg = error_of(tmp_path, text)
    assert "step 'flat' field 'learn.task': duplicate key 'task'" in msg


def test_empty_and_non_mapping_files(tmp_path):
    assert "empty" in error_of(tmp_path, "")
    assert "mapping" in error_of(tmp_path, "- 1\n- 2\n")


def test_loads_names_the_source():
    with pytest.raises(ConfigError, match=r"^inline\.yaml:1:10: field 'version'"):
        loads("version: 2\nstrategy: plaid\norder: [flat]\n", "x", file="inline.yaml")
    assert loads("version: 1\nstrategy: plaid\norder: [flat]\n", "x").name == "x"
