"""``rti-taichi study density-ratio``: the seed paper's section V (Figs. 3-5).

``configs/rti_bo100_r<R>.yaml`` (Re 300, Bo 100, equal kinematic viscosity, a cos mode of
amplitude 0.05 H) for each ratio R (members ``density_ratio=<R>``; a ratio without a case
file is the r2 file with case.density_ratio set).  Every member renders its frames (the
montage).

Outputs: ``stages.png`` (the montage: one column per ratio, rows: the three stages, at the
instants :func:`stage_times` chooses), ``growth.png`` (mode amplitude against t*, and the
growth rate against the Atwood number with the viscous and inviscid linear theory),
``spike_pressure.png`` (the spike-tip pressure of the last saved state against the
ratio), ``results.csv``.
"""
from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np

from ...config import ConfigError, load_config
from ...io import output
from . import plotting
from .members import MemberData, all_members, growth, growth_columns, members_json
from .protocol import (FRAME_HEIGHT, Study, StudyError, StudyRun, build, common_overrides,
                       config_path, differences, parse_floats, source_name, variant,
                       write_report)
from .report import (bond_text, fit_note, fmt, initial_value_note, md_table,
                     members_section, method_text, parameter_table, status_note,
                     viscosity_text)

NAME = "density-ratio"
DEFAULT_RATIOS = (2, 5, 10, 100)
BASE_CASE = "rti_bo100_r2.yaml"
CASE_OF_RATIO = "rti_bo100_r{:g}.yaml"     # a packaged case file per ratio, where there is one
PAPER = "the seed paper's section V"
PAPER_FIGURES = "Figs. 3-5"
TIP_PARTICLES = 5          # spike-tip pressure: mean over this many lowest heavy particles
STAGE_AMPLITUDE = 2.0      # stage 1: the mode amplitude first reaches this multiple of a0
STAGE_DEPTH = 0.5          # stage 2: the spike tip has covered this fraction of the way
#                            from the initial mean interface to the bottom wall
# a threshold never reached: stages 1 and 2 at these fractions of the run's duration
STAGE_FALLBACK = (Fraction(1, 3), Fraction(2, 3))


# ============================================================ members
def plan(ratios: Sequence[float] = DEFAULT_RATIOS, folder: Path | str = "density_ratio",
         t_end=None, nx=None, sets: Sequence[str] = ()) -> StudyRun:
    ratios = list(dict.fromkeys(float(r) for r in ratios))
    if any(r <= 1 for r in ratios):
        raise StudyError(f"--ratios: every density ratio must be > 1, got {ratios}")
    base_path = config_path(BASE_CASE)
    ov = common_overrides(base_path, sets, t_end, nx,
                          controlled={"case.density_ratio": "--ratios"},
                          what=f"study {NAME}: ")
    members, sources = [], {}
    base_dict = load_config(base_path, overrides=ov).to_dict()
    for r in ratios:
        name = f"density_ratio={r:g}"
        try:
            path = config_path(CASE_OF_RATIO.format(r))
        except StudyError:
            path = None
        if path is not None:
            try:
                other = load_config(path, overrides=ov).to_dict()
            except ConfigError as exc:
                raise StudyError(f"{path}: {exc}") from None
            diff = differences(base_dict, other)
            diff.setdefault("case.density_ratio", other["case"]["density_ratio"])
            sources[name] = source_name(path)
        else:
            diff = {"case.density_ratio": r}
            sources[name] = f"{source_name(base_path)} with case.density_ratio={r:g}"
        members.append((name, diff))
    return build(NAME, folder, base_path, ov, members, sources)


def plan_from_args(args, folder: Path) -> StudyRun:
    return plan(parse_floats(args.ratios, "--ratios"), folder, t_end=args.t_end, nx=args.nx,
                sets=args.sets)


def add_arguments(s) -> None:
    text = ",".join(f"{r:g}" for r in DEFAULT_RATIOS)
    s.add_argument("--ratios", default=text, metavar="R,R,...",
                   help=f"density ratios (default {text})")


