"""The ``plaid`` command line. Each command parses, calls one library function and maps
errors to exit codes. Nothing in the package imports this module: the library works
without the CLI, and the CLI imports the heavy parts (torch, MuJoCo) only inside the
command that needs them, so ``plaid --help`` starts fast (tests/test_structure.py checks
the first)."""

from __future__ import annotations

import inspect
import json
import os
import sys
from contextlib import contextmanager, redirect_stdout
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from . import __version__
from . import limits as L
from .curriculum.fields import INJECT_INITS, LEARNERS, REWARDS
from .errors import PlaidError

app = typer.Typer(
    name="plaid",
    help="Progressive multi-skill RL of locomotion (PLAID) for a MuJoCo planar biped.",
    no_args_is_help=True,
    add_completion=True,  # plaid --install-completion / --show-completion
    pretty_exceptions_enable=False,
)
env_app = typer.Typer(help="The simulated tasks and their Gymnasium envs.", no_args_is_help=True)
app.add_typer(env_app, name="env")
models_app = typer.Typer(help="Inspect policy files; write their model cards.", no_args_is_help=True)
app.add_typer(models_app, name="models")

# off a terminal (pipes, CI logs) rich assumes 80 columns, too narrow for the eval table
out = Console() if Console().is_terminal else Console(width=140)
err = Console(stderr=True)

#: where runs are stored unless --runs says otherwise: <runs>/<curriculum>/<seed>
RUNS_DIR = Path("models")

JsonOpt = Annotated[bool, typer.Option(
    "--json", help="Print JSON on stdout instead of the table or lines (nothing else goes "
    "there: progress and notices go to stderr).")]


def _print_json(data) -> None:
    """``data`` as JSON on stdout, plain (``| jq`` reads it; no rich styling or wrapping)."""
    print(json.dumps(data, indent=2, default=str), flush=True)


@contextmanager
def _stdout_to_stderr(on: bool):
    """With ``--json``: what a command would print on stdout (its lines, a library's) goes
    to stderr instead, so that stdout holds the JSON alone (``out`` writes to whatever
    ``sys.stdout`` is at the time)."""
    if not on:
        yield
        return
    with redirect_stdout(sys.stderr):
        yield


def _policy_row(path: Path, m: dict) -> dict:
    """A policy file in JSON: ``models list --json``'s row, the start of what ``train``,
    ``distill`` and ``inject --json`` print about the file they wrote."""
    return {"file": str(path), "sha256": m["sha256"], "tasks": m["tasks"],
            "features": m["network"]["features"], "learner": m["learner"],
            "samples": m["samples"]}


def _written(path: Path, m: dict, **extra) -> dict:
    """What ``train``, ``distill`` and ``inject --json`` print: the file written, its hash,
    samples, wall time and evaluation."""
    return {**_policy_row(path, m), "wall_time_s": m["wall_time_s"],
            "evaluation": m.get("evaluation", {}), **extra}


# The choices of the options that take one of a fixed set of words, as enums so that
# --help lists them and a wrong word is a usage error naming the right ones. The
# learners, reward presets and injection inits are the curriculum language's lists
# (curriculum/fields.py, checked against the learner registry, sim.rewards.PRESETS and
# policy.inject by tests/test_schema.py); reading those registries here would import
# torch or MuJoCo at every start of the CLI.
class _Choice(str, Enum):
    """One word of a fixed set; ``str()`` and f-strings give the word."""

    def __str__(self) -> str:
        return self.value


def _choices(name: str, words) -> type[_Choice]:
    return _Choice(name, {w: w for w in words})  # type: ignore[return-value]


Learner = _choices("Learner", LEARNERS)  # plaid train; distillation is plaid distill
RewardPreset = _choices("RewardPreset", REWARDS)
InjectInit = _choices("InjectInit", INJECT_INITS)  # the new input branch's weights
PlanFormat = _choices("PlanFormat", ("text", "mermaid", "dot"))  # table, Mermaid, Graphviz
Executor = _choices("Executor", ("local", "ray"))  # where plaid run runs the steps
EvalSplit = _choices("EvalSplit", ("validation", "test"))  # evaluate.SPLITS

RunsOpt = Annotated[Path, typer.Option(
    "--runs", help="Where runs are stored (<runs>/<curriculum>/<seed>).")]


OnlyOpt = Annotated[Optional[list[str]], typer.Option(
    "--only", metavar="STEP",
    help="Run just this step and the steps it uses (repeatable); the others wait for a "
    "later run. Fingerprints are unchanged, so that run reuses what this one made.")]


def _version(value: bool) -> None:
    if value:
        out.print(f"plaid {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        Optional[bool],
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = None,
) -> None:
    """plaid: learn terrain skills by transfer, integrate them by distillation."""


@env_app.command("list")
def env_list(
    json_out: JsonOpt = False,
) -> None:
    """List the tasks: Gymnasium ids, spaces and terrain parameters."""
    from .sim import biped, observations as obs_mod, terrain
    from .sim.tasks import BUILTIN_TASKS

    rows = []
    for name, spec in BUILTIN_TASKS.items():
        rows.append(
            {
                "task": name,
                "id": spec.env_id,
                "observation": {g: obs_mod.GROUP_SIZE[g] for g in obs_mod.GROUP_ORDER},
                "action": {"shape": [len(biped.JOINTS)], "joints": list(biped.JOINTS)},
                "terrain": terrain.describe(spec.terrain),
                "params": spec.terrain_params().model_dump(),
            }
        )
    if json_out:
        _print_json(rows)
        return
    first = rows[0]
    table = Table(
        title="plaid tasks",
        caption=(
            f"every task: observation = character {first['observation']['character']} + "
            f"terrain {first['observation']['terrain']} floats; action = "
            f"{first['action']['shape'][0]} PD target angles (rad), or with "
            "action_mode='residual' offsets in [-1, 1] half ranges from the reference pose"
        ),
        show_lines=True,
    )
    table.add_column("task", no_wrap=True)
    table.add_column("Gymnasium id", no_wrap=True)
    table.add_column("terrain and parameter defaults")
    for r in rows:
        params = ", ".join(f"{k}={v}" for k, v in r["params"].items()) or "-"
        table.add_row(r["task"], r["id"], f"{r['terrain']}\n[dim]{params}[/]")
    out.print(table)


