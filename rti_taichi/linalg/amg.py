"""Smoothed-aggregation AMG for the PPE: the sparsified proxy, the setup and the V-cycle.

Pure NumPy/SciPy/pyamg (no Taichi).  The matrix is the PPE's: an M-matrix whose null
space is the constants (every wall a Neumann wall), symmetric (to rounding).  The setup
is pyamg's smoothed aggregation assembled from pyamg's own parts; each departure from
pyamg's defaults below is documented with the measurement that justified it; the unit
tests in ``tests/test_pressure.py`` check that the V-cycle is pyamg's operator and that
the setup converges as pyamg's does.
"""
import copy

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from pyamg import amg_core

# The SPH Laplacian couples each particle to ~28 neighbours (support 3h), most of them
# weakly.  Built on that stencil, smoothed aggregation forms huge aggregates (20000 ->
# 621 unknowns at 100x200) and its V-cycle spends its time smoothing 28 entries a row.
# The hierarchy is therefore built on a sparsified copy -- couplings weaker than
# SPARSIFY_TOL min(a_ii, a_jj) dropped and lumped onto the diagonal, which keeps the
# matrix symmetric with zero row sums (the same null space) -- while CG iterates with the
# full matrix, so the solution is unchanged.  Measured at 100x200, tolerance 1e-6:
# 13 iterations, 56 ms on the full stencil; 6 iterations, 35 ms on the sparsified one
# (8.9 entries a row).
SPARSIFY_TOL = 0.05

# pyamg's default smoother for SA is a symmetric Gauss-Seidel sweep (forward then
# backward) before and after the coarse correction: four sweeps a level.  A forward
# sweep before and a backward one after keeps the V-cycle symmetric (the adjoint of the
# pre-smoother is the post-smoother), which is all CG needs, with half the sweeps.
# Measured on a 100x200 PPE (benchmark case, t* = 3): 15 iterations instead of 13,
# V-cycle 1.6 instead of 2.8 ms; over a 60x120 run to t* = 5, Krylov time 6.9 vs 9.4 s.
SMOOTHERS = dict(presmoother=("gauss_seidel", {"sweep": "forward"}),
                 postsmoother=("gauss_seidel", {"sweep": "backward"}))


def sparsified(a: sp.csr_matrix, tol: float) -> sp.csr_matrix:
    d = a.diagonal()
    rows = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
    # relative to the smaller of the two diagonals (symmetric): across a density jump the
    # light row's coupling to a heavy neighbour is small next to its own diagonal but
    # dominant in the heavy row, and dropping it would cut the phases apart
    keep = (np.abs(a.data) >= tol * np.minimum(d[rows], d[a.indices])) | (a.indices == rows)
    # copies of the index arrays: eliminate_zeros() compacts them in place, and `a` (the
    # matrix kept for checkpoints) must not change
    f = sp.csr_matrix((np.where(keep, a.data, 0.0), a.indices.copy(), a.indptr.copy()),
                      shape=a.shape)
    f.eliminate_zeros()
    f = (f - sp.diags(np.asarray(f.sum(axis=1)).ravel())).tocsr()
    f.sort_indices()
    return f