# ============================================================ numbers
def stage_times(md: MemberData) -> list[tuple[str, float, str]]:
    """The three instants of the montage: (label, t*, how it was chosen).

    1. exponential growth: the first saved instant where the mode amplitude reaches
       STAGE_AMPLITUDE times its initial value;
    2. circular crest: the first instant where the spike tip (lowest heavy particle) has
       covered STAGE_DEPTH of the way from the initial mean interface to the bottom wall;
    3. final shape: the last saved instant (the run stops near the bottom wall).
    A threshold never reached (a short run) falls back to the fractions STAGE_FALLBACK of
    the run's duration."""
    if not md.rows:
        return []
    ts = md.column("t_star")
    a = md.amplitude()
    ys = md.column("y_spike")
    t_last = float(ts[-1])
    f1, f2 = STAGE_FALLBACK
    out = []
    hit = np.nonzero(a >= STAGE_AMPLITUDE * a[0])[0] if a[0] > 0 else np.zeros(0, int)
    if len(hit) and ts[hit[0]] < t_last:
        out.append(("exponential growth", float(ts[hit[0]]),
                    f"mode amplitude {STAGE_AMPLITUDE:g} a0"))
    else:
        out.append(("exponential growth", t_last * f1.numerator / f1.denominator,
                    f"{f1} of the run (threshold not reached)"))
    target = md.cfg.case.interface.mean * (1.0 - STAGE_DEPTH)
    hit = np.nonzero(ys <= target)[0]
    if len(hit) and out[0][1] < ts[hit[0]] < t_last:
        out.append(("circular crest", float(ts[hit[0]]), f"spike tip at y = {target:g} m"))
    else:
        out.append(("circular crest", t_last * f2.numerator / f2.denominator,
                    f"{f2} of the run (threshold not reached)"))
    out.append(("final shape", t_last, "last saved state"))
    return out


def last_state(md: MemberData) -> tuple[dict | None, str]:
    """Arrays (x, y, p, phase, t_star) of the latest saved state: a snapshot or frame
    data, whichever is later (a snapshot wins a tie: full precision)."""
    from ..figures import framedata_files, read_state, snapshot_files, t_star_of

    if md.blocked:
        return None, ""
    cands = [(t_star_of(f), 1, f) for f in snapshot_files(md.run_dir)]
    cands += [(t_star_of(f), 0, f) for f in framedata_files(md.run_dir)]
    if not cands:
        return None, ""
    t, _, f = max(cands, key=lambda c: (round(c[0], 7), c[1]))
    z = read_state(f, keys=("x", "y", "phase"))     # (DataError naming a damaged file)
    if "p" not in z:
        return None, f.name
    arr = {k: np.asarray(z[k], np.float64) for k in ("x", "y", "p", "phase")}
    arr["t_star"] = t
    return arr, f.name


def spike_pressure(md: MemberData) -> dict:
    """Pressure at the spike tip of the last saved state: the mean over the
    TIP_PARTICLES lowest heavy particles, the lowest one's, and the initial hydrostatic
    pressure at the same height (the layers at rest, p = 0 at the top wall)."""
    arr, src = last_state(md)
    nan = {"t_star": math.nan, "p_tip": math.nan, "p_lowest": math.nan, "y_tip": math.nan,
           "p_static": math.nan, "source": src}
    if arr is None:
        return nan
    heavy = arr["phase"] > 0.5
    if not heavy.any():
        return nan
    yh, ph = arr["y"][heavy], arr["p"][heavy]
    order = np.argsort(yh)[:TIP_PARTICLES]
    c, d = md.cfg.case, md.cfg.derived()
    y_tip = float(yh[order].mean())
    ym = c.interface.mean
    if y_tip < ym:
        p_static = d.gravity * (d.rho_heavy * (c.height - ym) + d.rho_light * (ym - y_tip))
    else:
        p_static = d.gravity * d.rho_heavy * (c.height - y_tip)
    return {"t_star": float(arr["t_star"]), "p_tip": float(ph[order].mean()),
            "p_lowest": float(ph[order[0]]), "y_tip": y_tip, "p_static": p_static,
            "source": src}


def member_result(md: MemberData) -> dict:
    """One row of results.csv: growth (measured, theory) and the spike-tip pressure."""
    from ...analysis.theory import atwood

    sp = spike_pressure(md)
    d = md.cfg.derived()
    p_light = d.rho_light * d.gravity * md.cfg.case.width
    return {"member": md.name, "density_ratio": md.cfg.case.density_ratio,
            "atwood": atwood(d.rho_heavy, d.rho_light), "status": md.status,
            "t_star_end": md.summary.get("t_star_end", math.nan),
            **growth_columns(growth(md)),
            "p_tip": sp["p_tip"], "p_lowest": sp["p_lowest"], "y_tip": sp["y_tip"],
            "p_static": sp["p_static"], "p_tip_over_rho1gH": sp["p_tip"] / p_light,
            "p_static_over_rho1gH": sp["p_static"] / p_light,
            "p_excess_over_rho2gH": (sp["p_tip"] - sp["p_static"])
            / (d.rho_heavy * d.gravity * md.cfg.case.width),
            "p_t_star": sp["t_star"], "p_source": sp["source"],
            "stage_times": [t for _, t, _ in stage_times(md)]}


