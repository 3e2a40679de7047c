"""CSF surface tension (seed eqs. (11)-(14)): curvature of a circle, Laplace pressure.

The static drop is given no ``case.layout``: the droplet's default (``auto``) is the
layout it was validated on, concentric rings (cases.ring_layout).

Every bound is 1.5x the value measured at 60 across (the README's Validation table
quotes them), so that a change which makes a claim false fails here.
"""
import math

import numpy as np
import pytest

from rti_taichi.config import load_config
from rti_taichi.isph.diagnostics import laplace
from tests.helpers import make_sim

DROP = ["case.kind=droplet", "case.gravity=0", "case.height=1.0", "case.sigma=1.0",
        "case.drop_radius=0.25", "resolution.nx=60", "case.viscosity=0.1",
        "case.viscosity_ratio=1.0"]
MARGIN = 1.5      # bound / measured value

# |mean kappa R - 1| on the rings, per radius (README: "mean within 0.2 % of 1/R")
CURVATURE = {0.2: 0.0018, 0.25: 0.0012, 0.3: 0.0008}
# static drop after t = 1 s: |Delta p R / sigma - 1|, and the capillary number of the
# spurious currents over t in [0.5, 1] (README: +0.2 %, +0.6 %; Ca <= 1.5e-4)
LAPLACE = {1.0: (0.0018, 1.48e-4), 10.0: (0.0055, 1.16e-4)}
# t = 0.3 s, density-scaled CSF: |Delta p R / sigma - 1| and the spurious speed (m/s);
# plain CSF: the spurious speed (ratio 100: 2.8e-3 vs 1.10 m/s; the README says 1.1)
SCALED_CSF = {10.0: (0.0078, 2.45e-3, 0.130), 100.0: (0.014, 2.81e-3, 1.10)}


def _interface_curvature(sim):
    st = sim.st
    band = (st.fluid("interface") == 1) & (np.abs(st.fluid("smooth_colour") - 0.5) < 0.35)
    return st.fluid("curvature")[band]


def test_curvature_of_a_circle():
    """kappa on the particles straddling a circle of radius R is 1/R on average, within
    1.5x the error measured (0.15-0.3 %); the spread is printed.  Particles on concentric
    rings (the default), so the interface is a circle; on the initial square lattice (a
    staircase) the mean is printed too."""
    for radius, measured in CURVATURE.items():
        cfg_args = [*DROP, f"case.drop_radius={radius}", "case.density_ratio=1.0"]
        sim = make_sim(*cfg_args)
        assert sim.d.layout == "rings"
        sim.refresh_geometry()
        kappa = _interface_curvature(sim)
        mean, spread = kappa.mean(), kappa.std()
        lattice = make_sim(*cfg_args, "case.layout=lattice")
        lattice.refresh_geometry()
        kl = _interface_curvature(lattice)
        print(f"\nR = {radius}: kappa mean {mean:.4f} (1/R = {1 / radius:.4f}, "
              f"{100 * (mean * radius - 1):+.1f} %), spread {spread:.3f} "
              f"({100 * spread * radius:.0f} %), {len(kappa)} particles; on the lattice "
              f"{kl.mean():.3f} +- {kl.std():.3f}")
        assert abs(mean * radius - 1.0) < MARGIN * measured


def test_curvature_of_a_sphere():
    """The same band in 3-D: a sphere R = H/4 at 30 across on spherical shells (R = 7.5
    dx, the 3-D drop of tests/test_physics3d.py).  kappa is 2/R on average within 1.5x
    the error measured, +0.54 % (spread 0.31 %, bound 1.5x); 20 across +0.80 %, 40 across
    +0.08 %.  Before the curvature was carried to the interface: +4.2 % at 30 and +6.7 %
    at 20 (spread 2.0 % and 3.2 %), the band there being one-sided
    (surface_tension.curvature)."""
    sim = make_sim("case.dim=3", "case.kind=droplet", "resolution.nx=30")
    assert sim.d.layout == "shells"
    sim.refresh_geometry()
    kappa = _interface_curvature(sim)
    radius = sim.cfg.case.drop_radius * sim.width
    print(f"\nsphere at 30 across: kappa mean R/2 - 1 = {kappa.mean() * radius / 2 - 1:+.4f}, "
          f"spread {kappa.std() * radius / 2:.4f}, {len(kappa)} particles")
    assert abs(kappa.mean() * radius / 2 - 1.0) < MARGIN * 0.0054
    assert kappa.std() * radius / 2 < MARGIN * 0.0031


def _laplace(sim, t_end):
    peak_late = 0.0
    while sim.t < t_end - 1e-12:
        sim.step(t_end)
        if sim.t > 0.5 * t_end:
            peak_late = max(peak_late, sim.max_speed)
    lap = laplace(sim.fluid_arrays(), sim.cfg.case.drop_radius * sim.width, sim.h,
                  sim.d.sigma)
    return lap["jump_pa"], peak_late, sim.max_speed


def test_droplet_kind_alone_is_the_static_drop():
    """``case.kind=droplet`` and nothing else is the set-up validated here (KIND_DEFAULTS);
    a key the user sets wins, and bond (reynolds) keeps sigma (viscosity) unset."""
    alone = load_config(overrides=["case.kind=droplet"])
    validated = load_config(overrides=[*DROP, "case.density_ratio=1.0", "time.t_end=1"])
    assert alone.case == validated.case and alone.time == validated.time
    assert alone.resolution.nx == 60 and alone.derived().layout == "rings"
    mine = load_config(overrides=["case.kind=droplet", "case.density_ratio=3",
                                  "case.bond=10", "case.gravity=1", "case.reynolds=100"])
    assert mine.case.density_ratio == 3 and mine.case.sigma is None
    assert mine.case.viscosity is None and mine.case.gravity == 1
    # other kinds keep the global defaults
    assert load_config(overrides=["case.kind=stratified"]).case.gravity == 1.0


