"""Bounded input (issue 23): every number and name a user gives is checked before any
training starts, by the schema, with one bound per quantity (``plaid_cli.limits``), and
every refusal is one located ConfigError: exit code 2, ``file:line:col:`` naming the step
and field (or the flag), never a traceback.

Each guarantee is checked once through the command line (what a user sees) and, where it
has several forms, the rest through the library (``prepare``, what the CLI calls), which
raises the same ConfigError the CLI turns into exit code 2."""

from __future__ import annotations

import re
import typing

import pytest
import yaml

from plaid_cli import limits
from plaid_cli.curriculum import load
from plaid_cli.curriculum.fields import BUILTIN_BUDGETS
from plaid_cli.curriculum.overrides import parse_overrides
from plaid_cli.errors import ConfigError
from plaid_cli.runner.execute import prepare

from test_runner import DTINY, TINY, explicit


def planned(tmp_path, text, budget=None, sets=None, name="c.yaml"):
    """The plan of ``text`` (seed 0): step id -> its planned step."""
    f = tmp_path / name
    f.write_text(text)
    _, runs = prepare(f, tmp_path / "runs", None, tmp_path,
                      overrides=parse_overrides(sets, budget), reuse=False)
    return {p.step.id: p for p in runs[0].planned}


def refusal(tmp_path, text, budget=None, sets=None, name="c.yaml") -> str:
    """The one-paragraph ConfigError that planning ``text`` raises."""
    with pytest.raises(ConfigError) as info:
        planned(tmp_path, text, budget, sets, name)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


def refused_by_cli(plaid, tmp_path, text, *flags, command="validate", name="c.yaml",
                   timeout=120) -> str:
    """``plaid COMMAND FILE FLAGS`` on ``text``: exit code 2 (a ConfigError, not 70), no
    traceback (the fixture checks that), nothing run; its message."""
    f = tmp_path / name
    f.write_text(text)
    p = plaid(command, f, "--runs", "runs", *flags, cwd=tmp_path, check=False,
              timeout=timeout)
    assert p.returncode == 2, p.stderr + p.stdout
    assert not (tmp_path / "runs").exists()
    return " ".join(p.stderr.split())  # rich wraps long lines


def says(msg: str, number: int | float) -> bool:
    """``msg`` gives ``number`` (written with or without thousands separators)."""
    return str(number) in msg.replace(",", "")


def gives(msg: str, words) -> bool:
    """``msg`` holds every word (text) and number of ``words``."""
    return all(says(msg, w) if isinstance(w, (int, float)) else w in msg for w in words)


def where(text: str, needle: str, name: str = "c.yaml") -> str:
    """``c.yaml:LINE:`` of the first line holding ``needle``."""
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)
    return f"{name}:{line}:"


# ----------------------------------------------------------------------------------------
# 1. YAML aliases expand to a bounded size
# ----------------------------------------------------------------------------------------
def alias_bomb(levels: int = 9, width: int = 9) -> str:
    """``levels`` lists of ``width`` aliases of the previous one: a few hundred bytes that
    expand to width**levels values."""
    names = "abcdefghijklmnopqrstuvwxyz"[:levels]
    rows = [f"      a: &a [{', '.join(['x'] * width)}]"]
    rows += [f"      {n}: &{n} [{', '.join([f'*{p}'] * width)}]"
             for p, n in zip(names, names[1:])]
    return ("version: 1\nname: bomb\ntasks:\n  big:\n    terrain: flat\n    params:\n"
            + "\n".join(rows) + "\nsteps:\n  - id: s\n    learn: {task: big}\n")


def merge_bomb(levels: int = 8, width: int = 9) -> str:
    """The same with ``<<:`` merges: each mapping merges ``width`` copies of the previous."""
    names = "abcdefghijklmnopqrstuvwxyz"[:levels]
    rows = ["      a: &a {" + ", ".join(f"k{i}: x" for i in range(width)) + "}"]
    rows += [f"      {n}: &{n} {{<<: [{', '.join([f'*{p}'] * width)}]}}"
             for p, n in zip(names, names[1:])]
    return ("version: 1\nname: bomb\ntasks:\n  big:\n    terrain: flat\n    params:\n"
            + "\n".join(rows) + "\nsteps:\n  - id: s\n    learn: {task: big}\n")


