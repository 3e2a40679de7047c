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

    div v*_i / dt + gamma (psi0 - psi*_i) / (psi0 dt dt_r),

the second term demanding that the number density at r* return to the lattice value
psi0 = 1/dx^2 within about 1/gamma steps (``solver.density_relaxation``, gamma = 0 turns
it off).  At rest on the lattice psi* = psi0 and the term vanishes.  dt_r is the step dt
itself, except for a step to an output time just after another, where it is at least a
quarter of the time-step limits' step (timestep.relaxation_step): a step of 1e-7 t* would otherwise
demand the density back at 1e7 times the speed.

Pair density across the interface (``solver.pair_density``).  The mean (rho_i + rho_j)/2
is exact for the hydrostatic pressure of a flat density jump only when the jump lies
midway between i and j; for a pair 3 dx apart with the jump 0.5 dx from one end the
pressure difference it implies is 19 % off, and the fluid at rest moves (4.8e-3 sqrt(gH)
at 20 across, t* = 2).  With ``step`` an unlike pair's density weights each side by its
distance to the colour step, rho_ij = (d_i rho_i + d_j rho_j) / (d_i + d_j) (d from
surface_tension.colour_step_distances): p_j - p_i = rho_ij g . x_ij is then exact across
a flat jump, as in a ghost-fluid discretisation, and the same fluid stays at rest to
rounding (1.8e-14).  Symmetric in i and j, so A stays symmetric.

Ghost pressures follow the Neumann condition (see :mod:`boundary`): p_g = p_k + o_g,
with o_g moved to the right-hand side.

The system is assembled in a Taichi kernel straight into preallocated NumPy CSR arrays
and solved by conjugate gradients (:mod:`rti_taichi.linalg.krylov`) preconditioned with
a smoothed-aggregation hierarchy built from pyamg's parts (:mod:`rti_taichi.linalg.amg`:
the setup and the V-cycle) on the sparsified proxy of the matrix (:func:`_sparsify`),
which is reused across steps and rebuilt every ``amg_rebuild_every`` steps or when the
iteration count passes ``amg_rebuild_iters``; the V-cycle's finest level smooths the
current step's proxy, not the one the hierarchy was built on.
This module is the Taichi side (assembly, projection) and :class:`PressureSolver`, which
ties them together.
"""

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import taichi as ti

from ..linalg.amg import SPARSIFY_TOL, VCycle, smoothed_aggregation, sparsified
from ..linalg.krylov import pcg
from ..sph.boundary import neumann_offset
from ..sph.kernel import kernel_f

# A source that is uniform (e.g. the density term on a lattice at rest with g = 0)
# projects onto the range of A as rounding noise, of the order of the machine epsilon
# (2.2e-16) times ||b||; a relative tolerance on noise is unreachable.  Below
# UNIFORM_SOURCE_RTOL times ||b|| (the source before the projection) the projected source
# counts as zero: far above that noise, far below any real source.
UNIFORM_SOURCE_RTOL = 1e-10


@ti.func
def step_inverse_density(st: ti.template(), i: ti.i32, j: ti.i32) -> ti.f64:
    """1/rho_ij = (d_i + d_j)/(d_i rho_i + d_j rho_j) (m^3/kg) of the pair density ``step``
    (see the module docstring) for a pair across the interface; 0 for a pair within one
    phase, which keeps the mean's 2/(rho_i + rho_j) and its rounding."""
    r = 0.0
    if st.colour[st.src[j]] != st.colour[i]:
        di = st.step_dist[i]
        dj = st.step_dist[j]
        if di > 0.0 and dj > 0.0:
            r = (di + dj) / (di * st.rho[i] + dj * st.rho[j])
    return r


