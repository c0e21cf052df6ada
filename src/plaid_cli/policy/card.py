"""``plaid models card FILE -o DIR``: a policy as a Hugging Face-style model folder.

The folder holds a copy of the policy file (byte for byte, its content hash checked) and
a ``README.md`` whose YAML front matter is what the Hugging Face Hub reads from a model
card (``library_name``, ``tags``, ``pipeline_tag`` and ``model-index``: one result per
task and evaluation split, from the evaluations the manifest recorded, and with
``--eval`` from a new evaluation on the test split), followed by the card itself: what
the policy is, its results, how it was made (command, curriculum, step, lineage, library
versions and plaid's commit) and how to load it.

Only what the manifest says is written: no figure is made up, and a policy with no
recorded evaluation gets no ``model-index`` (the card says to add ``--eval``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .. import fileio
from ..errors import PlaidError
from ..outputs import check_output
from ..sim import biped
from ..sim.tasks import BUILTIN_TASKS, env_id
from .artifact import read_manifest

#: the card's page, beside the copied policy file
CARD_NAME = "README.md"
#: the split a row recorded before plaid had splits came from: the evaluations of that
#: time used the validation split's seed (1,000,003), the default ever since
LEGACY_SPLIT = "validation"
TAGS = ("reinforcement-learning", "deep-reinforcement-learning", "locomotion", "mujoco",
        "plaid")


def _dataset_type(task: str) -> str:
    """The Gymnasium id of a built-in task (``plaid/Biped2D-Flat-v0``), else plaid/<task>."""
    return env_id(BUILTIN_TASKS[task].terrain) if task in BUILTIN_TASKS else f"plaid/{task}"


def recorded_results(manifest: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The manifest's evaluations as card rows, by task: only rows with a numeric
    ``avg_reward`` (the paper's measure) count."""
    rows = []
    evaluation = manifest.get("evaluation") or {}
    order = {t: i for i, t in enumerate(manifest.get("tasks") or [])}
    for key, r in sorted(evaluation.items(), key=lambda kv: (order.get(kv[0], len(order)),
                                                             kv[0])):
        if not isinstance(r, Mapping) or not isinstance(r.get("avg_reward"), (int, float)):
            continue
        rows.append({
            "task": str(r.get("task", key)),
            "split": str(r.get("split") or LEGACY_SPLIT),
            "seed": r.get("seed"),
            "episodes": r.get("episodes"),
            "seconds": r.get("seconds"),
            "avg_reward": float(r["avg_reward"]),
            "avg_reward_se": r.get("avg_reward_se"),
            "falls": r.get("falls"),
            "source": "recorded when the policy was made",
        })
    return rows


def evaluate_now(policy_path: Path, tasks: list[str], episodes: int, seconds: float
                 ) -> list[dict[str, Any]]:
    """New results on the test split (the split for reporting final results)."""
    from ..evaluate import evaluate, split_seed  # simulation: only when asked
    from .artifact import load_policy

    policy, _ = load_policy(policy_path)
    rows = []
    for t in tasks:
        r = evaluate(policy, t, episodes=episodes, seconds=seconds, seed=split_seed("test"))
        rows.append({k: r[k] for k in ("task", "split", "seed", "episodes", "seconds",
                                       "avg_reward", "avg_reward_se", "falls")}
                    | {"source": "plaid models card --eval"})
    return rows