def test_static_drop_on_the_default_layout():
    """``case.kind=droplet`` with no other key (KIND_DEFAULTS, layout auto: rings) gives
    Delta p within 1 % of sigma / R at 60 across: +0.20 % at t = 0.2 s (held to 1.5x,
    0.30 %).  On the lattice the same run gives +1.70 % (the staircase interface's
    capillary waves).  Before the curvature was carried to the interface
    (surface_tension.curvature) these read +0.43 % and +2.75 %."""
    sim = make_sim("case.kind=droplet")
    assert sim.cfg.case.layout == "auto" and sim.d.layout == "rings"
    jump, peak, _ = _laplace(sim, 0.2)
    expected = sim.d.sigma / (sim.cfg.case.drop_radius * sim.width)
    print(f"\ndefault layout: Delta p = {jump:.4f} (sigma/R = {expected:.4f}, "
          f"{100 * (jump / expected - 1):+.2f} %) at t = 0.2 s, spurious speed {peak:.2e} m/s")
    assert abs(jump / expected - 1.0) < MARGIN * 0.0020   # 0.30 %, inside the 1 %


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [1.0, 10.0])
def test_static_drop_laplace_pressure(ratio):
    """Delta p = sigma / R after t = 1 s, on the droplet's default layout (rings), within
    1.5x the error measured: +0.2 % at density ratio 1, +0.6 % at 10 (+0.4 % and +2.9 %
    before the curvature was carried to the interface).

    Spurious currents: CSF on particles carries currents of capillary number
    Ca = u mu / sigma of order 1e-2 in the literature (Brackbill et al. 1992; Morris 2000
    for SPH); these runs measure ~1e-4 over the second half of the run, held to 1.5x."""
    sim = make_sim(*DROP, f"case.density_ratio={ratio}")
    assert sim.d.layout == "rings"
    jump, peak, final = _laplace(sim, 1.0)
    d = sim.d
    expected = d.sigma / (sim.cfg.case.drop_radius * sim.width)
    ca = peak * d.mu_heavy / d.sigma
    print(f"\nratio {ratio}: Delta p = {jump:.4f} (sigma/R = {expected:.4f}, "
          f"{100 * (jump / expected - 1):+.1f} %); spurious speed max over t in [0.5, 1] "
          f"{peak:.3e} m/s (Ca = {ca:.2e}), at t = 1 {final:.3e}")
    err_measured, ca_measured = LAPLACE[ratio]
    assert abs(jump / expected - 1.0) < MARGIN * err_measured
    assert ca < MARGIN * ca_measured


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [10.0, 100.0])
def test_density_scaled_csf_against_plain_csf(ratio):
    """At high density ratio, plain CSF (f_S / rho_i) accelerates the light side
    rho_h/rho_l times more than the heavy side for the same force; the density-scaled
    delta gives both the same acceleration.  Measured (t = 0.3 s): ratio 10: spurious
    speed 2.4e-3 vs 0.13 m/s, a Laplace jump of 4.03 vs 3.20 (sigma/R = 4); ratio 100:
    2.8e-3 vs 1.1 m/s, 4.06 vs 0.35 (plain CSF has no usable jump there).  Held to 1.5x
    (the plain speed to 1/1.5x)."""
    out = {}
    for scaled in (True, False):
        sim = make_sim(*DROP, f"case.density_ratio={ratio}",
                       f"solver.density_scaled_csf={str(scaled).lower()}")
        jump, peak, _ = _laplace(sim, 0.3)
        out[scaled] = (jump, peak)
        print(f"\nratio {ratio}, density-scaled {scaled}: Delta p = {jump:.3f}, "
              f"spurious speed {peak:.3e} m/s")
    expected = 1.0 / 0.25
    err, speed, plain_speed = SCALED_CSF[ratio]
    assert abs(out[True][0] / expected - 1) < min(MARGIN * err, 0.05)  # never above 5 %
    assert out[True][1] < MARGIN * speed
    assert out[False][1] > plain_speed / MARGIN


def test_ring_layout_stays_inside_the_box():
    for radius, nx in ((0.4, 16), (0.25, 16), (0.25, 60)):
        sim = make_sim(*DROP, f"case.drop_radius={radius}", f"resolution.nx={nx}")
        assert sim.d.layout == "rings"
        x = sim.st.fluid("x")
        assert x.min() > 0 and x.max() < 1.0


@pytest.mark.parametrize("dim", [2, 3])
def test_laplace_says_why_a_drop_too_coarse_has_no_jump(dim):
    """A drop no wider than the kernel's support has no particle 3h inside it: the jump
    is null, and the summary says why (it said nothing) and which law its reference is."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.0, 1.0, size=(2000, dim))
    r = np.linalg.norm(pts - 0.5, axis=1)
    arrays = {a: pts[:, k] for k, a in enumerate("xyz"[:dim])}
    arrays["phase"] = (r < 0.25).astype(np.int32)
    arrays["p"] = np.where(r < 0.25, 1.0, 0.0)
    coarse = laplace(arrays, radius=0.25, h=0.1, sigma=1.0)      # 3h = 0.3 > R
    assert math.isnan(coarse["jump_pa"]) and "raise resolution.nx" in coarse["note"]
    assert coarse["law"] == ("sigma/R" if dim == 2 else "2 sigma/R")
    assert coarse["sigma_over_r_pa"] == pytest.approx((dim - 1) / 0.25)
    fine = laplace(arrays, radius=0.25, h=0.02, sigma=1.0)
    assert "note" not in fine and fine["jump_pa"] == pytest.approx(1.0)
