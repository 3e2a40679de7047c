"""Pressure Poisson equation, eq. (19):  div(grad p / rho) = div v* / dt.

Discretisation (row i, neighbours j, ghosts mapped to their source particle k):

    2 (d/D_i) sum_j (2 / (rho_i + rho_j)) (p_i - p_j) F_ij / psi_j = div v*_i / dt,

the renormalised Brookshaw Laplacian of :mod:`operators` with the density inside the
divergence (the pair density is the arithmetic mean, i.e. 1/rho is averaged
harmonically, which keeps the pressure flux continuous across a density jump).  Each row
is multiplied by V_i / (2 d/D_i) with V = 1/psi, which makes the matrix symmetric:
A_ik = -V_i V_j 2 F_ij/(rho_i + rho_j) -- mirror ghosts preserve the symmetry because a
reflection is an isometry.  A is a symmetric M-matrix whose null space is the constants
(every wall is a Neumann wall), so the right-hand side is projected onto the range and
the gauge is fixed afterwards (p = 0 on the top wall, extrapolated hydrostatically).

Density-invariance term: the divergence-free source alone lets the particle number
density drift (particles pull apart where the flow stretches, a gap opens along an
interface held by surface tension).  Following the DF+DI family of ISPH schemes (e.g.
Hu & Adams 2007, Asai et al. 2012), the source is

    div v*_i / dt + gamma (psi0 - psi*_i) / (psi0 dt^2),

the second term demanding that the number density at r* return to the lattice value
psi0 = 1/dx^2 within about 1/gamma steps (``solver.density_relaxation``, gamma = 0 turns
it off).  At rest on the lattice psi* = psi0 and the term vanishes.

Ghost pressures follow the Neumann condition (see :mod:`boundary`): p_g = p_k + o_g,
with o_g moved to the right-hand side.

The system is assembled in a Taichi kernel straight into preallocated NumPy CSR arrays
and solved by conjugate gradients preconditioned with a pyamg smoothed-aggregation
hierarchy, which is reused across steps and rebuilt every ``amg_rebuild_every`` steps or
when the iteration count passes ``amg_rebuild_iters``.
"""

import time
from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sp
import taichi as ti
from pyamg import amg_core

from ..sph.kernel import kernel_f
from ..sph.operators import divergence


@ti.kernel
def _assemble_rows(st: ti.template(), h: ti.f64, dt: ti.f64, psi0: ti.f64, relax: ti.f64,
                   cols: ti.types.ndarray(), vals: ti.types.ndarray(),
                   counts: ti.types.ndarray(), b: ti.types.ndarray()):
    n = st.n_fluid
    for i in range(n):
        vi = 1.0 / st.psi[i]
        div = divergence(st, st.vstar, i, h)
        st.div[i] = div
        source = div / dt + relax * (psi0 - st.psi[i]) / (psi0 * dt * dt)
        rhs = -vi / (2.0 * st.lap_norm[i]) * source
        cols[i, 0] = i
        diag = 0.0
        cnt = 1
        near_wall = 0
        for k in range(st.n_nbr[i]):
            if st.nbr[i, k] >= n:
                near_wall = 1
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            e = -vi / st.psi[j] * 2.0 / (st.rho[i] + st.rho[j]) * \
                kernel_f((st.x[i] - st.x[j]).norm(), h)
            col = st.src[j]
            if j >= n:
                # ghost: p_g = p_src + rho_src v*_src . gdisp / dt
                rhs += e * st.rho[col] * st.vstar[col].dot(st.gdisp[j]) / dt
            if col != i:
                diag += e
                slot = cnt
                if near_wall:
                    for q in range(1, cnt):
                        if cols[i, q] == col:
                            slot = q
                if slot == cnt:
                    cols[i, cnt] = col
                    vals[i, cnt] = -e
                    cnt += 1
                else:
                    vals[i, slot] -= e
        vals[i, 0] = diag
        counts[i] = cnt
        b[i] = rhs


@ti.kernel
def _compact(cols: ti.types.ndarray(), vals: ti.types.ndarray(), counts: ti.types.ndarray(),
             indptr: ti.types.ndarray(), indices: ti.types.ndarray(), data: ti.types.ndarray()):
    for i in range(counts.shape[0]):
        start = indptr[i]
        for q in range(counts[i]):
            indices[start + q] = cols[i, q]
            data[start + q] = vals[i, q]


@ti.kernel
def _set_pressure(st: ti.template(), p: ti.types.ndarray()):
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_fluid):
        st.p[i] = p[i]


