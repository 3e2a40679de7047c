"""The sweep's table and plot: sweep.csv (one row per member) and sweep.png.

The growth numbers come from :func:`rti_taichi.analysis.growth.measure` -- the package's
one growth fit and one theory-rate function, as in ``rti-taichi analyze`` and the studies
(without the comparison with the exact curve from rest).  Where there is no measured rate,
the column ``growth_fit`` says why.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...analysis.growth import AMPLITUDE_COLUMN, amplitude_column, measure
from ...config.names import time_label
from ...io import output
from .members import Member, Sweep, _fmt_value, _read_json

FIXED_COLUMNS = ["status", "error", "returncode", "wall_s", "steps", "t_star_end",
                 "n_particles", "a0", "growth_measured", "growth_fit_points", "growth_fit",
                 "growth_viscous", "growth_inviscid", "growth_measured_star",
                 "growth_viscous_star", "growth_inviscid_star"]


def member_growth(info: "MemberInfo") -> dict:
    """The member's growth numbers (NaN where not available) and ``growth_fit``: the
    method, or why there is no measured rate (or no theory)."""
    nan = math.nan
    if info.cfg is None:
        return {"n": nan, "points": 0, "a0": nan, "viscous": nan, "inviscid": nan,
                "unit": nan, "note": f"no fit: invalid configuration ({info.cfg_error})"}
    m = measure(info.cfg, info.rows, initial_value=False)
    fit = m["fit"]
    if m["fit_why"]:
        note = f"no fit: {m['fit_why']}"
    else:
        note = f"{m['method']}, {fit['points']} rows"
    if m["theory_why"] and not math.isfinite(m["viscous"]):
        note += f"; no theory: {m['theory_why']}"
    return {"n": m["n"], "points": fit["points"], "a0": fit["a0"], "viscous": m["viscous"],
            "inviscid": m["inviscid"], "unit": m["time_unit"], "note": note}


def _snapshot_tips(run_dir: Path, t: float, rows: list[dict]) -> tuple[float, float]:
    from ...isph.diagnostics import tips, vertical

    snap = run_dir / "snapshots" / f"snapshot_t{time_label(t)}.npz"
    if snap.is_file():
        try:   # a damaged snapshot: the diagnostics row below, if there is one
            z = output.load_npz(snap, ("y", "phase"), "snapshot")
            return tips(vertical(z), z["phase"])
        except output.DataError:
            pass
    for r in rows:  # a diagnostics row at that time
        if abs(float(r["t_star"]) - t) < 1e-7:
            return float(r["y_spike"]), float(r["y_bubble"])
    return math.nan, math.nan


@dataclass
class MemberInfo:
    member: Member
    cfg: Any                 # Config, or None when the member's configuration is invalid
    cfg_error: str
    record: dict | None = None
    rows: list = field(default_factory=list)
    cached: tuple | None = None   # (record, row): a finished member's row is read once


def member_row(sw: Sweep, info: MemberInfo, snap_times: list[float]) -> dict:
    if info.cached is not None and info.cached[0] is info.record:
        return info.cached[1]
    m, rec = info.member, info.record or {}
    out: dict = {"name": m.name}
    for k in sw.keys:
        v = sw.value(m, k)
        out[k] = json.dumps(v) if isinstance(v, (list, dict)) else v
    # a member blocked by a folder of another configuration did not run: what is in that
    # folder is not its result.  Nor is anything of an attempt that wrote no summary.json
    # (killed, refused at its start, never started): its folder's summary, diagnostics
    # and snapshots are an earlier session's, and a row showed them next to the new
    # status (a review's find).  A complete member skipped by the plan says it wrote.
    ran = bool(rec) and not rec.get("blocked")
    measured = ran and bool(rec.get("summary_written", False))
    summary = (_read_json(m.run_dir / "summary.json") if measured else None) or {}
    rows = []
    if measured and (m.run_dir / "diagnostics.csv").is_file():
        try:
            rows = output.read_csv(m.run_dir / "diagnostics.csv",
                                   ("t_star", "y_spike", "y_bubble"))
        except output.DataError as exc:   # this member's row says so; the others go on
            rec = dict(rec, error=(rec.get("error") or "") + f" (table: {exc})")
    info.rows = rows
    out["status"] = rec.get("status", "pending")
    out["error"] = rec.get("error", "")
    out["returncode"] = rec.get("returncode", "")
    out["wall_s"] = rec.get("wall_s", math.nan)
    out["steps"] = summary.get("steps", "")
    out["t_star_end"] = summary.get("t_star_end", math.nan)
    out["n_particles"] = summary.get("n_particles", "")
    g = member_growth(info)
    if not rec and info.cfg is not None:
        g["note"] = ""              # pending: nothing to fit yet
    elif rec and not ran:
        g["note"] = "not run: " + ("it runs in another process" if rec["status"] == "running"
                                   else "its folder holds another configuration")
    elif rec and not measured:
        g["note"] = ("no result: this attempt wrote no summary.json (killed, refused at its "
                     "start, or not started)")
    unit = g["unit"]
    out.update(a0=g["a0"], growth_measured=g["n"], growth_fit_points=g["points"],
               growth_fit=g["note"], growth_viscous=g["viscous"],
               growth_inviscid=g["inviscid"], growth_measured_star=g["n"] * unit,
               growth_viscous_star=g["viscous"] * unit,
               growth_inviscid_star=g["inviscid"] * unit)
    for t in snap_times:
        ys, yb = _snapshot_tips(m.run_dir, t, rows) if measured else (math.nan, math.nan)
        out[f"y_spike_t{t:g}"] = ys
        out[f"y_bubble_t{t:g}"] = yb
    out["run_dir"] = m.name
    if info.record is not None:
        info.cached = (info.record, out)
    return out


def write_table(sw: Sweep, infos: list[MemberInfo]) -> Path:
    times = sorted({t for i in infos if i.cfg is not None for t in i.cfg.snapshot_times()})
    rows = [member_row(sw, i, times) for i in infos]
    columns = (["name"] + sw.keys + FIXED_COLUMNS
               + [c for t in times for c in (f"y_spike_t{t:g}", f"y_bubble_t{t:g}")]
               + ["run_dir"])
    path = sw.folder / "sweep.csv"
    output.write_csv(path, columns, rows)
    return path



def _amplitude_plot(ax, sw: Sweep, infos: list[MemberInfo]) -> None:
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    shown = AMPLITUDE_COLUMN
    for j, info in enumerate(infos):
        rows = info.rows
        column = amplitude_column(rows)
        if column is None:
            continue
        shown = column
        t = np.array([float(r["t_star"]) for r in rows])
        a = np.array([float(r[column]) for r in rows])
        if not (a[0] > 0):
            continue
        ax.plot(t, a / a[0], color=cmap(j / max(1, len(infos) - 1)),
                label=info.member.name if len(infos) <= 12 else None)
    ax.set_yscale("log")
    ax.set_xlabel("t* = t sqrt(g/H)")
    ax.set_ylabel(f"{shown} / a0")
    ax.set_title(f"sweep {sw.name}: amplitude")
    if ax.get_legend_handles_labels()[0]:   # (no member with rows: nothing to label)
        ax.legend(fontsize=7)


def _rate_plot(ax, sw: Sweep, infos: list[MemberInfo]) -> None:
    numeric = [k for k in sw.keys
               if all(isinstance(sw.value(i.member, k), (int, float))
                      and not isinstance(sw.value(i.member, k), bool) for i in infos)]
    xkey = numeric[0] if numeric else None
    others = [k for k in sw.keys if k != xkey]
    groups: dict = {}
    for idx, info in enumerate(infos):
        if info.cfg is None:
            continue
        label = ", ".join(f"{k.split('.')[-1]}={_fmt_value(sw.value(info.member, k))}"
                          for k in others) or "members"
        x = float(sw.value(info.member, xkey)) if xkey else float(idx)
        g = member_growth(info)
        unit = g["unit"]
        groups.setdefault(label, []).append((x, g["n"] * unit, g["viscous"] * unit,
                                             g["inviscid"] * unit))
    for j, (label, pts) in enumerate(groups.items()):
        pts.sort()
        x = [p[0] for p in pts]
        color = f"C{j % 10}"
        ax.plot(x, [p[2] for p in pts], "-", color=color, label=f"{label}: viscous theory")
        ax.plot(x, [p[3] for p in pts], ":", color=color, lw=1)
        ax.plot(x, [p[1] for p in pts], "o", color=color, label=f"{label}: measured")
    if xkey:
        xs = [float(sw.value(i.member, xkey)) for i in infos]
        if min(xs) > 0 and max(xs) / min(xs) >= 10:
            ax.set_xscale("log")
        ax.set_xlabel(xkey)
    else:
        ax.set_xticks(range(len(infos)))
        ax.set_xticklabels([i.member.name for i in infos], rotation=60, fontsize=6, ha="right")
    ax.set_ylabel("growth rate n sqrt(H/g)")
    ax.set_title("measured (o), viscous (-) and inviscid (:) theory")
    if groups:
        ax.legend(fontsize=7)


def write_plot(sw: Sweep, infos: list[MemberInfo]) -> Path | None:
    """sweep.png: amplitude/a0 vs t* per member (log); measured and viscous-theory growth
    rate (per unit t*) against the first numeric swept key, a line per other combination."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    _amplitude_plot(ax1, sw, infos)
    _rate_plot(ax2, sw, infos)
    fig.tight_layout()
    return output.save_figure(fig, sw.folder / "sweep.png")
