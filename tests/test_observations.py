"""Observations: the feature table (layout, bounds, its documentation), each entry
against the simulated state, and the terrain features on a hand-made layout."""

from __future__ import annotations

import re

import numpy as np
import pytest

from plaid_cli.sim import biped, observations as obs_mod, terrain as terrain_mod
from plaid_cli.sim.vec import VecBiped


def test_feature_table_defines_the_layout_and_bounds():
    names = [n for f in obs_mod.FEATURES for n in f.names]
    assert len(names) == len(set(names)) == obs_mod.OBS_DIM == len(obs_mod.HIGH)
    assert names == obs_mod.GROUP_NAMES["character"] + obs_mod.GROUP_NAMES["terrain"]
    for f in obs_mod.FEATURES:
        sl = obs_mod.SLICES[f.name]
        assert names[sl] == list(f.names)
        assert (obs_mod.HIGH[sl] == f.bound).all() and (obs_mod.LOW[sl] == -f.bound).all()
        assert all(obs_mod.INDEX[n] == sl.start + k for k, n in enumerate(f.names))
        assert obs_mod.group_slices()[f.group].start <= sl.start < sl.stop <= \
            obs_mod.group_slices()[f.group].stop
    assert obs_mod.N_CHARACTER == 51 and obs_mod.GROUP_SIZE["terrain"] == obs_mod.N_TERRAIN


def test_the_docstring_table_says_what_the_feature_table_holds():
    doc = obs_mod.__doc__
    rows = re.findall(r"^(\w+)\S*\s+(\d+)\s+.*?\[(-[\d.]+), ([\d.]+)\]", doc, re.M)
    assert [r[0] for r in rows] == [f.name for f in obs_mod.FEATURES if f.group == "character"]
    for (name, count, lo, hi), f in zip(rows, obs_mod.FEATURES):
        assert (int(count), float(lo), float(hi)) == (len(f.names), -f.bound, f.bound), name
    for g in obs_mod.GROUP_ORDER:
        assert f"``{g}`` ({obs_mod.GROUP_SIZE[g]} numbers" in doc
    terrain = next(f for f in obs_mod.FEATURES if f.name == "terrain")
    assert f"bounds [-{terrain.bound:g}, {terrain.bound:g}] m" in doc
    assert (f"from {obs_mod.TERRAIN_BEHIND:g} m behind to {obs_mod.TERRAIN_AHEAD:g} m ahead"
            in " ".join(doc.split()))


def test_character_entries_describe_the_simulated_state():
    env = VecBiped(2, "steps", seed=3)
    rng = np.random.default_rng(0)
    for _ in range(8):
        env.step(env.targets + 0.05 * rng.standard_normal((2, 11)))
    obs = env.observe()
    at, sl = obs_mod.INDEX, obs_mod.SLICES
    under = np.array([t.height_at(np.array([x]))[0] for t, x in zip(env.terrains, env.root_x)])
    assert np.allclose(obs[:, at["root_height"]],
                       env.root_z + biped.PELVIS_Z0 - under, atol=1e-5)
    ph = 2 * np.pi * env.clip.phase(env.clip_time())
    assert np.allclose(obs[:, at["phase.sin"]], np.sin(ph), atol=1e-6)
    assert np.allclose(obs[:, at["phase.cos"]], np.cos(ph), atol=1e-6)
    for i in range(2):
        d = env.batch.get_data(i)
        torso = d.xipos[env.ids.body[0]]
        pelvis_z = env.root_z[i] + biped.PELVIS_Z0
        # the torso's centre of mass relative to the pelvis, then every body's
        assert obs[i, at["body_pos.torso.x"]] == pytest.approx(torso[0] - env.root_x[i], abs=1e-5)
        assert obs[i, at["body_pos.torso.z"]] == pytest.approx(torso[2] - pelvis_z, abs=1e-5)
        pos = d.xipos[env.ids.body][:, [0, 2]] - [env.root_x[i], pelvis_z]
        assert np.allclose(obs[i, sl["body_pos"]], pos.reshape(-1), atol=1e-5)
    assert np.allclose(obs[:, sl["body_vel"]], env._body_velocities().reshape(2, -1), atol=1e-5)


def test_terrain_features_on_a_hand_made_layout():
    env = VecBiped(1, "flat", seed=0)
    # a 0.3 m step up at x = 1.0 and a 0.5 m deep pit from 2.0 to 2.5
    h = np.zeros(terrain_mod.NCOL)
    g = terrain_mod.GRID
    h[g >= 1.0] = 0.3
    h[(g >= 2.0) & (g < 2.5)] = -0.5
    env.heights[0] = h
    obs = env.observe()[0]
    feat = obs[obs_mod.group_slices()["terrain"]]
    x = env.root_x[0]
    expected = np.interp(x + obs_mod.TERRAIN_OFFSETS, g, h) - np.interp(x, g, h)
    assert np.allclose(feat, expected, atol=1e-6)
    # by hand: 0.5 m behind to 3 m ahead, so the last samples see the pit edge then 0.3
    assert feat[0] == pytest.approx(0.0, abs=1e-6)
    assert feat[-1] == pytest.approx(0.3, abs=1e-6)
    assert feat.min() == pytest.approx(-0.5, abs=1e-6)
    assert obs[obs_mod.INDEX["root_height"]] == pytest.approx(
        env.root_z[0] + biped.PELVIS_Z0, abs=1e-5)


def test_ground_heights_of_each_row_and_of_one_shared_profile():
    # three rows with different profiles, sampled beyond both ends of the grid as well
    # (the far edge is approached to within 1e-6 of a cell, hence the tolerance)
    rng = np.random.default_rng(3)
    k = 40
    heights = rng.uniform(-1.0, 1.0, (3, k))
    xs = np.array([[-5.0, 0.0, 0.05, 1.3], [0.77, 1.9, 3.8, 9.0], [2.2, 2.25, -0.1, 0.1]])
    got = obs_mod.ground_heights(heights, 0.0, 0.1, xs)
    grid = np.arange(k) * 0.1
    for r in range(3):
        np.testing.assert_allclose(got[r], np.interp(xs[r], grid, heights[r]), atol=1e-5)
    # a broadcast view of one profile (strides 0 across rows) is the same profile per row
    shared = np.broadcast_to(heights[1], (3, k))
    np.testing.assert_array_equal(obs_mod.ground_heights(shared, 0.0, 0.1, xs),
                                  obs_mod.ground_heights(np.repeat(heights[1:2], 3, 0), 0.0,
                                                         0.1, xs))


def test_values_are_clipped_into_their_bounds():
    env = VecBiped(1, "flat", seed=0)
    env.heights[0] = np.where(terrain_mod.GRID > 1.0, 10.0, 0.0)  # a 10 m wall ahead
    obs = env.observe()[0]
    feat = obs[obs_mod.SLICES["terrain"]]
    assert feat.max() == pytest.approx(obs_mod.HIGH[obs_mod.SLICES["terrain"]].max())
