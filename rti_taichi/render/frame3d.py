"""Offscreen frames of a 3-D run: the mid-plane as the 2-D frames draw a box, and the
interface in perspective.

Three panels side by side, then the 2-D frames' side panel (t*, the case, the phase
legend, the field's colour bar, a length scale):

1. **phases** of the particles in the mid-plane slab ``|y - y_mid| < dx/2`` (``y_mid`` the
   lattice layer nearest D/2, fixed for the run so the slab does not jump between layers
   from frame to frame), drawn in the x-z plane (z up) as the 2-D frame's left half:
   discs of diameter dx in the phase colours;
2. **the field** (pressure by default) of the same particles, as the 2-D frame's right
   half: Shepard-interpolated quantised viridis bands, iso-lines, the interface line;
3. **the interface** in 3-D: the surface of
   :func:`rti_taichi.analysis.interface.interface_surface` (the same definition as the run's
   ``interface_t<T>.ply``) drawn by :mod:`.surface` -- shaded, coloured by height (bar at
   the bottom of the panel), with the box's edges and the mid-plane's outline faintly.

The slab panels reuse :mod:`.raster`'s kernels (the 2-D renderer's; compiled once per
process for both): ``render_box`` splits its box at ``width / 2`` into discs (left) and
field (right), so passing ``2 W`` draws the whole plane as discs and ``0`` the whole
plane as field.  A slab of thickness dx holds one lattice layer, i.e. 1/dx^2 particles per
unit area of the plane, what the 2-D kernels' empty-pixel threshold expects.

Cost per frame (:func:`benchmark`: the synthetic state, 720 x 1364 px, 2 CPU cores, medians
of 7): 65k particles (32 x 32 x 64) 83 ms -- slabs 19, surface 21, view 39, text 3 --
and 221k (48 x 48 x 96) 129 ms (surface 62).  With surface cells of dx/2
(``surface_refine=2``, as the .ply files) 158 ms and 418 ms: the FFT grows 8-fold.  So
the frames use cells of dx, which also look better: the wider deposit smooths the
lattice's staircase, which at dx/2 shows in the shading as ripples (looked at side by
side on the synthetic state).

Importing this module does not start Taichi; :meth:`Renderer3D.render` calls the
idempotent ``rti_taichi.sph.runtime.init_taichi()`` first.
"""
from __future__ import annotations

import math
import time
from typing import Mapping, Sequence

import numpy as np
from PIL import Image, ImageDraw

from . import raster
from .captions import FIELD_LABELS, CaptionsMixin, tick_labels
from .colours import (BACKGROUND, FRAME, MARGIN, TEXT, chosen_range, frame_range, palette,
                      viridis_levels)
from .renderer import EMPTY_FRACTION, _even, rasterise, sort_into_grid
from .surface import Camera, SurfaceView
from ..sph.twins import alpha

__all__ = ["Renderer3D", "mid_plane", "synthetic_state", "benchmark"]

SURFACE_REFINE = 1         # frames: surface cells of dx (files: dx/2); see the docstring
MIN_Z_SPAN_DX = 2.0        # the height colours span at least 2 dx: a flat interface is
#                            not coloured by its lattice-scale ripples
MID_PLANE_RGB = (120.0, 200.0, 255.0)   # the slab's outline in the 3-D view (light blue)
MID_PLANE_ALPHA = (0.45, 0.18)          # in front of / behind the surface
HEIGHT_TEXT = (225, 225, 225)           # labels on the dark 3-D panel


def _geometry(box, image_height: int) -> tuple:
    """(image rows, image columns, font px, pad, caption height, slab height, slab
    width, view width, side panel's x) of a frame of the box (W, D, H) (m), the 2-D
    renderer's margins and fonts; the perspective panel is as tall as the slabs and as
    wide as the projected box."""
    width, height = box[0], box[2]
    H = _even(max(int(image_height), 64))
    fs = max(10, int(round(H / 40)))
    pad = max(8, int(round(0.035 * H)))
    top = int(round(fs * 1.9))
    bh = H - top - pad
    bw = _even(width * (bh / height))
    vw = _even(bh * Camera.aspect(box))
    panel_x = pad + 2 * (bw + pad) + vw + pad
    return H, _even(panel_x + int(round(9.5 * fs)) + pad), fs, pad, top, bh, bw, vw, panel_x


