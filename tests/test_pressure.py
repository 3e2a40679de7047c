"""The PPE, eq. (19): a manufactured solution, solver convergence, the projection."""
import numpy as np

from rti_taichi.sph import boundary

from rti_taichi.sph import operators
from rti_taichi.isph.pressure import project_velocity
from tests.helpers import make_sim, set_vector


def _p_exact(x, y):
    # non-zero normal derivative on every wall, so the Neumann condition is exercised
    return np.cos(np.pi * x) * np.cos(np.pi * y) + 0.3 * x ** 2 * y


def _grad_p_exact(x, y):
    return np.stack([-np.pi * np.sin(np.pi * x) * np.cos(np.pi * y) + 0.6 * x * y,
                     -np.pi * np.cos(np.pi * x) * np.sin(np.pi * y) + 0.3 * x ** 2], axis=1)


def test_manufactured_pressure_is_recovered():
    """With v* = dt grad p_e / rho, eq. (19) and its Neumann condition have the solution
    p_e (up to a constant); at 60x120 the discrete solution matches to < 1 %."""
    sim = make_sim("case.kind=stratified", "case.density_ratio=1.0", "resolution.nx=60")
    sim.refresh_geometry()
    st, dt = sim.st, 0.01
    x = st.fluid("x")
    set_vector(st.vstar, dt * _grad_p_exact(x[:, 0], x[:, 1]), st.cap)
    boundary.fill_ghost_vstar(st)
    p, info = sim.ppe.solve(sim.h, dt, np.zeros(st.n_fluid))
    assert info.converged and info.residual < sim.cfg.solver.ppe_tol
    pe = _p_exact(x[:, 0], x[:, 1])
    err = np.linalg.norm((p - p.mean()) - (pe - pe.mean())) / np.linalg.norm(pe - pe.mean())
    print(f"\nmanufactured PPE: relative L2 error {err:.2e}, {info.iterations} CG iterations")
    assert err < 2.4e-3        # 1.5 x the measured 1.6e-3 (the README's)

    # the projection removes the divergence of v*: report the reduction
    sim.ppe.set_pressure(p)
    boundary.fill_ghost_pressure(st, dt)
    div_before = np.abs(st.fluid("div")).max()
    project_velocity(st, 0, sim.h, dt)
    boundary.fill_ghost_velocity_reflected(st, st.v)
    operators.divergence_field(st, st.v, st.div, sim.h)
    div_after = np.abs(st.fluid("div"))
    reach = 3 * sim.h
    interior = ((x[:, 0] > reach) & (x[:, 0] < sim.width - reach)
                & (x[:, 1] > reach) & (x[:, 1] < sim.height - reach))
    print(f"max |div v*| = {div_before:.3e} 1/s; after projection {div_after.max():.3e} "
          f"(interior {div_after[interior].max():.3e}) 1/s")
    # Interior: the PPE Laplacian and div(grad) differ by the operators' O(dx^2)
    # truncation error (measured: 1.6e-3, 6.3e-4, 3.5e-4 of 0.2 at nx = 30, 60, 120),
    # so 1 % of the input divergence is the bound.  The wall rows keep an O(1) residue
    # (0.036 at every resolution), because the mirror pressure uses v* at the mirrored
    # particle, not at the wall: a first-order Neumann closure.  Bounded, not converging.
    assert div_after[interior].max() < 0.01 * div_before
    assert div_after.max() < 0.25 * div_before


def _projected_cellular_flow(nx: int, no_slip: bool = False) -> float:
    """max |v^{n+1} - v| / max |v| after one projection of a cellular flow on the 1 x 2
    box as both v^n and v* (no increment), divergence-free with v . n = 0 on every wall:
    psi = sin(pi x) sin(pi y / 2) (slip along the walls), or with ``no_slip``
    psi = sin^2(pi x) sin^2(pi y / 2) (v = 0 on the walls)."""
    sim = make_sim(f"resolution.nx={nx}", "case.density_ratio=1.0",
                   "solver.density_relaxation=0")
    sim.refresh_geometry()
    st, dt = sim.st, 1e-3
    x = st.fluid("x")
    sx, cx = np.sin(np.pi * x[:, 0]), np.cos(np.pi * x[:, 0])
    sy, cy = np.sin(0.5 * np.pi * x[:, 1]), np.cos(0.5 * np.pi * x[:, 1])
    if no_slip:
        v = np.stack([np.pi * sx ** 2 * sy * cy, -2 * np.pi * sx * cx * sy ** 2], axis=1)
    else:
        v = np.stack([0.5 * np.pi * sx * cy, -np.pi * cx * sy], axis=1)
    set_vector(st.v, v, st.cap)
    set_vector(st.vstar, v, st.cap)
    boundary.fill_ghost_vstar(st)
    p, info = sim.ppe.solve(sim.h, dt, np.zeros(st.n_fluid))
    assert info.converged
    sim.ppe.set_pressure(p)
    boundary.fill_ghost_pressure(st, dt)
    project_velocity(st, 0, sim.h, dt)
    return float(np.abs(st.fluid("v") - v).max() / np.abs(v).max())


