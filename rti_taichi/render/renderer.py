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

All pixel work is done by two Taichi kernels (:func:`_build_grid` buckets the
particles into a uniform grid, cell rows 3h tall and cells h/2 wide; :func:`_render_box`
gathers, for every pixel, over the cells within 3h), so a frame costs
O(pixels x neighbours), about 20 ms for 20k particles at 720 px on 2 CPU cores.
Every kernel argument is a numpy array passed through ``ti.types.ndarray()`` or a
scalar, so both kernels are compiled once per process, whatever the particle count or
the number of :class:`Renderer` objects.  Per-Renderer buffers (the box image and the
interpolated fields) are allocated once in ``__init__``; text is drawn with Pillow
on the numpy image after the kernels (static text is pre-rendered once).

Importing this module does not start Taichi; the first :meth:`Renderer.render` call goes
through the idempotent ``rti_taichi.sph.runtime.init_taichi()`` (so Taichi is never
auto-initialised with its f32 defaults).
"""
import math
import time
from typing import Mapping, Sequence

import numpy as np
import taichi as ti
from PIL import Image, ImageDraw, ImageFont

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

# --------------------------------------------------------------------------------------
# colours
# --------------------------------------------------------------------------------------

#: matplotlib's viridis sampled at 33 equally spaced points (0, 1/32, ..., 1), 0-255.
VIRIDIS_33 = np.array([
    [68, 1, 84], [71, 13, 96], [72, 24, 106], [72, 35, 116], [71, 45, 123],
    [69, 55, 129], [66, 64, 134], [62, 73, 137], [59, 82, 139], [55, 91, 141],
    [51, 99, 141], [47, 107, 142], [44, 114, 142], [41, 122, 142], [38, 130, 142],
    [35, 137, 142], [33, 145, 140], [31, 152, 139], [31, 160, 136], [34, 167, 133],
    [40, 174, 128], [50, 182, 122], [63, 188, 115], [78, 195, 107], [94, 201, 98],
    [112, 207, 87], [132, 212, 75], [152, 216, 62], [173, 220, 48], [194, 223, 35],
    [216, 226, 25], [236, 229, 27], [253, 231, 37],
], dtype=np.float64)

#: Okabe-Ito colours: index 0 = light phase (sky blue), 1 = heavy phase (orange).
PHASE_COLOURS = np.array([[86, 180, 233], [230, 159, 0]], dtype=np.uint8)
#: Empty box pixels (gaps between discs, no fluid): neutral dark grey.
BACKGROUND = np.array([38, 38, 38], dtype=np.uint8)
_MARGIN = np.array([255, 255, 255], dtype=np.uint8)
_TEXT = (25, 25, 25)
_FRAME = (90, 90, 90)
_IFACE_CORE = (255, 255, 255)
_IFACE_HALO = (20, 20, 20)
_ISO_DARKEN = 0.55          # iso-line colour = band colour * (1 - 0.45)

_FIELD_LABELS = {
    # (unicode label, ascii fallback)
    "pressure": ("pressure p", "pressure p"),
    "speed": ("speed |u|", "speed |u|"),
    "vorticity": ("vorticity \u03c9", "vorticity w"),
}


def viridis_levels(n: int) -> np.ndarray:
    """``n`` viridis colours (float 0-255, shape (n, 3)) sampled at the band centres."""
    t = (np.arange(n) + 0.5) / n * 32.0
    i0 = np.clip(np.floor(t).astype(int), 0, 31)
    w = (t - i0)[:, None]
    return np.round((1.0 - w) * VIRIDIS_33[i0] + w * VIRIDIS_33[i0 + 1])


def hydrostatic_range(rho_heavy: float, gravity: float, height: float,
                      p_top: float = 0.0) -> tuple[float, float]:
    """Fixed pressure colour range ``[p_top, p_top + rho_heavy*|g|*height]``.

    This bounds the hydrostatic pressure of any stratification of the two fluids in a
    box of the given height (the heavy fluid everywhere is the extreme case), so the
    colours mean the same thing in every frame of a movie.
    """
    p0 = float(p_top)
    return (p0, p0 + float(rho_heavy) * abs(float(gravity)) * float(height))


def value_range_for(field: str, meta: Mapping | None, height: float):
    """The fixed colour range to use for ``field``, or None for per-frame ranges.

    Pressure with ``meta['rho_heavy']`` and ``meta['gravity']``: :func:`hydrostatic_range`
    (with ``meta.get('p_top', 0)``; the solver fixes p = 0 on the top wall).  Speed and
    vorticity have no natural a-priori scale here: None.
    """
    m = meta or {}
    if field == "pressure" and m.get("rho_heavy") is not None and m.get("gravity") is not None:
        if float(m["rho_heavy"]) * abs(float(m["gravity"])) > 0:
            return hydrostatic_range(m["rho_heavy"], m["gravity"], height, m.get("p_top") or 0.0)
    return None


def _nice_length(limit: float) -> float:
    """Largest 1, 2 or 5 x 10^k not above ``limit``."""
    if limit <= 0:
        return 0.0
    k = math.floor(math.log10(limit))
    best = 10.0 ** k
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k <= limit * (1 + 1e-12):
            best = m * 10.0 ** k
    return best


def _fmt_length(v: float) -> str:
    if v >= 1:
        return f"{v:g} m"
    if v >= 0.01:
        return f"{v * 100:g} cm"
    return f"{v * 1000:g} mm"


_SUPERSCRIPT = str.maketrans(
    "-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def _tick_labels(values: Sequence[float], unicode: bool = True) -> tuple[list[str], str]:
    """Labels for colour-bar ticks and a common multiplier ('' or e.g. '\u00d710\u2074').

    Values of magnitude >= 1e4 or < 1e-2 are shown as mantissas of a shared power of ten,
    so the labels stay short (the bar is narrow)."""
    vals = [float(v) for v in values]
    top = max((abs(v) for v in vals), default=0.0)
    e = 0
    if top > 0 and (top >= 1e4 or top < 1e-2):
        e = int(math.floor(math.log10(top)))
    out = []
    for v in vals:
        m = v / 10.0 ** e
        if abs(m) < 1e-12 * max(top / 10.0 ** e, 1e-300):
            t = "0"
        elif abs(m) >= 1000:
            t = f"{m:.0f}"
        else:
            t = f"{m:.3g}"
        out.append(t.replace("-", "\u2212") if unicode else t)
    if e == 0:
        return out, ""
    mult = ("\u00d710" + str(e).translate(_SUPERSCRIPT)) if unicode else f"x 1e{e}"
    return out, mult


# --------------------------------------------------------------------------------------
# fonts
# --------------------------------------------------------------------------------------

def _load_font(size: int):
    """(font, unicode_ok).  DejaVu Sans if the system has it, else Pillow's default."""
    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size), True
        except OSError:
            pass
    try:
        return ImageFont.load_default(size=size), False   # Pillow >= 10.1 (FreeType)
    except TypeError:
        return ImageFont.load_default(), False            # old bitmap font


