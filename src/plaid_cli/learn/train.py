"""``plaid train``: train a policy by RL on one or more tasks, with checkpoints and resume.

Files next to the output ``OUT.pt``:

- ``OUT.ckpt.pt`` — the latest checkpoint (policy, optimiser, counters, random streams),
  written atomically every ``checkpoint_every_s`` seconds, on Ctrl-C / SIGTERM, and
  removed once ``OUT.pt`` is in place. ``--resume`` continues from it with nothing lost
  but the episodes in flight (they restart). ``OUT.ckpt.prev.pt`` is the one before it
  (a hard link made before each new checkpoint replaces it): a checkpoint that fails to
  load is moved aside to ``OUT.ckpt.pt.damaged``, with a warning, and the run goes on from
  the previous one, or from scratch when none is good.
- ``OUT.pt.lock`` — held (``flock``) by the one process training ``OUT`` (see
  :func:`plaid_cli.fileio.output_lock`); a second writer exits 3 at once, naming it.
- ``OUT.metrics.jsonl`` and ``OUT.metrics.csv`` — one row per update (``charts/...``,
  ``losses/...``), appended on resume; TensorBoard events of the same rows too when asked
  for (``tensorboard``: ``DIR/<run>``, see ``tblog.py``).

With several tasks the envs are split across them (the paper's MultiTasker baseline);
``init`` (``--from``) fine-tunes an existing policy (the transfer step of PLAID).

Before any training ``train()`` checks the output: not a folder, not one of the run's
inputs (``--from``, an expert; not even with ``force``), a folder it can write in, and no
existing file unless ``force`` (or the run store's step that owns it). Every file is
written through :mod:`plaid_cli.fileio` (atomic; a full disk is an EnvironmentFault).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch

from .. import fileio
from ..errors import ArtifactError, ConfigError, EnvironmentFault, PlaidError
from ..outputs import same_file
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
    """The files of a run beside its output: the checkpoint, the previous checkpoint and
    the metrics (the lock is :func:`plaid_cli.fileio.lock_path`)."""
    stem = out.name[: -len(".pt")] if out.name.endswith(".pt") else out.name
    return {
        "checkpoint": out.with_name(stem + ".ckpt.pt"),
        "previous": out.with_name(stem + ".ckpt.prev.pt"),
        "jsonl": out.with_name(stem + ".metrics.jsonl"),
        "csv": out.with_name(stem + ".metrics.csv"),
    }


#: ``on_notice(level, text)``: ``level`` is "info" (a budget rounded up to whole
#: iterations, stale temporary files removed) or "warning" (a damaged checkpoint)
OnNotice = Callable[[str, str], None]


def print_warnings(level: str, text: str) -> None:
    """The default ``on_notice``: warnings on stderr, information dropped."""
    if level == "warning":
        print(f"warning: {text}", file=sys.stderr, flush=True)


def _iteration(settings: Any) -> tuple[int, str] | None:
    """Samples per learner iteration and how they are made (``num_envs x horizon``), from
    the settings of a learner that iterates that way (PPO, distillation: ``horizon``; PTD:
    ``steps_per_iterate``); None for one that does not say."""
    n = getattr(settings, "num_envs", None)
    for key in ("horizon", "steps_per_iterate"):
        t = getattr(settings, key, None)
        if isinstance(n, int) and isinstance(t, int) and n * t > 0:
            return n * t, f"num_envs x {key}"
    return None


def _rounded(samples: int, settings: Any) -> tuple[int, str | None]:
    """The samples a budget trains (whole iterations) and, when that is more, the notice."""
    it = _iteration(settings)
    if it is None:
        return int(samples), None
    per, how = it
    planned = -(-int(samples) // per) * per
    if planned == samples:
        return planned, None
    return planned, (f"{samples:,} samples asked; trains {planned:,}: whole iterations of "
                     f"{per:,} ({how})")


def planned_samples(cfg: TrainConfig) -> int:
    """The samples ``train(cfg)`` trains: its budget rounded up to whole iterations (each
    iteration collects ``num_envs x horizon`` samples). For a progress display's total."""
    registry = learners()
    if cfg.algo not in registry:
        return int(cfg.samples)
    settings = make_settings(registry[cfg.algo][1], cfg.settings, cfg.algo)
    return _rounded(cfg.samples, settings)[0]


