"""Linear RTI theory (rti_taichi.analysis.theory): limits, independent re-derivations, reference data."""

import math

import numpy as np
import pytest

from rti_taichi.analysis import theory as T

TWO_PI = 2.0 * math.pi


def _equal_nu_case(ratio, re, rho_l=1.0, g=1.0, width=1.0):
    """(rho_h, mu_h, mu_l) with Re = rho_h sqrt(g H^3)/mu_h and nu_h = nu_l."""
    rho_h = ratio * rho_l
    mu_h = rho_h * math.sqrt(g * width**3) / re
    return rho_h, mu_h, mu_h / ratio


def _chandrasekhar_closed_form(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma):
    """Chandrasekhar (1961) sec. 94 explicit dispersion relation, fluid 1 = lower (light), 2 = upper.

    -{(g k/n^2)[a1 - a2 + k^2 sigma/(g(rho1+rho2))] + 1}(a2 q1 + a1 q2 - k) - 4 k a1 a2
    + (4 k^2/n)(a1 nu1 - a2 nu2){a2 q1 - a1 q2 + k(a1 - a2)}
    + (4 k^3/n^2)(a1 nu1 - a2 nu2)^2 (q1 - k)(q2 - k) = 0.
    Returns (value, scale) with scale the largest term magnitude.
    """
    a1, a2 = rho_l / (rho_l + rho_h), rho_h / (rho_l + rho_h)
    nu1, nu2 = mu_l / rho_l, mu_h / rho_h
    q1, q2 = math.sqrt(k * k + n / nu1), math.sqrt(k * k + n / nu2)
    dnu = a1 * nu1 - a2 * nu2
    terms = [
        -((g * k / n**2) * (a1 - a2 + k * k * sigma / (g * (rho_l + rho_h))) + 1.0) * (a2 * q1 + a1 * q2 - k),
        -4.0 * k * a1 * a2,
        (4.0 * k * k / n) * dnu * (a2 * q1 - a1 * q2 + k * (a1 - a2)),
        (4.0 * k**3 / n**2) * dnu**2 * (q1 - k) * (q2 - k),
    ]
    return sum(terms), max(abs(t) for t in terms)


def _equal_nu_quartic_rate(k, g, rho_h, rho_l, nu, sigma=0.0):
    """Equal kinematic viscosity: roots of Chandrasekhar's quartic in Q = q/k (numpy.roots).

    Q^4 + 4 a Q^3 + 2(1 - 6a) Q^2 - 4(1 - 3a) Q + (1 - 4a) - G (A - S) = 0, with
    a = a1 a2, G = g/(nu^2 k^3), S = sigma k^2/((rho_h+rho_l) g); then n = nu k^2 (Q^2 - 1).
    """
    rho_sum = rho_h + rho_l
    a = rho_h * rho_l / rho_sum**2
    drive = (rho_h - rho_l) / rho_sum - sigma * k * k / (rho_sum * g)
    big_g = g / (nu * nu * k**3)
    roots = np.roots([1.0, 4 * a, 2 * (1 - 6 * a), -4 * (1 - 3 * a), (1 - 4 * a) - big_g * drive])
    real = [r.real for r in roots if abs(r.imag) < 1e-9 * abs(r) and r.real > 1.0]
    assert len(real) == 1
    return nu * k * k * (real[0] ** 2 - 1.0)


CASES = [  # (k, g, rho_h, rho_l, mu_h, mu_l, sigma)
    (TWO_PI, 1.0, 1.8, 1.0, 1.8 / 420, 1.0 / 420, 0.0),
    (TWO_PI, 1.0, 3.0, 1.0, 0.05, 0.002, 0.01),
    (TWO_PI / 0.25, 9.81, 300.0, 100.0, 0.459, 0.153, 0.0),  # He et al. / Lethe case
    (TWO_PI, 0.09, 10000.0, 1000.0, 30.0, 0.5, 5.0),
    (3.0, 9.81, 1000.0, 1.2, 1e-3, 1.8e-5, 0.072),  # water over air
]