# --------------------------------------------------------------------------------------
# Taichi kernels (compiled once per process: only ndarray and scalar arguments)
# --------------------------------------------------------------------------------------

_f64_1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_i32_1 = ti.types.ndarray(dtype=ti.i32, ndim=1)
_f64_2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
_i32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
_u8_3 = ti.types.ndarray(dtype=ti.u8, ndim=3)


@ti.func
def _cell_of(v, cell, n):
    c = ti.cast(ti.floor(v / cell), ti.i32)
    return ti.min(ti.max(c, 0), n - 1)


@ti.func
def _to_u8(v):
    return ti.cast(ti.cast(ti.min(ti.max(v, 0.0), 255.0) + 0.5, ti.i32), ti.u8)


@ti.kernel
def _build_grid(x: _f64_1, y: _f64_1, phase: _i32_1, val: _f64_1, n: ti.i32,
                cw: ti.f64, ch: ti.f64, ncx: ti.i32, ncy: ti.i32, count: _i32_1, start: _i32_1, slot: _i32_1,
                xs: _f64_1, ys: _f64_1, ps: _f64_1, vs: _f64_1):
    """Counting sort of the particles into a uniform grid (row-major cells).

    Writes the particle data in cell order (xs, ys, ps = 0/1 phase, vs) so that the
    pixel kernel reads them contiguously; cell ``c`` holds ``start[c] .. start[c] +
    count[c] - 1`` and a row of cells is one contiguous range.
    """
    for c in range(ncx * ncy):
        count[c] = 0
    for i in range(n):
        c = _cell_of(y[i], ch, ncy) * ncx + _cell_of(x[i], cw, ncx)
        slot[i] = ti.atomic_add(count[c], 1)
    ti.loop_config(serialize=True)
    for c in range(ncx * ncy):          # exclusive prefix sum (~1e3 cells: trivial)
        if c == 0:
            start[c] = 0
        else:
            start[c] = start[c - 1] + count[c - 1]
    for i in range(n):
        c = _cell_of(y[i], ch, ncy) * ncx + _cell_of(x[i], cw, ncx)
        k = start[c] + slot[i]
        xs[k] = x[i]
        ys[k] = y[i]
        ps[k] = 1.0 if phase[i] != 0 else 0.0
        vs[k] = val[i]


