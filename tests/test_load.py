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


# ---------------------------------------------------------------------------- extends:
EXT_BASE = """\
version: 1
defaults:
  budget: smoke
  reset_std: 0.2
  settings: {num_envs: 4, horizon: 32}
  transfer_settings: {episode_steps: 99}
  network: {action_prior: none}
tasks:
  steep: {terrain: incline, params: {angle_min_deg: 25, angle_max_deg: 30}}
"""
EXT_CHILD = """\
extends: base/shared.yaml
name: child
defaults:
  settings: {horizon: 64}
strategy: tl_only
order: [flat, steep]
"""


def _ext(tmp_path, base=EXT_BASE, child=EXT_CHILD):
    (tmp_path / "base").mkdir(exist_ok=True)
    (tmp_path / "base/shared.yaml").write_text(base)
    (tmp_path / "child.yaml").write_text(child)
    return tmp_path / "child.yaml"


def test_extends_merges_the_base_under_the_file(tmp_path):
    from plaid_cli.curriculum import compile_curriculum, load_curriculum

    cur = load_curriculum(_ext(tmp_path))
    assert cur.name == "child" and cur.strategy == "tl_only"
    # mappings merge key by key; the file's own values win
    assert cur.defaults.settings == {"num_envs": 4, "horizon": 64}
    assert cur.defaults.reset_std == 0.2 and cur.defaults.budget == "smoke"
    steps = {s.id: s for s in compile_curriculum(cur)}
    assert steps["learn-steep"].params["tasks"][0]["params"]["angle_min_deg"] == 25
    assert steps["learn-steep"].params["settings"]["episode_steps"] == 99
    # defaults.network: every learn step from scratch, not the transfers
    assert steps["learn-flat"].params["network"] == {"action_prior": "none"}
    assert "network" not in steps["learn-steep"].params


def test_extends_compiles_like_the_file_written_out(tmp_path):
    """The same steps and parameters (so the same fingerprints) as one file saying it all."""
    from plaid_cli.curriculum import compile_curriculum, load_curriculum

    merged = compile_curriculum(load_curriculum(_ext(tmp_path)))
    flat = (tmp_path / "flat.yaml")
    flat.write_text(EXT_BASE.replace("settings: {num_envs: 4, horizon: 32}",
                                     "settings: {num_envs: 4, horizon: 64}")
                    + "name: child\nstrategy: tl_only\norder: [flat, steep]\n")
    written = compile_curriculum(load_curriculum(flat))
    assert [(s.id, s.params) for s in merged] == [(s.id, s.params) for s in written]


def test_an_error_in_the_base_names_the_base_file_and_line(tmp_path):
    base = EXT_BASE.replace("budget: smoke", "budget: smok")
    msg = error_of_file(_ext(tmp_path, base=base))
    assert f"shared.yaml:{line_of(base, 'budget: smok')}:" in msg and "smoke" in msg
    # an error in the file itself still names the file
    child = EXT_CHILD.replace("strategy: tl_only", "strategy: tl_onyl")
    msg = error_of_file(_ext(tmp_path, child=child))
    assert f"child.yaml:{line_of(child, 'strategy:')}:" in msg and "tl_onyl" in msg


@pytest.mark.parametrize("extends, words", [
    ("base/none.yaml", ["no such curriculum file", "none.yaml"]),
    ("base/shared.txt", ["a curriculum file to extend"]),
    ("child.yaml", ["cannot extend itself"]),
])
def test_bad_extends_is_a_located_error(tmp_path, extends, words):
    child = EXT_CHILD.replace("extends: base/shared.yaml", f"extends: {extends}")
    msg = error_of_file(_ext(tmp_path, child=child))
    assert f"child.yaml:{line_of(child, 'extends:')}:" in msg
    for w in words:
        assert w in msg, msg


def test_a_cycle_through_the_base_is_refused(tmp_path):
    msg = error_of_file(_ext(tmp_path, base=EXT_BASE + "extends: ../child.yaml\n"))
    assert "cannot extend itself" in msg and "shared.yaml" in msg


def test_text_without_a_file_cannot_extend():
    with pytest.raises(ConfigError, match="only a curriculum file can extend"):
        loads(EXT_CHILD)


def error_of_file(path) -> str:
    from plaid_cli.curriculum import load_curriculum

    with pytest.raises(ConfigError) as info:
        load_curriculum(path)
    msg = str(info.value)
    assert "\n" not in msg and "Traceback" not in msg, msg
    return msg


def test_the_long_baselines_differ_from_plaid_long_in_the_method_only():
    """curricula/*_long.yaml share base/long_transfers.yaml: the same defaults, and the step
    that first learns gaps has 1.2M samples in each."""
    from plaid_cli.curriculum import compile_curriculum, load_curriculum
    from curriculum_helpers import ROOT

    files = sorted((ROOT / "curricula").glob("*_long.yaml"))
    assert {f.stem for f in files} == {"plaid_long", "multitasker_long", "parallel_long",
                                       "tl_only_long", "tl_only_distill_long"}
    curs = [load_curriculum(f) for f in files]
    assert len({c.defaults.model_dump_json() for c in curs}) == 1
    for c in curs:
        gaps = [s for s in compile_curriculum(c) if s.kind == "learn"
                and "gaps" in [t["name"] if isinstance(t, dict) and "name" in t else t
                               for t in s.tasks]]
        assert gaps and gaps[0].params["samples"] == 1_200_000, c.name