class MetricsLog:
    """Append-only JSONL + CSV (+ TensorBoard events when given ``tb``) of the per-update
    metrics."""

    def __init__(self, files: dict[str, Path], tb: tblog.EventLog | None = None):
        self.jsonl_path, self.csv_path = files["jsonl"], files["csv"]
        self._csv_keys: list[str] | None = None
        try:
            self.jsonl = open(self.jsonl_path, "a", buffering=1)
        except OSError as e:
            raise fileio.fault(self.jsonl_path, "open", e) from None
        try:
            if self.csv_path.exists() and self.csv_path.stat().st_size:
                with open(self.csv_path) as f:
                    self._csv_keys = next(csv.reader(f), None)
            self.csv = open(self.csv_path, "a", newline="", buffering=1)
        except OSError as e:
            self.jsonl.close()
            raise fileio.fault(self.csv_path, "open", e) from None
        self.tb = tb

    def write(self, row: dict[str, float]) -> None:
        try:
            self.jsonl.write(json.dumps(row) + "\n")
        except OSError as e:  # a full disk: the checkpoints written so far are intact
            raise fileio.fault(self.jsonl_path, "append to", e) from None
        try:
            if self._csv_keys is None:  # fixed columns: episode figures may be absent at first
                head = ["samples", "updates", "wall_s", *EpisodeStats.KEYS]
                self._csv_keys = head + sorted(k for k in row if k not in head)
                csv.writer(self.csv).writerow(self._csv_keys)
            csv.writer(self.csv).writerow([row.get(k, "") for k in self._csv_keys])
        except OSError as e:
            raise fileio.fault(self.csv_path, "append to", e) from None
        if self.tb is not None:
            self.tb.write(row)

    def close(self) -> None:
        for f in (self.jsonl, self.csv):
            try:  # line-buffered: nothing is left to flush but a failed row's rest
                f.close()
            except OSError:
                pass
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
        #: the samples this run trains: the budget rounded up to whole iterations
        self.planned_samples, self.budget_notice = _rounded(cfg.samples, self.settings)
        #: where notices go (``train(on_notice=...)``); by default warnings to stderr
        self.notify: OnNotice = print_warnings
        #: the checkpoint a resume loads: (its path, what load_checkpoint returned)
        self.resume_from: tuple[Path, tuple] | None = None

    # -- the output, before any work ---------------------------------------------------
    def inputs(self) -> list[tuple[str, Path]]:
        """The files this run reads: (``--from`` / ``init`` / ``expert``, path)."""
        found = [("expert", Path(p)) for _, p in self.cfg.experts]
        if self.cfg.init is not None:
            found.insert(0, ("--from" if not self.distill else "init", Path(self.cfg.init)))
        return found

    def check_target(self) -> None:
        """Refuse an output that is a folder or one of the run's inputs (whatever
        ``force`` says), and one in a folder this process cannot write in
        (EnvironmentFault); before the lock and before any training."""
        out = self.cfg.out
        if out.is_dir():
            raise PlaidError(f"-o {out} is a folder; give the path of a policy file (e.g. "
                             f"{out / 'policy.pt'})")
        for what, src in self.inputs():
            if same_file(out, src):
                raise PlaidError(
                    f"-o {out} is also an input of this run ({what} {src}); writing it would "
                    "destroy that input, so it is refused even with --force; give another -o")
        fileio.check_writable(out.parent, out)

    def clean_temps(self) -> None:
        """Remove the temporary files a killed writer of this output left (with the
        output's lock held, so none is a live writer's)."""
        out = self.cfg.out
        names = [out.name] + [p.name for p in self.files.values()]
        removed = [p for n in names for p in fileio.clean_stale_temps(out.parent, n)]
        for legacy in (self.files["jsonl"], self.files["csv"]):  # older plaid: NAME.tmp
            old = legacy.with_name(legacy.name + ".tmp")
            if old.is_file():
                old.unlink(missing_ok=True)
                removed.append(old)
        if removed:
            self.notify("info", f"removed {len(removed)} temporary file(s) an interrupted "
                        f"writer of {out} left: {', '.join(p.name for p in removed)}")

    def check_files(self, resume: bool, force: bool, overwrite: bool | None = None
                    ) -> bool | None:
        """Whether to resume (None: the run finished already, nothing to do); clears the
        metrics of a fresh run. ``force``: discard an interrupted run's checkpoints and
        replace an existing output; ``overwrite`` (default: ``force``, or a run store's
        step, which owns its artifact) replaces an existing output only. A checkpoint that
        fails to load is moved aside (see :meth:`usable_checkpoint`)."""
        cfg = self.cfg
        if overwrite is None:
            overwrite = force or cfg.lineage.get("step") is not None
        found = None
        if force and not resume:
            for key in ("checkpoint", "previous"):
                self.files[key].unlink(missing_ok=True)
        else:
            found = self.usable_checkpoint()
        if found is not None and not resume:
            raise PlaidError(
                f"{found[0]} holds an interrupted run of {cfg.out}; rerun with --resume to "
                "continue it, or --force to discard it and start over"
            )
        if resume and found is None:
            if cfg.out.exists():
                return None
            resume = False
        if not resume and cfg.out.exists() and not overwrite:
            raise PlaidError(f"{cfg.out} exists ({_describe(cfg.out)}); give another -o, "
                             "or --force to replace it")
        if not resume:
            for key in ("jsonl", "csv"):
                self.files[key].unlink(missing_ok=True)
        self.resume_from = found
        if self.tb_root is not None:
            tblog.require()  # before any work: says how to install it
        return resume

    def usable_checkpoint(self) -> tuple[Path, tuple] | None:
        """The newest checkpoint that loads (``OUT.ckpt.pt``, else ``OUT.ckpt.prev.pt``)
        and what it holds, or None. One that fails to load is reported (a warning) and
        moved aside to ``NAME.damaged``, so that it can never wedge the output; one the
        machine will not let us read, or one from a newer plaid, is an error instead."""
        damaged = []
        for key in ("checkpoint", "previous"):
            path = self.files[key]
            if not path.exists():
                continue
            try:
                loaded = artifact.load_checkpoint(path)
            except ArtifactError as e:
                if isinstance(e, EnvironmentFault) or _newer_format(path):
                    raise
                dest = _move_aside(path)
                damaged.append(path)
                self.notify("warning", f"the checkpoint {path} cannot be loaded ({e}); moved "
                            f"it aside to {dest.name}")
                continue
            if damaged:
                self.notify("warning", f"going on from the previous checkpoint {path} "
                            f"({loaded[1]['samples']:,} samples)")
            return path, loaded
        if damaged:
            self.notify("warning", f"no good checkpoint of {self.cfg.out} is left: it "
                        "trains from scratch (its metrics start over)")
        return None

    def setup(self, resume: bool) -> None:
        """The env and the learner: a fresh policy (or the init's), or the checkpoint's
        policy, learner state, env random streams and elapsed time."""
        cfg, s = self.cfg, self.settings
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(1)
        self.env = VecBiped(s.num_envs, _split_tasks(self.specs, s.num_envs),
                            reward=cfg.reward, seed=cfg.seed, max_steps=s.episode_steps)
        self.resumed = resume
        if resume:
            if self.resume_from is None:  # setup() called without check_files()
                self.resume_from = (self.files["checkpoint"],
                                    artifact.load_checkpoint(self.files["checkpoint"]))
            policy, ck_manifest, extra = self.resume_from[1]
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
        ckpt = self.files["checkpoint"]
        if ckpt.exists():
            _keep_previous(ckpt, self.files["previous"])
        artifact.save_checkpoint(ckpt, self.learner.policy, extra, **self.manifest_fields())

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
        for key in ("checkpoint", "previous"):
            self.files[key].unlink(missing_ok=True)
        return manifest


