"""Issue 23: training and policy files never lose work, and every fault gets a clear
answer. Each test makes one fault happen (a full disk, a read-only folder, a second
writer, a damaged checkpoint, a killed writer's temporary files, a bad output name) and
checks the exit code, a message naming the path, no traceback, and that what was there
before is intact."""

from __future__ import annotations

import errno
import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import time
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch

from plaid_cli import fileio
from plaid_cli.errors import ArtifactError, EnvironmentFault, PlaidError
from plaid_cli.learn.train import Interrupted, TrainConfig, paths, planned_samples, train
from plaid_cli.policy import artifact, storage
from plaid_cli.policy.networks import ActorCritic, NetworkSpec

TINY = ["--set", "num_envs=4", "--set", "horizon=32", "--set", "minibatch=64"]
DTINY = ["--set", "num_envs=4", "--set", "horizon=16", "--set", "minibatch=64",
         "--set", "updates_per_iter=2"]
TINY_SETTINGS = dict(num_envs=4, horizon=32, minibatch=64)


# ----------------------------------------------------------------------------- helpers
def _policy_file(path: Path, tasks=("flat",), seed: int = 0) -> dict:
    """A small valid policy file, made without training."""
    torch.manual_seed(seed)
    pol = ActorCritic(NetworkSpec(features=("character",)))
    return artifact.save_policy(path, pol, tasks=list(tasks), learner="ppo", samples=128,
                                command="test")


def _rows(out: Path) -> list[int]:
    f = paths(out)["jsonl"]
    if not f.exists():
        return []
    return [json.loads(ln)["samples"] for ln in f.read_text().splitlines() if ln.strip()]


def _wait_for(pred, timeout=120):
    t0 = time.time()
    while not pred():
        assert time.time() - t0 < timeout, "timed out"
        time.sleep(0.2)


