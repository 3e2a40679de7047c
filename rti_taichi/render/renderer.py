"""Offscreen renderer of the Rayleigh-Taylor picture of Shadloo et al. (2011), Figs. 3-5.

The box ``[0, W] x [0, Hbox]`` is drawn split down the middle:

* left half (``x < W/2``): the fluid particles as filled discs of diameter ``dx``,
  coloured by phase (Okabe-Ito sky blue = light fluid, orange = heavy fluid) on a
  neutral dark background;
* right half (``x >= W/2``): a particle field (pressure, speed or vorticity)
  interpolated onto the pixels with a Shepard-normalised SPH sum using the quintic
  spline, shown as quantised viridis bands with thin darker iso-lines between bands,
  and the interface (0.5 level of the Shepard-interpolated phase) drawn over it as a
  white line with a dark halo.

Around the box there is a margin with the time ``t*``, the case (density ratio,
Reynolds and Bond numbers), a phase legend, a labelled colour bar and a length scale
bar.  Nothing here opens a window: frames are numpy ``uint8`` arrays of shape
``(H, W, 3)`` with even ``H`` and ``W`` (H.264 / yuv420p wants even dimensions).

All pixel work is done by two Taichi kernels (:mod:`.raster`: ``build_grid`` buckets the
particles into a uniform grid, cell rows 3h tall and cells h/2 wide; ``render_box``
gathers, for every pixel, over the cells within 3h), so a frame costs
O(pixels x neighbours), about 20 ms for 20k particles at 720 px on 2 CPU cores.
Both kernels are compiled once per process, whatever the particle count or the number
of :class:`Renderer` objects.  Per-Renderer buffers (the box image and the interpolated
fields) are allocated once in ``__init__``; text is drawn with Pillow on the numpy image
after the kernels (:mod:`.captions`; static text is pre-rendered once).  Colours and
colour ranges: :mod:`.colours`.  This module keeps the names other code imports
(``Renderer``, ``value_range_for``, ``hydrostatic_range``, ``BACKGROUND``,
``PHASE_COLOURS``, ...).

Threshold: ``EMPTY_FRACTION = 1e-3`` of the lattice value of sum_j W_ij (1/dx^2): a
pixel whose Shepard denominator is below it is outside the fluid (background), not a
field value divided by almost nothing.

Importing this module does not start Taichi; the first :meth:`Renderer.render` call goes
through the idempotent ``rti_taichi.sph.runtime.init_taichi()`` (so Taichi is never
auto-initialised with its f32 defaults).
"""

import math
import time
from typing import Mapping, Sequence

import numpy as np

from . import raster
from .captions import FIELD_LABELS as _FIELD_LABELS
from .captions import CaptionsMixin
from .colours import (BACKGROUND, chosen_range, PHASE_COLOURS, VIRIDIS_33, frame_range,  # noqa: F401
                      hydrostatic_range, palette, value_range_for, viridis_levels)
from ..sph.twins import alpha

__all__ = [
    "Renderer",
    "hydrostatic_range",
    "value_range_for",
    "VIRIDIS_33",
    "viridis_levels",
    "PHASE_COLOURS",
    "BACKGROUND",
    "benchmark",
]

EMPTY_FRACTION = 1e-3       # see the module docstring


def _even(n: float) -> int:
    n = int(round(n))
    return n + (n % 2)