def test_an_alias_bomb_is_refused_at_an_alias(plaid, tmp_path):
    text = alias_bomb()
    assert len(text) < 600
    # before the bound this took minutes and gigabytes; the timeout only stops a hang
    msg = refused_by_cli(plaid, tmp_path, text, name="bomb.yaml", timeout=20)
    m = re.search(r"bomb\.yaml:(\d+):(\d+): field 'tasks\.big\.params\.(\w)\[\d+\]'", msg)
    assert m, msg
    line = text.splitlines()[int(m[1]) - 1]
    assert line.strip().startswith(f"{m[3]}: &{m[3]} [*")  # the line of that alias ...
    assert line[int(m[2]) - 1] == "*"  # ... at the alias itself
    assert f"more than {limits.YAML_VALUES_MAX:,}" in msg and "alias" in msg


def test_a_merge_bomb_is_refused(plaid, tmp_path):
    msg = refused_by_cli(plaid, tmp_path, merge_bomb(), name="bomb.yaml", timeout=20)
    assert re.search(r"bomb\.yaml:\d+:\d+: field 'tasks\.big\.params\.\w", msg), msg
    assert "alias" in msg


def test_a_bomb_is_refused_before_its_data_is_built(monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("construct_document reached")

    monkeypatch.setattr(yaml.SafeLoader, "construct_document", never)
    for text in (alias_bomb(), merge_bomb()):
        with pytest.raises(ConfigError, match="alias bomb"):
            load.parse_yaml(text, "bomb.yaml")


def test_anchors_and_merges_still_work(tmp_path):
    text = f"""
version: 1
name: anchors
defaults:
  settings: &ppo {TINY}
  distill_settings: {DTINY}
  eval: {{episodes: 1, seconds: 0.5}}
tasks:
  steep: &steep {{terrain: incline, params: {{angle_min_deg: 25, angle_max_deg: 30}}}}
  steeper: {{<<: *steep, description: the same again}}
steps:
  - id: flat
    learn: &learn {{task: flat, budget: 256, settings: *ppo}}
  - id: other
    learn: {{<<: *learn, task: steeper}}
"""
    steps = planned(tmp_path, text)
    assert steps["other"].step.params["tasks"][0]["params"] == {"angle_min_deg": 25,
                                                                 "angle_max_deg": 30}
    assert steps["other"].step.params["samples"] == 256
    # a bad value under a merge is located at the mapping that merges it
    bad = text.replace("angle_max_deg: 30", "angle_max_deg: 300")
    assert where(bad, "steeper:") in refusal(tmp_path, bad)


def test_a_self_referencing_alias_is_an_error_not_a_hang(tmp_path):
    text = "version: 1\nname: loop\ntasks: &t {flat: {terrain: flat, params: {p: *t}}}\n" \
           "steps:\n  - id: s\n    learn: {task: flat}\n"
    refusal(tmp_path, text)


# ----------------------------------------------------------------------------------------
# 2. the curriculum's name is a plain name (it names a directory of the run store)
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../escaped", "/abs/path", "a/b", "a\\\\b", ".", "..",
                                  ".hidden", "-x", "x" * 101, "a b"])
def test_a_curriculum_name_that_is_no_plain_name_is_refused(tmp_path, name):
    text = explicit().replace("name: tiny", f'name: "{name}"')
    msg = refusal(tmp_path, text)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:3:7: field 'name':"), msg
    assert "plain name" in msg


def test_a_curriculum_name_is_refused_on_the_command_line(plaid, tmp_path):
    text = explicit().replace("name: tiny", 'name: "../../escaped"')
    msg = refused_by_cli(plaid, tmp_path, text)
    assert "c.yaml:3:7: field 'name':" in msg and "../../escaped" in msg
    assert not (tmp_path.parent / "escaped").exists()


def test_a_file_stem_that_is_no_plain_name_needs_a_name_key(plaid, tmp_path):
    text = explicit().replace("name: tiny\n", "")
    msg = refused_by_cli(plaid, tmp_path, text, name="...yaml")
    assert "...yaml:1:1:" in msg and "'..'" in msg and "name:" in msg
    # with a `name:` the same file is fine
    (tmp_path / "...yaml").write_text(explicit())
    plaid("validate", "...yaml", cwd=tmp_path)
    # and a plain stem is the name
    assert planned(tmp_path, text, name="plain.yaml")  # no error


