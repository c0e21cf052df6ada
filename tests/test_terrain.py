"""Tests of plaid_cli.sim.terrain: layouts against the paper's ranges, the hfield, errors."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from annotated_types import Ge, Le
from hypothesis import given, settings
from hypothesis import strategies as st

from plaid_cli.errors import ConfigError, PlaidError
from plaid_cli.sim import biped
from plaid_cli.sim import terrain as T

KINDS = list(T.TERRAINS)
SEEDS = range(20)
DX = T.DX


def gen(kind: str, seed: int, params: Any = None) -> T.Terrain:
    return T.generate(kind, params, np.random.default_rng(seed))


def after_start(t: T.Terrain) -> tuple[np.ndarray, np.ndarray]:
    """(x, heights) of the grid points past the start zone."""
    m = T.GRID >= T.START_FLAT
    return T.GRID[m], t.heights[m]


# --------------------------------------------------------------------------------------
# common properties of every kind
# --------------------------------------------------------------------------------------
def test_grid_constants() -> None:
    assert T.GRID.shape == (T.NCOL,)
    assert T.GRID[0] == T.X_MIN and T.GRID[-1] == T.X_MAX
    assert math.isclose(DX, 0.05)
    assert np.allclose(np.diff(T.GRID), DX)
    assert set(T.TERRAINS) == {"flat", "incline", "steps", "slopes", "gaps", "mixed"}


@pytest.mark.parametrize("kind", KINDS)
def test_deterministic_per_seed(kind: str) -> None:
    a, b = gen(kind, 7), gen(kind, 7)
    assert np.array_equal(a.heights, b.heights)
    c = gen(kind, 8)
    if kind == "flat":
        assert np.array_equal(a.heights, c.heights)
    else:
        assert not np.array_equal(a.heights, c.heights)


@pytest.mark.parametrize("kind", KINDS)
def test_common_invariants(kind: str) -> None:
    for seed in SEEDS:
        t = gen(kind, seed)
        assert t.kind == kind
        assert t.heights.shape == (T.NCOL,) and t.heights.dtype == np.float64
        assert np.all(np.isfinite(t.heights))
        assert np.all(t.heights[T.GRID <= T.START_FLAT] == 0.0), "start zone must be flat at 0"
        assert np.ptp(t.heights) <= T.MAX_SPAN
        data, geom_z = t.hfield()
        assert data.dtype == np.float32 and data.shape == (2 * T.NCOL,)
        assert np.array_equal(data[: T.NCOL], data[T.NCOL :])
        assert data.min() >= 0.0 and data.max() <= 1.0
        assert geom_z < t.heights.min()
        np.testing.assert_allclose(data[: T.NCOL] * T.ELEVATION + geom_z, t.heights, atol=1e-4)


def test_flat_is_flat() -> None:
    assert np.all(gen("flat", 3).heights == 0.0)


def test_defaults_fit_worst_case_incline() -> None:
    t = T.generate(
        "incline", T.make_params("incline", {"angle_min_deg": 25.0}), np.random.default_rng(0)
    )
    assert t.heights.max() == pytest.approx(math.tan(math.radians(25)) * (T.X_MAX - T.START_FLAT))
    t.hfield()  # fits: no error


def test_hfield_rejects_too_tall_custom_terrain() -> None:
    with pytest.raises(PlaidError, match="spans"):
        T.Terrain("custom", np.linspace(0.0, 100.0, T.NCOL)).hfield()


def test_terrain_rejects_bad_heights() -> None:
    with pytest.raises(PlaidError):
        T.Terrain("custom", np.zeros(10))
    with pytest.raises(PlaidError):
        T.Terrain("custom", np.full(T.NCOL, np.nan))


def test_steep_incline_levels_off_and_fits() -> None:
    t = T.generate(
        "incline",
        T.make_params("incline", {"angle_min_deg": 35, "angle_max_deg": 35}),
        np.random.default_rng(0),
    )
    assert np.ptp(t.heights) <= T.MAX_SPAN
    assert t.heights[-1] == t.heights[-2]  # plateau at the end
    t.hfield()


# --------------------------------------------------------------------------------------
# layouts against the paper's ranges
# --------------------------------------------------------------------------------------
def test_incline_angle_in_range() -> None:
    angles = []
    for seed in SEEDS:
        x, h = after_start(gen("incline", seed))
        slope = np.diff(h) / np.diff(x)
        assert np.allclose(slope, slope[0]), "one constant slant per episode"
        angles.append(math.degrees(math.atan(slope[0])))
    assert all(20.0 - 1e-9 <= a <= 25.0 + 1e-9 for a in angles)
    assert np.ptp(angles) > 1.0  # drawn anew per episode


def test_incline_downhill() -> None:
    p = T.make_params("incline", {"angle_min_deg": -10, "angle_max_deg": -5})
    t = T.generate("incline", p, np.random.default_rng(1))
    assert t.heights[-1] < -5.0


def test_steps_rises_and_treads() -> None:
    for seed in SEEDS:
        x, h = after_start(gen("steps", seed))
        d = np.diff(h)
        i = np.flatnonzero(np.abs(d) > 1e-12)
        assert len(i) > 90  # ~153 m / 1.25 m
        rises = d[i]
        assert np.all((rises >= 0.05 - 1e-12) & (rises <= 0.15 + 1e-12))
        edges = x[i]  # the cell holding each edge starts here: within one grid cell
        treads = np.diff(np.concatenate(([T.START_FLAT], edges)))
        assert np.all((treads >= 1.0 - DX - 1e-9) & (treads <= 1.5 + DX + 1e-9)), treads


def test_steps_down_prob() -> None:
    t = T.generate("steps", T.make_params("steps", {"down_prob": 1.0}), np.random.default_rng(0))
    d = np.diff(t.heights)
    assert d.max() <= 0.0 and d.min() < -0.04


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges where mask is true."""
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def test_gaps_widths_depths_spacing() -> None:
    for seed in SEEDS:
        t = gen("gaps", seed)
        h = t.heights
        assert h.max() == 0.0
        gaps = runs(h < 0)
        assert len(gaps) > 50  # ~153 m / 2.5 m
        prev_end = T.START_FLAT - DX / 2  # the course starts with flat ground
        for i0, i1 in gaps:
            width = (i1 - i0 + 1) * DX
            assert 0.25 - DX <= width <= 0.30 + DX
            depth = -h[i0 : i1 + 1]
            assert np.all(depth == depth[0]), "flat bottom"
            assert 0.85 <= depth[0] <= 0.9
            spacing = T.GRID[i0] - DX / 2 - prev_end
            assert 2.0 - DX <= spacing <= 2.5 + DX, spacing
            prev_end = T.GRID[i1] + DX / 2


