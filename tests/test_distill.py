"""Distillation: the annealing schedule, expert routing per task, feature subsets, both
losses on hand-made data, prioritised allocation, refusals, and a tiny CLI run."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from plaid_cli.errors import ConfigError
from plaid_cli.learn.distill import (
    DistillSettings, Distiller, Expert, allocation, beta_schedule, check_experts, distill_loss,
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


def plaid(*args, check=True):
    p = subprocess.run([sys.executable, "-m", "plaid_cli.cli", *map(str, args)],
                       capture_output=True, text=True, timeout=300)
    if check:
        assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    return p


def test_cli_inject_then_distill(tmp_path):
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