@pytest.mark.parametrize("step_id", ["..", ".", "-a", "x" * (limits.STEP_ID_LENGTH_MAX + 1)])
def test_a_step_id_that_is_no_plain_name_is_refused(tmp_path, step_id):
    # step ids name files (<step>.pt) and TensorBoard folders (DIR/<name>/<seed>/<step>)
    line = f'id: "{step_id}"'
    text = explicit().replace("id: eval", line)
    msg = refusal(tmp_path, text)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{where(text, line)[7:]}"), msg
    assert "field 'id'" in msg


def test_a_strategy_whose_step_ids_grow_too_long_is_refused(tmp_path):
    names = [f"t{i}" + "x" * 90 for i in range(3)]  # each a valid task name
    text = ("version: 1\nname: long\nstrategy: plaid\norder: [" + ", ".join(names)
            + "]\ntasks:\n" + "".join(f"  {n}: {{terrain: flat}}\n" for n in names))
    msg = refusal(tmp_path, text)
    assert re.search(r"c\.yaml:4:\d+: field 'order\[\d\]'", msg), msg
    assert "shorter names" in msg


# ----------------------------------------------------------------------------------------
# 3. seeds are 0 .. 2**31 - 1 (numpy's and torch's seeds)
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("seeds", ["[-2]", "[0, 2147483648]"])
def test_seeds_out_of_range_are_refused(tmp_path, seeds):
    text = explicit().replace("seeds: [0]", f"seeds: {seeds}")
    msg = refusal(tmp_path, text)
    assert re.match(rf".*c\.yaml:{where(text, 'seeds:')[7:]}\d+: field 'defaults\.seeds\[\d\]'",
                    msg), msg
    assert says(msg, limits.SEED_MAX) or "greater than or equal to 0" in msg


def test_a_negative_seed_is_refused_on_the_command_line(plaid, tmp_path):
    text = explicit().replace("seeds: [0]", "seeds: [-2]")
    msg = refused_by_cli(plaid, tmp_path, text)
    assert "field 'defaults.seeds[0]'" in msg


# ----------------------------------------------------------------------------------------
# 4. sizes that validate but cannot be allocated, and budgets
# ----------------------------------------------------------------------------------------
def test_a_horizon_too_long_is_refused_on_the_command_line(plaid, tmp_path):
    text = explicit(settings="{num_envs: 4, horizon: 100000000000, minibatch: 64}")
    msg = refused_by_cli(plaid, tmp_path, text)
    assert where(text, "horizon: 100000000000") in msg and "defaults.settings" in msg
    assert "horizon" in msg and says(msg, limits.HORIZON_MAX)


def test_a_network_too_wide_is_refused_on_the_command_line(plaid, tmp_path):
    text = explicit().replace("learn: {task: flat, budget: 256}",
                              "learn: {task: flat, budget: 256, network: "
                              "{hidden: [100000000, 100000000]}}")
    msg = refused_by_cli(plaid, tmp_path, text)
    assert where(text, "network:") in msg and "step 'flat' field 'learn.network.hidden" in msg
    assert says(msg, limits.HIDDEN_WIDTH_MAX)


@pytest.mark.parametrize("settings, words", [
    ("{num_envs: 1024, horizon: 100000, minibatch: 64}", ["num_envs", "horizon",
                                                          limits.ROLLOUT_SAMPLES_MAX]),
    ("{num_envs: 2000, horizon: 32, minibatch: 64}", ["num_envs", limits.NUM_ENVS_MAX]),
    ("{num_envs: 4, horizon: 32, minibatch: 100000000}", ["minibatch"]),
    ("{num_envs: 4, horizon: 32, minibatch: 64, epochs: 100000000}", ["epochs"]),
    ("{num_envs: 4, horizon: 32, minibatch: 64, lr: .inf}", ["lr", "finite"]),
])
def test_ppo_sizes_out_of_bounds_are_refused(tmp_path, settings, words):
    text = explicit(settings=settings)
    msg = refusal(tmp_path, text)
    assert where(text, "settings:") in msg and "field 'defaults.settings'" in msg, msg
    assert gives(msg, words), msg


@pytest.mark.parametrize("settings, words", [
    ("{buffer_size: 100000000000}", ["buffer_size", limits.BUFFER_SAMPLES_MAX]),
    ("{buffer_size: 2000, learning_starts: 5000}", ["learning_starts", "buffer_size"]),
    ("{buffer_size: 2000, batch_size: 4096}", ["batch_size", "buffer_size"]),
])
def test_ptd_sizes_out_of_bounds_are_refused(tmp_path, settings, words):
    text = explicit().replace("learn: {task: flat, budget: 256}",
                              f"learn: {{task: flat, budget: 256, learner: ptd, "
                              f"settings: {settings}}}")
    msg = refusal(tmp_path, text)
    assert where(text, "learner: ptd") in msg and "step 'flat' field 'learn.settings'" in msg
    assert gives(msg, words), msg