ResumeOpt = Annotated[bool, typer.Option(help="Continue an interrupted run from its checkpoint.")]
OverwriteOpt = Annotated[bool, typer.Option(
    "--force", help="Replace an existing output file (refused without it).")]
ForceOpt = Annotated[bool, typer.Option(
    help="Discard an interrupted run's checkpoint, or replace an existing output file.")]
EvalEpisodesOpt = Annotated[int, typer.Option(
    help="Evaluation episodes per task at the end (0: none).", min=0, max=L.EVAL_EPISODES_MAX)]
TensorBoardOpt = Annotated[Optional[Path], typer.Option(
    "--tensorboard", metavar="DIR",
    help="Also write TensorBoard events (the metrics' names) to DIR/<run>; needs "
         # \\[: a bracket, not rich markup (which would drop "[tensorboard]")
         'pip install "plaid-cli\\[tensorboard]".')]


def _run_training(cfg, resume: bool, force: bool, title: str, as_json: bool = False) -> None:
    """Train with a progress display (stderr), then print what was written and its
    evaluation (``as_json``: as JSON, see :func:`_written`)."""
    from .learn.train import planned_samples, train as run_train
    from .ui import TrainProgress

    with (_stdout_to_stderr(as_json),
          TrainProgress(err, planned_samples(cfg), title=title) as progress):
        manifest = run_train(cfg, resume=resume, force=force, on_update=progress.update,
                             on_notice=progress.notice)
    if as_json:
        _print_json(_written(cfg.out, manifest))
        return
    out.print(f"wrote {cfg.out}  (sha256 {manifest['sha256'][:12]}, {manifest['samples']:,} "
              f"samples, {manifest['wall_time_s']:.0f} s)")
    for t, r in manifest.get("evaluation", {}).items():
        out.print(f"  {t}: avg reward {r['avg_reward']:.3f}, speed {r['speed']:.2f} m/s, "
                  f"falls {r['falls']}/{r['episodes']}")


