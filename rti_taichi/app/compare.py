"""``rti-taichi compare RUN_DIR PEER_DIR``: two solutions of one case side by side.

Typically RUN_DIR is one of our runs and PEER_DIR what ``rti-taichi peer gerris`` wrote
for the same case, but any two folders with a ``diagnostics.csv`` (t_star, y_spike,
y_bubble) and interfaces (``interface_t<T>.csv``, or a run's ``snapshots/``) will do.

What is compared:

* **Tips.**  y_spike and y_bubble (m) from both diagnostics.csv, each interpolated
  linearly in time onto the union of the two folders' output times within the time
  both cover (a row without a value, NaN, is left out first).  Reported: the
  difference at every such t*, and the largest |difference| up to each t* (the running
  maximum).  Mind what each folder's tips are: our runs' are the lowest heavy and the
  highest light *particle centre* (about dx/2 inside its phase), Gerris' the lowest and
  highest point of the 0.5 level of the volume fraction.  The interface tips (lowest
  and highest point of each folder's interface polylines) are therefore compared too,
  at the snapshot times: the same definition on both sides.
* **Area between the interfaces** (m^2) at every snapshot time both folders have: the
  area of the symmetric difference of the two heavy regions.  It is computed from the
  polylines alone, without knowing which side is heavy: along a vertical line, the
  phase flips at every crossing of an interface, and both interfaces have the same
  phase above their highest crossing (the top wall's), so the two regions differ
  exactly on the intervals between the 1st and 2nd, 3rd and 4th, ... of the two
  interfaces' crossings merged and sorted from the top.  That length is integrated
  over x by the midpoint rule on :data:`AREA_COLUMNS` vertical lines (an odd number of
  crossings on a line: the regions differ from the lowest one down to the bottom
  wall).  It holds for interfaces of any shape (overturned, rolled up, broken into
  drops) whose polylines are closed or end on the box's edges, as long as neither
  touches the top wall (where the two could disagree on the phase above).  Two flat
  interfaces 0.1 apart across a width of 1 give 0.1 exactly (tests/test_peer.py).

Outputs in ``-o DIR`` (default ``renders/compare/<run>_vs_<peer>``; a new folder is
marked as this program's, and an existing file not written by it is never replaced):
a printed table, ``compare.png`` (tips against t*; the interfaces overlaid at up to six
of the snapshot times) and ``compare.json`` (strict JSON: every series and number).
"""
from __future__ import annotations

import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from ..io import output
from ..io.output import DataError

AREA_COLUMNS = 2000       # vertical lines of the area integral (midpoint rule)
TIME_MATCH = 1e-6         # t*: snapshot times closer than this are one time
MAX_SHOWN = 6             # interface times drawn in the figure
_INTERFACE = re.compile(r"interface_t(.+)\.csv")
_SNAPSHOT = re.compile(r"snapshot_t(.+)\.npz")


