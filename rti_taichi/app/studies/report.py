"""The parts of report.md every study shares: number formatting, Markdown tables, the
parameter and member tables, and the sentences about the growth fit.

Every number these write comes from a configuration or a computed result.
"""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from ...config import Config
from .members import COMPLETE, MemberData
from .protocol import StudyRun


def fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "n/a" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return f"{v:.{digits}g}"
    return str(v)


def md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(v) for v in r) + " |")
    return "\n".join(lines)


def bond_text(cfg: Config) -> str:
    """Bo of a configuration as the reports write it."""
    c, d = cfg.case, cfg.derived()
    if d.sigma == 0:
        return "inf (no tension)"
    return f"{c.bond:g}" if c.bond is not None else f"sigma = {d.sigma:g} N/m"


def viscosity_text(cfg: Config) -> str:
    vr = cfg.case.viscosity_ratio
    return "equal kinematic viscosity" if vr is None else f"mu2/mu1 = {vr:g}"


def interface_text(cfg: Config) -> str:
    itf = cfg.case.interface
    if itf.shape == "sin":
        return f"y = {itf.mean:g} - {itf.amplitude:g} sin(2 pi {itf.mode} x/H)"
    return f"y = {itf.mean:g} + {itf.amplitude:g} cos(2 pi {itf.mode} x/H)"


def parameter_table(cfg: Config, varied: str) -> str:
    c, d, s = cfg.case, cfg.derived(), cfg.solver
    rows = [
        ["box", f"{c.width:g} m x {c.height:g} m, sides {c.sides}, no-slip bottom/top"],
        ["gravity g", f"{c.gravity:g} m/s^2"],
        ["rho_light, rho2/rho1", f"{c.rho_light:g} kg/m^3, {c.density_ratio:g}"],
        ["mu2/mu1", "equal kinematic viscosity" if c.viscosity_ratio is None
         else f"{c.viscosity_ratio:g}"],
        ["Re = rho2 sqrt(g H^3)/mu2", f"{c.reynolds:g}"],
        ["Bo = (rho2 - rho1) g H^2/sigma", bond_text(cfg)],
        ["initial interface", interface_text(cfg) + f", particle layout {c.layout}"],
        ["resolution", (f"nx = {d.nx} ({d.nx} x {d.ny}, {d.n_particles} particles)"
                        if "resolution.nx" not in varied else "per member (below)")
         + f", h/dx = {s.h_over_dx:g}"],
        ["time", f"t_end = {cfg.time.t_end:g} t* (t* = t sqrt(g/H)), stop at the wall: "
                 f"{'yes' if s.stop_at_wall else 'no'}"],
        ["solver", f"cfl {s.cfl:g}, viscous_coeff {s.viscous_coeff:g}, shifting {s.shifting:g}, "
                   f"density_relaxation {s.density_relaxation:g}, ppe_tol {s.ppe_tol:g}, "
                   f"viscous form {s.viscous_form}, stress {s.viscous_stress}"],
    ]
    return (md_table(["parameter", "value (base configuration)"], rows)
            + f"\n\nVaried per member: {varied}.")


def member_table(st: StudyRun, data: list[MemberData]) -> str:
    rows = []
    for md in data:
        d = md.cfg.derived()
        rows.append([md.name, st.sources.get(md.name, ""), f"{d.nx} x {d.ny}", d.n_particles,
                     md.status, md.summary.get("t_star_end", math.nan),
                     md.summary.get("steps", ""), md.wall_s])
    return md_table(["member", "configuration", "particles", "N", "status", "t* end",
                     "steps", "wall time (s)"], rows)


def wall_line(st: StudyRun, data: list[MemberData]) -> str:
    total = sum(md.wall_s for md in data if math.isfinite(md.wall_s))
    return (f"Wall time: {total:.1f} s summed over the members' run processes; this "
            f"invocation {st.wall_s:.1f} s (members already complete were skipped).")


def members_section(st: StudyRun, data: list[MemberData], title: str = "Members") -> str:
    return f"## {title}\n\n" + member_table(st, data) + "\n\n" + wall_line(st, data)


def status_note(data: list[MemberData]) -> str:
    def why(md):
        return f": {md.summary['reason']}" if md.status == "conflict" else ""
    bad = [f"{md.name} ({md.status}{why(md)})" for md in data if md.status not in COMPLETE]
    return ("**Incomplete members:** " + ", ".join(bad) + " -- their numbers are partial "
            "or missing; see logs/.") if bad else ""


# ============================================================ the growth fit, in words
def fit_note(results: Iterable[dict]) -> str:
    """The members without a measured rate, and why (empty if every member has one)."""
    missing = [f"{r['member']} ({r['fit_error']})" for r in results if r.get("fit_error")]
    return ("No measured rate: " + "; ".join(missing) + ".") if missing else ""


def method_text(window_rule: str) -> str:
    return (f"Measured: `analysis.growth.fit_growth` on diagnostics `colour_mode_amplitude` "
            f"({window_rule}), as `rti-taichi analyze`.")


def initial_value_note(results: Iterable[dict]) -> str:
    """What 'measured / exact from rest' is, with the start-up bias of the cosh fit on the
    exact curve (its rate over the normal-mode rate) as computed for these members."""
    bias = [r["initial_value_over_viscous"] for r in results
            if isinstance(r.get("initial_value_over_viscous"), float)
            and math.isfinite(r["initial_value_over_viscous"])]
    if bias:
        lo, hi = (min(bias) - 1.0) * 100.0, (max(bias) - 1.0) * 100.0
        span = f"{lo:+.1f} %" if abs(hi - lo) < 0.05 else f"{lo:+.1f} to {hi:+.1f} %"
        bias_text = (f"on that exact curve the same fit reads {span} against the "
                     f"normal-mode rate for these members (the start-up transient)")
    else:
        bias_text = "no member here has both a fit and an unstable mode to compare"
    return ("'measured / exact from rest': the same fit, on the same rows, of the exact "
            "linear solution started from rest (`theory.interface_amplitude`; no-slip top "
            "and bottom; with side walls the free-slip box's eigenmodes, of which a cosine is "
            f"one): {bias_text}. The walls' no-slip layers, which slow the mode, are what the "
            "reference leaves out.")
