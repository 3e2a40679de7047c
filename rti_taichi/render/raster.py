"""The renderer's Taichi rasteriser: particles bucketed into a grid, then the box image.

Two kernels (:func:`build_grid` buckets the particles into a uniform grid, cell rows 3h
tall and cells h/2 wide; :func:`render_box` gathers, for every pixel, over the cells
within 3h), so a frame costs O(pixels x neighbours).  Every kernel argument is a NumPy
array passed through ``ti.types.ndarray()`` or a scalar, so both kernels are compiled
once per process, whatever the particle count or the number of renderers.

The field is a Shepard sum with the quintic spline of :mod:`rti_taichi.sph.twins`,
interpolated linearly from :func:`kernel_table` (the un-normalised spline on q^2); its
NumPy twin, :func:`shepard_field_twin`, is tested equal to it.

Thresholds (pixel-scale guards, not physics):

* ``MIN_RAMP_PX = 1e-6`` px: the narrowest anti-aliasing ramp of a disc edge; with
  ``disc_aa = 0`` (hard edges) the coverage is then a step, not a division by zero.
* ``FLAT_GRAD = 1e-9``, in bands (or phase units) per pixel: below it a field is flat at
  that pixel and no iso-line or interface line is drawn there (its distance to the line,
  value offset / gradient, would be more than 1e8 px anyway).
* ``IFACE_BAND = 0.45``, phase units (light 0, heavy 1): the interface line is drawn only
  where the Shepard phase is within 0.45 of the 0.5 level; in the bulk of one phase
  (below 0.05 or above 0.95) no line is drawn, even where the gradient is small and the
  estimated distance to the level, offset / gradient, comes out under a line width.
"""
import numpy as np
import taichi as ti

from ..sph.twins import SUPPORT, unnormalised_table
from .colours import ISO_DARKEN as _ISO_DARKEN

MIN_RAMP_PX = 1e-6
FLAT_GRAD = 1e-9
IFACE_BAND = 0.45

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
def build_grid(x: _f64_1, y: _f64_1, phase: _i32_1, val: _f64_1, n: ti.i32,
               cw: ti.f64, ch: ti.f64, ncx: ti.i32, ncy: ti.i32,
               count: _i32_1, start: _i32_1, slot: _i32_1,
               xs: _f64_1, ys: _f64_1, ps: _f64_1, vs: _f64_1):
    """Counting sort of the particles into a uniform grid (row-major cells).

    Writes the particle data in cell order (xs, ys, ps = 0/1 phase, vs) so that the
    pixel kernel reads them contiguously; cell ``c`` holds ``start[c] .. start[c] +
    count[c] - 1`` and a row of cells is one contiguous range.
    """
    for c in range(ncx * ncy):
        count[c] = 0
    # serial: a parallel atomic_add hands out the slots in the threads' order, which
    # varies from call to call (on a GPU always), and with it the order of every pixel's
    # Shepard sum; in particle order a frame is the same bits every time (~0.1 ms)
    ti.loop_config(serialize=True)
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


@ti.func
def _shepard_sums(xs: ti.template(), ys: ti.template(), ps: ti.template(), vs: ti.template(),
                  start: ti.template(), count: ti.template(), ncx, i0, i1, j0, j1, px, py,
                  q2s, q2max, wtab: ti.template()):
    """(sum W, sum W f, sum W phase) at the point (px, py) over the particles of cells
    [i0, i1] x [j0, j1] (a row of cells is one contiguous range of the sorted
    particles), W linear in q^2 from the table (un-normalised)."""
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
    return sw, sf, sp