def _csv(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


@app.command()
def train(
    output: Annotated[Path, typer.Option("--output", "-o", help="Policy file to write (.pt).")],
    task: Annotated[Optional[str], typer.Option("--task", "-t", help="One task.")] = None,
    tasks: Annotated[
        Optional[str], typer.Option(help="Several tasks, comma-separated (MultiTasker).")
    ] = None,
    algo: Annotated[Learner, typer.Option(
        help="RL learner: ppo, or ptd (the paper's); to distill experts use plaid distill."
    )] = Learner.ppo,
    init: Annotated[
        Optional[Path], typer.Option("--from", help="Fine-tune this policy (transfer).")
    ] = None,
    samples: Annotated[int, typer.Option(help="Environment samples to train for.", min=1,
                                         max=L.SAMPLES_MAX)] = 2_000_000,
    seed: Annotated[int, typer.Option(help="Random seed (terrains, init, exploration).",
                                      min=0, max=L.SEED_MAX)] = 0,
    features: Annotated[
        Optional[str], typer.Option(help="Feature groups of a new policy, e.g. character,terrain.")
    ] = None,
    reset_std: Annotated[Optional[float], typer.Option(
        help="With --from: start from this exploration std (a fresh network's is 0.2); "
             "the curriculum's learn.reset_std.", min=1e-4, max=L.STD_MAX)] = None,
    reward: Annotated[RewardPreset, typer.Option(help="Reward preset.")] = RewardPreset.paper,
    set_: Annotated[Optional[list[str]], typer.Option(
        "--set", help="Learner setting key=value (repeatable), e.g. --set lr=1e-4.")] = None,
    resume: ResumeOpt = False,
    force: ForceOpt = False,
    checkpoint_every: Annotated[float, typer.Option(help="Seconds between checkpoints.", min=1)] = 60.0,
    eval_episodes: EvalEpisodesOpt = 5,
    tensorboard: TensorBoardOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Train a policy by RL (PPO or PTD) on one or more tasks."""
    from .cli_args import command_line, parse_set
    from .learn.train import TrainConfig
    from .sim.rewards import make_reward_config

    task_list = _csv(tasks) if tasks else [task or "flat"]
    if task and tasks:
        raise PlaidError("give --task or --tasks, not both")
    cfg = TrainConfig(
        out=output, tasks=task_list, algo=algo.value, samples=samples, seed=seed, init=init,
        reset_std=reset_std, settings=parse_set(set_),
        features=tuple(_csv(features)) if features else None,
        reward=make_reward_config(reward.value), checkpoint_every_s=checkpoint_every,
        eval_episodes=eval_episodes, command=command_line(), tensorboard=tensorboard,
    )
    _run_training(cfg, resume, force, f"{algo} on {','.join(task_list)}", json_out)


@app.command("eval")
def eval_(
    policies: Annotated[
        Optional[list[Path]],
        typer.Argument(help="Policy files (.pt) or run steps (curriculum:step).")
    ] = None,
    sb3: Annotated[Optional[list[Path]], typer.Option(
        "--sb3", metavar="MODEL.zip", help="A Stable-Baselines3 MlpPolicy (PPO, A2C) saved "
        "by model.save() after training on a plaid env, scored like a policy file "
        "(repeatable; read as tensors only, nothing in it is run).")] = None,
    residual_scale: Annotated[Optional[float], typer.Option(
        help="With --sb3: the env's residual_scale the models were trained with "
             "(action_mode='residual'); default 1, the env's.")] = None,
    tasks: Annotated[str, typer.Option(help="Comma-separated tasks.")] = "flat",
    episodes: Annotated[int, typer.Option(help="Episodes per task.", min=1,
                                          max=L.EVAL_EPISODES_MAX)] = 10,
    seconds: Annotated[float, typer.Option(help="Seconds per episode.", min=L.EVAL_SECONDS_MIN,
                                           max=L.EVAL_SECONDS_MAX)] = 20.0,
    split: Annotated[EvalSplit, typer.Option(
        help="Evaluation split: validation (for every decision) or test (only to report "
             "final results).")] = EvalSplit.validation,
    seed: Annotated[Optional[int], typer.Option(
        help="Another terrain seed instead of the split's.", min=0, max=L.SEED_MAX)] = None,
    reward: Annotated[str, typer.Option(
        metavar="<" + "|".join(p.value for p in RewardPreset) + ">[,...]",
        help="Reward preset(s) to score with, comma-separated: "
             + ", ".join(p.value for p in RewardPreset)
             + " (paper,terrainrl prints both side by side).")] = "paper",
    json_out: Annotated[Optional[Path], typer.Option(
        "--json", metavar="PATH|-", help="Also write JSON to PATH (an existing file only "
        "with --force); - prints it on stdout instead of the table.")] = None,
    runs_dir: RunsOpt = RUNS_DIR,
    force: OverwriteOpt = False,
) -> None:
    """Evaluate policies: average reward per step, distance, speed, falls, time survived."""
    from . import fileio
    from .evaluate import split_name, split_seed
    from .outputs import check_output

    presets = _reward_presets(reward)
    _check_eval_policies(policies, sb3, residual_scale)
    task_list = _csv(tasks)
    if not task_list:
        raise PlaidError(f"--tasks {tasks!r} names no task; give one or more, comma-separated "
                         "(plaid env list shows them)")
    to_stdout = json_out is not None and str(json_out) == "-"
    if json_out is not None and not to_stdout:
        check_output(json_out, [*(policies or []), *(sb3 or [])], force, flag="--json")
    terrain_seed = split_seed(split.value) if seed is None else seed
    with _stdout_to_stderr(to_stdout):
        loaded = _eval_policies([_resolve_policy(p, runs_dir) for p in policies or []],
                                sb3 or [], 1.0 if residual_scale is None else residual_scale)
        results = _evaluate_all(loaded, task_list, presets, episodes, seconds, terrain_seed)
    if to_stdout:
        _print_json(results)
        return
    out.print(_eval_table(results, presets, episodes, seconds, split_name(terrain_seed)))
    if json_out is not None:
        fileio.write_json(json_out, results)
        out.print(f"wrote {json_out}")


def _check_eval_policies(policies, sb3, residual_scale: Optional[float]) -> None:
    if not policies and not sb3:
        raise PlaidError("plaid eval needs a policy: give policy files (.pt), run steps "
                         "(curriculum:step) or --sb3 MODEL.zip")
    if residual_scale is not None and not sb3:
        raise PlaidError("--residual-scale applies to --sb3 models only (a plaid policy "
                         "file knows its own actions)")
    if residual_scale is not None and not 0 < residual_scale < float("inf"):
        raise PlaidError(f"--residual-scale {residual_scale:g}: give the positive number of "
                         "joint half ranges per unit of action the --sb3 model was trained with")


def _eval_policies(paths: list[Path], sb3: list[Path], residual_scale: float) -> list:
    """(path, policy, the row's fields) for plaid's policy files, then for the SB3 zips
    (``policy.sb3_zip``), each read before any is evaluated (a bad file fails at once)."""
    from .curriculum.plan import file_sha256
    from .policy import artifact
    from .policy.sb3_zip import load_sb3_policy

    out = []
    for path in paths:
        policy, manifest = artifact.load_policy(path)
        out.append((path, policy, {"sha256": manifest["sha256"]}))
    for path in sb3:
        policy = load_sb3_policy(path, residual_scale)
        out.append((path, policy, {"sha256": file_sha256(path), "sb3": policy.describe()}))
    return out


def _evaluate_all(loaded: list, tasks: list[str], presets: list[str], episodes: int,
                  seconds: float, seed: int) -> list[dict]:
    """One row per (policy, task): the first preset's figures, and the other presets'
    average rewards of the same episodes as ``avg_reward_<preset>``."""
    from .evaluate import evaluate
    from .sim.rewards import make_reward_config

    configs = {name: make_reward_config(name) for name in presets}
    results = []
    for path, policy, fields in loaded:
        for t in tasks:
            first = None
            for name, cfg in configs.items():
                r = evaluate(policy, t, episodes=episodes, seconds=seconds, seed=seed,
                             reward=cfg)
                r.update(policy=str(path), **fields, reward=name)
                if first is None:
                    first = r
                else:  # the same episodes (the reward does not act): one row, both scores
                    first[f"avg_reward_{name}"] = r["avg_reward"]
                    first[f"avg_reward_alive_{name}"] = r["avg_reward_alive"]
            first[f"avg_reward_{presets[0]}"] = first["avg_reward"]
            results.append(first)
    return results


def _eval_table(results: list[dict], presets: list[str], episodes: int, seconds: float,
                split: str):
    table = Table(title=f"evaluation ({split} split): {episodes} episodes x {seconds:g} s; "
                  "avg reward ± its standard error")
    rewards = [f"avg reward ({n})" for n in presets] if len(presets) > 1 else ["avg reward"]
    for col in ("policy", "task", *rewards, "alive reward", "distance m", "speed m/s",
                "falls", "survived s", "joint err rad"):
        table.add_column(col, justify="left" if col in ("policy", "task") else "right")
    for r in results:
        table.add_row(
            Path(r["policy"]).name, r["task"],
            f"{r[f'avg_reward_{presets[0]}']:.3f} ± {r['avg_reward_se']:.3f}",
            *(f"{r[f'avg_reward_{n}']:.3f}" for n in presets[1:]),
            f"{r['avg_reward_alive']:.3f}", f"{r['distance']:.1f}", f"{r['speed']:.2f}",
            f"{r['falls']}/{r['episodes']}", f"{r['time_survived']:.1f}", f"{r['joint_error']:.3f}",
        )
    return table


def _reward_presets(value: str) -> list[str]:
    """``paper`` or ``paper,terrainrl``: known presets, at least one."""
    names = _csv(value)
    known = [p.value for p in RewardPreset]
    if not names or any(n not in known for n in names):
        raise PlaidError(f"--reward {value!r}: the reward presets are {', '.join(known)}; "
                         "give one, or several comma-separated (paper,terrainrl)")
    return names


@app.command()
def render(
    policy: Annotated[
        Optional[Path],
        typer.Argument(help="A policy file or a run step (curriculum:step); omitted: the "
                            "reference motion."),
    ] = None,
    task: Annotated[str, typer.Option(
        "--task", "-t", help="Task (terrain) to render on; a policy: several, comma-separated, "
        "one after the other in one animation.")] = "flat",
    output: Annotated[Path, typer.Option("--output", "-o", help="Output .gif (or .mp4).")] = Path(
        "out.gif"
    ),
    seconds: Annotated[float, typer.Option(help="Seconds of simulated time.",
                                           min=L.EVAL_SECONDS_MIN, max=L.EVAL_SECONDS_MAX)] = 4.0,
    seed: Annotated[int, typer.Option(help="Terrain seed.", min=0, max=L.SEED_MAX)] = 0,
    runs_dir: RunsOpt = RUNS_DIR,
    force: OverwriteOpt = False,
) -> None:
    """Render a policy (or the reference motion) walking on a generated terrain."""
    from .outputs import check_output
    from .sim.playback import render_reference

    check_output(output, [policy] if policy is not None else [], force)
    if policy is None:
        path = render_reference(output, task=task, seconds=seconds, seed=seed)
    else:
        from .policy import artifact
        from .policy.playback import render_policy

        pol, _ = artifact.load_policy(_resolve_policy(policy, runs_dir))
        path = render_policy(pol, output, task=_csv(task), seconds=seconds, seed=seed)
    out.print(f"wrote {path}")


@app.command()
def inject(
    policy: Annotated[Path, typer.Argument(help="The policy to add inputs to.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="New policy file (.pt).")],
    features: Annotated[str, typer.Option(help="Feature groups to add (comma-separated).")] = "terrain",
    init: Annotated[InjectInit, typer.Option(
        help="zero: function kept exactly (paper); small: 0.01 x random (code).")
    ] = InjectInit.zero,
    seed: Annotated[int, typer.Option(help="Seed of the new branch's random init.", min=0,
                                      max=L.SEED_MAX)] = 0,
    force: OverwriteOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Input injection: a policy that also reads new features and computes the same function."""
    from . import fileio
    from .cli_args import command_line
    from .outputs import check_output
    from .runner.steps import inject_file

    check_output(output, [policy], force)
    with fileio.output_lock(output, command_line()):
        m, manifest = inject_file(policy, output, _csv(features), init=init.value, seed=seed,
                                  command=command_line())
    if json_out:
        _print_json(_written(output, m, parent_sha256=manifest["sha256"]))
        return
    out.print(f"wrote {output}  (reads {', '.join(m['network']['features'])}; parent "
              f"{manifest['sha256'][:12]}, sha256 {m['sha256'][:12]})")


def _parse_experts(items: list[str]) -> list[tuple[str, Path]]:
    """``task=file.pt`` or ``file.pt`` (its task read from its manifest)."""
    from .policy import artifact

    out_ = []
    for item in items:
        if "=" in item:
            task, path = item.split("=", 1)
            out_.append((task, Path(path)))
            continue
        m = artifact.read_manifest(item)
        if len(m["tasks"]) != 1:
            raise PlaidError(
                f"expert {item} was trained on tasks {m['tasks']}; say which task it is the "
                f"expert of: --experts TASK={item}"
            )
        out_.append((m["tasks"][0], Path(item)))
    return out_


@app.command()
def distill(
    experts: Annotated[
        list[str], typer.Option(help="Experts: task=policy.pt (or policy.pt: its own task).")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Student policy file (.pt).")],
    init: Annotated[
        Optional[Path], typer.Option(help="Student's initial policy (default: newest expert).")
    ] = None,
    samples: Annotated[int, typer.Option(help="Environment samples.", min=1,
                                         max=L.SAMPLES_MAX)] = 300_000,
    seed: Annotated[int, typer.Option(help="Random seed.", min=0, max=L.SEED_MAX)] = 0,
    set_: Annotated[Optional[list[str]], typer.Option(
        "--set", help="Distillation setting key=value (repeatable), e.g. --set loss=kl.")] = None,
    resume: ResumeOpt = False,
    force: ForceOpt = False,
    eval_episodes: EvalEpisodesOpt = 5,
    tensorboard: TensorBoardOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Multi-task DAgger distillation of task experts into one student policy."""
    from .cli_args import command_line, parse_set
    from .learn.train import TrainConfig

    exp = _parse_experts(experts)
    cfg = TrainConfig(
        out=output, tasks=[t for t, _ in exp], algo="distill", samples=samples, seed=seed,
        init=init, settings=parse_set(set_), experts=exp, eval_episodes=eval_episodes,
        command=command_line(), tensorboard=tensorboard,
    )
    _run_training(cfg, resume, force, f"distill {','.join(t for t, _ in exp)}", json_out)


def _resolve_policy(ref: Path, runs: Path) -> Path:
    """A policy file, or a step of a run under ``runs``: ``<runs>/<curriculum>/<seed>/<step>``,
    ``<curriculum>/<seed>/<step>`` or ``<curriculum>:<step>`` (seed 0)."""
    from .runner.store import resolve

    text = str(ref)
    candidates = [ref, Path(text + ".pt"), runs / (text + ".pt")]
    for c in candidates:
        if c.is_file():
            return c
    if ":" in text:
        return resolve(text, runs)  # the run store's record, or an error naming the step
    return ref  # the loader's error names the missing file


def _budget_help() -> str:
    from .curriculum.schema import BUILTIN_BUDGETS

    return ("Budget of every step of this run, over the file's defaults.budget and the "
            "steps' own budgets (only --set STEP.budget=N wins over it): a preset ("
            + ", ".join(BUILTIN_BUDGETS) + " or one of the file's budgets:) or a sample "
            "count; fingerprinted as if the file said it.")


BudgetOpt = Annotated[Optional[str], typer.Option("--budget", help=_budget_help())]
SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override KEY=VALUE as if the file said it (repeatable): "
                 "budget, reward, learner, eval.episodes, eval.seconds, a learner or "
                 "distill setting (lr=1e-4, settings.K, distill_settings.K), or one step's "
                 "STEP.KEY=VALUE (incline.budget=200000, incline.lr=1e-4)."),
]
NoReuseOpt = Annotated[
    bool, typer.Option("--no-reuse", help="Do not reuse finished steps of other runs under "
                       "--runs with the same fingerprint; train them here.")]


def _overrides(budget: Optional[str], sets: Optional[list[str]]) -> list:
    from .curriculum.overrides import parse_overrides

    return parse_overrides(sets, budget)


CurriculumArg = Annotated[Path, typer.Argument(
    help="A curriculum YAML file, or a built-in curriculum's name (e.g. quickstart, plaid).")]


def _curriculum_file(arg: Path) -> Path:
    """The curriculum file ``arg`` names (a path, or a built-in curriculum's name). For a
    built-in one, its shipped input policies missing from the working directory are
    written there first (``models/flat.pt`` for quickstart), with a notice on stderr."""
    from . import shipped

    path, builtin = shipped.curriculum_path(arg)
    if builtin:
        from .curriculum import compile_curriculum, load_curriculum

        inputs = [Path(ref) for s in compile_curriculum(load_curriculum(path))
                  for ref in s.inputs]
        shipped.provide_inputs(list(dict.fromkeys(inputs)), Path("."),
                               notice=lambda m: err.print(escape(m), highlight=False))
    return path


@app.command()
def validate(
    curriculum: CurriculumArg,
    runs_dir: RunsOpt = RUNS_DIR,
    json_out: JsonOpt = False,
) -> None:
    """Validate a curriculum (schema, references, features, cycles) without running it."""
    from .runner.execute import prepare

    result = {"file": str(curriculum), "ok": False, "curriculum": None, "steps": [],
              "seeds": [], "error": None}
    try:
        curriculum = _curriculum_file(curriculum)
        result["file"] = str(curriculum)
        cur, runs = prepare(curriculum, runs_dir, None, Path("."), reuse=False)
        for r in runs:  # a missing input file (learn.from: a.pt) is the file's problem too
            for p in r.planned:
                if p.status == "blocked":
                    raise PlaidError(f"{p.step.where}: step {p.step.id!r} cannot run: "
                                     f"{p.detail or p.reason}")
    except PlaidError as e:  # the message goes to stderr too, and the exit code is 2
        if json_out:
            _print_json({**result, "error": str(e)})
        raise
    result.update(ok=True, curriculum=cur.name, seeds=[r.seed for r in runs],
                  steps=[p.step.id for p in runs[0].planned] if runs else [])
    if json_out:
        _print_json(result)
        return
    out.print(f"{curriculum}: valid — curriculum {cur.name!r}, {len(result['steps'])} steps, "
              f"seeds {result['seeds']}")


@app.command()
def plan(
    curriculum: CurriculumArg,
    fmt: Annotated[PlanFormat, typer.Option(
        "--format", help="A table, or the step graph as Mermaid or Graphviz dot.")
    ] = PlanFormat.text,
    json_out: JsonOpt = False,
    seed: Annotated[Optional[list[int]], typer.Option(help="Only these seeds.", min=0,
                                                      max=L.SEED_MAX)] = None,
    runs_dir: RunsOpt = RUNS_DIR,
    budget: BudgetOpt = None,
    set_: SetOpt = None,
    no_reuse: NoReuseOpt = False,
    only: OnlyOpt = None,
) -> None:
    """Show every step, its kind, inputs and budget, and whether it will run and why."""
    from .curriculum import dot, mermaid
    from .runner.execute import prepare

    curriculum = _curriculum_file(curriculum)
    if json_out and fmt is not PlanFormat.text:
        raise PlaidError(f"--json gives the plan's table as JSON; with --format {fmt} leave "
                         "--json out")
    cur, runs = prepare(curriculum, runs_dir, seed or None, Path("."),
                        overrides=_overrides(budget, set_), reuse=not no_reuse, only=only)
    if json_out:
        _print_json(_plan_rows(cur.name, runs))
        return
    for r, row in zip(runs, _plan_rows(cur.name, runs)):
        if fmt is PlanFormat.mermaid:
            out.print(mermaid(r.planned), markup=False, highlight=False)
        elif fmt is PlanFormat.dot:
            out.print(dot(r.planned), markup=False, highlight=False)
        else:
            out.print(_plan_table(curriculum, row))


def _plan_rows(name: str, runs: list) -> list[dict]:
    """``plan --json``: per seed, its run directory and each step's plan."""
    return [{"curriculum": name, "seed": r.seed, "dir": str(r.store.dir), "steps": [
        {"id": p.step.id, "kind": p.step.kind, "inputs": [*p.step.parents, *p.step.inputs],
         "samples": p.step.params.get("samples"), "status": p.status, "reason": p.reason,
         "detail": p.detail, "fingerprint": p.fingerprint} for p in r.planned]}
        for r in runs]


#: the plan table's "will" for the steps that run without training
_WILL = {"reused": "[cyan]reuse[/]", "restored": "[cyan]restore[/]",
         "recovered": "[cyan]recover[/]"}


def _plan_table(curriculum: Path, run: dict) -> Table:
    """One seed's plan (a row of :func:`_plan_rows`) as ``plaid plan``'s table."""
    table = Table(title=f"plan of {curriculum} (seed {run['seed']}) in {run['dir']}")
    for col in ("step", "kind", "inputs", "budget", "will", "why"):
        table.add_column(col)
    for s in run["steps"]:
        will = _WILL.get(s["reason"]) or ("[green]run[/]" if s["status"] == "run" else
                                          "[red]blocked[/]" if s["status"] == "blocked" else
                                          "skip")
        why = s["detail"] if s["reason"] == "reused" else (
            s["reason"] + (f" ({s['detail']})" if s["detail"] else ""))
        table.add_row(s["id"], s["kind"], ", ".join(s["inputs"]) or "scratch",
                      f"{s['samples']:,}" if s["samples"] else "-", will, why)
    return table


QuietOpt = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No plan lines or progress; one line per step started and finished.")]
RunTensorBoardOpt = Annotated[Optional[Path], typer.Option(
    "--tensorboard", metavar="DIR",
    help="Also write TensorBoard events of each step that trains to "
         "DIR/<curriculum>/<seed>/<step> (default: the file's defaults.tensorboard).")]
ExecutorOpt = Annotated[Executor, typer.Option(
    help="local: this machine (--jobs processes); ray: one Ray task per step, on a "
         "local Ray instance or the cluster at --address (pip install "
         # \\[: a bracket, not rich markup (which would drop "[ray]")
         '"plaid-cli\\[ray]").')]
AddressOpt = Annotated[Optional[str], typer.Option(
    help="--executor ray: the cluster to join (auto, or HOST:PORT of its head); "
         "default: start a local Ray instance.")]
StepCpusOpt = Annotated[Optional[list[str]], typer.Option(
    "--step-cpus", metavar="N|STEP=N",
    help="--executor ray: CPUs each step's task declares (default 2); STEP=N for one "
         "step; repeatable.")]
WorkDirOpt = Annotated[Optional[Path], typer.Option(
    "--work-dir", help="--executor ray: where tasks keep their scratch files and "
    "checkpoints, as DIR/<curriculum>/<seed>/<step> (default: <run dir>/.ray); on a "
    "cluster, storage every node mounts lets a retried task resume anywhere.")]


def _ray_options(executor: Executor, jobs: int, address: Optional[str],
                 step_cpus: Optional[list[str]], work_dir: Optional[Path]):
    """The Ray executor's options (None for --executor local), or an error for options
    that do not go with the executor."""
    if executor is Executor.local:
        if address or step_cpus or work_dir:
            raise PlaidError("--address, --step-cpus and --work-dir are for --executor ray")
        return None
    from .runner.ray_executor import RayOptions, parse_step_cpus

    if jobs > 1:
        raise PlaidError("--jobs is for --executor local; Ray runs as many steps at "
                         "once as the cluster's CPUs allow (see --step-cpus)")
    cpus, per_step = parse_step_cpus(step_cpus)
    return RayOptions(address=address, cpus=cpus, step_cpus=per_step,
                      work_dir=str(work_dir) if work_dir else None)


@app.command()
def run(
    curriculum: CurriculumArg,
    seed: Annotated[Optional[list[int]], typer.Option(
        help="Run these seeds (default: the file's).", min=0, max=L.SEED_MAX)] = None,
    jobs: Annotated[int, typer.Option(help="Independent steps run at once (processes).", min=1)] = 1,
    runs_dir: RunsOpt = RUNS_DIR,
    checkpoint_every: Annotated[float, typer.Option(help="Seconds between checkpoints.", min=0.5)] = 60.0,
    report_dir: Annotated[
        Optional[Path], typer.Option("--report", help="Write a report here when done.")
    ] = None,
    budget: BudgetOpt = None,
    set_: SetOpt = None,
    no_reuse: NoReuseOpt = False,
    quiet: QuietOpt = False,
    json_out: JsonOpt = False,
    tensorboard: RunTensorBoardOpt = None,
    executor: ExecutorOpt = Executor.local,
    address: AddressOpt = None,
    step_cpus: StepCpusOpt = None,
    work_dir: WorkDirOpt = None,
    only: OnlyOpt = None,
) -> None:
    """Run a curriculum: cached steps are skipped, interrupted ones resume."""
    import time as _time

    from .cli_args import command_line
    from .curriculum import load_curriculum
    from .learn import tblog
    from .runner.execute import run_curriculum
    from .ui import RunProgress

    t0 = _time.monotonic()
    curriculum = _curriculum_file(curriculum)
    if report_dir is not None:  # before hours of training: a page plaid did not write stays
        from .outputs import check_report

        check_report(report_dir, "report.md", flag="--report")
    overrides = _overrides(budget, set_)
    ray_options = _ray_options(executor, jobs, address, step_cpus, work_dir)
    if tensorboard is None:
        tensorboard = load_curriculum(curriculum).defaults.tensorboard
    with (_stdout_to_stderr(json_out), tblog.exported(tensorboard),  # --json: all to stderr
          RunProgress(err, log=out, quiet=quiet) as progress):
        runs = run_curriculum(curriculum, runs_dir, seeds=seed, jobs=jobs,
                              checkpoint_every_s=checkpoint_every, on_event=progress.handle,
                              overrides=overrides, reuse=not no_reuse,
                              command=command_line(), executor=executor.value,
                              ray_options=ray_options, only=only)
    wall_s = _time.monotonic() - t0
    with _stdout_to_stderr(json_out):
        out.print(f"done in {wall_s:.0f} s: " + ", ".join(str(r.store.dir) for r in runs))
        md = _run_report(runs, report_dir)
    if json_out:
        _print_json({"runs": [_final_status(r) for r in runs], "wall_s": round(wall_s, 1),
                     "report": None if md is None else str(md)})


def _run_report(runs: list, report_dir: Optional[Path]) -> Optional[Path]:
    """``plaid run --report DIR``: the report of the runs, or None without --report."""
    if report_dir is None:
        return None
    from .report import make_report

    md = make_report([r.store.dir for r in runs], report_dir)
    out.print(f"wrote {md}")
    return md


def _final_status(run) -> dict:
    """``plaid run --json``: a run directory after the run, as ``plaid status --json`` shows
    it; the steps that ran this time read done, those ``--only`` left out as planned."""
    from dataclasses import replace

    from .runner.status import run_status

    return run_status(run.store.dir, [replace(p, reason="cached") if p.runs else p
                                      for p in run.planned])


@app.command()
def status(
    target: Annotated[Path, typer.Argument(help="A run directory (<runs>/<curriculum>/<seed>) "
                                           "or a curriculum file (every seed).")],
    runs_dir: RunsOpt = RUNS_DIR,
    budget: BudgetOpt = None,
    set_: SetOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Which steps are done, running (by whom), interrupted or pending; samples, wall time,
    evaluation."""
    from .runner.status import status as run_status

    rows = run_status(target, runs_dir, _overrides(budget, set_) or None)
    if json_out:
        _print_json(rows)
        return
    for r in rows:
        h = r["holder"]
        who = (f"running: pid {h.get('pid', '?')} on {h.get('host', '?')} since "
               f"{h.get('started', '?')}" if h is not None else "not running")
        table = Table(title=f"{r['dir']} ({who})")
        for col in ("step", "kind", "state", "samples", "wall s", "evaluation (avg reward)"):
            table.add_column(col, justify="right" if col in ("samples", "wall s") else "left")
        for s in r["steps"]:
            table.add_row(s["step"], s["kind"], s["state"],
                          f"{s['samples']:,}" if isinstance(s["samples"], int) else "-",
                          f"{s['wall_time_s']:.0f}" if isinstance(s["wall_time_s"], (int, float))
                          else "-", s["evaluation"] or "-")
        out.print(table)
        if r.get("versions"):
            kept = Table(title=f"kept versions in {r['dir']} (finished results of other "
                         "settings; running those settings again restores them; "
                         "plaid prune removes them)")
            for col in ("step", "fingerprint", "state", "finished", "samples",
                        "evaluation (avg reward)"):
                kept.add_column(col, justify="right" if col == "samples" else "left")
            for v in r["versions"]:
                kept.add_row(v["step"], v["fingerprint"][:16], v["state"], v["finished"] or "-",
                             f"{v['samples']:,}" if isinstance(v["samples"], int) else "-",
                             v["evaluation"] or "-")
            out.print(kept)


@app.command()
def prune(
    run_dirs: Annotated[list[Path], typer.Argument(
        help="Run directories (<runs>/<curriculum>/<seed>) whose kept versions to remove.")],
    step: Annotated[Optional[list[str]], typer.Option(
        "--step", help="Only this step's kept versions (repeatable).")] = None,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Say what would be removed; remove nothing.")] = False,
    json_out: JsonOpt = False,
) -> None:
    """Remove the kept versions of steps (finished results of other settings); the current
    version of every step is never removed."""
    from .cli_args import command_line
    from .runner.store import RunStore

    done = []
    for d in run_dirs:
        if not (d / "index.json").is_file():
            raise PlaidError(f"{d} is not a run directory (no index.json); give "
                             "<runs>/<curriculum>/<seed>, e.g. models/plaid/0")
        store = RunStore(d, lock_command=command_line())  # not while a run writes there
        try:
            gone = store.prune(step, dry_run=dry_run)
        finally:
            store.unlock()
        done.append({"dir": str(d), "dry_run": dry_run, "removed": [str(g) for g in gone]})
        if not json_out:
            verb = "would remove" if dry_run else "removed"
            out.print(f"{d}: {verb} {len(gone)} kept version{'s' * (len(gone) != 1)}"
                      + "".join(f"\n  {g}" for g in gone))
    if json_out:
        _print_json(done)


@app.command()
def report(
    run_dirs: Annotated[list[Path], typer.Argument(
        help="Run directories (<runs>/<curriculum>/<seed>, e.g. models/plaid/0).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Report folder.")] = Path("report"),
    gif: Annotated[bool, typer.Option(help="Render each final policy on mixed terrain.")] = True,
    mixed: Annotated[bool, typer.Option(
        help="Evaluate each final policy on mixed terrain (zero-shot) where no stored "
             "evaluation of it exists; stored beside the run as mixed_zero_shot.json.")] = False,
    mixed_episodes: Annotated[int, typer.Option(min=1, max=L.EVAL_EPISODES_MAX,
                                                help="Mixed-terrain episodes.")] = 10,
    mixed_seconds: Annotated[float, typer.Option(min=1, max=L.EVAL_SECONDS_MAX,
                                                 help="Seconds per mixed episode.")] = 60.0,
    name: Annotated[str, typer.Option(
        help="File name of the Markdown page (a plain name, inside the report folder).")
    ] = "report.md",
    force: Annotated[bool, typer.Option(
        "--force", help="Replace a page of that name that plaid report did not write.")
    ] = False,
) -> None:
    """Markdown + PNG comparison of finished runs: learning curves; Tables 1-2 with the
    paper's numbers; falls; PLAID against each baseline (95 % Welch interval); cost;
    mixed terrain zero-shot; GIFs."""
    from .report import make_report

    md = make_report(run_dirs, output, gif=gif, mixed=mixed, mixed_episodes=mixed_episodes,
                     mixed_seconds=mixed_seconds, name=name, force=force)
    out.print(f"wrote {md}")


@models_app.command("list")
def models_list(
    folder: Annotated[Path, typer.Argument(help="Folder to search (recursively).")] = RUNS_DIR,
    json_out: JsonOpt = False,
) -> None:
    """List the policy files under a folder: hash, tasks, features, learner, samples."""
    from .errors import ArtifactError
    from .policy import artifact

    rows = []
    for f in sorted(folder.rglob("*.pt")):
        try:
            rows.append(_policy_row(f, artifact.read_manifest(f)))
        except ArtifactError as e:
            rows.append({"file": str(f), "error": str(e)})
    if json_out:
        _print_json(rows)
        return
    table = Table(title=f"policies under {folder}")
    for col in ("file", "sha256", "tasks", "features", "learner", "samples"):
        table.add_column(col)
    for r in rows:
        if "error" in r:
            table.add_row(r["file"], "[red]unreadable[/]", r["error"][:60], "", "", "")
        else:
            table.add_row(r["file"], r["sha256"][:12], ",".join(r["tasks"]),
                          ",".join(r["features"]), str(r["learner"]), f"{r['samples']:,}")
    out.print(table)


@models_app.command("show")
def models_show(
    path: Annotated[Path, typer.Argument(help="A policy or checkpoint file.")],
    json_out: JsonOpt = False,
) -> None:
    """Print a policy file's manifest (after checking its format and content hash)."""
    from .policy import artifact

    manifest = artifact.read_manifest(path)
    if json_out:
        _print_json(manifest)
    else:
        from .ui import manifest_table

        out.print(manifest_table(manifest, path))


@models_app.command("card")
def models_card(
    path: Annotated[Path, typer.Argument(help="A policy file.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The card's folder.")],
    evaluate: Annotated[bool, typer.Option(
        "--eval", help="Also evaluate the policy now on its tasks, on the test split, and "
        "add those results.")] = False,
    episodes: Annotated[int, typer.Option(help="Episodes per task for --eval.", min=1,
                                          max=L.EVAL_EPISODES_MAX)] = 10,
    seconds: Annotated[float, typer.Option(help="Seconds per episode for --eval.",
                                           min=L.EVAL_SECONDS_MIN,
                                           max=L.EVAL_SECONDS_MAX)] = 20.0,
    force: OverwriteOpt = False,
) -> None:
    """Write a Hugging Face-style model folder for a policy: README.md (YAML metadata with
    a model-index of its results per task and split, how it was made, how to use it) and
    a copy of the policy file."""
    from .policy.card import write_card

    page = write_card(path, output, evaluate=evaluate, episodes=episodes, seconds=seconds,
                      force=force)
    out.print(f"wrote {page} and {output / path.name}")


def _help_text(doc: Optional[str]) -> str:
    """A command's docstring as its help: each paragraph on one line, brackets as text.
    (Rich keeps a docstring's line breaks in the list of commands, breaking sentences in
    the middle, and reads ``[word]`` as markup.)"""
    paragraphs = inspect.cleandoc(doc or "").split("\n\n")
    return "\n\n".join(escape(" ".join(p.split())) for p in paragraphs)


def _no_bool_metavar() -> None:
    """On/off flags show no ``<bool>`` type in --help, as in typer's plain help (its rich
    help gives every option one). Only where typer's options have ``display_type_rich``."""
    from typer.core import TyperOption

    label = getattr(TyperOption, "display_type_rich", None)
    if label is None or getattr(label, "plaid_flags", False):
        return

    def display_type_rich(self, ctx):
        return None if self.is_flag else label(self, ctx)

    display_type_rich.plaid_flags = True
    TyperOption.display_type_rich = display_type_rich


def _finish_help(*apps: typer.Typer) -> None:
    """Every command's help from its docstring (:func:`_help_text`); flags without a type."""
    for a in apps:
        for info in a.registered_commands:
            info.help = _help_text(info.callback.__doc__)
    _no_bool_metavar()


_finish_help(app, env_app, models_app)  # after the last command above


def _expand_nargs(argv: list[str], flag: str) -> list[str]:
    """Let ``--experts a.pt b.pt`` mean ``--experts a.pt --experts b.pt`` (click options
    take one value each; the paper-style command line lists the experts after one flag)."""
    out_: list[str] = []
    i = 0
    while i < len(argv):
        out_.append(argv[i])
        if argv[i] == flag:
            i += 1
            first = True
            while i < len(argv) and not argv[i].startswith("-"):
                if not first:
                    out_.append(flag)
                out_.append(argv[i])
                first = False
                i += 1
            continue
        i += 1
    return out_


def _refuse_train_distill(argv: list[str]) -> None:
    """``plaid train --algo distill``: an error pointing to ``plaid distill``. (Checked on
    the command line because ``distill`` is not one of --algo's choices: a usage error
    would only list ppo and ptd.)"""
    if argv[:1] != ["train"]:
        return
    pairs = zip(argv, argv[1:] + [""])
    if any(a == "--algo=distill" or (a == "--algo" and b == "distill") for a, b in pairs):
        raise PlaidError(
            f"plaid train learns by RL (--algo {' or '.join(LEARNERS)}). Distillation of "
            "task experts into one student is its own command: plaid distill --experts "
            "TASK=EXPERT.pt [TASK=EXPERT.pt ...] -o STUDENT.pt (see plaid distill --help)")


def main() -> None:
    """Entry point: user errors become one paragraph and a non-zero exit, never a traceback.

    Usage errors, --help and Ctrl-C are handled by typer (standalone mode); PlaidError is
    plaid's own user-facing error; anything else is a bug and says so.
    """
    try:
        _refuse_train_distill(sys.argv[1:])
        app(args=_expand_nargs(sys.argv[1:], "--experts"))
    except PlaidError as exc:  # escape: a message's own brackets are text, not markup
        err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except Exception as exc:
        if os.environ.get("PLAID_DEBUG"):
            raise
        err.print(
            f"[bold red]internal error:[/] {type(exc).__name__}: {exc}. This is a bug in plaid; "
            "rerun with PLAID_DEBUG=1 for the traceback.",
            highlight=False,
        )
        sys.exit(70)


if __name__ == "__main__":
    main()