def _run_record(policy_path: Path, manifest: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run record beside a policy made by ``plaid run`` (its curriculum file, seed and
    overrides), if it is that curriculum's; None otherwise."""
    curriculum = (manifest.get("lineage") or {}).get("curriculum")
    index = policy_path.parent / "index.json"
    if not curriculum or not index.is_file():
        return None
    try:
        data = json.loads(index.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("curriculum") != curriculum:
        return None
    return {"file": data.get("file"), "seed": data.get("seed"),
            "overrides": list(data.get("overrides") or [])}


def _metric_name(r: Mapping[str, Any]) -> str:
    shape = (f" ({r['episodes']} x {r['seconds']:g} s episodes)"
             if isinstance(r.get("episodes"), int) and isinstance(r.get("seconds"), (int, float))
             else "")
    return "average reward per step" + shape


def front_matter(manifest: Mapping[str, Any], name: str, results: list[dict[str, Any]]
                 ) -> dict[str, Any]:
    """The card's YAML metadata (the Hugging Face Hub's model card fields)."""
    learner = manifest.get("learner")
    tags = list(dict.fromkeys([*TAGS, *([learner] if learner else []),
                               *(f"terrain-{t}" for t in manifest.get("tasks") or [])]))
    meta: dict[str, Any] = {"library_name": "plaid", "pipeline_tag": "reinforcement-learning",
                            "tags": tags}
    if results:
        entries = []
        for r in results:
            metrics = [{"type": "avg_reward", "value": round(r["avg_reward"], 4),
                        "name": _metric_name(r), "verified": False}]
            if isinstance(r.get("falls"), int) and isinstance(r.get("episodes"), int):
                metrics.append({"type": "falls", "value": r["falls"],
                                "name": f"falls in {r['episodes']} episodes",
                                "verified": False})
            entries.append({
                "task": {"type": "reinforcement-learning", "name": "Reinforcement Learning"},
                "dataset": {"name": f"{r['task']} ({r['split']} split)",
                            "type": _dataset_type(r["task"]), "split": r["split"]},
                "metrics": metrics,
            })
        meta["model-index"] = [{"name": name, "results": entries}]
    return meta


def _cell(value: Any, spec: str = "") -> str:
    if value is None:
        return "—"
    return format(value, spec) if spec else str(value)


def _about(manifest: Mapping[str, Any], file_name: str) -> list[str]:
    net = manifest.get("network") or {}
    tasks = manifest.get("tasks") or []
    return [f"A policy (learner: {manifest.get('learner') or '—'}) for plaid's MuJoCo "
            f"planar biped ({len(biped.JOINTS)} joints driven by PD targets at "
            f"{biped.CONTROL_HZ:g} Hz), made with "
            "[plaid](https://arxiv.org/abs/1802.04765) (PLAID: progressive learning and "
            "integration of locomotion skills by distillation, Berseth et al., ICLR 2018)"
            + (f", trained on {', '.join(tasks)}." if tasks else "."), "",
            f"- file: `{file_name}` (sha256 `{manifest.get('sha256')}`, artifact format "
            f"{manifest.get('format_version')})",
            f"- inputs: {', '.join(net.get('features') or []) or '—'}; hidden layers "
            f"{' x '.join(map(str, net.get('hidden') or [])) or '—'}",
            f"- samples: {_cell(manifest.get('samples'), ',')}; wall time "
            f"{_cell(manifest.get('wall_time_s'), '.0f')} s"]


def _results(results: list[dict[str, Any]]) -> list[str]:
    if not results:
        return ["No evaluation was recorded with this policy; `plaid models card FILE -o "
                "DIR --eval` evaluates it on the test split."]
    lines = ["Average reward per step over each episode's whole time (a fall counts 0 for "
             "the rest), with its standard error over the episodes where recorded. "
             "*validation* is the split every decision used, *test* the one kept for "
             "reporting.", "",
             "| task | split | episodes | avg reward | falls | source |",
             "|---|---|---|---|---|---|"]
    for r in results:
        se = r.get("avg_reward_se")
        reward = f"{r['avg_reward']:.3f}" + (f" ± {se:.3f}" if isinstance(se, float) else "")
        shape = (f"{r['episodes']} x {r['seconds']:g} s" if r.get("episodes") is not None
                 and r.get("seconds") is not None else "—")
        lines.append(f"| {r['task']} | {r['split']} | {shape} | {reward} | "
                     f"{_cell(r.get('falls'))} | {r['source']} |")
    if any(r["source"].startswith("recorded") and r["split"] == LEGACY_SPLIT
           and r["seed"] is None for r in results):
        lines += ["", "Rows without a recorded split were evaluated before plaid had "
                  "splits, on the seed that is now the validation split's."]
    return lines


def _provenance(manifest: Mapping[str, Any]) -> list[str]:
    prov = manifest.get("provenance")
    if not isinstance(prov, Mapping):
        return [f"- plaid {manifest.get('plaid_version')}; library versions and commit "
                "not recorded (the file predates them)"]
    commit = prov.get("commit")
    if prov.get("dirty") is False:
        state = "clean"
    elif prov.get("dirty"):
        state = "uncommitted changes" + (" under src/" if prov.get("src_dirty") else
                                         " outside src/")
    else:
        state = "checkout state unknown"
    return ["- versions: " + ", ".join(f"{k} {prov.get(k) or '?'}"
                                       for k in ("python", "plaid", "torch", "numpy", "mujoco")),
            f"- plaid commit: `{commit}` ({state})" if commit else
            "- plaid commit: not recorded (not run from plaid's git checkout)"]


def _made(manifest: Mapping[str, Any], run: Mapping[str, Any] | None) -> list[str]:
    lineage = manifest.get("lineage") or {}
    lines = ["```", str(manifest.get("command") or "—"), "```", ""]
    if lineage.get("curriculum"):
        where = f"curriculum `{lineage['curriculum']}`"
        if run and run.get("file"):
            where += f" (file `{run['file']}`, seed {run.get('seed')}"
            where += (f", overrides {', '.join(map(str, run['overrides']))})"
                      if run.get("overrides") else ")")
        lines.append(f"- {where}, step `{lineage.get('step')}`"
                     + (f", fingerprint `{lineage['fingerprint'][:12]}`"
                        if lineage.get("fingerprint") else ""))
    else:
        lines.append("- not made by a curriculum (`plaid train`, `distill` or `inject`)")
    if lineage.get("parents"):
        lines.append("- made from: " + ", ".join(f"`{p[:12]}`" for p in lineage["parents"]))
    if lineage.get("experts"):
        lines.append("- experts: " + ", ".join(f"{t} `{h[:12]}`"
                                               for t, h in sorted(lineage["experts"].items())))
    return lines + _provenance(manifest)


def _use(manifest: Mapping[str, Any], file_name: str) -> list[str]:
    tasks = manifest.get("tasks") or []
    first = tasks[0] if tasks else "flat"
    return [f"With plaid {manifest.get('plaid_version')} or later installed (in a checkout "
            "of plaid: `pip install torch==2.13.0 && pip install -e .`):", "", "```bash",
            f"plaid models show {file_name}",
            f"plaid eval {file_name} --tasks {','.join(tasks) or 'flat'} --split test",
            f"plaid render {file_name} --task {first} -o walk.gif",
            "```", "", "```python", "from plaid_cli.policy.artifact import load_policy",
            "from plaid_cli.evaluate import evaluate", "",
            f"policy, manifest = load_policy({file_name!r})  # weights_only: no code runs",
            f"print(evaluate(policy, {first!r}, episodes=10, seconds=20.0)['avg_reward'])",
            "actions = policy.act(observations)  # (N, OBS_DIM) -> PD targets (N, joints)",
            "```", "", "The file loads only with `torch.load(weights_only=True)`; plaid "
            "checks its content hash and refuses a tampered file."]


def card_text(manifest: Mapping[str, Any], file_name: str, results: list[dict[str, Any]],
              run: Mapping[str, Any] | None = None) -> str:
    """The whole README.md of a card (front matter and page): a pure function."""
    name = Path(file_name).stem
    meta = yaml.safe_dump(front_matter(manifest, name, results), sort_keys=False,
                          allow_unicode=True, width=1000)
    lines = ["---", meta.rstrip("\n"), "---", "", f"# {name}", "",
             *_about(manifest, file_name), "", "## Results", "", *_results(results), "",
             "## How it was made", "", *_made(manifest, run), "", "## Use", "",
             *_use(manifest, file_name), ""]
    return "\n".join(lines)


def write_card(policy_path: Path | str, out_dir: Path | str, evaluate: bool = False,
               episodes: int = 10, seconds: float = 20.0, force: bool = False) -> Path:
    """Write the card folder ``out_dir`` (README.md and the policy's copy); returns the
    page. Refuses, before any work, a folder that is a file, an existing page or copy
    (unless ``force``) and a copy over the policy itself."""
    src, out = Path(policy_path), Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PlaidError(f"-o {out} is a file; a model card is a folder (its README.md and "
                         "the policy). Give a folder path.")
    copy, page = out / src.name, out / CARD_NAME
    if copy == page:
        raise PlaidError(f"{src}: a policy file named {CARD_NAME} would be its own card's "
                         "page; rename it (policy files end in .pt)")
    for p in (copy, page):
        check_output(p, [src], force)
    manifest = read_manifest(src)  # format and hash checked: a damaged file gets no card
    results = recorded_results(manifest)
    if evaluate:
        tasks = list(manifest.get("tasks") or []) or sorted({r["task"] for r in results})
        if not tasks:
            raise PlaidError(f"{src}: its manifest names no task to evaluate on; evaluate "
                             "it with plaid eval --tasks ... instead")
        results += evaluate_now(src, tasks, episodes, seconds)
    text = card_text(manifest, src.name, results, _run_record(src, manifest))
    with fileio.reading(src, "policy file"):
        data = src.read_bytes()
    fileio.write_bytes(copy, data)
    if read_manifest(copy)["sha256"] != manifest["sha256"]:  # the copy is the policy
        os.unlink(copy)
        raise PlaidError(f"{src} changed while it was copied to {copy}; run again")
    fileio.write_text(page, text)
    return page
