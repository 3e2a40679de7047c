"""Growth-rate analysis of a run's diagnostics (``rti-taichi analyze RUN_DIR``).

The linear stage is fitted on the interface's first Fourier mode (diagnostics column
``colour_mode_amplitude``, from the smoothed colour: :mod:`rti_taichi.sph.colour_grid`;
a run folder written, or begun, before that column existed is fitted on
``mode_amplitude``, the sum over heavy particles; analysis.json names the column read).

A run starts from rest, so the inviscid linear solution is a(t) = a0 cosh(n t), not a
pure exponential; fitting log a = log A + log cosh(n t) keeps
the early part of the window usable instead of biasing n low.

Window rule: from t = 0 up to the first time a(t) exceeds ``upper`` * a0 (default 3),
and never past k a = 0.5 (beyond it the mode is no longer linear), nor past the first
non-finite value.  At least :data:`FIT_MIN_POINTS` rows are required in the window,
otherwise the fit reports NaN and why (``why``); a diagnostics file with fewer rows than
that is refused (:class:`rti_taichi.io.output.DataError`: one line naming the file).

This module is the one home of the growth numbers: :func:`fit_growth` is the package's
only growth fit and :func:`theory_rates` its only theory-rate function of a case;
:func:`measure` assembles every number of one run from them (analyze, the sweep table and
the studies all call it).  analysis.json is strict JSON: a number that could not be
computed is ``null``, next to a ``*_error`` line saying why.

Two references.  The normal-mode rate n (Chandrasekhar) is what a run approaches only
after the start-up transient: from rest the vorticity layer at the interface takes time to
form, the early growth is closer to inviscid, and a cosh fit over the first few e-folds
reads above n even on the exact solution (by how much depends on the case and the fit
window; the studies' reports compute it: ``initial_value_over_viscous``).  So the
measured fit is also compared with
the same fit, on the same rows and window, of the exact linear initial-value solution
(:func:`theory.interface_amplitude`: start from rest, no-slip top and bottom walls at the
case's depths, periodic in x) -- ``ratio_to_initial_value``, the like-for-like number.  With
side walls (``case.sides: walls``) a sine is not an eigenmode of the box: the reference is
then the sum of the free-slip box's eigenmodes cos(j pi x / W) (:func:`wall_modes`; for the
benchmark 72 % j = 1, 26 % j = 3), each evolved exactly; the no-slip walls' drag is what
it leaves out.
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from scipy.integrate import trapezoid
from scipy.optimize import OptimizeWarning, curve_fit

from ..io import output

from . import theory
from ..config import interface_wavevector
from ..io.runfolder import load_run_config

# The cosh fit has two parameters (log A, n); below 5 rows in the window it is not
# trusted (NaN, and the reason).  A diagnostics.csv with fewer data rows than that can
# never give a rate, so analyze refuses it outright (header only, or cut short) instead of
# fitting noise.
FIT_MIN_POINTS = 5
UPPER = 3.0                # default end of the window: a(t) = UPPER * a0
KA_MAX = 0.5               # ... and never past k a = KA_MAX (beyond, the mode is nonlinear)
# k a0 below KA_FLAT is no mode but rounding: a lattice that rounds the interface flat
# (an amplitude below dx/2, or a layer at rest) reads ~1e-17 m, and a fit from it would
# follow noise grown by 1e10; any mode a run can resolve has k a0 above 1e-6
KA_FLAT = 1e-9
AMPLITUDE_COLUMN = "colour_mode_amplitude"
# the particle sum of the runs written before the colour's column (and still written):
# read only where AMPLITUDE_COLUMN is absent
LEGACY_AMPLITUDE_COLUMN = "mode_amplitude"
# the diagnostics columns analyze and its plot use (and one of the two amplitudes)
DIAGNOSTICS_COLUMNS = ("t_star", "t")


def amplitude_column(rows: list[dict]) -> str | None:
    """The amplitude column the fit reads in ``rows`` (None: neither is there).  The
    colour's column only if no row has it blank: a run begun before the column existed
    and resumed after keeps its first rows without it (one estimator for the whole fit)."""
    if rows and AMPLITUDE_COLUMN in rows[0] and all(r[AMPLITUDE_COLUMN] != "" for r in rows):
        return AMPLITUDE_COLUMN
    if rows and LEGACY_AMPLITUDE_COLUMN in rows[0]:
        return LEGACY_AMPLITUDE_COLUMN
    return None


def window_rule(upper: float = UPPER) -> str:
    """The fit window and model in words (analysis.json, study reports)."""
    return f"a from a0 to min({upper:g} a0, {KA_MAX:g}/k); model a0 cosh(n t)"


def _no_fit(why: str, points: int, a0: float) -> dict:
    return {"n": math.nan, "t_window": [math.nan, math.nan], "points": int(points),
            "a0": float(a0), "why": why}


def fit_growth(t: np.ndarray, a: np.ndarray, k: float, upper: float = UPPER,
               points: int | None = None) -> dict:
    """Least-squares growth rate n (1/s) of a(t) = A cosh(n t) on the linear window (or on
    the first ``points`` rows, to fit a reference curve on a measured window).

    The one growth fit of the package (analyze, sweeps, studies).  It never raises on
    data: where it cannot fit, ``n`` is NaN and ``why`` says why in one line."""
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return _no_fit("no diagnostics rows", 0, math.nan)
    a0 = a[0]
    if not a0 > 0:
        return _no_fit(f"the first amplitude a0 = {a0:g} m is not positive (no mode to "
                       f"follow)", 0, a0)
    if k * a0 < KA_FLAT:
        return _no_fit(f"the first amplitude a0 = {a0:.3g} m is rounding, not a mode (the "
                       f"lattice starts the interface flat; case.layout: dithered shows "
                       f"amplitudes below half a spacing)", 0, a0)
    limit = min(upper * a0, KA_MAX / k)
    # the window also stops at the first non-finite value (a run that blew up)
    bad = ~np.isfinite(a) | ~np.isfinite(t)
    over = np.nonzero((a > limit) | bad)[0]
    end = over[0] if len(over) else len(a)
    if points is not None:
        end = points
    tw, aw = t[:end], a[:end]
    if len(tw) < FIT_MIN_POINTS:
        stop = ("the run ends" if end >= len(a) else
                f"a non-finite value at t = {t[end]:g} s" if bad[end] else
                f"the amplitude passes min({upper:g} a0, {KA_MAX:g}/k) = {limit:.4g} m at "
                f"t = {t[end]:g} s")
        return _no_fit(f"{len(tw)} row(s) in the fit window before {stop}; the fit needs "
                       f"{FIT_MIN_POINTS}", len(tw), a0)
    if not np.all(aw > 0):
        i = int(np.argmax(~(aw > 0)))
        return _no_fit(f"amplitude {aw[i]:g} m at t = {tw[i]:g} s in the fit window: not "
                       f"positive", len(tw), a0)

    def model(tt, log_a, n):
        # log cosh(x) = logaddexp(x, -x) - log 2, which cannot overflow for large trial n
        return log_a + np.logaddexp(n * tt, -n * tt) - math.log(2.0)

    guess_n = max(np.arccosh(max(aw[-1] / a0, 1.0 + 1e-9)) / max(tw[-1], 1e-12), 1e-6)
    try:
        with warnings.catch_warnings():
            # SciPy warns when it cannot estimate the covariance (a flat, stable mode):
            # the covariance is not used here, and the fit's residual is reported
            warnings.simplefilter("ignore", OptimizeWarning)
            (log_a, n), _ = curve_fit(model, tw, np.log(aw), p0=(math.log(a0), guess_n))
    except (RuntimeError, ValueError) as exc:    # no convergence, or a singular problem
        hint = ("; the amplitude does not grow over the window (a stable or decaying mode)"
                if aw[-1] <= a0 else "")
        return _no_fit(f"the least-squares fit did not converge ({' '.join(str(exc).split())})"
                       + hint, len(tw), a0)
    resid = np.log(aw) - model(tw, log_a, n)
    return {"n": float(abs(n)), "t_window": [float(tw[0]), float(tw[-1])],
            "points": int(len(tw)), "a0": float(a0), "rms_log_residual": float(np.std(resid))}


def wavenumber(cfg) -> float:
    """k = |k| (1/m) of the case's interface mode: 2 pi mode / width in 2-D and for a
    single-axis mode in 3-D, 2 pi mode sqrt(1/W^2 + 1/D^2) for the 3-D product mode (the
    modulus of config's interface_wavevector; the linear theory depends on it alone:
    theory's module docstring)."""
    return math.hypot(*interface_wavevector(cfg.case))


def fit_rows(cfg, rows: list[dict], upper: float = UPPER) -> dict:
    """:func:`fit_growth` on a run's diagnostics rows (column :func:`amplitude_column`)."""
    if not rows:
        return _no_fit("no diagnostics rows", 0, math.nan)
    column = amplitude_column(rows)
    if column is None:
        return _no_fit(f"the diagnostics have no {AMPLITUDE_COLUMN} (or "
                       f"{LEGACY_AMPLITUDE_COLUMN}) column", 0, math.nan)
    t = np.array([float(r["t"]) for r in rows])
    a = np.array([float(r[column]) for r in rows])
    return fit_growth(t, a, wavenumber(cfg), upper)


def theory_rates(cfg) -> dict:
    """The linear-theory growth rates of the case's mode (the one theory-rate function of
    the package: analyze, sweeps, studies): {'k', 'viscous', 'inviscid'} in 1/s, from
    :func:`theory.growth_rates` (two semi-infinite fluids) at k = :func:`wavenumber`
    (in 3-D |k|: the dispersion relation of the 2-D problem applies with k = |k|, see
    the theory module).  A stable mode has rate 0; where the theory does not apply,
    the rates are NaN and ``why`` says why."""
    c, d = cfg.case, cfg.derived()
    k = wavenumber(cfg)
    if c.kind != "rti":
        return {"k": k, "viscous": math.nan, "inviscid": math.nan,
                "why": f"case.kind is {c.kind}: the linear theory is of a perturbed flat "
                       f"interface with the heavy fluid on top (kind rti)"}
    try:
        return theory.growth_rates(k, d.gravity, d.rho_light, c.density_ratio, d.mu_heavy,
                                   d.mu_light, d.sigma)
    except (ValueError, RuntimeError) as exc:     # e.g. an inviscid fluid
        return {"k": k, "viscous": math.nan, "inviscid": math.nan,
                "why": f"linear theory: {' '.join(str(exc).split())}"}


def wall_modes(cfg, weight_tol: float = 1e-4) -> list[tuple[float, complex]]:
    """The initial interface as the eigenmodes of a box with free-slip side walls,
    cos(j pi x / W), each with its share of the measured Fourier mode: [(k_j, w_j)] with
    a(t) = a0 |sum_j w_j eta_j(t)| and sum_j w_j = 1 at t = 0 (shares below weight_tol
    dropped).  Periodic sides, or a cosine (itself the mode j = 2 m), give [(k, 1)]; so
    does the 3-D product mode, cos(2 pi m x/W) cos(2 pi m y/D), an eigenmode of the box
    with k = |k| (:func:`wavenumber`).  A 3-D single-axis sine, uniform in y, is the
    2-D sine's sum of modes cos(j pi x / W)."""
    c = cfg.case
    w, m = c.width, c.interface.mode
    k = wavenumber(cfg)
    if c.sides == "periodic" or c.interface.shape in ("cos", "product"):
        return [(k, 1.0 + 0j)]
    x = np.linspace(0.0, w, 8001)
    shape = np.sin(k * x)
    modes = []
    for j in range(1, 8 * m + 40):
        cj = 2.0 / w * trapezoid(shape * np.cos(j * math.pi * x / w), x)
        qj = 2.0 / w * trapezoid(np.cos(j * math.pi * x / w) * np.exp(1j * k * x), x)
        if abs(cj * qj) > weight_tol:
            modes.append((j * math.pi / w, cj * qj))
    total = sum(wj for _, wj in modes)
    return [(kj, wj / abs(total)) for kj, wj in modes]


# Between side walls a sine is a sum of box modes cos(j pi x / W); with surface tension
# the short ones (j pi / W above the capillary cut-off) are stable.  The theory has no
# curve for them (complex poles, refused), but from rest each stays within its initial
# share of the interface (a damped standing wave), so leaving them out of the exact curve
# changes it by at most their summed share of a0 at t = 0, and relatively less as the
# unstable modes grow.  Left out up to STABLE_SHARE_MAX of the initial interface (the
# Bo = 100 sine: 2.0 %, a quarter of the curves' 7.5 % bound in the tests); beyond it
# there is no comparison.  The share left out is reported (``stable_share``).
STABLE_SHARE_MAX = 0.05


def _box_modes(cfg) -> list[tuple[float, complex, bool]]:
    """:func:`wall_modes` with each mode's stability in linear theory: [(k_j, w_j,
    stable)]."""
    d, c = cfg.derived(), cfg.case
    return [(kj, wj, not theory.growth_rates(kj, d.gravity, d.rho_light, c.density_ratio,
                                             d.mu_heavy, d.mu_light, d.sigma)["viscous"] > 0)
            for kj, wj in wall_modes(cfg)]


def stable_share(cfg, modes=None) -> float:
    """The summed |share| of the initial interface (:func:`wall_modes`) in box modes that
    are stable in linear theory (0 when every mode grows); ``modes``: :func:`_box_modes`
    if already at hand."""
    return float(sum(abs(wj) for _, wj, stable in (modes or _box_modes(cfg)) if stable))


def reference_curve(cfg, t: np.ndarray, a0: float) -> np.ndarray:
    """Interface amplitude (m) of the exact linear initial-value problem for this case's
    mode, fluids and depths, at times t (s); see :func:`theory.interface_amplitude`.
    With side walls it is the free-slip box (:func:`wall_modes`); the no-slip walls'
    drag is what it leaves out, and so are the stable box modes if they carry at most
    STABLE_SHARE_MAX of the interface (ValueError beyond)."""
    d, c = cfg.derived(), cfg.case
    modes = _box_modes(cfg)
    share = stable_share(cfg, modes)
    if share > STABLE_SHARE_MAX:
        raise ValueError(f"box modes that are stable in linear theory carry {share:.1%} of "
                         f"the initial interface (no exact curve for them; at most "
                         f"{STABLE_SHARE_MAX:.0%} are left out)")
    total = np.zeros(np.size(t), dtype=complex)
    for kj, wj, stable in modes:
        if stable:
            continue
        total += wj * theory.interface_amplitude(t, kj, d.gravity, d.rho_heavy, d.rho_light,
                                                 d.mu_heavy, d.mu_light, d.sigma,
                                                 c.height - c.interface.mean,
                                                 c.interface.mean, a0=1.0)
    return a0 * np.abs(total)


def compare_with_initial_value(cfg, t: np.ndarray, a: np.ndarray, fit: dict, k: float) -> dict:
    """The same fit on the exact initial-value curve (same rows), the ratio of the two
    rates, and the largest relative gap between the curves on the window; NaN, and
    ``error`` saying why, where there is nothing to compare."""
    none = {"n": math.nan, "ratio": math.nan, "max_curve_deviation": math.nan}
    if not math.isfinite(fit["n"]):
        return dict(none, error="no measured rate to compare")
    if not theory_rates(cfg)["viscous"] > 0:
        return dict(none, error="a stable mode in linear theory: no rate to compare")
    m = fit["points"]
    try:
        ref = reference_curve(cfg, t[:m], a[0])
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:   # not converged
        return dict(none, error=" ".join(str(exc).split()))
    ref_fit = fit_growth(t[:m], ref, k, points=m)
    if not math.isfinite(ref_fit["n"]):
        return dict(none, error=f"the exact curve: {ref_fit['why']}")
    return {"n": ref_fit["n"], "ratio": fit["n"] / ref_fit["n"],
            "max_curve_deviation": float(np.max(np.abs(a[:m] / ref - 1.0))),
            "stable_share": stable_share(cfg)}


def measure(cfg, rows: list[dict], upper: float = UPPER, initial_value: bool = True) -> dict:
    """Every growth number of one run, from its configuration and diagnostics rows: the
    fit (:func:`fit_rows`), the theory (:func:`theory_rates`), their ratio, each in 1/s
    and per unit t* (``*_star``), and (``initial_value``) the comparison with the exact
    curve from rest (:func:`compare_with_initial_value`).  ``fit_why`` / ``theory_why`` /
    ``initial_value_why``: why a number is NaN."""
    fit = fit_rows(cfg, rows, upper)
    column = amplitude_column(rows)
    th = theory_rates(cfg)
    unit = cfg.derived().time_unit
    n, visc = fit["n"], th["viscous"]
    out = {"k": th["k"], "time_unit": unit, "window_rule": window_rule(upper),
           "method": f"a0 cosh(n t) on {column}", "fit": fit,
           "n": n, "viscous": visc, "inviscid": th["inviscid"],
           "n_star": n * unit, "viscous_star": visc * unit,
           "inviscid_star": th["inviscid"] * unit,
           "ratio_to_viscous": n / visc if visc > 0 else math.nan,
           "fit_why": fit.get("why", ""), "theory_why": th.get("why", "")}
    if not visc > 0 and not out["theory_why"]:
        out["theory_why"] = "a stable mode in linear theory (rate 0)"
    if initial_value:
        t = np.array([float(r["t"]) for r in rows]) if rows else np.zeros(0)
        a = np.array([float(r.get(column, math.nan)) for r in rows]) if rows \
            else np.zeros(0)
        iv = compare_with_initial_value(cfg, t, a, fit, th["k"])
        out.update(initial_value_n=iv["n"], ratio_to_initial_value=iv["ratio"],
                   max_curve_deviation=iv["max_curve_deviation"],
                   # the cosh fit's start-up bias: the exact curve's fit over the normal mode
                   initial_value_over_viscous=iv["n"] / visc if visc > 0 else math.nan,
                   initial_value_why=iv.get("error", ""),
                   # the share of the initial interface in stable box modes, left out of
                   # the exact curve (STABLE_SHARE_MAX)
                   initial_value_stable_share=iv.get("stable_share", math.nan))
    return out


def analyze(run_dir: Path, upper: float = UPPER, plot: bool = True) -> dict:
    """analysis.json (strict JSON: a number that could not be computed is null, and a
    ``*_why`` key says why) and growth.png of a run folder."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    # DataError (one line naming the file) if truncated, empty, header-only or a needed
    # column is missing; min_rows: see FIT_MIN_POINTS
    path = run_dir / "diagnostics.csv"
    rows = output.read_csv(path, required=DIAGNOSTICS_COLUMNS, min_rows=FIT_MIN_POINTS)
    column = amplitude_column(rows)
    if column is None:
        raise output.DataError(f"{path}: no column {AMPLITUDE_COLUMN} (or "
                               f"{LEGACY_AMPLITUDE_COLUMN}): not this program's table?")
    # read again with the fitted column required: read_csv's own check of its numbers
    rows = output.read_csv(path, required=DIAGNOSTICS_COLUMNS + (column,),
                           min_rows=FIT_MIN_POINTS, finite=DIAGNOSTICS_COLUMNS)
    m = measure(cfg, rows, upper)
    result = {
        "run": str(run_dir), "window_rule": m["window_rule"],
        "measured_n": m["n"], "theory_viscous_n": m["viscous"],
        "theory_inviscid_n": m["inviscid"], "ratio_to_viscous": m["ratio_to_viscous"],
        "measured_n_star": m["n_star"], "theory_viscous_n_star": m["viscous_star"],
        "initial_value_fit_n": m["initial_value_n"],
        "ratio_to_initial_value": m["ratio_to_initial_value"],
        "max_curve_deviation": m["max_curve_deviation"],
        "initial_value_reference": ("exact linear initial-value solution from rest, no-slip "
                                    "top/bottom at the case's depths, "
                                    + (("periodic in x and y" if cfg.case.dim == 3 else "periodic in x")
                                       if cfg.case.sides == "periodic" else
                                       "free-slip side walls (their eigenmodes; the no-slip "
                                       "walls' drag is left out)")),
        "initial_value_stable_share": m["initial_value_stable_share"],
        "fit": m["fit"], "amplitude_column": column,
    }
    for key in ("fit", "theory", "initial_value"):
        if m[f"{key}_why"]:
            result[f"{key}_error"] = m[f"{key}_why"]
    output.write_json(run_dir / "analysis.json", result)
    if plot:
        th = {"viscous": m["viscous"], "inviscid": m["inviscid"]}
        _plot(run_dir, rows, m["fit"], th, m["time_unit"], cfg)
    return result


def _plot(run_dir, rows, fit, th, unit, cfg):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = np.array([r["t_star"] for r in rows])
    column = amplitude_column(rows)
    a = np.array([r[column] if column else math.nan for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.semilogy(ts, a, "o", ms=3, label="measured (first Fourier mode)")
    a0 = a[0]
    tt = np.linspace(0, ts[-1], 200)
    for name, n, style in (("viscous theory", th["viscous"], "-"),
                           ("inviscid theory", th["inviscid"], ":")):
        ax.semilogy(tt, a0 * np.cosh(n * tt * unit), style, label=f"{name}, n* = {n * unit:.3f}")
    if cfg.derived().gravity > 0 and th["viscous"] > 0 and math.isfinite(fit["n"]):
        # the linear solution, to twice the fit window (beyond, the run is nonlinear)
        tr = tt[tt * unit <= 2.0 * fit["t_window"][1]]
        try:
            ref = reference_curve(cfg, tr * unit, a0)
        except (RuntimeError, ValueError):
            ref = None   # not converged that late: the curve is left out, not drawn wrong
        if ref is not None:
            ax.semilogy(tr, ref, "--", label="exact linear solution from rest")
    if math.isfinite(fit["n"]):
        lo, hi = fit["t_window"]
        ax.axvspan(lo / unit, hi / unit, color="0.9", label=f"fit window, n* = {fit['n'] * unit:.3f}")
    top = np.max(a[np.isfinite(a)], initial=a0)
    if a0 > 0 and math.isfinite(top):      # (not for a run that blew up at once)
        ax.set_ylim(0.5 * a0, max(top, a0) * 2)
    ax.set_xlabel("t* = t sqrt(g/H)")
    ax.set_ylabel("amplitude (m)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        output.save_figure(fig, run_dir / "growth.png")
    finally:
        plt.close(fig)


def _g(v, spec: str = ".4g") -> str:
    return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def main_print(result: dict) -> str:
    """What ``rti-taichi analyze`` prints: two lines, or one saying why there is no rate."""
    theory_line = (f"theory (viscous) {_g(result['theory_viscous_n'])} 1/s, inviscid "
                   f"{_g(result['theory_inviscid_n'])} 1/s"
                   + (f" ({result['theory_error']})" if result.get("theory_error") else ""))
    if not math.isfinite(result["measured_n"]):
        return f"no growth rate fitted: {result.get('fit_error', 'unknown')}; {theory_line}"
    first = (f"measured n = {_g(result['measured_n'])} 1/s (n* = "
             f"{_g(result['measured_n_star'])}); {theory_line}; ratio "
             f"{_g(result['ratio_to_viscous'], '.3f')}")
    if not math.isfinite(result["ratio_to_initial_value"]):
        return (first + "\nno comparison with the exact initial-value curve: "
                + result.get("initial_value_error", "unknown"))
    share = result["initial_value_stable_share"]
    left_out = (f" (stable box modes, {100 * share:.1f} % of the initial interface, left "
                f"out of the exact curve)" if share > 0 else "")
    return (first + f"\nsame fit on the exact initial-value curve: n = "
            f"{_g(result['initial_value_fit_n'])} 1/s; ratio "
            f"{_g(result['ratio_to_initial_value'], '.3f')}; largest gap between the curves "
            f"{_g(100 * result['max_curve_deviation'], '.1f')} %" + left_out)
