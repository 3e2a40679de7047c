"""``rti-taichi study convergence``: the seed paper's benchmark at several resolutions.

The embedded default case (Re 420, rho2/rho1 = 1.8, mu2/mu1 = 1.8, y = 1 - 0.15 sin 2 pi
x) at each ``--resolutions`` nx (members ``nx=<N>``), with the initial interface on the
conforming layout (``case.layout: columns``, see ``cases.column_layout``; ``--set
case.layout=lattice`` for the paper's colour swap on the lattice).

Outputs: ``interfaces.png`` (the 0.5 contours of the smoothed colour at the last time,
overlaid: the paper's Fig. 1), ``tips.png`` (tip positions against t*), ``tips.csv``
(y_spike / y_bubble at each report time per resolution, from the particles -- lowest
heavy / highest light particle -- and from the interface -- min / max y of the contour),
``differences.csv`` (|y(N_k+1) - y(N_k)| per time, and the maximum over t* <=
:data:`CLAIM_T_MAX`).  The convergence statement uses the *interface* tips: they vary
continuously, the particle tips jump by about dx.

With ``--peer gerris`` (or ``--peer-dir``, :mod:`.peer`) the grid solution of the same
case joins them: Gerris' tips (its diagnostics.csv, interpolated at the report times) and
each resolution's |interface tip - Gerris'| as :data:`PEER_COLUMNS` of tips.csv and the
report's table, the largest per resolution over t* <= :data:`CLAIM_T_MAX` in a section of
its own and study.json's ``peer``, and Gerris' curves in tips.png and its interface in
interfaces.png.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from ...analysis import interface
from ...config import load_config
from ...io import output
from . import plotting
from .members import (CONTOUR_LEVEL, GRID_REFINE, MemberData, all_members, interface_at,
                      members_json, particle_tips)
from .peer import largest
from .protocol import (Study, StudyError, StudyRun, build, check_sets, load, parse_floats,
                       parse_resolutions, whole_times, write_report, yaml_list)
from .report import fmt, md_table, members_section, parameter_table, status_note

NAME = "convergence"
DEFAULT_RESOLUTIONS = (60, 100, 200)
PAPER_SECTION, PAPER_FIGURE = "section IV", "Fig. 1"      # where the seed paper has it
PAPER_RESOLUTIONS = (60, 100, 200)      # nx of the paper's three runs
CLAIM_T_MAX = 4.0        # the claim: the largest tip change over t* <= CLAIM_T_MAX
TIP_COLUMNS = ["y_spike_particles", "y_bubble_particles", "y_spike_interface",
               "y_bubble_interface"]
TIP_HEADER = ["spike (particles)", "bubble (particles)", "spike (interface)",
              "bubble (interface)"]
# with --peer: Gerris' tips at the report times and |our interface tip - Gerris'|
PEER_COLUMNS = ["gerris_y_spike", "gerris_y_bubble", "dg_spike_interface",
                "dg_bubble_interface"]
PEER_HEADER = ["Gerris spike", "Gerris bubble", "spike (interface) from Gerris",
               "bubble (interface) from Gerris"]


# ============================================================ members
def plan(resolutions: Sequence[int] = DEFAULT_RESOLUTIONS, folder: Path | str = NAME,
         t_end: float | None = None, times: Sequence[float] | None = None,
         sets: Sequence[str] = ()) -> StudyRun:
    res = sorted({int(n) for n in resolutions})
    if len(res) < 2:
        raise StudyError("--resolutions: give at least two different resolutions")
    # The initial interface on the conforming layout (case.layout = columns): on the
    # plain lattice the colour swap places the interface anywhere within dx/2 of the
    # curve, depending on how the rows fall against the crest and the trough -- an O(dx)
    # error of the initial data that is not monotone in dx (at 150 x 300 a row sits on
    # the crest) and that the instability amplifies.  Measured, 60/100/150/200, largest
    # tip change over t* <= 4: lattice 0.011, 0.026, 0.016; columns 0.020, 0.0083, 0.0033
    # (div(mu grad v) release); columns, full viscous stress: 0.021, 0.012, 0.0025.
    # `--set case.layout=lattice` reproduces the paper's colour swap.
    check_sets(sets, {"resolution.nx": "--resolutions", "output.snapshot_times": "--times",
                      **({"time.t_end": "--t-end"} if t_end is not None else {})})
    ov = ([] if any(x.split("=", 1)[0].strip() == "case.layout" for x in sets)
          else ["case.layout=columns"])
    ov += list(sets) + ([f"time.t_end={t_end!r}"] if t_end is not None else [])
    t_end_eff = load(None, ov, f"study {NAME}: ").time.t_end
    times = sorted(set(float(t) for t in times)) if times else whole_times(t_end_eff)
    if any(t <= 0 or t > t_end_eff + 1e-9 for t in times):
        raise StudyError(f"--times must lie in (0, t_end = {t_end_eff:g}], got {times}")
    ov.append(f"output.snapshot_times={yaml_list(times)}")
    return build(NAME, folder, None, ov, [(f"nx={n}", {"resolution.nx": n}) for n in res],
                 sources={f"nx={n}": f"embedded default, resolution.nx={n}" for n in res},
                 options={"times": times})


def plan_from_args(args, folder: Path) -> StudyRun:
    times = parse_floats(args.times, "--times") if args.times else None
    return plan(parse_resolutions(args.resolutions), folder, t_end=args.t_end, times=times,
                sets=args.sets)


def add_arguments(s) -> None:
    s.add_argument("--resolutions", default=",".join(map(str, DEFAULT_RESOLUTIONS)),
                   metavar="N,N,...",
                   help=f"nx of the members (default {','.join(map(str, DEFAULT_RESOLUTIONS))})")
    s.add_argument("--times", metavar="T,T,...",
                   help="report times t* (default 1, 2, ... up to t_end)")


# ============================================================ numbers
def observed_order(diffs: list[float], hs: list[float]) -> float:
    """Observed order p from three resolutions: |y1-y2| / |y2-y3| = (h1^p - h2^p)/(h2^p - h3^p)."""
    from scipy.optimize import brentq

    e12, e23 = diffs
    h1, h2, h3 = hs
    if not (e12 > 0 and e23 > 0 and e12 > e23):
        return math.nan
    target = e12 / e23

    def f(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - target
    try:
        return float(brentq(f, 1e-3, 20.0))
    except ValueError:
        return math.nan


def tip_positions(data: list[MemberData], times: list[float]) -> dict:
    """(member name, t*) -> the four tips (TIP_COLUMNS), in m."""
    tips = {}
    for md in data:
        for t in times:
            ps, pb = particle_tips(md, t)
            lines = interface_at(md, t)
            is_, ib = interface.tips(lines) if lines is not None else (math.nan, math.nan)
            tips[md.name, t] = dict(zip(TIP_COLUMNS, (ps, pb, is_, ib)))
    return tips


def tip_differences(data, times, tips, early) -> tuple[list[dict], list[dict]]:
    """Rows |y(finer) - y(coarser)| per pair and time, each pair closed by its maximum
    over ``early``; and those maxima alone."""
    diff_rows, pair_max = [], []
    for a, b in zip(data, data[1:]):
        pair = f"{a.cfg.resolution.nx}->{b.cfg.resolution.nx}"
        per_t = [{"pair": pair, "t_star": t,
                  **{"d_" + c: abs(tips[b.name, t][c] - tips[a.name, t][c]) for c in TIP_COLUMNS}}
                 for t in times]
        mx = {"pair": pair, "t_star": f"max t*<={max(early):g}"}
        for c in TIP_COLUMNS:
            vals = [r["d_" + c] for r in per_t if r["t_star"] in early]
            vals = [v for v in vals if math.isfinite(v)]
            mx["d_" + c] = max(vals) if vals else math.nan
        diff_rows += per_t + [mx]
        pair_max.append(mx)
    return diff_rows, pair_max


# an observed order below this (first order is the scheme's least) does not show
# convergence: differences shrink with the steps in h alone
MIN_ORDER = 1.0


def claim(data: list[MemberData], pair_max: list[dict], early: list[float]) -> dict:
    """The convergence claim: the interface tips' largest change per pair over ``early``,
    whether it decreases with refinement, and the observed order of the last three."""
    # a pair with a missing tip has no largest change (max(nan, x) would depend on the
    # order), and then nothing is said about the trend
    vals = [max(m["d_y_spike_interface"], m["d_y_bubble_interface"])
            if math.isfinite(m["d_y_spike_interface"]) and math.isfinite(m["d_y_bubble_interface"])
            else math.nan for m in pair_max]
    decreasing = (all(b < a for a, b in zip(vals, vals[1:]))
                  if len(vals) > 1 and all(math.isfinite(v) for v in vals) else None)
    order = math.nan
    if len(data) >= 3 and len(vals) >= 2:
        hs = [1.0 / md.cfg.resolution.nx for md in data[-3:]]
        order = observed_order(vals[-2:], hs)
    return {"measure": f"interface tips (min/max y of the {CONTOUR_LEVEL:g} contour)",
            "max_over_t": max(early), "max_difference_per_pair": vals,
            "pairs": [m["pair"] for m in pair_max], "decreasing": decreasing,
            "observed_order": order}


def against_peer(tip_rows: list[dict], peer, times: list[float], early: list[float]) -> dict:
    """Adds :data:`PEER_COLUMNS` to the tip rows: the peer's tips (its diagnostics.csv:
    the lowest / highest point of the 0.5 level of the volume fraction, m, interpolated
    linearly at the report times) and |our interface tip - the peer's| (the same
    definition).  Returns study.json's ``peer`` numbers: the peer's tips, and per
    resolution the largest deviation over ``early``."""
    gs, gb = peer.tips_at(times)
    at = {t: (float(a), float(b)) for t, a, b in zip(times, gs, gb)}
    for r in tip_rows:
        r["gerris_y_spike"], r["gerris_y_bubble"] = at[r["t_star"]]
        for tip in ("spike", "bubble"):
            r[f"dg_{tip}_interface"] = abs(r[f"y_{tip}_interface"] - r[f"gerris_y_{tip}"])
    per = []
    for nx in sorted({r["nx"] for r in tip_rows}):
        rows = [r for r in tip_rows if r["nx"] == nx and r["t_star"] in early]
        sp, bu = (largest(r[f"dg_{tip}_interface"] for r in rows) for tip in ("spike", "bubble"))
        per.append({"nx": nx, "max_d_spike": sp, "max_d_bubble": bu,
                    "max_d": largest([sp, bu])})
    worst = [p["max_d"] for p in per]
    return {"tips": [{"t_star": t, "y_spike": a, "y_bubble": b} for t, (a, b) in at.items()],
            "max_over_t": max(early), "deviation": per,
            "decreasing": all(b < a for a, b in zip(worst, worst[1:])) if len(worst) > 1
            else None,
            "measure": "interface tips (min/max y of the 0.5 contour) against Gerris' (min/max "
                       "y of the 0.5 level of the volume fraction), m"}


# ============================================================ the report
def report(st: StudyRun, log=print) -> Path:
    times = st.options["times"]
    data = all_members(st)
    tips = tip_positions(data, times)
    tip_rows = [{"member": md.name, "nx": md.cfg.resolution.nx, "ny": md.cfg.derived().ny,
                 "t_star": t, **tips[md.name, t]} for md in data for t in times]
    early = [t for t in times if t <= CLAIM_T_MAX + 1e-9] or times
    pc = against_peer(tip_rows, st.peer, times, early) if st.peer else None
    output.write_csv(st.folder / "tips.csv", ["member", "nx", "ny", "t_star"] + TIP_COLUMNS
                     + (PEER_COLUMNS if pc else []), tip_rows)
    diff_rows, pair_max = tip_differences(data, times, tips, early)
    output.write_csv(st.folder / "differences.csv",
                     ["pair", "t_star"] + ["d_" + c for c in TIP_COLUMNS], diff_rows)
    cl = claim(data, pair_max, early)
    figs = {"overlay": _plot_overlay(st, data, times[-1]),
            "tips": _plot_tips(st, data, times, tips)}
    sec = _sections(st, data, times, tip_rows, diff_rows, cl, early, figs)
    if pc:
        sec.append(peer_section(st.peer, pc))
    numbers = {"study": NAME, "resolutions": [md.cfg.resolution.nx for md in data],
               "times": times, "tips": tip_rows,
               # the per-time rows (t_star a number) and, apart, each pair's maxima over
               # t* <= max_over_t (the CSV's closing "max t*<=..." rows)
               "differences": [r for r in diff_rows if not isinstance(r["t_star"], str)],
               "max_differences": [{"pair": m["pair"], "max_over_t": max(early),
                                    **{k: v for k, v in m.items()
                                       if k not in ("pair", "t_star")}} for m in pair_max],
               "claim": cl,
               "members": members_json(st, data), "wall_s": st.wall_s,
               "peer": {**st.peer.record(), **pc} if pc else None}
    c = st.base_cfg.case
    path = write_report(st, f"Convergence study (Re = {c.reynolds:g}, rho2/rho1 = "
                            f"{c.density_ratio:g})", sec, numbers)
    log(f"study {NAME}: wrote {path}")
    return path


def _sections(st, data, times, tip_rows, diff_rows, cl, early, figs) -> list[str]:
    base = st.base_cfg
    nxs = [md.cfg.resolution.nx for md in data]
    aspect = base.case.height / base.case.width
    size = ", ".join(f"{n} x {round(aspect * n)}" for n in nxs)
    paper = ", ".join(f"{n} x {round(aspect * n)}" for n in PAPER_RESOLUTIONS)
    t_over = times[-1]
    return [f"Study folder `{st.folder}`; the seed paper's benchmark ({PAPER_SECTION}, "
            f"{PAPER_FIGURE}) at {size} particles (paper: {paper}).",
            status_note(data),
            "## Parameters\n\n" + parameter_table(base, "resolution.nx = "
                                                  + ", ".join(map(str, nxs))),
            members_section(st, data),
            f"## Interfaces at t* = {t_over:g} (as the paper's {PAPER_FIGURE})\n\n"
            f"![interfaces]({figs['overlay'].name})\n\nThe {CONTOUR_LEVEL:g} level of the smoothed "
            f"colour "
            f"(`rti_taichi/analysis/interface.py`: Shepard interpolation of the colour onto a "
            f"grid of spacing dx/{GRID_REFINE}, the solver's kernel, wall mirrors; contour by "
            f"contourpy), from each member's `interface_t{t_over:g}.csv`.",
            f"## Tip positions\n\n![tips]({figs['tips'].name})\n\n"
            f"Two measures of the tips (y in m above the bottom wall; H = {base.case.width:g} "
            "m): *particles* -- the lowest heavy / highest light particle centre "
            "(diagnostics.csv; moves in jumps of about dx, and sits inside its own phase); "
            f"*interface* -- the lowest / highest point of the {CONTOUR_LEVEL:g} contour "
            "(continuous). "
            "**The convergence statement below uses the interface tips.** Table: `tips.csv`."
            + (f" {st.peer.label}: the grid solution (below)." if st.peer else "")
            + "\n\n" + _tip_table(tip_rows, st.peer is not None),
            "## Differences between successive resolutions\n\n"
            f"|y(finer) - y(coarser)| in m, per time and the maximum over t* <= "
            f"{max(early):g} (`differences.csv`).\n\n"
            + md_table(["pair", "t*"] + TIP_HEADER,
                       [[r["pair"], r["t_star"]] + [r["d_" + c] for c in TIP_COLUMNS]
                        for r in diff_rows]),
            "## Convergence\n\n" + convergence_sentence(cl, early)]


def _tip_table(tip_rows: list[dict], peer: bool) -> str:
    cols = TIP_COLUMNS + (PEER_COLUMNS if peer else [])
    return md_table(["nx", "t*"] + TIP_HEADER + (PEER_HEADER if peer else []),
                    [[r["nx"], r["t_star"]] + [r[c] for c in cols] for r in tip_rows])


def peer_section(peer, pc: dict) -> str:
    """Each resolution against the grid solution."""
    dec = {True: "; it decreases with refinement", False: "; it does **not** decrease with "
           "refinement", None: ""}[pc["decreasing"]]
    return (f"## Against the grid solution ({peer.label})\n\n"
            f"The VOF solver Gerris on the same case (`{peer.folder}`"
            + (f", run status {peer.status}" if peer.status != "completed" else "")
            + f"): its tips are the lowest / highest point of the {CONTOUR_LEVEL:g} level of "
            f"its volume fraction (diagnostics.csv, interpolated linearly at the report "
            f"times), the definition of our interface tips. Largest |our interface tip - "
            f"Gerris'| (m) over t* <= {pc['max_over_t']:g}, per resolution{dec}:\n\n"
            + md_table(["nx", "spike", "bubble", "either"],
                       [[p["nx"], p["max_d_spike"], p["max_d_bubble"], p["max_d"]]
                        for p in pc["deviation"]]))


def convergence_sentence(cl: dict, early: list[float]) -> str:
    parts = [f"{p}: {fmt(v, 3)} m" for p, v in zip(cl["pairs"], cl["max_difference_per_pair"])]
    s = (f"Largest change of an interface tip (spike or bubble) between successive "
         f"resolutions over t* = {', '.join(f'{t:g}' for t in early)}: " + "; ".join(parts) + ".")
    order = cl["observed_order"]
    if cl["decreasing"] is True:
        s += " The change decreases with refinement"
        s += (f" (observed order {order:.2f} from the last three resolutions)."
              if math.isfinite(order) else ".")
        if math.isfinite(order) and order < MIN_ORDER:
            # the differences shrink with the steps in h alone when the order is ~0
            s += (f" An order below {MIN_ORDER:g} is no evidence of convergence: the steps "
                  f"between the resolutions shrink too.")
    elif cl["decreasing"] is False:
        s += " The change does **not** decrease with refinement."
    elif not all(math.isfinite(v) for v in cl["max_difference_per_pair"]):
        s += (" A member's tips are missing (not run, or not this configuration's run), "
              "so nothing is said about the trend.")
    return s


# ============================================================ figures
def _plot_overlay(st: StudyRun, data: list[MemberData], t: float) -> Path:
    c = st.base_cfg.case
    fig = plotting.figure(figsize=(4.2, 7.6), dpi=130)
    ax = fig.add_subplot(111)
    for md, col in zip(data, plotting.colors(len(data))):
        lines = interface_at(md, t)
        d = md.cfg.derived()
        label = f"{d.nx} x {d.ny}"
        if not lines:
            label += " (no data)"
            ax.plot([], [], color=col, label=label)
            continue
        for j, seg in enumerate(lines):
            ax.plot(seg[:, 0], seg[:, 1], color=col, lw=1.1, label=label if j == 0 else None)
    for j, seg in enumerate((st.peer.interface(t) or []) if st.peer else []):
        ax.plot(seg[:, 0], seg[:, 1], "k--", lw=1.0,
                label=f"{st.peer.label} (grid VOF)" if j == 0 else None)
    ax.set_xlim(0, c.width)
    ax.set_ylim(0, c.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"interface (C = {CONTOUR_LEVEL:g}) at t* = {t:g}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "interfaces.png")


def _plot_tips(st, data, times, tips) -> Path:
    fig = plotting.figure(figsize=(7, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    for md, col in zip(data, plotting.colors(len(data))):
        d = md.cfg.derived()
        if md.rows:
            ts = md.column("t_star")
            ax.plot(ts, md.column("y_spike"), color=col, lw=0.8, alpha=0.7)
            ax.plot(ts, md.column("y_bubble"), color=col, lw=0.8, alpha=0.7,
                    label=f"{d.nx} x {d.ny}: particles (diagnostics)")
        ax.plot(times, [tips[md.name, t]["y_spike_interface"] for t in times], "o",
                color=col, ms=4, mfc="none")
        ax.plot(times, [tips[md.name, t]["y_bubble_interface"] for t in times], "s",
                color=col, ms=4, mfc="none", label=f"{d.nx} x {d.ny}: interface")
    if st.peer is not None:
        p = st.peer
        sel = p.t <= times[-1] + 1e-9           # (the study's time range)
        ax.plot(p.t[sel], p.spike[sel], "k--", lw=1.0)
        ax.plot(p.t[sel], p.bubble[sel], "k--", lw=1.0, label=f"{p.label} (grid VOF)")
        gs, gb = p.tips_at(times)
        ax.plot(times, gs, "kx", ms=5)
        ax.plot(times, gb, "kx", ms=5, label=f"{p.label} at the report times")
    ax.set_xlabel(plotting.T_STAR_LABEL)
    ax.set_ylabel("tip height y (m): bubble (upper), spike (lower)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "tips.png")


_DEFAULT = load_config()      # the embedded default case, for the help texts
STUDY = Study(name=NAME, folder=NAME, render=None, has_nx=False,
              summary=f"the benchmark (Re {_DEFAULT.case.reynolds:g}, ratio "
                      f"{_DEFAULT.case.density_ratio:g}) at several resolutions",
              add_arguments=add_arguments, plan=plan_from_args, report=report, peer=True,
              t_end_help=f"t* end (default {_DEFAULT.time.t_end:g})")
