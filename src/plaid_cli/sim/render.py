"""Headless side-view rendering of the planar biped with Pillow.

The biped only moves in the x-z plane, so a 2D drawing is a faithful view of it and needs
no OpenGL: each box geom is projected to the quadrilateral its x-z faces span, the terrain
profile becomes a filled polygon, and the whole frame is drawn at ``SUPERSAMPLE`` times the
output size and downsampled with LANCZOS, which is all the anti-aliasing a 2D drawing needs.

The heightfield geom ("terrain") is never drawn from the model: the caller passes the
profile it generated as arrays, which keeps gaps and steps exact instead of depending on the
heightfield's sampling.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from plaid_cli.errors import PlaidError
from plaid_cli.fileio import atomic_write

#: drawing happens at this multiple of the output size, then is downsampled (anti-aliasing)
SUPERSAMPLE = 2
#: name of the heightfield geom that is skipped (the profile comes in as arrays)
TERRAIN_GEOM = "terrain"
#: animation file types :func:`save_animation` writes
ANIMATION_SUFFIXES = (".gif", ".mp4")

# Colours (RGB 0-255). The sky fades from a deeper blue at the top to a pale horizon.
_SKY_TOP = (120, 170, 225)
_SKY_BOTTOM = (222, 234, 245)
_GROUND_DEFAULT = (115, 102, 89)
_GRASS = (96, 140, 80)
_TICK = (235, 228, 215)
_LABEL = (240, 235, 225)
_GHOST_OUTLINE = (255, 170, 40, 190)
_TEXT = (255, 255, 255)
_TEXT_BG = (0, 0, 0, 110)
#: left limbs are the far side in this view; shading them darker reads as depth
_FAR_SIDE_SHADE = 0.8
#: length of the metre ticks below the ground line, supersampled pixels
_TICK_LEN = 10 * SUPERSAMPLE
#: box outlines are the fill colour times this, so touching boxes of one colour stay distinct
_OUTLINE_SHADE = 0.6


def _load_font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    """Pillow's default font at ``size`` px (Pillow >= 10.1 with FreeType), else the bitmap one."""
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ValueError, OSError):  # older Pillow, or no FreeType
        return ImageFont.load_default()


