"""Compiling a curriculum (issue 5): the shipped curricula, strategy expansion, defaults,
reference and feature checks with located errors, and a property over mutated files. Pure
Python: no torch, no simulator."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plaid_cli.curriculum import (
    DAG,
    CycleError,
    MemoryStore,
    compile_curriculum,
    load_curriculum,
    plan,
)
from plaid_cli.curriculum.schema import BUILTIN_BUDGETS
from plaid_cli.errors import ConfigError

from curriculum_helpers import (BASE, ROOT, SHIPPED, by_id, compile_text, error_of, line_of,
                                write)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_curricula_load_compile_and_plan(name):
    cur = load_curriculum(ROOT / "curricula" / f"{name}.yaml")
    assert cur.name == name
    steps = compile_curriculum(cur)
    planned = plan(steps, MemoryStore(), root=ROOT)
    assert [p.step.id for p in planned] == [s.id for s in steps]
    # an empty store: everything runs (quickstart's input file may not be trained yet)
    assert all(p.reason in ("missing", "blocked") for p in planned)
    assert all(len(p.fingerprint) == 64 for p in planned)
    assert steps[-1].kind == "evaluate"
    seen = set()
    for s in steps:  # topological: parents come first
        assert set(s.parents) <= seen
        seen.add(s.id)


def test_plaid_reset_std_is_plaid_with_every_transfer_reset():
    """The same steps as plaid.yaml; the transfers (only) carry reset_std 0.2, so the steps
    before the first transfer keep plaid.yaml's fingerprints (a run reuses them)."""
    a = compile_curriculum(load_curriculum(ROOT / "curricula" / "plaid.yaml"))
    b = compile_curriculum(load_curriculum(ROOT / "curricula" / "plaid_reset_std.yaml"))
    assert [s.id for s in a] == [s.id for s in b]
    fa = {p.step.id: p.fingerprint for p in plan(a, MemoryStore(), root=ROOT)}
    fb = {p.step.id: p.fingerprint for p in plan(b, MemoryStore(), root=ROOT)}
    for sa, sb in zip(a, b):
        transfer = sa.kind == "learn" and sa.params["from"] is not None
        assert sb.params.get("reset_std") == (0.2 if transfer else None)
        assert {k: v for k, v in sb.params.items() if k != "reset_std"} == sa.params
    assert fa["learn-flat"] == fb["learn-flat"] and fa["inject-terrain"] == fb["inject-terrain"]
    assert fa["learn-incline"] != fb["learn-incline"]


@pytest.mark.parametrize("name", ["plaid", "multitasker", "parallel", "tl_only"])
def test_paper_curricula_use_paper_order_and_one_budget_tier(name):
    # every method at the tier of the shipped five-skill run, so they compare
    cur = load_curriculum(ROOT / "curricula" / f"{name}.yaml")
    assert cur.strategy == name
    assert cur.order == ["flat", "incline", "steps", "slopes", "gaps"]
    assert cur.defaults.budget == "hour"
    steps = compile_curriculum(cur)
    learns = [s for s in steps if s.kind == "learn"]
    assert learns[0].params["samples"] == BUILTIN_BUDGETS["hour"]["learn"]
    for s in steps:
        if s.kind == "distill":
            assert s.params["samples"] == BUILTIN_BUDGETS["hour"]["distill"]
    assert by_id(steps)["eval"].tasks == tuple(cur.order)


def test_quickstart_is_small_and_starts_from_shipped_walker():
    steps = compile_curriculum(load_curriculum(ROOT / "curricula" / "quickstart.yaml"))
    s = by_id(steps)
    assert s["flat-sighted"].inputs == ("models/flat.pt",)
    assert s["flat-sighted"].features == ("character", "terrain")
    total = sum(x.params.get("samples", 0) for x in steps)
    assert total <= 600_000  # measured: the whole quickstart run took 5 min on 2 cores
    assert s["flat+incline"].params["experts"]["flat"]["policy"] == {"path": "models/flat.pt"}
    assert s["eval"].params["episodes"] == 5 and s["eval"].params["seconds"] == 10.0