class Renderer(CaptionsMixin):
    """Offscreen renderer of one simulation's frames (buffers allocated once).

    Parameters
    ----------
    width, height : box size [m] (the box is ``[0, width] x [0, height]``).
    dx : particle spacing [m] (disc diameter on the left half).
    h : SPH smoothing length [m] (quintic spline, support 3h).
    image_height : total image height in pixels (rounded up to even).
    right_field : 'pressure', 'speed' or 'vorticity' (only used for labels and the
        default colour range; the values themselves come with each frame).
    value_range : fixed (lo, hi) colour range, or None.  With None: pressure uses
        :func:`hydrostatic_range` when ``meta`` has ``rho_heavy`` and ``gravity``;
        otherwise each frame's min/max (vorticity: symmetric +-max|w|, speed: [0, max]).
    meta : optional dict for the caption: density_ratio, reynolds, bond (None values are
        skipped), plus rho_heavy, gravity (pressure range), p_top (pressure offset),
        unit (unit of the right field, shown on the colour bar, e.g. 'Pa'), title.
    n_levels : number of colour bands (default 16; 15 for vorticity so that w = 0 is
        the middle of a band rather than an iso-line).
    draw_isolines, draw_interface : the darker lines between bands / the 0.5 phase line.
    disc_aa : width (px) of the anti-aliasing ramp centred on the disc edges (0 = hard).
    """

    def __init__(self, width: float, height: float, dx: float, h: float,
                 image_height: int = 720, right_field: str = "pressure",
                 value_range: Sequence[float] | None = None,
                 meta: Mapping | None = None, n_levels: int | None = None,
                 draw_isolines: bool = True, draw_interface: bool = True,
                 disc_aa: float = 1.0):
        if right_field not in _FIELD_LABELS:
            raise ValueError(f"right_field must be one of {sorted(_FIELD_LABELS)}, "
                             f"got {right_field!r}")
        if width <= 0 or height <= 0 or dx <= 0 or h <= 0:
            raise ValueError("width, height, dx and h must be positive")
        if n_levels is None:
            # vorticity has a symmetric range: an odd count puts 0 mid-band, so the
            # noisy w ~ 0 regions do not sprout iso-lines
            n_levels = 15 if right_field == "vorticity" else 16
        if n_levels < 2:
            raise ValueError("n_levels must be >= 2")
        self.width = float(width)
        self.height = float(height)
        self.dx = float(dx)
        self.h = float(h)
        self._set_style(right_field, meta, n_levels, draw_isolines, draw_interface, disc_aa)

        self.value_range = chosen_range(value_range, right_field, self.meta, self.height)
        self.last_range: tuple[float, float] | None = None

        self._layout(image_height)

        # ---- bucket grid: cell rows 3h tall, cells h/2 wide ----------------------------
        # (a row of cells is one contiguous range of the sorted particles, so narrow cells
        # trim the candidates per pixel from a 9h x 9h to a 6.5h x 9h window)
        self._set_grid(0.5, 3.0)
        self._slot = np.zeros(1, np.int32)
        self._sorted = np.zeros((4, 1), np.float64)    # xs, ys, ps, vs in cell order
        self._allocate()

        # ---- fonts and the static part of the canvas ----------------------------------
        self._load_fonts()
        self._canvas = np.empty(self.image_shape, np.uint8)
        self._base = self._make_base()

    def _layout(self, image_height: int) -> None:
        """Image, box and panel geometry for a total height of ``image_height`` px."""
        H = _even(max(int(image_height), 64))
        self.font_px = fs = max(10, int(round(H / 40)))
        pad = max(8, int(round(0.035 * H)))
        top = int(round(fs * 1.9))
        bottom = pad
        bh = H - top - bottom
        scale = bh / self.height
        bw = _even(self.width * scale)
        panel_w = int(round(9.5 * fs))
        Wimg = _even(pad + bw + pad + panel_w + pad)
        self.image_shape = (H, Wimg, 3)
        self.box_origin = (top, pad)               # (row, col) of the box's top-left pixel
        self.box_shape = (bh, bw)
        self.scale = scale                          # pixels per metre (vertical)
        self._scale_x = bw / self.width             # = scale up to the even rounding
        self._panel_x = pad + bw + pad
        self._panel_w = Wimg - self._panel_x - pad
        self._pad = pad
        self.line_px = max(1.0, H / 720.0)          # iso/interface line width (px)

    def _allocate(self) -> None:
        """Per-Renderer buffers (the box "image field" and interpolated fields), the
        colour tables and the kernel table."""
        bh, bw = self.box_shape
        self._img = np.zeros((bh, bw, 3), np.uint8)
        self.field = np.zeros((bh, bw), np.float64)        # Shepard-interpolated values
        self.phase_field = np.zeros((bh, bw), np.float64)  # Shepard-interpolated phase
        self.mask = np.zeros((bh, bw), np.int32)           # 1 where the field is defined
        self._wbuf = np.zeros((bh, bw), np.float64)        # scratch: sum W
        self._dbuf = np.zeros((bh, bw), np.float64)        # scratch: nearest disc (px)
        self.lut = viridis_levels(self.n_levels)            # (n_levels, 3) float 0-255
        self.lut_u8 = self.lut.astype(np.uint8)
        self._pal = palette()
        self._wtab = raster.kernel_table(4096)
        # sum_j W_ij dx^2 ~ 1 inside the fluid; call a pixel empty below EMPTY_FRACTION
        # of that, in units of the un-normalised spline (the table's)
        self._wmin = EMPTY_FRACTION / (alpha(self.h) * self.dx ** 2)

    def _set_grid(self, fx: float, fy: float) -> None:
        """Bucket cells of fx*h by fy*h (at least the disc radius)."""
        self._cw = max(fx * self.h, 0.5 * self.dx)
        self._ch = max(fy * self.h, 0.5 * self.dx)
        self._ncx = max(1, int(math.ceil(self.width / self._cw)))
        self._ncy = max(1, int(math.ceil(self.height / self._ch)))
        ncell = self._ncx * self._ncy
        self._count = np.zeros(ncell, np.int32)
        self._start = np.zeros(ncell, np.int32)

    # ---------------------------------------------------------------- geometry helpers
    def world_to_pixel(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) in the full image of the pixel containing the point (x, y)."""
        r0, c0 = self.box_origin
        bh, bw = self.box_shape
        c = min(max(int(math.floor(x * self._scale_x)), 0), bw - 1)
        r = min(max(int(math.floor((self.height - y) * self.scale)), 0), bh - 1)
        return r0 + r, c0 + c

    def box_view(self, image: np.ndarray) -> np.ndarray:
        """The box part of a full image (view)."""
        r0, c0 = self.box_origin
        bh, bw = self.box_shape
        return image[r0:r0 + bh, c0:c0 + bw]

    def level_of(self, value):
        """Colour band index of value(s) for the last rendered range."""
        lo, hi = self.last_range if self.last_range else (self.value_range or (0.0, 1.0))
        fs = (np.asarray(value, np.float64) - lo) / (hi - lo) * self.n_levels
        return np.clip(np.floor(fs), 0, self.n_levels - 1).astype(int)

    # ---------------------------------------------------------------- range
    def _frame_range(self, values: np.ndarray) -> tuple[float, float]:
        if self.value_range is not None:
            return self.value_range
        return frame_range(values, self.right_field)

    # ---------------------------------------------------------------- render
    def render(self, x, y, phase, values, t_star: float) -> np.ndarray:
        """One frame as a new ``(H, W, 3) uint8`` array.

        ``x, y, phase, values``: 1-D arrays over the fluid particles (phase 0 = light,
        anything else = heavy; values = the ``right_field`` per particle).
        """
        box = self.render_box(x, y, phase, values)
        lo, hi = self.last_range
        canvas = self._canvas
        np.copyto(canvas, self._base)
        r0, c0 = self.box_origin
        bh, bw = self.box_shape
        canvas[r0:r0 + bh, c0:c0 + bw] = box
        self._draw_dynamic(canvas, float(t_star), lo, hi)
        return canvas.copy()

    def render_box(self, x, y, phase, values) -> np.ndarray:
        """Run the kernels; returns the box image (internal buffer, reused next call).

        Also fills :attr:`field`, :attr:`phase_field`, :attr:`mask` (right half plus a
        2-pixel strip) and :attr:`last_range`.
        """
        from rti_taichi.sph.runtime import init_taichi

        init_taichi()   # idempotent; never let Taichi auto-initialise in f32
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        y = np.ascontiguousarray(y, dtype=np.float64).ravel()
        phase = np.ascontiguousarray(phase, dtype=np.int32).ravel()
        values = np.ascontiguousarray(values, dtype=np.float64).ravel()
        n = x.size
        if not (y.size == n and phase.size == n and values.size == n):
            raise ValueError("x, y, phase and values must have the same length")
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.all():
            x, y, phase, values = x[ok], y[ok], phase[ok], values[ok]
            n = x.size
        lo, hi = self._frame_range(values)
        self.last_range = (lo, hi)
        rasterise(self, sort_into_grid(self, x, y, phase, values, lo), lo, hi, self.width,
                  self._img)
        return self._img


def sort_into_grid(r, x, y, phase, values, lo: float):
    """The particles (x, y: the plane's coordinates, m) sorted into renderer ``r``'s
    bucket grid (raster.build_grid), non-finite values shown as ``lo``; returns the
    sorted arrays (xs, ys, ps, vs).  The 2-D and the 3-D renderer share it (the same
    buffers: _slot, _sorted, _count, _start and the grid's geometry)."""
    n = x.size
    bad = ~np.isfinite(values)
    if bad.any():
        values = np.where(bad, lo, values)              # NaN values -> lowest band
    if n == 0:                                          # kernels want non-empty arrays
        x = y = values = np.zeros(1)
        phase = np.zeros(1, np.int32)
    if r._slot.size < max(n, 1):
        r._slot = np.zeros(max(n, 1), np.int32)
        r._sorted = np.zeros((4, max(n, 1)), np.float64)
    xs, ys, ps, vs = r._sorted
    raster.build_grid(x, y, phase, values, n, r._cw, r._ch, r._ncx, r._ncy,
                      r._count, r._start, r._slot, xs, ys, ps, vs)
    return xs, ys, ps, vs


def rasterise(r, grid, lo: float, hi: float, split_width: float, img: np.ndarray) -> None:
    """raster.render_box of the sorted particles ``grid`` with renderer ``r``'s layout
    into ``img``: discs left of ``split_width`` (m), the field right of it."""
    xs, ys, ps, vs = grid
    bh, bw = r.box_shape
    raster.render_box(xs, ys, ps, vs, r._start, r._count, r._cw, r._ch, r._ncx, r._ncy,
                      bh, bw, r._scale_x, r.scale, split_width, r.height,
                      0.5 * r.dx, r.disc_aa, r.h, r._wmin,
                      lo, hi, r.n_levels, r.line_px, 1.5 * r.line_px,
                      int(r.draw_isolines), int(r.draw_interface),
                      r.lut, r._pal, r._wtab,
                      r.field, r.phase_field, r._wbuf, r._dbuf, r.mask, img)


# --------------------------------------------------------------------------------------
# demo / timing
# --------------------------------------------------------------------------------------

def demo_state(n: int = 20000, width: float = 1.0, height: float = 2.0, rho_light: float = 1.0,
               rho_heavy: float = 1.8, g: float = 9.81, amp: float = 0.15, t: float = 0.8,
               jitter: float = 0.0, seed: int = 0):
    """A synthetic RTI-like state on a lattice: (x, y, phase, p, speed, vort, dx, h).

    Heavy fluid above a mushroom-like interface; the pressure is hydrostatic for that
    layering (p = 0 at the lid) and the velocity a single cellular vortex pair.  Only for
    pictures and timings; it is not a solution of anything.  ``jitter`` displaces the
    lattice randomly by that fraction of dx (a disordered, simulation-like arrangement).
    """
    dx = math.sqrt(width * height / n)
    nx, ny = int(round(width / dx)), int(round(height / dx))
    dx = width / nx
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * (height / ny))
    x, y = X.ravel(), Y.ravel()
    if jitter:
        rng = np.random.default_rng(seed)
        x = np.clip(x + jitter * dx * rng.standard_normal(x.size), 0.0, width)
        y = np.clip(y + jitter * dx * rng.standard_normal(y.size), 0.0, height)
    xi = 2 * np.pi * x / width
    y_if = 0.5 * height - amp * (1 + 3 * t) * np.cos(xi)              # spike at x = 0, W
    # roll-up: the light fluid's bubble cap curls over near x = W/2 (a tilted band)
    cap = np.exp(-((x - 0.5 * width) / (0.18 * width)) ** 2) * 0.25 * t
    phase = (y > y_if + cap * np.sin(3 * xi)).astype(np.int32)
    y_mid = y_if + cap * np.sin(3 * xi)
    # hydrostatic p for heavy above y_mid, light below (p = 0 at y = height)
    p = g * np.where(y > y_mid, rho_heavy * (height - y),
                     rho_heavy * (height - y_mid) + rho_light * (y_mid - y))
    psi = np.sin(np.pi * x / width * 2) * np.sin(np.pi * y / height)   # stream function
    u = 0.2 * np.pi / height * np.sin(2 * np.pi * x / width) * np.cos(np.pi * y / height)
    v = -0.2 * 2 * np.pi / width * np.cos(2 * np.pi * x / width) * np.sin(np.pi * y / height)
    speed = np.hypot(u, v)
    vort = 0.2 * psi * ((2 * np.pi / width) ** 2 + (np.pi / height) ** 2)
    return x, y, phase, p, speed, vort, dx, 1.3 * dx


def benchmark(n: int = 20000, image_height: int = 720, repeats: int = 20,
              right_field: str = "pressure", save: str | None = None) -> dict:
    """Time :meth:`Renderer.render` (after a warm-up frame that compiles the kernels)."""
    from rti_taichi.sph.runtime import init_taichi

    init_taichi()
    x, y, phase, p, speed, vort, dx, h = demo_state(n, t=0.8, jitter=0.15)
    vals = {"pressure": p, "speed": speed, "vorticity": vort}[right_field]
    meta = dict(density_ratio=1.8, reynolds=420, bond=250, rho_heavy=1.8, gravity=9.81)
    t0 = time.perf_counter()
    rd = Renderer(1.0, 2.0, dx, h, image_height=image_height, right_field=right_field,
                  meta=meta)
    t1 = time.perf_counter()
    img = rd.render(x, y, phase, vals, 1.25)
    t2 = time.perf_counter()
    times, ktimes = [], []
    for _ in range(repeats):
        a = time.perf_counter()
        img = rd.render(x, y, phase, vals, 1.25)
        times.append(time.perf_counter() - a)
    for _ in range(repeats):     # kernels only (no text, no canvas)
        a = time.perf_counter()
        rd.render_box(x, y, phase, vals)
        ktimes.append(time.perf_counter() - a)
    if save:
        from rti_taichi.io.video import save_png
        save_png(img, save)
    return dict(n=x.size, image_shape=img.shape, init_s=t1 - t0, first_frame_s=t2 - t1,
                frame_ms_median=1e3 * float(np.median(times)),
                frame_ms_min=1e3 * float(np.min(times)),
                kernels_ms_median=1e3 * float(np.median(ktimes)))


if __name__ == "__main__":   # python -m rti_taichi.render.renderer [n] [image_height]
    import sys

    n_ = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    hh = int(sys.argv[2]) if len(sys.argv) > 2 else 720
    print(benchmark(n_, hh, save="/tmp/render_sample.png"))
