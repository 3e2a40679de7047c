"""Stable stratification (heavy below): MBT walls and the PPE must hold it at rest."""
import numpy as np

from rti_taichi.config import load_config
from rti_taichi.isph.solver import Simulation


def _exact_pressure(cfg, y):
    """Hydrostatic p with p = 0 at the top wall; light fluid above the flat interface."""
    d = cfg.derived()
    yi, top = cfg.case.interface.mean, cfg.case.height
    return np.where(y > yi, d.rho_light * d.gravity * (top - y),
                    d.rho_light * d.gravity * (top - yi) + d.rho_heavy * d.gravity * (yi - y))


def _rest(*overrides):
    """(max speed / sqrt(gH) after t* = 2, its peak over the run, the pressure's largest
    error relative to rho g depth) of the stratified case, ratio 1.8."""
    cfg = load_config(overrides=["case.kind=stratified", "case.density_ratio=1.8",
                                 "case.reynolds=420", *overrides])
    sim = Simulation(cfg)
    t_end = 2.0 * sim.d.time_unit
    peak = 0.0
    while sim.t < t_end - 1e-12:
        sim.step(t_end)
        peak = max(peak, sim.max_speed)
    a = sim.fluid_arrays()
    scale = np.sqrt(cfg.case.gravity * cfg.case.width)
    speed = np.hypot(a["vx"], a["vy"]).max() / scale
    pe = _exact_pressure(cfg, a["y"])
    below_top = a["y"] < cfg.case.height - sim.d.dx
    rel = np.abs(a["p"] - pe)[below_top] / pe[below_top]
    print(f"\n{' '.join(overrides) or 'defaults'}: after t* = 2 ({sim.step_count} steps): "
          f"max speed {speed:.2e} sqrt(gH) (peak {peak / scale:.2e}); pressure error max "
          f"{rel.max():.2e}, mean {rel.mean():.2e} of rho g depth")
    return speed, peak / scale, rel.max()


def test_stratified_stays_at_rest():
    speed, _, err = _rest()
    # measured (69 steps): 5.5e-4 and 1.29e-3 (README, Validation); held to 1.5x
    assert speed < 8.0e-4
    assert err < 1.9e-3


def test_stratified_rest_is_exact_with_the_step_pair_density():
    """``solver.pair_density: step`` (isph/pressure.py) makes the pressure force across a
    flat density jump exact: the fluid stays at rest to rounding.  Measured at 60 across,
    t* = 2: max speed 9.9e-14 sqrt(gH), pressure error 3.0e-14 of rho g depth (the mean
    pair density: 5.5e-4 and 1.3e-3, above).  Both bounds are rounding bounds, 1e-12."""
    speed, peak, err = _rest("solver.pair_density=step")
    assert speed < 1e-12 and peak < 1e-12
    assert err < 1e-12


def test_fluid_at_rest_without_gravity_stays_put():
    """g = 0, no tension: the PPE source is uniform rounding noise; the run must neither
    move nor report a PPE failure (regression: it used to 'diverge' after 5 steps)."""
    cfg = load_config(overrides=["case.gravity=0", "case.viscosity=0.01", "resolution.nx=12",
                                 "case.density_ratio=1.0"])
    sim = Simulation(cfg)
    for _ in range(8):
        info = sim.step(1e9)
        assert info.ppe_converged
    assert sim.max_speed < 1e-12
