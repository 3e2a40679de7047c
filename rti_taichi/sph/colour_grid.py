"""The smoothed colour on a regular grid, in 2-D and 3-D, and the interface's Fourier mode
from it.  Host side (NumPy + SciPy), Taichi-free (``rti_taichi.layers``): the diagnostics
of :mod:`rti_taichi.isph.diagnostics` and the 3-D interface surface of
:mod:`rti_taichi.analysis.interface` (the frames and the ``.ply`` files) both call it.

Method (vectorised; the dimension d = 2 or 3 is the number of coordinate arrays):

1. Grid: nodes i * s_a along each axis a, s_a = L_a / round(refine L_a / dx) (the box's
   faces included; about dx/refine).
2. Deposit: each phase's particles onto the 2^d nodes of their grid cells with
   (bi/tri)linear cloud-in-cell weights -- one np.bincount, O(N).
3. Walls: the node arrays are padded by the kernel's reach with their mirror images
   (reflection about the face nodes, whose plane is then counted twice: a particle and
   its mirror deposit the same weight on it), exactly the deposit of the particles'
   mirror images, the solver's ghosts; periodic sides are padded by wrapping.
4. Smoothing: both deposits convolved with the quintic spline of :mod:`.twins` sampled on
   the grid (FFT, :func:`_convolve_valid`), C = sum W C_j / sum W -- eq. (12) of the seed
   paper at the nodes, with each particle spread over its cell's corners first.  Why not
   the exact pair sum of the 2-D interface polylines: in 3-D a node has ~110 particles
   within 3h, and the k-d tree's pair sums took 1.25 s (cells dx) and 7.1 s (cells dx/2)
   on the 65k-particle benchmark state; the deposit + FFT takes 0.02 s and 0.1 s.  The
   deposit widens the kernel by the cell's linear spread, variance s^2/6 per axis against
   the spline's own 7 h^2 / 15 (3-D; 0.48 h^2 in 2-D): +9 % at s = h/2 (the 3-D files),
   +36 % (2-D: +35 %) at s = h (the frames, the diagnostics); a flat interface between
   two lattice planes is still found exactly midway (tests/test_render3d.py).

The interface's mode (:func:`colour_mode_amplitude`, diagnostics column
``colour_mode_amplitude``): C is the heavy volume fraction, so its integral up a column is
the heavy fluid's height in that column, and for a heavy layer above z = eta(x[, y]) the
first Fourier mode of that integral is -eta's.  Unlike the sum over heavy particles of
``mode_amplitude`` (each counted as dx^d) it does not depend on how many particles share a
volume: C is a ratio of two kernel sums, so a cluster of particles weighs as much as the
volume it fills.  That matters under shifting, which moves particles without moving the
fluid (measured, the benchmark's sine at 60 x 120, periodic, a0 = 0.01 H, against the
exact initial-value curve: without shifting both estimators read 0.989-0.990; with the
default shifting the particle sum reads 0.971 and this one 0.989, the Fourier mode of the
0.5 contour 0.990).  The smoothing multiplies the mode by a constant (the kernel's and
the deposit's transform at k: 0.4 % at k dx = 2 pi/60, tests/test_colour_mode.py), which
no growth rate sees.
"""
from __future__ import annotations

import math

import numpy as np

from .twins import SUPPORT, w_numpy

SURFACE_EMPTY_FRACTION = 1e-3   # x 1/dx^d, the lattice value of sum W: below it a node is
#                                 outside the fluid (no colour), as the renderer's pixels
MODE_REFINE = 1                 # grid cells of dx for the diagnostics' mode (the mode is a
#                                 projection on one smooth wave: finer cells change it by
#                                 the constant smoothing factor only)


def grid_axes_box(box, dx: float, refine: int = 2) -> tuple[np.ndarray, ...]:
    """Node coordinates (1-D, m) along each axis of the sampling grid: spacing about
    dx/refine, exactly L_a / round(refine L_a / dx) per axis, faces included."""
    axes = []
    for length in box:
        m = max(2, int(round(refine * float(length) / dx)))
        axes.append(np.linspace(0.0, float(length), m + 1))
    return tuple(axes)