def test_slopes_bounded_and_change_every_segment() -> None:
    tmax = math.tan(math.radians(20.0))
    for seed in SEEDS:
        x, h = after_start(gen("slopes", seed))
        slope = np.diff(h) / DX
        assert np.abs(slope).max() <= tmax + 1e-9
        kink = np.abs(np.diff(slope))  # kink[j] is at x[j + 1]
        at = np.round((x[1:-1] - T.START_FLAT) / DX).astype(int)
        on_knot = at % 2 == 0  # 0.1 m segments = every second grid point
        assert kink[~on_knot].max() < 1e-9, "the slope changes only every 0.1 m"
        assert np.mean(kink[on_knot] > 1e-6) > 0.5
        assert np.abs(slope).max() > 0.9 * tmax  # the walk uses its range


def test_slopes_continuous() -> None:
    h = gen("slopes", 0).heights
    assert np.abs(np.diff(h)).max() <= DX * math.tan(math.radians(20)) + 1e-9


def test_mixed_sections() -> None:
    seen: set[str] = set()
    for seed in SEEDS:
        t = gen("mixed", seed)
        sec = t.sections
        assert sec[0][0] == T.START_FLAT and sec[-1][1] == T.X_MAX
        assert all(a[1] == b[0] for a, b in zip(sec, sec[1:])), "contiguous"
        assert all(4.0 - 1e-9 <= e - s <= 8.0 + 1e-9 for s, e, _ in sec[:-1])
        kinds = {k for _, _, k in sec}
        assert len(kinds) >= 3
        seen |= kinds
        # joined continuously: every section starts at the height where the last one ended
        # (sections begin with flat ground or a slope, so the cell across a boundary cannot
        # jump, unless the previous section's last step edge lies in that cell)
        d = np.abs(np.diff(t.heights))
        assert d.max() <= 0.9 + 1e-9
        for (_, _, before), (s, _, _) in zip(sec, sec[1:]):
            i = int(np.searchsorted(T.GRID, s, side="right"))  # first grid point past s
            smooth = d[i - 1] <= DX * math.tan(math.radians(25)) + 1e-9  # incline's max
            step = before == "steps" and 0.05 - 1e-9 <= d[i - 1] <= 0.15 + 1e-9
            assert smooth or step, (s, before, d[i - 1])
    assert seen == {"flat", "incline", "steps", "slopes", "gaps"}


