"""The Pillow side-view renderer and animation writer (plaid_cli.sim.render)."""

from __future__ import annotations

import sys

import mujoco
import numpy as np
import pytest
from PIL import Image

from plaid_cli.errors import PlaidError
from plaid_cli.sim.biped import PELVIS_Z0, load_model
from plaid_cli.sim.render import SideViewRenderer, save_animation

W, H = 640, 360
#: a colour no other part of the picture has, so finding it proves the torso is drawn there
TORSO_RGB = (0.85, 0.2, 0.2)
TERRAIN_X = np.linspace(-5.0, 155.0, 3201)
FLAT = np.zeros_like(TERRAIN_X)
FOCUS = (0.0, PELVIS_Z0)


def close(pixel: np.ndarray, rgb: tuple[int, ...], tol: int = 4) -> bool:
    return bool(np.all(np.abs(pixel.astype(int) - np.asarray(rgb[:3])) <= tol))


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    m = load_model()
    m.geom_rgba[m.geom("torso").id, :3] = TORSO_RGB
    return m


@pytest.fixture(scope="module")
def renderer(model: mujoco.MjModel) -> SideViewRenderer:
    return SideViewRenderer(model, width=W, height=H, span=5.0)


@pytest.fixture(scope="module")
def pose(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Default pose with the near (right) arm swung forward: in the default pose the arm
    hangs over the torso's middle, and this test needs the torso's centre visible."""
    data = mujoco.MjData(model)
    data.qpos[model.joint("shoulder_r").qposadr[0]] = 1.5
    mujoco.mj_kinematics(model, data)
    assert data.xpos[model.body("torso").id, 2] == pytest.approx(PELVIS_Z0)
    return data.geom_xpos.copy(), data.geom_xmat.copy()


def pixel_at(img: np.ndarray, r: SideViewRenderer, x: float, z: float, focus=FOCUS) -> np.ndarray:
    col, row = r.to_pixel(x, z, focus)
    return img[int(row), int(col)]


def render(r: SideViewRenderer, pose, terrain_z=FLAT, focus=FOCUS, **kw) -> np.ndarray:
    return r.frame(pose[0], pose[1], TERRAIN_X, terrain_z, focus=focus, **kw)


def test_draw_order_and_colours_come_from_the_model(renderer, model):
    names = renderer.geom_names
    assert "terrain" not in names
    assert sorted(names) == sorted(
        model.geom(i).name for i in range(model.ngeom) if model.geom(i).name != "terrain"
    )
    # far (left) limbs first, then torso and head, then near (right) limbs
    sides = ["l" if n.endswith("_l") else "r" if n.endswith("_r") else "c" for n in names]
    assert sides == sorted(sides, key="lcr".index)
    assert set(names[sides.index("c") : sides.index("r")]) == {"torso", "head"}
    k = names.index("torso")
    assert renderer.colours[k] == tuple(round(c * 255) for c in TORSO_RGB)
    # the far side is shaded darker than the model colour
    thigh_l = names.index("thigh_l")
    model_rgb = model.geom_rgba[model.geom("thigh_l").id, :3] * 255
    assert all(c < m for c, m in zip(renderer.colours[thigh_l], model_rgb))
    torso_size = model.geom_size[model.geom("torso").id, [0, 2]]
    np.testing.assert_allclose(renderer.half_sizes[k], torso_size)


def test_to_pixel_maps_focus_to_centre_and_keeps_aspect(renderer):
    assert renderer.to_pixel(*FOCUS, FOCUS) == (W / 2, H / 2)
    col, row = renderer.to_pixel(FOCUS[0] + 1.0, FOCUS[1] + 1.0, FOCUS)
    assert col - W / 2 == pytest.approx(W / 5.0)  # 5 m across the width
    assert H / 2 - row == pytest.approx(W / 5.0)  # z up, same scale


def test_flat_frame_torso_ground_and_sky(renderer, model, pose):
    img = render(renderer, pose)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8

    torso = pose[0][model.geom("torso").id]
    torso_colour = renderer.colours[renderer.geom_names.index("torso")]
    assert close(pixel_at(img, renderer, torso[0], torso[2]), torso_colour)

    ground = pixel_at(img, renderer, 0.5, -0.3)  # between ticks, well below the surface
    assert close(ground, renderer.ground_colour)
    assert close(pixel_at(img, renderer, -1.5, -0.5), renderer.ground_colour)

    sky = pixel_at(img, renderer, -1.5, 1.3)
    assert np.abs(sky.astype(int) - renderer.ground_colour).sum() > 100
    assert sky[2] > sky[0]  # blue-ish
    # the sky is a gradient: darker at the top than near the horizon
    assert img[2, 5].astype(int).sum() < img[int(renderer.to_pixel(0, 0.1, FOCUS)[1]), 5].sum()


def test_step_at_focus_changes_only_the_step_region(renderer, pose):
    flat = render(renderer, pose)
    step_z = np.where(TERRAIN_X >= 0.5, 0.3, 0.0)
    step = render(renderer, pose, terrain_z=step_z)

    changed = np.abs(flat.astype(int) - step.astype(int)).max(axis=2) > 8
    rows, cols = np.nonzero(changed)
    assert cols.size > 1000
    # the profile rises over one sample interval before x = 0.5
    ramp_start = TERRAIN_X[np.searchsorted(TERRAIN_X, 0.5) - 1]
    step_col, _ = renderer.to_pixel(ramp_start, 0.0, FOCUS)
    _, top_row = renderer.to_pixel(0.0, 0.3, FOCUS)
    assert cols.min() >= step_col - 4  # nothing left of the step moved
    assert rows.min() >= top_row - 4  # nor anything above the new surface
    assert close(pixel_at(step, renderer, 1.5, 0.15), renderer.ground_colour)
    assert not close(pixel_at(flat, renderer, 1.5, 0.15), renderer.ground_colour, tol=40)


def test_gap_shows_no_ground(renderer, pose):
    gap_z = np.where((TERRAIN_X > 0.6) & (TERRAIN_X < 1.4), -3.0, 0.0)
    img = render(renderer, pose, terrain_z=gap_z)
    inside = pixel_at(img, renderer, 1.0, -0.3)
    assert np.abs(inside.astype(int) - renderer.ground_colour).sum() > 100
    assert close(pixel_at(img, renderer, 1.7, -0.3), renderer.ground_colour)


def tick_columns(img: np.ndarray, r: SideViewRenderer, focus) -> np.ndarray:
    """Centres of the bright tick marks just under a flat surface at z = 0."""
    _, row = r.to_pixel(0.0, 0.0, focus)
    line = img[int(row) + 5].astype(int).sum(axis=1)
    ground = sum(r.ground_colour)
    bright = line > ground + 150
    cols = np.nonzero(bright)[0]
    groups = np.split(cols, np.nonzero(np.diff(cols) > 1)[0] + 1)
    return np.array([g.mean() + 0.5 for g in groups if g.size])


def test_ticks_every_metre_move_with_the_focus(renderer, pose):
    a_focus, b_focus = (0.0, PELVIS_Z0), (0.25, PELVIS_Z0)
    a = tick_columns(render(renderer, pose, focus=a_focus), renderer, a_focus)
    b = tick_columns(render(renderer, pose, focus=b_focus), renderer, b_focus)
    metres = np.arange(-2, 3)
    expect_a = np.array([renderer.to_pixel(m, 0.0, a_focus)[0] for m in metres])
    expect_b = np.array([renderer.to_pixel(m, 0.0, b_focus)[0] for m in metres])
    assert a.shape == expect_a.shape and b.shape == expect_b.shape
    np.testing.assert_allclose(a, expect_a, atol=1.5)
    np.testing.assert_allclose(b, expect_b, atol=1.5)
    assert np.all(np.abs(a - b) > 0.2 * renderer.scale)


def test_whole_metre_move_relabels_the_ticks(renderer, pose):
    # ticks land on the same columns after exactly 1 m; their distance labels must change
    a = render(renderer, pose, focus=(0.0, PELVIS_Z0))
    b = render(renderer, pose, focus=(1.0, PELVIS_Z0))
    _, row = renderer.to_pixel(0.0, 0.0, FOCUS)
    below = slice(int(row) + 12, int(row) + 30)
    assert np.abs(a[below].astype(int) - b[below].astype(int)).max() > 60


def test_ghost_is_drawn_as_a_translucent_outline(renderer, model, pose):
    plain = render(renderer, pose)
    g_pos = pose[0].copy()
    g_pos[:, 0] += 1.0  # the reference pose, one metre ahead
    ghosted = render(renderer, pose, ghost=(g_pos, pose[1]))
    changed = np.abs(plain.astype(int) - ghosted.astype(int)).max(axis=2) > 8
    rows, cols = np.nonzero(changed)
    assert cols.size > 200
    lo, _ = renderer.to_pixel(1.0 - 0.15, 0.0, FOCUS)
    hi, _ = renderer.to_pixel(1.0 + 0.75, 0.0, FOCUS)
    assert lo <= cols.min() and cols.max() <= hi
    # an outline: the ghost torso's centre still shows the sky behind it
    torso = g_pos[model.geom("torso").id]
    behind = pixel_at(plain, renderer, torso[0], torso[2])
    assert close(pixel_at(ghosted, renderer, torso[0], torso[2]), behind, tol=2)
    # translucent: no changed pixel takes the pure outline colour
    assert not np.any(np.all(ghosted[changed] == (255, 170, 40), axis=1))


def test_text_overlay_is_top_left(renderer, pose):
    plain = render(renderer, pose)
    texted = render(renderer, pose, text="t=1.23s  v=0.98 m/s")
    changed = np.abs(plain.astype(int) - texted.astype(int)).max(axis=2) > 8
    rows, cols = np.nonzero(changed)
    assert cols.size > 50
    assert rows.max() < 40 and cols.max() < W // 2


def test_frame_rejects_wrong_shapes(renderer, pose):
    with pytest.raises(ValueError, match="geom_xpos"):
        renderer.frame(pose[0][:3], pose[1], TERRAIN_X, FLAT, focus=FOCUS)
    with pytest.raises(ValueError, match="terrain"):
        renderer.frame(pose[0], pose[1], TERRAIN_X, FLAT[:-1], focus=FOCUS)


@pytest.fixture(scope="module")
def clip(renderer, pose) -> list[np.ndarray]:
    return [render(renderer, pose, focus=(0.1 * k, PELVIS_Z0)) for k in range(6)]


def test_save_gif(tmp_path, clip):
    path = tmp_path / "a" / "b" / "clip.gif"
    out = save_animation(clip, path, fps=30.0)
    assert out == path and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["clip.gif"]  # no temp file left
    with Image.open(path) as gif:
        assert gif.n_frames == len(clip)
        assert gif.size == (W, H)
        assert gif.info["loop"] == 0
        gif.seek(3)
        # the palette keeps the picture: mean error against the source frame is small
        err = np.abs(np.asarray(gif.convert("RGB"), dtype=int) - clip[3].astype(int)).mean()
        assert err < 3.0


def test_save_gif_stride_keeps_real_time(tmp_path, clip):
    path = save_animation(clip, tmp_path / "sub.gif", fps=30.0, stride=2)
    with Image.open(path) as gif:
        assert gif.n_frames == 3
        assert gif.info["duration"] == pytest.approx(1000 * 2 / 30, abs=10)


def test_unknown_suffix_is_a_plaid_error(tmp_path, clip):
    path = tmp_path / "clip.avi"
    with pytest.raises(PlaidError) as err:
        save_animation(clip, path)
    assert str(path) in str(err.value) and ".gif" in str(err.value)
    assert not path.exists()


def test_mp4_without_ffmpeg_is_a_plaid_error(tmp_path, clip, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import now fails
    with pytest.raises(PlaidError, match=r"imageio\[ffmpeg\]"):
        save_animation(clip, tmp_path / "clip.mp4")
    assert list(tmp_path.iterdir()) == []  # the temp file was cleaned up


def test_bad_frames_are_plaid_errors(tmp_path, clip):
    with pytest.raises(PlaidError, match="no frames"):
        save_animation([], tmp_path / "x.gif")
    with pytest.raises(PlaidError, match="frame 1"):
        save_animation([clip[0], clip[1][:10]], tmp_path / "x.gif")