def test_projection_keeps_a_divergence_free_flow_at_the_walls():
    """A divergence-free flow with no normal velocity at the walls passes through the
    projection unchanged to the operators' O(dx^2): measured 2.2e-6 and 5.7e-7 of max|v|
    at 20 and 40 across (the no-slip flow below: 8.7e-4, 2.4e-4).  With the Neumann offset on v* (not v* - v^n) and an even copy of
    v^n in the ghosts, as before 2026-12-22, the particles next to the walls lost their
    normal velocity: 3.2e-2 and 1.6e-2, first order."""
    coarse, fine = _projected_cellular_flow(20), _projected_cellular_flow(40)
    print(f"\ncellular flow, one projection: {coarse:.2e} (20 across), {fine:.2e} (40)")
    assert coarse < 3.4e-6                # 1.5 x the measured 2.2e-6
    assert fine < 8.6e-7                  # 1.5 x the measured 5.7e-7
    assert coarse / fine > 3.0            # second order (3.9 measured)
    # a flow that is also no-slip (v = 0 on the walls): 8.7e-4 and 2.4e-4, second order;
    # the old condition's 4.4e-3 and 1.1e-3 were second order too, 5x larger
    coarse, fine = (_projected_cellular_flow(n, no_slip=True) for n in (20, 40))
    print(f"no-slip cellular flow: {coarse:.2e} (20 across), {fine:.2e} (40)")
    assert coarse < 1.3e-3                # 1.5 x the measured 8.7e-4
    assert fine < 3.6e-4                  # 1.5 x the measured 2.4e-4
    assert coarse / fine > 3.0            # (3.7 measured)


def test_amg_preconditioned_cg_reduces_residual_fast():
    """A fresh hierarchy reaches 1e-8 in a few tens of iterations (pyamg's SA + CG)."""
    sim = make_sim("case.kind=stratified", "resolution.nx=40")
    sim.refresh_geometry()
    st, dt = sim.st, 0.01
    rng = np.random.default_rng(3)
    set_vector(st.vstar, rng.normal(size=(st.n_fluid, 2)) * 1e-3, st.cap)
    boundary.fill_ghost_vstar(st)
    _, info = sim.ppe.solve(sim.h, dt, np.zeros(st.n_fluid))
    print(f"\nrandom v*: {info.iterations} iterations to {info.residual:.1e}")
    assert info.converged and info.iterations < 40


def test_sparsified_proxy_keeps_null_space_and_leaves_matrix_alone():
    """The AMG proxy: symmetric, zero row sums, fewer entries; the input is untouched."""
    from rti_taichi.linalg.amg import SPARSIFY_TOL, sparsified

    sim = make_sim("resolution.nx=30")
    sim.refresh_geometry()
    a = sim.ppe.assemble(sim.h, 0.01).copy()
    before = (a.data.copy(), a.indices.copy(), a.indptr.copy())
    f = sparsified(a, SPARSIFY_TOL)
    assert np.array_equal(a.data, before[0]) and np.array_equal(a.indices, before[1])
    assert np.array_equal(a.indptr, before[2])
    assert abs(f - f.T).max() < 1e-14
    assert np.abs(np.asarray(f.sum(axis=1))).max() < 1e-12
    assert f.nnz < 0.5 * a.nnz and f.diagonal().min() > 0