def strategy(tmp_path, name, order="[flat, incline, steps]", extra=""):
    text = f"version: 1\nstrategy: {name}\norder: {order}\ndefaults: {{budget: quick}}\n{extra}"
    return compile_text(tmp_path, text)


def kinds_ids(steps):
    return [(s.kind, s.id) for s in steps]


def experts(step):
    return {t: e["policy"]["step"] for t, e in step.params["experts"].items()}


def test_plaid_expansion(tmp_path):
    steps = strategy(tmp_path, "plaid")
    assert kinds_ids(steps) == [
        ("learn", "learn-flat"), ("inject", "inject-terrain"), ("learn", "learn-incline"),
        ("distill", "distill-flat+incline"), ("learn", "learn-steps"),
        ("distill", "distill-flat+incline+steps"), ("evaluate", "eval"),
    ]
    s = by_id(steps)
    assert s["learn-flat"].parents == () and s["learn-flat"].features == ("character",)
    assert s["learn-flat"].params["samples"] == 1_000_000  # a scratch learn
    assert s["inject-terrain"].parents == ("learn-flat",)
    assert s["learn-incline"].params["from"] == {"step": "inject-terrain"}
    assert s["learn-incline"].params["samples"] == 400_000  # a transfer
    # FACTS.md: old tasks' expert = the previous integrated policy, new task's = the new one
    assert experts(s["distill-flat+incline"]) == {"flat": "inject-terrain",
                                                  "incline": "learn-incline"}
    assert s["distill-flat+incline"].params["init"] == {"step": "learn-incline"}
    assert s["distill-flat+incline"].params["samples"] == 300_000
    assert s["learn-steps"].params["from"] == {"step": "distill-flat+incline"}
    assert experts(s["distill-flat+incline+steps"]) == {
        "flat": "distill-flat+incline", "incline": "distill-flat+incline", "steps": "learn-steps"}
    assert s["eval"].params["policies"] == [{"step": "distill-flat+incline+steps"}]
    assert s["eval"].tasks == ("flat", "incline", "steps")


def test_plaid_with_start_file_skips_the_first_learn(tmp_path):
    steps = strategy(tmp_path, "plaid", extra="start: models/flat.pt\n")
    s = by_id(steps)
    assert "learn-flat" not in s
    assert s["inject-terrain"].inputs == ("models/flat.pt",)
    assert s["inject-terrain"].features == ("character", "terrain")


def test_multitasker_expansion(tmp_path):
    steps = strategy(tmp_path, "multitasker")
    assert kinds_ids(steps) == [
        ("learn", "learn-flat"), ("inject", "inject-terrain"),
        ("learn", "learn-flat+incline"), ("learn", "learn-flat+incline+steps"),
        ("evaluate", "eval"),
    ]
    s = by_id(steps)
    assert s["learn-flat+incline"].tasks == ("flat", "incline")
    assert s["learn-flat+incline"].parents == ("inject-terrain",)
    assert s["learn-flat+incline+steps"].tasks == ("flat", "incline", "steps")
    assert s["learn-flat+incline+steps"].parents == ("learn-flat+incline",)
    assert s["eval"].parents == ("learn-flat+incline+steps",)


def test_parallel_expansion(tmp_path):
    steps = strategy(tmp_path, "parallel")
    assert kinds_ids(steps) == [
        ("learn", "learn-flat"), ("learn", "learn-incline"), ("learn", "learn-steps"),
        ("distill", "distill-flat+incline+steps"), ("evaluate", "eval"),
    ]
    s = by_id(steps)
    for t in ("flat", "incline", "steps"):
        assert s[f"learn-{t}"].parents == ()  # from scratch
        assert s[f"learn-{t}"].features == ("character", "terrain")  # sighted
    assert experts(s["distill-flat+incline+steps"]) == {
        "flat": "learn-flat", "incline": "learn-incline", "steps": "learn-steps"}