def test_mixed_has_gap_dips_and_restricted_kinds() -> None:
    t = T.generate("mixed", T.make_params("mixed", {"kinds": ["gaps"]}), np.random.default_rng(0))
    assert {k for _, _, k in t.sections} == {"gaps"}
    assert t.heights.max() == 0.0 and t.heights.min() < -0.8
    t = T.generate(
        "mixed", T.make_params("mixed", {"kinds": ["incline"]}), np.random.default_rng(0)
    )
    # incline sections are the incline task's own: 20-25 degrees uphill (paper, section 5)
    x, h = after_start(t)
    rising = np.diff(h)[: int(np.argmax(np.diff(h) == 0)) or None]  # before any plateau
    ang = np.degrees(np.arctan(rising / DX))
    assert len(ang) > 100 and ang.min() >= 20 - 1e-6 and ang.max() <= 25 + 1e-6


def test_mixed_sections_use_each_kind_defaults_and_overrides() -> None:
    p = T.make_params("mixed", {})
    kp = p.kind_params()
    assert kp["incline"] == T.make_params("incline") and kp["gaps"] == T.make_params("gaps")
    # gaps sections as deep as the gaps task's (not gentler)
    t = T.generate("mixed", T.make_params("mixed", {"kinds": ["gaps"]}), np.random.default_rng(1))
    assert t.heights.min() <= -0.85 + 1e-9
    q = T.make_params("mixed", {"kinds": ["incline"], "section_params": {
        "incline": {"angle_min_deg": -10, "angle_max_deg": -5}}})
    t = T.generate("mixed", q, np.random.default_rng(0))
    x, h = after_start(t)
    ang = np.degrees(np.arctan(np.diff(h) / DX))
    assert ang.max() <= -5 + 1e-6 and ang.min() >= -10 - 1e-6
    # the same seed gives the same course; another seed another
    a = T.generate("mixed", p, np.random.default_rng(7))
    b = T.generate("mixed", p, np.random.default_rng(7))
    c = T.generate("mixed", p, np.random.default_rng(8))
    assert np.array_equal(a.heights, b.heights) and a.sections == b.sections
    assert not np.array_equal(a.heights, c.heights)
    with pytest.raises(ConfigError, match="section_params"):
        T.make_params("mixed", {"section_params": {"steps": {"height_max": 9}}})
    with pytest.raises(ConfigError):
        T.make_params("mixed", {"section_params": {"lava": {}}})


