"""Linear theory of the single-mode Rayleigh-Taylor instability, plus reference data.

Set-up: two semi-infinite (infinitely deep) incompressible fluids, heavy (rho_h, mu_h) above
light (rho_l, mu_l), gravity g pointing down, interfacial tension sigma, a perturbation
exp(i k x + n t) of the flat interface. SI units throughout: k in 1/m, g in m/s^2, rho in kg/m^3,
mu in Pa s, sigma in N/m, and the growth rate n in 1/s.

Three dimensions.  For a perturbation exp(i (k_x x + k_y y) + n t) of a flat interface
z = 0, the linearised equations (Chandrasekhar 1961, X sec. 91 and 94, written for a
horizontal wavevector from the start) meet the horizontal derivatives only through the
horizontal Laplacian, whose eigenvalue is -(k_x^2 + k_y^2): with continuity and the
curl of the momentum equation eliminating the horizontal velocities, the vertical
velocity obeys (D^2 - k^2)(D^2 - q^2) w = 0 with k = |k| = sqrt(k_x^2 + k_y^2), and the
interface conditions are those of the 2-D problem with the same k.  So every function here
is the 3-D theory too, called with k = |k|.  In a walled box the mode
cos(k_x x) cos(k_y y) (zero normal derivative on the side walls for k_x W, k_y D
multiples of pi) is an eigenmode of the box with free-slip side walls, the product shape
of the 3-D cases (``case.interface.shape: product``): for the 3-D benchmark, W = D = H,
mode 1, |k| = 2 pi sqrt(2) / H; a single-axis mode cos(k x), uniform in y, has |k| = k.

References
----------
* S. Chandrasekhar, *Hydrodynamic and Hydromagnetic Stability*, Oxford 1961 (Dover 1981),
  ch. X: sec. 92 (inviscid fluids, with surface tension) and sec. 94 (two semi-infinite viscous
  fluids: general dispersion relation, and its reduction to a quartic for equal kinematic
  viscosities; both forms are re-derived and cross-checked in tests/test_theory.py).
* K. O. Mikaelian, "Effect of viscosity on Rayleigh-Taylor and Richtmyer-Meshkov
  instabilities", Phys. Rev. E 47, 375 (1993) -- same relation, reviewed against approximations.
* X. He, S. Chen, R. Zhang, J. Comput. Phys. 152, 642-663 (1999) -- nonlinear benchmark whose
  bubble/spike curves ship in ``data/he1999.csv`` (see :func:`load_he1999`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

_HE1999_CSV = Path(__file__).with_name("data") / "he1999.csv"
_HE1999_GERRIS_CSV = Path(__file__).with_name("data") / "he1999_gerris.csv"


def atwood(rho_h: float, rho_l: float) -> float:
    """Atwood number A = (rho_h - rho_l)/(rho_h + rho_l) (dimensionless)."""
    return (rho_h - rho_l) / (rho_h + rho_l)


def inviscid_growth_rate(k: float, g: float, rho_h: float, rho_l: float, sigma: float = 0.0) -> float:
    """Growth rate n [1/s] of two inviscid fluids (Chandrasekhar 1961, ch. X, sec. 92).

    n^2 = A g k - sigma k^3 / (rho_h + rho_l), with A the Atwood number.

    k [1/m], g [m/s^2], rho_h, rho_l [kg/m^3], sigma [N/m]. A stable mode (n^2 <= 0, i.e. an
    oscillating interface wave, or neutral) is reported as 0.0 rather than an imaginary rate,
    because callers only ever want the amplification of the unstable mode.
    """
    n2 = atwood(rho_h, rho_l) * g * k - sigma * k**3 / (rho_h + rho_l)
    return math.sqrt(n2) if n2 > 0.0 else 0.0


def _dimensionless_groups(k, g, rho_h, rho_l, mu_h, mu_l, sigma):
    """Groups on the scales length 1/k, time 1/sqrt(g k), density rho_h + rho_l.

    Returns (alpha_h, alpha_l, A - Sigma, m_h, m_l), where alpha_j = rho_j/(rho_h+rho_l),
    Sigma = sigma k^2/((rho_h+rho_l) g) and m_j = mu_j k^(3/2)/((rho_h+rho_l) sqrt(g)) is an
    inverse Reynolds number of the mode; m_j/alpha_j = nu_j k^2/sqrt(g k).
    """
    if k <= 0.0 or g <= 0.0:
        raise ValueError("need k > 0 and g > 0 (gravity pointing from heavy to light fluid)")
    if mu_h <= 0.0 or mu_l <= 0.0:
        raise ValueError("viscosities must be positive; use inviscid_growth_rate for mu = 0")
    rho_sum = rho_h + rho_l
    alpha_h, alpha_l = rho_h / rho_sum, rho_l / rho_sum
    drive = (alpha_h - alpha_l) - sigma * k**2 / (rho_sum * g)
    visc = k**1.5 / (rho_sum * math.sqrt(g))
    return alpha_h, alpha_l, drive, mu_h * visc, mu_l * visc


def dispersion_matrix(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma=0.0) -> np.ndarray:
    """Dimensionless 4x4 matrix of the interface conditions for the normal-mode amplitudes.

    Derivation (Chandrasekhar 1961, ch. X, sec. 94): with w(z) exp(i k x + n t) the vertical
    velocity, each fluid obeys (D^2 - k^2)(D^2 - q_j^2) w = 0, D = d/dz, q_j = sqrt(k^2 + n/nu_j),
    nu_j = mu_j/rho_j. Solutions decaying away from the interface z = 0 are

        heavy (z > 0): w = A_h e^{-k z} + B_h phi(q_h, -z),
        light (z < 0): w = A_l e^{+k z} + B_l phi(q_l, +z),

    where phi(q, s) = k (e^{q s} - e^{k s})/(q - k) instead of the textbook e^{q s}. That is a
    column operation on Chandrasekhar's system which divides the determinant by
    (q_h - k)(q_l - k)/k^2, removing the spurious root n = 0 (where q_j = k and the two
    exponentials coincide) so the bracket of :func:`viscous_growth_rate` can start at n -> 0+.

    Rows (at z = 0; u = (i/k) Dw from continuity, dp = [mu D^3 w - (rho n + mu k^2) Dw]/k^2 from
    the x-momentum equation, interface height zeta = w(0)/n):

    1. w continuous;  2. Dw continuous (tangential velocity);
    3. mu (D^2 + k^2) w continuous (tangential stress);
    4. normal stress (hydrostatic jump at the displaced interface, tension, viscous stress):
       [(rho_h - rho_l) g - sigma k^2] w(0)
       + n [(dp - 2 mu Dw)_light - (dp - 2 mu Dw)_heavy] = 0.

    Rows are scaled by 1, 1/k, 1/((mu_h + mu_l) k^2) and 1/((rho_h + rho_l) g) so entries are O(1).
    Columns are (A_h, B_h, A_l, B_l). n in 1/s; other arguments as in :func:`viscous_growth_rate`.
    """
    alpha_h, alpha_l, drive, m_h, m_l = _dimensionless_groups(k, g, rho_h, rho_l, mu_h, mu_l, sigma)
    big_n = n / math.sqrt(g * k)
    q_h = math.sqrt(1.0 + big_n * alpha_h / m_h)  # q_j / k
    q_l = math.sqrt(1.0 + big_n * alpha_l / m_l)
    # (w, Dw/k, D^2 w/k^2, D^3 w/k^3) at z = 0 of each basis function
    heavy = [(1.0, -1.0, 1.0, -1.0), (0.0, -1.0, q_h + 1.0, -(q_h * q_h + q_h + 1.0))]
    light = [(1.0, 1.0, 1.0, 1.0), (0.0, 1.0, q_l + 1.0, q_l * q_l + q_l + 1.0)]

    def normal_stress(d, alpha, m):
        # n (dp - 2 mu Dw) / ((rho_h + rho_l) g) = big_n * normal_stress(...)
        return m * d[3] - big_n * alpha * d[1] - 3.0 * m * d[1]

    m_sum = m_h + m_l
    mat = np.empty((4, 4))
    for j, d in enumerate(heavy):
        mat[:, j] = (d[0], d[1], m_h / m_sum * (d[2] + d[0]),
                     drive * d[0] - big_n * normal_stress(d, alpha_h, m_h))
    for j, d in enumerate(light):
        mat[:, 2 + j] = (-d[0], -d[1], -m_l / m_sum * (d[2] + d[0]),
                         big_n * normal_stress(d, alpha_l, m_l))
    return mat


def dispersion_determinant(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma=0.0) -> float:
    """Determinant of :func:`dispersion_matrix` (dimensionless); zero at an eigen growth rate n [1/s].

    At n = 0 it equals -2 (A - sigma k^2/((rho_h + rho_l) g)), independent of viscosity: the
    marginal (cut-off) wavenumber of the viscous problem is the inviscid one.
    """
    return float(np.linalg.det(dispersion_matrix(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma)))


def dispersion_residual(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma=0.0) -> float:
    """Determinant divided by its Hadamard bound (product of row norms), so |residual| <= 1.

    Same zeros and sign as :func:`dispersion_determinant`; the normalisation makes "how close to
    a root" meaningful when small viscosity makes some entries large.
    """
    mat = dispersion_matrix(n, k, g, rho_h, rho_l, mu_h, mu_l, sigma)
    return float(np.linalg.det(mat) / np.prod(np.linalg.norm(mat, axis=1)))


def viscous_growth_rate(k, g, rho_h, rho_l, mu_h, mu_l, sigma=0.0) -> float:
    """Exact growth rate n [1/s] of two semi-infinite viscous fluids (Chandrasekhar 1961, X sec. 94).

    Solves det M(n) = 0 (:func:`dispersion_matrix`; same roots as Chandrasekhar's closed form)
    for the real positive root with brentq on (0, n_inviscid]; viscosity only damps, so the
    inviscid rate with the same sigma bounds the root from above.

    k [1/m], g [m/s^2], rho_h, rho_l [kg/m^3] (heavy on top), mu_h, mu_l [Pa s] (> 0),
    sigma [N/m]. Returns 0.0 when the mode is stable (no positive root: rho_h <= rho_l or
    sigma k^2 >= (rho_h - rho_l) g).
    """
    n_upper = inviscid_growth_rate(k, g, rho_h, rho_l, sigma)
    if n_upper == 0.0:
        return 0.0
    args = (k, g, rho_h, rho_l, mu_h, mu_l, sigma)
    n_lower = 1e-14 * n_upper
    f_lower, f_upper = dispersion_residual(n_lower, *args), dispersion_residual(n_upper, *args)
    if f_lower == 0.0:
        return n_lower
    if f_lower * f_upper > 0.0:
        # never seen in practice; report rather than return a wrong root
        raise RuntimeError(f"no sign change of the dispersion relation on (0, {n_upper}] for {args}")
    return brentq(dispersion_residual, n_lower, n_upper, args=args, xtol=1e-15 * n_upper, rtol=1e-15)


def growth_rates(k, g, rho_light, density_ratio, mu_heavy, mu_light, sigma) -> dict:
    """Viscous and inviscid growth rates [1/s] of a mode of wavenumber k [1/m] -- in 3-D the
    modulus of the horizontal wavevector (see the module docstring).

    rho_heavy = density_ratio * rho_light. Treats both fluids as infinitely deep, so it is
    the linear-theory reference when the layers are several wavelengths thick (depth
    correction ~ exp(-2 k depth)). Returns {'k', 'viscous', 'inviscid'}.
    """
    rho_heavy = density_ratio * rho_light
    return {
        "k": k,
        "viscous": viscous_growth_rate(k, g, rho_heavy, rho_light, mu_heavy, mu_light, sigma),
        "inviscid": inviscid_growth_rate(k, g, rho_heavy, rho_light, sigma),
    }


def growth_rate_for_case(width, g, rho_light, density_ratio, mu_heavy, mu_light, sigma, mode=1) -> dict:
    """Viscous and inviscid growth rates [1/s] of mode ``mode`` in a periodic box of ``width`` [m]:
    :func:`growth_rates` at k = 2 pi mode / width (a 2-D box, or a single-axis mode in 3-D).
    Returns {'k', 'viscous', 'inviscid'}.
    """
    return growth_rates(2.0 * math.pi * mode / width, g, rho_light, density_ratio, mu_heavy,
                        mu_light, sigma)


def _layer_basis(lam: complex, y0: float, y: float) -> complex:
    """exp(lam (y - y0)): a basis function scaled to 1 at y0, bounded on its layer."""
    return np.exp(lam * (y - y0))


def interface_transform(s: complex, k, g, rho_h, rho_l, mu_h, mu_l, sigma, depth_h, depth_l,
                        a0: float = 1.0) -> complex:
    """Laplace transform (s in 1/s, complex) of the interface height eta(t) [m] of mode k when
    both fluids start from rest with eta(0) = a0, in a box with no-slip walls a depth depth_h
    [m] above and depth_l [m] below the interface (periodic in x, as in ``case.sides:
    periodic``).

    The same linearised equations as :func:`dispersion_matrix` (Chandrasekhar 1961, X sec. 94),
    transformed in time instead of assumed exponential: in each fluid (D^2 - k^2)(D^2 - q^2) W
    = 0 with q = sqrt(k^2 + s/nu) (the initial velocity is zero, so no source term), W the
    transformed vertical velocity.  Eight coefficients of exp(+-k y), exp(+-q y) (each scaled to
    1 on its own wall or at the interface) and eta~ solve nine linear conditions: no slip at
    both walls (W = DW = 0), at the interface W, DW and mu (D^2 + k^2) W continuous, the
    normal-stress balance [dp - 2 mu DW]_light^heavy = ((rho_h - rho_l) g - sigma k^2) eta~
    with dp = [mu D^3 W - (rho s + mu k^2) DW]/k^2, and the kinematic condition
    s eta~ - a0 = W(0).  The walls make eta~ even in q: no branch cut, only poles.
    """
    qh = np.sqrt(k * k + s * rho_h / mu_h + 0j)
    ql = np.sqrt(k * k + s * rho_l / mu_l + 0j)
    # heavy on [0, depth_h]: exp(-k y), exp(k (y - d)), exp(-q y), exp(q (y - d))
    heavy = [(-k, 0.0), (k, depth_h), (-qh, 0.0), (qh, depth_h)]
    # light on [-depth_l, 0]: exp(k y), exp(-k (y + d)), exp(q y), exp(-q (y + d))
    light = [(k, 0.0), (-k, -depth_l), (ql, 0.0), (-ql, -depth_l)]
    mat = np.zeros((9, 9), dtype=complex)
    rhs = np.zeros(9, dtype=complex)
    for col, (lam, y0) in enumerate(heavy):
        v_wall, v_0 = _layer_basis(lam, y0, depth_h), _layer_basis(lam, y0, 0.0)
        mat[0, col], mat[1, col] = v_wall, lam / k * v_wall
        mat[4, col], mat[5, col] = v_0, lam / k * v_0
        mat[6, col] = mu_h * (lam * lam + k * k) * v_0 / ((mu_h + mu_l) * k * k)
        dp_2mu_dw = (mu_h * lam ** 3 - (rho_h * s + mu_h * k * k) * lam) / (k * k) - 2 * mu_h * lam
        mat[7, col] = dp_2mu_dw * v_0 * k / ((rho_h + rho_l) * g)
    for c, (lam, y0) in enumerate(light):
        col = 4 + c
        v_wall, v_0 = _layer_basis(lam, y0, -depth_l), _layer_basis(lam, y0, 0.0)
        mat[2, col], mat[3, col] = v_wall, lam / k * v_wall
        mat[4, col], mat[5, col] = -v_0, -lam / k * v_0
        mat[6, col] = -mu_l * (lam * lam + k * k) * v_0 / ((mu_h + mu_l) * k * k)
        dp_2mu_dw = (mu_l * lam ** 3 - (rho_l * s + mu_l * k * k) * lam) / (k * k) - 2 * mu_l * lam
        mat[7, col] = -dp_2mu_dw * v_0 * k / ((rho_h + rho_l) * g)
        mat[8, col] = -v_0
    mat[7, 8] = -((rho_h - rho_l) * g - sigma * k * k) * k / ((rho_h + rho_l) * g)
    mat[8, 8] = s
    rhs[8] = a0
    return np.linalg.solve(mat, rhs)[8]


def _talbot(t: float, args: tuple, shift: float, nodes: int) -> float:
    """Fixed-Talbot inversion (Abate & Valko 2004) of interface_transform at time t > 0."""
    theta = np.pi * np.arange(1, nodes) / nodes
    cot = 1.0 / np.tan(theta)
    sig = theta + (theta * cot - 1.0) * cot
    r = 2.0 * nodes / (5.0 * t)
    s_k = shift + r * theta * (cot + 1j)
    f_k = np.array([interface_transform(sk, *args) for sk in s_k])
    first = 0.5 * (interface_transform(shift + r, *args) * np.exp((shift + r) * t)).real
    return r / nodes * (first + np.sum((np.exp(s_k * t) * f_k * (1.0 + 1j * sig)).real))


def interface_amplitude(t, k, g, rho_h, rho_l, mu_h, mu_l, sigma, depth_h, depth_l,
                        a0: float = 1.0, nodes: int = 24, rtol: float = 1e-7) -> np.ndarray:
    """eta(t) [m] of the linear initial-value problem of :func:`interface_transform` (start
    from rest, eta(0) = a0): the exact linear reference for a run's whole early amplitude
    curve, transient included, not only its late exponential rate.

    Inverted with the fixed Talbot contour (Abate & Valko 2004, Int. J. Numer. Meth. Eng. 60,
    979) shifted right by the inviscid rate with the same tension, which bounds the real
    part of every pole.  Unstable modes only: a stable mode's poles are complex (a damped
    wave) and leave the contour, whose height shrinks as 1/t, at late times -- a ValueError,
    not a wrong curve.  Every value is computed with ``nodes`` and ``nodes`` + 8 contour
    points and must agree to ``rtol`` (round-off grows as exp(shift t)); otherwise a
    RuntimeError.  t in s (array or scalar); t = 0 returns a0.
    """
    shift = inviscid_growth_rate(k, g, rho_h, rho_l, sigma)
    if shift == 0.0:
        raise ValueError("interface_amplitude: the mode is stable (no growth); its poles are "
                         "complex and the Talbot contour does not hold them")
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.empty_like(t)
    args = (k, g, rho_h, rho_l, mu_h, mu_l, sigma, depth_h, depth_l, a0)
    for i, ti in enumerate(t):
        if ti <= 0.0:
            out[i] = a0
            continue
        a, b = _talbot(ti, args, shift, nodes), _talbot(ti, args, shift, nodes + 8)
        if not abs(a - b) <= rtol * abs(b):
            raise RuntimeError(f"interface_amplitude: the inversion is not converged at t = "
                               f"{ti:g} s ({a:.6g} vs {b:.6g} with {nodes} / {nodes + 8} nodes)")
        out[i] = b
    return out


def critical_bond(mode: int = 1) -> float:
    """Cut-off Bond number (2 pi mode)^2 for Bo = (rho_h - rho_l) g H^2 / sigma, H the box width.

    Mode ``mode`` (k = 2 pi mode / H) grows only if Bo > k^2 H^2, with or without viscosity.
    """
    return (2.0 * math.pi * mode) ** 2


def load_he1999(path: str | Path | None = None):
    """He, Chen & Zhang (1999) bubble and spike tip positions (At = 0.5, Re = 256).

    Returns (t_star, y_bubble, y_spike) numpy arrays: t_star = t sqrt(g/H) (dimensionless,
    H = 0.25 m box width), y in metres of the 0.25 m x 1 m Lethe domain, initial interface at
    y = 0.5 m = 2H. Divide y by 0.25 for y/H. Source and set-up are in the file's '#' header.
    """
    lines = [ln for ln in Path(path or _HE1999_CSV).read_text().splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    columns = [c.strip() for c in lines[0].split(",")]
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    table = dict(zip(columns, data.T))
    return table["t_star"], table["y_bubble"], table["y_spike"]
def load_he1999_gerris(path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The He et al. (1999) case run by the grid VOF solver Gerris at levels 6 and 7 (64
    and 128 cells per H at the interface; data/he1999_gerris.csv, made by
    benchmarks/he1999_gerris.py from two ``rti-taichi peer gerris`` runs): {column:
    array} with t_star and the table's tips measured the table's way, ``y_spike_L6``,
    ``y_bubble_L6``, ``y_spike_L7``, ``y_bubble_L7``, in units of H."""
    lines = [ln for ln in Path(path or _HE1999_GERRIS_CSV).read_text().splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    columns = [c.strip() for c in lines[0].split(",")]
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return dict(zip(columns, data.T))