def _deposit(coords, labels, n_labels: int, axes, periodic_axes):
    """Cloud-in-cell counts of the particles of each label (0 .. n_labels-1) on the nodes
    of ``axes``: shape (n_labels, n_0, .., n_{d-1}), the last node of a periodic axis left
    out (it is node 0).  One np.bincount over label-offset node numbers: the scattered adds
    are the cost (cache misses), so they are made once."""
    dim = len(coords)
    shape, base, frac = [], [], []
    for v, ax, per in zip(coords, axes, periodic_axes):
        m = len(ax) - 1
        f = np.asarray(v, np.float64) / (ax[1] - ax[0])
        if per:
            i0 = np.floor(f)
            frac.append(f - i0)
            base.append(i0.astype(np.int64) % m)
            shape.append(m)
        else:
            i0 = np.clip(np.floor(f), 0, m - 1)
            frac.append(np.clip(f - i0, 0.0, 1.0))
            base.append(i0.astype(np.int64))
            shape.append(m + 1)
    n_nodes = int(np.prod(shape))
    # corner indices and weights per axis, (2, N), broadcast to the cell's 2^d corners
    # (2, .., 2, N): the particles on the last axis, so NumPy's inner loops run along them
    lead = (1,) * dim
    idx = np.asarray(labels, np.int64).reshape(*lead, -1)
    w = np.ones((*lead, len(base[0])))
    for a in range(dim):
        i = base[a][None, :] + np.array([[0], [1]])
        if periodic_axes[a]:
            i = i % shape[a]
        expand = [None] * dim + [slice(None)]
        expand[a] = slice(None)
        idx = idx * shape[a] + i[tuple(expand)]
        w = w * np.stack([1.0 - frac[a], frac[a]])[tuple(expand)]
    out = np.bincount(idx.ravel(), weights=w.ravel(), minlength=n_labels * n_nodes)
    return out.reshape(n_labels, *shape)


def _pad_images(fields, reach_nodes, periodic_axes):
    """Pad the deposits (k, n_0, ..) by ``reach_nodes`` on each side of each axis with the
    wall mirrors (or periodic copies): see step 3 above.  Axis by axis, so an edge or a
    corner gets the mirror of a mirror, as the solver's ghosts."""
    pad = fields
    dim = fields.ndim - 1
    for a, (r, per) in enumerate(zip(reach_nodes, periodic_axes)):
        widths = [(0, 0)] * (dim + 1)
        widths[a + 1] = (r, r)
        n = pad.shape[a + 1]
        pad = np.pad(pad, widths, mode="wrap" if per else "reflect")
        if not per:
            sl = [slice(None)] * (dim + 1)
            for face in (r, r + n - 1):       # a particle and its mirror share the face
                sl[a + 1] = face
                pad[tuple(sl)] *= 2.0
    return pad


def _convolve_valid(fields, kernel):
    """The 'valid' part of the convolutions of each (P_0, ..) row of ``fields`` with
    ``kernel`` (K_0, ..): shape (k, P - K + 1), by FFT.  A circular convolution of any
    length L >= P equals the linear one on the valid part (the wrapped-around terms land
    where the kernel is zero), so L is the next fast length of P rather than of P + K - 1
    as in scipy.signal.fftconvolve: 1.4x fewer points at the frames' sizes."""
    from scipy import fft

    P = fields.shape[1:]
    K = kernel.shape
    axes = tuple(range(1, fields.ndim))
    L = [fft.next_fast_len(p, real=True) for p in P]
    spec = fft.rfftn(fields, s=L, axes=axes) * fft.rfftn(kernel, s=L)[None]
    full = fft.irfftn(spec, s=L, axes=axes)
    return full[(slice(None),) + tuple(slice(k - 1, p) for k, p in zip(K, P))]


