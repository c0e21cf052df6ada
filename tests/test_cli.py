"""The command line, run as a user runs it: a real process, its exit code and its output."""

from __future__ import annotations

import json

from PIL import Image


def test_version_is_the_packages_and_the_changelogs(plaid):
    import re
    from pathlib import Path

    from plaid_cli import __version__

    root = Path(__file__).resolve().parent.parent
    declared = re.search(r'^version = "([^"]+)"', (root / "pyproject.toml").read_text(), re.M)
    assert declared and declared.group(1) == __version__
    assert f"## [{__version__}]" in (root / "CHANGELOG.md").read_text()
    cited = re.search(r"^version: (\S+)$", (root / "CITATION.cff").read_text(), re.M)
    assert cited and cited.group(1) == __version__
    assert f"plaid {__version__}" in plaid("--version").stdout


def test_env_list_json_names_every_task_with_its_spaces(plaid):
    rows = json.loads(plaid("env", "list", "--json").stdout)
    assert [r["task"] for r in rows] == ["flat", "incline", "steps", "slopes", "gaps", "mixed"]
    gaps = rows[4]
    assert gaps["id"] == "plaid/Biped2D-Gaps-v0"
    assert gaps["observation"] == {"character": 51, "terrain": 50}
    assert gaps["action"]["shape"] == [11]
    assert gaps["params"]["width_min"] == 0.25 and gaps["params"]["depth_max"] == 0.9


def test_env_list_table(plaid):
    assert "plaid/Biped2D-Slopes-v0" in plaid("env", "list").stdout.replace("\n", "")


def test_render_reference_gif(plaid, tmp_path):
    out = tmp_path / "sub" / "gaps.gif"
    plaid("render", "--task", "gaps", "-o", str(out), "--seconds", "0.5")
    im = Image.open(out)
    assert im.n_frames == 15 and im.size == (640, 360)


def test_unknown_task_is_a_clear_error_not_a_traceback(plaid, tmp_path):
    proc = plaid("render", "--task", "gapz", "-o", str(tmp_path / "x.gif"), check=False)
    assert proc.returncode == 2
    assert "unknown task 'gapz'" in proc.stderr and "gaps" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not (tmp_path / "x.gif").exists()