@ti.kernel
def _assemble(st: ti.template(), at_step: ti.template(), h: ti.f64, dt: ti.f64, psi0: ti.f64,
              relax: ti.f64, indptr: ti.types.ndarray(), indices: ti.types.ndarray(),
              data: ti.types.ndarray(), b: ti.types.ndarray()):
    """The PPE rows straight into CSR arrays, one pass over each particle's neighbours.

    Row i has n_nbr[i] + 1 slots (the diagonal first): its pattern is known from the
    neighbour table before any value, so ``indptr`` is a prefix sum and every row is
    written in place, in parallel.  A ghost whose source is already in the row (near a
    wall) adds to that entry; the slots it leaves free are kept as explicit zeros on the
    row's last column (SciPy and pyamg's smoothers add them as 0; the AMG hierarchy is
    built on a proxy without zeros, amg.sparsified).  The corrective divergence of v*
    (operators.divergence: sum_j (v*_j - v*_i) . (a grad W_ij) / psi_j) is accumulated
    in the same loop as sum_ab a_ab G_ab with G = sum_j (v*_j - v*_i) (x) grad W_ij /
    psi_j, so that each pair's kernel derivative is evaluated once."""
    n = st.n_fluid
    ti.loop_config(serialize=True)  # a prefix sum: serial, O(n) (over st.n_serial: particles.py)
    for i in range(st.n_serial[None] + 1):
        if i == 0:
            indptr[0] = 0
        else:
            indptr[i] = indptr[i - 1] + st.n_nbr[i - 1] + 1
    for i in range(n):
        vi = 1.0 / st.psi[i]
        start = indptr[i]
        g = ti.Matrix.zero(ti.f64, st.dim, st.dim)
        ghost_rhs = 0.0
        diag = 0.0
        cnt = 1
        near_wall = 0
        for k in range(st.n_nbr[i]):
            if st.nbr[i, k] >= n:
                near_wall = 1
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            xij = st.x[i] - st.x[j]
            f = kernel_f(xij.norm(), h, st.dim)
            g += (st.vstar[j] - st.vstar[i]).outer_product(f * xij) / st.psi[j]
            e = -vi / st.psi[j] * 2.0 / (st.rho[i] + st.rho[j]) * f
            if ti.static(at_step):
                r = step_inverse_density(st, i, j)
                if r > 0.0:
                    e = -vi / st.psi[j] * r * f
            col = st.src[j]
            if j >= n:
                # ghost: p_g = p_src + the Neumann offset, moved to the right-hand side
                ghost_rhs += e * neumann_offset(st, j, dt)
            if col != i:
                diag += e
                slot = cnt
                if near_wall:
                    for q in range(1, cnt):
                        if indices[start + q] == col:
                            slot = q
                if slot == cnt:
                    indices[start + cnt] = col
                    data[start + cnt] = -e
                    cnt += 1
                else:
                    data[start + slot] -= e
        c = st.corr[i]
        div = 0.0
        for a in ti.static(range(st.dim)):
            for bb in ti.static(range(st.dim)):
                div += c[a, bb] * g[a, bb]
        st.div[i] = div
        source = div / dt + relax * (psi0 - st.psi[i]) / (psi0 * dt * dt)
        indices[start] = i
        data[start] = diag
        last = indices[start + cnt - 1]
        for q in range(cnt, st.n_nbr[i] + 1):
            indices[start + q] = last
            data[start + q] = 0.0
        b[i] = -vi / (2.0 * st.lap_norm[i]) * source + ghost_rhs


@ti.func
def _proxy_keeps(i: ti.i32, j: ti.i32, v: ti.f64, tol: ti.f64, d_i: ti.f64,
                 d_j: ti.f64) -> ti.i32:
    """Whether the proxy keeps the entry a_ij = v of row i (:func:`_sparsify`'s drop
    rule, that of linalg.amg.sparsified): off the diagonal, not an explicit zero, and
    |v| >= tol min(a_ii, a_jj)."""
    return j != i and v != 0.0 and ti.abs(v) >= tol * ti.min(d_i, d_j)