def _pyamg_solver(h):
    """pyamg's MultilevelSolver on the levels of our hierarchy ``h``, with the V-cycle's
    smoothers and pyamg's 'pinv' coarse solver."""
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    from rti_taichi.linalg.amg import SMOOTHERS

    levels = []
    for lvl in h.levels:
        level = MultilevelSolver.Level()
        level.A = lvl.A
        if lvl.P is not None:
            level.P, level.R = lvl.P, lvl.R
        levels.append(level)
    ml = MultilevelSolver(levels, coarse_solver="pinv")
    change_smoothers(ml, SMOOTHERS["presmoother"], SMOOTHERS["postsmoother"])
    return ml


def test_preconditioner_is_pyamgs_v_cycle():
    """The hand-written V-cycle applies exactly the operator of pyamg's
    aspreconditioner (without its extra residual norms) on the same hierarchy, less the
    constant; with its own finest matrix it is pyamg's V-cycle of the hierarchy whose
    finest level is that matrix."""
    sim = make_sim("resolution.nx=24")
    for _ in range(3):
        sim.step(10.0)
    r = np.random.default_rng(1).normal(size=sim.st.n_fluid)
    h = sim.ppe.hierarchy
    m = sim.ppe._preconditioner()
    ours = m @ r
    ref = _pyamg_solver(h).aspreconditioner(cycle="V") @ r
    assert np.array_equal(ours, ref - ref.mean())

    sim.step(10.0)       # the matrix has moved on; the hierarchy is the one of step 1
    assert sim.ppe.steps_since_build > 1
    proxy = sim.ppe.proxy().copy()
    fine = h.levels[0].A
    h.levels[0].A = proxy
    try:
        ref = _pyamg_solver(h).aspreconditioner(cycle="V") @ r
    finally:
        h.levels[0].A = fine
    assert np.array_equal(m.with_finest(proxy) @ r, ref - ref.mean())
    assert not np.array_equal(ours, m.with_finest(proxy) @ r)


def test_smoothed_aggregation_is_a_galerkin_hierarchy_of_the_constant():
    """linalg.amg.smoothed_aggregation on a PPE proxy: P carries a coarse vector onto the
    fine constant (the null space), which each coarse matrix R A P (R = P^T) annihilates;
    every level is symmetric (to rounding, as the proxy is); the setup is a function of
    the matrix alone.  The geometry is refreshed first: after a step the ghosts are the
    mirrors of the positions the step started from, and a matrix assembled on them is
    not symmetric (~1e-3 near the walls), unlike the step's own."""
    from rti_taichi.linalg.amg import MAX_COARSE, smoothed_aggregation

    sim = make_sim("resolution.nx=40")
    for _ in range(3):
        sim.step(10.0)
    sim.refresh_geometry()
    sim.ppe.assemble(sim.h, 0.01)
    proxy = sim.ppe.proxy().copy()
    assert abs(proxy - proxy.T).max() < 1e-14 * abs(proxy).max()
    h = smoothed_aggregation(proxy)
    assert len(h.levels) >= 2 and h.levels[-1].A.shape[0] <= MAX_COARSE
    cand = np.ones(proxy.shape[0])   # each level's near-null vector: ones, then P^-1 of it
    for fine, coarse in zip(h.levels[:-1], h.levels[1:]):
        a, p = fine.A, fine.P
        scale = abs(a).max()
        assert (fine.R != p.T).nnz == 0
        assert abs(coarse.A - p.T @ a @ p).max() < 1e-12 * scale
        cand_next = np.linalg.lstsq(p.toarray(), cand, rcond=None)[0]
        assert np.abs(p @ cand_next - cand).max() < 1e-12 * np.abs(cand).max()
        assert np.abs(coarse.A @ cand_next).max() < 1e-12 * scale * np.abs(cand_next).max()
        assert abs(coarse.A - coarse.A.T).max() < 1e-12 * scale
        cand = cand_next
    again = smoothed_aggregation(proxy)
    assert all((x.A != y.A).nnz == 0 for x, y in zip(h.levels, again.levels))


