"""Stable-Baselines3 on plaid: ``PlaidVecEnv`` (SB3's VecEnv over the batched env) gives SB3
what ``make_vec_env`` over the single env gives it, so PPO learns the same weights; an SB3
MlpPolicy zip is scored by plaid's evaluation (``plaid eval --sb3``), read as tensors only."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

import plaid_cli.sim  # noqa: E402,F401
from plaid_cli.errors import ArtifactError  # noqa: E402
from plaid_cli.evaluate import evaluate  # noqa: E402
from plaid_cli.policy.sb3_zip import load_sb3_policy  # noqa: E402
from plaid_cli.sb3 import PlaidVecEnv  # noqa: E402
from plaid_cli.sim import actions  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402

FLAT = "plaid/Biped2D-Flat-v0"
#: a short time limit, so that episodes end by it and by falls within a few hundred steps
RESIDUAL = {"features": ("character",), "action_mode": "residual", "residual_scale": 0.5,
            "max_episode_steps": 40}


def ppo(venv, samples: int = 256) -> PPO:
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0,
                policy_kwargs={"net_arch": [32, 32]})
    return model.learn(samples)


def test_ppo_learns_the_same_weights_through_plaid_vec_env_as_through_make_vec_env():
    """The same seed, the same PPO: every weight equal, bit for bit, and the same episodes
    (returns, lengths) in SB3's episode buffer."""
    ours = ppo(PlaidVecEnv(2, "flat", **RESIDUAL), samples=512)
    theirs = ppo(make_vec_env(FLAT, n_envs=2, seed=0, env_kwargs=RESIDUAL), samples=512)
    a, b = ours.policy.state_dict(), theirs.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    eps = [[(e["r"], e["l"]) for e in m.ep_info_buffer] for m in (ours, theirs)]
    assert eps[0] == eps[1] and len(eps[0]) >= 10
    assert {length for _, length in eps[0]} >= {40} and min(l for _, l in eps[0]) < 40
    # and training changed the weights (the comparison is not of two untouched networks)
    fresh = PPO("MlpPolicy", PlaidVecEnv(2, "flat", **RESIDUAL), seed=0,
                policy_kwargs={"net_arch": [32, 32]}).policy.state_dict()
    assert not torch.equal(a["action_net.weight"], fresh["action_net.weight"])


def test_each_step_is_the_dummy_vec_envs_step():
    kw = {"max_episode_steps": 12}
    ours = PlaidVecEnv(3, "steps", **kw)
    theirs = DummyVecEnv([lambda: Monitor(gym.make("plaid/Biped2D-Steps-v0", **kw))] * 3)
    ours.seed(4), theirs.seed(4)
    assert np.array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    space = ours.action_space
    ended = 0
    for _ in range(40):
        act = rng.uniform(space.low, space.high, (3, space.shape[0])).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(act), theirs.step(act)
        assert np.array_equal(o1, o2) and np.array_equal(d1, d2)
        assert r1.dtype == r2.dtype == np.float32 and np.array_equal(r1, r2)
        for a, b in zip(i1, i2):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                ended += 1
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])
                assert a["episode"]["l"] == b["episode"]["l"]
                assert a["episode"]["r"] == pytest.approx(b["episode"]["r"], abs=1e-5)
    assert ended >= 3


def test_sb3_wrappers_and_attributes():
    venv = PlaidVecEnv(2, "flat", features=("character",))
    assert venv.env_is_wrapped(Monitor) == [True, True]
    assert venv.env_is_wrapped(gym.wrappers.TimeLimit) == [False, False]
    assert venv.get_attr("features") == [("character",)] * 2
    assert venv.get_attr("max_episode_steps", indices=[1]) == [256]
    with pytest.raises(ValueError, match="one batched simulation"):
        venv.set_attr("residual_scale", 0.5, indices=[0])
    norm = VecNormalize(venv, norm_reward=False)
    PPO("MlpPolicy", norm, n_steps=32, batch_size=32, n_epochs=1, seed=0).learn(64)
    assert norm.obs_rms.count > 64


# ------------------------------------------------------------------ plaid eval --sb3
@pytest.fixture(scope="module")
def residual_zip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sb3") / "walker.zip"
    ppo(PlaidVecEnv(2, "flat", **RESIDUAL), samples=128).save(path)
    return path


def test_the_loaded_policy_acts_as_sb3s_predict_does(residual_zip, tmp_path):
    full = VecBiped(5, "flat", seed=3).observe()
    model = PPO.load(residual_zip)
    p = load_sb3_policy(residual_zip, residual_scale=0.5)
    assert p.describe() == {"format": "sb3", "features": ["character"], "action_mode":
                            "residual", "residual_scale": 0.5, "net_arch": [32, 32],
                            "activation": "Tanh"}
    a, _ = model.predict(np.ascontiguousarray(full[:, :51]), deterministic=True)
    assert np.array_equal(p.act(full), actions.residual_targets(full, a, 0.5))
    # an absolute-action, sighted model with another activation and separate widths
    env = gym.make(FLAT)
    m = PPO("MlpPolicy", env, n_steps=32, batch_size=32, seed=0, policy_kwargs={
        "net_arch": {"pi": [16, 8], "vf": [4]}, "activation_fn": torch.nn.ReLU})
    m.save(tmp_path / "abs.zip")
    q = load_sb3_policy(tmp_path / "abs.zip")
    assert (q.features, q.action_mode, q.activation, q.net_arch) == (
        ("character", "terrain"), "absolute", "ReLU", [16, 8])
    a, _ = m.predict(full, deterministic=True)
    assert np.array_equal(q.act(full), a.astype(np.float64))