# ====================================================================== geometry
def crossings(lines: list[np.ndarray], xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(column index, y) of every crossing of the polylines with the vertical lines at
    ``xs`` (sorted).  A segment counts for the lines in [min x, max x) of
    its ends, so a polyline passing a vertex that lies on a line crosses it once, and one
    touching it from one side twice or not at all (parity is kept)."""
    if not lines:
        return np.zeros(0, np.int64), np.zeros(0)
    a = np.concatenate([seg[:-1] for seg in lines])
    b = np.concatenate([seg[1:] for seg in lines])
    lo = np.minimum(a[:, 0], b[:, 0])
    hi = np.maximum(a[:, 0], b[:, 0])
    k_lo = np.searchsorted(xs, lo, side="left")     # the first line at x >= lo
    k_hi = np.searchsorted(xs, hi, side="left")     # ... at x >= hi: [lo, hi) spanned
    n = np.maximum(k_hi - k_lo, 0)
    seg = np.repeat(np.arange(len(a)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    col = k_lo[seg] + (np.arange(n.sum()) - start)
    xa, ya, xb, yb = a[seg, 0], a[seg, 1], b[seg, 0], b[seg, 1]
    y = ya + (xs[col] - xa) * (yb - ya) / (xb - xa)     # (xa != xb: n > 0 only then)
    return col, y


def area_between(lines_a: list[np.ndarray], lines_b: list[np.ndarray], width: float,
                 columns: int = AREA_COLUMNS) -> float:
    """The area (m^2) of the symmetric difference of the two interfaces' heavy regions
    (see the module docstring): along each vertical line the regions agree above the
    highest crossing and their agreement flips at every crossing of either interface;
    an odd number of crossings leaves them differing down to the bottom wall (y = 0)."""
    xs = (np.arange(columns) + 0.5) * (width / columns)
    ca, ya = crossings(lines_a, xs)
    cb, yb = crossings(lines_b, xs)
    col = np.concatenate([ca, cb])
    y = np.concatenate([ya, yb])
    odd = np.nonzero(np.bincount(col, minlength=columns) % 2 == 1)[0]
    col = np.concatenate([col, odd])               # closed by the bottom wall
    y = np.concatenate([y, np.zeros(len(odd))])
    order = np.lexsort((-y, col))                  # by column, then from the top down
    col, y = col[order], y[order]
    first = np.searchsorted(col, col, side="left")
    rank = np.arange(len(col)) - first             # 0, 1, 2, ... within each column
    sign = np.where(rank % 2 == 0, 1.0, -1.0)      # (y1 - y2) + (y3 - y4) + ...
    length = np.bincount(col, weights=sign * y, minlength=columns)
    return float(length.sum() * width / columns)


# ====================================================================== reading
def _times(folder: Path, pattern: re.Pattern, sub: str = "") -> dict[float, str]:
    out = {}
    base = folder / sub if sub else folder
    if base.is_dir():
        for p in base.iterdir():
            m = pattern.fullmatch(p.name)
            if m:
                try:
                    out[float(m.group(1))] = p.name
                except ValueError:
                    continue
    return out


def load_folder(folder, what: str) -> dict:
    """A folder's configuration, tip series and interface times (DataError naming what
    is missing)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{what} {folder} not found")
    from ..io.runfolder import load_run_config

    if not (folder / "config.yaml").is_file():
        raise DataError(f"{folder}: no config.yaml (is it a run folder?)")
    cfg = load_run_config(folder)
    if cfg.case.dim != 2:
        # its interface is a surface (interface_t<T>.ply), not the contours compared here
        raise DataError(f"{what} {folder} is a 3-D run; compare reads 2-D runs only (a 3-D "
                        f"run's interface is interface_t<T>.ply)")
    rows = output.read_csv(folder / "diagnostics.csv",
                           required=("t_star", "y_spike", "y_bubble"), min_rows=1,
                           finite=("t_star",))
    data = np.array([[r["t_star"], r["y_spike"], r["y_bubble"]] for r in rows], np.float64)
    data = data[np.argsort(data[:, 0], kind="stable")]
    times = set(_times(folder, _INTERFACE)) | set(_times(folder, _SNAPSHOT, "snapshots"))
    summary, status = {}, None
    if os.path.lexists(folder / "summary.json"):
        summary = output.read_json_record(folder / "summary.json", "summary")
        status = DAMAGED_SUMMARY if summary is None else summary.get("status")
    return {"folder": folder, "cfg": cfg, "t": data[:, 0], "spike": data[:, 1],
            "bubble": data[:, 2], "times": sorted(times),
            "solver": (summary or {}).get("solver", "rti-taichi"), "status": status}


# the status of a side whose summary.json exists but cannot be read
DAMAGED_SUMMARY = "(damaged)"


def interface_of(side: dict, t: float):
    from ..analysis.interface import load_or_extract

    return load_or_extract(side["folder"], t, side["cfg"])