def test_tl_only_expansions(tmp_path):
    steps = strategy(tmp_path, "tl_only")
    assert kinds_ids(steps) == [
        ("learn", "learn-flat"), ("inject", "inject-terrain"), ("learn", "learn-incline"),
        ("learn", "learn-steps"), ("evaluate", "eval"),
    ]
    s = by_id(steps)
    assert s["learn-steps"].parents == ("learn-incline",)
    assert s["eval"].parents == ("learn-steps",)
    steps = strategy(tmp_path, "tl_only_distill")
    s = by_id(steps)
    assert [x.kind for x in steps][-2:] == ["distill", "evaluate"]
    assert experts(s["distill-flat+incline+steps"]) == {
        "flat": "inject-terrain", "incline": "learn-incline", "steps": "learn-steps"}
    assert s["eval"].parents == ("distill-flat+incline+steps",)


def test_strategy_unknown_task_in_order(tmp_path):
    text = "version: 1\nstrategy: plaid\norder: [flat, inclne]\n"
    msg = error_of(tmp_path, text)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:3:15: field 'order[1]'")
    assert "unknown task 'inclne'" in msg and "did you mean 'incline'" in msg


def test_explicit_compile_resolves_defaults(tmp_path):
    steps = compile_text(tmp_path, BASE)
    s = by_id(steps)
    assert [x.id for x in steps] == ["flat", "flat-sighted", "incline", "flat+incline", "eval"]
    assert s["flat"].params["samples"] == 2048 and s["flat"].params["learner"] == "ppo"
    assert s["incline"].params["tasks"] == [
        {"name": "steep", "terrain": "incline",
         "params": {"angle_min_deg": 25, "angle_max_deg": 30}}]
    assert s["eval"].params["episodes"] == 10
    assert s["flat+incline"].parents == ("flat-sighted", "incline")


def test_steps_may_be_listed_out_of_order(tmp_path):
    text = BASE.replace("""  - id: flat
    learn: {task: flat}
""", "") + "  - id: flat\n    learn: {task: flat}\n"
    assert [s.id for s in compile_text(tmp_path, text)][0] == "flat"


def test_budget_presets_and_ints(tmp_path):
    text = BASE.replace("budget: smoke", "budget: mine") + (
        "budgets:\n  mine: {learn: 7, transfer: 5, distill: 3}\n  smoke: {learn: 11}\n")
    s = by_id(compile_text(tmp_path, text))
    assert (s["flat"].params["samples"], s["incline"].params["samples"],
            s["flat+incline"].params["samples"]) == (7, 5, 3)
    s = by_id(compile_text(tmp_path, text.replace("budget: mine", "budget: smoke")))
    assert s["flat"].params["samples"] == 11 and s["incline"].params["samples"] == 2048
    s = by_id(compile_text(tmp_path, BASE.replace("budget: transfer", "budget: 12345")))
    assert s["incline"].params["samples"] == 12345


def test_validate_params_hook_locates_the_task(tmp_path):
    def hook(kind, params):
        if params.get("angle_min_deg", 0) > 24:
            raise ConfigError("angle_min_deg: too steep")

    msg = error_of(tmp_path, BASE, validate_params=hook)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{line_of(BASE, 'steep:')}:")
    assert "task 'steep' field 'params'" in msg and "too steep" in msg


def test_validate_settings_hook(tmp_path):
    seen = []

    def hook(which, values):
        seen.append(which)
        if "bogus" in values:
            raise ConfigError("unknown setting 'bogus'")

    compile_text(tmp_path, BASE, validate_settings=hook)
    assert seen == ["ppo", "ppo", "distill"]
    text = BASE.replace("learn: {task: flat}", "learn: {task: flat, settings: {bogus: 1}}")
    msg = error_of(tmp_path, text, validate_settings=hook)
    assert "step 'flat' field 'learn.settings'" in msg and "bogus" in msg


def test_compiler_imports_no_torch_or_mujoco():
    code = ("import sys, plaid_cli.curriculum as c; "
            "c.compile_curriculum(c.load_curriculum('curricula/plaid.yaml')); "
            "print(sorted(m for m in ('torch', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == "[]"


def test_unknown_step_reference(tmp_path):
    text = BASE.replace("from: flat-sighted", "from: flat-sightd")
    msg = error_of(tmp_path, text)
    line = line_of(text, "flat-sightd")
    col = text.splitlines()[line - 1].index("flat-sightd") + 1
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{line}:{col}: step 'incline' field 'learn.from'")
    assert "unknown step 'flat-sightd' (did you mean 'flat-sighted'?)" in msg


def test_unknown_task(tmp_path):
    text = BASE.replace("task: steep,", "task: stee,")
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, 'task: stee,')}:" in msg
    assert "step 'incline' field 'learn.task'" in msg and "did you mean 'steep'" in msg


