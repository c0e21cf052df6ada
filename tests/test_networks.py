"""Networks: shapes, feature selection, the sighted design, normalisation, the prior."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from plaid_cli.errors import ConfigError
from plaid_cli.policy.networks import ActorCritic, NetworkSpec, RunningNorm
from plaid_cli.sim import observations as obs_mod
from plaid_cli.sim.reference import reference_character, walk_clip

SMALL = dict(hidden=(32, 16))
SIN, COS = obs_mod.INDEX["phase.sin"], obs_mod.INDEX["phase.cos"]


def full_obs(n=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, obs_mod.OBS_DIM, generator=g)
    ph = torch.rand(n, generator=g) * 2 * math.pi
    o[:, SIN], o[:, COS] = torch.sin(ph), torch.cos(ph)
    return o


@pytest.mark.parametrize("features", [("character",), ("character", "terrain")])
def test_shapes_and_paper_sizes(features):
    ac = ActorCritic(NetworkSpec(features=features))
    o = full_obs()
    assert ac.mean(o).shape == (7, 11) and ac.value(o).shape == (7,)
    assert ac.actor.l1.out_features == 512 and ac.actor.l2.out_features == 256
    if "terrain" in features:
        assert ac.actor.conv.out_channels == 8 and ac.actor.conv.kernel_size == (3,)
        assert ac.actor.dense.out_features == 32
        # the terrain branch feeds both hidden layers
        assert ac.actor.l1.in_features == obs_mod.N_CHARACTER + 32
        assert ac.actor.l2.in_features == 512 + 32


def test_blind_network_ignores_terrain_and_sighted_reads_it():
    blind = ActorCritic(NetworkSpec(**SMALL))
    sighted = ActorCritic(NetworkSpec(features=("character", "terrain"), **SMALL))
    o = full_obs()
    o2 = o.clone()
    o2[:, obs_mod.N_CHARACTER:] += 3.0
    assert torch.equal(blind.mean(o), blind.mean(o2))
    with torch.no_grad():
        sighted.actor.out.weight.normal_()
    assert not torch.allclose(sighted.mean(o), sighted.mean(o2))


def test_sighted_with_zero_terrain_columns_computes_the_blind_function():
    blind = ActorCritic(NetworkSpec(**SMALL))
    sighted = ActorCritic(NetworkSpec(features=("character", "terrain"), **SMALL))
    with torch.no_grad():
        for name in ("actor", "critic"):
            b, s = getattr(blind, name), getattr(sighted, name)
            s.l1.weight.zero_()
            s.l1.weight[:, : obs_mod.N_CHARACTER] = b.l1.weight
            s.l1.bias.copy_(b.l1.bias)
            s.l2.weight.zero_()
            s.l2.weight[:, :32] = b.l2.weight
            s.l2.bias.copy_(b.l2.bias)
            s.out.load_state_dict(b.out.state_dict())
    o = full_obs()
    assert torch.allclose(blind.mean(o), sighted.mean(o), atol=1e-6)
    assert torch.allclose(blind.value(o), sighted.value(o), atol=1e-6)


def test_running_norm_matches_numpy():
    rng = np.random.default_rng(0)
    data = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (5, 17, 100)]
    norm = RunningNorm(4)
    for d in data:
        norm.update(torch.as_tensor(d))
    allx = np.concatenate(data)
    assert np.allclose(norm.mean.numpy(), allx.mean(0), atol=1e-3)
    assert np.allclose(norm.var.numpy(), allx.var(0), rtol=1e-3)
    z = norm(torch.as_tensor(allx, dtype=torch.float32)).numpy()
    assert abs(z.mean()) < 1e-2 and abs(z.std() - 1) < 1e-2


def test_reference_prior_is_the_clip_pose_at_the_observed_phase():
    ac = ActorCritic(NetworkSpec(**SMALL))
    with torch.no_grad():
        ac.actor.out.weight.zero_()
    o = full_obs(5)
    phase = (torch.atan2(o[:, SIN], o[:, COS]) / (2 * math.pi)) % 1.0
    pose = reference_character(walk_clip()).at(phase.numpy(), ("joints",))["joints"]
    assert np.allclose(ac.to_env(ac.mean(o)).detach().numpy(), pose, atol=2e-3)
    none = ActorCritic(NetworkSpec(action_prior="none", **SMALL))
    with torch.no_grad():
        none.actor.out.weight.zero_()
    assert torch.allclose(none.mean(o), torch.zeros(5, 11))


def test_act_returns_radians_within_a_sane_range_and_std_is_state_independent():
    from plaid_cli.sim import biped

    ac = ActorCritic(NetworkSpec(**SMALL))
    o = full_obs(64)
    a = ac.act(o.numpy())
    assert a.shape == (64, 11) and a.dtype == np.float64
    # a fresh policy's PD targets are the clip's pose at the observed phase plus offsets of
    # a few hundredths of a half range: radians inside the joint limits, not normalised
    # units, not the joints' mid range
    assert (a >= biped.JOINT_LOW - 0.05).all() and (a <= biped.JOINT_HIGH + 0.05).all()
    phase = (torch.atan2(o[:, SIN], o[:, COS]) / (2 * math.pi)) % 1.0
    pose = reference_character(walk_clip()).at(phase.numpy(), ("joints",))["joints"]
    assert np.abs(a - pose).max() < 0.1
    assert np.ptp(a, axis=0).max() > 0.5  # it follows the phase
    # exploration: the same std for every observation, 0.2 normalised units
    assert torch.allclose(ac.std(), torch.full((11,), 0.2))
    torch.manual_seed(0)
    noisy = np.stack([ac.act(o[:1].numpy(), deterministic=False)[0] for _ in range(2000)])
    half = (biped.JOINT_HIGH - biped.JOINT_LOW) / 2
    assert np.allclose(noisy.std(0) / half, 0.2, rtol=0.1)
    assert np.allclose(noisy.mean(0), a[0], atol=0.05 * half.max())


def test_unknown_features_are_refused():
    with pytest.raises(ConfigError, match="lidar"):
        ActorCritic(NetworkSpec(features=("character", "lidar")))


@pytest.mark.parametrize("features", [("character",), ("character", "terrain")])
def test_mean_and_value_in_one_pass_are_mean_and_value(features):
    torch.manual_seed(1)
    net = ActorCritic(NetworkSpec(features=features))
    obs = torch.randn(6, obs_mod.OBS_DIM)
    net.update_norm(obs * 3 + 1)  # a non-trivial normaliser, shared by both heads
    mean, value = net.mean_and_value(obs)
    assert torch.equal(mean, net.mean(obs)) and torch.equal(value, net.value(obs))
    assert mean.shape == (6, 11) and value.shape == (6,)
