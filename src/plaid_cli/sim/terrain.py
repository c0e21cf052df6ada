"""Procedural 2-D terrains for the planar biped: a height profile z(x) in a MuJoCo hfield.

The ground is a 1-D height profile sampled on a fixed grid ``GRID`` (``NCOL`` points from
``X_MIN`` to ``X_MAX``) and stored into the heightfield asset ``terrain`` of
``assets/biped2d.xml`` (2 identical rows, so the profile is extruded along y). Between grid
points MuJoCo's hfield surface is linear along x, which is exactly what ``np.interp`` on
``GRID`` gives, so :meth:`Terrain.height_at` is the height the physics sees.

Every terrain is flat at height 0 for ``x <= START_FLAT`` (the biped starts near x = 0);
the features begin there. A new terrain per episode comes from the caller's
``np.random.Generator``: :func:`generate` is deterministic given the generator's state.

The default parameters are those of Berseth et al. 2018 ("Progressive Reinforcement
Learning with Distillation for Multi-Skilled Motion Control"), appendix ("Agent design",
"Terrain Types"); the gaps' depth is from the paper's code. The parameter models below
(``FlatParams`` ... ``MixedParams``) are the one source of these numbers: :func:`summary`
and :func:`describe` (``plaid env list``), the list that ends this docstring and the
"Defaults" line of each model's docstring are generated from them, and a test checks the
README's terrain table against :func:`summary`. The kinds and their defaults:

"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from plaid_cli.errors import ConfigError, PlaidError

# --- the grid; must match the hfield asset and geom in assets/biped2d.xml (check_model) ---
X_MIN = -5.0  # m, x of the first grid column (hfield geom x - size[0])
X_MAX = 155.0  # m, x of the last grid column (hfield geom x + size[0])
NCOL = 3201  # grid points along x (hfield ncol)
NROW = 2  # hfield rows along y; both rows hold the same profile
DX = (X_MAX - X_MIN) / (NCOL - 1)  # m, grid spacing (0.05)
ELEVATION = 80.0  # m, hfield size[2]: data in [0, 1] maps to [geom_z, geom_z + ELEVATION]
BASE = 1.0  # m, hfield size[3]: depth of the solid box below geom_z
GRID = np.linspace(X_MIN, X_MAX, NCOL)  # m, x of every grid point
GRID.flags.writeable = False

START_FLAT = 2.0  # m, every terrain is flat at height 0 for x <= START_FLAT
#: m, gap left between the lowest point of the terrain and the hfield's zero level
HFIELD_MARGIN = 0.01
#: m, the largest height span a generated terrain may have (it must fit ELEVATION)
MAX_SPAN = ELEVATION - 2 * HFIELD_MARGIN

TerrainKind = Literal["flat", "incline", "steps", "slopes", "gaps"]
_BASIC_KINDS: tuple[str, ...] = ("flat", "incline", "steps", "slopes", "gaps")


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------
def _check_ranges(model: BaseModel, *pairs: tuple[str, str]) -> None:
    """Raise ValueError naming the fields if any ``lo`` field exceeds its ``hi`` field."""
    for lo, hi in pairs:
        a, b = getattr(model, lo), getattr(model, hi)
        if a > b:
            raise ValueError(f"{lo} ({a:g}) must be <= {hi} ({b:g})")


class FlatParams(BaseModel):
    """Flat ground at height 0 (no parameters)."""

    model_config = ConfigDict(extra="forbid")


class InclineParams(BaseModel):
    """One constant slant per episode, its angle drawn uniformly in [min, max] degrees.

    Negative angles go downhill. The course rises ~71 m at 25 degrees over the 153 m after
    the start zone, which fits the hfield's 80 m elevation; steeper angles level off into a
    plateau where the span would not fit.
    """

    model_config = ConfigDict(extra="forbid")
    angle_min_deg: float = Field(
        20.0, ge=-35.0, le=35.0, description="smallest slant angle (degrees; negative = downhill)"
    )
    angle_max_deg: float = Field(
        25.0, ge=-35.0, le=35.0, description="largest slant angle (degrees; negative = downhill)"
    )

    @model_validator(mode="after")
    def _ordered(self) -> InclineParams:
        _check_ranges(self, ("angle_min_deg", "angle_max_deg"))
        return self


class StepsParams(BaseModel):
    """Flat treads of random length separated by steps of random height.

    A step goes down instead of up with probability ``down_prob``.
    """

    model_config = ConfigDict(extra="forbid")
    spacing_min: float = Field(1.0, ge=0.25, le=10.0, description="shortest tread length (m)")
    spacing_max: float = Field(1.5, ge=0.25, le=10.0, description="longest tread length (m)")
    height_min: float = Field(0.05, ge=0.0, le=0.5, description="smallest step height (m)")
    height_max: float = Field(0.15, ge=0.0, le=0.5, description="largest step height (m)")
    down_prob: float = Field(
        0.0, ge=0.0, le=1.0, description="probability that a step goes down instead of up"
    )

    @model_validator(mode="after")
    def _ordered(self) -> StepsParams:
        _check_ranges(self, ("spacing_min", "spacing_max"), ("height_min", "height_max"))
        return self


class SlopesParams(BaseModel):
    """A continuous, piecewise-linear profile whose slope angle does a clipped random walk.

    The slope changes every ``segment`` m by a value in +-``change_deg``; the angle is
    clipped to +-``max_deg`` so the ground stays walkable.
    """

    model_config = ConfigDict(extra="forbid")
    segment: float = Field(
        0.1, ge=DX, le=10.0, description="length of one constant-slope segment (m)"
    )
    change_deg: float = Field(
        20.0,
        ge=0.0,
        le=45.0,
        description="per-segment change of the slope angle: uniform in +-change_deg (degrees)",
    )
    max_deg: float = Field(
        20.0, ge=0.0, le=45.0, description="the slope angle is clipped to +-max_deg (degrees)"
    )


class GapsParams(BaseModel):
    """Flat ground interrupted by gaps (vertical-walled trenches)."""

    model_config = ConfigDict(extra="forbid")
    width_min: float = Field(0.25, ge=DX, le=2.0, description="narrowest gap (m)")
    width_max: float = Field(0.30, ge=DX, le=2.0, description="widest gap (m)")
    spacing_min: float = Field(
        2.0, ge=0.5, le=20.0, description="shortest flat ground between gaps (m)"
    )
    spacing_max: float = Field(
        2.5, ge=0.5, le=20.0, description="longest flat ground between gaps (m)"
    )
    depth_min: float = Field(0.85, ge=0.05, le=5.0, description="shallowest gap depth (m)")
    depth_max: float = Field(0.9, ge=0.05, le=5.0, description="deepest gap depth (m)")

    @model_validator(mode="after")
    def _ordered(self) -> GapsParams:
        _check_ranges(
            self,
            ("width_min", "width_max"),
            ("spacing_min", "spacing_max"),
            ("depth_min", "depth_max"),
        )
        return self


class MixedParams(BaseModel):
    """Sections of random length, each a random kind with that kind's own parameters.

    Paper (appendix, Terrain Types): "a combination of the above terrains where a portion is randomly
    chosen from the above terrain types". Each section is laid out by its kind's own
    generator with that task's default parameters, unless ``section_params`` overrides
    some of them for that kind. Section
    lengths are uniform in [section_min, section_max] m; the kind of each is drawn
    uniformly from ``kinds``. Sections join continuously in height, all drawn from the
    episode's seeded generator.
    """

    model_config = ConfigDict(extra="forbid")
    section_min: float = Field(4.0, ge=1.0, le=50.0, description="shortest section (m)")
    section_max: float = Field(8.0, ge=1.0, le=50.0, description="longest section (m)")
    kinds: list[TerrainKind] = Field(
        default_factory=lambda: list(_BASIC_KINDS),
        min_length=1,
        description="kinds a section is drawn from, uniformly (repeat a kind to weight it)",
    )
    section_params: dict[TerrainKind, dict[str, Any]] = Field(
        default_factory=dict,
        description="per kind, overrides of that kind's default parameters in its sections",
    )

    @model_validator(mode="after")
    def _ordered(self) -> MixedParams:
        _check_ranges(self, ("section_min", "section_max"))
        for kind, overrides in self.section_params.items():
            try:
                make_params(kind, overrides)
            except ConfigError as e:
                raise ValueError(f"section_params.{kind}: {e}") from None
        return self

    def kind_params(self) -> dict[str, BaseModel]:
        """Each basic kind's parameters in a mixed course: its defaults + overrides."""
        return {k: make_params(k, self.section_params.get(k)) for k in _BASIC_KINDS}


