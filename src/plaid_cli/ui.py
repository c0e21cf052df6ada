"""Terminal display: long runs (a rich progress bar on a terminal, plain lines
elsewhere) and policy manifests (``plaid models show``)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table


class TrainProgress:
    """Samples, samples/s, mean reward per step, episode length and ETA of a training run.

    ``update(row)`` takes the trainer's per-update metrics row; ``notice(level, text)``
    the trainer's notices (``train(on_notice=...)``: a budget rounded up to whole
    iterations, a damaged checkpoint set aside), printed above the bar. Off a terminal
    (CI, a pipe, a log file) it prints one line every ``every_s`` seconds instead of
    redrawing. Training runs whole iterations, so it may pass ``total``: the total then
    grows to what was done, and the ETA never goes below 0.
    """

    def __init__(self, console: Console, total: int, title: str = "training", every_s: float = 15.0):
        self.console = console
        self.total = total
        self.title = title
        self.every_s = every_s
        self.live = console.is_terminal
        self._last_print = 0.0
        self._start = time.monotonic()
        self._reward = float("nan")
        self._length = float("nan")
        self._progress = None

    def __enter__(self) -> "TrainProgress":
        if self.live:
            self._progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                TextColumn("{task.completed:,.0f}/{task.total:,.0f} samples"),
                TextColumn("{task.fields[sps]:,.0f}/s"),
                TextColumn("reward/step {task.fields[reward]:.3f}"),
                TextColumn("ep len {task.fields[length]:.0f}"),
                TimeRemainingColumn(),
                console=self.console,
                transient=False,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(
                self.title, total=self.total, sps=0.0, reward=float("nan"), length=float("nan")
            )
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def set_total(self, total: int) -> None:
        """The samples the run will train (its budget rounded up to whole iterations)."""
        self.total = int(total)
        if self._progress is not None:
            self._progress.update(self._task, total=self.total)

    def notice(self, level: str, text: str) -> None:
        """A line from the trainer: ``warning: ...`` for a warning, else as it is."""
        line = f"warning: {text}" if level == "warning" else text
        if self._progress is not None:
            self._progress.console.print(line, markup=False, highlight=False)
        else:
            print(line, file=sys.stderr, flush=True)

    def update(self, row: dict) -> None:
        self._reward = row.get("charts/reward_per_step", self._reward)
        self._length = row.get("charts/episode_length", self._length)
        samples = row["samples"]
        if samples > self.total:  # a last whole iteration past the budget
            self.set_total(samples)
        sps = samples / max(row.get("wall_s", 0.0), 1e-9)
        if self._progress is not None:
            self._progress.update(
                self._task, completed=samples, sps=sps,
                reward=self._reward, length=self._length,
            )
            return
        now = time.monotonic()
        if now - self._last_print >= self.every_s or samples >= self.total:
            self._last_print = now
            eta = max(0.0, (self.total - samples) / max(sps, 1e-9))
            print(
                f"{self.title}: {samples:,}/{self.total:,} samples  {sps:,.0f}/s  "
                f"reward/step {self._reward:.3f}  ep len {self._length:.0f}  eta {eta:.0f} s",
                file=sys.stderr, flush=True,
            )


def _num(v: float, fmt: str) -> str:
    return "-" if v != v else format(v, fmt)  # NaN before the first finished episode


class RunProgress:
    """``plaid run``'s display, fed the runner's events (``handle(kind, info)``).

    On a terminal: a live overall line (step k of n, samples, ETA) and a bar per running
    step with samples/s, reward per step and episode length (several with ``--jobs``).
    Off a terminal: one plain line per running step every ``every_s`` seconds. ``quiet``
    drops the plan lines and the progress, keeping one line per step started / finished.
    """

    def __init__(self, console: Console, log: Console | None = None, quiet: bool = False,
                 every_s: float = 15.0):
        self.console = console
        self.log_console = log or console
        self.quiet = quiet
        self.every_s = every_s
        self.live = console.is_terminal and not quiet
        self.n_steps = 0  # steps this run executes
        self.k = 0  # steps started
        self.total_samples = 0
        self.done_samples = 0  # finished steps' samples trained in this run
        self.steps: dict[tuple, dict] = {}
        self._start = time.monotonic()
        self._progress: Progress | None = None
        self._overall = None

    # -- context ---------------------------------------------------------------------
    def __enter__(self) -> "RunProgress":
        if self.live:
            self._progress = Progress(
                TextColumn("{task.description}"), BarColumn(bar_width=30),
                TextColumn("{task.fields[info]}"), console=self.console, transient=True,
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None

    def log(self, text: str) -> None:
        if self._progress is not None:
            self._progress.console.print(text, highlight=False)
        else:
            self.log_console.print(text, highlight=False)

    # -- figures ---------------------------------------------------------------------
    def _run_samples(self) -> int:
        return self.done_samples + sum(s["samples"] - s["first"] for s in self.steps.values())

    def overall(self) -> str:
        done = self._run_samples()
        elapsed = time.monotonic() - self._start
        left = max(self.total_samples - done, 0)
        eta = left / (done / elapsed) if done > 0 and elapsed > 0 else float("nan")
        return (f"step {min(self.k, self.n_steps)} of {self.n_steps}; "
                f"{done:,}/{self.total_samples:,} samples; eta {_eta(eta)}")

    def _step_info(self, s: dict) -> str:
        sps = s["samples"] / s["wall"] if s["wall"] > 0 else 0.0
        return (f"{s['samples']:,}/{s['total']:,} samples  {sps:,.0f}/s  reward/step "
                f"{_num(s['reward'], '.3f')}  ep len {_num(s['length'], '.0f')}")

    # -- events ----------------------------------------------------------------------
    def handle(self, kind: str, info: dict) -> None:
        """Show one runner event (``plan``, ``start``, ``progress``, ``node``, ``log``,
        ``finish``); other kinds are ignored."""
        on = getattr(self, f"_on_{kind}", None)
        if on is not None:
            on((info.get("seed"), info.get("step")), info)

    def _on_plan(self, key: tuple, info: dict) -> None:
        if info["status"] == "run":
            self.n_steps += 1
            self.total_samples += int(info.get("samples") or 0) \
                if info.get("reason") != "reused" else 0
        if not self.quiet:
            why = info["reason"] + (f": {info['detail']}" if info.get("reason") in (
                "reused", "artifact missing", "artifact changed on disk") else "")
            self.log(f"  plan  seed {info['seed']}  {info['step']:<28} {info['kind']:<9} "
                     f"{info['status']} ({why})")

    def _on_start(self, key: tuple, info: dict) -> None:
        self.k += 1
        verb = {"restored": "restoring ", "recovered": "recording "}.get(info.get("reason"),
                                                                       "reusing ")
        how = (verb + info["reused"]) if info.get("reused") else (
            "resuming" if info.get("resume") else info["reason"])
        self.log(f"[bold]▶ {info['step']}[/] ({info['kind']}, seed {info['seed']}, {how})"
                 f"  [dim]step {self.k} of {self.n_steps}[/]")
        total = int(info.get("samples") or 0) if not info.get("reused") else 0
        s = {"title": f"{info['step']} (seed {info['seed']})", "total": total,
             "samples": 0, "first": 0, "wall": 0.0, "reward": float("nan"),
             "length": float("nan"), "seen": False, "last_print": None, "task": None}
        self.steps[key] = s
        if self._progress is not None and total:
            if self._overall is None:
                self._overall = self._progress.add_task("[bold]run", total=None, info="")
            s["task"] = self._progress.add_task(s["title"], total=total,
                                                info=self._step_info(s))
        self._refresh()

    def _on_progress(self, key: tuple, info: dict) -> None:
        s = self.steps.get(key)
        if s is None:
            return
        row = info["row"]
        if not s["seen"]:
            s["first"], s["seen"] = int(row["samples"]) - _first_batch(row), True
        s["samples"] = int(row["samples"])
        s["wall"] = float(row.get("wall_s", 0.0))
        s["reward"] = row.get("charts/reward_per_step", s["reward"])
        s["length"] = row.get("charts/episode_length", s["length"])
        if self._progress is not None and s["task"] is not None:
            self._progress.update(s["task"], completed=min(s["samples"], s["total"]),
                                  info=self._step_info(s))
            self._refresh()
        elif not self.quiet and not self.live:
            now = time.monotonic()
            if s["last_print"] is None or now - s["last_print"] >= self.every_s:
                s["last_print"] = now
                self.log(f"  {s['title']}: {self._step_info(s)}; run: {self.overall()}")

    def _on_node(self, key: tuple, info: dict) -> None:
        """--executor ray: where a step runs (again, after a retry)."""
        s = self.steps.get(key)
        where = f"node {info['node']}, pid {info['pid']}"
        if s is not None:
            s["node"] = info["node"]
            s["title"] = f"{info['step']} (seed {info['seed']}) @ {info['node']}"
            if self._progress is not None and s["task"] is not None:
                self._progress.update(s["task"], description=s["title"])
        if not self.quiet or info.get("attempt", 1) > 1:
            self.log(f"  ↳ {info['step']} (seed {info['seed']}) on {where}"
                     + (f" [bold](retry {info['attempt'] - 1}"
                        + (f", from its checkpoint at {info['resumed_at']:,} samples"
                           if info.get("resumed_at") else ", from the start") + ")[/]"
                        if info.get("attempt", 1) > 1 else ""))

    def _on_log(self, key: tuple, info: dict) -> None:
        self.log(f"  [bold yellow]![/] {info['text']}")

    def _on_finish(self, key: tuple, info: dict) -> None:
        s = self.steps.pop(key, None)
        if s is not None:
            self.done_samples += max(int(info.get("samples", 0)) - s["first"], 0) \
                if not info.get("reused_from") else 0
            if self._progress is not None and s["task"] is not None:
                self._progress.remove_task(s["task"])
        ev = info.get("evaluation") or {}
        figs = ", ".join(f"{k} {v['avg_reward'] if isinstance(v, dict) else v:.3f}"
                         for k, v in ev.items())
        self.log(f"  ✓ {info['step']}  {info.get('samples', 0):,} samples, "
                 f"{info.get('wall_time_s', 0):.0f} s" + (f"; avg reward {figs}" if figs else "")
                 + (f"  [dim]({info['reused_from']})[/]" if str(info.get("reused_from", ""))
                    .startswith(("restored ", "recovered ")) else
                    f"  [dim](reused from {info['reused_from']})[/]"
                    if info.get("reused_from") else "")
                 + (f"  [dim](on {info['node']})[/]" if info.get("node") else ""))
        self._refresh()

    def _refresh(self) -> None:
        if self._progress is not None and self._overall is not None:
            self._progress.update(self._overall, info=self.overall())


def _first_batch(row: dict) -> int:
    """Samples of the update that produced ``row`` (so a step's first row counts)."""
    u = row.get("updates")
    if isinstance(u, (int, float)) and u > 0:
        return int(row["samples"] // u) if row["samples"] else 0
    return 0


def _eta(seconds: float) -> str:
    if seconds != seconds:
        return "-"
    seconds = int(seconds)
    if seconds >= 3600:
        return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"
    if seconds >= 60:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds} s"


# ------------------------------------------------------------------------ manifests
def _fmt(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "—"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_fmt(v) for v in value) if value else "—"
    return str(value)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k in d:
        v = d[k]
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            rows += _flatten(v, key + ".")
        else:
            rows.append((key, v))
    return rows


def _manifest_rows(manifest: Mapping[str, Any]) -> list[tuple[str, Any]]:
    net = manifest.get("network") or {}
    lineage = manifest.get("lineage") or {}
    wall = manifest.get("wall_time_s")
    samples = manifest.get("samples")
    fmt = manifest.get("format_version")
    if manifest.get("migrated_from") is not None:
        fmt = f"{fmt} (the file is format {manifest['migrated_from']}, migrated on load)"
    return [
        ("kind", manifest.get("kind")),
        ("sha256", manifest.get("sha256")),
        ("format", fmt),
        ("plaid version", manifest.get("plaid_version")),
        ("created", manifest.get("created")),
        ("tasks", manifest.get("tasks")),
        ("learner", manifest.get("learner")),
        ("samples", f"{samples:,}" if isinstance(samples, int) else samples),
        ("wall time", f"{wall:.1f} s" if isinstance(wall, (int, float)) else wall),
        ("features", net.get("features")),
        ("hidden", " x ".join(map(str, net.get("hidden", ()))) or None),
        ("action prior", net.get("action_prior")),
        ("parents", [str(p)[:12] for p in lineage.get("parents", [])]),
        ("step", lineage.get("step")),
        ("curriculum", lineage.get("curriculum")),
        ("fingerprint", lineage.get("fingerprint")),
        ("command", manifest.get("command")),
        *_provenance_rows(manifest.get("provenance")),
    ]


def _provenance_rows(section: Any) -> list[tuple[str, Any]]:
    """``versions`` and ``commit`` of a manifest's provenance (policy/provenance.py);
    one row saying it is not recorded for a file written before plaid recorded it."""
    if not isinstance(section, Mapping):
        return [("provenance", "not recorded (written before plaid recorded it)")]
    versions = ", ".join(f"{n} {section.get(n) or '?'}"
                         for n in ("python", "torch", "numpy", "mujoco"))
    commit = section.get("commit")
    if commit is None:
        where = "not recorded (not run from plaid's git checkout, or git did not answer)"
    else:
        state = ("clean" if section.get("dirty") is False else
                 "uncommitted changes under src/" if section.get("src_dirty") else
                 "uncommitted changes outside src/" if section.get("dirty") else
                 "checkout state unknown")
        where = f"{commit} ({state})"
    return [("versions", versions), ("commit", where)]


def manifest_table(
    manifest: Mapping[str, Any], path: str | os.PathLike | None = None
) -> Table:
    """A two-column rich table of a policy manifest, for ``plaid models show FILE``."""
    sha = str(manifest.get("sha256", ""))[:12]  # artifact.short_hash, without torch
    table = Table(title=f"policy {sha}", show_header=False, box=None)
    table.add_column("field", style="bold")
    table.add_column("value", overflow="fold")
    if path is not None:
        table.add_row("file", str(path))
    for key, value in _manifest_rows(manifest):
        table.add_row(key, _fmt(value))
    evaluation = manifest.get("evaluation") or {}
    if evaluation:
        table.add_section()
        for key, value in _flatten(evaluation):
            table.add_row(f"eval {key}", _fmt(value))
    return table