@ti.func
def _quintic(q):
    """Un-normalised quintic spline (3-q)^5 - 6(2-q)^5 + 15(1-q)^5 for q = r/h (0 for
    q >= 3).  Branch-free: the (.)_+ terms are clamped at 0."""
    a = ti.max(3.0 - q, 0.0)
    b = ti.max(2.0 - q, 0.0)
    c = ti.max(1.0 - q, 0.0)
    a2 = a * a
    b2 = b * b
    c2 = c * c
    return a2 * a2 * a - 6.0 * b2 * b2 * b + 15.0 * c2 * c2 * c


@ti.func
def _pixel_grad(buf: ti.template(), mbuf: ti.template(), r, c, bh, bw):
    """|grad| of a pixel buffer in value per pixel: central differences, one-sided next
    to pixels where the field is undefined (mbuf == 0) or outside the box."""
    f0 = buf[r, c]
    fl = f0
    fr = f0
    fu = f0
    fd = f0
    nx = 0
    ny = 0
    if c > 0:
        if mbuf[r, c - 1] == 1:
            fl = buf[r, c - 1]
            nx += 1
    if c < bw - 1:
        if mbuf[r, c + 1] == 1:
            fr = buf[r, c + 1]
            nx += 1
    if r > 0:
        if mbuf[r - 1, c] == 1:
            fu = buf[r - 1, c]
            ny += 1
    if r < bh - 1:
        if mbuf[r + 1, c] == 1:
            fd = buf[r + 1, c]
            ny += 1
    gx = (fr - fl) / ti.max(nx, 1)
    gy = (fd - fu) / ti.max(ny, 1)
    return ti.sqrt(gx * gx + gy * gy)