def test_duplicate_ids(tmp_path):
    text = BASE.replace("id: flat+incline", "id: incline")
    msg = error_of(tmp_path, text)
    first = line_of(text, "id: incline")
    assert f"step 'incline' field 'id': duplicate step id 'incline' (first used at line {first})" in msg
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{first + 2}:")


def test_cycle_prints_path(tmp_path):
    text = BASE.replace("learn: {task: flat}", "learn: {task: flat, from: incline}")
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, 'from: incline')}:" in msg
    assert "step 'flat' field 'learn.from'" in msg
    assert "flat -> incline -> flat-sighted -> flat" in msg


def test_self_reference_is_a_cycle(tmp_path):
    msg = error_of(tmp_path, BASE.replace("learn: {task: flat}", "learn: {task: flat, from: flat}"))
    assert "cycle: flat -> flat" in msg


def test_feature_mismatch_in_distill(tmp_path):
    text = BASE.replace("init: incline}", "init: flat}")
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, 'init: flat}')}:" in msg
    assert "step 'flat+incline' field 'distill.init'" in msg
    assert "cannot see ['terrain']" in msg


def test_inject_of_present_features(tmp_path):
    text = BASE.replace("""  - id: incline
    learn: {task: steep, from: flat-sighted""", """  - id: again
    inject: {from: flat-sighted, features: [terrain]}
  - id: incline
    learn: {task: steep, from: flat-sighted""")
    msg = error_of(tmp_path, text)
    assert "step 'again' field 'inject.features'" in msg and "already reads ['terrain']" in msg
    assert f":{line_of(text, 'from: flat-sighted, features')}:" in msg


def test_learn_from_cannot_change_features(tmp_path):
    text = BASE.replace("from: flat-sighted, budget", "from: flat, features: [character, terrain], budget")
    msg = error_of(tmp_path, text)
    assert "step 'incline' field 'learn.features'" in msg and "inject step" in msg


def test_evaluate_of_missing_or_non_policy_step(tmp_path):
    msg = error_of(tmp_path, BASE.replace("policies: [flat+incline, flat]", "policies: [flat+incline, flt]"))
    assert "step 'eval' field 'evaluate.policies[1]': unknown step 'flt'" in msg
    text = BASE + "  - id: eval2\n    evaluate: {policies: [eval]}\n"
    msg = error_of(tmp_path, text)
    assert "step 'eval2' field 'evaluate.policies[0]'" in msg and "makes no policy" in msg


def test_dag_cycle_path_and_order():
    g: DAG[str] = DAG()
    for a, b in [("a", "b"), ("b", "c"), ("x", "c")]:
        g.add_edge(a, b)
    assert g.topological_order() == ["a", "b", "x", "c"]
    g.add_edge("c", "a")
    with pytest.raises(CycleError) as info:
        g.topological_order()
    assert info.value.path == ["a", "b", "c", "a"]


VALID = yaml.safe_load(BASE)


REF_FIELDS = [("learn", "from"), ("inject", "from"), ("distill", "init"), ("learn", "task")]