def case_differences(a, b) -> list[str]:
    """The case keys whose values differ (case.layout aside: an SPH detail)."""
    from ..config import flatten

    fa, fb = flatten(a.to_dict()["case"]), flatten(b.to_dict()["case"])
    return sorted(k for k in set(fa) | set(fb)
                  if k != "layout" and fa.get(k) != fb.get(k))


# ===================================================================== numbers
def _series(t, y, grid):
    ok = np.isfinite(y)
    if ok.sum() < 1:
        return np.full(len(grid), np.nan)
    return np.interp(grid, t[ok], y[ok], left=np.nan, right=np.nan)


def tip_differences(a: dict, b: dict) -> dict:
    """Both folders' tips on their common output times and the differences (a - b)."""
    lo, hi = max(a["t"][0], b["t"][0]), min(a["t"][-1], b["t"][-1])
    grid = np.union1d(a["t"], b["t"])
    grid = grid[(grid >= lo - 1e-12) & (grid <= hi + 1e-12)]
    out = {"t_star": grid}
    for key in ("spike", "bubble"):
        ya, yb = _series(a["t"], a[key], grid), _series(b["t"], b[key], grid)
        d = ya - yb
        absd = np.where(np.isfinite(d), np.abs(d), -np.inf)
        run_max = np.maximum.accumulate(absd) if len(absd) else absd
        out[f"run_{key}"], out[f"peer_{key}"], out[f"d_{key}"] = ya, yb, d
        out[f"max_d_{key}_upto"] = np.where(np.isfinite(run_max), run_max, np.nan)
    return out


def _upto(tips: dict, key: str, t: float) -> float:
    sel = tips["t_star"] <= t + 1e-9
    vals = tips[f"max_d_{key}_upto"][sel]
    return float(vals[-1]) if vals.size else math.nan


def _status_words(status) -> str:
    if status is None:
        return "no summary.json (killed, or still running?)"
    if status == DAMAGED_SUMMARY:
        return "its summary.json is damaged (not a summary this program wrote)"
    return f"its summary.json says {status!r}, not 'completed'"


