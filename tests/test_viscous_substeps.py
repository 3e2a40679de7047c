"""Viscous sub-steps (isph/timestep.py): a step longer than the explicit viscous limit
advances the viscous Laplacian in k sub-steps, stably and as accurately as k short steps.

The test flow is a decaying shear mode u = U sin(pi y / L), v = 0, between no-slip walls
at y = 0 and y = L with periodic sides, no gravity and one fluid: an exact solution of
the Navier-Stokes equations, u decaying as exp(-nu (pi/L)^2 t), with no pressure.
"""
import math

import numpy as np
import pytest

from rti_taichi.config import load_config
from rti_taichi.isph import timestep
from rti_taichi.isph.solver import Simulation

NU = 0.1                  # m^2/s (rho = 1)
BASE = ["case.kind=stratified", "case.gravity=0", "case.height=1.0", "case.sides=periodic",
        "case.interface.mean=0.5", "case.density_ratio=1.0", "case.viscosity_ratio=1.0",
        f"case.viscosity={NU}",
        "resolution.nx=16", "solver.shifting=0"]


def _mode(sim) -> float:
    """The least-squares amplitude of u = a sin(pi y / L) over the fluid."""
    a = sim.fluid_arrays()
    s = np.sin(math.pi * a["y"] / sim.height)
    return float(np.dot(a["vx"], s) / np.dot(s, s))


def _decay(*overrides, steps: int, dt_over_limit: float):
    cfg = load_config(overrides=[*BASE, *overrides])
    limit = timestep.viscous_limit(cfg.derived(), cfg.solver)
    cfg = load_config(overrides=[*BASE, *overrides,
                                 f"solver.dt_fixed={dt_over_limit * limit!r}"])
    sim = Simulation(cfg)
    st, n = sim.st, sim.st.n_fluid
    v = np.zeros((st.cap, 2))
    v[:n, 0] = np.sin(math.pi * st.fluid("x")[:, 1] / sim.height)
    st.v.from_numpy(v)
    a0 = _mode(sim)
    for _ in range(steps):
        sim.step(1e30)
    return sim, _mode(sim) / a0


def test_limits_and_substep_counts():
    cfg = load_config(overrides=[*BASE, "solver.viscous_substeps=4"])
    d, s = cfg.derived(), cfg.solver
    one = timestep.viscous_limit(d, s)
    assert one == pytest.approx(s.viscous_coeff * d.h ** 2 / NU)
    assert timestep.limits(d, s, 0.0, 0.0)["viscous"] == pytest.approx(4 * one)
    assert [timestep.viscous_substeps(d, s, f * one) for f in (0.5, 1.0, 1.01, 2.5, 9)] \
        == [1, 1, 2, 3, 4]
    off = load_config(overrides=BASE).solver
    assert timestep.max_substeps(off) == 1 and timestep.viscous_substeps(d, off, 9 * one) == 1
    divfree = load_config(overrides=[*BASE, "solver.viscous_substeps=4",
                                     "solver.viscous_form=divfree"]).solver
    assert timestep.max_substeps(divfree) == 1
    # the explicit stress part is not sub-stepped: its own limit (one fluid here: none)
    assert "stress" not in timestep.limits(d, s, 0.0, 0.0)
    two = load_config(overrides=["solver.viscous_substeps=4"])
    lim = timestep.limits(two.derived(), two.solver, 0.0, 1.0)
    d2 = two.derived()
    nu_stress = (d2.mu_heavy - d2.mu_light) / (0.5 * (d2.rho_heavy + d2.rho_light))
    assert lim["stress"] == pytest.approx(two.solver.viscous_coeff * d2.h ** 2 / nu_stress)


def test_the_stress_limit_holds_without_substeps():
    """The explicit (grad v)^T . grad mu part has its own limit also at the default k = 1
    (it was applied only with sub-steps): at ratio 100 with equal kinematic viscosities
    its coefficient is 1.96 nu_max, so it sets the step; at the benchmark's 1.8, 0.57."""
    for ratio, binding in ((100, True), (1.8, False)):
        cfg = load_config(overrides=[f"case.density_ratio={ratio}", "case.bond=null",
                                     "case.viscosity_ratio=null"])
        d, s = cfg.derived(), cfg.solver
        lim = timestep.limits(d, s, 0.0, 0.0)
        nu_stress = (d.mu_heavy - d.mu_light) / (0.5 * (d.rho_heavy + d.rho_light))
        assert lim["stress"] == pytest.approx(s.viscous_coeff * d.h ** 2 / nu_stress)
        assert (lim["stress"] < lim["viscous"]) == binding
    divfree = load_config(overrides=["case.density_ratio=100", "case.viscosity_ratio=null",
                                     "solver.viscous_form=divfree"])
    assert "stress" not in timestep.limits(divfree.derived(), divfree.solver, 0.0, 0.0)


def test_substeps_are_stable_and_accurate_past_the_viscous_limit():
    """Steps of 3x the viscous limit (0.75 h^2/nu, past the explicit bound ~0.52): with
    sub-steps (k = 3) the mode decays as 3x as many steps of the limit do, and as the
    exact exp(-nu (pi/L)^2 t); without them the step is unstable."""
    steps = 40
    sub, ratio_sub = _decay("solver.viscous_substeps=4", steps=steps, dt_over_limit=3.0)
    ref, ratio_ref = _decay(steps=3 * steps, dt_over_limit=1.0)
    assert sub.t == pytest.approx(ref.t, rel=1e-12)
    exact = math.exp(-NU * (math.pi / sub.height) ** 2 * sub.t)
    print(f"\nt = {sub.t:.3f} s: u/u0 sub-stepped {ratio_sub:.7f}, short steps {ratio_ref:.7f},"
          f" exact {exact:.7f}")
    # the sub-steps are the short steps' viscous updates, with the PPE and the neighbour
    # list once per 3 instead of every sub-step: measured agreement 1.13e-7, held to
    # 1.7e-7 (3.4e-8 before the wall condition of 2026-12-22 let the first row keep the
    # spurious normal velocity, max 1e-5 here, that the old one removed at every step);
    # both 1.8e-4 from the exact decay at 16 particles across (held to 3e-4)
    assert abs(ratio_sub / ratio_ref - 1) < 1.7e-7
    assert abs(ratio_sub / exact - 1) < 3e-4
    # the same long steps without sub-steps: the explicit viscous update is unstable, and
    # the decaying flow speeds up until the watchdog stops it (particles pushed through
    # the walls within the 40 steps; before the wall condition of 2026-12-22 held the
    # first row's normal velocity at zero: max speed 3.4 U after them)
    from rti_taichi.isph.solver import Diverged

    with pytest.raises(Diverged, match="left the box|max speed"):
        _decay(steps=steps, dt_over_limit=3.0)