def frame_shape(box, image_height: int) -> tuple[int, int]:
    """(rows, columns) of a 3-D frame of the box (W, D, H) (m), without a renderer (the
    dry run's estimate)."""
    return _geometry(box, image_height)[:2]


def mid_plane(depth: float, dx: float) -> float:
    """The y [m] of the lattice layer (y = (j + 1/2) dx) nearest to depth / 2."""
    j = math.floor(0.5 * depth / dx)
    return min((j + 0.5) * dx, depth - 0.5 * dx)


class Renderer3D(CaptionsMixin):
    """Offscreen renderer of a 3-D run's frames (buffers allocated once).

    Parameters
    ----------
    width, depth, height : box size W (x), D (y), H (z, vertical) [m]; walls at 0 and W,
        D, H.
    dx : particle spacing [m]; h : smoothing length [m] (quintic spline, support 3h).
    image_height : total image height in pixels (rounded up to even).
    right_field, value_range, meta, n_levels, draw_isolines, draw_interface, disc_aa :
        as :class:`rti_taichi.render.renderer.Renderer` (the field panel is its right half
        over the whole plane; ``value_range`` for pressure: the hydrostatic range of the
        box's height H).
    periodic : the case's sides (x and y) are periodic (the surface's smoothing wraps).
    surface_refine : surface grid cells of dx / surface_refine.
    z_range : fixed (lo, hi) [m] of the surface's height colours, or None (each frame's
        lowest and highest vertex, at least MIN_Z_SPAN_DX dx apart).
    """

    def __init__(self, width: float, depth: float, height: float, dx: float, h: float,
                 image_height: int = 720, right_field: str = "pressure",
                 value_range: Sequence[float] | None = None, meta: Mapping | None = None,
                 n_levels: int | None = None, draw_isolines: bool = True,
                 draw_interface: bool = True, disc_aa: float = 1.0,
                 periodic: bool = False, surface_refine: int = SURFACE_REFINE,
                 z_range: Sequence[float] | None = None):
        if right_field not in FIELD_LABELS:
            raise ValueError(f"right_field must be one of {sorted(FIELD_LABELS)}, "
                             f"got {right_field!r}")
        if min(width, depth, height, dx, h) <= 0:
            raise ValueError("width, depth, height, dx and h must be positive")
        if n_levels is None:
            n_levels = 15 if right_field == "vorticity" else 16   # as the 2-D renderer
        if n_levels < 2:
            raise ValueError("n_levels must be >= 2")
        self.width, self.depth, self.height = float(width), float(depth), float(height)
        self.box = (self.width, self.depth, self.height)
        self.dx, self.h = float(dx), float(h)
        self._set_style(right_field, meta, n_levels, draw_isolines, draw_interface, disc_aa)
        self.periodic = bool(periodic)
        self.surface_refine = int(surface_refine)
        self.z_range = None if z_range is None else (float(z_range[0]), float(z_range[1]))
        self.y_mid = mid_plane(self.depth, self.dx)
        self.value_range = chosen_range(value_range, right_field, self.meta, self.height)
        self.last_range: tuple[float, float] | None = None
        self.last_z_range: tuple[float, float] | None = None
        self.last_surface: tuple[np.ndarray, np.ndarray] | None = None
        self.timings: dict[str, float] = {}

        self._layout(image_height)
        self._allocate()
        self._load_fonts()
        self._canvas = np.empty(self.image_shape, np.uint8)
        self._base = self._make_base()

    # ---------------------------------------------------------------- layout
    def _layout(self, image_height: int) -> None:
        """Image and panel geometry (the 2-D renderer's margins and fonts)."""
        H, Wimg, fs, pad, top, bh, bw, vw, panel_x = _geometry(self.box, image_height)
        self.font_px = fs
        scale = bh / self.height
        self._bar_h = int(round(2.4 * fs))       # height-colour bar strip under the view
        cols = [pad, pad + bw + pad, pad + 2 * (bw + pad)]
        self._panel_x = panel_x
        self.image_shape = (H, Wimg, 3)
        self.box_origin = (top, cols[0])          # the phases panel (captions' reference)
        self.box_shape = (bh, bw)
        self.field_origin = (top, cols[1])
        self.view_origin = (top, cols[2])
        self.view_shape = (bh, vw)
        self.scale = scale
        self._scale_x = bw / self.width
        self._panel_w = Wimg - self._panel_x - pad
        self._pad = pad
        self.line_px = max(1.0, H / 720.0)

    def _allocate(self) -> None:
        bh, bw = self.box_shape
        self._img_phase = np.zeros((bh, bw, 3), np.uint8)
        self._img_field = np.zeros((bh, bw, 3), np.uint8)
        self.field = np.zeros((bh, bw), np.float64)
        self.phase_field = np.zeros((bh, bw), np.float64)
        self.mask = np.zeros((bh, bw), np.int32)
        self._wbuf = np.zeros((bh, bw), np.float64)
        self._dbuf = np.zeros((bh, bw), np.float64)
        self.lut = viridis_levels(self.n_levels)
        self._pal = palette()
        self._wtab = raster.kernel_table(4096)
        self._wmin = EMPTY_FRACTION / (alpha(self.h) * self.dx ** 2)   # as in 2-D
        # bucket cells as the 2-D renderer's (rows 3h tall, cells h/2 wide)
        self._cw = max(0.5 * self.h, 0.5 * self.dx)
        self._ch = max(3.0 * self.h, 0.5 * self.dx)
        self._ncx = max(1, int(math.ceil(self.width / self._cw)))
        self._ncy = max(1, int(math.ceil(self.height / self._ch)))
        self._count = np.zeros(self._ncx * self._ncy, np.int32)
        self._start = np.zeros(self._ncx * self._ncy, np.int32)
        self._slot = np.zeros(1, np.int32)
        self._sorted = np.zeros((4, 1), np.float64)
        # the view: the mid-plane's outline as extra lines
        W, H, y = self.width, self.height, self.y_mid
        rect = [(0, 0), (W, 0), (W, H), (0, H), (0, 0)]
        mid = [((np.array([a[0], y, a[1]]), np.array([b[0], y, b[1]])), MID_PLANE_RGB,
                *MID_PLANE_ALPHA) for a, b in zip(rect[:-1], rect[1:])]
        vh, vw = self.view_shape
        self._view = SurfaceView(self.box, (vh - self._bar_h, vw), BACKGROUND, mid)

    # ---------------------------------------------------------------- static canvas
    def _make_base(self) -> np.ndarray:
        base = np.empty(self.image_shape, np.uint8)
        base[:] = MARGIN
        im = Image.fromarray(base)
        dr = ImageDraw.Draw(im)
        fs = self.font_px
        lw = max(1, int(round(self.line_px)))
        bh, bw = self.box_shape
        _, vw = self.view_shape
        y_txt = f"y = {self.y_mid:.3g} m"
        labels = (("phases, " + y_txt, self.box_origin, bw),
                  (FIELD_LABELS[self.right_field][0 if self._unicode else 1] + ", " + y_txt,
                   self.field_origin, bw),
                  ("interface C = 0.5, 3-D", self.view_origin, vw))
        for text, (r0, c0), w in labels:
            dr.rectangle([c0 - lw, r0 - lw, c0 + w - 1 + lw, r0 + bh - 1 + lw],
                         outline=FRAME, width=lw)
            dr.text((c0 + 0.5 * w, r0 - lw - 0.35 * fs), text, fill=TEXT,
                    font=self._font_small, anchor="ms")
        r0, c0 = self.view_origin
        base = np.asarray(im, dtype=np.uint8).copy()
        base[r0:r0 + bh, c0:c0 + vw] = BACKGROUND
        im = Image.fromarray(base)
        self._draw_side_panel(ImageDraw.Draw(im))
        return np.asarray(im, dtype=np.uint8).copy()

    def _draw_height_bar(self, canvas: np.ndarray, zlo: float, zhi: float) -> None:
        """The height colours' bar with its range, in the strip under the view."""
        r0, c0 = self.view_origin
        bh, vw = self.view_shape
        fs = self.font_px
        strip = canvas[r0 + bh - self._bar_h:r0 + bh, c0:c0 + vw]
        x0, x1 = int(round(0.30 * vw)), int(round(0.70 * vw))
        yb, hb = int(round(0.25 * fs)), max(6, int(round(0.55 * fs)))
        lut = self._view.lut
        t = np.linspace(0.0, 1.0, x1 - x0)
        strip[yb:yb + hb, x0:x1] = np.round(lut[np.round(t * (len(lut) - 1)).astype(int)]
                                            ).astype(np.uint8)[None]
        im = Image.fromarray(strip)
        dr = ImageDraw.Draw(im)
        (lo_t, hi_t), _ = tick_labels([zlo, zhi], self._unicode)
        ym = yb + hb // 2
        dr.text((x0 - int(0.4 * fs), ym), lo_t, fill=HEIGHT_TEXT, font=self._font_small,
                anchor="rm")
        dr.text((x1 + int(0.4 * fs), ym), hi_t + " m", fill=HEIGHT_TEXT,
                font=self._font_small, anchor="lm")
        dr.text((0.5 * (x0 + x1), yb + hb + int(0.15 * fs)), "height z", fill=HEIGHT_TEXT,
                font=self._font_small, anchor="mt")
        strip[...] = np.asarray(im)

    # ---------------------------------------------------------------- geometry helpers
    def slab_pixel(self, x: float, z: float, panel: int = 0) -> tuple[int, int]:
        """(row, col) in the full image of the point (x, z) of the mid-plane in panel 0
        (phases) or 1 (field)."""
        r0, c0 = self.box_origin if panel == 0 else self.field_origin
        bh, bw = self.box_shape
        c = min(max(int(math.floor(x * self._scale_x)), 0), bw - 1)
        r = min(max(int(math.floor((self.height - z) * self.scale)), 0), bh - 1)
        return r0 + r, c0 + c

    def panel_views(self, image: np.ndarray):
        """(phases, field, view) parts of a full image (views)."""
        bh, bw = self.box_shape
        _, vw = self.view_shape
        out = []
        for (r0, c0), w in ((self.box_origin, bw), (self.field_origin, bw),
                            (self.view_origin, vw)):
            out.append(image[r0:r0 + bh, c0:c0 + w])
        return tuple(out)

    # ---------------------------------------------------------------- render
    def render(self, x, y, z, phase, values, t_star: float) -> np.ndarray:
        """One frame as a new ``(H, W, 3) uint8`` array.

        ``x, y, z, phase, values``: 1-D arrays over the fluid particles [m] (z vertical;
        phase 0 = light, anything else = heavy; values = the ``right_field``)."""
        from rti_taichi.sph.runtime import init_taichi

        init_taichi()   # idempotent; never let Taichi auto-initialise in f32
        t0 = time.perf_counter()
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        y = np.ascontiguousarray(y, dtype=np.float64).ravel()
        z = np.ascontiguousarray(z, dtype=np.float64).ravel()
        phase = np.ascontiguousarray(phase, dtype=np.int32).ravel()
        values = np.ascontiguousarray(values, dtype=np.float64).ravel()
        n = x.size
        if not (y.size == n and z.size == n and phase.size == n and values.size == n):
            raise ValueError("x, y, z, phase and values must have the same length")
        ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        if not ok.all():
            x, y, z, phase, values = x[ok], y[ok], z[ok], phase[ok], values[ok]
        slab = np.abs(y - self.y_mid) < 0.5 * self.dx
        self._render_slab(x[slab], z[slab], phase[slab], values[slab])
        t1 = time.perf_counter()
        verts, faces = self._surface(x, y, z, phase)
        t2 = time.perf_counter()
        view = self._view.render(verts, faces, self.last_z_range)
        t3 = time.perf_counter()
        canvas = self._canvas
        np.copyto(canvas, self._base)
        bh, bw = self.box_shape
        for (r0, c0), img in ((self.box_origin, self._img_phase),
                              (self.field_origin, self._img_field)):
            canvas[r0:r0 + bh, c0:c0 + bw] = img
        r0, c0 = self.view_origin
        vh, vw = view.shape[:2]
        canvas[r0:r0 + vh, c0:c0 + vw] = view
        self._draw_height_bar(canvas, *self.last_z_range)
        lo, hi = self.last_range
        self._draw_dynamic(canvas, float(t_star), lo, hi)
        t4 = time.perf_counter()
        self.timings = dict(slab_s=t1 - t0, surface_s=t2 - t1, view_s=t3 - t2,
                            captions_s=t4 - t3)
        return canvas.copy()

    def _surface(self, x, y, z, phase):
        from ..analysis.interface import interface_surface

        verts, faces = interface_surface(x, y, z, phase, self.box, self.dx, self.h,
                                         self.periodic, refine=self.surface_refine)
        self.last_surface = (verts, faces)
        if self.z_range is not None:
            self.last_z_range = self.z_range
        elif len(verts):
            lo, hi = float(verts[:, 2].min()), float(verts[:, 2].max())
            half = max(0.5 * (hi - lo), 0.5 * MIN_Z_SPAN_DX * self.dx)
            mid = 0.5 * (lo + hi)
            self.last_z_range = (mid - half, mid + half)
        else:
            self.last_z_range = (0.0, self.height)
        return verts, faces

    def _render_slab(self, xs, zs, ps, vs) -> None:
        """The phases and field panels of the slab's particles (x, z in the plane)."""
        if self.value_range is not None:
            lo, hi = self.value_range
        else:
            lo, hi = frame_range(vs, self.right_field)
        self.last_range = (lo, hi)
        grid = sort_into_grid(self, xs, zs, ps, vs, lo)
        # render_box splits at width / 2: 2W -> all discs, 0 -> all field
        for split_width, img in ((2.0 * self.width, self._img_phase),
                                 (0.0, self._img_field)):
            rasterise(self, grid, lo, hi, split_width, img)


