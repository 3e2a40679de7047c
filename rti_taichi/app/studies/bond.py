"""``rti-taichi study bond``: one density ratio at several Bond numbers.

``configs/rti_bo100_r2.yaml`` (rho2/rho1 = 2) with case.bond set per member (``inf``: no
surface tension), optionally a smaller perturbation (``--amplitude``).

Outputs: ``amplitude.png`` (mode amplitude against t* with the linear-theory curves),
``growth_vs_bond.png`` (measured growth rate against Bo with the theory n(Bo) and the
cut-off Bo_c = (2 pi mode)^2), ``results.csv``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ...io import output
from . import plotting
from .members import all_members, growth, growth_columns, members_json
from .protocol import (Study, StudyError, StudyRun, build, case_summary, check_sets,
                       common_overrides, config_path, source_name, variant, write_report)
from .report import (fit_note, fmt, initial_value_note, md_table, members_section,
                     method_text, parameter_table, status_note)

NAME = "bond"
BASE_CASE = "rti_bo100_r2.yaml"
DEFAULT_BONDS = (20, 50, 100, 500, "inf")
INF_WORDS = ("inf", "infinity", "none", "null")      # --bonds spellings of no tension


def cutoff_text(mode: int) -> str:
    """The cut-off Bond number (2 pi mode)^2 as a formula."""
    return "(2 pi)^2" if mode == 1 else f"(2 pi {mode})^2"


# ============================================================ members
def bond_value(text: str):
    """A --bonds entry: a Bond number > 0, or None for no tension."""
    t = str(text).strip().lower()
    if t in INF_WORDS:
        return None
    try:
        v = float(t)
    except ValueError:
        raise StudyError(f"--bonds: expected numbers or inf, got {text!r}") from None
    if not v > 0:
        raise StudyError(f"--bonds: a Bond number must be > 0, got {text!r}")
    return None if math.isinf(v) else v


def plan(bonds: Sequence = DEFAULT_BONDS, folder: Path | str = NAME,
         amplitude: float | None = None, t_end=None, nx=None,
         sets: Sequence[str] = ()) -> StudyRun:
    vals = list(dict.fromkeys(bond_value(b) for b in bonds))
    base_path = config_path(BASE_CASE)
    check_sets(sets, {"case.bond": "--bonds", **({"case.interface.amplitude": "--amplitude"}
                                                 if amplitude is not None else {})})
    sets = list(sets)
    if amplitude is not None:
        if not amplitude > 0:
            raise StudyError(f"--amplitude must be > 0, got {amplitude}")
        sets.append(f"case.interface.amplitude={float(amplitude)!r}")
    ov = common_overrides(base_path, sets, t_end, nx, what=f"study {NAME}: ")
    members = [("bond=inf" if b is None else f"bond={b:g}", {"case.bond": b}) for b in vals]
    sources = {n: f"{source_name(base_path)} with case.bond="
                  + ("null" if o["case.bond"] is None else fmt(o["case.bond"]))
               for n, o in members}
    return build(NAME, folder, base_path, ov, members, sources)


def plan_from_args(args, folder: Path) -> StudyRun:
    bonds = [b for b in args.bonds.split(",") if b.strip()]
    if not bonds:
        raise StudyError("--bonds: give at least one value")
    return plan(bonds, folder, amplitude=args.amplitude, t_end=args.t_end, nx=args.nx,
                sets=args.sets)


def add_arguments(s) -> None:
    text = ",".join(str(b) for b in DEFAULT_BONDS)
    s.add_argument("--bonds", default=text, metavar="B,B,...",
                   help=f"Bond numbers, inf = no surface tension (default {text})")
    s.add_argument("--amplitude", type=float, metavar="A",
                   help="initial amplitude in m (case.interface.amplitude; in units of H "
                        "only for the 1 m wide case files; default the case file's; "
                        "smaller for a cleaner linear stage)")


# ============================================================ numbers
def theory_curve(st: StudyRun, bo: np.ndarray):
    """Viscous / inviscid theory n* at the Bond numbers ``bo`` (inf: no tension)."""
    from ...analysis.growth import theory_rates

    visc, invisc = [], []
    for b in bo:
        cfg = variant(st, bond=None if not math.isfinite(b) else float(b))
        th, unit = theory_rates(cfg), cfg.derived().time_unit
        visc.append(th["viscous"] * unit)
        invisc.append(th["inviscid"] * unit)
    return np.array(visc), np.array(invisc)


def member_result(md, bo_c: float) -> dict:
    b = md.cfg.case.bond
    a = md.amplitude()
    return {"member": md.name, "bond": math.inf if b is None else b,
            "status": md.status, "t_star_end": md.summary.get("t_star_end", math.nan),
            "unstable_in_theory": (b is None) or b > bo_c,
            **growth_columns(growth(md)),
            "a0": float(a[0]) if len(a) else math.nan,
            "a_end_over_a0": float(a[-1] / a[0]) if len(a) and a[0] > 0 else math.nan}


# ============================================================ the report
def report(st: StudyRun, log=print) -> Path:
    from ...analysis.growth import window_rule
    from ...analysis.theory import critical_bond

    data = all_members(st)
    bo_c = critical_bond(st.base_cfg.case.interface.mode)
    res = [member_result(md, bo_c) for md in data]
    cols = list(res[0]) if res else []
    output.write_csv(st.folder / "results.csv", cols, res)
    figs = {"amplitude": _plot_amplitude(st, data, res), "growth": _plot_growth(st, res, bo_c)}
    sec = _sections(st, data, res, bo_c, window_rule(), figs)
    a0 = st.base_cfg.case.interface.amplitude
    numbers = {"study": NAME, "critical_bond": bo_c, "amplitude": a0, "results": res,
               "members": members_json(st, data), "wall_s": st.wall_s}
    path = write_report(st, f"Bond-number study (rho2/rho1 = "
                            f"{st.base_cfg.case.density_ratio:g})", sec, numbers)
    log(f"study {NAME}: wrote {path}")
    return path


def _sections(st, data, res, bo_c, window, figs) -> list[str]:
    from ...analysis.growth import wavenumber

    c = st.base_cfg.case
    mode = c.interface.mode
    a0, dx = c.interface.amplitude, st.base_cfg.derived().dx
    resolved = ""
    if a0 < dx:
        resolved = (f"**Note:** the initial amplitude {a0:g} m is smaller than the particle "
                    f"spacing dx = {dx:.4g} m: the colour swap on the lattice represents the "
                    f"cosine only roughly (or not at all below dx/2 = {dx / 2:.4g} m); the "
                    f"measured initial mode amplitude a0 is in the table.")
    return [
        f"Study folder `{st.folder}`; rho2/rho1 = {c.density_ratio:g}, Re = {c.reynolds:g}, "
        f"initial amplitude {a0 / c.width:g} H (k a0 = "
        f"{wavenumber(st.base_cfg) * a0:.3f}); linear theory: the mode grows only for "
        f"Bo > Bo_c = {cutoff_text(mode)} = {bo_c:.2f}.",
        status_note(data), resolved,
        "## Parameters\n\n" + parameter_table(st.base_cfg, "case.bond = " + ", ".join(
            "inf (null)" if r["bond"] == math.inf else fmt(r["bond"]) for r in res)),
        members_section(st, data),
        f"## Amplitude\n\n![amplitude]({figs['amplitude'].name})\n\nDiagnostics "
        "`colour_mode_amplitude` (first Fourier mode of the interface) against t*; dashed: a0 "
        "cosh(n t) with the viscous theory rate (stable modes: flat line at a0).",
        f"## Growth rate against the Bond number\n\n![growth]({figs['growth'].name})\n\n"
        + method_text(window) + " A stable or decaying mode gives n close to 0. Theory "
        "n(Bo): viscous (Chandrasekhar) and inviscid, both with tension "
        "(`analysis.growth.theory_rates`); vertical line: the cut-off Bo_c. "
        + initial_value_note(res) + " " + fit_note(res) + "\n\n"
        + md_table(["member", "Bo", "unstable in theory", "n* measured", "n* viscous theory",
                    "n* inviscid theory", "measured / viscous", "measured / exact from rest",
                    "a0 (m)", "a(end)/a0", "t* end"],
                   [[r["member"], r["bond"], r["unstable_in_theory"], r["n_star_measured"],
                     r["n_star_viscous"], r["n_star_inviscid"], r["ratio_to_viscous"],
                     r["ratio_to_initial_value"], r["a0"], r["a_end_over_a0"],
                     r["t_star_end"]] for r in res])]


# ============================================================ figures
def _plot_amplitude(st, data, res) -> Path:
    fig = plotting.figure(figsize=(6.5, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    for md, r, col in zip(data, res, plotting.colors(len(data))):
        if not md.rows:
            continue
        t = md.column("t_star")
        a = md.amplitude()
        ax.semilogy(t, a, color=col, label=f"Bo = {fmt(r['bond'])}")
        tt = np.linspace(0, t[-1], 200)
        n = r["n_star_viscous"]
        if math.isfinite(n):
            ax.semilogy(tt, a[0] * np.cosh(n * tt), "--", color=col, lw=0.8)
    ax.set_xlabel(plotting.T_STAR_LABEL)
    ax.set_ylabel("mode amplitude (m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "amplitude.png")


def _plot_growth(st, res, bo_c) -> Path:
    fig = plotting.figure(figsize=(6.5, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    finite = [r["bond"] for r in res if math.isfinite(r["bond"])]
    lo = min([bo_c / 2] + [b / 1.5 for b in finite])
    hi = max([1e3] + [b * 2 for b in finite])
    bo = np.geomspace(lo, hi, 120)
    visc, invisc = theory_curve(st, bo)
    v_inf, _ = theory_curve(st, np.array([math.inf]))
    x_inf = hi * 2.0          # where "no tension" is drawn, right of the finite axis
    ax.plot(bo, visc, "-", color="k", label="viscous theory n(Bo)")
    ax.plot(bo, invisc, ":", color="k", label="inviscid theory")
    ax.plot([hi, x_inf], [v_inf[0]] * 2, "-", color="0.5", lw=0.8)
    ax.axvline(bo_c, color="C3", lw=1, ls="--",
               label=f"Bo_c = {cutoff_text(st.base_cfg.case.interface.mode)} = {bo_c:.1f}")
    xs = [x_inf if not math.isfinite(r["bond"]) else r["bond"] for r in res]
    ax.plot(xs, [r["n_star_measured"] for r in res], "o", color="C0", label="measured")
    ax.set_xscale("log")
    ax.set_xlim(lo, x_inf * 1.4)
    ticks = [t for t in (10, 100, 1000, 10000) if lo <= t <= hi] + [x_inf]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks[:-1]] + ["inf"])
    ax.set_xlabel("Bond number Bo = (rho2 - rho1) g H^2 / sigma")
    ax.set_ylabel(plotting.N_STAR_LABEL)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "growth_vs_bond.png")


STUDY = Study(name=NAME, folder=NAME, render=None, summary=case_summary(
                  BASE_CASE, lambda c: f"rho2/rho1 = {c.density_ratio:g} at several Bond "
                  f"numbers: growth vs theory, the cut-off {cutoff_text(c.interface.mode)}",
                  "one density ratio at several Bond numbers: growth vs theory, the cut-off"),
              add_arguments=add_arguments, plan=plan_from_args, report=report)