# --------------------------------------------------------------------------------------
# features against a hand-made layout
# --------------------------------------------------------------------------------------
def step_terrain() -> T.Terrain:
    """0 up to x = 0.95, 0.2 from x = 1.0 on: a step at 1.0 with a one-cell ramp."""
    return T.Terrain("custom", np.where(T.GRID >= 1.0 - 1e-9, 0.2, 0.0))


def step_height(x: np.ndarray) -> np.ndarray:
    """The step terrain's surface, by hand."""
    return np.clip((np.asarray(x) - 0.95) / 0.05, 0.0, 1.0) * 0.2


def test_features_offsets_on_unit_slope() -> None:
    t = T.Terrain("custom", T.GRID.copy())  # z = x: features equal their x offsets
    f = t.features(np.array([0.0, 10.0, 42.5]))
    assert f.shape == (3, 50)
    expected = -0.5 + 3.5 * np.arange(50) / 49
    np.testing.assert_allclose(f, np.broadcast_to(expected, (3, 50)), atol=1e-9)
    assert f[0, 0] == pytest.approx(-0.5) and f[0, -1] == pytest.approx(3.0)


def test_features_on_step() -> None:
    t = step_terrain()
    offs = np.linspace(-0.5, 3.0, 50)
    # before the step: 0 until the ramp, then 0.2 on top
    f = t.features(np.array([0.0]))[0]
    assert f[0] == 0.0 and f[-1] == pytest.approx(0.2)
    np.testing.assert_allclose(f, step_height(offs), atol=1e-12)
    assert np.sum(f == 0.0) == np.sum(offs <= 0.95)
    # on the ramp (ground 0.1): relative heights -0.1 behind, +0.1 ahead
    f = t.features(np.array([0.975]))[0]
    assert f[0] == pytest.approx(-0.1) and f[-1] == pytest.approx(0.1)
    np.testing.assert_allclose(f, step_height(0.975 + offs) - 0.1, atol=1e-12)
    # past the step, 0.5 m behind still on top: all zero
    assert np.all(np.abs(t.features(np.array([1.6]))) < 1e-12)
    # just after: the first feature (0.5 m behind) sees the step's bottom
    f = t.features(np.array([1.2]))[0]
    assert f[0] == pytest.approx(-0.2) and f[-1] == pytest.approx(0.0)
    # vectorised over roots, and other n / ranges
    roots = np.array([0.0, 0.975, 1.2, 1.6])
    F = t.features(roots, n=8, behind=1.0, ahead=2.0)
    xs = roots[:, None] + np.linspace(-1.0, 2.0, 8)
    np.testing.assert_allclose(F, step_height(xs) - step_height(roots)[:, None], atol=1e-12)


def test_height_at_clamps_outside_grid() -> None:
    t = T.Terrain("custom", T.GRID.copy())
    np.testing.assert_allclose(
        t.height_at(np.array([-100.0, 0.33, 1000.0])), [T.X_MIN, 0.33, T.X_MAX]
    )