class VCycle:
    """One V-cycle of a smoothed-aggregation hierarchy (:func:`smoothed_aggregation`, or
    a pyamg MultilevelSolver) with :data:`SMOOTHERS`, less its constant component:
    ``M @ r``.

    The operator is the one pyamg's ``MultilevelSolver.aspreconditioner`` applies (same
    smoothers, transfer operators and coarse solver), written out because pyamg's wraps
    it in a stand-alone solve that computes two extra residual norms (two sparse
    mat-vecs per application, about a third of the cycle on the finest level), calls
    each smoother through a wrapper that re-validates its arguments (~10 us a call, 8
    calls a cycle) and keeps the coarse levels in BSR format with 1x1 blocks, slower
    than CSR for the same numbers.  Here the Gauss-Seidel sweeps call pyamg's compiled
    kernel directly on CSR arrays converted once per hierarchy.

    The constant is removed because A's null space is the constants, and a search
    direction with a constant part makes p.Ap round to a tiny negative number, which CG
    reads as an indefinite matrix."""

    def __init__(self, hierarchy):
        self.levels = []
        for lvl in hierarchy.levels[:-1]:
            a = sp.csr_matrix(lvl.A)
            a.sort_indices()
            self.levels.append((a, a.indptr, a.indices, a.data, a.shape[0],
                                sp.csr_matrix(lvl.R), sp.csr_matrix(lvl.P)))
        self.coarse_a = hierarchy.levels[-1].A
        self.coarse_solver = hierarchy.coarse_solver
        self.n = hierarchy.levels[0].A.shape[0]

    def with_finest(self, a: sp.csr_matrix) -> "VCycle":
        """This V-cycle with ``a`` (a CSR matrix of the same size, int32 indices) as the
        finest level's matrix, smoothed and used for its residual, and the coarse levels
        and transfer operators kept.  The PPE's matrix changes every step while its
        hierarchy is rebuilt every ``amg_rebuild_every`` steps: smoothing the current
        proxy instead of the stale one took the 100x200 PPE after t* = 3 from 17 to 14
        CG iterations (a hierarchy built for it: 11; ``benchmarks/ppe_finest.py``), for
        the cost of the proxy alone (a Taichi pass over the matrix,
        :func:`rti_taichi.isph.pressure._sparsify`)."""
        if not self.levels:
            # at most MAX_COARSE unknowns: the hierarchy is its coarse solve alone, the
            # pseudo-inverse of the matrix it was built on; no level to smooth
            if a.shape != (self.n, self.n):
                raise ValueError(f"finest matrix {a.shape} for a hierarchy of {self.n} "
                                 f"unknowns")
            return self
        out = copy.copy(self)
        out.levels = list(self.levels)
        n, r, p = self.levels[0][4:]
        if a.shape != (n, n):
            raise ValueError(f"finest matrix {a.shape} for a hierarchy of {n} unknowns")
        out.levels[0] = (a, a.indptr, a.indices, a.data, n, r, p)
        return out

    def _cycle(self, k: int, b: np.ndarray) -> np.ndarray:
        if k == len(self.levels):
            return np.asarray(self.coarse_solver(self.coarse_a, b)).ravel()
        a, ap, aj, ax, n, r, p = self.levels[k]
        x = np.zeros_like(b)
        amg_core.gauss_seidel(ap, aj, ax, x, b, 0, n, 1)          # forward sweep
        x += p @ self._cycle(k + 1, r @ (b - a @ x))
        amg_core.gauss_seidel(ap, aj, ax, x, b, n - 1, -1, -1)    # backward sweep
        return x

    def __matmul__(self, r: np.ndarray) -> np.ndarray:
        z = self._cycle(0, np.ascontiguousarray(r, dtype=np.float64).ravel())
        z -= z.mean()
        return z

    __call__ = __matmul__

# pyamg's max_coarse (its default: 10): levels stop coarsening at this many unknowns,
# which the coarse solver then solves directly; MAX_LEVELS is pyamg's max_levels default.
MAX_COARSE = 200
MAX_LEVELS = 10
# The seed of the setup's start vector (see spectral_radius).  Any fixed value makes the
# hierarchy reproducible; another value gives other rounding, hence not bit-identical runs.
SETUP_SEED = 20240607
# The prolongation smoother: P = (I - omega/rho D^-1 A) T, pyamg's 'jacobi' default
# (omega = 4/3; rho the spectral radius of D^-1 A).
PROLONGATION_OMEGA = 4.0 / 3.0
# rho from RHO_LANCZOS_STEPS Lanczos steps, raised by RHO_SAFETY: a Ritz value is a lower
# bound of the largest eigenvalue (after 10 steps 0.985-0.99 of it on 5- and 9-point
# Neumann Laplacians from 30x30 to 200x400, a reviewer's check: rho ~ 1.04 lambda_max), and
# the smoother must not overshoot, which it does not for any rho above 2/3 lambda_max
# (omega/rho lambda_max < 2).  pyamg's estimate (restarted Lanczos, up to 5 x 15 steps)
# was half of its setup at 100x200 (30 of 44 ms).  On the 100x200 PPE after t* = 3
# (benchmarks/ppe_finest.py, and /tmp scripts of 2026-12-21 quoted in
# benchmarks/HISTORY.md): 10 steps x 1.05 gave the CG iterations of pyamg's hierarchy or one
# more, 6 steps the same within one, the Gershgorin bound rho = 2 one to three more.
RHO_LANCZOS_STEPS = 10
RHO_SAFETY = 1.05


