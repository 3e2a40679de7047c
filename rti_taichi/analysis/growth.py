"""Growth-rate analysis of a run's diagnostics (``rti-taichi analyze RUN_DIR``).

The linear stage is fitted on the interface's first Fourier mode (diagnostics column
``mode_amplitude``).  A run starts from rest, so the inviscid linear solution is
a(t) = a0 cosh(n t), not a pure exponential; fitting log a = log A + log cosh(n t) keeps
the early part of the window usable instead of biasing n low.

Window rule: from t = 0 up to the first time a(t) exceeds ``upper`` * a0 (default 3),
and never past k a = 0.5 (beyond it the mode is no longer linear), nor past the first
non-finite value.  At least :data:`FIT_MIN_POINTS` rows are required in the window,
otherwise the fit reports NaN; a diagnostics file with fewer rows than that is refused
(:class:`rti_taichi.io.output.DataError`: one line naming the file).

Two references.  The normal-mode rate n (Chandrasekhar) is what a run approaches only
after the start-up transient: from rest the vorticity layer at the interface takes time to
form, the early growth is closer to inviscid, and a cosh fit over the first few e-folds
reads 5-8 % above n even on the exact solution.  So the measured fit is also compared with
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
from pathlib import Path

import numpy as np
from scipy.integrate import trapezoid
from scipy.optimize import curve_fit

from ..io import output

from . import theory
from ..config import load_config

# The cosh fit has two parameters (log A, n); below 5 rows in the window it is not
# trusted (NaN).  A diagnostics.csv with fewer data rows than that can never give a rate,
# so analyze refuses it outright (header only, or cut short) instead of fitting noise.
FIT_MIN_POINTS = 5
# the diagnostics columns analyze and its plot use
DIAGNOSTICS_COLUMNS = ("t_star", "t", "mode_amplitude")


def fit_growth(t: np.ndarray, a: np.ndarray, k: float, upper: float = 3.0,
               points: int | None = None) -> dict:
    """Least-squares growth rate n (1/s) of a(t) = A cosh(n t) on the linear window (or on
    the first ``points`` rows, to fit a reference curve on a measured window)."""
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    a0 = a[0]
    limit = min(upper * a0, 0.5 / k)
    # the window also stops at the first non-finite value (a run that blew up)
    over = np.nonzero((a > limit) | ~np.isfinite(a) | ~np.isfinite(t))[0]
    end = over[0] if len(over) else len(a)
    if points is not None:
        end = points
    tw, aw = t[:end], a[:end]
    if len(tw) < FIT_MIN_POINTS or not a0 > 0 or not np.all(aw > 0):
        return {"n": math.nan, "t_window": [math.nan, math.nan], "points": int(len(tw)),
                "a0": float(a0)}

    def model(tt, log_a, n):
        # log cosh(x) = logaddexp(x, -x) - log 2, which cannot overflow for large trial n
        return log_a + np.logaddexp(n * tt, -n * tt) - math.log(2.0)

    guess_n = max(np.arccosh(max(aw[-1] / a0, 1.0 + 1e-9)) / max(tw[-1], 1e-12), 1e-6)
    (log_a, n), _ = curve_fit(model, tw, np.log(aw), p0=(math.log(a0), guess_n))
    resid = np.log(aw) - model(tw, log_a, n)
    return {"n": float(abs(n)), "t_window": [float(tw[0]), float(tw[-1])],
            "points": int(len(tw)), "a0": float(a0), "rms_log_residual": float(np.std(resid))}


def theory_rates(cfg) -> dict:
    d = cfg.derived()
    return theory.growth_rate_for_case(cfg.case.width, d.gravity, d.rho_light,
                                       cfg.case.density_ratio, d.mu_heavy, d.mu_light,
                                       d.sigma, mode=cfg.case.interface.mode)


def wall_modes(cfg, weight_tol: float = 1e-4) -> list[tuple[float, complex]]:
    """The initial interface as the eigenmodes of a box with free-slip side walls,
    cos(j pi x / W), each with its share of the measured Fourier mode: [(k_j, w_j)] with
    a(t) = a0 |sum_j w_j eta_j(t)| and sum_j w_j = 1 at t = 0 (shares below weight_tol
    dropped).  Periodic sides, or a cosine (itself the mode j = 2 m), give [(k, 1)]."""
    c = cfg.case
    w, m = c.width, c.interface.mode
    k = 2 * math.pi * m / w
    if c.sides == "periodic" or c.interface.shape == "cos":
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


def reference_curve(cfg, t: np.ndarray, a0: float) -> np.ndarray:
    """Interface amplitude (m) of the exact linear initial-value problem for this case's
    mode, fluids and depths, at times t (s); see :func:`theory.interface_amplitude`.
    With side walls it is the free-slip box (:func:`wall_modes`); the no-slip walls'
    drag is what it leaves out."""
    d, c = cfg.derived(), cfg.case
    total = np.zeros(np.size(t), dtype=complex)
    for kj, wj in wall_modes(cfg):
        total += wj * theory.interface_amplitude(t, kj, d.gravity, d.rho_heavy, d.rho_light,
                                                 d.mu_heavy, d.mu_light, d.sigma,
                                                 c.height - c.interface.mean,
                                                 c.interface.mean, a0=1.0)
    return a0 * np.abs(total)


def compare_with_initial_value(cfg, t: np.ndarray, a: np.ndarray, fit: dict, k: float) -> dict:
    """The same fit on the exact initial-value curve (same rows), the ratio of the two
    rates, and the largest relative gap between the curves on the window."""
    none = {"n": math.nan, "ratio": math.nan, "max_curve_deviation": math.nan}
    if not math.isfinite(fit["n"]) or cfg.derived().gravity <= 0 \
            or theory_rates(cfg)["viscous"] <= 0:   # a stable mode: no rate to compare
        return none
    m = fit["points"]
    try:
        ref = reference_curve(cfg, t[:m], a[0])
        ref_fit = fit_growth(t[:m], ref, k, points=m)
    except (RuntimeError, ValueError) as exc:   # inversion or fit did not converge
        return dict(none, error=str(exc))
    return {"n": ref_fit["n"], "ratio": fit["n"] / ref_fit["n"],
            "max_curve_deviation": float(np.max(np.abs(a[:m] / ref - 1.0)))}


def analyze(run_dir: Path, upper: float = 3.0, plot: bool = True) -> dict:
    run_dir = Path(run_dir)
    cfg = load_config(run_dir / "config.yaml")            # ConfigError if garbled
    # DataError (one line naming the file) if truncated, empty, header-only or a needed
    # column is missing; min_rows: see FIT_MIN_POINTS
    rows = output.read_csv(run_dir / "diagnostics.csv", required=DIAGNOSTICS_COLUMNS,
                           min_rows=FIT_MIN_POINTS)
    t = np.array([r["t"] for r in rows])
    a = np.array([r["mode_amplitude"] for r in rows])
    k = 2 * math.pi * cfg.case.interface.mode / cfg.case.width
    fit = fit_growth(t, a, k, upper)
    th = theory_rates(cfg)
    iv = compare_with_initial_value(cfg, t, a, fit, k)
    unit = cfg.derived().time_unit
    result = {
        "run": str(run_dir), "window_rule": f"a from a0 to min({upper:g} a0, 0.5/k); "
                                           "model a0 cosh(n t)",
        "measured_n": fit["n"], "theory_viscous_n": th["viscous"],
        "theory_inviscid_n": th["inviscid"],
        "ratio_to_viscous": fit["n"] / th["viscous"] if th["viscous"] > 0 else math.nan,
        "measured_n_star": fit["n"] * unit, "theory_viscous_n_star": th["viscous"] * unit,
        "initial_value_fit_n": iv["n"], "ratio_to_initial_value": iv["ratio"],
        "max_curve_deviation": iv["max_curve_deviation"],
        "initial_value_reference": ("exact linear initial-value solution from rest, no-slip "
                                    "top/bottom at the case's depths, "
                                    + ("periodic in x" if cfg.case.sides == "periodic" else
                                       "free-slip side walls (their eigenmodes; the no-slip "
                                       "walls' drag is left out)")),
        "fit": fit,
    }
    if "error" in iv:   # e.g. a stable wall mode, which the inversion refuses
        result["initial_value_error"] = iv["error"]
    output.write_json(run_dir / "analysis.json", result)
    if plot:
        _plot(run_dir, rows, fit, th, unit, cfg)
    return result


def _plot(run_dir, rows, fit, th, unit, cfg):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = np.array([r["t_star"] for r in rows])
    a = np.array([r["mode_amplitude"] for r in rows])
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


def main_print(result: dict) -> str:
    return (f"measured n = {result['measured_n']:.4g} 1/s (n* = {result['measured_n_star']:.4g}); "
            f"theory (viscous) {result['theory_viscous_n']:.4g} 1/s; "
            f"ratio {result['ratio_to_viscous']:.3f}; inviscid {result['theory_inviscid_n']:.4g} 1/s\n"
            f"same fit on the exact initial-value curve: n = {result['initial_value_fit_n']:.4g} 1/s; "
            f"ratio {result['ratio_to_initial_value']:.3f}; largest gap between the curves "
            f"{100 * result['max_curve_deviation']:.1f} %")