@ti.kernel
def _render_box(xs: _f64_1, ys: _f64_1, ps: _f64_1, vs: _f64_1,
                start: _i32_1, count: _i32_1,
                cw: ti.f64, ch: ti.f64, ncx: ti.i32, ncy: ti.i32,
                bh: ti.i32, bw: ti.i32, scale: ti.f64, scale_y: ti.f64,
                width: ti.f64, height: ti.f64,
                r_disc: ti.f64, disc_aa: ti.f64, h: ti.f64, wmin: ti.f64,
                lo: ti.f64, hi: ti.f64, nlev: ti.i32, lw_iso: ti.f64, lw_if: ti.f64,
                draw_iso: ti.i32, draw_iface: ti.i32,
                lut: _f64_2, pal: _f64_2, wtab: _f64_1,
                fbuf: _f64_2, pbuf: _f64_2, wbuf: _f64_2, dbuf: _f64_2, mbuf: _i32_2,
                img: _u8_3):
    """Box image: discs on the left half, banded Shepard field on the right half.

    Parallel over pixel rows (a row belongs to one thread: no atomics).  Discs: the
    particles of the cell rows within reach are visited once per pixel row and each
    marks the pixels of its chord (nearest particle wins).  Field: each pixel gathers
    the Shepard sums from the particles of the cells within 3h (a row of cells is one
    contiguous range of the cell-sorted particles), with W(q) from a table on q^2, so
    the cost is O(pixels x neighbours).  Particle data come sorted by cell (see
    :func:`_build_grid`).

    ``pal`` rows: 0 background, 1 light phase, 2 heavy phase, 3 interface core,
    4 interface halo.  Pixel (r, c) has its centre at x = (c+.5)/scale,
    y = height - (r+.5)/scale_y (the two scales differ by the even rounding of bw;
    distances in pixels use ``scale``).  Scratch: fbuf/pbuf/wbuf = sums of f W, phase W, W
    (then fbuf, pbuf = Shepard values); dbuf = nearest disc centre distance (px);
    mbuf = 1 where the field is defined.
    """
    half = 0.5 * width
    inv_scale = 1.0 / scale
    rpx = r_disc * scale                      # disc radius in pixels
    # anti-aliasing: coverage ramps from 1 to 0 over `soft` px centred on the disc edge
    # (soft <= disc diameter, so the pixel at a particle centre is exactly its colour)
    soft = ti.max(ti.min(disc_aa, 2.0 * rpx), 1e-6)
    r_reach = r_disc + 0.5 * soft * inv_scale  # beyond this: exactly background
    rsup = 3.0 * h
    rd2 = r_reach * r_reach
    ntab = wtab.shape[0] - 2                  # W tabulated on q^2 in [0, 9], ntab steps
    q2s = ntab / (9.0 * h * h)
    q2max = ntab * 1.0
    big = 1e30
    # first column of the right half, and first column of the Shepard strip (2 px more)
    c_half = ti.min(ti.max(ti.cast(ti.ceil(half * scale - 0.5), ti.i32), 0), bw)
    c_s0 = ti.max(c_half - 2, 0)
    for r in range(bh):
        py = height - (r + 0.5) / scale_y
        for c in range(bw):
            fbuf[r, c] = 0.0
            pbuf[r, c] = 0.0
            wbuf[r, c] = 0.0
            dbuf[r, c] = big
            mbuf[r, c] = 0
        # ---- discs: particles with x < W/2 whose disc cuts this row ----------------
        j0 = _cell_of(py - r_reach, ch, ncy)
        j1 = _cell_of(py + r_reach, ch, ncy)
        i1 = _cell_of(half + r_reach, cw, ncx)
        for cj in range(j0, j1 + 1):
            k0 = start[cj * ncx]
            k1 = start[cj * ncx + i1] + count[cj * ncx + i1]
            for k in range(k0, k1):
                xk = xs[k]
                dy = ys[k] - py
                if xk < half and dy * dy < rd2:
                    hc = ti.sqrt(rd2 - dy * dy)
                    ca = ti.max(ti.cast(ti.floor((xk - hc) * scale - 0.5), ti.i32) + 1, 0)
                    cb = ti.min(ti.cast(ti.floor((xk + hc) * scale - 0.5), ti.i32), c_half - 1)
                    for c in range(ca, cb + 1):
                        ddx = (c + 0.5) * inv_scale - xk
                        d = ti.sqrt(ddx * ddx + dy * dy) * scale
                        if d < dbuf[r, c]:
                            dbuf[r, c] = d
                            mbuf[r, c] = -1 - ti.cast(ps[k], ti.i32)   # -1 light, -2 heavy
        for c in range(c_half):
            col = ti.Vector([pal[0, 0], pal[0, 1], pal[0, 2]])
            if mbuf[r, c] < 0:
                cov = ti.min(ti.max((rpx - dbuf[r, c]) / soft + 0.5, 0.0), 1.0)
                q = -1 - mbuf[r, c]
                pc = ti.Vector([pal[1 + q, 0], pal[1 + q, 1], pal[1 + q, 2]])
                col = col + cov * (pc - col)
                mbuf[r, c] = 0
            for q3 in ti.static(range(3)):
                img[r, c, q3] = _to_u8(col[q3])
        # ---- Shepard sums at the nodes -- every second pixel of every second row, and
        # the last row and column -- gathered from the cell rows within reach -----------
        j0 = _cell_of(py - rsup, ch, ncy)
        j1 = _cell_of(py + rsup, ch, ncy)
        node_row = (r % 2 == 0) or (r == bh - 1)
        for c in range(c_s0, bw):
            if not node_row or ((c - c_s0) % 2 == 1 and c != bw - 1):
                continue
            px = (c + 0.5) * inv_scale
            i0 = _cell_of(px - rsup, cw, ncx)
            i1 = _cell_of(px + rsup, cw, ncx)
            sw = 0.0
            sf = 0.0
            sp = 0.0
            for cj in range(j0, j1 + 1):
                k0 = start[cj * ncx + i0]
                k1 = start[cj * ncx + i1] + count[cj * ncx + i1]
                for k in range(k0, k1):
                    ddx = xs[k] - px
                    dy = ys[k] - py
                    t = ti.min((ddx * ddx + dy * dy) * q2s, q2max)
                    it = ti.cast(t, ti.i32)
                    w = wtab[it] + (t - it) * (wtab[it + 1] - wtab[it])
                    sw += w
                    sf += w * vs[k]
                    sp += w * ps[k]
            wbuf[r, c] = sw
            fbuf[r, c] = sf
            pbuf[r, c] = sp
    # ---- between the nodes: the mean of the two (or four) nearest nodes' sums, which is
    # linear (bilinear) interpolation at the midpoints.  The kernel spans 6h, at least
    # 5 px at the default frame height even at 200x400, so 2-px nodes resolve it; the
    # gather above was 3/4 of a frame's cost.  Reads only nodes, writes only the others.
    for r in range(bh):
        odd_r = (r % 2 == 1) and (r != bh - 1)
        for c in range(c_s0, bw):
            odd_c = ((c - c_s0) % 2 == 1) and (c != bw - 1)
            if odd_r or odd_c:
                sw = 0.0
                sf = 0.0
                sp = 0.0
                nn = 0
                for a in ti.static(range(2)):
                    for b in ti.static(range(2)):
                        if (odd_r or a == 0) and (odd_c or b == 0):
                            rr = r - 1 + 2 * a if odd_r else r
                            cc = c - 1 + 2 * b if odd_c else c
                            sw += wbuf[rr, cc]
                            sf += fbuf[rr, cc]
                            sp += pbuf[rr, cc]
                            nn += 1
                dbuf[r, c] = sw / nn          # (dbuf is unused on the right half)
                mbuf[r, c] = 2
                # fbuf/pbuf of this pixel are read by no other: written in the next pass
                wbuf[r, c] = sf / nn
                pbuf[r, c] = sp / nn
    # ---- sums -> Shepard values (and the mask) ---------------------------------------
    for r in range(bh):
        for c in range(c_s0, bw):
            sw = wbuf[r, c]
            sf = fbuf[r, c]
            sp = pbuf[r, c]
            if mbuf[r, c] == 2:               # interpolated: sums in dbuf/wbuf/pbuf
                sw = dbuf[r, c]
                sf = wbuf[r, c]
                wbuf[r, c] = sw
            mbuf[r, c] = 0
            fbuf[r, c] = 0.0
            if sw > wmin:
                fbuf[r, c] = sf / sw
                pbuf[r, c] = sp / sw
                mbuf[r, c] = 1
            else:
                pbuf[r, c] = 0.0
    # ---- pass 2: colour the right half (needs the neighbouring rows) -------------------
    for r in range(bh):
        for c in range(c_half, bw):
            col = ti.Vector([pal[0, 0], pal[0, 1], pal[0, 2]])
            if mbuf[r, c] == 1:
                fs = (fbuf[r, c] - lo) / (hi - lo) * nlev
                lev = ti.min(ti.max(ti.cast(ti.floor(fs), ti.i32), 0), nlev - 1)
                col = ti.Vector([lut[lev, 0], lut[lev, 1], lut[lev, 2]])
                if draw_iso != 0:
                    k = ti.cast(ti.round(fs), ti.i32)
                    if 1 <= k and k <= nlev - 1:
                        g = _pixel_grad(fbuf, mbuf, r, c, bh, bw) * nlev / (hi - lo)
                        if g > 1e-9:
                            d = ti.abs(fs - k) / g
                            t = ti.min(ti.max(0.5 * lw_iso + 0.5 - d, 0.0), 1.0)
                            col *= 1.0 - (1.0 - _ISO_DARKEN) * t
                if draw_iface != 0:
                    e = ti.abs(pbuf[r, c] - 0.5)
                    if e < 0.45:
                        g = _pixel_grad(pbuf, mbuf, r, c, bh, bw)
                        if g > 1e-9:
                            d = e / g
                            a = 0.5 * lw_if
                            t_out = ti.min(ti.max(a + 0.6 * lw_if + 0.5 - d, 0.0), 1.0)
                            t_in = ti.min(ti.max(a + 0.5 - d, 0.0), 1.0)
                            halo = ti.Vector([pal[4, 0], pal[4, 1], pal[4, 2]])
                            core = ti.Vector([pal[3, 0], pal[3, 1], pal[3, 2]])
                            col = col + t_out * (halo - col)
                            col = col + t_in * (core - col)
            for q3 in ti.static(range(3)):
                img[r, c, q3] = _to_u8(col[q3])


