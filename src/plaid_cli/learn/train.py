"""``plaid train``: train a policy by RL on one or more tasks, with checkpoints and resume.

Files next to the output ``OUT.pt``:

- ``OUT.ckpt.pt`` — the latest checkpoint (policy, optimiser, counters, random streams),
  written atomically every ``checkpoint_every_s`` seconds, on Ctrl-C / SIGTERM, and
  removed once ``OUT.pt`` is in place. ``--resume`` continues from it with nothing lost
  but the episodes in flight (they restart).
- ``OUT.metrics.jsonl`` and ``OUT.metrics.csv`` — one row per update (``charts/...``,
  ``losses/...``), appended on resume; TensorBoard events of the same rows too when asked
  for (``tensorboard``: ``DIR/<run>``, see ``tblog.py``).

With several tasks the envs are split across them (the paper's MultiTasker baseline);
``init`` (``--from``) fine-tunes an existing policy (the transfer step of PLAID).
"""

from __future__ import annotations

import csv
import json
import math
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch

from ..errors import ConfigError, PlaidError
from ..policy import artifact
from ..policy.networks import ActorCritic, NetworkSpec
from ..sim.rewards import RewardConfig
from ..sim.tasks import TaskSpec, get_task
from ..sim.vec import VecBiped
from . import tblog
from .base import make_settings
from .registry import learners
from .rollout import EpisodeStats


class Interrupted(PlaidError):
    """Training stopped by Ctrl-C or SIGTERM after saving a checkpoint."""

    exit_code = 130


@dataclass
class TrainConfig:
    """Everything that decides a training run's result (and the output place)."""

    out: Path
    tasks: list[str | TaskSpec] = field(default_factory=lambda: ["flat"])
    algo: str = "ppo"
    samples: int = 2_000_000
    seed: int = 0
    init: Path | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    features: tuple[str, ...] | None = None  # None: ("character",) or the init's
    #: a fresh network's NetworkSpec fields (action_prior, init_std, hidden); None: defaults.
    #: Only without ``init`` (a transfer inherits its network)
    network: dict[str, Any] | None = None
    #: with ``init``: set the policy's exploration std to this value (normalised units)
    #: before training; None keeps the init's std
    reset_std: float | None = None
    reward: RewardConfig = field(default_factory=RewardConfig)
    checkpoint_every_s: float = 60.0
    eval_episodes: int = 5
    eval_seconds: float = 10.0
    command: str | None = None
    lineage: dict[str, Any] = field(default_factory=dict)
    #: distillation (algo "distill"): (task, expert file); init is the student's start
    experts: list[tuple[str | TaskSpec, Path]] = field(default_factory=list)
    #: a folder for TensorBoard events (one run under it, ``tblog.run_name``); None: none,
    #: unless the environment variable ``PLAID_TENSORBOARD`` names one (``plaid run``)
    tensorboard: Path | None = None


def paths(out: Path) -> dict[str, Path]:
    stem = out.name[: -len(".pt")] if out.name.endswith(".pt") else out.name
    return {
        "checkpoint": out.with_name(stem + ".ckpt.pt"),
        "jsonl": out.with_name(stem + ".metrics.jsonl"),
        "csv": out.with_name(stem + ".metrics.csv"),
    }


class MetricsLog:
    """Append-only JSONL + CSV (+ TensorBoard events when given ``tb``) of the per-update
    metrics."""

    def __init__(self, files: dict[str, Path], tb: tblog.EventLog | None = None):
        self.jsonl = open(files["jsonl"], "a", buffering=1)
        self.csv_path = files["csv"]
        self._csv_keys: list[str] | None = None
        if self.csv_path.exists() and self.csv_path.stat().st_size:
            with open(self.csv_path) as f:
                self._csv_keys = next(csv.reader(f), None)
        self.csv = open(self.csv_path, "a", newline="", buffering=1)
        self.tb = tb

    def write(self, row: dict[str, float]) -> None:
        self.jsonl.write(json.dumps(row) + "\n")
        if self._csv_keys is None:  # fixed columns: episode figures may be absent at first
            head = ["samples", "updates", "wall_s", *EpisodeStats.KEYS]
            self._csv_keys = head + sorted(k for k in row if k not in head)
            csv.writer(self.csv).writerow(self._csv_keys)
        csv.writer(self.csv).writerow([row.get(k, "") for k in self._csv_keys])
        if self.tb is not None:
            self.tb.write(row)

    def close(self) -> None:
        self.jsonl.close()
        self.csv.close()
        if self.tb is not None:
            self.tb.close()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt so it takes Ctrl-C's clean path (exit 143)."""


