"""Input injection keeps the function exactly, lets gradients reach the new branch, and
records its lineage; bad requests are clear errors."""

from __future__ import annotations

import json

import pytest
import torch

from plaid_cli.errors import ConfigError
from plaid_cli.policy import artifact
from plaid_cli.policy.inject import connecting_weights, inject
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim import observations as obs_mod


def trained_like_blind(seed=0):
    torch.manual_seed(seed)
    p = ActorCritic(NetworkSpec(hidden=(32, 16)))
    with torch.no_grad():  # make it a non-trivial function with non-trivial statistics
        for prm in p.parameters():
            prm.add_(0.3 * torch.randn_like(prm))
        p.norm.update(torch.randn(500, 51) * 2 + 1)
    return p


def obs_batch(n=64, seed=1):
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, obs_mod.OBS_DIM, generator=g)
    o[:, obs_mod.N_CHARACTER:] = 5 * torch.randn(n, obs_mod.N_TERRAIN, generator=g)
    return o


def test_injected_policy_computes_exactly_the_old_function():
    old = trained_like_blind()
    new = inject(old, ["terrain"])
    assert new.spec.features == ("character", "terrain")
    o = obs_batch()
    assert torch.equal(old.mean(o), new.mean(o))
    assert torch.equal(old.value(o), new.value(o))
    assert torch.equal(old.std(), new.std())
    # arbitrary terrain values change nothing either
    o2 = o.clone()
    o2[:, obs_mod.N_CHARACTER:] = -7.0
    assert torch.equal(new.mean(o2), old.mean(o))
    assert all((w == 0).all() for w in connecting_weights(new))


@pytest.mark.parametrize("threads", [1, 2])
def test_injection_is_bit_identical_for_every_batch_size_and_thread_count(threads):
    # the paper-sized network: a wide matmul is where summation order could differ
    torch.manual_seed(3)
    old = ActorCritic(NetworkSpec())
    with torch.no_grad():
        for prm in old.parameters():
            prm.add_(0.05 * torch.randn_like(prm))
        old.norm.update(torch.randn(300, 51) * 3 - 1)
    new = inject(old, ["terrain"])
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for n in (1, 3, 32, 257):
            o = obs_batch(n, seed=n)
            assert torch.equal(old.mean(o), new.mean(o)), n
            assert torch.equal(old.value(o), new.value(o)), n
    finally:
        torch.set_num_threads(before)


def test_injected_inputs_normalise_from_their_own_first_samples():
    old = trained_like_blind()  # 500 character samples seen
    new = inject(old, ["terrain"])
    nc = obs_mod.N_CHARACTER
    assert torch.equal(new.norm.count[:nc], old.norm.count)
    assert (new.norm.count[nc:] == 0).all()
    o = obs_batch(200)
    o[:, nc:] = 0.4 * o[:, nc:] + 3.0  # terrain heights: mean 3, std 2
    new.update_norm(o)
    # the terrain statistics are the batch's own, not 500/700 of the way to mean 0, var 1
    assert torch.allclose(new.norm.mean[nc:], o[:, nc:].double().mean(0), atol=1e-9)
    assert torch.allclose(new.norm.var[nc:], o[:, nc:].double().var(0, unbiased=False),
                          atol=1e-9)
    # the character statistics moved as a running average over 700 samples
    assert (new.norm.count[:nc] == old.norm.count + 200).all()


def test_gradients_reach_the_new_branch_after_one_step():
    new = inject(trained_like_blind(), ["terrain"])
    opt = torch.optim.SGD(new.parameters(), lr=0.1)
    o = obs_batch()
    target = o[:, obs_mod.N_CHARACTER : obs_mod.N_CHARACTER + 11]  # depends on terrain
    loss = ((new.mean(o) - target) ** 2).mean() + ((new.value(o) - o[:, -1]) ** 2).mean()
    loss.backward()
    opt.step()
    assert all((w != 0).any() for w in connecting_weights(new))


def test_small_init_option_is_close_but_not_exact():
    old = trained_like_blind()
    new = inject(old, ["terrain"], init="small")
    o = obs_batch()
    diff = (old.mean(o) - new.mean(o)).abs().max().item()
    assert 0 < diff < 0.5
    assert all(0 < w.abs().max() <= 0.05 for w in connecting_weights(new))


def test_inject_file_records_its_source_as_parent_and_the_injected_features(tmp_path):
    from plaid_cli.runner.steps import inject_file

    old = trained_like_blind()
    src = tmp_path / "blind.pt"
    artifact.save_policy(src, old, tasks=["flat"], learner="ppo", samples=1234,
                         lineage={"step": "learn-flat"})
    source_hash = artifact.read_manifest(src)["sha256"]  # the source's own name, from disk
    out = tmp_path / "sighted.pt"
    written, source = inject_file(src, out, ["terrain"], lineage={"step": "inject-terrain"})
    assert source["sha256"] == source_hash
    loaded, m = artifact.load_policy(out)
    assert m == written and m["sha256"] != source_hash
    assert m["lineage"]["parents"] == [source_hash]
    assert m["lineage"]["injected"] == ["terrain"] and m["lineage"]["step"] == "inject-terrain"
    assert m["network"]["features"] == ["character", "terrain"]
    # what it was trained on carries over; the function is the source's
    assert (m["tasks"], m["learner"], m["samples"]) == (["flat"], "ppo", 1234)
    o = obs_batch()
    assert torch.equal(loaded.mean(o), old.mean(o))


def test_injecting_into_an_old_format_file_names_it_by_its_hash(tmp_path):
    from pathlib import Path

    from plaid_cli.runner.steps import inject_file

    shipped = Path(__file__).resolve().parents[1] / "models" / "flat.pt"
    if not shipped.exists():
        pytest.skip("models/flat.pt is not in this checkout")
    raw = torch.load(shipped, map_location="cpu", weights_only=True)
    on_disk = json.loads(raw["manifest"])["sha256"]  # format 1, migrated when read
    m, _ = inject_file(shipped, tmp_path / "sighted.pt", ["terrain"])
    assert m["lineage"]["parents"] == [on_disk] and m["lineage"]["injected"] == ["terrain"]
    assert artifact.read_manifest(tmp_path / "sighted.pt")["format_version"] == \
        artifact.FORMAT_VERSION


def test_refusals():
    old = trained_like_blind()
    with pytest.raises(ConfigError, match="already reads"):
        inject(inject(old, ["terrain"]), ["terrain"])
    with pytest.raises(ConfigError, match="unknown feature"):
        inject(old, ["lidar"])
    with pytest.raises(ConfigError, match="zero"):
        inject(old, ["terrain"], init="big")