def _quintic_table(n: int) -> np.ndarray:
    """Un-normalised quintic W tabulated on q^2 = 9 i / n, i = 0..n (+1 zero pad)."""
    q = np.sqrt(np.arange(n + 1) * 9.0 / n)
    w = (np.clip(3 - q, 0, None) ** 5 - 6 * np.clip(2 - q, 0, None) ** 5
         + 15 * np.clip(1 - q, 0, None) ** 5)
    return np.ascontiguousarray(np.append(w, 0.0))


# --------------------------------------------------------------------------------------
# Renderer
# --------------------------------------------------------------------------------------

def _even(n: float) -> int:
    n = int(round(n))
    return n + (n % 2)


class Renderer:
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
        self.right_field = right_field
        self.meta = dict(meta or {})
        self.n_levels = int(n_levels)
        self.draw_isolines = bool(draw_isolines)
        self.draw_interface = bool(draw_interface)
        self.disc_aa = float(disc_aa)

        m = self.meta
        if value_range is not None:
            lo, hi = float(value_range[0]), float(value_range[1])
            if not hi > lo:
                raise ValueError("value_range must have hi > lo")
            self.value_range: tuple[float, float] | None = (lo, hi)
        else:
            self.value_range = value_range_for(right_field, m, self.height)
        self.last_range: tuple[float, float] | None = None

        # ---- layout -------------------------------------------------------------------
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

        # ---- bucket grid: cell rows 3h tall, cells h/2 wide ----------------------------
        # (a row of cells is one contiguous range of the sorted particles, so narrow cells
        # trim the candidates per pixel from a 9h x 9h to a 6.5h x 9h window)
        self._set_grid(0.5, 3.0)
        self._slot = np.zeros(1, np.int32)
        self._sorted = np.zeros((4, 1), np.float64)    # xs, ys, ps, vs in cell order

        # ---- per-Renderer buffers (the box "image field" and interpolated fields) -------
        self._img = np.zeros((bh, bw, 3), np.uint8)
        self.field = np.zeros((bh, bw), np.float64)        # Shepard-interpolated values
        self.phase_field = np.zeros((bh, bw), np.float64)  # Shepard-interpolated phase
        self.mask = np.zeros((bh, bw), np.int32)           # 1 where the field is defined
        self._wbuf = np.zeros((bh, bw), np.float64)        # scratch: sum W
        self._dbuf = np.zeros((bh, bw), np.float64)        # scratch: nearest disc (px)
        self.lut = viridis_levels(self.n_levels)            # (n_levels, 3) float 0-255
        self.lut_u8 = self.lut.astype(np.uint8)
        self._pal = np.array([BACKGROUND, PHASE_COLOURS[0], PHASE_COLOURS[1],
                              _IFACE_CORE, _IFACE_HALO], dtype=np.float64)
        self._wtab = _quintic_table(4096)
        alpha = 7.0 / (478.0 * math.pi * self.h ** 2)
        # sum_j W_ij dx^2 ~ 1 inside the fluid; call a pixel empty below 1e-3 of that
        self._wmin = 1e-3 / (alpha * self.dx ** 2)   # in units of the un-normalised spline

        # ---- fonts and the static part of the canvas ----------------------------------
        self._font, self._unicode = _load_font(fs)
        self._font_big, _ = _load_font(int(round(fs * 1.35)))
        self._font_small, _ = _load_font(max(9, int(round(fs * 0.85))))
        self._canvas = np.empty(self.image_shape, np.uint8)
        self._base = self._make_base()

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

    # ---------------------------------------------------------------- labels
    def _label(self, key: str) -> str:
        uni, asc = _FIELD_LABELS[key]
        s = uni if self._unicode else asc
        unit = self.meta.get("unit")
        return f"{s} [{unit}]" if unit else s

    def _case_lines(self) -> list[str]:
        m = self.meta
        u = self._unicode
        out = []
        if m.get("title"):
            out.append(str(m["title"]))
        if m.get("density_ratio") is not None:
            out.append(("\u03c1\u2082/\u03c1\u2081" if u else "rho2/rho1")
                       + f" = {float(m['density_ratio']):g}")
        if m.get("reynolds") is not None:
            out.append(f"Re = {float(m['reynolds']):g}")
        if m.get("bond") is not None:
            out.append(f"Bo = {float(m['bond']):g}")
        return out

    # ---------------------------------------------------------------- static canvas
    def _colourbar_geometry(self):
        r0, _ = self.box_origin
        bh, _ = self.box_shape
        fs = self.font_px
        x0 = self._panel_x + int(round(0.3 * fs))
        wbar = max(8, int(round(1.1 * fs)))
        y_top = r0 + int(round(0.40 * bh))
        y_bot = r0 + int(round(0.86 * bh))
        return x0, wbar, y_top, y_bot

    def _make_base(self) -> np.ndarray:
        H, Wimg, _ = self.image_shape
        base = np.empty(self.image_shape, np.uint8)
        base[:] = _MARGIN
        im = Image.fromarray(base)
        dr = ImageDraw.Draw(im)
        r0, c0 = self.box_origin
        bh, bw = self.box_shape
        fs = self.font_px
        lw = max(1, int(round(self.line_px)))
        # frame around the box (outside it)
        dr.rectangle([c0 - lw, r0 - lw, c0 + bw - 1 + lw, r0 + bh - 1 + lw],
                     outline=_FRAME, width=lw)
        # half labels above the box
        for text, xc in (("phases", c0 + bw * 0.25),
                         (_FIELD_LABELS[self.right_field][0 if self._unicode else 1],
                          c0 + bw * 0.75)):
            dr.text((xc, r0 - lw - 0.35 * fs), text, fill=_TEXT, font=self._font_small,
                    anchor="ms")
        # panel: case lines under the (dynamic) time line
        px = self._panel_x + int(round(0.3 * fs))
        y = r0 + int(round(2.0 * fs))
        for line in self._case_lines():
            dr.text((px, y), line, fill=_TEXT, font=self._font, anchor="lt")
            y += int(round(1.35 * fs))
        # phase legend
        y += int(round(0.5 * fs))
        sq = int(round(0.9 * fs))
        names = (("light", "heavy") if not self.meta.get("density_ratio")
                 else ("light (\u03c1\u2081)" if self._unicode else "light (rho1)",
                       "heavy (\u03c1\u2082)" if self._unicode else "heavy (rho2)"))
        for k in range(2):
            dr.rectangle([px, y, px + sq - 1, y + sq - 1],
                         fill=tuple(int(v) for v in PHASE_COLOURS[k]))
            dr.text((px + sq + int(0.5 * fs), y + sq // 2), names[k], fill=_TEXT,
                    font=self._font_small, anchor="lm")
            y += int(round(1.3 * fs))
        # colour bar: bands (lowest value at the bottom) with dark separators
        x0, wbar, y_top, y_bot = self._colourbar_geometry()
        dr.text((x0, y_top - int(0.6 * fs)), self._label(self.right_field), fill=_TEXT,
                font=self._font_small, anchor="ls")
        n = self.n_levels
        edges = np.round(np.linspace(y_bot, y_top, n + 1)).astype(int)
        for k in range(n):
            dr.rectangle([x0, edges[k + 1], x0 + wbar - 1, edges[k]],
                         fill=tuple(int(v) for v in self.lut[k]))
        for k in range(1, n):
            dark = tuple(int(v * _ISO_DARKEN) for v in self.lut[k])
            dr.line([x0, edges[k], x0 + wbar - 1, edges[k]], fill=dark, width=1)
        dr.rectangle([x0 - 1, y_top - 1, x0 + wbar, y_bot + 1], outline=_FRAME, width=1)
        self._cb_edges = edges
        # length scale bar at the bottom of the panel
        L = _nice_length(0.3 * self.width)
        Lpx = int(round(L * self._scale_x))
        yb = r0 + bh - int(round(0.6 * fs))
        th = max(2, int(round(0.3 * fs)))
        dr.rectangle([px, yb - th, px + Lpx - 1, yb - 1], fill=_TEXT)
        for xe in (px, px + Lpx - 1):
            dr.line([xe, yb - th - int(0.35 * fs), xe, yb - 1], fill=_TEXT, width=1)
        dr.text((px + Lpx / 2, yb - th - int(0.5 * fs)), _fmt_length(L), fill=_TEXT,
                font=self._font_small, anchor="ms")
        return np.asarray(im, dtype=np.uint8).copy()

    def _draw_dynamic(self, canvas: np.ndarray, t_star: float, lo: float, hi: float):
        """t* line and colour-bar tick labels (on a crop of the panel only)."""
        r0, _ = self.box_origin
        bh, _ = self.box_shape
        fs = self.font_px
        x0p = self._panel_x
        crop = canvas[r0:r0 + bh, x0p:x0p + self._panel_w]
        im = Image.fromarray(crop)
        dr = ImageDraw.Draw(im)
        dr.text((int(round(0.3 * fs)), 0), f"t* = {t_star:.2f}", fill=_TEXT,
                font=self._font_big, anchor="lt")
        x0, wbar, y_top, y_bot = self._colourbar_geometry()
        n = self.n_levels
        ticks = sorted(set([0, n // 4, n // 2, (3 * n) // 4, n]))
        labels, mult = _tick_labels([lo + (hi - lo) * k / n for k in ticks], self._unicode)
        xl = x0 - x0p + wbar
        for k, text in zip(ticks, labels):
            yk = self._cb_edges[k] - r0
            dr.line([xl, yk, xl + int(0.3 * fs), yk], fill=_TEXT, width=1)
            dr.text((xl + int(0.45 * fs), yk), text, fill=_TEXT,
                    font=self._font_small, anchor="lm")
        if mult:
            dr.text((xl + int(0.45 * fs), y_bot - r0 + int(1.0 * fs)), mult, fill=_TEXT,
                    font=self._font_small, anchor="lm")
        crop[...] = np.asarray(im)

    # ---------------------------------------------------------------- range
    def _frame_range(self, values: np.ndarray) -> tuple[float, float]:
        if self.value_range is not None:
            return self.value_range
        v = values[np.isfinite(values)] if values.size else values
        if v.size == 0:
            return (0.0, 1.0)
        if self.right_field == "vorticity":
            a = float(np.max(np.abs(v)))
            lo, hi = -a, a
        elif self.right_field == "speed":
            lo, hi = 0.0, float(np.max(v))
        else:
            lo, hi = float(np.min(v)), float(np.max(v))
        if not hi > lo:
            d = max(abs(hi), 1.0) * 1e-6
            lo, hi = lo - d, hi + d
        return lo, hi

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
        bad = ~np.isfinite(values)
        if bad.any():
            values = np.where(bad, lo, values)              # NaN values -> lowest band
        if n == 0:                                          # kernels want non-empty arrays
            x = y = values = np.zeros(1)
            phase = np.zeros(1, np.int32)
        if self._slot.size < max(n, 1):
            self._slot = np.zeros(max(n, 1), np.int32)
            self._sorted = np.zeros((4, max(n, 1)), np.float64)
        xs, ys, ps, vs = self._sorted
        _build_grid(x, y, phase, values, n, self._cw, self._ch, self._ncx, self._ncy,
                    self._count, self._start, self._slot, xs, ys, ps, vs)
        bh, bw = self.box_shape
        _render_box(xs, ys, ps, vs, self._start, self._count,
                    self._cw, self._ch, self._ncx, self._ncy,
                    bh, bw, self._scale_x, self.scale, self.width, self.height,
                    0.5 * self.dx, self.disc_aa, self.h, self._wmin,
                    lo, hi, self.n_levels, self.line_px, 1.5 * self.line_px,
                    int(self.draw_isolines), int(self.draw_interface),
                    self.lut, self._pal, self._wtab,
                    self.field, self.phase_field, self._wbuf, self._dbuf, self.mask,
                    self._img)
        return self._img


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
