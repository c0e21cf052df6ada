"""Tests of the PTD (CACLA) learner: the positive-δ actor step, the TD target, the ε
schedule and exploration, the replay ring buffer, the update cadence, determinism,
checkpoints and a tiny real run on flat ground."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from plaid_cli.learn.ptd import PTD, PTDSettings, replay_buffer
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim.vec import StepResult, VecBiped

SPEC = NetworkSpec(hidden=(32, 16))
LINEAR = NetworkSpec(hidden=(32, 16), action_prior="none")  # mean = the actor's output


def make(num_envs: int = 2, seed: int = 0, max_steps: int = 256, spec: NetworkSpec = SPEC,
         **settings) -> PTD:
    torch.manual_seed(seed)
    env = VecBiped(num_envs, "flat", max_steps=max_steps, seed=seed)
    return PTD(ActorCritic(spec), env, PTDSettings(num_envs=num_envs, **settings), seed=seed)


def params(learner: PTD) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.policy.parameters()]


def fill(learner: PTD, n: int, seed: int = 1) -> None:
    """Put n made-up transitions (real observations plus noise) into the buffer."""
    g = torch.Generator().manual_seed(seed)
    base = torch.as_tensor(learner.env.observe())[:1]
    obs = base + 0.1 * torch.randn((n, base.shape[1]), generator=g)
    learner.buffer.add(
        obs=obs, act=torch.rand((n, learner.env.act_dim), generator=g) * 2 - 1,
        rew=torch.rand(n, generator=g), next_obs=obs + 0.01, done=torch.zeros(n),
        explored=torch.rand(n, generator=g) < 0.5,
    )


def zero_critic(learner: PTD, value: float = 0.0, target: float | None = None) -> None:
    """Make the critic output the constant ``value`` everywhere, its target ``target``
    (default: the same)."""
    with torch.no_grad():
        for net, c in ((learner.policy.critic, value),
                       (learner.target_critic, value if target is None else target)):
            net.out.weight.zero_()
            net.out.bias.fill_(c)


def zero_actor(learner: PTD) -> None:
    """Make the actor output 0 everywhere (with ``LINEAR``, the mean is then 0): the first
    step then moves only the output layer, and the output bias by a hand-computable amount."""
    with torch.no_grad():
        learner.policy.actor.out.weight.zero_()
        learner.policy.actor.out.bias.zero_()


# ---------------------------------------------------------------- defaults
def test_defaults_are_the_papers_rule_with_the_codes_numbers_batched_for_two_cores():
    s = PTDSettings()
    assert s.optimizer == "adam"
    assert (s.critic_lr, s.weight_decay) == (1e-3, 1e-5)  # the code's
    assert s.actor_rows == "explored_positive"  # the paper's: toward the explored action
    assert s.noise_std == pytest.approx(0.3)  # 0.15 x range in normalised units (x 2)
    assert s.noise_truncation == 3.0
    assert (s.buffer_size, s.gamma) == (20_000, 0.95)
    assert s.scale == pytest.approx(0.05)  # rewards x (1 - γ)
    assert (s.epsilon_start, s.epsilon_end, s.epsilon_anneal_samples) == (0.2, 0.1, 100_000)
    # batched: 256 per 16 new samples (each replayed ~16 times; the code 32 per 8), the
    # target every 50 updates (code 500), actor lr 3e-4 (code 1e-4)
    assert (s.batch_size, s.samples_per_update, s.target_update, s.actor_lr) == (
        256, 16, 50, 3e-4)
    # and the code's own numbers are settings, not a fork (validation would raise)
    PTDSettings(batch_size=32, samples_per_update=8, target_update=500, actor_lr=1e-4,
                actor_rows="positive")


# ---------------------------------------------------------------- one update, by hand
# Four rows, one per (explored, δ sign) pair, γ = 0.9 (reward scale 0.1), V = 1, V' = 2:
#   δ = 0.1 r + 0.9 * 2 (1 - done) - 1   -> rows 0, 2 (r = 1): 0.1 + 1.8 - 1 = 0.9 > 0
#                                        -> rows 1, 3 (r = 3, terminal): 0.3 - 1 = -0.7
# The stored actions are v_i = 0.1, 0.2, 0.4, 0.8 on every joint, so the sum of the
# trained rows' targets names the rows. With a zero actor (mean 0) the MSE's gradient on
# the output bias is -(2 / (n d)) sum_i v_i over the n trained rows, d joints.
HAND_REW = [1.0, 3.0, 1.0, 3.0]
HAND_DONE = [0.0, 1.0, 0.0, 1.0]
HAND_EXPL = [True, True, False, False]
HAND_V = [0.1, 0.2, 0.4, 0.8]


def hand_case(**settings) -> tuple[PTD, torch.Tensor]:
    ptd = make(spec=LINEAR, gamma=0.9, **settings)
    zero_critic(ptd, value=1.0, target=2.0)
    zero_actor(ptd)
    n, d = 4, ptd.env.act_dim
    base = torch.as_tensor(ptd.env.observe())[:1]
    obs = base + 0.05 * torch.arange(n, dtype=torch.float32)[:, None]
    act = torch.tensor(HAND_V)[:, None].repeat(1, d)
    ptd.buffer.add(obs=obs, act=act, rew=torch.tensor(HAND_REW), next_obs=obs + 0.01,
                   done=torch.tensor(HAND_DONE), explored=torch.tensor(HAND_EXPL))
    return ptd, obs


@pytest.mark.parametrize("rows, trained", [("positive", [0, 2]), ("explored_positive", [0])])
def test_one_sgd_update_by_hand(rows, trained):
    lr_a, lr_c = 0.1, 0.05
    ptd, obs = hand_case(optimizer="sgd", momentum=0.0, weight_decay=0.0, actor_lr=lr_a,
                         critic_lr=lr_c, actor_rows=rows)
    d = ptd.env.act_dim
    out = ptd.update(torch.arange(4))
    delta = torch.tensor([0.9, -0.7, 0.9, -0.7])
    # critic: loss ½ mean δ² = ½ (0.81 + 0.49) / 2; the output bias moves by lr mean(δ)
    assert out["critic"] == pytest.approx(0.5 * 0.65, rel=1e-5)
    assert out["value"] == pytest.approx(1.0)
    bias = float(ptd.policy.critic.out.bias.detach())
    assert bias == pytest.approx(1.0 + lr_c * float(delta.mean()), abs=1e-6)
    # counters: explored rows 0, 1; explored with δ > 0: row 0; trained: `trained`
    assert (out["explored"], out["positive"]) == (2.0, 1.0)
    assert out["actor_samples"] == len(trained) and out["batch"] == 4
    # actor: the output bias after one step is lr * 2 / (n d) * sum of the trained targets
    n, vsum = len(trained), sum(HAND_V[i] for i in trained)
    expected = lr_a * 2.0 / (n * d) * vsum
    assert torch.allclose(ptd.policy.actor.out.bias, torch.full((d,), expected), atol=1e-7)
    assert out["actor"] == pytest.approx(sum(HAND_V[i] ** 2 for i in trained) / n, rel=1e-5)
    # the target critic is untouched by an update (copied every target_update only)
    assert float(ptd.target_critic.out.bias.detach()) == 2.0


def test_td_target_uses_the_target_critic_and_the_reward_scale_by_hand():
    ptd, obs = hand_case()
    y = ptd.td_target(torch.tensor([1.0, 1.0, 20.0, 0.0]), obs, torch.tensor(HAND_DONE))
    # 0.1 r + 0.9 V'(s') (1 - done), V' = 2 (the online critic's 1 plays no part)
    assert torch.allclose(y, torch.tensor([1.9, 0.1, 2.0 + 1.8, 0.0]), atol=1e-6)
    ptd2, obs2 = hand_case(reward_scale=1.0)
    y2 = ptd2.td_target(torch.tensor([1.0, 1.0, 20.0, 0.0]), obs2, torch.tensor(HAND_DONE))
    assert torch.allclose(y2, torch.tensor([2.8, 1.0, 21.8, 0.0]), atol=1e-5)


def test_first_adam_update_moves_each_trained_output_by_the_learning_rate():
    """Adam (the default): its first step is lr x sign(gradient) on every parameter, so the
    actor's output bias rises by actor_lr (all targets > 0: the mean moves up toward
    them) and the critic's by critic_lr (mean δ = 0.1 > 0: V moves up toward y)."""
    ptd, _ = hand_case(weight_decay=0.0)
    s = ptd.settings
    ptd.update(torch.arange(4))
    b = ptd.policy.actor.out.bias
    assert torch.allclose(b, torch.full_like(b, s.actor_lr), rtol=1e-4)
    bias = float(ptd.policy.critic.out.bias.detach())
    assert bias == pytest.approx(1.0 + s.critic_lr, rel=1e-6)