def test_spectral_radius_is_a_tight_upper_estimate():
    """The prolongation smoother's rho (Lanczos, linalg.amg.spectral_radius): above the
    largest eigenvalue of D^-1 A and by no more than the safety factor."""
    import scipy.linalg

    from rti_taichi.linalg.amg import RHO_SAFETY, spectral_radius

    sim = make_sim("resolution.nx=16")
    sim.step(10.0)
    sim.refresh_geometry()   # ghosts at the current positions: a symmetric matrix
    sim.ppe.assemble(sim.h, 0.01)
    a = sim.ppe.proxy().copy()
    a.eliminate_zeros()
    d = a.diagonal()
    exact = scipy.linalg.eigh(a.toarray(), np.diag(d), eigvals_only=True)[-1]
    rho = spectral_radius(a, 1.0 / d)
    assert exact <= rho <= RHO_SAFETY * exact * (1 + 1e-12), (rho, exact)


def test_own_hierarchy_converges_as_pyamgs(monkeypatch):
    """CG with the V-cycle of our setup takes at most one iteration more than with
    pyamg's smoothed_aggregation_solver on the same proxy (pyamg's defaults, our
    smoothers), on the PPE of a 60x120 run's 31st step, from the run's initial guess to
    its tolerance."""
    import pyamg

    from rti_taichi.isph import pressure
    from rti_taichi.linalg.amg import MAX_COARSE, SMOOTHERS, VCycle, smoothed_aggregation
    from rti_taichi.linalg.krylov import pcg

    sim = make_sim("resolution.nx=60")
    for _ in range(30):
        sim.step(10.0)
    caught = {}

    def catch(a, b, x0, m, tol, maxiter, residuals=None):
        caught.update(a=a.copy(), b=b.copy(), x0=x0.copy(), tol=tol, maxiter=maxiter)
        return pcg(a, b, x0, m, tol, maxiter, residuals)

    monkeypatch.setattr(pressure, "pcg", catch)
    sim.step(10.0)
    proxy = sim.ppe.proxy().copy()   # of the matrix just solved
    # pyamg draws its spectral-radius start vector from NumPy's global RNG: seeded here
    # (and the caller's state restored) so that the comparison is the same every time
    saved = np.random.get_state()
    np.random.seed(0)
    try:
        theirs = pyamg.smoothed_aggregation_solver(proxy.sorted_indices(),
                                                   symmetry="symmetric",
                                                   max_coarse=MAX_COARSE, **SMOOTHERS)
    finally:
        np.random.set_state(saved)
    iterations = {}
    for name, h in (("ours", smoothed_aggregation(proxy)), ("pyamg", theirs)):
        residuals: list[float] = []
        _, info = pcg(caught["a"], caught["b"], caught["x0"], VCycle(h), caught["tol"],
                      caught["maxiter"], residuals)
        assert info == 0, (name, residuals)
        iterations[name] = len(residuals) - 1
    print(f"CG iterations with our hierarchy and with pyamg's: {iterations}")
    assert iterations["ours"] <= iterations["pyamg"] + 1, iterations


def test_taichi_proxy_is_the_numpy_sparsified_matrix():
    """The per-step AMG proxy (a Taichi pass over the assembled CSR) is
    linalg.amg.sparsified of the same matrix: the same pattern once its rows are sorted,
    the same values to rounding (only the diagonal's sum is ordered differently), and
    fewer entries than the matrix it was made from."""
    from rti_taichi.linalg.amg import SPARSIFY_TOL, sparsified

    sim = make_sim("resolution.nx=30")
    for _ in range(5):
        sim.step(10.0)
    a = sim.ppe.assemble(sim.h, 0.01).copy()
    ref = sparsified(a, SPARSIFY_TOL)
    ours = sim.ppe.proxy().copy()
    assert ours.indices[ours.indptr[:-1]].tolist() == list(range(a.shape[0]))  # diagonal first
    ours.sort_indices()
    assert np.array_equal(ours.indptr, ref.indptr) and np.array_equal(ours.indices, ref.indices)
    scale = abs(ref).max()
    assert abs(ours - ref).max() < 1e-14 * scale
    assert np.abs(np.asarray(ours.sum(axis=1))).max() < 1e-14 * scale
    assert ours.nnz < 0.5 * a.nnz