def test_plaid_eval_sb3_scores_it_with_plaids_evaluation(plaid, residual_zip):
    p = plaid("eval", "--sb3", residual_zip, "--residual-scale", "0.5", "--episodes", 2,
              "--seconds", 1, "--json", "-")
    (row,) = json.loads(p.stdout)
    want = evaluate(load_sb3_policy(residual_zip, 0.5), "flat", episodes=2, seconds=1)
    for k in ("avg_reward", "distance", "falls", "time_survived", "joint_error"):
        assert row[k] == want[k]
    assert row["policy"] == str(residual_zip) and row["sb3"]["action_mode"] == "residual"
    # another residual scale is another policy: other figures
    other = json.loads(plaid("eval", "--sb3", residual_zip, "--episodes", 2, "--seconds", 1,
                             "--json", "-").stdout)[0]
    assert other["sb3"]["residual_scale"] == 1.0 and other["avg_reward"] != row["avg_reward"]


def rewrite(src: Path, dst: Path, **entries) -> Path:
    """A copy of the zip at src with some entries replaced (bytes) or dropped (None)."""
    with zipfile.ZipFile(src) as z:
        old = {n: z.read(n) for n in z.namelist()}
    old.update(entries)
    with zipfile.ZipFile(dst, "w") as z:
        for name, data in old.items():
            if data is not None:
                z.writestr(name, data)
    return dst


def weights(src: Path, change) -> bytes:
    with zipfile.ZipFile(src) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    change(state)
    buf = io.BytesIO()
    torch.save(state, buf)
    return buf.getvalue()


class Payload:
    """What a malicious pickle would run on loading: it writes a file."""

    target = ""

    def __reduce__(self):
        return (Path(self.target).write_text, ("ran",))


def test_files_that_are_not_plaids_sb3_models_are_refused_naming_them(residual_zip, tmp_path):
    Payload.target = str(tmp_path / "ran.txt")
    cases = {
        "not_a_zip": (b"hello", "not a readable zip"),
        "no_weights": ({"policy.pth": None}, "no policy.pth"),
        "pickled_object": ({"policy.pth": weights(residual_zip, lambda s: s.update(
            x=Payload()))}, "Python objects other than tensors"),
        "wrong_inputs": ({"policy.pth": weights(residual_zip, lambda s: s.update({
            "mlp_extractor.policy_net.0.weight": torch.zeros(32, 17)}))},
            "it reads 17 observations"),
        "cnn": ({"policy.pth": weights(residual_zip, lambda s: s.update({
            "features_extractor.cnn.0.weight": torch.zeros(3)}))}, "unexpected weights"),
        "broken_chain": ({"policy.pth": weights(residual_zip, lambda s: s.update({
            "mlp_extractor.policy_net.2.weight": torch.zeros(32, 31)}))},
            "mlp_extractor.policy_net.2 has weights"),
        "diverged": ({"policy.pth": weights(residual_zip, lambda s: s["log_std"].fill_(
            float("nan")))}, "not finite"),
        "other_actions": ({"data": json.dumps({"action_space": {
            "low": "[-2. -2. -2. -2. -2. -2. -2. -2. -2. -2. -2.]",
            "high": "[2. 2. 2. 2. 2. 2. 2. 2. 2. 2. 2.]"}}).encode()}, "neither plaid's"),
    }
    for name, (change, message) in cases.items():
        path = tmp_path / f"{name}.zip"
        if isinstance(change, bytes):
            path.write_bytes(change)
        else:
            rewrite(residual_zip, path, **change)
        with pytest.raises(ArtifactError, match=message) as e:
            load_sb3_policy(path)
        assert str(e.value).startswith(f"{path}: "), name
    assert not (tmp_path / "ran.txt").exists()  # nothing in the pickled object ran


def test_plaid_eval_sb3_refuses_a_bad_file_in_one_paragraph(plaid, residual_zip, tmp_path):
    bad = rewrite(residual_zip, tmp_path / "bad.zip", **{"policy.pth": None})
    p = plaid("eval", "--sb3", bad, check=False)
    assert p.returncode == 2 and str(bad) in p.stderr and "no policy.pth" in p.stderr
    p = plaid("eval", "--sb3", "models/flat.pt", check=False)
    assert p.returncode == 2 and "given without --sb3" in p.stderr
    for args, message in ((["--sb3", residual_zip, "--residual-scale", "0"], "positive"),
                          (["models/flat.pt", "--residual-scale", "2"], "--sb3 models only"),
                          ([], "needs a policy")):
        p = plaid("eval", *args, check=False)
        assert p.returncode == 2 and message in p.stderr, (args, p.stderr)