# ---------------------------------------------------------------- actor: positive TD
def test_actor_moves_toward_positive_delta_explored_actions_only():
    ptd = make(actor_lr=0.05, critic_lr=1e-9, optimizer="sgd", momentum=0.0, weight_decay=0.0,
               actor_rows="explored_positive")
    zero_critic(ptd)  # V = V' = 0, so δ = r * scale: the sign of δ is the sign of r
    n = 8
    g = torch.Generator().manual_seed(3)
    base = torch.as_tensor(ptd.env.observe())[:1]
    obs = base + 0.05 * torch.randn((n, base.shape[1]), generator=g)
    with torch.no_grad():
        mean0 = ptd.policy.mean(obs)
    offset = torch.full((ptd.env.act_dim,), 0.3)
    sign = torch.tensor([1.0, 1, 1, -1, -1, -1, 1, 1])  # rows 3..5: δ < 0
    act = mean0 + offset  # rows with δ > 0: targets above the mean
    act[sign < 0] = mean0[sign < 0] - offset  # δ < 0: targets below it
    explored = torch.tensor([True, True, True, True, True, True, False, False])
    ptd.buffer.add(obs=obs, act=act, rew=sign, next_obs=obs, done=torch.ones(n),
                   explored=explored)

    out = ptd.update(torch.arange(n))
    with torch.no_grad():
        mean1 = ptd.policy.mean(obs)
    d0, d1 = (mean0 - act).norm(dim=1), (mean1 - act).norm(dim=1)
    pos = explored & (sign > 0)
    assert out["positive"] == 3 and out["explored"] == 6
    assert (d1[pos] < d0[pos] - 1e-4).all()  # moved toward the δ > 0 explored actions
    neg = explored & (sign < 0)
    assert (d1[neg] >= d0[neg]).all()  # not toward the δ < 0 ones