def test_lean_cg_is_pyamgs_cg():
    """pcg runs pyamg.krylov.cg's iteration (criterion, r recomputed every 8th step):
    the same residual history and solution, to rounding."""
    import pyamg
    from scipy.sparse.linalg import LinearOperator

    from rti_taichi.linalg.krylov import pcg

    sim = make_sim("resolution.nx=24")
    for _ in range(3):
        sim.step(10.0)
    sim.refresh_geometry()  # ghosts at the current positions: a symmetric matrix
    ppe = sim.ppe
    a = ppe.assemble(sim.h, 0.01).copy()
    b = ppe.b - ppe.b.mean()
    m = ppe._preconditioner()
    x0 = np.zeros_like(b)
    ours_res, ref_res = [], []
    x, info = pcg(a, b, x0, m, 1e-8, 200, ours_res)
    op = LinearOperator(a.shape, matvec=m, dtype=np.float64)
    xr, info_r = pyamg.krylov.cg(a, b, x0=x0.copy(), tol=1e-8, maxiter=200, M=op,
                                 residuals=ref_res)
    assert info == info_r == 0
    assert len(ours_res) == len(ref_res) > 10    # iterations past the 8th: a recompute
    assert np.allclose(ours_res, ref_res, rtol=1e-9, atol=0)
    assert np.abs(x - xr).max() <= 1e-10 * np.abs(xr).max()
    assert np.linalg.norm(b - a @ x) < 1e-8 * np.linalg.norm(b)


def test_step_pair_density_keeps_the_matrix_symmetric():
    """``solver.pair_density: step`` on the benchmark's wavy interface after a few steps
    (with walls, so mirror ghosts are in the pairs): A stays symmetric (CG needs it) and,
    at the same state, differs from the mean pair density's A only in the rows of
    particles with a neighbour of the other phase."""
    sim = make_sim("resolution.nx=24", "case.interface.amplitude=0.1",
                   "solver.pair_density=step")
    for _ in range(3):
        sim.step(10.0)
    sim.refresh_geometry()
    step = sim.st.fluid("step_dist")
    a = sim.ppe.assemble(sim.h, 0.01).copy()
    sim.ppe.at_step = 0
    m = sim.ppe.assemble(sim.h, 0.01).copy()
    assert abs(a - a.T).max() < 1e-14 * abs(a).max()
    rows = np.flatnonzero(np.asarray(abs(a - m).sum(axis=1)).ravel() > 0)
    assert len(rows) > 0                         # the option does something
    assert np.all(step[rows] > 0)                # ... only next to the other phase


def test_checkpoint_of_an_earlier_release_restores_and_checkpoints_again():
    """A PPE state without ``built_on_matrix`` (a checkpoint of a release before the
    setup from pyamg's parts, which stored the full matrix) restores to the hierarchy of
    its sparsified matrix, and the next state() stores that sparsified matrix: restoring
    it again gives the same hierarchy (a second resume repeats the first)."""
    from rti_taichi.linalg.amg import build_hierarchy

    sim = make_sim("resolution.nx=24")
    for _ in range(3):
        sim.step(10.0)
    full = sim.ppe.assemble(sim.h, 0.01).copy()
    full.sort_indices()
    legacy = dict(sim.ppe.state(), matrix=(full.data, full.indices, full.indptr, full.shape),
                  sparse=True)
    del legacy["built_on_matrix"]
    sim.ppe.restore(legacy)
    first = sim.ppe.hierarchy
    expected = build_hierarchy(full)
    again = make_sim("resolution.nx=24")
    again.ppe.restore(sim.ppe.state())
    for h in (expected, again.ppe.hierarchy):
        assert len(h.levels) == len(first.levels)
        for x, y in zip(first.levels, h.levels):
            assert (x.A != y.A).nnz == 0
            assert x.P is None or (x.P != y.P).nnz == 0


def test_a_run_of_at_most_max_coarse_particles_steps():
    """8 x 16 = 128 unknowns, fewer than MAX_COARSE: the hierarchy is its coarse solve
    alone (no level to smooth; with_finest used to index a missing level) and CG with
    it, the pseudo-inverse of the matrix the hierarchy was built on, converges."""
    from rti_taichi.linalg.amg import MAX_COARSE, VCycle, smoothed_aggregation

    sim = make_sim("resolution.nx=8")
    assert sim.st.n_fluid <= MAX_COARSE
    for _ in range(5):
        info = sim.step(10.0)
        assert info.ppe_converged
    m = VCycle(smoothed_aggregation(sim.ppe.proxy().copy()))
    assert m.levels == [] and m.with_finest(sim.ppe.proxy()) is m