@dataclass
class SolveInfo:
    iterations: int
    residual: float
    converged: bool
    rebuilt: bool
    t_assemble: float
    t_setup: float
    t_solve: float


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
    """One V-cycle of a pyamg smoothed-aggregation hierarchy built with
    :data:`SMOOTHERS`, less its constant component: ``M @ r``.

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


def pcg(a: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, m, tol: float, maxiter: int,
        residuals: list | None = None) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients (Saad 2003, alg. 9.1), the iteration of
    ``pyamg.krylov.cg`` with its default criterion ||r|| < tol ||b|| and its recurrence
    (r recomputed as b - A x every 8th iteration against drift), without its per-call
    argument checks.  Returns (x, info): info 0 converged, ``maxiter`` not converged,
    -1 breakdown (p.Ap < 0 or r.Mr < 0: an indefinite matrix or preconditioner).
    ``residuals`` receives ||r|| before the first and after every iteration."""
    x = np.array(x0, dtype=np.float64, copy=True)
    r = b - a @ x
    z = m @ r
    p = z.copy()
    rz = float(np.dot(r, z))
    normr = float(np.linalg.norm(r))
    if residuals is not None:
        residuals[:] = [normr]
    normb = float(np.linalg.norm(b)) or 1.0
    rtol = tol * normb
    if normr < rtol:
        return x, 0
    for it in range(1, maxiter + 1):
        ap = a @ p
        pap = float(np.dot(ap, p))
        if pap <= 0.0:  # (pyamg: < 0, then a division by zero at exactly 0)
            return x, -1
        alpha = rz / pap
        x += alpha * p
        if (it - 1) % 8 and it > 1:
            r -= alpha * ap
        else:
            r = b - a @ x
        z = m @ r
        rz_old, rz = rz, float(np.dot(r, z))
        if rz <= 0.0:   # (rz = 0 with r != 0 would make the next beta 0/0)
            return x, -1
        p *= rz / rz_old
        p += z
        normr = float(np.linalg.norm(r))
        if residuals is not None:
            residuals.append(normr)
        if normr < rtol:
            return x, 0
    return x, maxiter