@ti.func
def _field_colour(fbuf: ti.template(), pbuf: ti.template(), mbuf: ti.template(), r, c, bh,
                  bw, lo, hi, nlev, lut: ti.template(), pal: ti.template(), lw_iso, lw_if,
                  draw_iso, draw_iface):
    """Colour of right-half pixel (r, c): its band, darkened on an iso-line, under the
    interface line (core over halo); background where the field is undefined."""
    col = ti.Vector([pal[0, 0], pal[0, 1], pal[0, 2]])
    if mbuf[r, c] == 1:
        fs = (fbuf[r, c] - lo) / (hi - lo) * nlev
        lev = ti.min(ti.max(ti.cast(ti.floor(fs), ti.i32), 0), nlev - 1)
        col = ti.Vector([lut[lev, 0], lut[lev, 1], lut[lev, 2]])
        if draw_iso != 0:
            k = ti.cast(ti.round(fs), ti.i32)
            if 1 <= k and k <= nlev - 1:
                g = _pixel_grad(fbuf, mbuf, r, c, bh, bw) * nlev / (hi - lo)
                if g > FLAT_GRAD:
                    d = ti.abs(fs - k) / g
                    t = ti.min(ti.max(0.5 * lw_iso + 0.5 - d, 0.0), 1.0)
                    col *= 1.0 - (1.0 - _ISO_DARKEN) * t
        if draw_iface != 0:
            e = ti.abs(pbuf[r, c] - 0.5)
            if e < IFACE_BAND:
                g = _pixel_grad(pbuf, mbuf, r, c, bh, bw)
                if g > FLAT_GRAD:
                    d = e / g
                    a = 0.5 * lw_if
                    t_out = ti.min(ti.max(a + 0.6 * lw_if + 0.5 - d, 0.0), 1.0)
                    t_in = ti.min(ti.max(a + 0.5 - d, 0.0), 1.0)
                    halo = ti.Vector([pal[4, 0], pal[4, 1], pal[4, 2]])
                    core = ti.Vector([pal[3, 0], pal[3, 1], pal[3, 2]])
                    col = col + t_out * (halo - col)
                    col = col + t_in * (core - col)
    return col


