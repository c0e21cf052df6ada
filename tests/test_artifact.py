"""Policy artifacts: round trips, atomic writes and every refusal (DESIGN.md "Policy artifacts")."""

from __future__ import annotations

import io
import json
import os
import pickle
from pathlib import Path

import pytest
import torch
from rich.console import Console

import plaid_cli
from plaid_cli.errors import ArtifactError
from plaid_cli.policy import migrate
from plaid_cli.policy.artifact import (
    FORMAT_VERSION,
    check_observation_fit,
    content_hash,
    load_checkpoint,
    load_policy,
    read_manifest,
    save_checkpoint,
    save_policy,
    short_hash,
)
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim import biped, observations as obs_mod
from plaid_cli.ui import manifest_table

SMALL = NetworkSpec(hidden=(16, 8))
SIGHTED = NetworkSpec(hidden=(16, 8), features=("character", "terrain"), terrain_dense=4)


def _obs(n: int = 32, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, obs_mod.OBS_DIM, generator=g)


def _trained_like(spec: NetworkSpec) -> ActorCritic:
    """A policy whose weights and normalisation differ from a fresh one's."""
    torch.manual_seed(1)
    policy = ActorCritic(spec)
    policy.norm.update(_obs(64, seed=5)[:, policy.index] * 3 + 1)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return policy