def test_inviscid_formula_and_stable_modes():
    k, g = 2.0, 9.81
    assert T.inviscid_growth_rate(k, g, 3.0, 1.0) == pytest.approx(math.sqrt(0.5 * g * k))
    assert T.inviscid_growth_rate(k, g, 1.0, 3.0) == 0.0  # light on top: stable
    assert T.viscous_growth_rate(k, g, 1.0, 3.0, 0.1, 0.1) == 0.0


@pytest.mark.parametrize("mu_ratio", [1.0, 0.3, 10.0])
@pytest.mark.parametrize("sigma_fraction", [0.0, 0.5])
def test_vanishing_viscosity_recovers_inviscid(mu_ratio, sigma_fraction):
    k, g, rho_h, rho_l = TWO_PI, 1.0, 3.0, 1.0
    sigma = sigma_fraction * (rho_h - rho_l) * g / k**2
    n_inv = T.inviscid_growth_rate(k, g, rho_h, rho_l, sigma)
    n_visc = T.viscous_growth_rate(k, g, rho_h, rho_l, 1e-10, 1e-10 * mu_ratio, sigma)
    assert n_visc < n_inv
    assert n_visc == pytest.approx(n_inv, rel=1e-3)


def test_critical_bond_number_is_marginal():
    k, g, rho_h, rho_l = TWO_PI, 1.0, 1.8, 1.0
    _, mu_h, mu_l = _equal_nu_case(1.8, 420.0)
    sigma_c = (rho_h - rho_l) * g / k**2
    bond = (rho_h - rho_l) * g * 1.0**2 / sigma_c
    assert bond == pytest.approx(T.critical_bond(1))
    scale = math.sqrt(g * k)
    assert T.inviscid_growth_rate(k, g, rho_h, rho_l, sigma_c) < 1e-6 * scale
    assert T.viscous_growth_rate(k, g, rho_h, rho_l, mu_h, mu_l, sigma_c) < 1e-6 * scale
    assert T.viscous_growth_rate(k, g, rho_h, rho_l, mu_h, mu_l, 1.01 * sigma_c) == 0.0
    assert T.viscous_growth_rate(k, g, rho_h, rho_l, mu_h, mu_l, 0.99 * sigma_c) > 0.0
    # the n = 0 determinant changes sign exactly at the cut-off, whatever the viscosity
    for s in (0.5 * sigma_c, 1.5 * sigma_c):
        drive = T.atwood(rho_h, rho_l) - s * k**2 / ((rho_h + rho_l) * g)
        det0 = T.dispersion_determinant(0.0, k, g, rho_h, rho_l, mu_h, mu_l, s)
        assert det0 == pytest.approx(-2.0 * drive, rel=1e-12)


def test_viscosity_lowers_growth_monotonically():
    k, g = TWO_PI, 1.0
    rates = []
    for re in (1e5, 3000, 1000, 420, 100, 30, 10):
        rho_h, mu_h, mu_l = _equal_nu_case(1.8, re)
        rates.append(T.viscous_growth_rate(k, g, rho_h, 1.0, mu_h, mu_l))
    assert rates[0] < T.inviscid_growth_rate(k, g, 1.8, 1.0)
    assert np.all(np.diff(rates) < 0.0)
    assert rates[-1] > 0.0  # viscosity slows RTI but never stabilises it (no cut-off shift)


@pytest.mark.parametrize("case", CASES)
def test_residual_vanishes_at_root_and_root_is_unique(case):
    n = T.viscous_growth_rate(*case)
    n_inv = T.inviscid_growth_rate(case[0], case[1], case[2], case[3], case[6])
    assert 0.0 < n < n_inv
    assert abs(T.dispersion_residual(n, *case)) < 1e-10
    grid = np.linspace(1e-9, 3.0, 600) * n_inv
    signs = np.sign([T.dispersion_residual(x, *case) for x in grid])
    assert np.count_nonzero(signs[1:] != signs[:-1]) == 1


@pytest.mark.parametrize("case", CASES)
def test_matches_chandrasekhar_closed_form(case):
    n = T.viscous_growth_rate(*case)
    value, scale = _chandrasekhar_closed_form(n, *case)
    assert abs(value) < 1e-9 * scale
    below, _ = _chandrasekhar_closed_form(n * (1 - 1e-6), *case)
    above, _ = _chandrasekhar_closed_form(n * (1 + 1e-6), *case)
    assert below * above < 0.0