# --------------------------------------------------------------------------------------
# synthetic state / timing
# --------------------------------------------------------------------------------------

def synthetic_state(n: int = 32, width: float = 1.0, depth: float = 1.0,
                    height: float = 2.0, amp: float = 0.1, rho_light: float = 1.0,
                    rho_heavy: float = 1.8, g: float = 1.0):
    """The 3-D benchmark's initial state on a cubic lattice, n particles across W:
    (x, y, z, phase, p, dx).  Heavy above z = H/2 - amp cos(2 pi x/W) cos(2 pi y/D) (a
    spike at the centre and the corners, bubbles at the side walls' mid-points), hydrostatic
    pressure with p = 0 at the lid [Pa]."""
    dx = width / n
    axes = [(np.arange(int(round(L / dx))) + 0.5) * dx for L in (width, depth, height)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    x, y, z = X.ravel(), Y.ravel(), Z.ravel()
    k_x, k_y = 2 * np.pi / width, 2 * np.pi / depth
    z_if = 0.5 * height - amp * np.cos(k_x * x) * np.cos(k_y * y)
    phase = (z > z_if).astype(np.int32)
    p = g * np.where(z > z_if, rho_heavy * (height - z),
                     rho_heavy * (height - z_if) + rho_light * (z_if - z))
    return x, y, z, phase, p, dx


def benchmark(n: int = 32, image_height: int = 720, repeats: int = 5,
              save: str | None = None, **kwargs) -> dict:
    """Time :meth:`Renderer3D.render` on :func:`synthetic_state` (after a warm-up frame
    that compiles the kernels): median and minimum per frame, and the parts."""
    from rti_taichi.sph.runtime import init_taichi

    init_taichi()
    x, y, z, phase, p, dx = synthetic_state(n, amp=0.15)
    meta = dict(density_ratio=1.8, reynolds=420, rho_heavy=1.8, gravity=1.0)
    rd = Renderer3D(1.0, 1.0, 2.0, dx, dx, image_height=image_height, meta=meta, **kwargs)
    img = rd.render(x, y, z, phase, p, 0.0)
    times, parts = [], []
    for _ in range(repeats):
        a = time.perf_counter()
        img = rd.render(x, y, z, phase, p, 0.0)
        times.append(time.perf_counter() - a)
        parts.append(rd.timings)
    if save:
        from rti_taichi.io.video import save_png
        save_png(img, save)
    med = {k: 1e3 * float(np.median([t[k] for t in parts])) for k in parts[0]}
    return dict(n=x.size, image_shape=img.shape,
                frame_ms_median=1e3 * float(np.median(times)),
                frame_ms_min=1e3 * float(np.min(times)),
                parts_ms_median={k.replace("_s", ""): round(v, 1) for k, v in med.items()})


if __name__ == "__main__":   # python -m rti_taichi.render.frame3d [n] [image_height]
    import sys

    n_ = int(sys.argv[1]) if len(sys.argv) > 1 else 32
    hh = int(sys.argv[2]) if len(sys.argv) > 2 else 720
    print(benchmark(n_, hh, save=f"/tmp/render3d_{n_}.png"))
