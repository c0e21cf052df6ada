"""PPO: GAE against hand-computed values, the clipped loss on hand-made data, and a tiny
update that moves the policy the right way."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from plaid_cli.learn.ppo import PPO, PPOSettings, clipped_loss, gae
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim.vec import VecBiped


def test_gae_matches_hand_computation():
    g, lam = 0.9, 0.8
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    d = torch.tensor([[0.0], [1.0], [0.0]])  # the episode ends after step 1
    last = torch.tensor([2.0])
    adv, ret = gae(r, v, d, last, g, lam)
    d2 = 3.0 + g * 2.0 - 1.5
    d1 = 2.0 - 1.0  # terminal: no bootstrap
    d0 = 1.0 + g * 1.0 - 0.5
    a2, a1 = d2, d1
    a0 = d0 + g * lam * a1
    assert torch.allclose(adv[:, 0], torch.tensor([a0, a1, a2]))
    assert torch.allclose(ret, adv + v)


def test_clipped_loss_on_hand_made_data():
    old = torch.zeros(4)
    new = torch.log(torch.tensor([1.5, 0.5, 1.1, 0.9]))
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0])
    # ratios 1.5 (clipped to 1.2), 0.5 (min -> 0.5), 1.1, 0.9 (clip 0.8 -> min gives -0.9)
    expected = -np.mean([1.2, 0.5, -1.1, -0.9])
    assert clipped_loss(new, old, adv, 0.2).item() == pytest.approx(expected, abs=1e-6)


def test_ppo_update_raises_the_probability_of_positive_advantage_actions():
    env = VecBiped(2, "flat", seed=0)
    pol = ActorCritic(NetworkSpec(hidden=(32, 16)))
    ppo = PPO(pol, env, PPOSettings(num_envs=2, epochs=4, minibatch=64, lr=1e-3,
                                     target_kl=None), seed=0)
    obs = torch.as_tensor(env.observe()).repeat(32, 1)
    with torch.no_grad():
        mean = pol.mean(obs)
        good = mean + 0.3  # actions above the mean are good, below bad
        bad = mean - 0.3
        act = torch.cat([good, bad])
        o2 = torch.cat([obs, obs])
        old_logp = pol.dist(o2).log_prob(act).sum(-1)
    adv = torch.cat([torch.ones(64), -torch.ones(64)])
    ret = torch.zeros(128)
    ppo._update(o2, act, old_logp, adv, ret)
    with torch.no_grad():
        new_logp = pol.dist(o2).log_prob(act).sum(-1)
    assert (new_logp[:64] > old_logp[:64]).float().mean() > 0.9
    assert (new_logp[64:] < old_logp[64:]).float().mean() > 0.9


def test_ppo_iterate_is_reproducible_and_changes_the_policy():
    def run():
        torch.manual_seed(0)
        env = VecBiped(2, "flat", seed=3)
        pol = ActorCritic(NetworkSpec(hidden=(32, 16)))
        before = [p.detach().clone() for p in pol.parameters()]
        ppo = PPO(pol, env, PPOSettings(num_envs=2, horizon=16, minibatch=16), seed=1)
        m = ppo.iterate()
        assert ppo.samples == 32 and all(np.isfinite(v) for v in m.values())
        after = list(pol.parameters())
        assert any(not torch.equal(a, b) for a, b in zip(before, after))
        return torch.cat([p.detach().flatten() for p in after])

    assert torch.equal(run(), run())


@pytest.mark.parametrize("num_envs", [16, 3])
def test_bulk_exploration_noise_is_the_per_step_stream(num_envs, monkeypatch):
    """PPO draws a collection's noise at once where (N x 11 a multiple of 16) that gives
    the per-step draws' numbers and generator state: the same policy after an update
    either way, and the same generator state (the minibatches' permutations come next).
    At other N it draws per step, as before."""
    def run(bulk: bool):
        torch.manual_seed(0)
        env = VecBiped(num_envs, "flat", seed=3)
        pol = ActorCritic(NetworkSpec(hidden=(32, 16)))
        ppo = PPO(pol, env, PPOSettings(num_envs=num_envs, horizon=8, minibatch=32,
                                        epochs=2), seed=1)
        if not bulk:  # what _draw_noise does at sizes it cannot draw in bulk
            def per_step(self, steps):
                self._std, self._noise = self.policy.std().detach(), None
            monkeypatch.setattr(PPO, "_draw_noise", per_step)
        seen = []
        act = ppo._act
        ppo._act = lambda obs: seen.append(ppo._noise is not None) or act(obs)
        ppo.iterate()
        monkeypatch.undo()
        return torch.cat([p.detach().flatten() for p in pol.parameters()]), \
            ppo.generator.get_state(), seen

    p_bulk, g_bulk, used = run(True)
    p_step, g_step, _ = run(False)
    assert all(used) == (num_envs * 11 % 16 == 0) and len(used) == 8
    assert torch.equal(p_bulk, p_step) and torch.equal(g_bulk, g_step)