@ti.kernel
def _sparsify(n: ti.i32, tol: ti.f64, indptr: ti.types.ndarray(), indices: ti.types.ndarray(),
              data: ti.types.ndarray(), diag: ti.types.ndarray(), out_ptr: ti.types.ndarray(),
              out_idx: ti.types.ndarray(), out_val: ti.types.ndarray()):
    """The AMG proxy of an assembled PPE (CSR as :func:`_assemble` writes it: each row's
    diagonal in its first slot, zero-padded): :func:`rti_taichi.linalg.amg.sparsified`,
    its NumPy twin, in passes: the diagonal into ``diag`` (n), count, serial prefix sum,
    fill.  The compact diagonal is what the drop rule reads for every entry (a_jj): read
    through indptr from the matrix it cost 7.5 against 4.4 ms a call at 200x400.  Off-diagonal
    entries below ``tol`` min(a_ii, a_jj) and explicit zeros are dropped, and each
    diagonal is minus the sum of the kept off-diagonal entries of its row (zero row
    sums, the null space of A).  Rows keep the diagonal first and the assembly's column
    order (the twin sorts them): the same matrix up to the order of each row's sum.  A
    row that keeps no off-diagonal entry keeps its diagonal as an explicit zero, which
    the twin drops (Gauss-Seidel leaves a row with a zero diagonal alone)."""
    for i in range(n):
        diag[i] = data[indptr[i]]
    for i in range(n):
        if i == 0:
            out_ptr[0] = 0
        d_i = diag[i]
        c = 1
        for q in range(indptr[i] + 1, indptr[i + 1]):
            j = indices[q]
            v = data[q]
            if _proxy_keeps(i, j, v, tol, d_i, diag[j]):
                c += 1
        out_ptr[i + 1] = c
    ti.loop_config(serialize=True)   # prefix sum over a run-time count (particles.py)
    for i in range(n):
        out_ptr[i + 1] += out_ptr[i]
    for i in range(n):
        d_i = diag[i]
        start = out_ptr[i]
        k = start + 1
        total = 0.0
        for q in range(indptr[i] + 1, indptr[i + 1]):
            j = indices[q]
            v = data[q]
            if _proxy_keeps(i, j, v, tol, d_i, diag[j]):
                out_idx[k] = j
                out_val[k] = v
                total += v
                k += 1
        out_idx[start] = i
        out_val[start] = -total


@ti.kernel
def _set_pressure(st: ti.template(), p: ti.types.ndarray()):
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.p[i] = p[i]


def _csr_view(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
              n: int) -> sp.csr_matrix:
    """An n x n CSR matrix on the first indptr[-1] entries of the buffers, without a
    copy.  SciPy's constructor copies a slice of a buffer more than twice its length
    (``_prune_array`` in its format check), which the buffers, sized for a full
    neighbour table, always are: 0.46 ms a step for the matrix at 100x200.  The arrays
    are set on an empty matrix, whose sortedness flags are computed when first asked."""
    m = sp.csr_matrix((n, n), dtype=data.dtype)
    nnz = int(indptr[-1])
    m.indptr, m.indices, m.data = indptr, indices[:nnz], data[:nnz]
    return m


@dataclass
class SolveInfo:
    """One PPE solve: CG iterations, relative residual ||r||/||b||, whether it converged
    and whether the hierarchy was rebuilt, and the wall times (s) of the assembly, the
    setup (hierarchy rebuild, this step's proxy and V-cycle) and the Krylov solve."""
    iterations: int
    residual: float
    converged: bool
    rebuilt: bool
    t_assemble: float
    t_setup: float
    t_solve: float


