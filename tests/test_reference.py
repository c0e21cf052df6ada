"""Tests of plaid_cli.sim.reference: the TerrainRLSim loader, the authored walk, the character."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from plaid_cli.errors import ConfigError
from plaid_cli.sim import biped
from plaid_cli.sim.reference import Clip, ReferenceCharacter, load_terrainrl_clip, walk_clip

REFERENCE_DIR = Path(__file__).resolve().parents[2] / "shared" / "reference" / "terrainrlsim"
WALK_FILE = REFERENCE_DIR / "biped2D_full_walk.txt"


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return biped.load_model()


def _fk(
    model: mujoco.MjModel, joints: np.ndarray, root_z: float, pitch: float
) -> mujoco.MjData:
    """Independent forward kinematics of one pose, root at x = 0 and pelvis height root_z."""
    data = mujoco.MjData(model)
    data.qpos[model.joint("rootx").qposadr[0]] = 0.0
    # the slide joint is an offset from the torso body's default height in the MJCF
    data.qpos[model.joint("rootz").qposadr[0]] = root_z - model.body("torso").pos[2]
    data.qpos[model.joint("rooty").qposadr[0]] = pitch
    for name, q in zip(biped.JOINTS, joints):
        data.qpos[model.joint(name).qposadr[0]] = q
    mujoco.mj_kinematics(model, data)
    return data


def _lowest(model: mujoco.MjModel, data: mujoco.MjData, geom: str) -> float:
    """Lowest world z over the 8 corners of a box geom."""
    g = model.geom(geom).id
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    local = signs * model.geom_size[g]
    corners = data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T
    return float(corners[:, 2].min())


def _feet_lowest(model: mujoco.MjModel, clip: Clip, t: np.ndarray) -> np.ndarray:
    s = clip.sample(t)
    out = np.empty((len(t), 2))
    for k in range(len(t)):
        data = _fk(model, s.joints[k], s.root_z[k], s.root_pitch[k])
        out[k] = [_lowest(model, data, g) for g in biped.FEET]
    return out


# --------------------------------------------------------------------------- loader


@pytest.fixture(scope="module")
def file_clip() -> Clip:
    if not WALK_FILE.is_file():
        pytest.skip(f"reference data not present: {WALK_FILE}")
    return load_terrainrl_clip(WALK_FILE)


def test_loader_reads_the_terrainrl_walk(file_clip: Clip) -> None:
    rows = json.loads(WALK_FILE.read_text())["Frames"]
    assert file_clip.loop is True
    assert file_clip.joints.shape == (len(rows), 11)
    assert file_clip.duration == pytest.approx(1.0)
    assert file_clip.forward_speed == pytest.approx(1.53532, abs=1e-4)
    np.testing.assert_allclose(file_clip.joints[0], rows[0][8:])
    assert file_clip.root_x[0] == rows[0][1]
    assert file_clip.root_z[0] == rows[0][2]
    np.testing.assert_allclose(file_clip.root_pitch, 0.0)
    s = file_clip.sample(np.array([0.0, 0.3]))
    np.testing.assert_allclose(s.joints[0], rows[0][8:], atol=1e-12)
    np.testing.assert_allclose(s.joints[1], rows[3][8:], atol=1e-12)  # frame 3 at t = 0.3


def test_loader_loop_is_seamless(file_clip: Clip) -> None:
    T = file_clip.duration
    eps = 1e-7
    before = file_clip.sample(np.array([T - eps]))
    after = file_clip.sample(np.array([T + eps]))
    np.testing.assert_allclose(before.joints, after.joints, atol=1e-5)
    np.testing.assert_allclose(before.joint_vel, after.joint_vel, atol=1e-4)
    np.testing.assert_allclose(before.root_vx, after.root_vx, atol=1e-4)
    assert file_clip.sample(T).root_x == pytest.approx(file_clip.root_x[0] + 1.53532)


def _frame(duration: float = 0.1, x: float = 0.0) -> list[float]:
    return [duration, x, 0.75, 0.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * 11


def _doc(loop: object, frames: list[list[object]]) -> str:
    return json.dumps({"Loop": loop, "Frames": frames})


def _with(row: list[float], index: int, value: object) -> list[object]:
    out: list[object] = list(row)
    out[index] = value
    return out


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("bad_json.txt", '{"Loop": true, "Frames": [[0.1, ', "not valid JSON"),
        ("no_frames.txt", json.dumps({"Loop": True}), '"Frames"'),
        ("no_loop.txt", json.dumps({"Frames": [_frame(), _frame()]}), '"Loop"'),
        ("not_object.txt", json.dumps([1, 2]), "object"),
        ("one_frame.txt", _doc(True, [_frame()]), "at least 2"),
        ("short_row.txt", _doc(True, [_frame(), _frame()[:-1]]), "frame 1"),
        ("nan.txt", _doc(True, [_frame(), _with(_frame(), 5, math.nan)]), "frame 1"),
        ("zero_dt.txt", _doc(True, [_frame(), _frame(0.0), _frame()]), "frame 1"),
        ("negative_dt.txt", _doc(False, [_frame(-0.1), _frame()]), "frame 0"),
        ("text_value.txt", _doc(True, [_frame(), _with(_frame(), 9, "a")]), "frame 1"),
        ("bad_loop.txt", _doc(3, [_frame(), _frame()]), '"Loop"'),
    ],
)
def test_loader_rejects_malformed_files(
    tmp_path: Path, name: str, content: str, needle: str
) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        load_terrainrl_clip(path)
    message = str(info.value)
    assert name in message
    assert needle in message
    assert "\n" not in message


def test_loader_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="absent.txt"):
        load_terrainrl_clip(tmp_path / "absent.txt")


def test_non_looping_clip_clamps(tmp_path: Path) -> None:
    path = tmp_path / "once.txt"
    path.write_text(_doc(False, [_frame(0.2, 0.0), _frame(0.2, 0.4), _frame(0.0, 0.6)]))
    clip = load_terrainrl_clip(path)
    assert clip.duration == pytest.approx(0.4)
    np.testing.assert_allclose(clip.phase(np.array([-1.0, 0.2, 9.0])), [0.0, 0.5, 1.0])
    s = clip.sample(np.array([-1.0, 0.2, 9.0]))
    np.testing.assert_allclose(s.root_x, [0.0, 0.4, 0.6])
    assert s.root_vx[0] == 0.0 and s.root_vx[2] == 0.0 and s.root_vx[1] > 0.0


# --------------------------------------------------------------------------- authored walk


@pytest.fixture(scope="module")
def walk() -> Clip:
    return walk_clip()


def test_walk_timing_and_speed(walk: Clip) -> None:
    assert walk.loop
    assert walk.duration == pytest.approx(1.0)
    assert 0.9 <= walk.forward_speed <= 1.1
    assert walk_clip() is walk  # cached


def test_phase_is_vectorised_and_in_range(walk: Clip) -> None:
    t = np.array([-1e-17, -0.25, 0.0, 0.5, 1.0, 2.75])
    p = walk.phase(t)
    assert p.shape == t.shape
    assert np.all((p >= 0.0) & (p < 1.0))
    np.testing.assert_allclose(p, [0.0, 0.75, 0.0, 0.5, 0.0, 0.75], atol=1e-12)
    assert isinstance(walk.phase(0.3), float)


def test_walk_loops_seamlessly(walk: Clip) -> None:
    t = np.random.default_rng(0).uniform(0.0, 1.0, 64)
    a, b, c = walk.sample(t), walk.sample(t + walk.duration), walk.sample(t + 3 * walk.duration)
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-9)
    np.testing.assert_allclose(a.joint_vel, c.joint_vel, atol=1e-9)
    np.testing.assert_allclose(a.root_z, b.root_z, atol=1e-9)
    np.testing.assert_allclose(b.root_x - a.root_x, walk.advance, atol=1e-9)
    np.testing.assert_allclose(c.root_x - a.root_x, 3 * walk.advance, atol=1e-9)
    assert walk.advance == pytest.approx(walk.forward_speed * walk.duration)
    assert a.joints.shape == (64, 11) and a.root_x.shape == (64,)


@pytest.mark.parametrize("which", ["walk", "file"])
def test_velocities_are_derivatives(request: pytest.FixtureRequest, which: str) -> None:
    clip = request.getfixturevalue("walk" if which == "walk" else "file_clip")
    # include points at and around the loop seam
    t = np.random.default_rng(1).uniform(-1.0, 2.0, 50)
    t = np.concatenate([t, [0.0, 1.0 - 1e-4, 1e-4]])
    h = 1e-6
    s, plus, minus = clip.sample(t), clip.sample(t + h), clip.sample(t - h)
    np.testing.assert_allclose(s.joint_vel, (plus.joints - minus.joints) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(s.root_vx, (plus.root_x - minus.root_x) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(s.root_vz, (plus.root_z - minus.root_z) / (2 * h), atol=1e-4)
    d_pitch = (plus.root_pitch - minus.root_pitch) / (2 * h)
    np.testing.assert_allclose(s.root_vpitch, d_pitch, atol=1e-4)
    assert np.abs(s.joint_vel).max() > 0.5  # the clip does move


def test_left_leg_is_right_leg_half_a_cycle_later(walk: Clip) -> None:
    t = np.linspace(0.0, 1.0, 97)
    now, later = walk.sample(t), walk.sample(t + 0.5 * walk.duration)
    np.testing.assert_allclose(now.joints[:, 3:6], later.joints[:, 0:3], atol=1e-9)  # legs
    np.testing.assert_allclose(now.joints[:, 8:10], later.joints[:, 6:8], atol=1e-9)  # arms
    np.testing.assert_allclose(now.joints[:, 10], 0.0)
    np.testing.assert_allclose(now.root_pitch, 0.0)


def test_walk_resembles_human_gait(walk: Clip) -> None:
    phase = np.linspace(0.0, 1.0, 201)[:-1]
    j = walk.sample(phase * walk.duration).joints
    hip, knee, ankle, shoulder = j[:, 0], j[:, 1], j[:, 2], j[:, 6]
    assert 0.35 <= hip[0] <= 0.5 and -0.3 <= hip.min() <= -0.12
    assert 0.65 <= phase[np.argmin(knee)] <= 0.75 and -1.2 <= knee.min() <= -1.0
    stance = phase < 0.45
    assert knee[stance].max() > -0.15 and knee[stance].min() > -0.4
    assert np.abs(ankle).max() <= 0.25 and ankle[(phase > 0.55) & (phase < 0.65)].min() < -0.15
    # right arm back while the right leg is forward, and vice versa
    assert shoulder[0] < -0.25 and shoulder[100] > 0.25
    assert np.all((j[:, 7] > 0.15) & (j[:, 7] < 0.45))


def test_walk_joints_within_limits(walk: Clip) -> None:
    j = walk.sample(np.linspace(0.0, 1.0, 1001)).joints
    assert np.all(j >= biped.JOINT_LOW) and np.all(j <= biped.JOINT_HIGH)


def test_stance_foot_on_the_ground_and_swing_clears(model: mujoco.MjModel, walk: Clip) -> None:
    phase = np.linspace(0.0, 1.0, 241)[:-1]
    low = _feet_lowest(model, walk, phase * walk.duration)
    np.testing.assert_allclose(low.min(axis=1), 0.0, atol=0.005)
    assert low.min() > -0.005  # never into the ground
    # mid-swing of the right foot (toe-off ~55 %, heel strike at 100 %), then of the left
    right_swing = (phase > 0.62) & (phase < 0.92)
    assert low[right_swing, 0].min() >= 0.01
    left_swing = ((phase + 0.5) % 1.0 > 0.62) & ((phase + 0.5) % 1.0 < 0.92)
    assert low[left_swing, 1].min() >= 0.01


def test_flat_stance_foot_does_not_slide(model: mujoco.MjModel, walk: Clip) -> None:
    # 15-40 % is the flat-foot part of stance: the ankle's world x should stay put
    t = np.linspace(0.15, 0.40, 11)
    s = walk.sample(t)
    foot = model.body("foot_r").id
    ankle_x = [
        _fk(model, s.joints[k], s.root_z[k], s.root_pitch[k]).xpos[foot, 0] + s.root_x[k]
        for k in range(len(t))
    ]
    assert np.ptp(ankle_x) < 0.02


# --------------------------------------------------------------------------- character


@pytest.fixture(scope="module")
def character(model: mujoco.MjModel, walk: Clip) -> ReferenceCharacter:
    return ReferenceCharacter(walk, model)


def test_character_matches_direct_fk(
    model: mujoco.MjModel, walk: Clip, character: ReferenceCharacter
) -> None:
    phase = np.random.default_rng(2).uniform(0.0, 1.0, 20)
    got = character.at(phase)
    assert got["body_pos"].shape == (20, 12, 2)
    assert got["end_effector"].shape == (20, 2, 2)
    s = walk.sample(phase * walk.duration)
    body = [model.body(b).id for b in biped.BODIES]
    feet = [model.body(b).id for b in biped.FEET]
    mass = model.body_mass[body]
    for k in range(len(phase)):
        data = _fk(model, s.joints[k], s.root_z[k], s.root_pitch[k])
        root = np.array([0.0, s.root_z[k]])
        bodies = data.xpos[body][:, [0, 2]] - root
        np.testing.assert_allclose(got["body_pos"][k], bodies, atol=0.01)
        ends = data.xpos[feet][:, [0, 2]] - root
        np.testing.assert_allclose(got["end_effector"][k], ends, atol=0.01)
        com = mass @ data.xipos[body][:, [0, 2]] / mass.sum() - root
        np.testing.assert_allclose(got["com"][k], com, atol=0.01)
    np.testing.assert_allclose(got["root_z"], s.root_z, atol=0.002)


def test_character_com_velocity(
    model: mujoco.MjModel, walk: Clip, character: ReferenceCharacter
) -> None:
    phase = np.array([0.1, 0.37, 0.8])
    h = 1e-4
    body = [model.body(b).id for b in biped.BODIES]
    mass = model.body_mass[body]

    def world_com(t: float) -> np.ndarray:
        s = walk.sample(np.array([t]))
        data = _fk(model, s.joints[0], s.root_z[0], s.root_pitch[0])
        return mass @ data.xipos[body][:, [0, 2]] / mass.sum() + [s.root_x[0], 0.0]

    expected = np.array([(world_com(p + h) - world_com(p - h)) / (2 * h) for p in phase])
    got = character.at(phase)["com_vel"]
    np.testing.assert_allclose(got, expected, atol=0.05)
    assert got[:, 0].mean() == pytest.approx(walk.forward_speed, abs=0.2)


def test_character_wraps_phase(character: ReferenceCharacter) -> None:
    a = character.at(np.array([0.25, 0.999999]))
    b = character.at(np.array([1.25, -1e-6]))
    for key in a:
        np.testing.assert_allclose(a[key], b[key], atol=1e-4)


@pytest.mark.parametrize("keys", [None, ("joints", "root_pitch"), ("end_effector", "root_z")])
@pytest.mark.parametrize("phase", [0.3, np.array([0.0, 0.4999, 0.77]), np.full((2, 3), 0.61)])
def test_character_at_interpolates_each_table(character: ReferenceCharacter, keys, phase) -> None:
    """``at`` gathers all keys in one go; each result equals that table's own linear
    interpolation between its two grid neighbours, to the bit, with the phase's shape."""
    got = character.at(phase, keys)
    assert set(got) == set(keys or character.tables)
    p = np.asarray(phase, dtype=np.float64)
    x = np.mod(p, 1.0) * character.grid
    i0 = np.floor(x).astype(np.int64) % character.grid
    i1 = (i0 + 1) % character.grid
    w = x - np.floor(x)
    for key, value in got.items():
        table = character.tables[key]
        wk = w.reshape(w.shape + (1,) * (table.ndim - 1))
        expected = (1.0 - wk) * table[i0] + wk * table[i1]
        assert value.shape == p.shape + table.shape[1:]
        np.testing.assert_array_equal(value, expected)


def test_sampling_one_time_leaves_the_clip_as_it_was(walk: Clip) -> None:
    # a 0-d time takes the scalar path of the curve's segment lookup; the clip's own
    # knot tables must not be scaled in place by it
    first = walk.sample(np.array(0.3))
    again = walk.sample(np.array(0.3))
    many = walk.sample(np.linspace(0.0, walk.duration, 7))
    np.testing.assert_array_equal(first.joints, again.joints)
    np.testing.assert_array_equal(first.joint_vel, again.joint_vel)
    np.testing.assert_array_equal(walk.sample(np.linspace(0.0, walk.duration, 7)).joint_vel,
                                  many.joint_vel)
