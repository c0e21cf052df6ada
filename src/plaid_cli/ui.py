"""Terminal display of long runs: a rich progress bar on a terminal, plain lines elsewhere."""

from __future__ import annotations

import sys
import time

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn


class TrainProgress:
    """Samples, samples/s, mean reward per step, episode length and ETA of a training run.

    ``update(row)`` takes the trainer's per-update metrics row. Off a terminal (CI, a pipe,
    a log file) it prints one line every ``every_s`` seconds instead of redrawing.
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

    def update(self, row: dict) -> None:
        self._reward = row.get("charts/reward_per_step", self._reward)
        self._length = row.get("charts/episode_length", self._length)
        samples = row["samples"]
        sps = samples / max(row.get("wall_s", 0.0), 1e-9)
        if self._progress is not None:
            self._progress.update(
                self._task, completed=min(samples, self.total), sps=sps,
                reward=self._reward, length=self._length,
            )
            return
        now = time.monotonic()
        if now - self._last_print >= self.every_s or samples >= self.total:
            self._last_print = now
            eta = (self.total - samples) / max(sps, 1e-9)
            print(
                f"{self.title}: {samples:,}/{self.total:,} samples  {sps:,.0f}/s  "
                f"reward/step {self._reward:.3f}  ep len {self._length:.0f}  eta {eta:.0f} s",
                file=sys.stderr, flush=True,
            )