def train(
    cfg: TrainConfig,
    resume: bool = False,
    force: bool = False,
    on_update: Callable[[dict], None] | None = None,
    on_notice: OnNotice | None = None,
    overwrite: bool | None = None,
) -> dict:
    """Run (or resume) a training run; returns the final artifact's manifest.

    The output is checked first (:meth:`Trainer.check_target`), then its lock is held for
    the whole run (a second writer: exit 3, see :func:`plaid_cli.fileio.output_lock`).
    ``on_notice(level, text)`` gets what the caller should show: the budget rounded up to
    whole iterations ("info", before training), damaged checkpoints ("warning"); by
    default warnings go to stderr. ``force`` / ``overwrite``: see
    :meth:`Trainer.check_files`.
    """
    trainer = Trainer(cfg)
    trainer.notify = on_notice or print_warnings
    trainer.check_target()
    with fileio.output_lock(cfg.out, cfg.command or f"training {cfg.out}"):
        trainer.clean_temps()
        resume_it = trainer.check_files(resume, force, overwrite)
        if resume_it is None:
            return artifact.read_manifest(cfg.out)  # finished already: nothing to do
        if trainer.budget_notice:
            trainer.notify("info", trainer.budget_notice)
        trainer.setup(resume_it)
        trainer.loop(on_update)
        return trainer.finish()