@pytest.mark.parametrize("rows", ["positive", "explored_positive"])
def test_rows_outside_actor_rows_carry_no_actor_gradient(rows):
    """Changing the actions of δ <= 0 rows (and, with ``explored_positive``, of
    non-explored rows) changes nothing; with ``positive`` the non-explored δ > 0 rows do
    train the actor."""
    results = []
    for junk in (0.0, 0.9):
        ptd = make(actor_lr=0.05, actor_rows=rows)
        zero_critic(ptd)
        n = 8
        base = torch.as_tensor(ptd.env.observe())[:1]
        obs = base.repeat(n, 1) + torch.linspace(0, 0.5, n)[:, None]
        act = torch.zeros((n, ptd.env.act_dim))
        act[:2] = 0.4  # explored, δ > 0: the only informative rows
        act[2:4] = junk  # rows 2-3 δ < 0 explored
        act[4:6] = junk if rows == "explored_positive" else 0.2  # δ > 0, not explored
        act[6:] = junk  # rows 6-7: δ < 0, not explored
        rew = torch.tensor([1.0, 1, -1, -1, 1, 1, -1, -1])
        expl = torch.tensor([True, True, True, True, False, False, False, False])
        ptd.buffer.add(obs=obs, act=act, rew=rew, next_obs=obs, done=torch.zeros(n),
                       explored=expl)
        out = ptd.update(torch.arange(n))
        assert out["actor_samples"] == (2 if rows == "explored_positive" else 4)
        results.append(torch.cat([p.flatten() for p in ptd.policy.actor.parameters()]))
    assert torch.equal(results[0], results[1])
    # the informative rows did move the actor (so the comparison above is not vacuous)
    fresh = make()
    assert not torch.equal(
        results[0], torch.cat([p.flatten() for p in fresh.policy.actor.parameters()])
    )


