"""`plaid run`'s progress display: live bars on a terminal (also for several steps at
once), plain periodic lines elsewhere, nothing with --quiet."""

from __future__ import annotations

import io

from rich.console import Console

from plaid_cli.ui import RunProgress

from test_runner import explicit


def feed(progress: RunProgress) -> None:
    plan = [("a", "learn", 1000), ("b", "learn", 3000), ("c", "inject", 0)]
    for sid, kind, n in plan:
        progress.handle("plan", {"seed": 0, "step": sid, "kind": kind, "status": "run",
                                 "reason": "missing", "detail": "", "samples": n})
    for sid in ("a", "b"):  # two at once (--jobs 2)
        progress.handle("start", {"seed": 0, "step": sid, "kind": "learn",
                                  "reason": "missing", "resume": False,
                                  "samples": 1000 if sid == "a" else 3000, "reused": None})
    for i in (1, 2):
        for sid in ("a", "b"):
            progress.handle("progress", {"seed": 0, "step": sid, "row": {
                "samples": 250 * i, "updates": i, "wall_s": 0.5 * i,
                "charts/reward_per_step": 0.625, "charts/episode_length": 42.0}})


def test_live_display_shows_the_run_and_each_running_step():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=True, width=200)
    p = RunProgress(con, log=con)
    with p:
        feed(p)
        assert p.overall().startswith("step 2 of 3; 1,000/4,000 samples")
        p._progress.refresh()
    text = buf.getvalue()
    for words in ("step 2 of 3", "500/1,000 samples", "500/3,000 samples", "500/s",
                  "reward/step 0.625", "ep len 42", "a (seed 0)", "b (seed 0)"):
        assert words in text, words


def test_off_a_terminal_one_line_per_step_and_quiet_silences():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=False, width=200)
    p = RunProgress(con, log=con, every_s=3600)
    with p:
        feed(p)
    lines = [ln for ln in buf.getvalue().splitlines() if "samples" in ln and "/s" in ln]
    assert len(lines) == 2  # the first row of each step; the next only after every_s
    assert "a (seed 0): 250/1,000 samples  500/s  reward/step 0.625  ep len 42" in lines[0]
    assert "run: step 2 of 3" in lines[0]
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=False, width=200)
    with RunProgress(con, log=con, quiet=True) as p:
        feed(p)
    out = buf.getvalue()
    assert "plan" not in out and "/s" not in out and out.count("▶") == 2


def test_plaid_run_prints_progress_off_a_terminal_and_not_with_quiet(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    p = plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    assert "flat (seed 0): 128/256 samples" in p.stdout and "reward/step" in p.stdout
    assert "step 1 of 5" in p.stdout
    cur.write_text(explicit(budget=384))
    p = plaid("run", cur, "--runs", "runs", "--quiet", cwd=tmp_path)
    assert "samples  " not in p.stdout and "plan  seed" not in p.stdout
    assert "▶ flat" in p.stdout and "✓ flat" in p.stdout
