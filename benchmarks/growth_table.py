"""The linear-growth numbers of the README's Validation table and section, from runs.

A script, not a test (the fast suite runs the benchmark case at 60x120, the slow suite
the two Bo = 100 cases; this adds 100x200 and the walled boxes):

    python benchmarks/growth_table.py [--resolutions 60,100] [--work DIR] [--label NAME]

For each case -- the seed paper's benchmark (ratio 1.8, Re 420, t* to 2.5) and its
density-ratio study's ratio 2 and 5 (Re 300, Bo 100, t* to 3) -- in the box periodic in x
(where linear theory applies) and with the no-slip side walls (the paper's box), at each
resolution, with a0 = 0.01 H: ``python -m rti_taichi run --no-render``, then the growth
measure of ``rti-taichi analyze`` (:func:`rti_taichi.analysis.growth.measure`) on the
smoothed colour's first mode (the default) and on the heavy-particle sum (the column
the fit read before).  Prints, per run: the fitted rate over the same fit of the exact
curve from rest (periodic: the two-layer solution; walls: the free-slip box's eigenmodes),
the largest gap between the two curves on the window, and the fitted rate over the
normal-mode rate; writes benchmarks/results/<date>_growth_table[_NAME].json.

A completed run folder under ``--work`` of the same configuration is reused; after a
change to the solver use a new ``--work``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path, stamp as now_stamp  # noqa: E402  (not a package)
CASES = {  # name: (packaged case, t_end)
    "benchmark": ("benchmark", 2.5),
    "bo100_r2": ("bo100_r2", 3.0),
    "bo100_r5": ("bo100_r5", 3.0),
}
SIDES = ("periodic", "walls")


def _run(folder: Path, case: str, t_end: float, nx: int, sides: str) -> float:
    """Run into ``folder`` unless it holds a completed run; returns the wall seconds."""
    if (folder / "summary.json").is_file():
        if json.loads((folder / "summary.json").read_text()).get("status") == "completed":
            return 0.0
    cmd = [sys.executable, "-m", "rti_taichi", "run", case, "--quiet", "--no-render",
           "--overwrite", "-o", str(folder), "--set", f"resolution.nx={nx}",
           "--set", "case.interface.amplitude=0.01", "--set", f"time.t_end={t_end}",
           "--set", f"case.sides={sides}"]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"{' '.join(cmd)}\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    return time.perf_counter() - t0


def _measures(folder: Path) -> dict:
    from rti_taichi.analysis import growth
    from rti_taichi.config import load_config
    from rti_taichi.io import output

    cfg = load_config(folder / "config.yaml")
    rows = output.read_csv(folder / "diagnostics.csv")
    out = {}
    for column in (growth.AMPLITUDE_COLUMN, growth.LEGACY_AMPLITUDE_COLUMN):
        # measure reads the colour's column where it is there: without it, the sum's
        only = rows if column == growth.AMPLITUDE_COLUMN else \
            [{k: v for k, v in r.items() if k != growth.AMPLITUDE_COLUMN} for r in rows]
        m = growth.measure(cfg, only)
        out[column] = {k: m[k] for k in ("ratio_to_initial_value", "max_curve_deviation",
                                         "ratio_to_viscous", "n_star", "viscous_star")}
        out[column]["fit_points"] = m["fit"]["points"]
        out[column]["a0_over_width"] = m["fit"].get("a0", math.nan) / cfg.case.width
    return out


def _strict(o):
    """NaN and inf as null: strict JSON."""
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_strict(v) for v in o]
    return None if isinstance(o, float) and not math.isfinite(o) else o


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolutions", default="60,100")
    ap.add_argument("--work", default="/tmp/rti_growth_table")
    ap.add_argument("--label", default="")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    res = [int(r) for r in args.resolutions.split(",")]
    results = []
    for sides in SIDES:
        for name, (case, t_end) in CASES.items():
            for nx in res:
                folder = work / f"{name}_{sides}_{nx}"
                wall = _run(folder, case, t_end, nx, sides)
                m = _measures(folder)
                results.append({"case": name, "sides": sides, "nx": nx, "t_end": t_end,
                                "wall_s": round(wall, 1), "folder": str(folder), **m})
                c, s = m["colour_mode_amplitude"], m["mode_amplitude"]
                print(f"{name:10s} {sides:8s} {nx:4d}x{2 * nx:<4d} colour: "
                      f"{c['ratio_to_initial_value']:.3f} of the exact curve's fit, curves "
                      f"within {100 * c['max_curve_deviation']:.1f} %, "
                      f"{c['ratio_to_viscous']:.3f} of the normal mode | particle sum: "
                      f"{s['ratio_to_initial_value']:.3f}, {100 * s['max_curve_deviation']:.1f} %"
                      f"  ({wall:.0f} s)", flush=True)
    stamp = now_stamp()
    path = result_path("growth_table", args.label, when=stamp)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=HERE).stdout.strip()
    path.write_text(json.dumps(_strict({"date": stamp, "commit": commit,
                                        "load_average": os.getloadavg(), "runs": results}),
                               indent=1, allow_nan=False) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