def smoothed_colour_grid(coords, phase, box, dx: float, h: float, periodic: bool = False,
                         refine: int = 2):
    """(axes, C): the grid's axes (m) and the smoothed colour (0 light .. 1 heavy) on its
    nodes, ``C.shape == tuple(len(a) for a in axes)`` (indexed [i, j(, k)] = (x, y(, z)));
    NaN at nodes with no particle within the kernel's reach.

    ``coords`` = (x, y) or (x, y, z) [m], the vertical last; ``box`` the lengths (W, H) or
    (W, D, H) [m], walls at 0 and L_a (``periodic``: the horizontal axes periodic, the
    case's periodic sides); ``dx`` the particle spacing, ``h`` the smoothing length [m]."""
    dim = len(coords)
    axes = grid_axes_box(box, dx, refine)
    per = tuple([bool(periodic)] * (dim - 1) + [False])
    heavy = (np.asarray(phase) != 0).astype(np.int64)
    light_heavy = _deposit(coords, heavy, 2, axes, per)
    dep = np.stack([light_heavy[0] + light_heavy[1], light_heavy[1]])   # sum 1, sum C
    spacing = [ax[1] - ax[0] for ax in axes]
    reach = [int(math.ceil(SUPPORT * h / s)) for s in spacing]
    offs = np.meshgrid(*[np.arange(-r, r + 1) * s for r, s in zip(reach, spacing)],
                       indexing="ij")
    kernel = w_numpy(np.sqrt(sum(o ** 2 for o in offs)), h, dim=dim)
    sums = _convolve_valid(_pad_images(dep, reach, per), kernel)
    # a node's weight sums to ~1/dx^d inside the fluid (the deposit counts particles per
    # node, the sampled kernel integrates to ~1/s^d per node); FFT round-off is ~1e-16 of
    # the largest sum, far below the threshold
    den, num = sums[0], sums[1]
    inside = den > SURFACE_EMPTY_FRACTION / dx ** dim
    col = np.full(den.shape, np.nan)
    col[inside] = np.clip(num[inside] / den[inside], 0.0, 1.0)
    for a in range(dim - 1):                  # periodic axes: node m is node 0 again
        if per[a]:
            col = np.concatenate([col, col.take([0], axis=a)], axis=a)
    return axes, col


def colour_mode_amplitude(coords, phase, box, dx: float, h: float, mode: int = 1,
                          product: bool = False, periodic: bool = False) -> float:
    """|first Fourier mode| (m) of the interface height from the smoothed colour (see the
    module docstring): with S(x[, y]) = int C dz up each column of the grid (cells of dx),

        2-D and a single-axis 3-D mode:  a = (2 / A) |int S e^{i k x} dA|,
        the 3-D product mode:            a = (4 / A) |int S cos(k_x x) cos(k_y y) dA|,

    A the horizontal section (W, or W D), k = 2 pi mode / W (k_y = 2 pi mode / D), the
    integrals by the trapezoidal rule (exact for the constant parts of S: their mode is 0
    over whole periods, with walls or periodic sides).  NaN when a node has no fluid."""
    # NumPy's trapezoidal rule (trapz before NumPy 2), the same sum as SciPy's: importing
    # scipy.integrate took 0.3 s of every run's start-up, for this one call
    trapezoid = getattr(np, "trapezoid", None) or np.trapz

    axes, col = smoothed_colour_grid(coords, phase, box, dx, h, periodic, MODE_REFINE)
    dim = len(coords)
    s = trapezoid(col, axes[-1], axis=-1)
    weights = []
    for ax in axes[:-1]:
        w = np.full(len(ax), ax[1] - ax[0])
        if periodic:
            w[-1] = 0.0                       # node m is node 0 again
        else:
            w[[0, -1]] *= 0.5
        weights.append(w)
    x = axes[0]
    kx = 2.0 * math.pi * mode / box[0]
    if dim == 2:
        return float(2.0 / box[0] * abs(np.sum(s * weights[0] * np.exp(1j * kx * x))))
    y = axes[1]
    area = box[0] * box[1]
    if product:
        ky = 2.0 * math.pi * mode / box[1]
        proj = np.einsum("ij,i,j->", s, weights[0] * np.cos(kx * x),
                         weights[1] * np.cos(ky * y))
        return float(4.0 / area * abs(proj))
    proj = np.einsum("ij,i,j->", s, weights[0] * np.exp(1j * kx * x), weights[1])
    return float(2.0 / area * abs(proj))