class PressureSolver:
    """Assembles and solves the PPE of one simulation; keeps the AMG hierarchy."""

    def __init__(self, st, tol: float = 1e-8, maxiter: int = 300, rebuild_every: int = 25,
                 rebuild_iters: int = 40, psi0: float = 1.0, relax: float = 0.0):
        n, w = st.n_fluid, st.nbr_cap + 1
        self.st = st
        self.n = n
        self.tol = tol
        self.psi0 = psi0
        self.relax = relax
        self.maxiter = maxiter
        self.rebuild_every = rebuild_every
        self.rebuild_iters = rebuild_iters
        self.cols = np.zeros((n, w), dtype=np.int32)
        self.vals = np.zeros((n, w), dtype=np.float64)
        self.counts = np.zeros(n, dtype=np.int32)
        self.b = np.zeros(n, dtype=np.float64)
        self.indptr = np.zeros(n + 1, dtype=np.int32)
        self.indices = np.zeros(n * w, dtype=np.int32)
        self.data = np.zeros(n * w, dtype=np.float64)
        self.hierarchy = None
        self.hierarchy_matrix = None
        self.hierarchy_sparse = True
        self.steps_since_build = 0
        self.last_iterations = 0

    def assemble(self, h: float, dt: float) -> sp.csr_matrix:
        _assemble_rows(self.st, h, dt, self.psi0, self.relax, self.cols, self.vals, self.counts, self.b)
        np.cumsum(self.counts, out=self.indptr[1:])
        _compact(self.cols, self.vals, self.counts, self.indptr, self.indices, self.data)
        nnz = int(self.indptr[-1])
        a = sp.csr_matrix((self.data[:nnz], self.indices[:nnz], self.indptr),
                          shape=(self.n, self.n), copy=False)
        return a

    def solve(self, h: float, dt: float, p0: np.ndarray) -> tuple[np.ndarray, SolveInfo]:
        t0 = time.perf_counter()
        a = self.assemble(h, dt)
        b = self.b - self.b.mean()  # project onto the range of A (null space: constants)
        t1 = time.perf_counter()
        rebuilt = False
        if (self.hierarchy is None or self.steps_since_build >= self.rebuild_every
                or self.last_iterations > self.rebuild_iters):
            # a copy: `a` views buffers that the next assembly overwrites, and the
            # hierarchy (its finest level and smoothers) must outlive this step
            self.hierarchy_matrix = a.copy()
            # canonical (sorted) column order first: pyamg sorts the indices in place
            # anyway, and the setup's rounding depends on that order, so a hierarchy
            # rebuilt on resume from the stored (sorted) matrix is then identical
            self.hierarchy_matrix.sort_indices()
            self.hierarchy_sparse = True
            self.hierarchy = self._build_hierarchy(self.hierarchy_matrix)
            self.steps_since_build = 0
            rebuilt = True
        self.steps_since_build += 1
        t2 = time.perf_counter()
        residuals: list[float] = []
        bnorm = float(np.linalg.norm(b))
        # A source that is uniform (e.g. the density term on a lattice at rest with g = 0)
        # projects to rounding noise; a relative tolerance on noise is unreachable.
        if bnorm <= 1e-10 * float(np.linalg.norm(self.b)):
            bnorm = 0.0
        if bnorm == 0.0:
            p = p0.copy()
            info = 0
            residuals = [0.0]
        else:
            p, info = pcg(a, b, p0, self._preconditioner(), self.tol, self.maxiter, residuals)
            if info != 0:
                # A stale or sparsified hierarchy can fail on a matrix that has changed
                # a lot (a breakdown, or no convergence): retry once with a hierarchy of
                # the current, full matrix before reporting a failure.
                self.hierarchy_matrix = a.copy()
                self.hierarchy_matrix.sort_indices()
                self.hierarchy_sparse = False
                self.hierarchy = self._build_hierarchy(self.hierarchy_matrix, sparsify=False)
                self.steps_since_build = 1
                rebuilt = True
                residuals = []
                p, info = pcg(a, b, p0, self._preconditioner(), self.tol, self.maxiter,
                              residuals)
        t3 = time.perf_counter()
        iters = max(len(residuals) - 1, 0)
        self.last_iterations = iters
        rel = float(residuals[-1]) / bnorm if bnorm > 0 else 0.0
        return p, SolveInfo(iterations=iters, residual=rel, converged=(info == 0),
                            rebuilt=rebuilt, t_assemble=t1 - t0, t_setup=t2 - t1,
                            t_solve=t3 - t2)

    def _preconditioner(self) -> "VCycle":
        """One V-cycle of the AMG hierarchy, with its constant component removed
        (see :class:`VCycle`); built once per hierarchy."""
        if getattr(self, "_vcycle_of", None) is not self.hierarchy:
            self._vcycle = VCycle(self.hierarchy)
            self._vcycle_of = self.hierarchy
        return self._vcycle

    def set_pressure(self, p: np.ndarray) -> None:
        _set_pressure(self.st, p)

    @staticmethod
    def _build_hierarchy(a: sp.csr_matrix, sparsify: bool = True):
        # pyamg's setup estimates spectral radii (prolongation smoother weights) from a
        # start vector drawn from NumPy's *global* RNG (pyamg.util.linalg
        # .approximate_spectral_radius): unseeded, two identical runs -- or a resumed run
        # and the uninterrupted one -- would get slightly different preconditioners and
        # PPE solutions (~1e-14 differences in x after one step).  A fixed seed makes the
        # hierarchy a function of the matrix alone; the caller's RNG state is restored.
        saved = np.random.get_state()
        np.random.seed(20240607)
        try:
            proxy = sparsified(a, SPARSIFY_TOL) if sparsify else a
            return pyamg.smoothed_aggregation_solver(proxy, symmetry="symmetric",
                                                     max_coarse=200, **SMOOTHERS)
        finally:
            np.random.set_state(saved)

    # The preconditioner is part of the state that makes a resumed run identical to an
    # uninterrupted one.  pyamg hierarchies do not pickle, but their setup is
    # deterministic, so the matrix they were built from is stored and rebuilt on load.
    def state(self) -> dict:
        m = self.hierarchy_matrix
        return {"matrix": None if m is None else (m.data, m.indices, m.indptr, m.shape),
                "sparse": self.hierarchy_sparse,
                "steps_since_build": self.steps_since_build,
                "last_iterations": self.last_iterations}

    def restore(self, state: dict) -> None:
        if state["matrix"] is not None:
            data, indices, indptr, shape = state["matrix"]
            self.hierarchy_matrix = sp.csr_matrix((data, indices, indptr), shape=shape)
            self.hierarchy_sparse = state.get("sparse", True)
            self.hierarchy = self._build_hierarchy(self.hierarchy_matrix, self.hierarchy_sparse)
        self.steps_since_build = state["steps_since_build"]
        self.last_iterations = state["last_iterations"]


@ti.kernel
def project_velocity(st: ti.template(), h: ti.f64, dt: ti.f64):
    """v^{n+1} = v* - (dt/rho) grad p, eq. (17), with the corrective gradient of eq. (5)
    written with the same pair density as the PPE:
    (grad p / rho)_i = a^{-1} sum_j 2 (p_j - p_i) / (rho_i + rho_j) grad W_ij / psi_j,
    which is the usual corrected gradient divided by rho_i inside one phase and keeps a
    light particle next to a heavy one from feeling the heavy side's full gradient."""
    for i in range(st.n_fluid):
        g = ti.Vector([0.0, 0.0])
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            xij = st.x[i] - st.x[j]
            g += 2.0 * (st.p[j] - st.p[i]) / (st.rho[i] + st.rho[j]) / st.psi[j] * \
                kernel_f(xij.norm(), h) * xij
        st.v[i] = st.vstar[i] - dt * (st.corr[i] @ g)