class SideViewRenderer:
    """Draws side views (x to the right, z up) of one biped model.

    Args:
        model: the compiled biped; box geoms other than ``"terrain"`` are drawn with their
            model sizes and colours.
        width, height: output image size in pixels.
        span: metres of world visible horizontally (sets the pixels-per-metre scale).
    """

    def __init__(
        self, model: mujoco.MjModel, width: int = 640, height: int = 360, span: float = 5.0
    ) -> None:
        if width < 16 or height < 16:
            raise ValueError(f"image size {width}x{height} is too small (at least 16x16)")
        if not span > 0:
            raise ValueError(f"span must be positive, got {span}")
        self.model = model
        self.width = int(width)
        self.height = int(height)
        self.span = float(span)
        #: output pixels per metre (both axes: the view is never stretched)
        self.scale = self.width / self.span
        self.ngeom = int(model.ngeom)

        # The side of the body each geom is on, from its lateral position in the default
        # pose: mj_kinematics composes body_pos/body_quat along the chain, so this holds for
        # any model layout, not only this MJCF's names.
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        lateral = data.geom_xpos[:, 1]

        names = [model.geom(i).name for i in range(self.ngeom)]
        boxes = [
            i
            for i in range(self.ngeom)
            if names[i] != TERRAIN_GEOM and model.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX
        ]
        eps = 1e-6
        left = [i for i in boxes if lateral[i] > eps]
        centre = [i for i in boxes if abs(lateral[i]) <= eps]
        right = [i for i in boxes if lateral[i] < -eps]
        #: geom ids in drawing order: far (left) limbs, torso and head, near (right) limbs
        self.geom_ids = np.array(left + centre + right, dtype=np.int64)
        #: names of :attr:`geom_ids`, same order
        self.geom_names = [names[i] for i in self.geom_ids]
        #: box half sizes along the geom's local x and z (the axes seen in this view)
        self.half_sizes = model.geom_size[self.geom_ids][:, [0, 2]].astype(np.float64)
        shade = np.where(lateral[self.geom_ids] > eps, _FAR_SIDE_SHADE, 1.0)[:, None]
        rgb = np.clip(model.geom_rgba[self.geom_ids, :3] * shade, 0.0, 1.0)
        #: fill colour (RGB 0-255) of each drawn geom, far side already darkened
        self.colours = [tuple(int(round(c * 255)) for c in row) for row in rgb]
        self._outlines = [tuple(int(c * _OUTLINE_SHADE) for c in col) for col in self.colours]

        terrain_ids = [i for i in range(self.ngeom) if names[i] == TERRAIN_GEOM]
        if terrain_ids:
            g = model.geom_rgba[terrain_ids[0], :3]
            self.ground_colour: tuple[int, int, int] = tuple(int(round(c * 255)) for c in g)
        else:
            self.ground_colour = _GROUND_DEFAULT

        self._ss_w = self.width * SUPERSAMPLE
        self._ss_h = self.height * SUPERSAMPLE
        self._sky = self._sky_gradient()
        self._font = _load_font(11)

    # ----------------------------------------------------------------------------- geometry
    def to_pixel(
        self, x: float | np.ndarray, z: float | np.ndarray, focus: tuple[float, float]
    ) -> tuple[float | np.ndarray, float | np.ndarray]:
        """Output-image pixel coordinates (column, row) of world point(s) ``(x, z)``.

        ``focus`` is the world point at the image centre, as passed to :meth:`frame`.
        Rows grow downwards; values are floats (pixel centres are at ``i + 0.5``).
        """
        col = self.width / 2 + (np.asarray(x, dtype=np.float64) - focus[0]) * self.scale
        row = self.height / 2 - (np.asarray(z, dtype=np.float64) - focus[1]) * self.scale
        if np.ndim(col) == 0:
            return float(col), float(row)
        return col, row

    def _ss(self, x: np.ndarray, z: np.ndarray, focus: tuple[float, float]) -> np.ndarray:
        """Supersampled pixel coordinates, shape (..., 2)."""
        col, row = self.to_pixel(x, z, focus)
        return np.stack([np.asarray(col), np.asarray(row)], axis=-1) * SUPERSAMPLE

    def box_corners(self, geom_xpos: np.ndarray, geom_xmat: np.ndarray) -> np.ndarray:
        """World x-z corners of the drawn boxes, shape (n, 4, 2), in :attr:`geom_ids` order.

        corner = pos + R[:, 0] * (+-sx) + R[:, 2] * (+-sz), taken in the x-z plane; the
        lateral extent (y) is edge-on in this view and does not appear.
        """
        pos = np.asarray(geom_xpos, dtype=np.float64)[self.geom_ids][:, [0, 2]]
        mat = np.asarray(geom_xmat, dtype=np.float64)[self.geom_ids].reshape(-1, 3, 3)
        ax = mat[:, [0, 2], 0] * self.half_sizes[:, :1]  # local x axis, in world x-z
        az = mat[:, [0, 2], 2] * self.half_sizes[:, 1:]  # local z axis, in world x-z
        return np.stack([pos + ax + az, pos + ax - az, pos - ax - az, pos - ax + az], axis=1)

    def _check_pose(self, geom_xpos: np.ndarray, geom_xmat: np.ndarray, what: str) -> None:
        if np.shape(geom_xpos) != (self.ngeom, 3) or np.shape(geom_xmat) != (self.ngeom, 9):
            raise ValueError(
                f"{what}: expected geom_xpos ({self.ngeom}, 3) and geom_xmat ({self.ngeom}, 9),"
                f" got {np.shape(geom_xpos)} and {np.shape(geom_xmat)}"
            )

    # ------------------------------------------------------------------------------ drawing
    def _sky_gradient(self) -> Image.Image:
        """The supersampled background, computed once (it does not move with the camera)."""
        t = np.linspace(0.0, 1.0, self._ss_h)[:, None]
        top = np.array(_SKY_TOP, dtype=np.float64)
        bottom = np.array(_SKY_BOTTOM, dtype=np.float64)
        column = top * (1 - t) + bottom * t  # (H, 3)
        rgb = np.broadcast_to(column[:, None, :], (self._ss_h, self._ss_w, 3))
        return Image.fromarray(np.ascontiguousarray(rgb.round().astype(np.uint8)), "RGB")

    def _visible_profile(
        self, terrain_x: np.ndarray, terrain_z: np.ndarray, x0: float, x1: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Profile vertices inside [x0, x1], with exact interpolated end points.

        Keeping every original vertex inside the window (no resampling) is what keeps the
        near-vertical edges of steps and gaps crisp; the end points are interpolated so the
        polygon starts and ends exactly at the window edges (np.interp holds the end heights
        flat beyond the profile's range).
        """
        i0 = int(np.searchsorted(terrain_x, x0, side="right"))
        i1 = int(np.searchsorted(terrain_x, x1, side="left"))
        xs = np.concatenate([[x0], terrain_x[i0:i1], [x1]])
        z0, z1 = np.interp([x0, x1], terrain_x, terrain_z)
        zs = np.concatenate([[z0], terrain_z[i0:i1], [z1]])
        return xs, zs

    def _draw_boxes(
        self,
        draw: ImageDraw.ImageDraw,
        corners: np.ndarray,
        focus: tuple[float, float],
        ghost: bool,
    ) -> None:
        px = self._ss(corners[..., 0], corners[..., 1], focus)  # (n, 4, 2)
        width = SUPERSAMPLE
        for k, quad in enumerate(px):
            pts = [tuple(p) for p in quad.tolist()]
            if ghost:
                draw.polygon(pts, outline=_GHOST_OUTLINE, width=width)
            else:
                draw.polygon(pts, fill=self.colours[k], outline=self._outlines[k], width=width)

    def frame(
        self,
        geom_xpos: np.ndarray,
        geom_xmat: np.ndarray,
        terrain_x: np.ndarray,
        terrain_z: np.ndarray,
        focus: tuple[float, float],
        ghost: tuple[np.ndarray, np.ndarray] | None = None,
        text: str | None = None,
    ) -> np.ndarray:
        """One side view as an (height, width, 3) uint8 RGB array.

        Args:
            geom_xpos, geom_xmat: ``data.geom_xpos`` (ngeom, 3) and ``data.geom_xmat``
                (ngeom, 9) of the pose to draw.
            terrain_x, terrain_z: the terrain profile, a polyline with increasing x.
            focus: world (x, z) at the image centre (e.g. pelvis x and a smoothed height).
            ghost: a second pose (geom_xpos, geom_xmat), drawn on top as a translucent
                outline, e.g. the reference motion.
            text: drawn top-left in a small font (newlines allowed).
        """
        self._check_pose(geom_xpos, geom_xmat, "pose")
        tx = np.asarray(terrain_x, dtype=np.float64).ravel()
        tz = np.asarray(terrain_z, dtype=np.float64).ravel()
        if tx.size < 2 or tx.size != tz.size:
            raise ValueError(
                "terrain_x and terrain_z must be 1-D of equal length >= 2,"
                f" got {tx.size} and {tz.size}"
            )
        focus = (float(focus[0]), float(focus[1]))

        img = self._sky.copy()
        draw = ImageDraw.Draw(img)
        ticks = self._draw_ground(draw, tx, tz, focus)
        self._draw_boxes(draw, self.box_corners(geom_xpos, geom_xmat), focus, ghost=False)
        if ghost is not None:
            self._draw_ghost(img, ghost, focus)
        out = img.resize((self.width, self.height), Image.Resampling.LANCZOS)
        self._draw_labels(out, ticks, text)
        return np.asarray(out, dtype=np.uint8).copy()

    def _draw_ground(
        self, draw: ImageDraw.ImageDraw, tx: np.ndarray, tz: np.ndarray,
        focus: tuple[float, float],
    ) -> list[tuple[float, float, float]]:
        """The terrain and its metre ticks, supersampled; returns the ticks as
        (column, row of the tick's lower end, metre) in supersampled pixels."""
        # Ground: the profile over the visible window (plus a margin so the polygon's side
        # edges are off-screen), closed along a line below the image.
        half_w = self.span / 2
        margin = 4.0 / self.scale
        x0, x1 = focus[0] - half_w - margin, focus[0] + half_w + margin
        xs, zs = self._visible_profile(tx, tz, x0, x1)
        surf = self._ss(xs, zs, focus)
        # Pits can be arbitrarily deep; clamping rows just past the frame keeps Pillow's
        # integer coordinates small without changing what is visible.
        pad = 8 * SUPERSAMPLE
        surf[:, 1] = np.clip(surf[:, 1], -pad, self._ss_h + pad)
        bottom = self._ss_h + 2 * pad
        ground_poly = (
            [(float(surf[0, 0]), float(bottom))]
            + [tuple(p) for p in surf.tolist()]
            + [(float(surf[-1, 0]), float(bottom))]
        )
        draw.polygon(ground_poly, fill=self.ground_colour)
        surface = [tuple(p) for p in surf.tolist()]
        draw.line(surface, fill=_GRASS, width=3 * SUPERSAMPLE, joint="curve")

        # Distance ticks every metre, hanging from the surface, so forward motion shows
        # even on flat ground.
        ticks = np.arange(np.ceil(x0), np.floor(x1) + 1.0)
        tick_z = np.interp(ticks, tx, tz)
        tick_px = self._ss(ticks, tick_z, focus)
        for cx, cy in tick_px.tolist():
            draw.line([(cx, cy), (cx, cy + _TICK_LEN)], fill=_TICK, width=SUPERSAMPLE)
        return [(cx, cy + _TICK_LEN, m) for (cx, cy), m in zip(tick_px.tolist(), ticks.tolist())]

    def _draw_ghost(
        self, img: Image.Image, ghost: tuple[np.ndarray, np.ndarray], focus: tuple[float, float]
    ) -> None:
        g_pos, g_mat = ghost
        self._check_pose(g_pos, g_mat, "ghost")
        # Outlines only, on their own transparent layer pasted with its alpha: the
        # reference pose stays readable without hiding or washing out the simulated one.
        layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
        corners = self.box_corners(g_pos, g_mat)
        self._draw_boxes(ImageDraw.Draw(layer), corners, focus, ghost=True)
        img.paste(layer, (0, 0), layer)

    def _draw_labels(
        self, out: Image.Image, ticks: list[tuple[float, float, float]], text: str | None
    ) -> None:
        """Tick labels and ``text``, at output resolution: small glyphs survive no
        resampling."""
        draw = ImageDraw.Draw(out, "RGBA")
        for cx, end, m in ticks:
            col, row = cx / SUPERSAMPLE, end / SUPERSAMPLE + 1
            if 0 <= col < self.width and row < self.height:
                draw.text((col, row), f"{int(m)}", fill=_LABEL, font=self._font, anchor="ma")
        if text:
            box = draw.multiline_textbbox((6, 5), text, font=self._font)
            draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=_TEXT_BG)
            draw.multiline_text((6, 5), text, fill=_TEXT, font=self._font)


# --------------------------------------------------------------------------------- files
def _check_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(frames) == 0:
        raise PlaidError("cannot write an animation with no frames")
    arrays = [np.asarray(f) for f in frames]
    shape = arrays[0].shape
    for k, a in enumerate(arrays):
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or a.shape != shape:
            raise PlaidError(
                f"animation frame {k} is {a.dtype} {a.shape}; every frame must be uint8 of"
                f" shape {shape} (height, width, 3)"
            )
    return arrays


def _write_gif(frames: list[np.ndarray], path: Path | BinaryIO, fps: float) -> None:
    """One shared adaptive palette for all frames: no palette flicker between frames, and
    no dithering, whose noise defeats GIF's compression and frame differencing."""
    images = [Image.fromarray(f, "RGB") for f in frames]
    # The palette is fitted to up to 8 frames spread over the clip, stacked vertically.
    picks = images[:: max(1, len(images) // 8)][:8]
    sheet = Image.new("RGB", (picks[0].width, picks[0].height * len(picks)))
    for k, im in enumerate(picks):
        sheet.paste(im, (0, k * im.height))
    palette = sheet.quantize(colors=192, method=Image.Quantize.MEDIANCUT)
    indexed = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    indexed[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=indexed[1:],
        duration=max(10, int(round(1000.0 / fps))),
        loop=0,
        optimize=False,
    )


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the plugin imageio needs for .mp4)
    except ImportError as exc:
        raise PlaidError(
            f"cannot write {path}: .mp4 needs imageio with ffmpeg (pip install 'imageio[ffmpeg]');"
            " or save a .gif instead"
        ) from exc
    # H.264 in yuv420p needs even sizes; pad by repeating the last row/column rather than
    # letting imageio rescale the frames.
    h, w = frames[0].shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    with iio.get_writer(
        path, format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=2,
        output_params=["-f", "mp4"],  # the container by name: the temporary file's is .tmp
    ) as writer:
        for f in frames:
            writer.append_data(np.pad(f, pad, mode="edge") if any(p[1] for p in pad) else f)


def save_animation(
    frames: Sequence[np.ndarray], path: str | Path, fps: float = 30.0, stride: int = 1
) -> Path:
    """Write frames from :meth:`SideViewRenderer.frame` as a ``.gif`` or ``.mp4``.

    Args:
        frames: (height, width, 3) uint8 images, all the same size.
        path: the file to write; its suffix picks the format. Parent folders are created;
            the file is written to a temporary name beside it and moved into place, so a
            reader never sees a half-written animation.
        fps: the rate the frames were captured at.
        stride: keep every ``stride``-th frame (smaller files); playback is slowed down by
            the same factor per frame, so the clip still plays in real time.

    Returns:
        The path written.

    Raises:
        PlaidError: an unsupported suffix, .mp4 without ``imageio[ffmpeg]``, no frames,
            frames of mixed or wrong shape, or a non-positive fps/stride.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise PlaidError(
            f"cannot write animation {path}: unsupported suffix {suffix or '(none)'!r};"
            f" supported: {', '.join(ANIMATION_SUFFIXES)}"
        )
    if not fps > 0:
        raise PlaidError(f"cannot write animation {path}: fps must be positive, got {fps}")
    if stride < 1:
        raise PlaidError(f"cannot write animation {path}: stride must be >= 1, got {stride}")
    arrays = _check_frames(frames)[::stride]
    rate = fps / stride

    def write(f) -> None:
        if suffix == ".gif":
            _write_gif(arrays, f, rate)
        else:  # ffmpeg writes by name: into the same (temporary) file
            _write_mp4(arrays, Path(f.name), rate)

    # a temporary file beside it, renamed into place; a full disk or a read-only folder is
    # an EnvironmentFault naming the path, and any earlier file stays as it was
    atomic_write(path, write)
    return path
