"""Distillation: the annealing schedule, expert routing per task, feature subsets, both
losses on hand-made data, prioritised allocation, refusals, and a tiny CLI run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from plaid_cli.errors import ConfigError
from plaid_cli.learn.distill import (
    DistillSettings, Distiller, Expert, allocation, anneal_updates_for, beta_schedule,
    budget_updates, check_experts, distill_loss,
)
from plaid_cli.policy.inject import inject
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim.vec import VecBiped

SMALL = dict(hidden=(32, 16))


def policy(features=("character",), bias=0.0, seed=0):
    torch.manual_seed(seed)
    p = ActorCritic(NetworkSpec(features=features, **SMALL))
    with torch.no_grad():
        p.actor.out.bias.fill_(bias)
    return p


def test_beta_anneals_linearly_from_one_to_zero():
    assert beta_schedule(0, 100) == 1.0
    assert beta_schedule(25, 100) == pytest.approx(0.75)
    assert beta_schedule(100, 100) == 0.0 and beta_schedule(500, 100) == 0.0


@pytest.mark.parametrize("samples", [2048, 150_000, 300_000, 2_000_000])
def test_beta_reaches_zero_at_sixty_percent_of_any_budget(samples):
    st = DistillSettings()
    total = budget_updates(st, samples)
    # 32 envs x 32 steps per iteration, 16 updates each
    assert total == -(-samples // (32 * 32)) * 16
    n = anneal_updates_for(st, samples)
    assert n == max(1, round(0.6 * total))
    assert beta_schedule(n, n) == 0.0 and beta_schedule(int(0.3 * total), n) > 0.4
    # explicit settings win; with no budget known it is the paper's 10,000
    assert anneal_updates_for(DistillSettings(anneal_updates=3000), samples) == 3000
    assert anneal_updates_for(st, None) == 10_000
    assert anneal_updates_for(DistillSettings(anneal_fraction=0.5), samples) == max(
        1, round(0.5 * total))


def test_prioritised_reallocation_labels_samples_by_the_terrain_they_were_taken_on():
    # short episodes so that envs reset (and switch task) inside one iteration
    env = VecBiped(4, ["flat"] * 4, seed=0, max_steps=5)
    flat_e, gaps_e = inject(policy(seed=1), ["terrain"]), inject(policy(seed=2), ["terrain"])
    student = inject(policy(seed=3), ["terrain"])
    d = Distiller(student, [Expert("flat", flat_e, "a"), Expert("gaps", gaps_e, "b")], env,
                  DistillSettings(num_envs=4, horizon=12, minibatch=8, weighting="prioritised",
                                  buffer_size=1000), seed=0)
    d.task_loss = np.array([0.0, 1.0])  # gaps is far worse: it gets most envs
    d._reallocate()
    assert [t.name for t in env.tasks] == ["flat"] * 4  # nothing changes before a reset
    assert set(env.pending_tasks) and all(t.name == "gaps" for t in env.pending_tasks.values())
    ground = []
    step = env.step

    def spy(actions):
        ground.append([t.kind for t in env.terrains])
        return step(actions)

    env.step = spy
    d.iterate()
    labels = d.buffer.ordered("task").reshape(len(ground), 4).numpy()
    names = np.array([[d.experts[k].task for k in row] for row in labels])
    assert (names == np.array(ground)).all()
    assert (names == "gaps").any() and (names == "flat").any()  # the switch happened


def test_cli_distill_anneals_within_its_sample_budget(tmp_path, plaid):
    tiny = ["--set", "num_envs=4", "--set", "horizon=8", "--set", "minibatch=16"]
    flat = tmp_path / "flat.pt"
    plaid("train", "--task", "flat", "--samples", 32, *tiny, "-o", flat, "--eval-episodes", 0)
    out = tmp_path / "d.pt"
    plaid("distill", "--experts", f"flat={flat}", f"incline={flat}", "--samples", 640, *tiny,
          "--set", "updates_per_iter=2", "-o", out, "--eval-episodes", 0)
    m = json.loads(plaid("models", "show", out, "--json").stdout)
    # 640 samples = 20 iterations x 2 updates = 40 updates; 60 % of them is 24
    assert m["settings"]["anneal_updates"] == 24
    rows = [json.loads(ln) for ln in (tmp_path / "d.metrics.jsonl").read_text().splitlines()]
    betas = [r["charts/beta"] for r in rows]
    assert betas[0] == 1.0 and betas[-1] == 0.0 and rows[-1]["charts/expert_acted"] == 0.0


def test_mse_and_kl_on_hand_made_data():
    sm, em = torch.tensor([[0.0, 1.0]]), torch.tensor([[1.0, 1.0]])
    ss, es = torch.tensor([0.5, 0.5]), torch.tensor([0.5, 0.25])
    assert distill_loss(sm, em, ss, es, "mse").item() == pytest.approx(0.5)
    # KL(N(1, .5) || N(0, .5)) + KL(N(1, .25) || N(1, .5)) per dimension, summed
    kl1 = np.log(0.5 / 0.5) + (0.25 + 1.0) / (2 * 0.25) - 0.5
    kl2 = np.log(0.5 / 0.25) + (0.0625 + 0.0) / (2 * 0.25) - 0.5
    assert distill_loss(sm, em, ss, es, "kl").item() == pytest.approx(kl1 + kl2, rel=1e-6)
    assert distill_loss(em, em, es, es, "kl").item() == pytest.approx(0.0, abs=1e-7)


def test_targets_come_from_each_task_expert_and_blind_experts_read_a_subset():
    env = VecBiped(4, ["flat", "incline", "flat", "incline"], seed=0)
    blind_flat = policy(bias=0.5)
    sighted_incline = inject(policy(bias=-0.5, seed=1), ["terrain"])
    student = inject(policy(seed=2), ["terrain"])
    experts = [Expert("flat", blind_flat, "a"), Expert("incline", sighted_incline, "b")]
    d = Distiller(student, experts, env, DistillSettings(num_envs=4, horizon=2, minibatch=8))
    which = d.env_expert()
    assert which.tolist() == [0, 1, 0, 1]
    obs = torch.as_tensor(env.observe())
    mean, std, value = d._targets(obs, which)
    assert torch.allclose(mean[[0, 2]], blind_flat.mean(obs[[0, 2]]))
    assert torch.allclose(mean[[1, 3]], sighted_incline.mean(obs[[1, 3]]))
    assert torch.allclose(value[[1, 3]], sighted_incline.value(obs[[1, 3]]))


def test_distillation_pulls_the_student_toward_its_experts():
    env = VecBiped(4, ["flat", "incline"] * 2, seed=0)
    e1, e2 = policy(bias=0.3, seed=1), policy(bias=-0.3, seed=2)
    student = policy(seed=3)
    d = Distiller(student, [Expert("flat", e1, "a"), Expert("incline", e2, "b")], env,
                  DistillSettings(num_envs=4, horizon=16, updates_per_iter=40, minibatch=32,
                                  lr=3e-3, buffer_size=1000), seed=0)
    first = d.iterate()
    for _ in range(4):
        last = d.iterate()
    assert last["losses/distill"] < 0.5 * first["losses/distill"]
    assert d.samples == 5 * 16 * 4 and d.updates == 5 * 40
    assert first["charts/beta"] == 1.0 and last["charts/beta"] < 1.0


def test_prioritised_allocation_favours_the_worst_task_with_a_floor():
    counts = allocation(np.array([0.9, 0.1]), 16, 0.25)
    assert counts.sum() == 16 and counts[0] > counts[1] >= 2
    assert allocation(np.array([1.0, 1.0, 1.0]), 9, 0.25).tolist() == [3, 3, 3]


def test_student_must_read_what_its_experts_read():
    blind = policy()
    sighted = inject(policy(seed=1), ["terrain"])
    with pytest.raises(ConfigError, match="inject"):
        check_experts(blind, [Expert("incline", sighted, "x")], "blind.pt")
    with pytest.raises(ConfigError, match="one expert per task"):
        check_experts(sighted, [Expert("flat", blind, "x"), Expert("flat", blind, "y")], "s")
    check_experts(sighted, [Expert("flat", blind, "x"), Expert("incline", sighted, "y")], "s")
    other = policy(seed=2)
    with torch.no_grad():
        other.action_half.mul_(2.0)  # an expert for another action space
    with pytest.raises(ConfigError, match="action space"):
        check_experts(sighted, [Expert("flat", other, "z")], "s")


def test_cli_inject_then_distill(tmp_path, plaid):
    tiny = ["--set", "num_envs=4", "--set", "horizon=16"]
    flat, sighted, incline, student = (tmp_path / n for n in
                                       ("flat.pt", "flat_s.pt", "incline.pt", "fi.pt"))
    plaid("train", "--task", "flat", "--samples", 64, *tiny, "--set", "minibatch=32", "-o", flat,
          "--eval-episodes", 0)
    plaid("inject", flat, "--features", "terrain", "-o", sighted)
    p = plaid("inject", sighted, "--features", "terrain", "-o", tmp_path / "x.pt", check=False)
    assert p.returncode == 2 and "already reads" in p.stderr
    plaid("train", "--task", "incline", "--from", sighted, "--samples", 64, *tiny,
          "--set", "minibatch=32", "-o", incline, "--eval-episodes", 0)
    plaid("distill", "--experts", flat, incline, "--samples", 128, *tiny,
          "--set", "minibatch=32", "-o", student, "--eval-episodes", 1)
    m = json.loads(plaid("models", "show", student, "--json").stdout)
    hashes = {t: json.loads(plaid("models", "show", f, "--json").stdout)["sha256"]
              for t, f in (("flat", flat), ("incline", incline))}
    assert m["lineage"]["experts"] == hashes and m["tasks"] == ["flat", "incline"]
    assert m["learner"] == "distill" and set(m["evaluation"]) == {"flat", "incline"}
    assert m["network"]["features"] == ["character", "terrain"]
    p = plaid("distill", "--experts", f"flat={flat}", f"incline={incline}", "--init", flat,
              "-o", tmp_path / "y.pt", check=False)
    assert p.returncode == 2 and "inject" in p.stderr