def _one_line(text: str) -> str:
    return text.replace("\n", "")


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@contextmanager
def _read_only(folder: Path):
    """``folder`` made unwritable: chmod 0o555, or, where that does not bind (root), the
    immutable flag; skipped where neither does."""
    os.chmod(folder, 0o555)
    immutable = False
    try:
        if os.access(folder, os.W_OK):  # root ignores the mode
            os.chmod(folder, 0o755)
            if shutil.which("chattr") is None or subprocess.run(
                    ["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
                pytest.skip("cannot make a folder read-only here (root, no chattr +i)")
            immutable = True
            probe = folder / ".probe"
            try:
                probe.touch()
            except OSError:
                pass
            else:
                probe.unlink()
                pytest.skip("chattr +i does not make the folder read-only here")
        yield
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        os.chmod(folder, 0o755)


def _interrupted_run(out: Path, at: int) -> None:
    """A run of ``out`` interrupted after ``at`` samples, checkpointing after every update
    (so it leaves ``OUT.ckpt.pt`` at ``at`` and ``OUT.ckpt.prev.pt`` one update earlier)."""
    def stop(row):
        if row["samples"] >= at:
            raise KeyboardInterrupt

    cfg = TrainConfig(out=out, tasks=["flat"], samples=10_000_000,
                      settings=dict(TINY_SETTINGS), checkpoint_every_s=0.0, eval_episodes=0)
    with pytest.raises(Interrupted):
        train(cfg, on_update=stop)


def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ----------------------------------------------------------- 1. writes and full disks
@pytest.mark.parametrize("failure", [
    RuntimeError("[enforce fail at inline_container.cc:603] . unexpected pos 64 vs 0: "
                 "PytorchStreamWriter failed writing file data/0: file write failed"),
    OSError(errno.ENOSPC, "No space left on device"),
])
def test_disk_full_during_torch_save_is_an_environment_fault(tmp_path, monkeypatch, failure):
    path = tmp_path / "policy.pt"
    _policy_file(path)
    before = path.read_bytes()

    def full_disk(obj, f, *a, **k):
        f.write(b"half a file")
        raise failure

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(EnvironmentFault) as e:
        _policy_file(path, seed=1)
    assert e.value.exit_code == 4
    assert str(path) in str(e.value) and "disk is full" in str(e.value)
    assert path.read_bytes() == before
    assert _temps(tmp_path) == []


def test_read_only_output_folder_exits_4_before_training(tmp_path, plaid):
    ro = tmp_path / "ro"
    ro.mkdir()
    out = ro / "out.pt"
    _policy_file(out)
    before = out.read_bytes()
    src = tmp_path / "src.pt"
    _policy_file(src)
    with _read_only(ro):
        p = plaid("train", "--task", "flat", "--samples", 256, *TINY, "-o", out,
                  "--eval-episodes", 0, "--force", cwd=tmp_path, check=False)
        assert p.returncode == 4, p.stderr
        assert str(ro) in _one_line(p.stderr) and "Traceback" not in p.stderr
        # plaid inject writes through the same atomic writer
        p = plaid("inject", src, "-o", ro / "new.pt", cwd=tmp_path, check=False)
        assert p.returncode == 4, p.stderr
        assert str(ro / "new.pt") in _one_line(p.stderr)
    assert out.read_bytes() == before
    assert sorted(x.name for x in ro.iterdir()) == ["out.pt"]


def test_metrics_rewrite_goes_through_the_atomic_writer(tmp_path, monkeypatch):
    from plaid_cli.learn.train import _truncate_metrics

    files = paths(tmp_path / "run.pt")
    files["jsonl"].write_text("".join(json.dumps({"samples": s}) + "\n" for s in (128, 256)))
    files["csv"].write_text("samples,x\n128,1\n256,2\n")
    before = files["jsonl"].read_bytes()

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    with pytest.raises(EnvironmentFault) as e:
        _truncate_metrics(files, 128)
    assert str(files["jsonl"]) in str(e.value)
    assert files["jsonl"].read_bytes() == before and _temps(tmp_path) == []
    monkeypatch.undo()
    _truncate_metrics(files, 128)
    assert files["csv"].read_text() == "samples,x\n128,1\n"
    assert [json.loads(x)["samples"] for x in files["jsonl"].read_text().splitlines()] == [128]


def test_animation_write_fault_keeps_the_old_file(tmp_path, monkeypatch):
    from PIL import Image

    from plaid_cli.sim.render import save_animation

    frames = [np.full((8, 8, 3), k * 40, np.uint8) for k in range(3)]
    path = tmp_path / "walk.gif"
    save_animation(frames, path)
    before = path.read_bytes()

    def no_space(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Image.Image, "save", no_space)
    with pytest.raises(EnvironmentFault) as e:
        save_animation(frames[::-1], path)
    assert str(path) in str(e.value)
    assert path.read_bytes() == before and _temps(tmp_path) == []


# -------------------------------------------------------- 2. output checks, up front
def test_output_that_is_a_folder_is_refused_at_once(tmp_path, plaid):
    folder = tmp_path / "policies"
    folder.mkdir()
    p = plaid("train", "--task", "flat", "--samples", 256, *TINY, "-o", folder,
              "--eval-episodes", 0, cwd=tmp_path, check=False)
    assert p.returncode == 2, p.stderr
    assert str(folder) in _one_line(p.stderr) and "folder" in p.stderr
    assert _rows(folder) == []  # refused before any training
    assert list(folder.iterdir()) == []


def test_output_that_is_an_input_is_refused_even_with_force(tmp_path, plaid):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    _policy_file(a)
    _policy_file(b, tasks=("incline",), seed=1)
    before = {p: p.read_bytes() for p in (a, b)}
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.pt").symlink_to(a)
    for out in (a, tmp_path / "sub" / ".." / "a.pt", tmp_path / "link.pt"):
        p = plaid("train", "--task", "flat", "--from", a, "--samples", 128, *TINY, "-o", out,
                  "--eval-episodes", 0, "--force", cwd=tmp_path, check=False)
        assert p.returncode == 2, p.stderr
        assert str(out) in _one_line(p.stderr) and "input" in p.stderr
    p = plaid("distill", "--experts", f"flat={a}", f"incline={b}", "-o", b, "--samples", 64,
              *DTINY, "--eval-episodes", 0, "--force", cwd=tmp_path, check=False)
    assert p.returncode == 2, p.stderr
    assert str(b) in _one_line(p.stderr) and "expert" in p.stderr
    assert {p: p.read_bytes() for p in (a, b)} == before
    assert _rows(a) == [] and _rows(b) == []


def test_existing_output_needs_force(tmp_path, plaid):
    out = tmp_path / "out.pt"
    old = _policy_file(out)
    before = out.read_bytes()
    args = ["train", "--task", "flat", "--samples", 128, *TINY, "-o", out, "--eval-episodes", 0]
    p = plaid(*args, cwd=tmp_path, check=False)
    assert p.returncode == 2, p.stderr
    msg = _one_line(p.stderr)
    assert f"{out} exists" in msg and "--force" in msg and "another -o" in msg
    assert old["created"] in msg
    assert out.read_bytes() == before and _rows(out) == []
    plaid(*args, "--force", cwd=tmp_path)
    assert artifact.read_manifest(out)["sha256"] != old["sha256"]


def test_a_run_step_still_rewrites_its_own_artifact(tmp_path):
    """The runner's learn step (lineage names a step) replaces its artifact without force
    (plaid_cli/runner/steps.py passes force=not job.resume)."""
    out = tmp_path / "flat.pt"
    _policy_file(out)
    cfg = TrainConfig(out=out, tasks=["flat"], samples=128, settings=dict(TINY_SETTINGS),
                      eval_episodes=0, lineage={"step": "flat", "curriculum": "tiny"})
    m = train(cfg, resume=False, force=False)
    assert artifact.read_manifest(out)["sha256"] == m["sha256"]


# ------------------------------------------------------------ 3. one writer per output
def test_second_writer_of_an_output_exits_3_naming_the_first(tmp_path, plaid):
    out = tmp_path / "same.pt"
    ckpt = paths(out)["checkpoint"]
    first = plaid.start("train", "--task", "flat", "--samples", 10_000_000, *TINY, "-o", out,
                        "--checkpoint-every", 1, "--eval-episodes", 0, cwd=tmp_path)
    try:
        _wait_for(lambda: ckpt.exists() and len(_rows(out)) >= 2)
        p = plaid("train", "--task", "flat", "--samples", 256, *TINY, "-o", out, "--force",
                  "--eval-episodes", 0, cwd=tmp_path, check=False)
        assert p.returncode == 3, p.stderr
        msg = _one_line(p.stderr)
        assert f"pid {first.pid}" in msg and str(out) in msg
        assert first.poll() is None  # the first writer goes on
    finally:
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    assert first.returncode == 130, err
    done = artifact.read_manifest(ckpt)["samples"]
    plaid("train", "--task", "flat", "--samples", done + 128, *TINY, "-o", out, "--resume",
          "--eval-episodes", 0, cwd=tmp_path)
    assert _rows(out) == list(range(128, done + 129, 128))  # unique, none lost


def test_output_lock_library(tmp_path):
    out = tmp_path / "x.pt"
    with fileio.output_lock(out, "plaid inject a.pt -o x.pt"):
        lock = fileio.lock_path(out)
        assert json.loads(lock.read_text())["pid"] == os.getpid()
        with pytest.raises(PlaidError) as e:
            with fileio.output_lock(out, "plaid train -o x.pt"):
                pass
        assert e.value.exit_code == 3
        assert f"pid {os.getpid()}" in str(e.value) and str(out) in str(e.value)
        assert "plaid inject a.pt -o x.pt" in str(e.value)
    assert not lock.exists()
    with fileio.output_lock(out, "again"):  # released: free for the next writer
        pass


# --------------------------------------------------------------------- 4. recovery
def test_damaged_checkpoint_on_resume_goes_back_to_the_previous_one(tmp_path, plaid):
    out = tmp_path / "run.pt"
    files = paths(out)
    _interrupted_run(out, at=512)
    assert artifact.read_manifest(files["checkpoint"])["samples"] == 512
    assert artifact.read_manifest(files["previous"])["samples"] == 384
    _cut(files["checkpoint"])
    p = plaid("train", "--task", "flat", "--samples", 640, *TINY, "-o", out, "--resume",
              "--eval-episodes", 0, cwd=tmp_path, check=False)
    assert p.returncode == 0, p.stderr
    msg = _one_line(p.stderr)
    assert "warning" in msg and str(files["checkpoint"]) in msg and "384" in msg
    assert (tmp_path / "run.ckpt.pt.damaged").exists()
    assert _rows(out) == list(range(128, 641, 128))
    assert artifact.read_manifest(out)["samples"] == 640
    assert not files["checkpoint"].exists() and not files["previous"].exists()


def test_damaged_checkpoints_without_a_good_one_restart_from_scratch(tmp_path, plaid):
    out = tmp_path / "run.pt"
    files = paths(out)
    _interrupted_run(out, at=384)
    _cut(files["checkpoint"])
    _cut(files["previous"])
    p = plaid("train", "--task", "flat", "--samples", 256, *TINY, "-o", out, "--resume",
              "--eval-episodes", 0, cwd=tmp_path, check=False)
    assert p.returncode == 0, p.stderr
    msg = _one_line(p.stderr)
    assert str(files["checkpoint"]) in msg and str(files["previous"]) in msg
    assert "from scratch" in msg
    assert _rows(out) == [128, 256]  # the old rows went with the checkpoints
    assert sorted(x.name for x in tmp_path.glob("*.damaged*")) == [
        "run.ckpt.prev.pt.damaged", "run.ckpt.pt.damaged"]


def test_damaged_checkpoint_without_resume_does_not_wedge_the_output(tmp_path, plaid):
    out = tmp_path / "run.pt"
    files = paths(out)
    _interrupted_run(out, at=256)
    files["previous"].unlink()
    _cut(files["checkpoint"])
    args = ["train", "--task", "flat", "--samples", 256, *TINY, "-o", out, "--eval-episodes", 0]
    p = plaid(*args, cwd=tmp_path, check=False)
    assert p.returncode == 0, p.stderr
    assert str(files["checkpoint"]) in _one_line(p.stderr)
    assert (tmp_path / "run.ckpt.pt.damaged").exists() and out.exists()
    assert _rows(out) == [128, 256]


def test_a_good_previous_checkpoint_still_protects_the_interrupted_run(tmp_path):
    out = tmp_path / "run.pt"
    files = paths(out)
    _interrupted_run(out, at=256)
    _cut(files["checkpoint"])
    cfg = TrainConfig(out=out, tasks=["flat"], samples=512, settings=dict(TINY_SETTINGS),
                      eval_episodes=0)
    notes = []
    with pytest.raises(PlaidError, match="--resume") as e:
        train(cfg, on_notice=lambda level, text: notes.append((level, text)))
    assert str(files["previous"]) in str(e.value)
    assert any(level == "warning" and str(files["checkpoint"]) in t for level, t in notes)
    assert files["previous"].exists()


def test_stale_temporary_files_are_removed_by_the_next_writer(tmp_path, plaid):
    out = tmp_path / "out.pt"
    stale = [".out.pt.4242.abc123.tmp", ".out.ckpt.pt.4242.def456.tmp",
             ".out.ckpt.prev.pt.4242.x.tmp", ".out.metrics.jsonl.4242.y.tmp"]
    for name in [*stale, ".other.pt.4242.z.tmp"]:
        (tmp_path / name).write_bytes(b"half")
    plaid("train", "--task", "flat", "--samples", 128, *TINY, "-o", out, "--eval-episodes", 0,
          cwd=tmp_path)
    assert _temps(tmp_path) == [".other.pt.4242.z.tmp"]  # another output's: left alone


# ---------------------------------------------------------------------- 5. messages
def _evil_payload(marker: Path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(marker),))

    return {"plaid_artifact": 1, "state_dict": OrderedDict(w=torch.zeros(3)), "x": Evil()}


@pytest.mark.parametrize("writer", ["torch", "torch-legacy", "pickle2"])
def test_malicious_file_message_lists_only_unsafe_globals(tmp_path, writer):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    payload = _evil_payload(marker)
    if writer == "torch":
        torch.save(payload, path)
    elif writer == "torch-legacy":
        torch.save(payload, path, _use_new_zipfile_serialization=False)
    else:
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=2)
    with pytest.raises(ArtifactError, match="refused to load") as e:
        storage.load_raw(path)
    msg = str(e.value)
    assert str(path) in msg and "system" in msg
    for harmless in ("OrderedDict", "_rebuild_tensor", "Storage"):
        assert harmless not in msg, msg
    assert not marker.exists()