ODD = st.one_of(st.none(), st.integers(-3, 10**7), st.booleans(), st.floats(allow_nan=False),
                st.text(max_size=8), st.lists(st.integers(), max_size=2),
                st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _containers(obj, path=()):
    """Every (path, dict-or-list) in obj."""
    out = []
    if isinstance(obj, (dict, list)):
        out.append((path, obj))
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        for k, v in items:
            out += _containers(v, path + (k,))
    return out


@st.composite
def mutated(draw):
    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["delete", "rename", "retype", "unknown", "ref", "dup",
                                   "cycle"]))
        conts = _containers(doc)
        _, c = draw(st.sampled_from(conts))
        steps = doc.get("steps") if isinstance(doc, dict) else None
        if op in ("delete", "rename", "retype") and c:
            key = draw(st.sampled_from(list(c.keys()) if isinstance(c, dict) else range(len(c))))
            if op == "delete":
                del c[key]
            elif op == "rename" and isinstance(c, dict):
                c[draw(st.text(min_size=1, max_size=8))] = c.pop(key)
            else:
                c[key] = draw(ODD)
        elif op == "unknown" and isinstance(c, dict):
            c[draw(st.text(min_size=1, max_size=8))] = draw(ODD)
        elif op == "ref" and isinstance(steps, list) and steps:
            step = draw(st.sampled_from(steps))
            kind, fld = draw(st.sampled_from(REF_FIELDS))
            if isinstance(step, dict) and isinstance(step.get(kind), dict):
                step[kind][fld] = draw(st.text(max_size=10) | st.sampled_from(
                    ["flat", "incline", "eval", "x.pt", "flat-sighted"]))
        elif op == "dup" and isinstance(steps, list) and steps:
            steps.append(copy.deepcopy(draw(st.sampled_from(steps))))
        elif op == "cycle" and isinstance(steps, list) and len(steps) >= 2:
            i = draw(st.integers(0, len(steps) - 1))
            j = draw(st.integers(i, len(steps) - 1))
            a, b = steps[i], steps[j]
            if isinstance(a, dict) and isinstance(b, dict) and isinstance(a.get("learn"), dict):
                a["learn"]["from"] = b.get("id")
    return doc


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(doc=mutated())
def test_mutations_give_config_errors_or_plans(tmp_path, doc):
    path = tmp_path / "mut.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True, sort_keys=False))
    try:
        steps = compile_curriculum(load_curriculum(path))
    except ConfigError as exc:
        assert str(path) in str(exc)
        assert "\n" not in str(exc).strip()
        return
    planned = plan(steps, MemoryStore(), root=tmp_path)
    assert len(planned) == len(steps) >= 1
    assert all(p.reason in ("missing", "blocked") for p in planned)


def test_plaid_long_is_the_std_reset_recipe_with_long_transfers_and_more_gaps():
    """curricula/plaid_long.yaml: the transfers (defaults.transfer_settings) and the
    distillations carry episode_steps 3072, learn-gaps its own budget (overrides:); every
    other parameter is plaid_reset_std.yaml's, and learn-flat/inject-terrain keep their
    fingerprints (reused from the finished runs)."""
    a = compile_curriculum(load_curriculum(ROOT / "curricula" / "plaid_reset_std.yaml"))
    b = compile_curriculum(load_curriculum(ROOT / "curricula" / "plaid_long.yaml"))
    assert [s.id for s in a] == [s.id for s in b]
    for sa, sb in zip(a, b):
        pa, pb = dict(sa.params), dict(sb.params)
        long = sa.kind == "distill" or (sa.kind == "learn" and pa["from"] is not None)
        if long:
            assert pb["settings"].pop("episode_steps") == 3072
        assert "episode_steps" not in pb.get("settings", {})
        if sa.id == "learn-gaps":
            assert (pa.pop("samples"), pb.pop("samples")) == (600_000, 1_200_000)
        if sa.kind == "evaluate":
            assert pb.pop("seconds") == 100 and pa.pop("seconds") == 20
        assert pa == pb, sa.id
    fa = {p.step.id: p.fingerprint for p in plan(a, MemoryStore(), root=ROOT)}
    fb = {p.step.id: p.fingerprint for p in plan(b, MemoryStore(), root=ROOT)}
    assert fa["learn-flat"] == fb["learn-flat"] and fa["inject-terrain"] == fb["inject-terrain"]


TRANSFER_SETTINGS = """\
version: 1
name: t
defaults:
  budget: smoke
  settings: {num_envs: 4, horizon: 32}
  transfer_settings: {episode_steps: 1024, horizon: 64}
strategy: plaid
order: [flat, incline]
"""