#: terrain kind -> its parameter model
TERRAINS: dict[str, type[BaseModel]] = {
    "flat": FlatParams,
    "incline": InclineParams,
    "steps": StepsParams,
    "slopes": SlopesParams,
    "gaps": GapsParams,
    "mixed": MixedParams,
}


# ------------------------------------------------------------------ generated descriptions
def _cm(m: float) -> str:
    return f"{m * 100:g}"


def _summaries(p: dict[str, Any]) -> dict[str, str]:
    """Each kind's defaults in words (README style), from its parameter models ``p``."""
    i, st, sl, g, mx = p["incline"], p["steps"], p["slopes"], p["gaps"], p["mixed"]
    return {
        "flat": "flat",
        "incline": f"one slant of {i.angle_min_deg:g}-{i.angle_max_deg:g}° per episode",
        "steps": f"treads {st.spacing_min:.1f}-{st.spacing_max:.1f} m, steps up "
                 f"{_cm(st.height_min)}-{_cm(st.height_max)} cm",
        "slopes": f"slope changes every {_cm(sl.segment)} cm by up to ±{sl.change_deg:g}°, "
                  f"within ±{sl.max_deg:g}°",
        "gaps": f"{_cm(g.width_min)}-{_cm(g.width_max)} cm wide, {_cm(g.depth_min)}-"
                f"{_cm(g.depth_max)} cm deep, {g.spacing_min:.1f}-{g.spacing_max:.1f} m of "
                "ground between",
        "mixed": f"{mx.section_min:g}-{mx.section_max:g} m sections of the five others, each "
                 "with that task's own defaults (`section_params` overrides them per kind)",
    }