@pytest.mark.parametrize("ratio,re,bond", [(1.8, 420, None), (3.0, 256, None), (2, 300, 100),
                                           (5, 300, 100), (100, 300, 100), (1.05, 50, 60)])
def test_equal_kinematic_viscosity_quartic(ratio, re, bond):
    k, g, rho_l = TWO_PI, 1.0, 1.0
    rho_h, mu_h, mu_l = _equal_nu_case(ratio, re, rho_l, g)
    sigma = 0.0 if bond is None else (rho_h - rho_l) * g / bond
    n = T.viscous_growth_rate(k, g, rho_h, rho_l, mu_h, mu_l, sigma)
    assert n == pytest.approx(_equal_nu_quartic_rate(k, g, rho_h, rho_l, mu_h / rho_h, sigma), rel=1e-10)


def test_short_wave_viscous_asymptote():
    """Chandrasekhar sec. 94: for nu k^2 >> sqrt(g k) and equal nu, n -> A g / (2 nu k)."""
    g, rho_h, rho_l, nu = 1.0, 3.0, 1.0, 0.01
    for k, tol in ((100.0, 3e-3), (1000.0, 3e-6)):
        n = T.viscous_growth_rate(k, g, rho_h, rho_l, rho_h * nu, rho_l * nu)
        assert n == pytest.approx(T.atwood(rho_h, rho_l) * g / (2 * nu * k), rel=tol)


def test_growth_rate_for_case_and_example(capsys):
    rho_h, mu_h, mu_l = _equal_nu_case(1.8, 420.0)
    res = T.growth_rate_for_case(1.0, 1.0, 1.0, 1.8, mu_h, mu_l, 0.0)
    assert res["k"] == pytest.approx(TWO_PI)
    assert res["inviscid"] == pytest.approx(math.sqrt(0.8 / 2.8 * TWO_PI))
    assert res["viscous"] == pytest.approx(1.1446251740, rel=1e-8)  # regression pin
    res2 = T.growth_rate_for_case(1.0, 1.0, 1.0, 1.8, mu_h, mu_l, 0.0, mode=2)
    assert res2["viscous"] == pytest.approx(T.viscous_growth_rate(2 * TWO_PI, 1.0, 1.8, 1.0, mu_h, mu_l))
    assert T.critical_bond(2) == pytest.approx((2 * TWO_PI) ** 2)
    with capsys.disabled():
        print(f"\nH=1 g=1 ratio 1.8 Re=420 k=2pi: viscous n={res['viscous']:.6f}, "
              f"inviscid n={res['inviscid']:.6f} (1/s)")


def test_zero_viscosity_rejected():
    with pytest.raises(ValueError):
        T.viscous_growth_rate(TWO_PI, 1.0, 3.0, 1.0, 0.0, 0.1)


def test_he1999_table_loads_and_is_monotone():
    t, y_bubble, y_spike = T.load_he1999()
    assert t.shape == y_bubble.shape == y_spike.shape == (32,)
    assert np.all(np.diff(t) > 0.0)
    assert np.all(np.diff(y_bubble) > 0.0)  # bubble rises
    assert np.all(np.diff(y_spike) <= 0.0)  # spike falls (digitised start has a plateau)
    assert y_spike[-1] < y_spike[0] - 0.3
    # initial interface 2H +/- 0.1H with H = 0.25 m
    assert y_bubble[0] == pytest.approx(0.525, abs=5e-3)
    assert y_spike[0] == pytest.approx(0.475, abs=5e-3)


# ------------------------------------------- the linear initial-value problem from rest
_IV = dict(k=2 * math.pi, g=1.0, rho_h=1.8, rho_l=1.0, mu_h=1.8 / 420, mu_l=1.0 / 420,
           sigma=0.0)