def test_actor_step_without_positive_rows_is_a_no_op():
    ptd = make()
    before = params(ptd)
    obs = torch.as_tensor(ptd.env.observe())
    loss = ptd._actor_step(obs, torch.zeros((2, ptd.env.act_dim)), torch.zeros(2, dtype=bool))
    assert loss == 0.0
    assert all(torch.equal(a, b) for a, b in zip(before, params(ptd)))


def test_std_is_fixed():
    ptd = make(learning_starts=0, batch_size=8, steps_per_iterate=4)
    std0 = ptd.policy.std().clone()
    ptd.iterate()
    assert torch.equal(ptd.policy.std(), std0)


# ---------------------------------------------------------------- critic: TD target
def test_td_target_scales_rewards_and_bootstraps_from_the_target_critic():
    ptd = make(gamma=0.9)
    zero_critic(ptd, value=2.0)  # V'(s') = 2 everywhere
    obs = torch.as_tensor(ptd.env.observe())[:1].repeat(3, 1)
    rew = torch.tensor([1.0, 0.5, 0.0])
    done = torch.tensor([0.0, 1.0, 0.0])  # row 1 terminal: no bootstrap
    y = ptd.td_target(rew, obs, done)
    scale = 1 - 0.9  # the code's reward scale 1 - γ
    expected = torch.tensor([1.0 * scale + 0.9 * 2, 0.5 * scale, 0.9 * 2])
    assert torch.allclose(y, expected, atol=1e-6)
    # an explicit reward_scale replaces 1 - γ
    ptd2 = make(gamma=0.9, reward_scale=1.0)
    zero_critic(ptd2, value=2.0)
    assert torch.allclose(ptd2.td_target(rew, obs, done), expected + rew * (1 - scale), atol=1e-6)


def test_critic_step_regresses_toward_the_target_and_reports_delta():
    ptd = make(critic_lr=0.05, optimizer="sgd", momentum=0.0)
    zero_critic(ptd, value=1.0)  # V = V' = 1
    obs = torch.as_tensor(ptd.env.observe())
    rew, done = torch.tensor([1.0, -1.0]), torch.tensor([1.0, 1.0])
    loss, delta, v = ptd._critic_step(obs, rew, obs, done)
    s = ptd.settings.scale
    assert torch.allclose(v, torch.ones(2))
    assert torch.allclose(delta, rew * s - 1.0, atol=1e-6)
    assert math.isclose(loss, float(0.5 * (delta**2).mean()), rel_tol=1e-5)
    with torch.no_grad():
        v1 = ptd.policy.value(obs)
    assert (v1 < 1.0).all()  # both targets are below 1: V came down toward them


def test_terminal_transitions_do_not_bootstrap_but_truncated_ones_do():
    n, dim = 3, 4
    obs = np.arange(n * dim, dtype=np.float32).reshape(n, dim)
    final = obs + 100
    res = StepResult(
        obs=obs, reward=np.zeros(n), terminated=np.array([True, False, False]),
        truncated=np.array([False, True, False]), terms={}, fall=np.zeros(n, bool),
        unstable=np.zeros(n, bool), final_obs=final,
    )
    nxt = PTD.next_obs(res)
    assert torch.equal(nxt[0], torch.as_tensor(final[0]))
    assert torch.equal(nxt[1], torch.as_tensor(final[1]))  # s' = the final obs, not the reset
    assert torch.equal(nxt[2], torch.as_tensor(obs[2]))
    # in a real run: time limits every 2 steps are stored as non-terminal
    ptd = make(max_steps=2, steps_per_iterate=4, learning_starts=10_000)
    ptd.iterate()
    b = ptd.buffer
    steps = np.repeat(np.arange(4), 2)
    assert b.done[:8].sum() == 0  # nobody falls in 2 steps; the limits are truncations
    # rows stored at the time limit bootstrap from their own final obs, not the reset one
    nxt, obs = b.next_obs[:8], b.obs[:8]
    assert not torch.equal(nxt[steps == 1], obs[steps == 2])
    assert torch.equal(nxt[steps == 0], obs[steps == 1])  # mid-episode: s' = next obs