def _layouts(p: dict[str, Any]) -> dict[str, str]:
    """Each kind's layout in one line (``plaid env list``), from its parameter models."""
    i, st, sl, g, mx = p["incline"], p["steps"], p["slopes"], p["gaps"], p["mixed"]
    up = "uphill" if i.angle_min_deg >= 0 else "uphill or downhill"
    return {
        "flat": "flat ground at height 0",
        "incline": f"flat start, then one constant {up} slant of {i.angle_min_deg:g}-"
                   f"{i.angle_max_deg:g} degrees per episode",
        "steps": f"flat treads {st.spacing_min:.1f}-{st.spacing_max:.1f} m long, each step up "
                 f"{_cm(st.height_min)}-{_cm(st.height_max)} cm",
        "slopes": f"continuous ground, its slope changed every {_cm(sl.segment)} cm by up to "
                  f"+-{sl.change_deg:g} deg (max {sl.max_deg:g})",
        "gaps": f"flat ground {g.spacing_min:.1f}-{g.spacing_max:.1f} m long between gaps "
                f"{_cm(g.width_min)}-{_cm(g.width_max)} cm wide and {_cm(g.depth_min)}-"
                f"{_cm(g.depth_max)} cm deep",
        "mixed": f"{mx.section_min:g}-{mx.section_max:g} m sections of "
                 f"{_and(list(dict.fromkeys(mx.kinds)))} (their own defaults)",
    }


def _and(words: list[str]) -> str:
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


