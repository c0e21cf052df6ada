"""TensorBoard event files of the training metrics, written only when asked for.

``plaid train`` / ``plaid distill --tensorboard DIR`` and ``plaid run --tensorboard DIR``
(or a curriculum's ``defaults: {tensorboard: DIR}``) write, besides the metrics CSV/JSONL,
one TensorBoard run per training: every numeric column of a metrics row (``charts/...``,
``losses/...``, ``updates``, ``wall_s``) as a scalar of that name, against ``samples``.
A run's folder under DIR is named after what it trains:

- ``plaid train -o OUT.pt`` / ``plaid distill -o OUT.pt``: ``DIR/OUT`` (the file's stem);
- a curriculum step: ``DIR/<curriculum>/<seed>/<step>`` (``tensorboard --logdir DIR``
  lists them side by side).

A fresh training deletes the event files its folder held before (as it starts its CSV
afresh); a resumed one appends and hides what was logged after its checkpoint (those
updates are done again). ``plaid run`` hands DIR to its step processes in the
environment variable :data:`ENV_VAR`, which ``plaid train`` honours too.

``tensorboard`` is an optional dependency (``pip install "plaid-cli[tensorboard]"``);
asking for events without it is an error that says how to install it.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping

from ..errors import PlaidError

ENV_VAR = "PLAID_TENSORBOARD"
INSTALL = 'pip install "plaid-cli[tensorboard]" (or: pip install tensorboard)'
EVENT_GLOB = "events.out.tfevents.*"


def require() -> None:
    """Raise a PlaidError saying how to install tensorboard if it is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        raise PlaidError(
            "TensorBoard events were asked for (--tensorboard, or a curriculum's "
            "defaults.tensorboard), but the tensorboard package is not installed; install "
            f"it with {INSTALL}, or drop the option"
        ) from None


def root_dir(explicit: str | os.PathLike | None) -> Path | None:
    """The TensorBoard folder asked for: ``explicit``, else :data:`ENV_VAR`, else None."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get(ENV_VAR)
    return Path(env) if env else None


@contextmanager
def exported(root: str | os.PathLike | None) -> Iterator[None]:
    """While inside, trainings in this process and in processes it starts write events
    under ``root`` (as an absolute path in :data:`ENV_VAR`); nothing changes for None."""
    if root is None:
        yield
        return
    require()
    old = os.environ.get(ENV_VAR)
    os.environ[ENV_VAR] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV_VAR, None)
        else:
            os.environ[ENV_VAR] = old


def run_name(out: Path, lineage: Mapping[str, Any], seed: int) -> str:
    """``<curriculum>/<seed>/<step>`` for a curriculum step, else the output file's stem."""
    if lineage.get("curriculum") and lineage.get("step"):
        return f"{lineage['curriculum']}/{seed}/{lineage['step']}"
    return out.name[: -len(".pt")] if out.name.endswith(".pt") else out.name


class EventLog:
    """One TensorBoard run: metrics rows as scalars against ``samples``.

    ``resume_at``: the samples of the checkpoint a resumed training starts from (events
    logged after it are hidden: those updates are redone); None for a fresh training,
    whose folder's old event files are deleted.
    """

    def __init__(self, run_dir: Path, resume_at: int | None = None):
        require()
        from torch.utils.tensorboard import SummaryWriter

        self.dir = Path(run_dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            if resume_at is None:
                for f in self.dir.glob(EVENT_GLOB):
                    f.unlink()
            purge = None if resume_at is None else int(resume_at) + 1
            self.writer = SummaryWriter(str(self.dir), purge_step=purge, flush_secs=10)
        except OSError as exc:
            raise PlaidError(
                f"cannot write TensorBoard events to {self.dir}: {exc.strerror or exc}; "
                "choose another --tensorboard folder"
            ) from None

    def write(self, row: Mapping[str, Any]) -> None:
        step = int(row["samples"])
        for k, v in row.items():
            if k != "samples" and isinstance(v, (int, float)) and not isinstance(v, bool):
                self.writer.add_scalar(k, v, step)

    def close(self) -> None:
        self.writer.close()