# ---------------------------------------------------------------- exploration
def test_epsilon_schedule_is_linear_then_constant():
    ptd = make(epsilon_anneal_samples=1000)
    assert ptd.epsilon(0) == pytest.approx(0.2)
    assert ptd.epsilon(250) == pytest.approx(0.175)
    assert ptd.epsilon(500) == pytest.approx(0.15)
    assert ptd.epsilon(1000) == pytest.approx(0.1)
    assert ptd.epsilon(10**6) == pytest.approx(0.1)
    assert ptd.epsilon() == pytest.approx(0.2)  # now: no samples yet


def test_explore_is_epsilon_greedy_with_truncated_noise():
    always = make(num_envs=4, epsilon_start=1.0, epsilon_end=1.0, noise_truncation=0.5)
    obs = torch.as_tensor(always.env.observe()).repeat(64, 1)
    a, explored = always.explore(obs)
    with torch.no_grad():
        mean = always.policy.mean(obs)
    assert explored.all()
    dev = (a - mean).abs()
    assert dev.max() <= 0.5 * 0.3 + 1e-6  # truncated at 0.5 σ, σ = 0.3 (the code's)
    assert dev.mean() > 0.01
    never = make(num_envs=4, epsilon_start=0.0, epsilon_end=0.0)
    a, explored = never.explore(obs)
    with torch.no_grad():
        assert torch.allclose(a, never.policy.mean(obs).clamp(-1, 1))
    assert not explored.any()
    half = make(num_envs=4)  # ε = 0.2
    _, explored = half.explore(obs.repeat(10, 1))
    assert 0.15 < explored.float().mean() < 0.25


def test_exploration_noise_is_the_codes_and_settable():
    """σ = 0.3 normalised = 0.15 x the joint range (a_env = mid + half * a), truncated at 3 σ;
    noise_std None uses the policy's own std (0.2 = 0.1 x range, the paper's)."""
    ptd = make(num_envs=4, spec=LINEAR, epsilon_start=1.0, epsilon_end=1.0)
    zero_actor(ptd)  # mean 0: no clamping at ±1 within 3 σ = 0.9
    obs = torch.as_tensor(ptd.env.observe()).repeat(500, 1)
    a, _ = ptd.explore(obs)
    assert a.abs().max() <= 0.9 + 1e-6
    assert float(a.std()) == pytest.approx(0.3 * 0.9866, rel=0.03)  # 3σ-truncated normal
    half = ptd.policy.action_half
    rad = (ptd.policy.to_env(a) - ptd.policy.to_env(torch.zeros_like(a))) / half / 2
    assert float(rad.std()) == pytest.approx(0.15 * 0.9866, rel=0.03)  # in range units
    own = make(num_envs=4, spec=LINEAR, epsilon_start=1.0, epsilon_end=1.0, noise_std=None)
    zero_actor(own)
    a, _ = own.explore(obs)
    assert float(a.std()) == pytest.approx(0.2 * 0.9866, rel=0.03)


# ---------------------------------------------------------------- replay and cadence
def test_ring_buffer_wraps_and_keeps_the_newest():
    buf = replay_buffer(5, obs_dim=2, act_dim=1)

    def add(values):
        v = torch.tensor(values, dtype=torch.float32)
        n = len(values)
        o = v[:, None].repeat(1, 2)
        buf.add(obs=o, act=v[:, None], rew=v, next_obs=o + 1, done=torch.zeros(n),
                explored=torch.ones(n, dtype=torch.bool))

    add([0, 1, 2])
    assert len(buf) == 3 and buf.ordered("rew").tolist() == [0, 1, 2]
    add([3, 4, 5, 6])
    assert len(buf) == 5 and buf.ptr == 2
    assert buf.ordered("rew").tolist() == [2, 3, 4, 5, 6]
    assert buf.ordered("obs")[:, 0].tolist() == [2, 3, 4, 5, 6]
    add(list(range(10, 17)))  # more than the capacity at once
    assert buf.ordered("rew").tolist() == [12, 13, 14, 15, 16]
    idx = buf.sample_index(100, torch.Generator().manual_seed(0))
    assert idx.min() >= 0 and idx.max() < 5


