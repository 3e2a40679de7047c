"""Operator accuracy on known fields (seed paper eqs. (5)-(7))."""
import numpy as np
import pytest
import taichi as ti

from rti_taichi.sph import operators

from rti_taichi.isph import viscosity
from tests.helpers import all_positions, jitter, make_sim, set_scalar, set_vector


def _scalar_ops(sim, f):
    """Gradient and PPE Laplacian of f(x, y) evaluated at fluid and ghost particles."""
    st = sim.st
    pos = all_positions(sim)
    set_scalar(st.p, f(pos[:, 0], pos[:, 1]), st.cap)
    grad = ti.Vector.field(2, ti.f64, st.n_fluid)
    lap = ti.field(ti.f64, st.n_fluid)
    operators.gradient_field(st, st.p, grad, sim.h)
    operators.laplacian_scalar_field(st, st.p, lap, sim.h)
    return grad.to_numpy(), lap.to_numpy()


def _masks(sim):
    x = sim.st.fluid("x")
    reach = 3 * sim.h
    near_x = (x[:, 0] < reach) | (x[:, 0] > sim.width - reach)
    near_y = (x[:, 1] < reach) | (x[:, 1] > sim.height - reach)
    return x, ~(near_x | near_y), near_x ^ near_y, near_x & near_y


def test_gradient_of_linear_field_is_exact_everywhere():
    """Eq. (5) is exact for a linear field, in the interior, next to walls and in corners,
    also on a disordered particle set."""
    sim = make_sim("resolution.nx=24")
    jitter(sim, 0.2)
    grad, _ = _scalar_ops(sim, lambda x, y: 3.0 + 2.0 * x - 5.0 * y)
    x, interior, wall, corner = _masks(sim)
    err = np.abs(grad - np.array([2.0, -5.0])).max(axis=1)
    for mask in (interior, wall, corner):
        assert mask.any()
        assert err[mask].max() < 1e-10


def test_fused_correction_and_gradient_equal_the_separate_kernels():
    """operators.correction_and_gradient (the time step's one pass) gives the correction,
    d/D_i and the corrective gradient of correction_tensor + gradient to rounding, on a
    disordered particle set with walls and corners."""
    sim = make_sim("resolution.nx=24")
    jitter(sim, 0.2)
    st = sim.st
    pos = all_positions(sim)
    set_scalar(st.p, np.sin(3 * pos[:, 0]) * pos[:, 1] ** 2, st.cap)
    grad = ti.Vector.field(2, ti.f64, st.n_fluid)
    operators.correction_tensor(st, sim.h)
    corr, lap_norm = st.corr.to_numpy(), st.lap_norm.to_numpy()
    operators.gradient_field(st, st.p, grad, sim.h)
    separate = grad.to_numpy()
    st.corr.fill(0.0)
    st.lap_norm.fill(0.0)
    operators.correction_and_gradient(st, sim.h, st.p, grad)
    scale = np.abs(separate).max()
    assert np.abs(grad.to_numpy() - separate).max() < 1e-13 * scale
    assert np.abs(st.corr.to_numpy() - corr).max() < 1e-13 * np.abs(corr).max()
    assert np.array_equal(st.lap_norm.to_numpy(), lap_norm)


def test_ppe_laplacian_of_quadratic_field():
    sim = make_sim("resolution.nx=30")
    sim.refresh_geometry()
    _, lap = _scalar_ops(sim, lambda x, y: x ** 2 + 3 * y ** 2 + x * y)
    _, interior, _, _ = _masks(sim)
    rel = np.abs(lap[interior] - 8.0) / 8.0
    assert rel.max() < 0.02


@pytest.mark.parametrize("field, exact", [
    ("shear", (2.0, 2.0)),       # v = (y^2, x^2)
    ("harmonic", (0.0, 0.0)),    # v = (x^2 - y^2, -2xy)
])
def test_viscous_laplacian_of_divfree_quadratics(field, exact):
    """The solver's viscous Laplacian (Morris form, renormalised) is exact on quadratics:
    its error is rounding (8.8e-13 and 1.2e-12 here; bound 1e-10, far below any
    discretisation error and far above rounding).  The paper's divergence-free form
    suffers from the lattice's anisotropic 4th moments: 1.35 for the harmonic field (the
    README's number), 0.34 for the shear."""
    sim = make_sim("resolution.nx=30", "case.density_ratio=1.0", "case.viscosity_ratio=1.0")
    sim.refresh_geometry()
    st = sim.st
    pos = all_positions(sim)
    x, y = pos[:, 0], pos[:, 1]
    v = np.stack([y ** 2, x ** 2], 1) if field == "shear" else np.stack([x ** 2 - y ** 2, -2 * x * y], 1)
    set_vector(st.v, v, st.cap)
    set_scalar(st.mu, np.ones(len(pos)), st.cap)
    set_scalar(st.rho, np.ones(len(pos)), st.cap)
    _, interior, _, _ = _masks(sim)
    errs = {}
    for divfree in (0, 1):
        viscosity.viscous_and_gravity(st, sim.h, 0.0, divfree, 0, 1.0)
        out = st.fluid("acc")
        errs[divfree] = np.abs(out[interior] - np.array(exact)).max()
    print(f"\n{field}: max error Morris form {errs[0]:.3g}, divergence-free form {errs[1]:.3g}")
    assert errs[0] < 1e-10
    if field == "harmonic":
        assert 1.3 < errs[1] < 1.4