@pytest.mark.parametrize("settings, words", [
    ("{num_envs: 4, horizon: 1000000, minibatch: 64}", ["horizon"]),
    ("{num_envs: 4, horizon: 16, minibatch: 64, buffer_size: 100000000000}", ["buffer_size"]),
])
def test_distill_sizes_out_of_bounds_are_refused(tmp_path, settings, words):
    text = explicit().replace(DTINY, settings)
    msg = refusal(tmp_path, text)
    assert "field 'defaults.distill_settings'" in msg and gives(msg, words), msg


BIG = "100000000000000000000000000000"  # 1e29 as YAML writes an integer


@pytest.mark.parametrize("edit", [
    lambda t: t.replace("learn: {task: flat, budget: 256}",
                        f"learn: {{task: flat, budget: {BIG}}}"),
    lambda t: t.replace("learner: ppo", f"learner: ppo\n  budget: {BIG}"),
    lambda t: t + f"budgets:\n  huge: {{learn: {BIG}, transfer: 1, distill: 1}}\n",
    lambda t: t + f"budgets:\n  smoke: {{transfer: {limits.SAMPLES_MAX + 1}}}\n",
])
def test_a_budget_out_of_bounds_is_refused(tmp_path, edit):
    text = edit(explicit())
    msg = refusal(tmp_path, text)
    assert re.search(r"c\.yaml:\d+:\d+: (step 'flat' )?field '(learn|defaults)?\.?budget"
                     r"|field 'budgets\.(huge|smoke)\.(learn|transfer)'", msg), msg
    assert says(msg, limits.SAMPLES_MAX), msg


@pytest.mark.parametrize("flags, words", [
    (["--budget", "1e29"], ["--budget 1e29"]),
    (["--budget", BIG], [f"--budget {BIG}", limits.SAMPLES_MAX]),
    (["--set", f"budget={BIG}"], [f"--set budget={BIG}", limits.SAMPLES_MAX]),
    (["--set", "budget=1e29"], ["--set budget=1e29"]),
    (["--set", f"incline.budget={BIG}"], ["incline", limits.SAMPLES_MAX]),
    (["--set", "horizon=100000000000"], ["--set horizon=100000000000", "horizon"]),
    (["--set", "incline.horizon=100000000000"], ["--set incline.horizon", "horizon"]),
    (["--set", "episodes=1000"], ["--set episodes=1000", limits.EVAL_EPISODES_MAX]),
    (["--set", "eval.seconds=1000"], ["--set eval.seconds=1000",
                                      limits.EVAL_SECONDS_MAX]),
])
def test_an_override_out_of_bounds_names_its_flag(tmp_path, flags, words):
    text = explicit()
    sets = [flags[1]] if flags[0] == "--set" else None
    budget = flags[1] if flags[0] == "--budget" else None
    msg = refusal(tmp_path, text, budget=budget, sets=sets)
    assert gives(msg, words), msg


def test_an_override_is_checked_with_the_settings_it_joins(tmp_path):
    # 1024 envs x 2048 steps is over the rollout bound; 4 x 2048 is not
    assert planned(tmp_path, explicit(), sets=["horizon=2048"])
    msg = refusal(tmp_path, explicit(), sets=["num_envs=1024", "horizon=2048"])
    assert "--set horizon=2048" in msg and "num_envs" in msg


def test_an_override_out_of_bounds_is_exit_code_2(plaid, tmp_path):
    msg = refused_by_cli(plaid, tmp_path, explicit(), "--set", "horizon=100000000000",
                         command="plan")
    assert "--set horizon=100000000000" in msg


@pytest.mark.parametrize("edit, fld", [
    (lambda t: t.replace("episodes: 1,", f"episodes: {limits.EVAL_EPISODES_MAX + 1},"),
     "defaults.eval.episodes"),
    (lambda t: t.replace("seconds: 0.5", "seconds: 101"), "defaults.eval.seconds"),
    (lambda t: t.replace("seconds: 0.5", "seconds: 0.01"), "defaults.eval.seconds"),
    (lambda t: t.replace("tasks: [flat, incline]}", "tasks: [flat, incline], episodes: 257}"),
     "evaluate.episodes"),
])
def test_evaluation_bounds_are_the_command_lines(tmp_path, edit, fld):
    msg = refusal(tmp_path, edit(explicit()))
    assert fld in msg, msg