def test_policy_with_nan_weights_is_refused_naming_the_file(tmp_path, plaid):
    path = tmp_path / "diverged.pt"
    pol = ActorCritic(NetworkSpec(features=("character",)))
    with torch.no_grad():
        pol.actor.out.weight.fill_(float("nan"))
    artifact.save_policy(path, pol, tasks=["flat"], learner="ppo")
    with pytest.raises(ArtifactError, match="NaN") as e:
        artifact.load_policy(path)
    assert str(path) in str(e.value) and "actor.out.weight" in str(e.value)
    p = plaid("eval", path, "--episodes", 1, "--seconds", 0.2, cwd=tmp_path, check=False)
    assert p.returncode == 2, p.stderr
    assert str(path) in _one_line(p.stderr) and "NaN" in p.stderr


# -------------------------------------------------------- 6. budgets and the display
def test_budget_rounded_up_to_whole_iterations_is_announced(tmp_path):
    cfg = TrainConfig(out=tmp_path / "r.pt", tasks=["flat"], samples=200,
                      settings=dict(TINY_SETTINGS), eval_episodes=0)
    assert planned_samples(cfg) == 256
    notes: list[tuple[str, str]] = []
    m = train(cfg, on_notice=lambda level, text: notes.append((level, text)))
    assert m["samples"] == 256
    assert ("info", "200 samples asked; trains 256: whole iterations of 128 "
            "(num_envs x horizon)") in notes
    whole = TrainConfig(out=tmp_path / "w.pt", tasks=["flat"], samples=256,
                        settings=dict(TINY_SETTINGS), eval_episodes=0)
    notes.clear()
    train(whole, on_notice=lambda level, text: notes.append((level, text)))
    assert planned_samples(whole) == 256 and not any("asked" in t for _, t in notes)