class PressureSolver:
    """Assembles and solves the PPE of one simulation; keeps the AMG hierarchy."""

    def __init__(self, st, tol: float = 1e-8, maxiter: int = 300, rebuild_every: int = 25,
                 rebuild_iters: int = 40, psi0: float = 1.0, relax: float = 0.0,
                 at_step: int = 0):
        n, w = st.n_fluid, st.nbr_cap + 1
        self.st = st
        self.at_step = at_step      # 1: the pair density ``step`` (module docstring)
        self.n = n
        self.tol = tol
        self.psi0 = psi0
        self.relax = relax
        self.maxiter = maxiter
        self.rebuild_every = rebuild_every
        self.rebuild_iters = rebuild_iters
        self.b = np.zeros(n, dtype=np.float64)
        self.indptr = np.zeros(n + 1, dtype=np.int32)
        self.indices = np.zeros(n * w, dtype=np.int32)
        self.data = np.zeros(n * w, dtype=np.float64)
        # the current matrix's AMG proxy, the finest level of each step's V-cycle
        self.proxy_diag = np.zeros(n, dtype=np.float64)
        self.proxy_ptr = np.zeros(n + 1, dtype=np.int32)
        self.proxy_idx = np.zeros(n * w, dtype=np.int32)
        self.proxy_val = np.zeros(n * w, dtype=np.float64)
        self.hierarchy = None
        self.hierarchy_matrix = None
        self.hierarchy_sparse = True
        self.steps_since_build = 0
        self.last_iterations = 0

    def assemble(self, h: float, dt: float, dt_relax: float | None = None) -> sp.csr_matrix:
        """The matrix (a view of buffers the next call overwrites) and ``self.b`` of a step
        of ``dt`` s, the density term relaxing over ``dt_relax`` s (default ``dt``;
        timestep.relaxation_step)."""
        relax = self.relax
        if dt_relax is not None and dt_relax != dt:
            # gamma / (dt dt_r) = (gamma dt / dt_r) / dt^2; a step that keeps its own
            # dt_r keeps gamma as it is, and so the bits of its source
            relax = self.relax * (dt / dt_relax)
        _assemble(self.st, self.at_step, h, dt, self.psi0, relax, self.indptr,
                  self.indices, self.data, self.b)
        return _csr_view(self.data, self.indices, self.indptr, self.n)

    def proxy(self) -> sp.csr_matrix:
        """The sparsified proxy (:func:`_sparsify`) of the matrix of the last
        :meth:`assemble`, viewing buffers that the next call overwrites."""
        _sparsify(self.n, SPARSIFY_TOL, self.indptr, self.indices, self.data,
                  self.proxy_diag, self.proxy_ptr, self.proxy_idx, self.proxy_val)
        return _csr_view(self.proxy_val, self.proxy_idx, self.proxy_ptr, self.n)

    def solve(self, h: float, dt: float, p0: np.ndarray,
              dt_relax: float | None = None) -> tuple[np.ndarray, SolveInfo]:
        t0 = time.perf_counter()
        a = self.assemble(h, dt, dt_relax)
        b = self.b - self.b.mean()  # project onto the range of A (null space: constants)
        t1 = time.perf_counter()
        rebuilt = False
        rebuild = (self.hierarchy is None or self.steps_since_build >= self.rebuild_every
                   or self.last_iterations > self.rebuild_iters)
        # this step's proxy: the V-cycle's finest level, and what a rebuild is built on
        proxy = self.proxy() if (rebuild or self.hierarchy_sparse) else None
        if rebuild:
            # a copy: the proxy views buffers that the next step overwrites, and the
            # hierarchy must outlive this step; kept for checkpoints (state())
            self.hierarchy_matrix = proxy.copy()
            self.hierarchy_sparse = True
            self.hierarchy = smoothed_aggregation(self.hierarchy_matrix)
            self.steps_since_build = 0
            rebuilt = True
        self.steps_since_build += 1
        m = self._preconditioner()
        if self.hierarchy_sparse:
            # the finest level smooths this step's proxy (VCycle.with_finest); after a
            # failed solve the hierarchy is the full matrix's (below), kept as it is until
            # the next rebuild: that is the fallback for a matrix the proxy served badly
            m = m.with_finest(proxy)
        t2 = time.perf_counter()
        residuals: list[float] = []
        bnorm = float(np.linalg.norm(b))
        # a uniform source projects to rounding noise (see UNIFORM_SOURCE_RTOL)
        if bnorm <= UNIFORM_SOURCE_RTOL * float(np.linalg.norm(self.b)):
            bnorm = 0.0
        if bnorm == 0.0:
            p = p0.copy()
            info = 0
            residuals = [0.0]
        else:
            p, info = pcg(a, b, p0, m, self.tol, self.maxiter, residuals)
            if info != 0:
                # A stale or sparsified hierarchy can fail on a matrix that has changed
                # a lot (a breakdown, or no convergence): retry once with a hierarchy of
                # the current, full matrix before reporting a failure.
                self.hierarchy_matrix = a.copy()
                self.hierarchy_sparse = False
                self.hierarchy = smoothed_aggregation(self.hierarchy_matrix)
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

    # The preconditioner is part of the state that makes a resumed run identical to an
    # uninterrupted one.  Its setup is deterministic (linalg.amg.smoothed_aggregation), so
    # the matrix it was built on (this step's proxy, or after a failed solve the full
    # matrix) is stored and the hierarchy rebuilt from it on load.
    def state(self) -> dict:
        m = self.hierarchy_matrix
        return {"matrix": None if m is None else (m.data, m.indices, m.indptr, m.shape),
                "sparse": self.hierarchy_sparse, "built_on_matrix": True,
                "steps_since_build": self.steps_since_build,
                "last_iterations": self.last_iterations}

    def restore(self, state: dict) -> None:
        if state["matrix"] is not None:
            data, indices, indptr, shape = state["matrix"]
            self.hierarchy_matrix = sp.csr_matrix((data, indices, indptr), shape=shape)
            self.hierarchy_sparse = state.get("sparse", True)
            if not state.get("built_on_matrix") and self.hierarchy_sparse:
                # a checkpoint of an earlier release: the full matrix, sparsified here and
                # kept as what the hierarchy is built on (the next checkpoint stores it so)
                self.hierarchy_matrix = sparsified(self.hierarchy_matrix, SPARSIFY_TOL)
            self.hierarchy = smoothed_aggregation(self.hierarchy_matrix)
        self.steps_since_build = state["steps_since_build"]
        self.last_iterations = state["last_iterations"]