def compare(run_dir, peer_dir, columns: int = AREA_COLUMNS) -> dict:
    """Every number of the comparison (see the module docstring); units m and m^2."""
    from ..analysis.interface import tips as contour_tips

    a, b = load_folder(run_dir, "run folder"), load_folder(peer_dir, "peer folder")
    # a run or a peer stopped early (or killed: no summary.json) still compares over the
    # time both cover, but the reader must know that one side is cut short
    warnings = [f"{side['folder']}: {_status_words(side['status'])}; it ends at t* = "
                f"{side['t'][-1]:g}" for side in (a, b) if side["status"] != "completed"]
    tips = tip_differences(a, b)
    if not len(tips["t_star"]):
        raise DataError(f"{run_dir} (t* {a['t'][0]:g}..{a['t'][-1]:g}) and {peer_dir} "
                        f"(t* {b['t'][0]:g}..{b['t'][-1]:g}) share no time")
    common = [t for t in a["times"] if any(abs(t - u) <= TIME_MATCH for u in b["times"])]
    snaps, shown = [], {}
    for t in common:
        la = interface_of(a, t)
        lb = interface_of(b, min(b["times"], key=lambda u: abs(u - t)))
        if la is None or lb is None:
            continue
        # an interface file with no line (a header only) has no area to measure against
        area = area_between(la, lb, a["cfg"].case.width, columns) if la and lb else math.nan
        (sa, ba), (sb, bb) = contour_tips(la), contour_tips(lb)
        snaps.append({"t_star": t, "area": area,
                      "run_spike_contour": sa, "peer_spike_contour": sb,
                      "d_spike_contour": sa - sb, "run_bubble_contour": ba,
                      "peer_bubble_contour": bb, "d_bubble_contour": ba - bb,
                      "max_d_spike_upto": _upto(tips, "spike", t),
                      "max_d_bubble_upto": _upto(tips, "bubble", t)})
        shown[t] = (la, lb)

    def peak(key):
        v = np.abs(tips[f"d_{key}"])
        if not np.isfinite(v).any():
            return math.nan, math.nan
        k = int(np.nanargmax(v))
        return float(v[k]), float(tips["t_star"][k])

    (ms, ts), (mb, tb) = peak("spike"), peak("bubble")
    kinds = {a["cfg"].case.kind, b["cfg"].case.kind}
    note = ""
    if kinds != {"rti"} and b["solver"] != a["solver"]:
        # the particle tips (lowest heavy, highest light particle) are the instability's
        # spike and bubble; for a drop or a layer at rest the highest light particle is
        # by the lid, where a grid solver's highest point of the 0.5 level is the drop's
        # top: not the same point, so only the contour tips are compared
        note = (f"case kind {'/'.join(sorted(kinds))}: the two solvers' diagnostics tips "
                f"are different points; compare the interface (_if) tips")
        ms = ts = mb = tb = math.nan
        for snap in snaps:
            snap["max_d_spike_upto"] = snap["max_d_bubble_upto"] = math.nan
    return {
        "note": note, "warnings": warnings,
        "run": str(a["folder"]), "peer": str(b["folder"]),
        "run_solver": a["solver"], "peer_solver": b["solver"],
        "case": a["cfg"].name, "width_m": a["cfg"].case.width,
        "height_m": a["cfg"].case.height,
        "case_differences": case_differences(a["cfg"], b["cfg"]),
        "t_star_range": [float(tips["t_star"][0]), float(tips["t_star"][-1])],
        "max_d_spike": ms, "max_d_spike_at": ts, "max_d_bubble": mb, "max_d_bubble_at": tb,
        "tips": {k: np.asarray(v).tolist() for k, v in tips.items()},
        "snapshots": snaps,
        "definitions": {
            "d": "run minus peer (m), tips interpolated linearly in time onto common t*",
            "tips": "each folder's diagnostics.csv: rti-taichi runs the lowest heavy / "
                    "highest light particle centre; peer gerris the lowest / highest "
                    "point of the 0.5 level of the volume fraction",
            "contour tips": "lowest / highest point of each folder's interface polylines",
            "area": "symmetric difference of the two heavy regions (m^2), from the "
                    f"polylines' crossings of {columns} vertical lines",
        },
        "_interfaces": shown, "_sides": (a, b),
    }


def table(result: dict) -> str:
    """The comparison as a text table: a row per common snapshot time."""
    head = (f"{'t*':>7} {'max|dspike|<=t':>15} {'max|dbubble|<=t':>16} "
            f"{'dspike_if':>10} {'dbubble_if':>11} {'area':>9}")
    lines = [f"# {result['run']}  vs  {result['peer']}  ({result['case']}; m, m^2; "
             f"d = run - peer; _if: interface tips)", head]
    for s in result["snapshots"]:
        lines.append(f"{s['t_star']:7.3f} {s['max_d_spike_upto']:15.4f} "
                     f"{s['max_d_bubble_upto']:16.4f} {s['d_spike_contour']:10.4f} "
                     f"{s['d_bubble_contour']:11.4f} {s['area']:9.5f}")
    if result.get("note"):
        lines.append(result["note"])
        return "\n".join(lines)
    lines.append(f"largest |d spike| {result['max_d_spike']:.4f} m at t* "
                 f"{result['max_d_spike_at']:g}; largest |d bubble| "
                 f"{result['max_d_bubble']:.4f} m at t* {result['max_d_bubble_at']:g} "
                 f"(t* {result['t_star_range'][0]:g}..{result['t_star_range'][1]:g})")
    return "\n".join(lines)


