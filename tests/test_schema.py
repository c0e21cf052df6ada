"""The curriculum schema (issue 5, issue 13): its literal lists against the packages they
name, each step spec's own references, the checks across keys. Pure Python."""

from __future__ import annotations

import typing

import pytest
import yaml

from plaid_cli.curriculum import fields, loads
from plaid_cli.curriculum.schema import Curriculum, TaskDef
from plaid_cli.curriculum.source import FormError
from plaid_cli.curriculum.specs import SPECS, InjectSpec, LearnSpec, Step
from plaid_cli.curriculum.strategies import EXPANSIONS
from plaid_cli.errors import ConfigError

from curriculum_helpers import BASE, error_of, line_of


# ----------------------------------------------------------------------------------------
# one set of literal lists, checked against the packages they name
# ----------------------------------------------------------------------------------------
def test_terrains_tasks_features_and_rewards_match_the_simulator():
    from plaid_cli.sim import observations, rewards, tasks, terrain

    assert fields.TERRAIN_KINDS == tuple(terrain.TERRAINS)
    assert fields.BUILTIN_TASK_NAMES == tuple(tasks.BUILTIN_TASKS)
    assert fields.FEATURE_GROUPS == tuple(observations.GROUP_ORDER)
    assert fields.REWARDS == tuple(rewards.PRESETS)


def test_learners_and_inject_inits_match_the_learning_code():
    # these import torch (the curriculum package itself must not)
    from plaid_cli.learn.train import learners
    from plaid_cli.policy.inject import inject

    assert set(fields.LEARNERS) == set(learners()) - {"distill"}
    assert typing.get_args(typing.get_type_hints(inject)["init"]) == fields.INJECT_INITS


def literals(model, name):
    return typing.get_args(typing.get_args(model.model_fields[name].annotation)[0]) \
        or typing.get_args(model.model_fields[name].annotation)


def test_the_models_take_their_literals_from_the_constants():
    assert typing.get_args(TaskDef.model_fields["terrain"].annotation) == fields.TERRAIN_KINDS
    assert literals(Curriculum, "strategy") == fields.STRATEGIES
    assert literals(LearnSpec, "learner") == fields.LEARNERS
    assert literals(LearnSpec, "reward") == fields.REWARDS
    assert typing.get_args(InjectSpec.model_fields["init"].annotation) == fields.INJECT_INITS
    assert typing.get_args(fields.Feature) == fields.FEATURE_GROUPS


def test_every_kind_has_a_spec_and_every_strategy_an_expansion():
    assert tuple(SPECS) == fields.STEP_KINDS
    assert [k for k in Step.model_fields if k in SPECS] == list(fields.STEP_KINDS)
    for kind, spec in SPECS.items():
        assert spec.kind == kind and Step.model_fields[kind].annotation == spec | None
    assert tuple(EXPANSIONS) == fields.STRATEGIES
    assert [k for k, s in SPECS.items() if s.trains] == ["learn", "distill"]
    assert [k for k, s in SPECS.items() if not s.makes_policy] == ["evaluate"]


# ----------------------------------------------------------------------------------------
# each spec names its own references
# ----------------------------------------------------------------------------------------
def test_each_spec_names_its_policy_and_task_references():
    steps = {s["id"]: Step.model_validate(s) for s in yaml.safe_load(BASE)["steps"]}
    refs = {sid: (s.spec.policy_refs(), s.spec.task_refs()) for sid, s in steps.items()}
    assert refs == {
        "flat": ([], [("learn.task", "flat")]),
        "flat-sighted": ([("inject.from", "flat")], []),
        "incline": ([("learn.from", "flat-sighted")], [("learn.task", "steep")]),
        "flat+incline": ([("distill.experts.flat", "flat-sighted"),
                          ("distill.experts.steep", "incline"), ("distill.init", "incline")],
                         [("distill.experts.flat", "flat"), ("distill.experts.steep", "steep")]),
        "eval": ([("evaluate.policies[0]", "flat+incline"), ("evaluate.policies[1]", "flat")],
                 [("evaluate.tasks[0]", "flat"), ("evaluate.tasks[1]", "steep")]),
    }
    many = Step.model_validate({"id": "x", "learn": {"tasks": ["flat", "gaps"]}})
    assert many.spec.task_refs() == [("learn.tasks[0]", "flat"), ("learn.tasks[1]", "gaps")]
    assert Step.model_validate({"id": "e", "evaluate": {"policies": ["a.pt"]}}).spec.task_refs() \
        == []
    assert [SPECS[k].start_param for k in fields.STEP_KINDS] == ["from", "from", "init", None]