def test_full_viscous_stress_with_varying_viscosity():
    """With mu(x, y) varying, the viscous force is div(mu (grad v + grad v^T)) of eq. (10),
    not div(mu grad v).  For v = (y^2, x^2) and mu = 1 + 0.5 x + 0.3 y:
    div(mu grad v) = (2 mu + 0.6 y, 2 mu + x), and the full stress adds
    (grad v)^T . grad mu = (0.6 x, y).  The full form must hit the exact value as closely
    as the constant-mu Laplacian does (2 % of the curvature scale 2, above); the
    Laplacian-only form misses it by the dropped term, (0.6 x, y): up to 1.9 m/s^2
    in this 1 x 2 box.  Measured: 1.93e-4 and 1.88 (the README's 2e-4 and 1.9); the
    bounds are 1.5 times those (3e-4, and 1.88 / 1.5)."""
    sim = make_sim("resolution.nx=30", "case.density_ratio=1.0", "case.viscosity_ratio=1.0")
    sim.refresh_geometry()
    st = sim.st
    pos = all_positions(sim)
    x, y = pos[:, 0], pos[:, 1]
    set_vector(st.v, np.stack([y ** 2, x ** 2], 1), st.cap)
    set_scalar(st.mu, 1.0 + 0.5 * x + 0.3 * y, st.cap)
    set_scalar(st.rho, np.ones(len(pos)), st.cap)
    xf, interior, _, _ = _masks(sim)
    xi, yi = xf[interior, 0], xf[interior, 1]
    mu = 1.0 + 0.5 * xi + 0.3 * yi
    exact = np.stack([2 * mu + 0.6 * yi + 0.6 * xi, 2 * mu + 1.0 * xi + 1.0 * yi], 1)
    errs = {}
    for full in (1, 0):
        viscosity.viscous_and_gravity(st, sim.h, 0.0, 0, full, 1.0)
        errs[full] = np.abs(st.fluid("acc")[interior] - exact).max()
    print(f"\nmax error: full stress {errs[1]:.3g}, Laplacian only {errs[0]:.3g}")
    assert errs[1] < 3e-4
    assert errs[0] > 1.88 / 1.5


def _sine_errors(nx):
    sim = make_sim(f"resolution.nx={nx}")
    sim.refresh_geometry()
    k = 2 * np.pi
    f = lambda x, y: np.sin(k * x) * np.cos(0.5 * k * y)
    grad, lap = _scalar_ops(sim, f)
    x, interior, _, _ = _masks(sim)
    gx = k * np.cos(k * x[:, 0]) * np.cos(0.5 * k * x[:, 1])
    gy = -0.5 * k * np.sin(k * x[:, 0]) * np.sin(0.5 * k * x[:, 1])
    lap_exact = -(k ** 2 + 0.25 * k ** 2) * f(x[:, 0], x[:, 1])
    eg = np.sqrt(np.mean(((grad[:, 0] - gx) ** 2 + (grad[:, 1] - gy) ** 2)[interior]))
    el = np.sqrt(np.mean((lap - lap_exact)[interior] ** 2))
    return sim.d.dx, eg / k, el / (1.25 * k ** 2)


def test_operator_convergence_order():
    res = [_sine_errors(nx) for nx in (20, 40, 80)]
    dx = np.array([r[0] for r in res])
    eg = np.array([r[1] for r in res])
    el = np.array([r[2] for r in res])
    order_g = np.polyfit(np.log(dx), np.log(eg), 1)[0]
    order_l = np.polyfit(np.log(dx), np.log(el), 1)[0]
    print(f"\ngradient errors {eg}, order {order_g:.2f}; Laplacian errors {el}, "
          f"order {order_l:.2f}")
    # second order for both (the README's 1.94 and 1.99; the renormalised operators are
    # exact on linear / quadratic fields, so the leading error is O(dx^2))
    assert order_g >= 1.8
    assert order_l >= 1.8