# --------------------------------------------------------------------------------------
# MuJoCo
# --------------------------------------------------------------------------------------
def ray_heights(model: mujoco.MjModel, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    top = 200.0
    gid = np.zeros(1, dtype=np.int32)
    z, ids = [], []
    for x in xs:
        d = mujoco.mj_ray(
            model, data, np.array([x, 0.0, top]), np.array([0.0, 0.0, -1.0]), None, 1, -1, gid
        )
        z.append(top - d if d >= 0 else np.nan)
        ids.append(int(gid[0]))
    return np.array(z), np.array(ids)


@pytest.mark.parametrize("kind", ["steps", "gaps", "slopes", "incline"])
def test_mujoco_surface_matches_height_at(kind: str) -> None:
    model = biped.load_model()
    t = gen(kind, 3)
    t.apply(model)
    # away from the biped (x < 1); include points mid-cell and on grid points
    xs = np.concatenate((np.linspace(1.5, 150.0, 157), [T.START_FLAT + 0.013, 30.0, 30.025]))
    z, ids = ray_heights(model, xs)
    assert np.all(ids == model.geom("terrain").id)
    np.testing.assert_allclose(z, t.height_at(xs), atol=1e-3)
    # a second terrain written into the same model replaces the first
    t2 = gen(kind, 4)
    t2.apply(model)
    z2, _ = ray_heights(model, xs)
    np.testing.assert_allclose(z2, t2.height_at(xs), atol=1e-3)


def test_check_model() -> None:
    hid, gid = T.check_model(biped.load_model())
    assert hid >= 0 and gid >= 0
    xml = biped.MODEL_PATH.read_text()
    bad_ncol = mujoco.MjModel.from_xml_string(xml.replace('ncol="3201"', 'ncol="3001"'))
    with pytest.raises(PlaidError, match="ncol"):
        T.check_model(bad_ncol)
    with pytest.raises(PlaidError, match="ncol"):
        T.Terrain("flat", np.zeros(T.NCOL)).apply(bad_ncol)
    bad_pos = mujoco.MjModel.from_xml_string(xml.replace('pos="75 0 -1"', 'pos="70 0 -1"'))
    with pytest.raises(PlaidError, match="geom x"):
        T.check_model(bad_pos)
    bad_elev = mujoco.MjModel.from_xml_string(
        xml.replace('size="80 0.6 80 1"', 'size="80 0.6 50 1"')
    )
    with pytest.raises(PlaidError, match="elevation"):
        T.check_model(bad_elev)


# --------------------------------------------------------------------------------------
# parameters and errors
# --------------------------------------------------------------------------------------
def test_defaults_are_the_papers() -> None:
    assert T.make_params("incline").model_dump() == {"angle_min_deg": 20.0, "angle_max_deg": 25.0}
    s = T.make_params("steps")
    assert (s.spacing_min, s.spacing_max, s.height_min, s.height_max) == (1.0, 1.5, 0.05, 0.15)
    g = T.make_params("gaps")
    assert (g.width_min, g.width_max, g.spacing_min, g.spacing_max) == (0.25, 0.30, 2.0, 2.5)
    assert T.make_params("slopes").model_dump() == {
        "segment": 0.1,
        "change_deg": 20.0,
        "max_deg": 20.0,
    }
    assert T.make_params("steps", {"height_max": 0.2}).height_max == 0.2
    for k in KINDS:
        assert isinstance(T.describe(k), str) and T.describe(k)


def _readme_terrain_table() -> dict[str, str]:
    readme = Path(__file__).resolve().parents[1] / "README.md"
    if not readme.exists():
        pytest.skip("README.md is not in this checkout")
    lines = readme.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "| terrain | default |")
    rows = {}
    for line in lines[start + 2:]:
        if not line.strip().startswith("|"):
            break
        kind, text = (c.strip() for c in line.strip().strip("|").split("|", 1))
        rows[kind] = text
    return rows


def test_readme_terrain_table_states_the_parameter_models_defaults() -> None:
    # the pydantic models are the one source of the defaults; the README says them again
    assert _readme_terrain_table() == {k: T.summary(k) for k in KINDS}


def test_descriptions_follow_the_defaults() -> None:
    # generated, not written: the numbers move with the models' defaults
    assert "20-25 degrees" in T.describe("incline") and "20-25°" in T.summary("incline")
    assert T._layouts({**T._DEFAULTS, "incline": T.make_params(
        "incline", {"angle_min_deg": 10, "angle_max_deg": 12})})["incline"].endswith(
        "slant of 10-12 degrees per episode")
    g = T._summaries({**T._DEFAULTS, "gaps": T.make_params("gaps", {"depth_max": 1.2})})
    assert g["gaps"].startswith("25-30 cm wide, 85-120 cm deep")
    for k, cls in T.TERRAINS.items():
        assert f"Defaults: {T.summary(k)}." in cls.__doc__
        assert f"* {k} - {T.summary(k)}" in T.__doc__