# ----------------------------------------------------------------------------------------
# checks across keys (part of the Curriculum model)
# ----------------------------------------------------------------------------------------


def test_type_error(tmp_path):
    text = BASE.replace("budget: smoke", "budget: [1]")
    msg = error_of(tmp_path, text)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:4:11: field 'defaults.budget'")
    assert "sample count" in msg
    text = BASE.replace("features: [terrain]", "features: terrain")
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, 'features: terrain')}:" in msg
    assert "step 'flat-sighted' field 'inject.features'" in msg and "list" in msg


@pytest.mark.parametrize("extra,found", [("    learn: {task: flat}\n", "found learn and inject"),
                                         (None, "found none")])
def test_step_needs_exactly_one_kind(tmp_path, extra, found):
    inj = "    inject: {from: flat, features: [terrain]}\n"
    text = BASE.replace(inj, inj + extra if extra else "")
    msg = error_of(tmp_path, text)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{line_of(text, 'id: flat-sighted')}:5: "
                          "step 'flat-sighted'")
    assert "exactly one kind" in msg and found in msg


def test_steps_and_strategy_are_exclusive(tmp_path):
    msg = error_of(tmp_path, BASE + "strategy: plaid\norder: [flat]\n")
    assert f":{line_of(BASE + 'strategy: plaid', 'strategy: plaid')}:1: field 'strategy'" in msg
    msg = error_of(tmp_path, "version: 1\n")
    assert "give either `steps:`" in msg


STRATEGY = "version: 1\nstrategy: plaid\norder: [flat, incline]\n"


@pytest.mark.parametrize("text,where,words", [
    ("version: 1\nsteps: [{id: a, learn: {task: flat}}]\norder: [flat]\n", ":3:1: field 'order'",
     "`order:` belongs to a `strategy:`"),
    ("version: 1\nstrategy: plaid\n", ":2:1: field 'strategy'", "needs a task `order:`"),
    (STRATEGY.replace("plaid", "parallel") + "start: models/flat.pt\n", ":4:1: field 'start'",
     "takes no `start:` policy"),
    (STRATEGY + "start: flat\n", ":4:8: field 'start'", "ending in .pt; got 'flat'"),
    (STRATEGY + "budgets: {learn: {learn: 1}}\n", ":4:11: field 'budgets.learn'",
     "'learn' names a budget kind (learn, transfer, distill)"),
    (STRATEGY + "budgets: {mine: {learn: 1}}\n", ":4:17: field 'budgets.mine'",
     "missing transfer, distill"),
    (STRATEGY + "defaults: {budget: smok}\n", ":4:20: field 'defaults.budget'",
     "unknown budget preset 'smok' (did you mean 'smoke'?)"),
])
def test_form_checks_are_located(text, where, words):
    with pytest.raises(ConfigError) as info:
        loads(text, "c", file="c.yaml")
    assert str(info.value).startswith("c.yaml" + where), str(info.value)
    assert words in str(info.value)


def test_form_check_without_a_file_still_names_the_field():
    with pytest.raises(FormError) as info:
        Curriculum.model_validate({"version": 1, "name": "x", "strategy": "plaid"})
    assert isinstance(info.value, ConfigError)
    assert str(info.value).startswith("field 'strategy': a strategy needs a task `order:`")
    assert info.value.loc == ("strategy",) and info.value.key
