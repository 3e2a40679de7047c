"""The SPH layer in 3-D (issue 17, acceptance items 1-2): the kernel's normalisation, the
number density with MBT mirrors on faces, edges and corners, the corrective gradient,
the PPE Laplacian and a manufactured pressure solution with Neumann walls.

The 3-D state is the solver's own (``case.dim: 3``), on small boxes: 8 x 8 x 16 particles
unless a bound needs more."""
import math

import numpy as np
import pytest
import taichi as ti
from scipy.integrate import quad

from rti_taichi.sph import boundary, operators
from rti_taichi.sph.kernel import kernel_f, kernel_w
from rti_taichi.sph.twins import alpha, f_numpy, positive_parts, spline, w_numpy
from tests.helpers import all_positions, jitter, make_sim, set_scalar, set_vector

BOX3 = ("case.dim=3", "case.kind=stratified", "case.density_ratio=1.0")


def _sim3(nx=8, *more):
    sim = make_sim(*BOX3, f"resolution.nx={nx}", *more)
    sim.refresh_geometry()
    return sim


def _regions(sim):
    """Masks of the fluid particles within 3h of no wall, one, two (an edge) and three
    (a corner)."""
    x = sim.st.fluid("x")
    reach = 3 * sim.h
    near = sum(((x[:, a] < reach) | (x[:, a] > length - reach)).astype(int)
               for a, length in enumerate(sim.lengths))
    return {name: near == k for k, name in enumerate(("interior", "face", "edge", "corner"))}


def test_kernel_integrates_to_one_in_3d():
    """4 pi int_0^3h W r^2 dr = 1 to 1e-6 with alpha = 1/(120 pi h^3) (eq. (8) in 3-D),
    and 2 pi int W r dr = 1 in 2-D, both by adaptive quadrature over the spline's
    pieces; at another h the constant scales as h^-d."""
    for h in (1.0, 0.037):
        i3 = quad(lambda r: w_numpy(r, h, 3) * r * r, 0, 3 * h, points=[h, 2 * h],
                  epsabs=0, epsrel=1e-13)[0]
        i2 = quad(lambda r: w_numpy(r, h, 2) * r, 0, 3 * h, points=[h, 2 * h],
                  epsabs=0, epsrel=1e-13)[0]
        assert abs(4 * math.pi * i3 - 1) < 1e-6
        assert abs(2 * math.pi * i2 - 1) < 1e-6
    assert alpha(1.0, 3) == pytest.approx(1 / (120 * math.pi), rel=1e-15)
    # the constant 3/(359 pi) of part of the literature integrates to 360/359
    assert abs(3 / (359 * math.pi) / alpha(1.0, 3) - 1) > 2e-3


@ti.kernel
def _eval_kernel3(r: ti.types.ndarray(), h: ti.f64, w: ti.types.ndarray(),
                  f: ti.types.ndarray()):
    for i in range(r.shape[0]):
        w[i] = kernel_w(r[i], h, 3)
        f[i] = kernel_f(r[i], h, 3)


def test_taichi_kernel_equals_its_numpy_twin_in_3d():
    h = 0.05
    r = np.concatenate([[0.0, 1e-14 * h], np.linspace(0, 3.2 * h, 401)[1:]])
    w, f = np.zeros_like(r), np.zeros_like(r)
    _eval_kernel3(r, h, w, f)
    np.testing.assert_allclose(w, w_numpy(r, h, 3), rtol=1e-14, atol=0)
    np.testing.assert_allclose(f, f_numpy(r, h, 3), rtol=1e-13, atol=0)
    assert w[-1] == 0.0 and w[0] == alpha(h, 3) * spline(*positive_parts(0.0))


def test_number_density_with_mirrors_on_faces_edges_and_corners():
    """On the lattice with MBT mirrors every particle has a full support: psi dx^3 is the
    lattice sum of W (0.99998 at h = dx), and Shepard's sum_j W_ij / psi_j (self
    included) is 1 to 1e-3, in the interior as at faces, edges and corners."""
    sim = _sim3()
    st = sim.st
    psi = st.psi.to_numpy()[: st.n_fluid + st.n_ghost[None]]
    dx, h = sim.d.dx, sim.h
    pos = all_positions(sim)
    x = pos[: st.n_fluid]
    d = np.linalg.norm(x[:, None, :] - pos[None, :, :], axis=2)
    shepard = (w_numpy(d, h, 3) / psi[st.src.to_numpy()[: len(pos)]][None, :]).sum(axis=1)
    regions = _regions(sim)
    for name, mask in regions.items():
        assert mask.any(), name
        assert np.abs(psi[: st.n_fluid][mask] * dx ** 3 - 1).max() < 1e-3, name
        assert np.abs(shepard[mask] - 1).max() < 1e-3, name
    # 26 kinds of images: a corner particle is mirrored across 3 faces, 3 edges, 1 corner
    assert st.n_ghost[None] > 0