def test_transfer_settings_go_over_settings_in_transfers_only(tmp_path):
    s = by_id(compile_text(tmp_path, TRANSFER_SETTINGS))
    assert s["learn-flat"].params["settings"] == {"num_envs": 4, "horizon": 32}
    assert s["learn-incline"].params["settings"] == {"num_envs": 4, "horizon": 64,
                                                     "episode_steps": 1024}
    assert "episode_steps" not in s["distill-flat+incline"].params["settings"]
    # a step with another learner does not take the default learner's transfer settings
    other = TRANSFER_SETTINGS + "overrides:\n  learn-incline: {learner: ptd}\n"
    assert "episode_steps" not in by_id(compile_text(tmp_path, other))[
        "learn-incline"].params["settings"]


def test_bad_transfer_setting_is_reported_at_its_line(tmp_path):
    from plaid_cli.learn.registry import validate_settings  # the runner's real check
    text = TRANSFER_SETTINGS.replace("episode_steps: 1024", "episode_steps: 0")
    msg = error_of(tmp_path, text, validate_settings=validate_settings)
    assert f":{line_of(text, 'transfer_settings')}:" in msg
    assert "transfer_settings" in msg and "episode_steps" in msg and "learn-incline" in msg


def test_file_overrides_set_expanded_steps_and_the_command_line_wins(tmp_path):
    text = TRANSFER_SETTINGS + "overrides:\n  learn-incline: {budget: 5000, gamma: 0.9}\n"
    s = by_id(compile_text(tmp_path, text))
    assert s["learn-incline"].params["samples"] == 5000
    assert s["learn-incline"].params["settings"]["gamma"] == 0.9
    assert s["distill-flat+incline"].params["samples"] == BUILTIN_BUDGETS["smoke"]["distill"]
    from plaid_cli.curriculum.overrides import parse_overrides, apply_overrides
    cur = load_curriculum(write(tmp_path, text))
    cur, per_step = apply_overrides(cur, parse_overrides(["learn-incline.budget=7000"]))
    s = by_id(compile_curriculum(cur, step_overrides=per_step))
    assert s["learn-incline"].params["samples"] == 7000
    assert s["learn-incline"].params["settings"]["gamma"] == 0.9


@pytest.mark.parametrize("entry, words", [
    ("learn-inclin: {budget: 5000}", ["unknown step 'learn-inclin'", "learn-incline"]),
    ("eval: {budget: 5000}", ["evaluate step", "its keys are"]),
])
def test_bad_file_override_names_its_line(tmp_path, entry, words):
    text = TRANSFER_SETTINGS + f"overrides:\n  {entry}\n"
    msg = error_of(tmp_path, text)
    assert f":{line_of(text, entry.split(':')[0] + ':')}:" in msg
    for w in words:
        assert w in msg, msg


def test_overrides_belong_to_a_strategy(tmp_path):
    text = BASE.replace("version: 1\n", "version: 1\nname: b\n") + \
        "overrides:\n  incline: {budget: 5000}\n"
    msg = error_of(tmp_path, text)
    assert "strategy" in msg and f":{line_of(text, 'overrides:')}:" in msg


@pytest.mark.parametrize("method", ["plaid", "multitasker", "parallel", "tl_only",
                                    "tl_only_distill"])
def test_the_paper_protocol_files_compile_to_the_paper_protocol(method):
    """curricula/paper/*.yaml: every learn step is PTD at the paper's constant exploration
    std, the terrainrl reward everywhere, every fresh network outputs the action itself,
    the final evaluation runs 100 s episodes; the strategy is the method's."""
    cur = load_curriculum(ROOT / "curricula" / "paper" / f"{method}.yaml")
    assert cur.name == f"paper_{method}" and cur.strategy == method
    steps = compile_curriculum(cur)
    learns = [s for s in steps if s.kind == "learn"]
    assert learns
    for s in learns:
        assert s.params["learner"] == "ptd" and s.params["settings"]["noise_std"] == 0.2
        if s.params["from"] is None:
            assert s.params["network"] == {"action_prior": "none"}
    for s in steps:
        if s.kind in ("learn", "distill"):
            assert s.params["reward"] == "terrainrl"
    assert steps[-1].params["seconds"] == 100