def test_initial_value_solution_grows_at_the_normal_mode_rate_late():
    """Deep layers: after the start-up transient, d log(eta)/dt is Chandrasekhar's root."""
    n = T.viscous_growth_rate(**_IV)
    eta = T.interface_amplitude([6.0, 6.5], **_IV, depth_h=3.0, depth_l=3.0)
    assert abs(math.log(eta[1] / eta[0]) / 0.5 / n - 1.0) < 1e-4


def test_initial_value_solution_is_cosh_without_viscosity():
    """Vanishing viscosity: eta = a0 cosh(n t) with the inviscid n (the viscous layer is
    sqrt(nu t) thin, so the gap is O(sqrt(nu)))."""
    args = dict(_IV, mu_h=1e-10, mu_l=1e-10)
    n = T.inviscid_growth_rate(args["k"], args["g"], args["rho_h"], args["rho_l"])
    t = np.linspace(0.0, 3.0, 7)
    eta = T.interface_amplitude(t, **args, depth_h=3.0, depth_l=3.0, a0=0.01)
    assert np.max(np.abs(eta / (0.01 * np.cosh(n * t)) - 1.0)) < 1e-3


def test_initial_value_start_is_faster_than_the_normal_mode():
    """From rest the early growth lies between the inviscid and the viscous cosh: the reason
    the analysis fits the exact curve and not only n."""
    n_v = T.viscous_growth_rate(**_IV)
    n_i = T.inviscid_growth_rate(_IV["k"], _IV["g"], _IV["rho_h"], _IV["rho_l"])
    t = np.array([0.5, 1.0, 1.5])
    eta = T.interface_amplitude(t, **_IV, depth_h=1.0, depth_l=1.0)
    assert np.all(eta > np.cosh(n_v * t)) and np.all(eta < np.cosh(n_i * t))


def test_initial_value_inversion_is_converged_and_refuses_what_it_cannot_do():
    t = np.array([0.3, 1.0, 2.5, 4.0])
    a = T.interface_amplitude(t, **_IV, depth_h=1.0, depth_l=1.0, nodes=16)
    b = T.interface_amplitude(t, **_IV, depth_h=1.0, depth_l=1.0, nodes=32)
    assert np.max(np.abs(a / b - 1.0)) < 1e-8
    # close to the cut-off (Bo 42 against 39.5, n = 0.22 1/s) the curve is still right at
    # n t = 8: its late log-slope is the normal-mode root of deep layers
    drho_g = (_IV["rho_h"] - _IV["rho_l"]) * _IV["g"]
    near = dict(_IV, sigma=drho_g / 42.0)
    n = T.viscous_growth_rate(**near)
    eta = T.interface_amplitude([7.5 / n, 8.0 / n], **near, depth_h=3.0, depth_l=3.0)
    assert abs(math.log(eta[1] / eta[0]) / (0.5 / n) / n - 1.0) < 1e-4
    # below the cut-off the poles are complex and leave the contour: refused, not wrong
    with pytest.raises(ValueError):
        T.interface_amplitude([1.0], **dict(_IV, sigma=drho_g / 30.0), depth_h=1.0,
                              depth_l=1.0)


def test_theory_rates_of_a_case():
    """analysis.growth.theory_rates: the package's one map from a case to its theory rates
    (analyze, sweeps, studies): growth_rate_for_case with the case's fluids and mode; a
    stable mode has rate 0; where the theory does not apply, NaN and why."""
    from rti_taichi.analysis.growth import theory_rates
    from rti_taichi.config import load_config

    cfg = load_config()
    d, c = cfg.derived(), cfg.case
    th = theory_rates(cfg)
    assert th == T.growth_rate_for_case(c.width, d.gravity, d.rho_light, c.density_ratio,
                                        d.mu_heavy, d.mu_light, d.sigma, c.interface.mode)
    assert th["viscous"] == pytest.approx(1.1446251740, rel=1e-8) and "why" not in th
    stable = theory_rates(load_config(overrides=["case.bond=20"]))
    assert stable["viscous"] == 0.0 and stable["inviscid"] == 0.0
    drop = theory_rates(load_config(overrides=["case.kind=droplet"]))
    assert math.isnan(drop["viscous"]) and "case.kind is droplet" in drop["why"]