@ti.kernel
def project_velocity(st: ti.template(), at_step: ti.template(), h: ti.f64, dt: ti.f64):
    """v^{n+1} = v* - (dt/rho) grad p, eq. (17), with the corrective gradient of eq. (5)
    written with the same pair density as the PPE:
    (grad p / rho)_i = a^{-1} sum_j 2 (p_j - p_i) / (rho_i + rho_j) grad W_ij / psi_j,
    which is the usual corrected gradient divided by rho_i inside one phase and keeps a
    light particle next to a heavy one from feeling the heavy side's full gradient.  With
    ``at_step`` an unlike pair uses the pair density ``step`` instead (module
    docstring)."""
    for i in range(st.n_fluid):
        g = ti.Vector.zero(ti.f64, st.dim)
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            xij = st.x[i] - st.x[j]
            if ti.static(at_step):
                w = 2.0 * (st.p[j] - st.p[i]) / (st.rho[i] + st.rho[j]) / st.psi[j]
                r = step_inverse_density(st, i, j)
                if r > 0.0:
                    w = (st.p[j] - st.p[i]) * r / st.psi[j]
                g += w * kernel_f(xij.norm(), h, st.dim) * xij
            else:   # (one expression: its rounding is the default run's, bit for bit)
                g += 2.0 * (st.p[j] - st.p[i]) / (st.rho[i] + st.rho[j]) / st.psi[j] * \
                    kernel_f(xij.norm(), h, st.dim) * xij
        st.v[i] = st.vstar[i] - dt * (st.corr[i] @ g)