def _raw(path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


@pytest.fixture
def saved(tmp_path):
    policy = _trained_like(SMALL)
    path = tmp_path / "p.pt"
    save_policy(path, policy, tasks=["flat"], learner="ppo")
    return path, policy


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("spec", [SMALL, SIGHTED], ids=["blind", "sighted"])
def test_round_trip_outputs_manifest_and_norm(tmp_path, spec):
    policy = _trained_like(spec)
    path = tmp_path / "sub" / "dir" / "policy.pt"  # parent folders are created
    fields = dict(
        tasks=["flat", "incline"],
        learner="ppo",
        settings={"lr": 3e-4, "clip": 0.2},
        samples=12345,
        wall_time_s=6.5,
        evaluation={"flat": {"return": 123.5, "falls": 0.1}},
        lineage={"parents": ["ab" * 32], "step": "learn-flat"},
        command="plaid train x",
        created="2024-01-02T03:04:05+00:00",
    )
    written = save_policy(path, policy, **fields)
    loaded, manifest = load_policy(path)

    obs = _obs()
    with torch.no_grad():
        assert torch.equal(loaded.mean(obs), policy.mean(obs))
        assert torch.equal(loaded.value(obs), policy.value(obs))
    assert torch.equal(loaded.log_std, policy.log_std)
    # normalisation statistics were updated away from (0, 1) and survive the trip
    assert not torch.allclose(policy.norm.mean, torch.zeros_like(policy.norm.mean))
    assert torch.equal(loaded.norm.mean, policy.norm.mean)
    assert torch.equal(loaded.norm.var, policy.norm.var)
    assert torch.equal(loaded.norm.count, policy.norm.count)

    assert manifest == written
    for key, value in fields.items():
        if key != "lineage":
            assert manifest[key] == value
    assert manifest["lineage"] == {"parents": ["ab" * 32], "step": "learn-flat", "curriculum": None,
                                   "fingerprint": None, "experts": {}, "injected": []}
    assert manifest["format_version"] == FORMAT_VERSION
    assert manifest["plaid_version"] == plaid_cli.__version__
    assert manifest["kind"] == "policy"
    assert manifest["network"]["features"] == list(spec.features)
    assert manifest["observation"]["groups"] == {g: obs_mod.GROUP_SIZE[g] for g in spec.features}
    assert manifest["observation"]["names"]["character"] == obs_mod.GROUP_NAMES["character"]
    assert manifest["action"]["joints"] == list(biped.JOINTS)
    assert manifest["action"]["low"] == biped.JOINT_LOW.tolist()
    assert manifest["normalization"]["count"] == pytest.approx(64 + 1e-4)
    assert loaded.spec == policy.spec
    assert len(manifest["sha256"]) == 64 and short_hash(manifest) == manifest["sha256"][:12]
    assert read_manifest(path) == manifest


def test_defaults_filled_and_unknown_fields_rejected(tmp_path):
    m = save_policy(tmp_path / "p.pt", ActorCritic(SMALL))
    assert m["tasks"] == [] and m["samples"] == 0 and m["evaluation"] == {}
    assert m["lineage"] == {"parents": [], "step": None, "curriculum": None,
                            "fingerprint": None, "experts": {},
                            "injected": []}
    assert m["created"].endswith("+00:00") and m["command"]
    with pytest.raises(TypeError, match="tsaks"):
        save_policy(tmp_path / "q.pt", ActorCritic(SMALL), tsaks=["flat"])


def test_hash_depends_on_weights_and_manifest_only():
    policy = ActorCritic(SMALL)
    sd = policy.state_dict()
    m = {"a": 1, "b": [1, 2]}
    h = content_hash(m, sd)
    assert content_hash({**m, "sha256": "whatever"}, sd) == h  # sha256 key ignored
    assert content_hash({"b": [1, 2], "a": 1}, dict(reversed(list(sd.items())))) == h
    assert content_hash({**m, "a": 2}, sd) != h
    sd2 = {k: v.clone() for k, v in sd.items()}
    sd2["log_std"][0] += 1e-6
    assert content_hash(m, sd2) != h


def test_manifest_table_renders_key_facts(saved):
    path, _ = saved
    m = read_manifest(path)
    m["evaluation"] = {"flat": {"return": 321.25}}
    console = Console(file=io.StringIO(), width=200)
    console.print(manifest_table(m, path))
    text = console.file.getvalue()
    for needle in (str(path), m["sha256"], "flat", "ppo", "16 x 8", "eval flat.return", "321.2"):
        assert needle in text
    assert "migrated" not in text
    console = Console(file=io.StringIO(), width=200)
    console.print(manifest_table({**m, "migrated_from": 1}))
    assert f"{FORMAT_VERSION} (the file is format 1, migrated on load)" in console.file.getvalue()


# ------------------------------------------------------------------ atomic writes
def test_atomic_write_leaves_no_temp_and_keeps_old_file_on_failure(tmp_path, saved, monkeypatch):
    path, _ = saved
    assert os.listdir(path.parent) == [path.name]  # no temp file left by a save
    before = path.read_bytes()

    def broken_save(obj, f, *args, **kwargs):
        f.write(b"PK half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(ArtifactError) as e:
        save_policy(path, ActorCritic(SMALL))
    assert str(path) in str(e.value)
    assert path.read_bytes() == before  # the old artifact is untouched
    assert os.listdir(path.parent) == [path.name]
    monkeypatch.undo()

    new = save_policy(path, ActorCritic(SMALL), tasks=["new"])
    assert read_manifest(path)["sha256"] == new["sha256"] != json.loads(
        _raw_manifest_text(before)
    )["sha256"]
    assert os.listdir(path.parent) == [path.name]


def _raw_manifest_text(data: bytes) -> str:
    return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)["manifest"]


# ------------------------------------------------------------------ refusals
def _refused(path, match: str, loader=load_policy) -> ArtifactError:
    with pytest.raises(ArtifactError, match=match) as e:
        loader(path)
    assert str(path) in str(e.value)
    return e.value


def test_missing_file(tmp_path):
    _refused(tmp_path / "nope.pt", "no such file")
    _refused(tmp_path / "nope.pt", "no such file", read_manifest)


def test_truncated_file(tmp_path, saved):
    path, _ = saved
    cut = tmp_path / "cut.pt"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    _refused(cut, "corrupt or truncated")
    cut.write_bytes(data[:-10])
    _refused(cut, "corrupt or truncated")


def test_random_and_empty_bytes(tmp_path):
    path = tmp_path / "random.pt"
    for seed in range(5):
        g = torch.Generator().manual_seed(seed)
        noise = torch.randint(0, 256, (4096,), generator=g, dtype=torch.uint8)
        path.write_bytes(noise.numpy().tobytes())
        _refused(path, "corrupt or truncated")
    path.write_bytes(b"")
    _refused(path, "corrupt or truncated")


class _Evil:
    marker = ""

    def __reduce__(self):
        return (os.system, ("touch " + self.marker,))


@pytest.mark.parametrize("writer", ["torch", "pickle2", "pickle5"])
def test_malicious_pickle_is_not_run(tmp_path, writer):
    marker = tmp_path / "pwned"
    evil = _Evil()
    evil.marker = str(marker)
    path = tmp_path / "evil.pt"
    payload = {"plaid_artifact": 1, "kind": "policy", "manifest": "{}", "x": evil}
    if writer == "torch":
        torch.save(payload, path)
    else:
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=2 if writer == "pickle2" else 5)
    err = _refused(path, "refused to load: it contains Python objects other than tensors")
    assert "nothing in it was run" in str(err) and "system" in str(err)
    _refused(path, "refused to load", read_manifest)
    assert not marker.exists()