def test_updates_per_step_and_update_cadence():
    ptd = make(num_envs=4, samples_per_update=2, batch_size=8, learning_starts=0,
               steps_per_iterate=8)
    assert ptd.updates_per_step == 2.0
    m = ptd.iterate()
    # buffer reaches the batch size after 2 steps; then 7 steps x 4 samples / 2
    assert m["losses/minibatches"] == 14 and ptd.updates == 14
    assert ptd.samples == 32 and len(ptd.buffer) == 32


def test_target_critic_is_copied_every_target_update_updates():
    ptd = make(critic_lr=0.05, target_update=3)
    fill(ptd, 64)
    target0 = [p.clone() for p in ptd.target_critic.parameters()]
    for _ in range(2):
        ptd.update()
    assert all(torch.equal(a, b) for a, b in zip(target0, ptd.target_critic.parameters()))
    ptd.update()
    for a, b in zip(ptd.policy.critic.parameters(), ptd.target_critic.parameters()):
        assert torch.equal(a, b)
    assert not all(torch.equal(a, b) for a, b in zip(target0, ptd.target_critic.parameters()))


# ---------------------------------------------------------------- reproducibility
def test_same_seed_same_parameters():
    kw = dict(learning_starts=16, batch_size=8, steps_per_iterate=8)
    a, b, c = make(**kw), make(**kw), make(seed=1, **kw)
    for _ in range(3):
        a.iterate(), b.iterate(), c.iterate()
    assert all(torch.equal(x, y) for x, y in zip(params(a), params(b)))
    assert not all(torch.equal(x, y) for x, y in zip(params(a), params(c)))


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_checkpoint_round_trip_restores_an_identical_learner(optimizer):
    kw = dict(learning_starts=8, batch_size=8, steps_per_iterate=6, buffer_size=20,
              target_update=5, optimizer=optimizer)
    a = make(**kw)
    a.iterate(), a.iterate()
    blob = io.BytesIO()
    torch.save({"policy": a.policy.state_dict(), "learner": a.state_dict()}, blob)
    blob.seek(0)
    ck = torch.load(blob, weights_only=True)

    b = make(seed=5, **kw)  # different weights, buffer and random stream until loaded
    b.policy.load_state_dict(ck["policy"])
    b.load_state_dict(ck["learner"])
    assert (b.samples, b.updates, b.credit) == (a.samples, a.updates, a.credit)
    assert torch.equal(b.buffer.ordered("obs"), a.buffer.ordered("obs"))
    for _ in range(6):  # crosses a target copy; momentum / Adam state matter here
        ra, rb = a.update(), b.update()
        assert ra == rb
    assert all(torch.equal(x, y) for x, y in zip(params(a), params(b)))
    for x, y in zip(a.target_critic.parameters(), b.target_critic.parameters()):
        assert torch.equal(x, y)


# ---------------------------------------------------------------- a tiny real run
def test_tiny_run_on_flat_learns_something_finite():
    ptd = make(num_envs=4, learning_starts=32, steps_per_iterate=16, batch_size=32)
    before = params(ptd)
    norm0 = ptd.policy.norm.mean.clone()
    metrics = {}
    for _ in range(3):
        metrics = ptd.iterate()
    assert ptd.samples == 3 * 16 * 4 and ptd.updates > 0
    assert metrics["losses/minibatches"] > 0
    for k in ("losses/critic", "losses/actor", "losses/positive_fraction", "charts/epsilon",
              "charts/samples_per_s"):
        assert k in metrics and math.isfinite(metrics[k]), k
    assert all(math.isfinite(v) for v in metrics.values())
    assert 0.0 <= metrics["losses/positive_fraction"] <= 1.0
    assert metrics["charts/epsilon"] < 0.2
    changed = [not torch.equal(x, y) for x, y in zip(before, params(ptd))]
    assert any(changed)
    assert not torch.equal(norm0, ptd.policy.norm.mean)  # the normaliser saw the data
