"""One home for the SPH formulas: the quintic kernel, its thresholds, and NumPy twins.

Taichi-free (``rti_taichi.layers``: analysis, io and the renderer's host side import this
module without starting Taichi).  The Taichi functions of :mod:`kernel` and
:mod:`operators` take their constants *and* their formulas from here -- the plain
arithmetic functions below (:func:`alpha`, :func:`spline`, :func:`spline_ds`) are
compiled as ``ti.func`` by :mod:`kernel` and called on NumPy arrays by the twins -- so a
formula or a threshold has one definition, and ``tests/test_twins.py`` checks that each
NumPy twin equals its Taichi function.

The kernel: the 2-D quintic spline of the seed paper, eq. (8),

    W(r, h) = alpha(h) * [ (3-s)_+^5 - 6 (2-s)_+^5 + 15 (1-s)_+^5 ],   s = r/h,
    alpha(h) = 7 / (478 pi h^2)  (1/m^2) in 2-D,  1 / (120 pi h^3)  (1/m^3) in 3-D,

zero for s >= 3 (support radius :data:`SUPPORT` h).  ``F = (dW/dr)/r`` (1/m^4) is the
form the operators use, ``grad_i W_ij = F(r_ij) (x_i - x_j)``.

Host-side operators (:func:`host_neighbours`, :func:`number_density_numpy`,
:func:`correction_numpy`, :func:`corrective_gradient_numpy`): the corrective gradient of
eq. (5) with the MBT wall images of :mod:`boundary` (mirrors across the walls, periodic
copies for periodic sides, both at the corners), on a SciPy k-d tree.  The figures'
vorticity re-estimate and the interface extraction use them.

Thresholds (each: value, the scale it is relative to, why it exists)
--------------------------------------------------------------------
``R_COINCIDENT = 1e-12``  times h.  Below it F takes its r -> 0 limit instead of
    0/0-ish quotients: particles (or a particle and its own mirror, on a wall) that
    coincide.  The spacing is ~h (solver.h_over_dx = 1 by default), so no real pair is
    that close.
``MOMENT_DET_MIN = 0.05``  times the continuous value 1 of det a (a_ks of eq. (5) is the
    identity on a full support).  Below it the moment matrix is too close to singular
    (a particle with neighbours on too few sides, e.g. flung into a gap) and the
    uncorrected gradient is used.
``LAP_NORM_D_MIN = 0.05``  floor of D_i = -sum_j x_ij . grad_i W_ij / psi_j, whose
    continuous value is the dimension d = 2 or 3 (so the floor is 0.025 or 0.017 of it):
    keeps d/D_i, the second-derivative renormalisation, bounded (<= 40) for a particle
    with almost no neighbours.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The spatial dimension of the host-side operators below (wall_images, host_neighbours,
# the corrective gradient twins), which serve the 2-D figures and interface extraction.
# The Taichi layer takes its dimension from each particle state (ParticleState.dim, 2 or
# 3), a compile-time constant of every kernel compiled for that state.
DIM = 2

# ----------------------------------------------------------------------- the kernel
SUPPORT = 3.0           # support radius in units of h (the spline's outermost knot)

R_COINCIDENT = 1e-12    # x h; see the module docstring (thresholds)
MOMENT_DET_MIN = 0.05   # x 1 (det of the moment matrix); see the module docstring
LAP_NORM_D_MIN = 0.05   # x 1 (D_i, continuous value DIM); see the module docstring

# d(spline_ds)/ds at s = 0: spline_ds ~ -120 s near 0, so F -> -120 alpha / h^2
SPLINE_DS_SLOPE0 = -120.0


# The next three are plain arithmetic, so that they run both on NumPy arrays and, as
# ``ti.func(...)`` in kernel.py, in Taichi (no annotations: Taichi would read them as types).
def alpha_2d(h):
    """Normalisation of eq. (8) in 2-D, 1/m^2: 7 / (478 pi h^2)."""
    return 7.0 / (478.0 * math.pi * h * h)


def alpha_3d(h):
    """Normalisation of the same spline in 3-D, 1/m^3: 1 / (120 pi h^3), so that
    4 pi alpha h^3 int_0^3 spline(s) s^2 ds = 1 (tests/test_sph3d.py checks it by
    quadrature; the constant 3/(359 pi h^3) that also circulates for this kernel
    integrates to 360/359, 0.28 % too much)."""
    return 1.0 / (120.0 * math.pi * h * h * h)


def alpha(h, dim: int = 2):
    """Normalisation of eq. (8) in ``dim`` dimensions (1/m^dim)."""
    if dim == 3:
        return alpha_3d(h)
    if dim == 2:
        return alpha_2d(h)
    raise ValueError(f"dimension {dim}: only 2 and 3")


def spline(q3, q2, q1):
    """The bracket of eq. (8) from its positive parts q_k = (k - s)_+ (k = 3, 2, 1)."""
    return q3 ** 5 - 6.0 * q2 ** 5 + 15.0 * q1 ** 5


def spline_ds(q3, q2, q1):
    """d/ds of :func:`spline` (so dW/dr = alpha * spline_ds / h).

    The fourth powers are written as squares of squares, which is how Taichi evaluates
    ``q ** 4`` (NumPy's ``**`` calls pow()): the bracket cancels to 0 at s = 0, and F
    divides it by s, so a rounding difference there would be amplified near s = 0."""
    a, b, c = q3 * q3, q2 * q2, q1 * q1
    return -5.0 * (a * a - 6.0 * (b * b) + 15.0 * (c * c))


def positive_parts(s):
    """((3-s)_+, (2-s)_+, (1-s)_+) of a NumPy array (kernel.py: the same with ti.max)."""
    s = np.asarray(s, dtype=float)
    return (np.clip(SUPPORT - s, 0, None), np.clip(2.0 - s, 0, None),
            np.clip(1.0 - s, 0, None))


def w_numpy(r, h, dim: int = 2):
    """W(r, h) (1/m^dim): the twin of ``kernel.kernel_w``."""
    return alpha(h, dim) * spline(*positive_parts(np.asarray(r, dtype=float) / h))


def dwdr_numpy(r, h, dim: int = 2):
    """dW/dr (1/m^(dim+1))."""
    return alpha(h, dim) * spline_ds(*positive_parts(np.asarray(r, dtype=float) / h)) / h


def f_numpy(r, h, dim: int = 2):
    """F = (dW/dr)/r (1/m^(dim+2)), its limit -120 alpha/h^2 below R_COINCIDENT h: the
    twin of ``kernel.kernel_f`` (the same operations in the same order)."""
    r = np.asarray(r, dtype=float)
    a = alpha(h, dim)
    far = r > R_COINCIDENT * h
    with np.errstate(invalid="ignore", divide="ignore"):
        f = a * spline_ds(*positive_parts(r / h)) / (h * np.where(far, r, 1.0))
    return np.where(far, f, SPLINE_DS_SLOPE0 * a / (h * h))


def unnormalised_table(n: int) -> np.ndarray:
    """:func:`spline` tabulated on q^2 = 9 i / n, i = 0..n, plus one zero pad (the
    renderer interpolates W linearly in q^2, which needs no square root per pair)."""
    q = np.sqrt(np.arange(n + 1) * (SUPPORT * SUPPORT) / n)
    return np.ascontiguousarray(np.append(spline(*positive_parts(q)), 0.0))


# ---------------------------------------------------------- wall images (MBT ghosts)
def wall_images(x, y, width: float, height: float, reach: float, periodic: bool = False):
    """The particles and their images within ``reach`` of a wall, as :mod:`boundary`
    makes them: mirrors across each wall (periodic copies across the sides when
    ``periodic``), both at the corners.

    Returns ``(src, px, py, reflected)`` over all points, the ``len(x)`` particles first
    (``src`` = source particle, ``reflected`` = mirrored across some wall, i.e. a
    no-slip ghost reverses the velocity there)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    n = x.size
    idx = np.arange(n)
    lo, hi = x < reach, x > width - reach
    if periodic:
        xim = [(idx, x, False), (idx[lo], x[lo] + width, False),
               (idx[hi], x[hi] - width, False)]
    else:
        xim = [(idx, x, False), (idx[lo], -x[lo], True),
               (idx[hi], 2.0 * width - x[hi], True)]
    lo, hi = y < reach, y > height - reach
    yim = [(idx, y, False), (idx[lo], -y[lo], True), (idx[hi], 2.0 * height - y[hi], True)]
    src, px, py, refl = [idx], [x], [y], [np.zeros(n, bool)]
    for a, (ix, xx, rx) in enumerate(xim):
        for b, (iy, yy, ry) in enumerate(yim):
            if a == 0 and b == 0:
                continue
            common, ia, ib = np.intersect1d(ix, iy, assume_unique=True, return_indices=True)
            if common.size == 0:
                continue
            src.append(common)
            px.append(xx[ia])
            py.append(yy[ib])
            refl.append(np.full(common.size, bool(rx or ry)))
    return (np.concatenate(src), np.concatenate(px), np.concatenate(py),
            np.concatenate(refl))


# ------------------------------------------------------------ host-side operators
@dataclass
class HostNeighbours:
    """Particles with their wall images and the pairs within the support.

    ``src, px, py, reflected`` over all points (particles first, see
    :func:`wall_images`); pairs ``(i, j)`` with particle i, point j != i, at distance
    ``r`` <= 3h; ``xij = (x_i - px_j, y_i - py_j)`` (``(n_pairs, 2)``)."""
    n: int
    h: float
    src: np.ndarray
    px: np.ndarray
    py: np.ndarray
    reflected: np.ndarray
    i: np.ndarray
    j: np.ndarray
    r: np.ndarray
    xij: np.ndarray

    def acc(self, w: np.ndarray) -> np.ndarray:
        """sum over the pairs of each particle."""
        return np.bincount(self.i, weights=w, minlength=self.n)


def host_neighbours(x, y, width: float, height: float, h: float,
                    periodic: bool = False) -> HostNeighbours:
    """Neighbour pairs of the particles (x, y) among themselves and their wall images
    (SciPy k-d tree)."""
    from scipy.spatial import cKDTree

    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    reach = SUPPORT * h
    src, px, py, refl = wall_images(x, y, width, height, reach, periodic)
    if x.size == 0:
        e = np.zeros(0, int)
        return HostNeighbours(0, h, src, px, py, refl, e, e, np.zeros(0), np.zeros((0, 2)))
    tree_all = cKDTree(np.stack([px, py], axis=1))
    tree_f = cKDTree(np.stack([x, y], axis=1))
    pairs = tree_f.sparse_distance_matrix(tree_all, reach, output_type="ndarray")
    i, j, r = pairs["i"], pairs["j"], pairs["v"]
    keep = j != i                      # the self pair, when listed (W(0) is added apart)
    i, j, r = i[keep], j[keep], r[keep]
    xij = np.stack([x[i] - px[j], y[i] - py[j]], axis=1)
    return HostNeighbours(x.size, h, src, px, py, refl, i, j, r, xij)


def number_density_numpy(nb: HostNeighbours) -> np.ndarray:
    """psi_i = W(0) + sum_j W_ij (1/m^2), eq. (3): the twin of ``operators.number_density``."""
    return nb.acc(w_numpy(nb.r, nb.h)) + float(w_numpy(0.0, nb.h))


def correction_numpy(nb: HostNeighbours, psi: np.ndarray):
    """(corr, lap_norm): the inverse transposed moment matrix of eq. (5) (identity where
    |det| <= MOMENT_DET_MIN) and d/D_i; the twin of ``operators.correction_tensor``.
    ``psi``: the particles' number density (images carry their source's)."""
    f = f_numpy(nb.r, nb.h) / psi[nb.src[nb.j]]
    gw = f[:, None] * nb.xij                                  # grad_i W_ij / psi_j
    m = np.empty((nb.n, DIM, DIM))
    for a in range(DIM):
        for b in range(DIM):
            m[:, a, b] = nb.acc(-nb.xij[:, a] * gw[:, b])
    d_i = -nb.acc(f * nb.r * nb.r)
    ok = np.abs(np.linalg.det(m)) > MOMENT_DET_MIN
    corr = np.broadcast_to(np.eye(DIM), (nb.n, DIM, DIM)).copy()
    corr[ok] = np.linalg.inv(np.transpose(m[ok], (0, 2, 1)))
    return corr, DIM / np.maximum(d_i, LAP_NORM_D_MIN)


def corrective_gradient_numpy(nb: HostNeighbours, psi: np.ndarray, corr: np.ndarray,
                              values: np.ndarray) -> np.ndarray:
    """Corrective gradient of eq. (5) at the particles: ``G_i L_i^T`` with
    ``G_i = sum_j (f_j - f_i) (x) grad_i W_ij / psi_j`` (``operators.gradient`` for a
    scalar, ``operators.velocity_gradient`` for a vector: ``out[:, a, b] = df_a/dx_b``).

    ``values``: the field at every point of ``nb`` (particles first, then the images with
    whatever the boundary condition gives them), shape ``(n_points,)`` or
    ``(n_points, k)``; the result has shape ``(n, 2)`` or ``(n, k, 2)``."""
    v = np.asarray(values, np.float64)
    scalar = v.ndim == 1
    v = v[:, None] if scalar else v
    gw = (f_numpy(nb.r, nb.h) / psi[nb.src[nb.j]])[:, None] * nb.xij
    df = v[nb.j] - v[nb.i]
    g = np.empty((nb.n, v.shape[1], DIM))
    for a in range(v.shape[1]):
        for b in range(DIM):
            g[:, a, b] = nb.acc(df[:, a] * gw[:, b])
    g = g @ np.transpose(corr, (0, 2, 1))
    return g[:, 0, :] if scalar else g


def velocity_gradient_noslip(x, y, vx, vy, width: float, height: float, h: float,
                             periodic: bool = False) -> np.ndarray:
    """G[:, a, b] = dv_a/dx_b (1/s) at each particle by the corrective gradient, with
    no-slip wall images (reversed velocity; periodic copies keep it), as the solver's
    ``operators.vorticity_field`` after ``boundary.fill_ghost_velocity_noslip``."""
    nb = host_neighbours(x, y, width, height, h, periodic)
    if nb.n == 0:
        return np.zeros((0, DIM, DIM))
    psi = number_density_numpy(nb)
    corr, _ = correction_numpy(nb, psi)
    sign = np.where(nb.reflected, -1.0, 1.0)
    v = np.stack([np.asarray(vx, np.float64), np.asarray(vy, np.float64)], axis=1)
    return corrective_gradient_numpy(nb, psi, corr, sign[:, None] * v[nb.src])
