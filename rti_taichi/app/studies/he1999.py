"""``rti-taichi study he1999``: He, Chen & Zhang (1999) against its reference table.

``configs/rti_he1999.yaml`` (At 0.5, Re 256, periodic sides): bubble and spike tips at
the snapshot times against the table ``rti_taichi/analysis/data/he1999.csv``; one run at
the case file's nx, or one per ``--resolutions`` nx (the finest gives the verdict and
tips.csv, the report compares them with each other).  Outputs: ``he1999.png``,
``tips.csv``, ``tips_by_resolution.csv``.

With ``--peer gerris`` (or ``--peer-dir``, :mod:`.peer`) the grid solution of the same
case joins them: Gerris' tips measured the table's way on its interface
(``interface_t<T>.csv`` of the peer folder) at the same times, our deviation from them and
the table's (:data:`PEER_COLUMNS` of tips.csv, the report's table and sentence,
study.json's ``peer``), and its curves in he1999.png.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ...analysis import interface
from ...io import output
from . import plotting
from .members import (CONTOUR_LEVEL, MemberData, centreline_tips, interface_at, member_data,
                      members_json, particle_tips, tip_abscissae)
from .peer import largest
from .protocol import (Study, StudyError, StudyRun, build, case_summary, check_sets,
                       config_path, load, parse_resolutions, source_name, write_report,
                       yaml_list)
from .report import fmt, md_table, members_section, parameter_table, status_note

NAME = "he1999"
BASE_CASE = "rti_he1999.yaml"
REFERENCE = "He, Chen & Zhang (1999), J. Comput. Phys. 152, 642-663"
TABLE_SOURCE = "Lethe's reference data"
HE_H = 0.25       # m: the width H of the table's (Lethe's) domain
HE_TABLE_HEIGHT = 1.0   # m: the height of the table's domain, 4 H
# Issue 4 asks for "0.02 of the table (in units of the table's height)": the table's y is in
# metres of its 1 m tall domain, so 0.02 of that height is 0.08 H.  The stricter reading,
# 0.02 H, is reported next to it.
HE_TOLERANCE_FRACTION = 0.02
HE_TOLERANCE = HE_TOLERANCE_FRACTION * HE_TABLE_HEIGHT / HE_H    # in units of H
HE_TOLERANCE_STRICT = 0.02                                       # in units of H
RESOLUTION_TIMES = (1.0, 2.0, 3.0, 4.0)   # t* of the resolution table (and the last time)
TIP_COLUMNS = ["t_star", "y_spike", "y_bubble", "he_y_spike", "he_y_bubble", "d_spike",
               "d_bubble", "y_spike_contour_min", "y_bubble_contour_max",
               "y_spike_particles", "y_bubble_particles"]
# with --peer: Gerris' tips measured the table's way (gerris_), our deviation from them
# (dg_) and the table's (he_dg_)
PEER_COLUMNS = ["gerris_y_spike", "gerris_y_bubble", "dg_spike", "dg_bubble", "he_dg_spike",
                "he_dg_bubble"]


# ============================================================ members
def plan(folder: Path | str = NAME, nx=None, t_end=None, resolutions: Sequence[int] | None = None,
         sets: Sequence[str] = ()) -> StudyRun:
    """One run at nx (default the case file's), or one per nx of ``resolutions``."""
    base_path = config_path(BASE_CASE)
    if nx is not None and resolutions:
        raise StudyError("give --nx or --resolutions, not both")
    check_sets(sets, {**({"resolution.nx": "--nx" if nx is not None else "--resolutions"}
                         if nx is not None or resolutions else {}),
                      **({"time.t_end": "--t-end", "output.snapshot_times":
                          "the case file's, cut at --t-end"} if t_end is not None else {})})
    ov = list(sets)
    if nx is not None:
        ov.append(f"resolution.nx={int(nx)}")
    cfg = load(base_path, ov, f"study {NAME}: ")
    if t_end is not None:  # keep the file's snapshot grid, cut at the new end
        if not t_end > 0:
            raise StudyError(f"--t-end must be > 0, got {t_end}")
        snaps = [t for t in cfg.snapshot_times() if t < t_end - 1e-9]
        ov += [f"time.t_end={float(t_end)!r}",
               f"output.snapshot_times={yaml_list(snaps + [float(t_end)])}"]
    nxs = sorted({int(n) for n in resolutions}) if resolutions else [cfg.resolution.nx]
    members = [(f"nx={n}", {} if n == cfg.resolution.nx else {"resolution.nx": n})
               for n in nxs]
    return build(NAME, folder, base_path, ov, members,
                 sources={name: source_name(base_path) for name, _ in members})


def plan_from_args(args, folder: Path) -> StudyRun:
    res = parse_resolutions(args.resolutions) if args.resolutions else None
    return plan(folder, nx=args.nx, t_end=args.t_end, resolutions=res, sets=args.sets)


def add_arguments(s) -> None:
    s.add_argument("--resolutions", metavar="N,N,...",
                   help="one run per nx, compared with the table and with each other "
                        "(instead of --nx)")


# ============================================================ numbers
def comparison(md: MemberData) -> dict:
    """Our tips (in units of H) at the snapshot times against the table interpolated
    there, over the table's time range; the centreline interface tips are compared."""
    from ...analysis.theory import load_he1999

    t_he, yb_he, ys_he = load_he1999()
    yb_he, ys_he = yb_he / HE_H, ys_he / HE_H
    W = md.cfg.case.width
    x_sp, x_bu = tip_abscissae(md.cfg)
    rows = []
    for t in md.cfg.snapshot_times():
        lines = interface_at(md, t)
        if lines is None:
            continue
        cs, cb = centreline_tips(lines, x_sp, x_bu)
        gs, gb = interface.tips(lines)
        ps, pb = particle_tips(md, t)
        row = {"t_star": t, "y_spike": cs / W, "y_bubble": cb / W,
               "y_spike_contour_min": gs / W, "y_bubble_contour_max": gb / W,
               "y_spike_particles": ps / W, "y_bubble_particles": pb / W}
        inside = t_he[0] - 1e-9 <= t <= t_he[-1] + 1e-9
        row["he_y_spike"] = float(np.interp(t, t_he, ys_he)) if inside else math.nan
        row["he_y_bubble"] = float(np.interp(t, t_he, yb_he)) if inside else math.nan
        row["d_spike"] = abs(row["y_spike"] - row["he_y_spike"])
        row["d_bubble"] = abs(row["y_bubble"] - row["he_y_bubble"])
        rows.append(row)
    return {"rows": rows, **maxima(rows, "d_"),
            "table_t_end": float(t_he[-1]), "tolerance": HE_TOLERANCE,
            "tolerance_strict": HE_TOLERANCE_STRICT,
            "x_spike": x_sp / W, "x_bubble": x_bu / W,
            "table": {"t_star": t_he.tolist(), "y_bubble": yb_he.tolist(),
                      "y_spike": ys_he.tolist()}}



def maxima(rows: list[dict], prefix: str) -> dict:
    """The largest ``<prefix>spike`` and ``<prefix>bubble`` of the rows where both are
    finite, and the first and last t* of those rows."""
    ok = [r for r in rows if math.isfinite(r[prefix + "spike"])
          and math.isfinite(r[prefix + "bubble"])]
    return {"max_d_spike": largest(r[prefix + "spike"] for r in ok),
            "max_d_bubble": largest(r[prefix + "bubble"] for r in ok),
            "t_compared": [ok[0]["t_star"], ok[-1]["t_star"]] if ok else []}


def against_peer(cmp_: dict, peer, width: float) -> dict:
    """Adds :data:`PEER_COLUMNS` to the rows of ``comparison``: the peer's tips at each
    row's time measured the table's way on its interface (interface_t<T>.csv: lowest
    crossing of x = x_spike, highest of x = x_bubble; units of H), |ours - Gerris| and
    |table - Gerris|.  Returns the largest of each (study.json's ``peer``)."""
    xs, xb = cmp_["x_spike"] * width, cmp_["x_bubble"] * width
    for r in cmp_["rows"]:
        gs, gb = centreline_tips(peer.interface(r["t_star"]), xs, xb)
        r["gerris_y_spike"], r["gerris_y_bubble"] = gs / width, gb / width
        for tip in ("spike", "bubble"):
            r[f"dg_{tip}"] = abs(r[f"y_{tip}"] - r[f"gerris_y_{tip}"])
            r[f"he_dg_{tip}"] = abs(r[f"he_y_{tip}"] - r[f"gerris_y_{tip}"])
    table = maxima(cmp_["rows"], "he_dg_")
    return {**maxima(cmp_["rows"], "dg_"), "table_max_d_spike": table["max_d_spike"],
            "table_max_d_bubble": table["max_d_bubble"],
            "table_t_compared": table["t_compared"],
            "tips": f"the table's: lowest crossing of x = {cmp_['x_spike']:g} H (spike), "
                    f"highest of x = {cmp_['x_bubble']:g} H (bubble) of the 0.5 level of "
                    f"the volume fraction, in units of H; max_d: |ours - Gerris| (the "
                    f"finest member), table_max_d: |He et al. - Gerris|"}


def verdict(worst: float, tol: float) -> str:
    if not math.isfinite(worst):
        return "not compared (no data)"
    return "within" if worst <= tol else "**outside**"


# ============================================================ the report
def report(st: StudyRun, log=print) -> Path:
    from ...analysis.theory import atwood

    mds = sorted((member_data(st, m) for m in st.members), key=lambda m: m.cfg.resolution.nx)
    cmps = [comparison(m) for m in mds]
    cmp_ = cmps[-1]       # the finest resolution gives the verdict
    peer = st.peer
    pcs = [against_peer(c, peer, m.cfg.case.width) for m, c in zip(mds, cmps)] if peer else []
    extra = PEER_COLUMNS if peer else []
    output.write_csv(st.folder / "tips.csv", TIP_COLUMNS + extra, cmp_["rows"])
    fig = _plot(st, mds, cmps)
    keys = ["t_star", "y_spike", "y_bubble", "d_spike", "d_bubble"] + extra[2:4]
    output.write_csv(st.folder / "tips_by_resolution.csv", ["nx"] + keys,
                     [{"nx": m.cfg.resolution.nx, **{k: r[k] for k in keys}}
                      for m, c in zip(mds, cmps) for r in c["rows"]])
    sec = _sections(st, mds, cmps, fig, pcs)
    res = [{"nx": m.cfg.resolution.nx, "max_d_spike": c["max_d_spike"],
            "max_d_bubble": c["max_d_bubble"]} for m, c in zip(mds, cmps)]
    for r, pc in zip(res, pcs):
        r.update(max_d_spike_gerris=pc["max_d_spike"], max_d_bubble_gerris=pc["max_d_bubble"])
    numbers = {"study": NAME, **{k: v for k, v in cmp_.items() if k != "table"},
               "members": members_json(st, mds), "wall_s": st.wall_s, "resolutions": res,
               "peer": {**peer.record(), **pcs[-1]} if peer else None}
    d = st.base_cfg.derived()
    path = write_report(st, f"He, Chen & Zhang (1999) benchmark (At = "
                            f"{atwood(d.rho_heavy, d.rho_light):g}, Re = "
                            f"{st.base_cfg.case.reynolds:g})", sec, numbers)
    log(f"study {NAME}: spike {fmt(cmp_['max_d_spike'], 3)} H, bubble "
        f"{fmt(cmp_['max_d_bubble'], 3)} H from the table"
        + (f"; {fmt(pcs[-1]['max_d_spike'], 3)} H, {fmt(pcs[-1]['max_d_bubble'], 3)} H from "
           f"{peer.label}" if peer else "") + f"; wrote {path}")
    return path


def _sections(st, mds, cmps, fig, pcs) -> list[str]:
    from ...analysis.theory import _HE1999_CSV

    table = "/".join(Path(_HE1999_CSV).parts[-4:])
    sec = [f"Study folder `{st.folder}`; {REFERENCE}, as tabulated in `{table}` "
           f"({TABLE_SOURCE}; the table's y divided by its H = {HE_H:g} m).",
           status_note(mds),
           "## Parameters\n\n" + parameter_table(
               st.base_cfg, "nothing (one run)" if len(mds) == 1 else
               "resolution.nx = " + ", ".join(str(m.cfg.resolution.nx) for m in mds)),
           members_section(st, mds, "Runs"),
           tips_section(cmps[-1], fig, st.peer, pcs[-1] if pcs else None)]
    if len(mds) > 1:
        sec.append(resolution_section(mds, cmps, st.peer, pcs))
    return sec


def tips_section(cmp_: dict, fig: Path, peer=None, pc: dict | None = None) -> str:
    """The tips against the table (and Gerris with --peer): the verdict and the table."""
    worst = max(cmp_["max_d_spike"], cmp_["max_d_bubble"])
    cols = [("t*", "t_star")]
    for tip in ("spike", "bubble"):
        cols += [(tip, f"y_{tip}"), (f"He {tip}", f"he_y_{tip}"), ("deviation", f"d_{tip}")]
        if peer:
            cols += [(f"Gerris {tip}", f"gerris_y_{tip}"), ("from Gerris", f"dg_{tip}")]
    cols += [("spike (particles)", "y_spike_particles"),
             ("bubble (particles)", "y_bubble_particles")]
    return (f"## Tips against He et al.\n\n![he1999]({fig.name})\n\n"
            f"Compared: the interface ({CONTOUR_LEVEL:g} contour) on the centrelines, spike = "
            f"its lowest crossing of x = {cmp_['x_spike']:g} H, bubble = its highest crossing "
            f"of x = {cmp_['x_bubble']:g} H (the table's definition), at the snapshot times, "
            f"against the table interpolated linearly there. Largest deviation: spike "
            f"{fmt(cmp_['max_d_spike'], 3)} H, bubble {fmt(cmp_['max_d_bubble'], 3)} H over "
            f"t* = {_span(cmp_['t_compared'])} (table to t* = {cmp_['table_t_end']:g}): "
            f"{verdict(worst, HE_TOLERANCE)} the tolerance {HE_TOLERANCE_FRACTION:g} of the "
            f"table's height ({HE_TABLE_HEIGHT:g} m = {HE_TABLE_HEIGHT / HE_H:g} H, i.e. "
            f"{HE_TOLERANCE:g} H); {verdict(worst, HE_TOLERANCE_STRICT)} the stricter "
            f"{HE_TOLERANCE_STRICT:g} H." + (peer_sentence(peer, pc) if peer else "")
            + "\n\n" + md_table([h for h, _ in cols],
                                [[r[k] for _, k in cols] for r in cmp_["rows"]]))


def _span(ts: list) -> str:
    return f"{ts[0]:g}-{ts[1]:g}" if ts else "-"


def peer_sentence(peer, pc: dict) -> str:
    return (f"\n\nThe grid solution, {peer.label} (the VOF solver on the same case: "
            f"`{peer.folder}`), its interface (the {CONTOUR_LEVEL:g} level of the volume "
            f"fraction) measured the same way at the same times: ours deviates from it by "
            f"up to {fmt(pc['max_d_spike'], 3)} H (spike) and {fmt(pc['max_d_bubble'], 3)} H "
            f"(bubble) over t* = {_span(pc['t_compared'])}; the table deviates from it by "
            f"up to {fmt(pc['table_max_d_spike'], 3)} H (spike) and "
            f"{fmt(pc['table_max_d_bubble'], 3)} H (bubble) over t* = "
            f"{_span(pc['table_t_compared'])}"
            + (f" (Gerris run status: {peer.status})" if peer.status != "completed" else "")
            + ".")


def resolution_section(mds, cmps, peer=None, pcs=()) -> str:
    """Tips per resolution at whole t*, and the largest change between successive ones."""
    times = [t for t in RESOLUTION_TIMES if all(
        any(abs(r["t_star"] - t) < 1e-9 for r in c["rows"]) for c in cmps)]
    times.append(cmps[-1]["rows"][-1]["t_star"] if cmps[-1]["rows"] else math.nan)

    def at(c, t, key):
        hit = [r[key] for r in c["rows"] if abs(r["t_star"] - t) < 1e-9]
        return hit[0] if hit else math.nan

    def tips(c, prefix):
        return [f"{fmt(at(c, t, prefix + 'y_spike'))} / {fmt(at(c, t, prefix + 'y_bubble'))}"
                for t in times]
    head = (["nx"] + [f"spike / bubble, t* = {t:g}" for t in times]
            + ["max deviation spike", "max deviation bubble"]
            + (["max from Gerris spike", "max from Gerris bubble"] if peer else []))
    body = [[m.cfg.resolution.nx] + tips(c, "") + [c["max_d_spike"], c["max_d_bubble"]]
            + ([pc["max_d_spike"], pc["max_d_bubble"]] if peer else [])
            for m, c, pc in zip(mds, cmps, pcs or [None] * len(mds))]
    pad = [""] * (len(head) - len(times) - 1)
    body.append(["He et al."] + tips(cmps[-1], "he_") + pad)
    if peer:
        body.append([peer.label] + tips(cmps[-1], "gerris_") + pad)
    steps = []
    for (m0, c0), (m1, c1) in zip(zip(mds, cmps), zip(mds[1:], cmps[1:])):
        d = [abs(at(c1, r["t_star"], k) - r[k]) for r in c0["rows"]
             for k in ("y_spike", "y_bubble")]
        steps.append(f"{m0.cfg.resolution.nx} -> {m1.cfg.resolution.nx}: "
                     f"{fmt(largest(d), 3)} H")
    return ("## Resolution\n\nTips (y/H, centreline interface) per resolution; the largest "
            "change of either tip over the compared times between successive resolutions: "
            + ", ".join(steps) + ".\n\n" + md_table(head, body))


# ============================================================ figures
def _plot(st, mds, cmps) -> Path:
    fig = plotting.figure(figsize=(6.5, 4.5), dpi=120)
    ax = fig.add_subplot(111)
    tab = cmps[-1]["table"]
    ax.plot(tab["t_star"], tab["y_bubble"], "k^", ms=4, label="He et al. 1999: bubble")
    ax.plot(tab["t_star"], tab["y_spike"], "kv", ms=4, label="He et al. 1999: spike")
    md = mds[-1]
    xs, xb = cmps[-1]["x_spike"], cmps[-1]["x_bubble"]
    if md.rows and len(mds) == 1:
        W = md.cfg.case.width
        ts = md.column("t_star")
        ax.plot(ts, md.column("y_bubble") / W, color="C0", lw=0.7, alpha=0.6,
                label="particles (diagnostics)")
        ax.plot(ts, md.column("y_spike") / W, color="C1", lw=0.7, alpha=0.6)
    for i, (m, c) in enumerate(zip(mds, cmps)):
        rows = c["rows"]
        tt = [r["t_star"] for r in rows]
        if len(mds) == 1:
            ax.plot(tt, [r["y_bubble"] for r in rows], "o-", color="C0", ms=4,
                    label=f"interface, x = {xb:g} H")
            ax.plot(tt, [r["y_spike"] for r in rows], "o-", color="C1", ms=4,
                    label=f"interface, x = {xs:g} H")
        else:
            d = m.cfg.derived()
            ax.plot(tt, [r["y_bubble"] for r in rows], "o-", color=f"C{i}", ms=3,
                    label=f"{d.nx} x {d.ny}: bubble (x = {xb:g} H), spike (x = {xs:g} H)")
            ax.plot(tt, [r["y_spike"] for r in rows], "s-", color=f"C{i}", ms=3)
    if st.peer is not None:
        rows = cmps[-1]["rows"]
        tt = [r["t_star"] for r in rows]
        ax.plot(tt, [r["gerris_y_bubble"] for r in rows], "k--", marker="x", ms=5, lw=1.0,
                label=f"{st.peer.label} (grid VOF): bubble, spike")
        ax.plot(tt, [r["gerris_y_spike"] for r in rows], "k--", marker="x", ms=5, lw=1.0)
    d = md.cfg.derived()
    ax.set_xlabel(plotting.T_STAR_LABEL)
    ax.set_ylabel("y / H")
    ax.set_title(f"He et al. (1999) benchmark, {d.nx} x {d.ny} particles" if len(mds) == 1
                 else "He et al. (1999) benchmark at " + ", ".join(
                     str(m.cfg.resolution.nx) for m in mds) + " particles across", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plotting.savefig(fig, st.folder / "he1999.png")


STUDY = Study(name=NAME, folder=NAME, render=None, summary=case_summary(
                  BASE_CASE, lambda c: f"He, Chen & Zhang (1999): rho2/rho1 "
                  f"{c.density_ratio:g}, Re {c.reynolds:g}, {c.sides}; tips vs the reference "
                  "table", "He, Chen & Zhang (1999); tips vs the reference table"),
              add_arguments=add_arguments, plan=plan_from_args, report=report, peer=True)