@ti.kernel
def render_box(xs: _f64_1, ys: _f64_1, ps: _f64_1, vs: _f64_1,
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
    # (~150 lines: one kernel on purpose -- the discs, the field and the isolines of a
    # pixel row read the same cell range of particles while it is in cache; split into
    # kernels, each part would pass over the particles again)
    """Box image: discs on the left half, banded Shepard field on the right half.

    Parallel over pixel rows (a row belongs to one thread: no atomics).  Discs: the
    particles of the cell rows within reach are visited once per pixel row and each
    marks the pixels of its chord (nearest particle wins).  Field: each pixel gathers
    the Shepard sums from the particles of the cells within 3h (a row of cells is one
    contiguous range of the cell-sorted particles), with W(q) from a table on q^2, so
    the cost is O(pixels x neighbours).  Particle data come sorted by cell (see
    :func:`build_grid`).

    ``pal`` rows: 0 background, 1 light phase, 2 heavy phase, 3 interface core,
    4 interface halo.  Pixel (r, c) has its centre at x = (c+.5)/scale,
    y = height - (r+.5)/scale_y (the two scales differ by the even rounding of bw;
    distances in pixels use ``scale``).  Scratch: fbuf/pbuf/wbuf = sums of f W, phase W, W
    (then fbuf, pbuf = Shepard values); dbuf = nearest disc centre distance (px);
    mbuf = 1 where the field is defined.
    """
    # Longer than 80 lines on purpose: the four passes below (discs and node sums, the
    # sums between nodes, Shepard values, the right half's colours) must run in order
    # over the whole box, and Taichi parallelises only a kernel's top-level loops, with a
    # barrier between them; so the passes stay top-level loops of one kernel (one
    # launch), and the per-pixel work is in the ti.funcs above.
    half = 0.5 * width
    inv_scale = 1.0 / scale
    rpx = r_disc * scale                      # disc radius in pixels
    # anti-aliasing: coverage ramps from 1 to 0 over `soft` px centred on the disc edge
    # (soft <= disc diameter, so the pixel at a particle centre is exactly its colour)
    soft = ti.max(ti.min(disc_aa, 2.0 * rpx), MIN_RAMP_PX)
    r_reach = r_disc + 0.5 * soft * inv_scale  # beyond this: exactly background
    rsup = SUPPORT * h
    rd2 = r_reach * r_reach
    ntab = wtab.shape[0] - 2                  # W tabulated on q^2 in [0, 9], ntab steps
    q2s = ntab / (SUPPORT * SUPPORT * h * h)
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
            sw, sf, sp = _shepard_sums(xs, ys, ps, vs, start, count, ncx, i0, i1, j0, j1,
                                       px, py, q2s, q2max, wtab)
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
    # ---- colour the right half (needs the neighbouring rows) ---------------------------
    for r in range(bh):
        for c in range(c_half, bw):
            col = _field_colour(fbuf, pbuf, mbuf, r, c, bh, bw, lo, hi, nlev, lut, pal,
                                lw_iso, lw_if, draw_iso, draw_iface)
            for q3 in ti.static(range(3)):
                img[r, c, q3] = _to_u8(col[q3])


def shepard_field_twin(x, y, phase, values, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The NumPy twin of :func:`render_box`'s field (tested equal in
    ``tests/test_render.py``): ``(field, phase_field, mask)`` over the box of renderer
    ``r``, as its ``field``, ``phase_field`` and ``mask`` after a frame of the finite
    particles (x, y in m; phase 0 light, else heavy; values the right field).

    The same steps: the Shepard sums at the nodes (every second pixel of every second
    row from the strip 2 px left of the half, and the last row and column), W linear in
    q^2 from ``r._wtab``, summed over every particle (the kernel visits only the cells
    within 3h; the table is 0 beyond, so the sums agree to rounding); between the nodes
    the mean of the two or four nearest nodes' sums; the field defined where sum W >
    ``r._wmin``.  O(nodes x particles): for tests, not frames."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    ps = (np.asarray(phase) != 0).astype(np.float64)
    vs = np.asarray(values, np.float64)
    bh, bw = r.box_shape
    scale_x, scale_y = r._scale_x, r.scale
    wtab = r._wtab
    ntab = wtab.shape[0] - 2
    q2s = ntab / (SUPPORT * SUPPORT * r.h * r.h)
    c_half = min(max(int(np.ceil(0.5 * r.width * scale_x - 0.5)), 0), bw)
    c_s0 = max(c_half - 2, 0)
    rows = np.array(sorted(set(range(0, bh, 2)) | {bh - 1}))
    cols = np.array(sorted(set(range(c_s0, bw, 2)) | {bw - 1}))
    py = r.height - (rows + 0.5) / scale_y
    px = (cols + 0.5) / scale_x
    sums = np.zeros((3, bh, bw))
    for a, yy in zip(rows, py):                     # one node row at a time
        d2 = (x[None, :] - px[:, None]) ** 2 + (y[None, :] - yy) ** 2
        t = np.minimum(d2 * q2s, float(ntab))
        it = t.astype(np.int64)
        w = wtab[it] + (t - it) * (wtab[it + 1] - wtab[it])
        sums[:, a, cols] = w.sum(axis=1), w @ vs, w @ ps
    node_r = np.zeros(bh, bool)
    node_r[rows] = True
    node_c = np.zeros(bw, bool)
    node_c[cols] = True
    full = sums.copy()
    for rr in range(bh):
        for cc in range(c_s0, bw):
            if node_r[rr] and node_c[cc]:
                continue
            rs = [rr] if node_r[rr] else [rr - 1, rr + 1]
            cs = [cc] if node_c[cc] else [cc - 1, cc + 1]
            full[:, rr, cc] = sums[:, rs][:, :, cs].sum(axis=(1, 2)) / (len(rs) * len(cs))
    sw, sf, sp = full
    mask = np.zeros((bh, bw), np.int32)
    mask[:, c_s0:] = sw[:, c_s0:] > r._wmin
    safe = np.where(mask == 1, sw, 1.0)
    return (np.where(mask == 1, sf / safe, 0.0), np.where(mask == 1, sp / safe, 0.0), mask)


def kernel_table(n: int) -> np.ndarray:
    """The un-normalised quintic W tabulated on q^2 = 9 i / n, i = 0..n (+1 zero pad):
    :func:`rti_taichi.sph.twins.unnormalised_table`."""
    return unnormalised_table(n)
