"""The 3-D physics at the issue's resolutions (issue 17, acceptance items 3-5), slow.

    python -m pytest -m slow tests/test_physics3d.py      # about 6-7 minutes on 2 cores

Each test states what it measured; the bounds are the measured values held to the margin
of the 2-D tests (1.5x) or the issue's own bound where it is met."""
import json
import os
import subprocess
import sys

import pytest

from rti_taichi.isph.diagnostics import laplace
from tests.helpers import make_sim, rest_speed, run_until

ENV = dict(os.environ, RTI_TAICHI_THREADS=os.environ.get("RTI_TAICHI_THREADS", "2"))


@pytest.mark.slow
def test_stratified_rest_in_3d_at_20_across():
    """Heavy below (ratio 1.8) at 20 x 20 x 40 to t* = 2.  Measured 4.71e-3 sqrt(gH), the
    2-D method's own value at 20 across (4.82e-3); the issue's 1e-3 is what both reach
    at about 45 across (2-D: 1.33e-3 at 40, 5.5e-4 at 60; 3-D: 2.32e-3 at 30), so it is
    not met at 20: the spurious speed lives at the density jump and falls as dx^2."""
    speed3, speed2 = rest_speed(3, 20), rest_speed(2, 20)
    print(f"\nrest at 20 across, t* = 2: 3-D {speed3:.3e}, 2-D {speed2:.3e} sqrt(gH)")
    assert abs(speed3 / speed2 - 1) < 0.05
    assert speed3 < 1.5 * 4.71e-3


@pytest.mark.slow
def test_stratified_rest_in_3d_at_20_across_with_the_step_pair_density():
    """Issue 17, item 3 (max speed < 1e-3 sqrt(gH) at 20 x 20 x 40, t* = 2) with
    ``solver.pair_density: step``: 1.6e-14 sqrt(gH), at rest to rounding (a rounding
    bound, 1e-12).  The default, the mean pair density, gives 4.71e-3 (above)."""
    speed = rest_speed(3, 20, "solver.pair_density=step")
    print(f"\n3-D rest at 20 across, step pair density: {speed:.2e} sqrt(gH)")
    assert speed < 1e-12


def _drop(ratio: float, t_end: float):
    sim = make_sim("case.dim=3", "case.kind=droplet", "resolution.nx=30",
                   f"case.density_ratio={ratio}")
    assert sim.d.layout == "shells"
    run_until(sim, t_end / sim.d.time_unit)     # (g = 0: t* is t in s)
    return laplace(sim.fluid_arrays(), sim.cfg.case.drop_radius * sim.width, sim.h,
                   sim.d.sigma)


@pytest.mark.slow
@pytest.mark.parametrize("ratio, measured", [(1.0, 0.0092), (10.0, 0.0141)])
def test_static_drop_in_3d_laplace(ratio, measured):
    """A sphere R = H/4, sigma = 1 N/m, mu = 0.1 Pa s, at 30 across on spherical shells
    (the droplet's 3-D layout), at t = 0.2 s: the pressure jump against 2 sigma / R is
    +0.92 % at ratio 1 and +1.41 % at ratio 10 (the issue's bound: 5 %).  Before the
    curvature was carried to the interface (surface_tension.curvature) these were +5.5 %
    and +9.1 %: at R = 7.5 dx the band of interface particles is one-sided.  Held to 1.5x
    the measured error."""
    lap = _drop(ratio, DROP_T)
    print(f"\n3-D drop, ratio {ratio}: jump {lap['jump_pa']:.4f} Pa against 2 sigma/R = "
          f"{lap['sigma_over_r_pa']:.4f} ({100 * lap['relative_error']:+.2f} %)")
    assert abs(lap["relative_error"]) < 1.5 * measured


DROP_T = 0.2   # s, as the 2-D fast drop test


def _growth(tmp_path, *overrides, t_end=2.5):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "--no-render", "-o",
            str(out), "--set", "case.dim=3", "--set", "case.sides=periodic",
            "--set", f"time.t_end={t_end}"]
    for o in overrides:
        args += ["--set", o]
    res = subprocess.run(args, capture_output=True, text=True, env=ENV, timeout=3600)
    assert res.returncode == 0, res.stdout + res.stderr
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "analyze", str(out)],
                         capture_output=True, text=True, env=ENV, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    a = json.loads((out / "analysis.json").read_text())
    # the reference's own description (it said "periodic in x" of a 3-D run)
    assert a["initial_value_reference"].endswith("periodic in x and y"), a
    return a


SLAB = ("case.interface.shape=sin", "case.depth=0.13333333333333333",
        "case.interface.amplitude=0.01", "resolution.nx=60")


@pytest.mark.slow
@pytest.mark.parametrize("shifting", ["off", "default"])
def test_linear_growth_in_3d_slab(tmp_path, shifting):
    """Issue 17, item 5: the 2-D growth test's case (a0 = 0.01 H, k = 2 pi / H, 60 across,
    periodic) run by the 3-D solver in a periodic slab 8 particles deep (60 x 8 x 120),
    against the theory's rate for k = |k| (theory_rates, the 2-D dispersion relation at
    |k|), with the 2-D test's bounds (5 % on the rate, 7.5 % between the curves).  The fit
    (analyze: the smoothed colour's mode) over the same fit of the exact solution from
    rest: without shifting 0.990, curves within 2.6 % -- the 2-D run's numbers, as the
    slab's flow is the 2-D flow; with the default shifting (C = 0.2) 0.964, within 6.7 %
    (the 60 x 60 x 120 box, whose flow is this one, reads the same: README).  The shifting
    costs 2.6 % in 3-D where in 2-D it costs 0.1 % (0.989): its displacement sums over ~4x
    as many neighbours.  On the heavy-particle sum (mode_amplitude, fitted before) the
    runs read 0.989 and 0.949."""
    a = _growth(tmp_path, *SLAB, *(("solver.shifting=0",) if shifting == "off" else ()))
    print(f"\n3-D slab, shifting {shifting}: ratio {a['ratio_to_initial_value']:.3f}, "
          f"gap {a['max_curve_deviation']:.3f}")
    assert abs(a["ratio_to_initial_value"] - 1) <= 0.05
    assert a["max_curve_deviation"] <= 0.075


@pytest.mark.slow
def test_linear_growth_of_the_3d_product_mode_at_24_across(tmp_path):
    """The product mode cos(2 pi x) cos(2 pi y) (|k| = 2 pi sqrt 2) at 24 x 24 x 48,
    periodic, a0 = 0.01 H on the dithered lattice (the plain lattice cannot show 0.24 dx):
    0.754 of the exact initial-value curve (0.819 at 32 across, 0.904 at 48): the mode
    has 17 particles per wavelength along the diagonal.  A regression bound, not the
    issue's 5 % (on the heavy-particle sum: 0.696, 0.738, 0.843)."""
    a = _growth(tmp_path, "case.interface.shape=product", "case.layout=dithered",
                "case.interface.amplitude=0.01", "resolution.nx=24")
    print(f"\n3-D product mode at 24: ratio {a['ratio_to_initial_value']:.3f}")
    assert abs(a["ratio_to_initial_value"] - 0.754) <= 0.05