def raise_terminated(signum, frame):
    """A SIGTERM handler: raise :class:`Terminated` (the runner installs it too)."""
    raise Terminated


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (a scheduler's kill) takes the same clean path as Ctrl-C."""
    try:
        old = signal.signal(signal.SIGTERM, raise_terminated)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _policy_for(cfg: TrainConfig) -> tuple[ActorCritic, list[str]]:
    """A fresh policy, or the init (--from) policy; returns it and its lineage parents."""
    if cfg.init is None:
        if cfg.reset_std is not None:
            raise ConfigError("reset_std resets a transferred policy's std (it needs --from); "
                              "a fresh network takes its std from network init_std")
        try:
            spec = NetworkSpec(features=tuple(cfg.features or ("character",)),
                               **(cfg.network or {}))
        except ValueError as e:
            raise ConfigError(f"bad network options {cfg.network}: {e}") from None
        return ActorCritic(spec), []
    if cfg.network:
        raise ConfigError(f"--from {cfg.init} inherits its network; network options "
                          f"{cfg.network} apply to a fresh network only")
    policy, manifest = artifact.load_policy(cfg.init)
    if cfg.reset_std is not None:
        with torch.no_grad():
            policy.log_std.fill_(math.log(float(cfg.reset_std)))
    critic_to_units(policy, manifest, cfg.algo, cfg.settings)
    if cfg.features is not None and tuple(cfg.features) != policy.spec.features:
        raise ConfigError(
            f"--from {cfg.init} reads features {list(policy.spec.features)}, but "
            f"{list(cfg.features)} were asked for; add inputs with `plaid inject` first"
        )
    return policy, [manifest["sha256"]]


def critic_to_units(policy: ActorCritic, source: dict[str, Any], algo: str,
                    settings: dict[str, Any] | None) -> None:
    """Put a transferred critic into the units of the learner that goes on with it.

    PPO's critic values returns of the reward as it is; PTD's, returns of the reward times
    its reward scale (1 - γ). A PPO walker transferred to PTD would otherwise bring values
    ~1/(1 - γ) = 20 times PTD's, and the first thousands of TD errors would all be
    negative. The critic's output layer is scaled by the ratio of the two learners' value
    scales (``Learner.value_scale``), which is exact where both use the same γ. Nothing
    changes for a source of the same learner and scale, a distilled student or a source
    whose learner is not known here.
    """
    registry = learners()
    if source.get("learner") not in registry or algo not in registry:
        return
    src_cls, src_settings_cls = registry[source["learner"]]
    dst_cls, dst_settings_cls = registry[algo]
    try:
        src_settings = src_settings_cls(**(source.get("settings") or {}))
    except ValueError:  # settings of another plaid version: leave the critic as it is
        return
    src_scale = src_cls.value_scale(src_settings)
    dst_scale = dst_cls.value_scale(make_settings(dst_settings_cls, settings, algo))
    if src_scale is None or dst_scale is None or src_scale == dst_scale:
        return
    factor = dst_scale / src_scale
    with torch.no_grad():
        policy.critic.out.weight.mul_(factor)
        policy.critic.out.bias.mul_(factor)


def _distill_parts(cfg: TrainConfig):
    """Experts (loaded, checked) and the student's init file for a distillation."""
    from .distill import Expert, check_experts

    if not cfg.experts:
        raise ConfigError("distillation needs at least one expert (--experts task=file.pt)")
    experts = []
    for task, path in cfg.experts:
        spec = get_task(task)
        pol, man = artifact.load_policy(path)
        experts.append(Expert(spec.name, pol, man["sha256"]))
    init = cfg.init
    if init is None:  # the paper: the student starts from the most recent policy
        init = max((p for _, p in cfg.experts), key=lambda p: artifact.read_manifest(p)["created"])
    student, man = artifact.load_policy(init)
    check_experts(student, experts, str(init))
    parents = list(dict.fromkeys([e.sha256 for e in experts] + [man["sha256"]]))
    return experts, student, parents


def _split_tasks(tasks: list[str], n: int) -> list[str]:
    """Envs split across tasks as evenly as possible (env i gets task i mod k)."""
    return [tasks[i % len(tasks)] for i in range(n)]


class Trainer:
    """One training run in three parts: :meth:`setup` (the env and the learner, fresh or
    from the checkpoint), :meth:`loop` (iterate, log and checkpoint until the sample budget
    is spent; Ctrl-C / SIGTERM save a checkpoint) and :meth:`finish` (evaluate, write the
    policy, drop the checkpoint). ``train()`` runs them in turn."""

    def __init__(self, cfg: TrainConfig):
        registry = learners()
        if cfg.algo not in registry:
            raise ConfigError(f"unknown learner {cfg.algo!r}; choose one of {sorted(registry)}")
        self.cfg = cfg
        self.files = paths(cfg.out)
        self.learner_cls, settings_cls = registry[cfg.algo]
        self.specs = [get_task(t) for t in cfg.tasks]
        #: the manifest's lineage: the config's, plus a distillation's experts
        self.lineage = dict(cfg.lineage)
        self.parents: list[str] = []  # the lineage's parents: the init's, or the experts'
        self.distill = cfg.algo == "distill"
        self.experts: list = []  # a distillation's, and its student's start
        self.student: ActorCritic | None = None
        if self.distill:
            self.experts, self.student, self.parents = _distill_parts(cfg)
            self.specs = [get_task(t) for t, _ in cfg.experts]
            self.lineage["experts"] = {e.task: e.sha256 for e in self.experts}
        self.settings = make_settings(settings_cls, cfg.settings, cfg.algo)
        if self.distill:  # beta's schedule follows the budget; the manifest records it
            from .distill import anneal_updates_for

            self.settings = self.settings.model_copy(
                update={"anneal_updates": anneal_updates_for(self.settings, cfg.samples)})
        self.tb_root = tblog.root_dir(cfg.tensorboard)
        self.elapsed = 0.0

    def check_files(self, resume: bool, force: bool) -> bool | None:
        """Whether to resume (None: the run finished already, nothing to do); clears the
        metrics of a fresh run and makes the output's folder."""
        cfg, ckpt = self.cfg, self.files["checkpoint"]
        if ckpt.exists() and not resume and not force:
            raise PlaidError(
                f"{ckpt} holds an interrupted run of {cfg.out}; rerun with --resume to "
                "continue it, or --force to discard it and start over"
            )
        if resume and not ckpt.exists():
            if cfg.out.exists():
                return None
            resume = False
        if not resume:
            for key in ("jsonl", "csv"):
                self.files[key].unlink(missing_ok=True)
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
        if self.tb_root is not None:
            tblog.require()  # before any work: says how to install it
        return resume

    def setup(self, resume: bool) -> None:
        """The env and the learner: a fresh policy (or the init's), or the checkpoint's
        policy, learner state, env random streams and elapsed time."""
        cfg, s = self.cfg, self.settings
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(1)
        self.env = VecBiped(s.num_envs, _split_tasks(self.specs, s.num_envs),
                            reward=cfg.reward, seed=cfg.seed)
        self.resumed = resume
        if resume:
            policy, ck_manifest, extra = artifact.load_checkpoint(self.files["checkpoint"])
            self.parents = ck_manifest["lineage"]["parents"]
            for rng, state in zip(self.env.rngs, extra["env_rngs"]):
                rng.bit_generator.state = state
            self.env.reset_all()
            self.learner = self._make_learner(policy)
            self.learner.load_state_dict(extra["learner"])
            self.elapsed = float(extra["elapsed"])
            # rows logged after the checkpoint (kill -9) are done again
            _truncate_metrics(self.files, self.learner.samples)
        else:
            if self.distill:
                policy = self.student
            else:
                policy, self.parents = _policy_for(cfg)
            self.learner = self._make_learner(policy)

    def _make_learner(self, policy: ActorCritic):
        if self.distill:
            return self.learner_cls(policy, self.experts, self.env, self.settings,
                                    seed=self.cfg.seed)
        return self.learner_cls(policy, self.env, self.settings, seed=self.cfg.seed)

    def loop(self, on_update: Callable[[dict], None] | None = None) -> None:
        """Iterate until the sample budget is spent, logging each update and checkpointing
        every ``checkpoint_every_s``; an interrupt saves a checkpoint and raises
        :class:`Interrupted`."""
        cfg, learner = self.cfg, self.learner
        tb = None
        if self.tb_root is not None:
            tb = tblog.EventLog(self.tb_root / tblog.run_name(cfg.out, self.lineage, cfg.seed),
                                resume_at=learner.samples if self.resumed else None)
        log = MetricsLog(self.files, tb)
        last_ckpt = time.monotonic()
        t_start = time.monotonic() - self.elapsed
        try:
            with _sigterm_as_interrupt():
                while learner.samples < cfg.samples:
                    metrics = learner.iterate()
                    self.elapsed = time.monotonic() - t_start
                    row = {"samples": learner.samples, "updates": learner.updates,
                           "wall_s": round(self.elapsed, 3), **metrics}
                    log.write(row)
                    if on_update is not None:
                        on_update(row)
                    if time.monotonic() - last_ckpt >= cfg.checkpoint_every_s:
                        self.checkpoint()
                        last_ckpt = time.monotonic()
        except KeyboardInterrupt as exc:
            self.elapsed = time.monotonic() - t_start
            self.checkpoint()
            stopped = Interrupted(
                f"interrupted at {learner.samples:,} samples; checkpoint saved to "
                f"{self.files['checkpoint']}. Rerun the same command with --resume to continue."
            )
            if isinstance(exc, Terminated):
                stopped.exit_code = 143  # 128 + SIGTERM, as a shell reports a TERM kill
            raise stopped from None
        finally:
            log.close()
            self.env.close()

    def manifest_fields(self) -> dict[str, Any]:
        cfg = self.cfg
        return dict(
            tasks=[t.name for t in self.specs], learner=cfg.algo,
            settings=self.settings.model_dump(mode="json"),
            samples=int(self.learner.samples), wall_time_s=round(self.elapsed, 2),
            lineage={"parents": self.parents, **self.lineage},
            **({"command": cfg.command} if cfg.command else {}),
        )

    def checkpoint(self) -> None:
        """Write the checkpoint: the policy, the learner's state, the env's random streams
        and the elapsed time."""
        extra = {
            "learner": self.learner.state_dict(),
            "env_rngs": [rng.bit_generator.state for rng in self.env.rngs],
            "elapsed": self.elapsed,
        }
        artifact.save_checkpoint(self.files["checkpoint"], self.learner.policy, extra,
                                 **self.manifest_fields())

    def finish(self) -> dict:
        """Evaluate the policy on each task, write it, drop the checkpoint; returns the
        policy's manifest."""
        cfg, policy = self.cfg, self.learner.policy
        evaluation = {}
        if cfg.eval_episodes > 0:
            from ..evaluate import evaluate

            for t in self.specs:
                r = evaluate(policy, t, episodes=cfg.eval_episodes, seconds=cfg.eval_seconds,
                             reward=cfg.reward)
                r.pop("per_episode", None)
                evaluation[t.name] = r
        manifest = artifact.save_policy(cfg.out, policy, evaluation=evaluation,
                                        **self.manifest_fields())
        self.files["checkpoint"].unlink(missing_ok=True)
        return manifest


def train(
    cfg: TrainConfig,
    resume: bool = False,
    force: bool = False,
    on_update: Callable[[dict], None] | None = None,
) -> dict:
    """Run (or resume) a training run; returns the final artifact's manifest."""
    trainer = Trainer(cfg)
    resume_it = trainer.check_files(resume, force)
    if resume_it is None:
        return artifact.read_manifest(cfg.out)  # finished already: nothing to do
    trainer.setup(resume_it)
    trainer.loop(on_update)
    return trainer.finish()


def _truncate_metrics(files: dict[str, Path], samples: int) -> None:
    """Keep the metrics rows up to a checkpoint's sample count (atomically rewritten)."""
    import os

    for key in ("jsonl", "csv"):
        f = files[key]
        if not f.exists():
            continue
        lines = f.read_text().splitlines(keepends=True)
        if key == "jsonl":
            keep = [ln for ln in lines if ln.strip() and json.loads(ln)["samples"] <= samples]
        else:
            keep = lines[:1] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= samples]
        tmp = f.with_name(f.name + ".tmp")
        tmp.write_text("".join(keep))
        os.replace(tmp, f)