def test_corrective_gradient_exact_for_linear_fields_in_3d():
    """Eq. (5) in 3-D: exact (< 1e-10) for a linear field on a disordered particle set, in
    the interior, at faces, edges and corners (the ghosts carry the field's values at
    their own positions)."""
    sim = _sim3()
    jitter(sim, 0.2)
    st = sim.st
    pos = all_positions(sim)
    a = np.array([2.0, -5.0, 0.7])
    set_scalar(st.p, 3.0 + pos @ a, st.cap)
    grad = ti.Vector.field(3, ti.f64, st.n_fluid)
    operators.gradient_field(st, st.p, grad, sim.h)
    err = np.abs(grad.to_numpy() - a).max(axis=1)
    for name, mask in _regions(sim).items():
        assert mask.any(), name
        assert err[mask].max() < 1e-10, (name, err[mask].max())


def test_ppe_laplacian_of_a_quadratic_in_3d():
    """The renormalised Brookshaw Laplacian (the PPE's) of x^2 + 2y^2 + 3z^2 + xy is 12
    within 2 % at every particle of the lattice (mirrors carrying the field's values)."""
    sim = _sim3()
    st = sim.st
    pos = all_positions(sim)
    x, y, z = pos.T
    set_scalar(st.p, x * x + 2 * y * y + 3 * z * z + x * y, st.cap)
    lap = ti.field(ti.f64, st.n_fluid)
    operators.laplacian_scalar_field(st, st.p, lap, sim.h)
    err = np.abs(lap.to_numpy() / 12.0 - 1)
    print(f"\n3-D PPE Laplacian of a quadratic: largest relative error {err.max():.2e}")
    assert err.max() < 0.02


def _p_exact(x, y, z):
    # non-zero normal derivative on every face, so the Neumann condition is exercised
    return np.cos(np.pi * x) * np.cos(np.pi * y) * np.cos(0.5 * np.pi * z) + 0.3 * x * x * z


def _grad_p_exact(x, y, z):
    c = np.cos
    s = np.sin
    pi = np.pi
    return np.stack([-pi * s(pi * x) * c(pi * y) * c(0.5 * pi * z) + 0.6 * x * z,
                     -pi * c(pi * x) * s(pi * y) * c(0.5 * pi * z),
                     -0.5 * pi * c(pi * x) * c(pi * y) * s(0.5 * pi * z) + 0.3 * x * x],
                    axis=1)


def test_manufactured_pressure_with_neumann_walls_in_3d():
    """With v* = dt grad p_e / rho, eq. (19) with its Neumann walls has the solution p_e
    (up to a constant); the solver's PPE (assembly, mirrors, AMG-preconditioned CG) at
    24 x 24 x 48 recovers it within 1 % (relative L2)."""
    sim = _sim3(24)
    st, dt = sim.st, 0.01
    x = st.fluid("x")
    set_vector(st.vstar, dt * _grad_p_exact(*x.T), st.cap)
    boundary.fill_ghost_vstar(st)
    p, info = sim.ppe.solve(sim.h, dt, np.zeros(st.n_fluid))
    assert info.converged and info.residual < sim.cfg.solver.ppe_tol
    pe = _p_exact(*x.T)
    err = np.linalg.norm((p - p.mean()) - (pe - pe.mean())) / np.linalg.norm(pe - pe.mean())
    print(f"\n3-D manufactured PPE at 24x24x48: relative L2 error {err:.2e}, "
          f"{info.iterations} CG iterations")
    assert err < 1e-2


def test_neighbour_lists_in_3d_match_a_kd_tree():
    """The 3-D cell lists (5^3 cells of 1.5h, rows along x) find exactly the pairs within
    3h that a k-d tree finds among particles and ghosts, on a disordered set."""
    from scipy.spatial import cKDTree

    sim = _sim3()
    jitter(sim, 0.3)
    st = sim.st
    pos = all_positions(sim)
    n = st.n_fluid
    nbr, cnt = st.nbr.to_numpy(), st.n_nbr.to_numpy()
    tree = cKDTree(pos)
    for i in range(0, n, 7):        # every 7th particle: all regions, a fast test
        want = set(tree.query_ball_point(pos[i], 3 * sim.h * (1 - 1e-12))) - {i}
        assert set(nbr[i, : cnt[i]].tolist()) == want