def _describe(path: Path) -> str:
    """What an existing output is, for the message that refuses to replace it."""
    try:
        m = artifact.read_manifest(path)
    except PlaidError:
        return "not a readable plaid policy"
    return (f"a {m.get('kind', 'policy')} made {m.get('created', '?')}, {m.get('samples', 0):,} "
            f"samples of {m.get('learner')} on {', '.join(m.get('tasks') or []) or '?'}")


def _newer_format(path: Path) -> bool:
    """Whether a file that failed to load was written by a newer plaid (not damage)."""
    from ..policy.migrate import FORMAT_VERSION
    from ..policy.storage import load_raw

    try:
        raw = load_raw(path)
    except PlaidError:
        return False
    version = raw.get("plaid_artifact") if isinstance(raw, dict) else None
    return isinstance(version, int) and not isinstance(version, bool) and \
        version > FORMAT_VERSION


def _move_aside(path: Path) -> Path:
    """Rename a damaged file to ``NAME.damaged`` (``NAME.damaged-<time>`` if taken)."""
    dest = path.with_name(path.name + ".damaged")
    if dest.exists():
        stamp = time.strftime("%Y%m%dT%H%M%S")
        dest = path.with_name(f"{path.name}.damaged-{stamp}")
        k = 1
        while dest.exists():
            k += 1
            dest = path.with_name(f"{path.name}.damaged-{stamp}-{k}")
    try:
        os.replace(path, dest)
    except OSError as e:
        raise fileio.fault(path, "move aside the damaged checkpoint", e) from None
    return dest


def _keep_previous(ckpt: Path, prev: Path) -> None:
    """Make ``prev`` the checkpoint now at ``ckpt`` before a new one replaces it: a hard
    link (no copy, and ``ckpt`` is never missing), or a copy where links are refused."""
    try:
        fileio.place_copy(ckpt, prev)
    except FileNotFoundError as e:
        raise fileio.fault(prev, "write", e) from None


def _truncate_metrics(files: dict[str, Path], samples: int) -> None:
    """Keep the metrics rows up to a checkpoint's sample count (atomically rewritten); a
    row cut short by a kill (after the checkpoint) goes too."""
    for key in ("jsonl", "csv"):
        f = files[key]
        if not f.exists():
            continue
        with fileio.reading(f, "metrics file"):
            lines = f.read_text().splitlines(keepends=True)
        keep = lines[:1] if key == "csv" else []
        for ln in lines[1:] if key == "csv" else lines:
            try:
                n = json.loads(ln)["samples"] if key == "jsonl" else int(ln.split(",", 1)[0])
            except (ValueError, KeyError, TypeError):
                continue
            if n <= samples:  # written before the checkpoint: whole rows
                keep.append(ln)
        fileio.write_text(f, "".join(keep))