def test_progress_never_shows_a_negative_eta(capsys):
    from rich.console import Console

    from plaid_cli.ui import TrainProgress

    console = Console(file=io.StringIO(), force_terminal=False)
    with TrainProgress(console, 1024, title="ppo", every_s=0.0) as progress:
        progress.update({"samples": 1024, "wall_s": 2.0})
        progress.update({"samples": 2048, "wall_s": 4.0})
    err = capsys.readouterr().err
    assert "eta -" not in err and "2,048/1,024" not in err
    assert "eta 0 s" in err


# ------------------------------------------------------------- interrupts during a write
def test_ctrl_c_inside_torch_save_finishes_the_file_then_interrupts(tmp_path):
    """A KeyboardInterrupt raised inside torch.save's write callback comes out of torch as
    a RuntimeError, which used to read as a disk fault (exit 4 instead of 130, seen once in
    CI). atomic_write holds the signal until the file is whole, then delivers it."""
    target = tmp_path / "ckpt.pt"
    state = {"w": torch.arange(200_000, dtype=torch.float32)}
    calls = []

    def write(f):
        real = f.write

        def write_and_interrupt(b):
            calls.append(len(b))
            if len(calls) == 2:
                os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C half-way through the file
            return real(b)
        f.write = write_and_interrupt
        torch.save(state, f)

    # Ctrl-C as an interactive Python has it (a shell that started pytest in the
    # background may have set SIGINT to "ignore")
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            fileio.atomic_write(target, write)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, before)
    assert len(calls) > 2  # the writer went on after the signal
    back = torch.load(target, weights_only=True)
    assert torch.equal(back["w"], state["w"])
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(fileio.TEMP_SUFFIX)]


def test_signals_deferred_delivers_sigterm_to_the_handler_in_place(tmp_path):
    got = []
    old = signal.signal(signal.SIGTERM, lambda s, f: got.append(s))
    try:
        with fileio.signals_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0)  # a bytecode boundary: the deferred handler runs here
            assert got == []
        assert got == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old)