def figure(result: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tips = result["tips"]
    a, b = result["_sides"]
    labels = (f"{a['folder'].name} ({a['solver']})", f"{b['folder'].name} ({b['solver']})")
    W, H = result["width_m"], result["height_m"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 5.2),
                                   gridspec_kw={"width_ratios": [1.6, 1]})
    try:
        t = np.asarray(tips["t_star"])
        for key, colour in (("spike", "tab:blue"), ("bubble", "tab:red")):
            ax1.plot(t, tips[f"run_{key}"], "-", color=colour, label=f"{key}: {labels[0]}")
            ax1.plot(t, tips[f"peer_{key}"], "--", color=colour, label=f"{key}: {labels[1]}")
        ax1.set_xlabel("$t^*$")
        ax1.set_ylabel("tip height y (m)")
        ax1.legend(fontsize=8)
        ax1.grid(alpha=0.3)
        times = sorted(result["_interfaces"])
        if len(times) > MAX_SHOWN:
            pick = np.unique(np.round(np.linspace(0, len(times) - 1, MAX_SHOWN)).astype(int))
            times = [times[k] for k in pick]
        cmap = plt.get_cmap("viridis")
        for k, tt in enumerate(times):
            la, lb = result["_interfaces"][tt]
            c = cmap(k / max(len(times) - 1, 1))
            for n, seg in enumerate(la):
                ax2.plot(seg[:, 0], seg[:, 1], "-", color=c, lw=1.2,
                         label=f"t* {tt:g}" if n == 0 else None)
            for seg in lb:
                ax2.plot(seg[:, 0], seg[:, 1], "--", color=c, lw=1.0)
        ax2.plot([0, W, W, 0, 0], [0, 0, H, H, 0], "k-", lw=0.8)
        ax2.set_aspect("equal")
        ax2.set_xlim(-0.02 * W, 1.02 * W)
        ax2.set_ylim(-0.02 * H, 1.02 * H)
        ax2.set_title("interfaces: solid run, dashed peer", fontsize=9)
        if times:
            ax2.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"{result['case']}: {labels[0]} vs {labels[1]}", fontsize=10)
        fig.tight_layout()
        return output.save_figure(fig, path, dpi=120)
    finally:
        plt.close(fig)


# =========================================================================== CLI
def add_compare_parser(sub) -> None:
    from .cli import output_option
    p = sub.add_parser("compare", help="tips and interfaces of two run folders side by "
                       "side (e.g. a run and its peer gerris)",
                       description="The largest tip differences up to each t*, the area "
                       "between the interfaces at each common snapshot time: a table, "
                       "compare.png and compare.json.")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("peer_dir", metavar="PEER_DIR")
    output_option(p, "output folder (default renders/compare/<run>_vs_<peer>)")


def cmd_compare(args) -> int:
    from ..io.runfolder import refuse_dangerous, write_marker

    result = compare(args.run_dir, args.peer_dir)
    a, b = result["_sides"]
    folder = Path(args.output) if args.output else \
        Path("renders") / "compare" / f"{a['folder'].name}_vs_{b['folder'].name}"
    from ..io.runfolder import expand_user

    folder = expand_user(folder)
    refuse_dangerous(folder.absolute(), "output folder")
    if os.path.lexists(folder) and not folder.is_dir():
        what = "a broken symlink" if not folder.exists() else "not a folder"
        raise DataError(f"output folder {folder} exists and is {what}; choose another -o")
    for note in result["warnings"]:
        print(f"rti-taichi: warning: {note}", file=sys.stderr)
    if result["case_differences"]:
        print(f"rti-taichi: warning: the two folders' cases differ in "
              f"{', '.join('case.' + k for k in result['case_differences'][:6])}",
              file=sys.stderr)
    if not folder.exists():
        # a new folder is this program's (marked): the next compare replaces its files
        folder.mkdir(parents=True)
        write_marker(folder, kind="compare")
    png = figure(result, folder / "compare.png")     # (the files first: a closed pipe
    js = output.write_json(folder / "compare.json",   # on stdout must not lose them)
                           {k: v for k, v in result.items() if not k.startswith("_")})
    print(table(result))
    print(f"wrote {png} and {js}")
    return 0