def test_the_bounds_are_the_models_bounds():
    """One bound per quantity: the models take theirs from plaid_cli.limits."""
    from plaid_cli.curriculum.schema import BudgetPreset, EvalSettings
    from plaid_cli.curriculum.specs import EvaluateSpec
    from plaid_cli.learn.distill import DistillSettings
    from plaid_cli.learn.ppo import PPOSettings
    from plaid_cli.learn.ptd import PTDSettings

    def le(model, name):
        """The field's upper bound, on the field or on its type (``Samples | None``)."""
        f = model.model_fields[name]
        found = [m.le for m in f.metadata if hasattr(m, "le")]
        todo = [f.annotation]
        while todo and not found:
            tp = todo.pop()
            found = [m.le for x in getattr(tp, "__metadata__", ())
                     for m in getattr(x, "metadata", [x]) if hasattr(m, "le")]
            todo += typing.get_args(tp)
        return found[0]

    assert le(EvalSettings, "episodes") == le(EvaluateSpec, "episodes") \
        == limits.EVAL_EPISODES_MAX
    assert le(EvalSettings, "seconds") == le(EvaluateSpec, "seconds") \
        == limits.EVAL_SECONDS_MAX
    assert le(BudgetPreset, "learn") == limits.SAMPLES_MAX
    assert le(PPOSettings, "horizon") == le(DistillSettings, "horizon") == limits.HORIZON_MAX
    assert le(PPOSettings, "num_envs") == limits.NUM_ENVS_MAX
    assert le(PPOSettings, "minibatch") == le(DistillSettings, "minibatch") \
        == le(PTDSettings, "batch_size") == limits.MINIBATCH_MAX


# ----------------------------------------------------------------------------------------
# 5. --budget wins over the file's budgets
# ----------------------------------------------------------------------------------------
def test_command_line_budget_wins_over_a_steps_own_budget(tmp_path):
    text = explicit(budget=100000)  # flat: budget 100000; incline, both: 128
    steps = planned(tmp_path, text, budget="256")
    assert {s: p.step.params["samples"] for s, p in steps.items() if "samples" in
            p.step.params} == {"flat": 256, "incline": 256, "both": 256}
    # a preset is resolved for each step's kind
    kinds = {"flat": "learn", "incline": "transfer", "both": "distill"}
    steps = planned(tmp_path, text, budget="smoke")
    assert {s: steps[s].step.params["samples"] for s in kinds} == \
        {s: BUILTIN_BUDGETS["smoke"][k] for s, k in kinds.items()}
    # a step's own --set STEP.budget wins over --budget
    steps = planned(tmp_path, text, budget="256", sets=["incline.budget=512"])
    assert steps["incline"].step.params["samples"] == 512
    assert steps["flat"].step.params["samples"] == 256
    # --set budget=X is the file's defaults.budget: steps with their own keep them
    steps = planned(tmp_path, text, sets=["budget=256"])
    assert steps["flat"].step.params["samples"] == 100000
    assert steps["incline"].step.params["samples"] == 128


def test_a_budget_kind_follows_the_command_line_budget(tmp_path):
    # `budget: transfer` on a step from scratch: the default preset's transfer count (as
    # transfer_vs_scratch.yaml compares a transfer with a scratch run of the same budget)
    text = explicit(budget="transfer")
    quick = BUILTIN_BUDGETS["quick"]
    assert planned(tmp_path, text, budget="quick")["flat"].step.params["samples"] == \
        quick["transfer"] != quick["learn"]
    assert planned(tmp_path, text, budget="256")["flat"].step.params["samples"] == 256


def test_command_line_budget_fingerprints_like_the_file_with_every_budget_edited(tmp_path):
    text = explicit(budget=100000)
    every = explicit(budget=256).replace("budget: 128", "budget: 256")
    over = {s: p.fingerprint for s, p in planned(tmp_path, text, budget="256").items()}
    assert over == {s: p.fingerprint for s, p in planned(tmp_path, every).items()}


def test_plan_shows_the_command_line_budget(plaid, tmp_path):
    (tmp_path / "c.yaml").write_text(explicit(budget=100000))
    p = plaid("plan", "c.yaml", "--runs", "runs", "--budget", "256", cwd=tmp_path)
    assert "100,000" not in p.stdout and "100000" not in p.stdout, p.stdout
    assert "256" in p.stdout