def theory_curve(st: StudyRun, n_points: int = 60):
    """Viscous / inviscid theory n* against A, at the base's Re, Bo and viscosity rule."""
    from ...analysis.growth import theory_rates

    A = np.linspace(0.02, 0.985, n_points)
    visc, invisc = [], []
    for a in A:
        cfg = variant(st, density_ratio=float((1 + a) / (1 - a)))
        th, unit = theory_rates(cfg), cfg.derived().time_unit
        visc.append(th["viscous"] * unit)
        invisc.append(th["inviscid"] * unit)
    return A, np.array(visc), np.array(invisc)


# ============================================================ the report
def report(st: StudyRun, log=print) -> Path:
    from ...analysis.growth import window_rule

    data = all_members(st)
    res = [member_result(md) for md in data]
    stages = {md.name: stage_times(md) for md in data}
    cols = [k for k in res[0] if k != "stage_times"] if res else []
    output.write_csv(st.folder / "results.csv", cols, [{k: r[k] for k in cols} for r in res])
    figs = {"stages": montage(st, data, stages), "growth": _plot_growth(st, data, res),
            "pressure": _plot_spike_pressure(st, res)}
    rule = stage_rule(st)
    sec = _sections(st, data, res, stages, rule, window_rule(), figs)
    numbers = {"study": NAME, "results": res, "stage_rule": rule,
               "members": members_json(st, data), "wall_s": st.wall_s}
    c = st.base_cfg
    path = write_report(st, f"Density-ratio study (Re = {c.case.reynolds:g}, Bo = "
                            f"{bond_text(c)})", sec, numbers)
    log(f"study {NAME}: wrote {path}")
    return path


def stage_rule(st: StudyRun) -> str:
    f1, f2 = STAGE_FALLBACK
    return (f"Stage instants, per run: (1) *exponential growth* -- the first saved "
            f"instant where the mode amplitude reaches {STAGE_AMPLITUDE:g} a0; (2) "
            f"*circular crest* -- the first instant where the spike tip (lowest heavy "
            f"particle) has covered {STAGE_DEPTH:g} of the way from the initial mean "
            f"interface to the bottom wall; (3) *final shape* -- the last saved state "
            f"(the run stops when the spike tip nears the bottom wall, "
            f"`solver.stop_at_wall`, or at t_end). A threshold a run never reaches falls "
            f"back to {f1} or {f2} of its duration. Frames are saved every output.every = "
            f"{st.base_cfg.output.every:g} t*.")


def _sections(st, data, res, stages, rule, window, figs) -> list[str]:
    c = st.base_cfg
    stage_rows = [[md.name] + [f"{t:.2f} ({how})" for _, t, how in stages[md.name]]
                  for md in data if stages[md.name]]
    return [
        f"Study folder `{st.folder}`; {PAPER} ({PAPER_FIGURES}): Re = {c.case.reynolds:g}, "
        f"Bo = {bond_text(c)}, {viscosity_text(c)}, a single {c.case.interface.shape} mode.",
        status_note(data),
        "## Parameters\n\n" + parameter_table(c, "case.density_ratio = " +
                                              ", ".join(fmt(r["density_ratio"]) for r in res)),
        members_section(st, data),
        f"## Stages (as {PAPER_FIGURES})\n\n"
        + (f"![stages]({figs['stages'].name})\n\n" if figs["stages"] else "(no frames)\n\n")
        + rule + "\n\n" + md_table(["member", "stage 1 t*", "stage 2 t*", "stage 3 t*"],
                                   stage_rows),
        "## Growth rate against the Atwood number\n\n" + f"![growth]({figs['growth'].name})\n\n"
        + method_text(window) + " Theory: Chandrasekhar's two semi-infinite viscous fluids "
        "with surface tension (`analysis.growth.theory_rates`), and inviscid with tension; "
        "n* = n sqrt(H/g). " + initial_value_note(res) + " " + fit_note(res) + "\n\n"
        + md_table(["member", "A", "n* measured", "n* viscous theory", "n* inviscid theory",
                    "measured / viscous", "measured / exact from rest", "fit points"],
                   [[r["member"], r["atwood"], r["n_star_measured"], r["n_star_viscous"],
                     r["n_star_inviscid"], r["ratio_to_viscous"],
                     r["ratio_to_initial_value"], r["fit_points"]] for r in res]),
        "## Spike-tip pressure\n\n" + f"![spike pressure]({figs['pressure'].name})\n\n"
        f"p_tip: mean pressure of the {TIP_PARTICLES} lowest heavy particles in the last "
        "saved state (frame data or snapshot, see `p_source` in results.csv; p = 0 on "
        "the top wall); p_static: the initial hydrostatic pressure at the same height; "
        "the excess is scaled by rho2 g H.\n\n"
        + md_table(["member", "t*", "y_tip (m)", "p_tip (Pa)", "p_tip / (rho1 g H)",
                    "p_static (Pa)", "(p_tip - p_static) / (rho2 g H)"],
                   [[r["member"], r["p_t_star"], r["y_tip"], r["p_tip"],
                     r["p_tip_over_rho1gH"], r["p_static"], r["p_excess_over_rho2gH"]]
                    for r in res])]