_DEFAULTS = {k: cls() for k, cls in TERRAINS.items()}
#: one-line description of each kind's default layout (``plaid env list``)
LAYOUT: dict[str, str] = _layouts(_DEFAULTS)
#: each kind's defaults in a few words (the README's terrain table)
SUMMARY: dict[str, str] = _summaries(_DEFAULTS)
for _kind, _cls in TERRAINS.items():
    _cls.__doc__ = f"{(_cls.__doc__ or '').rstrip()}\n\n    Defaults: {SUMMARY[_kind]}.\n"
if __doc__:  # (python -OO strips docstrings)
    __doc__ += "".join(f"* {k} - {SUMMARY[k]}\n" for k in TERRAINS)


def _unknown_kind(kind: str) -> ConfigError:
    known = ", ".join(TERRAINS)
    close = difflib.get_close_matches(kind, list(TERRAINS), n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    return ConfigError(f"Unknown terrain '{kind}'; known terrains: {known}.{hint}")


def _params_class(kind: str) -> type[BaseModel]:
    try:
        return TERRAINS[kind]
    except (KeyError, TypeError):
        raise _unknown_kind(str(kind)) from None


def _explain(kind: str, cls: type[BaseModel], err: ValidationError) -> ConfigError:
    """Turn pydantic's ValidationError into one readable paragraph."""
    known = ", ".join(cls.model_fields) or "none"
    parts = []
    for e in err.errors():
        where = ".".join(str(p) for p in e["loc"])
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown parameter '{where}' (known parameters: {known})")
            continue
        msg = e["msg"].removeprefix("Value error, ")
        if where:
            parts.append(f"parameter '{where}': {msg} (got {e.get('input')!r})")
        else:  # a model validator (min > max): its message names the fields
            parts.append(msg)
    return ConfigError(f"Invalid parameters for terrain '{kind}': " + "; ".join(parts) + ".")


def make_params(kind: str, overrides: dict[str, Any] | None = None) -> BaseModel:
    """The parameters of terrain ``kind``: the paper's defaults updated by ``overrides``.

    Raises ConfigError for an unknown kind or an unknown, out-of-range or inconsistent
    override; the message names the terrain, the field and what was expected.
    """
    cls = _params_class(kind)
    if overrides is not None and not isinstance(overrides, dict):
        raise ConfigError(
            f"Parameters for terrain '{kind}' must be a mapping of names to values, "
            f"not {type(overrides).__name__}."
        )
    try:
        return cls.model_validate(overrides or {})
    except ValidationError as err:
        raise _explain(kind, cls, err) from None


def describe(kind: str) -> str:
    """One line describing the default layout of terrain ``kind``."""
    _params_class(kind)
    return LAYOUT[kind]


def summary(kind: str) -> str:
    """Terrain ``kind``'s defaults in a few words (as the README's terrain table)."""
    _params_class(kind)
    return SUMMARY[kind]


# --------------------------------------------------------------------------------------
# the terrain
# --------------------------------------------------------------------------------------
@dataclass
class Terrain:
    """A height profile on ``GRID``.

    ``heights[i]`` is the ground height (m) at ``GRID[i]``; between grid points the ground
    is linear (as MuJoCo's hfield). ``sections`` optionally records the layout as
    ``(x_start, x_end, kind)`` triples (filled by :func:`generate` for mixed terrains).
    """

    kind: str
    heights: np.ndarray
    sections: tuple[tuple[float, float, str], ...] = field(default=())

    def __post_init__(self) -> None:
        h = np.asarray(self.heights, dtype=np.float64)
        if h.shape != (NCOL,):
            raise PlaidError(f"Terrain '{self.kind}' needs {NCOL} heights, got shape {h.shape}.")
        if not np.all(np.isfinite(h)):
            raise PlaidError(f"Terrain '{self.kind}' has non-finite heights.")
        self.heights = h

    def height_at(self, x: np.ndarray) -> np.ndarray:
        """Ground height (m) at ``x`` (any shape); outside the grid the edge heights."""
        return np.interp(x, GRID, self.heights)

    def features(
        self, root_x: np.ndarray, n: int = 50, behind: float = 0.5, ahead: float = 3.0
    ) -> np.ndarray:
        """``(N, n)`` ground heights at ``n`` points equally spaced from ``root_x - behind``
        to ``root_x + ahead``, relative to the ground height under the root.

        50 heights (the paper); from 0.5 m behind to 3 m ahead of the character (the
        original code's range).
        """
        from .observations import terrain_features  # the env's own implementation

        root_x = np.atleast_1d(np.asarray(root_x, dtype=np.float64))
        heights = np.broadcast_to(self.heights, (len(root_x), NCOL))
        return terrain_features(heights, X_MIN, DX, root_x, np.linspace(-behind, ahead, n))[1]

    def hfield(self) -> tuple[np.ndarray, float]:
        """``(data, geom_z)``: hfield data (float32, ``NROW * NCOL``, both rows equal, in
        [0, 1]) and the geom height such that ``geom_z + data * ELEVATION == heights``.

        Raises PlaidError if the height span does not fit the hfield's ELEVATION.
        """
        lo, hi = float(self.heights.min()), float(self.heights.max())
        if hi - lo > ELEVATION - HFIELD_MARGIN:
            raise PlaidError(
                f"Terrain '{self.kind}' spans {hi - lo:.2f} m of height; the heightfield holds "
                f"at most {ELEVATION - HFIELD_MARGIN:.2f} m."
            )
        geom_z = lo - HFIELD_MARGIN
        row = np.clip((self.heights - geom_z) / ELEVATION, 0.0, 1.0).astype(np.float32)
        return np.tile(row, NROW), geom_z

    def apply(self, model: mujoco.MjModel) -> None:
        """Write this terrain into ``model`` in place (hfield data and the geom's z).

        MuJoCo reads both at the next step; no recompilation is needed. (A viewer needs
        ``mjr_uploadHField`` to redraw.)
        """
        hid, gid = check_model(model)
        data, geom_z = self.hfield()
        adr = int(model.hfield_adr[hid])
        model.hfield_data[adr : adr + NROW * NCOL] = data
        model.geom_pos[gid, 2] = geom_z


_FLAT = Terrain("flat", np.zeros(NCOL))
_FLAT.heights.setflags(write=False)  # shared by every flat episode


def check_model(model: mujoco.MjModel) -> tuple[int, int]:
    """Check that ``model``'s terrain hfield and geom match this module's grid.

    Returns ``(hfield_id, geom_id)``; raises PlaidError on any mismatch, so the MJCF and
    this module cannot drift apart.
    """
    try:
        hid = model.hfield("terrain").id
        gid = model.geom("terrain").id
    except KeyError:
        raise PlaidError("The model has no hfield and geom named 'terrain'.") from None
    size = model.hfield_size[hid]
    problems = []
    if model.hfield_nrow[hid] != NROW:
        problems.append(f"nrow is {model.hfield_nrow[hid]}, expected {NROW}")
    if model.hfield_ncol[hid] != NCOL:
        problems.append(f"ncol is {model.hfield_ncol[hid]}, expected {NCOL}")
    if not math.isclose(size[0], (X_MAX - X_MIN) / 2, abs_tol=1e-9):
        problems.append(f"x radius is {size[0]:g}, expected {(X_MAX - X_MIN) / 2:g}")
    if not math.isclose(size[2], ELEVATION, abs_tol=1e-9):
        problems.append(f"elevation is {size[2]:g}, expected {ELEVATION:g}")
    if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_HFIELD or model.geom_dataid[gid] != hid:
        problems.append("geom 'terrain' is not the hfield 'terrain'")
    if not math.isclose(model.geom_pos[gid, 0], (X_MIN + X_MAX) / 2, abs_tol=1e-9):
        problems.append(f"geom x is {model.geom_pos[gid, 0]:g}, expected {(X_MIN + X_MAX) / 2:g}")
    if problems:
        raise PlaidError(
            "The model's terrain heightfield does not match plaid's grid: "
            + "; ".join(problems)
            + "."
        )
    return hid, gid


# --------------------------------------------------------------------------------------
# generators
#
# Each local generator lays its kind out over local distances ``u`` (m, 0 < u <= length)
# from the start of its stretch, starting at height 0, and returns the heights at ``u`` and
# the surface height at ``length`` (where the next stretch of a mixed course continues).
# --------------------------------------------------------------------------------------
_Local = Callable[[np.ndarray, float, Any, np.random.Generator], tuple[np.ndarray, float]]


def _local_flat(
    u: np.ndarray, length: float, p: FlatParams, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    return np.zeros_like(u), 0.0


def _slant(u: np.ndarray, length: float, angle_deg: float) -> tuple[np.ndarray, float]:
    slope = math.tan(math.radians(angle_deg))
    return slope * u, slope * length


def _local_incline(
    u: np.ndarray, length: float, p: InclineParams, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    return _slant(u, length, rng.uniform(p.angle_min_deg, p.angle_max_deg))


def _local_steps(
    u: np.ndarray, length: float, p: StepsParams, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    # tread, edge, tread, edge, ...: the stretch begins with a full tread
    n = int(math.ceil(length / p.spacing_min)) + 1
    edges = np.cumsum(rng.uniform(p.spacing_min, p.spacing_max, n))
    rises = rng.uniform(p.height_min, p.height_max, n)
    rises = np.where(rng.random(n) < p.down_prob, -rises, rises)
    level = np.concatenate(([0.0], np.cumsum(rises)))
    # a grid point takes the height after every edge strictly before it, so the ramp a
    # vertical step becomes on the grid spans the one cell holding the edge
    heights = level[np.searchsorted(edges, u, side="left")]
    return heights, float(level[np.searchsorted(edges, length, side="left")])


def _clipped_walk(deltas: np.ndarray, bound: float) -> np.ndarray:
    """Cumulative sum of ``deltas`` from 0, clipped to +-bound after every step."""
    out = []
    a = 0.0
    # the clip makes the walk path-dependent (no closed form via cumsum); a loop over
    # ~1600 Python floats takes a fraction of a millisecond
    for d in deltas.tolist():
        a = min(max(a + d, -bound), bound)
        out.append(a)
    return np.array(out)


def _local_slopes(
    u: np.ndarray, length: float, p: SlopesParams, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    n = int(math.ceil(length / p.segment - 1e-9))
    angles = _clipped_walk(rng.uniform(-p.change_deg, p.change_deg, n), p.max_deg)
    knots = np.arange(n + 1) * p.segment  # segment k spans knots[k]..knots[k+1]
    knot_h = np.concatenate(([0.0], np.cumsum(np.tan(np.radians(angles)) * p.segment)))
    return np.interp(u, knots, knot_h), float(np.interp(length, knots, knot_h))


def _local_gaps(
    u: np.ndarray, length: float, p: GapsParams, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    # flat, gap, flat, ..., flat: the stretch begins and ends with at least spacing_min of
    # flat ground (gaps without it are dropped), so a mixed course never lands from a gap
    # straight onto the next section's feature
    n = int(math.ceil(length / (p.spacing_min + p.width_min))) + 1
    spacing = rng.uniform(p.spacing_min, p.spacing_max, n)
    width = rng.uniform(p.width_min, p.width_max, n)
    depth = rng.uniform(p.depth_min, p.depth_max, n)
    ends = np.cumsum(spacing + width)
    starts = ends - width
    keep = ends + p.spacing_min <= length
    starts, ends, depth = starts[keep], ends[keep], depth[keep]
    if len(starts) == 0:
        return np.zeros_like(u), 0.0
    i = np.searchsorted(starts, u, side="left") - 1  # last gap starting strictly before u
    ic = np.maximum(i, 0)
    heights = np.where((i >= 0) & (u < ends[ic]), -depth[ic], 0.0)
    return heights, 0.0


_LOCAL: dict[str, _Local] = {
    "flat": _local_flat,
    "incline": _local_incline,
    "steps": _local_steps,
    "slopes": _local_slopes,
    "gaps": _local_gaps,
}


def register(kind: str, params: type[BaseModel], generator: _Local, layout: str,
             summary: str) -> None:
    """Add a terrain kind from outside this module (docs/ARCHITECTURE.md, "Add a terrain").

    params: its parameter model (pydantic, ``extra="forbid"``, every field defaulted);
    generator: ``f(u, length, params, rng) -> (heights at u, height at length)`` over the
    local distances ``u`` past the start zone; layout, summary: the line ``plaid env list``
    prints and the few words of the README's terrain table. A task on it is then
    ``TaskSpec(name, terrain=kind)``. Built-in kinds cannot be replaced.
    """
    if kind in TERRAINS:
        raise ConfigError(f"terrain kind {kind!r} is already registered; pick another name "
                          f"(registered: {', '.join(TERRAINS)})")
    TERRAINS[kind], _LOCAL[kind], LAYOUT[kind], SUMMARY[kind] = params, generator, layout, summary


def unregister(kind: str) -> None:
    """Remove a kind added with :func:`register` (a built-in kind stays)."""
    if kind in _DEFAULTS:
        raise ConfigError(f"terrain kind {kind!r} is built in and cannot be removed")
    for table in (TERRAINS, _LOCAL, LAYOUT, SUMMARY):
        table.pop(kind, None)


def _fit_span(heights: np.ndarray) -> np.ndarray:
    """Level the course off where its height span would exceed MAX_SPAN.

    Only extreme parameters (e.g. a 35 degree incline) get there; the paper's defaults
    never do. The course then ends in a plateau, so every generated terrain fits the hfield.
    """
    if heights.max() - heights.min() <= MAX_SPAN:  # (the running span never exceeds it)
        return heights
    span = np.maximum.accumulate(heights) - np.minimum.accumulate(heights)
    over = span > MAX_SPAN
    if over.any():
        i = int(np.argmax(over))
        heights[i:] = heights[i - 1]
    return heights


def _mixed(
    p: MixedParams, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[tuple[float, float, str], ...]]:
    heights = np.zeros(NCOL)
    sections = []
    params = p.kind_params()
    start, offset = START_FLAT, 0.0
    while start < X_MAX:
        end = min(start + rng.uniform(p.section_min, p.section_max), X_MAX)
        kind = p.kinds[int(rng.integers(len(p.kinds)))]
        lo = int(np.searchsorted(GRID, start, side="right"))
        hi = int(np.searchsorted(GRID, end, side="right"))
        u = GRID[lo:hi] - start
        local, end_h = _LOCAL[kind](u, end - start, params[kind], rng)
        heights[lo:hi] = offset + local
        offset += end_h
        sections.append((start, end, kind))
        start = end
    return heights, tuple(sections)


def generate(kind: str, params: BaseModel | None, rng: np.random.Generator) -> Terrain:
    """A new random terrain of ``kind`` (defaults if ``params`` is None), drawn from ``rng``.

    Deterministic given the generator's state; flat at height 0 for x <= START_FLAT.
    """
    cls = _params_class(kind)
    if params is None:
        params = cls()
    elif not isinstance(params, cls):
        raise ConfigError(
            f"Terrain '{kind}' takes {cls.__name__} parameters, not {type(params).__name__}."
        )
    if kind == "flat":  # no parameters and nothing random: the one shared flat profile
        return _FLAT
    sections: tuple[tuple[float, float, str], ...] = ()
    if kind == "mixed":
        heights, sections = _mixed(params, rng)  # type: ignore[arg-type]
    else:
        heights = np.zeros(NCOL)
        lo = int(np.searchsorted(GRID, START_FLAT, side="right"))
        u = GRID[lo:] - START_FLAT
        heights[lo:], _ = _LOCAL[kind](u, X_MAX - START_FLAT, params, rng)
    return Terrain(kind, _fit_span(heights), sections)