def test_bad_output_suffix_is_a_clear_error(plaid, tmp_path):
    proc = plaid("render", "-o", str(tmp_path / "x.avi"), "--seconds", "0.2", check=False)
    assert proc.returncode == 2 and "x.avi" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_usage_error_exit_code(plaid):
    proc = plaid("render", "--seconds", "-3", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_eval_scores_the_same_episodes_under_both_reward_presets(plaid, tmp_path):
    out = tmp_path / "e.json"
    p = plaid("eval", "models/flat.pt", "--tasks", "flat", "--episodes", "2", "--seconds", "1",
              "--reward", "paper,terrainrl", "--json", str(out))
    assert "(terrainrl)" in p.stdout.replace("\n", "")
    (r,) = json.loads(out.read_text())
    assert r["avg_reward_paper"] == r["avg_reward"] and r["reward"] == "paper"
    assert 0 < r["avg_reward_terrainrl"] <= 1 and r["avg_reward_terrainrl"] != r["avg_reward"]
    only = json.loads((plaid("eval", "models/flat.pt", "--tasks", "flat", "--episodes", "2",
                             "--seconds", "1", "--reward", "terrainrl", "--json", str(out),
                             "--force")
                       and out).read_text())[0]
    assert only["avg_reward"] == r["avg_reward_terrainrl"]  # the same episodes, rescored
    bad = plaid("eval", "models/flat.pt", "--reward", "bogus", check=False)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and "preset" in bad.stderr


def test_render_a_policy_on_several_terrains_in_one_gif(plaid, tmp_path):
    one, two = tmp_path / "one.gif", tmp_path / "two.gif"
    plaid("render", "models/flat.pt", "--task", "flat", "--seconds", "0.5", "-o", str(one))
    plaid("render", "models/flat.pt", "--task", "flat,steps", "--seconds", "0.5", "-o", str(two))
    assert Image.open(two).n_frames == 2 * Image.open(one).n_frames


def test_help_lists_each_options_choices(plaid):
    env = {"COLUMNS": "200"}  # one line per option, whatever the terminal
    assert "ppo|ptd" in plaid("train", "--help", env=env).stdout
    assert "paper|terrainrl" in plaid("train", "--help", env=env).stdout
    assert "paper|terrainrl" in plaid("eval", "--help", env=env).stdout
    assert "text|mermaid|dot" in plaid("plan", "--help", env=env).stdout
    assert "local|ray" in plaid("run", "--help", env=env).stdout
    assert "zero|small" in plaid("inject", "--help", env=env).stdout


def test_the_choices_are_the_registries():
    from plaid_cli import cli
    from plaid_cli.learn.registry import learners
    from plaid_cli.sim.rewards import PRESETS

    assert {c.value for c in cli.Learner} == set(learners()) - {"distill"}
    assert [c.value for c in cli.RewardPreset] == list(PRESETS)
    assert str(cli.Learner.ptd) == f"{cli.Learner.ptd}" == "ptd"


def test_a_word_not_among_the_choices_is_a_usage_error_naming_them(plaid, tmp_path):
    wide = {"COLUMNS": "200"}  # the usage error's box unwrapped
    p = plaid("plan", "curricula/quickstart.yaml", "--format", "svg", check=False, env=wide)
    assert p.returncode == 2 and "'text', 'mermaid', 'dot'" in p.stderr
    p = plaid("train", "-o", tmp_path / "x.pt", "--reward", "nice", check=False, env=wide)
    assert p.returncode == 2 and "'paper', 'terrainrl'" in p.stderr
    assert not (tmp_path / "x.pt").exists()


def test_train_algo_distill_points_to_plaid_distill(plaid, tmp_path):
    for args in (["--algo", "distill"], ["--algo=distill"]):
        p = plaid("train", "-o", tmp_path / "x.pt", *args, check=False)
        assert p.returncode == 2 and p.stdout == ""
        (line,) = p.stderr.strip().splitlines()  # one paragraph
        assert line.startswith("error: ") and "plaid distill --experts" in line
    assert not (tmp_path / "x.pt").exists()


def test_runs_option_is_where_run_steps_are_found(plaid, tmp_path):
    runs = tmp_path / "elsewhere"
    for cmd in (["eval", "plaid:learn-flat", "--episodes", "1"],
                ["render", "plaid:learn-flat", "-o", tmp_path / "x.gif"]):
        p = plaid(*cmd, "--runs", runs, check=False)
        assert p.returncode == 2 and f"under {runs}" in p.stderr
    p = plaid("validate", "curricula/quickstart.yaml", "--runs", runs)
    assert "valid" in p.stdout and not runs.exists()


def test_python_dash_m_plaid_cli_is_the_cli():
    import subprocess
    import sys

    from plaid_cli import __version__

    p = subprocess.run([sys.executable, "-m", "plaid_cli", "--version"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == f"plaid {__version__}", p.stderr


def test_help_starts_without_torch_or_mujoco():
    """``plaid --help`` (with shell completion on) imports neither: it stays fast."""
    import subprocess
    import sys

    code = ("import sys\nfrom plaid_cli.cli import main\nsys.argv = ['plaid', '--help']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'mujoco') if m in sys.modules), file=sys.stderr)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.stderr.strip().splitlines()[-1] == "[]", p.stderr
    assert "--install-completion" in p.stdout and "--show-completion" in p.stdout


def test_shell_completion_script_and_completions(plaid):
    """``plaid --show-completion bash`` prints the script that ``--install-completion``
    installs; the shell then asks plaid itself for the words (commands, choices)."""
    # typer finds the shell by walking the process tree, which fails where pytest has no
    # shell above it (nohup, a service); its test switch makes the shell the option's value
    script = plaid("--show-completion", "bash", pre="pass",
                   env={"_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1"}).stdout
    assert "_PLAID_COMPLETE=complete_bash" in script and "complete " in script
    ask = {"_PLAID_COMPLETE": "complete_bash", "COMP_CWORD": "3",
           "COMP_WORDS": "plaid train --algo "}
    assert plaid(pre="pass", env=ask).stdout.split() == ["ppo", "ptd"]
    ask.update(COMP_CWORD="1", COMP_WORDS="plaid ru")
    assert plaid(pre="pass", env=ask).stdout.split() == ["run"]


def test_help_keeps_square_brackets_and_shows_no_bool_metavar(plaid):
    """Rich markup would read ``[ray]`` as a style and drop it; flags take no value, so
    they show no type."""
    wide = {"COLUMNS": "200"}
    run_help = plaid("run", "--help", env=wide).stdout
    assert '"plaid-cli[ray]"' in run_help  # was "plaid-cli"
    assert '"plaid-cli[tensorboard]"' in plaid("train", "--help", env=wide).stdout
    for cmd in ([], ["run"], ["train"], ["report"], ["status"], ["models", "list"]):
        assert "<bool>" not in plaid(*cmd, "--help", env=wide).stdout, cmd
    assert "--quiet" in run_help and "--json" in run_help


def test_command_help_does_not_break_sentences(plaid):
    """A docstring's line breaks are not the help's: on a wide terminal each command's
    summary in ``plaid --help`` is one line (rich kept the docstring's breaks there)."""
    listing = plaid("--help", env={"COLUMNS": "200"}).stdout
    for summary in ("interrupted or pending; samples, wall time, evaluation.",
                    "Tables 1-2 with the paper's numbers; falls;",
                    "(finished results of other settings); the current version"):
        assert summary in listing, summary


def test_every_command_help_is_one_line_per_paragraph():
    import typer

    from plaid_cli import cli

    def commands(group, path):
        for name, cmd in getattr(group, "commands", {}).items():
            yield path + [name], cmd
            yield from commands(cmd, path + [name])

    found = list(commands(typer.main.get_command(cli.app), ["plaid"]))
    assert len(found) >= 15
    for path, cmd in found:
        for paragraph in (cmd.help or "").split("\n\n"):
            assert "\n" not in paragraph, (path, paragraph)