def test_unknown_kind() -> None:
    with pytest.raises(ConfigError) as e:
        T.make_params("stairs")
    msg = str(e.value)
    assert "stairs" in msg and all(k in msg for k in KINDS)
    with pytest.raises(ConfigError, match="Did you mean 'steps'"):
        T.make_params("stepz")
    with pytest.raises(ConfigError):
        T.generate("nope", None, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        T.describe("nope")


@pytest.mark.parametrize(
    "kind, overrides, words",
    [
        ("steps", {"height_max": 2.0}, ["steps", "height_max", "less than or equal to 0.5"]),
        ("gaps", {"width_min": -1}, ["gaps", "width_min", "greater than or equal"]),
        ("incline", {"slant": 3}, ["incline", "slant", "unknown parameter", "angle_min_deg"]),
        (
            "steps",
            {"spacing_min": 2.0, "spacing_max": 1.5},
            ["steps", "spacing_min", "spacing_max"],
        ),
        ("mixed", {"kinds": ["lava"]}, ["mixed", "kinds"]),
        ("mixed", {"kinds": []}, ["mixed", "kinds"]),
        ("slopes", {"segment": "long"}, ["slopes", "segment"]),
    ],
)
def test_bad_overrides(kind: str, overrides: dict[str, Any], words: list[str]) -> None:
    with pytest.raises(ConfigError) as e:
        T.make_params(kind, overrides)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_generate_rejects_wrong_params_type() -> None:
    with pytest.raises(ConfigError, match="StepsParams"):
        T.generate("steps", T.make_params("gaps"), np.random.default_rng(0))


# --------------------------------------------------------------------------------------
# property test: any valid parameters give a finite terrain that fits
# --------------------------------------------------------------------------------------
def _bounds(cls: type, name: str) -> tuple[float, float]:
    lo, hi = -math.inf, math.inf
    for m in cls.model_fields[name].metadata:
        if isinstance(m, Ge):
            lo = float(m.ge)
        elif isinstance(m, Le):
            hi = float(m.le)
    return lo, hi


@st.composite
def valid_params(draw: st.DrawFn, kind: str) -> dict[str, Any]:
    cls = T.TERRAINS[kind]
    out: dict[str, Any] = {}
    for name in cls.model_fields:
        if name == "kinds":
            out[name] = draw(
                st.lists(
                    st.sampled_from(["flat", "incline", "steps", "slopes", "gaps"]),
                    min_size=1,
                    max_size=5,
                )
            )
            continue
        if name == "section_params":  # per-kind overrides: drawn from each kind's ranges
            picked = draw(st.lists(st.sampled_from(["incline", "steps", "gaps"]), max_size=2,
                                   unique=True))
            out[name] = {k: draw(valid_params(k)) for k in picked}
            continue
        lo, hi = _bounds(cls, name)
        out[name] = draw(st.floats(lo, hi, allow_nan=False))
    for name in list(out):  # order every min/max pair
        if name.endswith("_min") or name.endswith("_min_deg"):
            other = name.replace("_min", "_max")
            a, b = sorted((out[name], out[other]))
            out[name], out[other] = a, b
    return out


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=25, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_any_valid_params_generate_a_fitting_terrain(
    kind: str, data: st.DataObject, seed: int
) -> None:
    p = T.make_params(kind, data.draw(valid_params(kind)))
    t = T.generate(kind, p, np.random.default_rng(seed))
    assert np.all(np.isfinite(t.heights))
    assert np.all(t.heights[T.GRID <= T.START_FLAT] == 0.0)
    data_, geom_z = t.hfield()
    np.testing.assert_allclose(data_[: T.NCOL] * T.ELEVATION + geom_z, t.heights, atol=1e-4)