# ============================================================ figures
def montage(st: StudyRun, data: list[MemberData], stages: dict, name="stages.png",
            image_height: int | None = None) -> Path | None:
    """One column per member, one row per stage (per-column instants), from figures."""
    from ..figures import RunDataError, case_title, make_renderer, stage_panel

    cols = [(md, stages[md.name]) for md in data if stages.get(md.name)]
    if not cols:
        return None
    nr = max(len(s) for _, s in cols)
    panels = []
    for md, sts in cols:
        rd = make_renderer(md.cfg, "pressure",
                           image_height or md.cfg.output.frame_height or FRAME_HEIGHT)
        col = []
        for label, t, _ in sts:
            try:
                col.append((label, stage_panel(md.run_dir, md.cfg, t, rd)))
            except RunDataError:
                col.append((label, None))
        panels.append((md, col))
    first = next((p for _, col in panels for _, p in col if p is not None), None)
    if first is None:
        return None
    ih, iw = first.image.shape[:2]
    pw = 3.0
    ph = pw * ih / iw
    nc = len(panels)
    fig = plotting.figure(figsize=(pw * nc, (ph + 0.5) * nr),
                          dpi=max(100, min(250, int(iw / pw))))
    axes = fig.subplots(nr, nc, squeeze=False)
    for c, (md, col) in enumerate(panels):
        for r in range(nr):
            ax = axes[r][c]
            ax.set_axis_off()
            if r >= len(col) or col[r][1] is None:
                continue
            label, p = col[r]
            ax.imshow(p.image, interpolation="none")
            ax.set_title(f"{case_title(md.cfg)}\n{label}, $t^*$ = {p.t_star:.2f}", fontsize=8)
    fig.tight_layout(pad=0.3, h_pad=0.5, w_pad=0.3)
    return plotting.savefig(fig, st.folder / name)


def _plot_growth(st, data, res) -> Path:
    fig = plotting.figure(figsize=(11, 4.2), dpi=120)
    ax1, ax2 = fig.subplots(1, 2)
    for md, col in zip(data, plotting.colors(len(data))):
        if not md.rows:
            continue
        a = md.amplitude()
        ax1.semilogy(md.column("t_star"), a / a[0], color=col, label=md.name)
    ax1.set_xlabel(plotting.T_STAR_LABEL)
    ax1.set_ylabel("mode amplitude / a0")
    ax1.legend(fontsize=7)
    A, visc, invisc = theory_curve(st)
    ax2.plot(A, visc, "-", color="k", label="viscous theory")
    ax2.plot(A, invisc, ":", color="k", label="inviscid theory")
    ax2.plot([r["atwood"] for r in res], [r["n_star_measured"] for r in res], "o",
             color="C3", label="measured (fit_growth)")
    for r in res:
        ax2.annotate(f"{r['density_ratio']:g}", (r["atwood"], r["n_star_measured"]),
                     textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax2.set_xlabel("Atwood number A = (rho2 - rho1)/(rho2 + rho1)")
    ax2.set_ylabel(plotting.N_STAR_LABEL)
    ax2.set_xlim(0, 1)
    ax2.set_title(f"Re {st.base_cfg.case.reynolds:g}, Bo {bond_text(st.base_cfg)}", fontsize=9)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "growth.png")


def _plot_spike_pressure(st, res) -> Path:
    fig = plotting.figure(figsize=(5.5, 4), dpi=120)
    ax = fig.add_subplot(111)
    r_ = [r["density_ratio"] for r in res]
    ax.plot(r_, [r["p_tip_over_rho1gH"] for r in res], "o-", label="spike tip (last state)")
    ax.plot(r_, [r["p_static_over_rho1gH"] for r in res], "s:", mfc="none",
            label="initial hydrostatic at the same height")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("density ratio rho2/rho1")
    ax.set_ylabel("p / (rho1 g H)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "spike_pressure.png")


STUDY = Study(name=NAME, folder="density_ratio", render=True,
              summary="configs/rti_bo100_r*.yaml: stages, growth rate vs Atwood, spike "
                      "pressure",
              add_arguments=add_arguments, plan=plan_from_args, report=report)