def spectral_radius(a: sp.csr_matrix, dinv: np.ndarray) -> float:
    """An estimate of the largest eigenvalue of D^-1 A from above, in practice (A
    symmetric positive semi-definite, D its diagonal, dinv = 1/diag; not a guaranteed
    bound: see RHO_SAFETY): RHO_SAFETY times the largest Ritz
    value of RHO_LANCZOS_STEPS Lanczos steps on the similar symmetric matrix
    D^-1/2 A D^-1/2, from a start vector drawn from a generator seeded with
    :data:`SETUP_SEED` (so a function of the matrix alone)."""
    s = np.sqrt(dinv)
    v = np.random.default_rng(SETUP_SEED).standard_normal(a.shape[0])
    v /= np.linalg.norm(v)
    v_prev = np.zeros_like(v)
    alphas, betas, beta = [], [], 0.0
    for _ in range(min(RHO_LANCZOS_STEPS, a.shape[0])):
        w = s * (a @ (s * v)) - beta * v_prev
        alpha = float(w @ v)
        w -= alpha * v
        beta = float(np.linalg.norm(w))
        alphas.append(alpha)
        if beta <= 1e-14 * abs(alpha):   # an invariant subspace: the Ritz values are exact
            break
        betas.append(beta)
        v_prev, v = v, w / beta
    k = len(alphas)
    t = np.diag(alphas) + np.diag(betas[:k - 1], 1) + np.diag(betas[:k - 1], -1)
    return RHO_SAFETY * float(np.linalg.eigvalsh(t)[-1])


class Level:
    """One level of a hierarchy: its matrix A and, above the coarsest, the restriction R
    and prolongation P to the next (CSR)."""

    def __init__(self, a, r=None, p=None):
        self.A, self.R, self.P = a, r, p


class Hierarchy:
    """A smoothed-aggregation hierarchy (:func:`smoothed_aggregation`): ``levels`` and
    the coarsest level's solver ``coarse_solver(A, b)``, the two things :class:`VCycle`
    reads (the names are pyamg's MultilevelSolver's)."""

    def __init__(self, levels: list, coarse_pinv: np.ndarray):
        self.levels = levels
        self._pinv = coarse_pinv

    def coarse_solver(self, _a, b: np.ndarray) -> np.ndarray:
        """The coarsest level's solve: its pseudo-inverse (pyamg's 'pinv'; the matrix is
        singular, the constants its null space) times b."""
        return self._pinv @ b


def smoothed_aggregation(a: sp.csr_matrix) -> Hierarchy:
    """The smoothed-aggregation hierarchy of the symmetric M-matrix ``a`` (zero row
    sums), pyamg's smoothed_aggregation_solver with its defaults for symmetric matrices
    (Vanek, Mandel & Brezina 1996), assembled from pyamg's own parts: symmetric strength
    of connection (theta 0), standard aggregation, the tentative prolongator T of the
    constant vector (fit_candidates), Jacobi smoothing P = (I - omega/rho D^-1 A) T,
    R = P^T and the Galerkin product R A P, down to :data:`MAX_COARSE` unknowns.  Two
    departures, both for the setup's time (benchmarks/HISTORY.md): rho from
    :func:`spectral_radius`, and no relaxation of the near-null candidates (pyamg's
    improve_candidates), which for a matrix with zero row sums relaxes A 1 = 0 from the
    exact solution and returns the constant unchanged."""
    from pyamg.aggregation.aggregate import standard_aggregation
    from pyamg.aggregation.tentative import fit_candidates
    from pyamg.strength import symmetric_strength_of_connection

    mat = sp.csr_matrix(a, copy=True)
    mat.eliminate_zeros()   # an explicit zero would be a "strong" connection at theta 0
    mat.sort_indices()
    b = np.ones((mat.shape[0], 1))
    levels = []
    while mat.shape[0] > MAX_COARSE and len(levels) < MAX_LEVELS - 1:
        agg, _ = standard_aggregation(symmetric_strength_of_connection(mat, 0.0))
        if agg.shape[1] >= mat.shape[0]:   # nothing aggregated (no couplings left): stop
            break
        t, b = fit_candidates(agg, b)
        t = sp.csr_matrix(t)
        d = mat.diagonal()
        # a row with no coupling left (zero diagonal) is left alone, as pyamg does
        dinv = np.divide(1.0, d, out=np.zeros_like(d), where=d != 0)
        rho = spectral_radius(mat, dinv)
        # rho = 0 only for a matrix without couplings, where T is already exact
        p = (t - sp.diags(PROLONGATION_OMEGA / rho * dinv) @ (mat @ t)).tocsr() if rho > 0 \
            else t
        r = p.T.tocsr()
        coarse = (r @ mat @ p).tocsr()
        coarse.sort_indices()
        levels.append(Level(mat, r, p))
        mat = coarse
    levels.append(Level(mat))
    return Hierarchy(levels, scipy.linalg.pinv(mat.toarray()))


def build_hierarchy(a: sp.csr_matrix, sparsify: bool = True) -> Hierarchy:
    """The smoothed-aggregation hierarchy of ``a``, built on its sparsified proxy
    (:func:`sparsified`) unless ``sparsify`` is False; a function of the matrix alone."""
    return smoothed_aggregation(sparsified(a, SPARSIFY_TOL) if sparsify else a)