def test_foreign_torch_file(tmp_path):
    path = tmp_path / "foreign.pt"
    torch.save({"a": torch.zeros(2)}, path)
    _refused(path, "not a plaid artifact")
    torch.save([torch.zeros(2)], path)
    _refused(path, "not a plaid artifact")


def test_newer_format_refused_before_hash(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    raw["plaid_artifact"] = 99  # the manifest/hash are left stale on purpose
    raw["manifest"] = "not even json"
    newer = tmp_path / "newer.pt"
    torch.save(raw, newer)
    err = _refused(newer, r"written by a newer plaid \(format 99\)")
    assert f"reads formats up to {FORMAT_VERSION}" in str(err)
    assert plaid_cli.__version__ in str(err) and "upgrade plaid" in str(err)


def test_older_format_uses_migrations(tmp_path, saved, monkeypatch):
    """Pretend this plaid reads a format one newer, so the real file is an older one."""
    path, policy = saved
    monkeypatch.setattr(migrate, "FORMAT_VERSION", FORMAT_VERSION + 1)
    _refused(path, f"format {FORMAT_VERSION}, which this plaid .* cannot migrate")

    calls = []

    def step(raw: dict, manifest: dict):
        calls.append(raw["plaid_artifact"])
        return {**raw, "plaid_artifact": FORMAT_VERSION + 1}, {
            **manifest, "format_version": FORMAT_VERSION + 1}

    monkeypatch.setitem(migrate.MIGRATIONS, FORMAT_VERSION, step)
    loaded, manifest = load_policy(path)
    assert calls == [FORMAT_VERSION]
    assert manifest["migrated_from"] == FORMAT_VERSION
    obs = _obs()
    assert torch.equal(loaded.mean(obs), policy.mean(obs))

    def broken(raw: dict, manifest: dict):
        raise KeyError("lineage")

    monkeypatch.setitem(migrate.MIGRATIONS, FORMAT_VERSION, broken)
    _refused(path, f"migrating it from format {FORMAT_VERSION} to {FORMAT_VERSION + 1} failed")


def _as_format_1(path, out, drop_lineage=True, scalar_count=True) -> dict:
    """Rewrite a new file as an early format-1 one (as ``models/flat.pt`` is): no
    ``lineage.experts`` / ``lineage.injected``, one shared norm count; validly hashed."""
    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    manifest["format_version"] = 1
    if drop_lineage:
        del manifest["lineage"]["experts"], manifest["lineage"]["injected"]
    if scalar_count:
        raw["state_dict"]["norm.count"] = raw["state_dict"]["norm.count"].max().clone()
    raw["plaid_artifact"] = 1
    _resave_consistent(raw, manifest, out)
    return manifest


def test_format_1_files_migrate_on_load_and_keep_their_hash(tmp_path, saved):
    path, policy = saved
    old = tmp_path / "old.pt"
    written = _as_format_1(path, old)
    before = old.read_bytes()
    loaded, manifest = load_policy(old)
    assert manifest["sha256"] == written["sha256"]  # still the file's name: lineage, runs
    assert manifest["format_version"] == FORMAT_VERSION == 3
    assert manifest["migrated_from"] == 1
    assert manifest["lineage"]["experts"] == {} and manifest["lineage"]["injected"] == []
    assert read_manifest(old) == manifest
    assert old.read_bytes() == before  # nothing is written back
    # the shared count became one count per input; the function is unchanged
    assert loaded.norm.count.shape == policy.norm.count.shape
    assert (loaded.norm.count == policy.norm.count.max()).all()
    obs = _obs()
    assert torch.equal(loaded.mean(obs), policy.mean(obs))
    # a later format-1 file that already has the keys keeps their values
    later = tmp_path / "later.pt"
    m = _as_format_1(path, later, drop_lineage=False, scalar_count=False)
    assert read_manifest(later)["lineage"] == m["lineage"]


def test_format_1_file_is_still_hash_checked_before_migrating(tmp_path, saved):
    path, _ = saved
    old = tmp_path / "old.pt"
    _as_format_1(path, old)
    raw = _raw(old)
    raw["state_dict"]["actor.l1.weight"][0, 0] += 0.5
    torch.save(raw, old)
    _refused(old, "content hash mismatch")


def test_shipped_format_1_flat_policy_loads_migrated(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "models" / "flat.pt"
    if not shipped.exists():
        pytest.skip("models/flat.pt is not in this checkout")
    assert _raw(shipped)["plaid_artifact"] == 1
    assert "experts" not in json.loads(_raw(shipped)["manifest"])["lineage"]
    policy, manifest = load_policy(shipped)
    assert manifest["migrated_from"] == 1 and manifest["format_version"] == FORMAT_VERSION
    assert manifest["sha256"] == json.loads(_raw(shipped)["manifest"])["sha256"]
    assert set(manifest["lineage"]) == {"parents", "step", "curriculum", "fingerprint",
                                        "experts", "injected"}
    assert manifest["lineage"]["fingerprint"] is None
    assert policy.norm.count.shape == policy.norm.mean.shape


def test_format_2_file_migrates_to_3_keeping_its_hash(tmp_path, saved):
    """A format-2 file (no lineage.fingerprint) loads as format 3 with fingerprint None,
    its sha256 and its weights as written."""
    path, _ = saved
    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    del manifest["lineage"]["fingerprint"]
    manifest["format_version"] = 2
    raw["plaid_artifact"] = 2
    old = tmp_path / "format2.pt"
    _resave_consistent(raw, manifest, old)
    stored = json.loads(_raw(old)["manifest"])
    assert "fingerprint" not in stored["lineage"]
    policy, m = load_policy(old)
    assert m["migrated_from"] == 2 and m["format_version"] == FORMAT_VERSION == 3
    assert m["lineage"]["fingerprint"] is None and m["sha256"] == stored["sha256"]
    ref, _ = load_policy(path)
    for k, v in ref.state_dict().items():
        assert torch.equal(v, policy.state_dict()[k]), k


def test_invalid_format_number(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    raw["plaid_artifact"] = "one"
    torch.save(raw, path)
    _refused(path, "invalid artifact format")


def test_tampered_weights(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    raw["state_dict"]["actor.l1.weight"][0, 0] += 0.5
    tampered = tmp_path / "tampered.pt"
    torch.save(raw, tampered)
    _refused(tampered, "tampered or corrupt: content hash mismatch")
    _refused(tampered, "content hash mismatch", read_manifest)


def test_tampered_manifest(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    manifest["samples"] = 10**9
    raw["manifest"] = json.dumps(manifest)
    torch.save(raw, path)
    _refused(path, "content hash mismatch")


def _resave_consistent(raw: dict, manifest: dict, path) -> None:
    """Re-save with a *valid* hash, so that a later check is what fires."""
    manifest["sha256"] = content_hash(manifest, raw["state_dict"])
    raw["manifest"] = json.dumps(manifest)
    torch.save(raw, path)


def test_observation_layout_mismatch(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    manifest["observation"]["groups"]["character"] = 54
    other = tmp_path / "other.pt"
    _resave_consistent(raw, manifest, other)
    assert read_manifest(other)["observation"]["groups"]["character"] == 54  # hash is valid
    err = _refused(other, r"reads character \(54 numbers\)")
    assert f"provides character ({obs_mod.N_CHARACTER} numbers)" in str(err)
    assert "another observation layout" in str(err)


def test_check_observation_fit_unknown_group(tmp_path):
    manifest = {"observation": {"groups": {"character": obs_mod.N_CHARACTER, "sonar": 8}}}
    with pytest.raises(ArtifactError, match="sonar") as e:
        check_observation_fit(manifest, tmp_path / "x.pt")
    assert str(tmp_path / "x.pt") in str(e.value)
    check_observation_fit({"observation": {"groups": {"character": obs_mod.N_CHARACTER}}}, "ok.pt")


def test_state_dict_not_fitting_spec(tmp_path, saved):
    path, _ = saved
    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    manifest["network"]["hidden"] = [32, 8]  # weights are 16 x 8
    bad = tmp_path / "bad.pt"
    _resave_consistent(raw, manifest, bad)
    err = _refused(bad, "weights do not fit its network spec")
    assert "actor.l1.weight" in str(err)

    raw = _raw(path)
    manifest = json.loads(raw["manifest"])
    del raw["state_dict"]["critic.out.bias"]
    raw["state_dict"]["bogus"] = torch.zeros(1)
    _resave_consistent(raw, manifest, bad)
    err = _refused(bad, "missing")
    assert "critic.out.bias" in str(err) and "bogus" in str(err)


def test_kind_mismatch(tmp_path):
    policy = ActorCritic(SMALL)
    ckpt = tmp_path / "c.pt"
    save_checkpoint(ckpt, policy, {"step": 3})
    _refused(ckpt, "is a checkpoint, not a policy")
    loaded, manifest = load_policy(ckpt, expect_kind=None)
    assert manifest["kind"] == "checkpoint"
    pol = tmp_path / "p.pt"
    save_policy(pol, policy)
    _refused(pol, "not a checkpoint", load_checkpoint)


# ------------------------------------------------------------------ checkpoints
def test_checkpoint_round_trip_with_adam(tmp_path):
    policy = _trained_like(SMALL)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    for _ in range(2):
        opt.zero_grad()
        policy.value(_obs(8)).pow(2).mean().backward()
        opt.step()
    path = tmp_path / "ckpt.pt"
    extra = {"optimizer": opt.state_dict(), "iteration": 2, "rng": torch.get_rng_state()}
    written = save_checkpoint(path, policy, extra, tasks=["flat"], samples=16)

    loaded, manifest, got = load_checkpoint(path)
    assert manifest == written and manifest["kind"] == "checkpoint"
    assert got["iteration"] == 2 and torch.equal(got["rng"], extra["rng"])
    opt2 = torch.optim.Adam(loaded.parameters(), lr=1e-3)
    opt2.load_state_dict(got["optimizer"])
    s1, s2 = opt.state_dict(), opt2.state_dict()
    assert s1["param_groups"] == s2["param_groups"]
    assert s1["state"].keys() == s2["state"].keys() and s1["state"]
    for k in s1["state"]:
        assert torch.equal(s1["state"][k]["exp_avg"], s2["state"][k]["exp_avg"])
        assert torch.equal(s1["state"][k]["exp_avg_sq"], s2["state"][k]["exp_avg_sq"])
    obs = _obs()
    assert torch.equal(loaded.mean(obs), policy.mean(obs))

    # the hash covers weights + manifest only: same policy, different optimizer, same hash
    other = save_checkpoint(tmp_path / "c2.pt", policy, {"iteration": 99},
                            tasks=["flat"], samples=16, created=written["created"],
                            command=written["command"])
    assert other["sha256"] == written["sha256"]


def test_checkpoint_extra_must_be_plain(tmp_path):
    import numpy as np

    with pytest.raises(TypeError, match="numpy"):
        save_checkpoint(tmp_path / "c.pt", ActorCritic(SMALL), {"arr": np.zeros(3)})
    assert not (tmp_path / "c.pt").exists()
