"""Speed benchmark of the seed paper's RTI benchmark (Re 420, ratio 1.8) to t* = 5.

A script, not a test:  python benchmarks/bench.py --resolutions 60,100 [--t-end 5]
The 3-D benchmark (issue 17):
    python benchmarks/bench.py --case rti3d_benchmark --resolutions 32,48 --t-end 4

Each resolution runs as its own process (`python -m rti_taichi run`, frames every 0.05
t* and the video included, as a user would run it), so peak memory and start-up are per
run.  Prints a table and writes benchmarks/results/<date>.json with particles, steps,
mean dt and its limits, wall time, particle-steps/s, the per-phase breakdown, peak RSS,
PPE iterations per step and the threads used.

--peer gerris (issue 16) then runs the grid VOF solver Gerris on the same benchmark
(benchmarks/peers/gerris/V_L6.gfs, or --gerris-input FILE), after the rti-taichi runs and
never at the same time, and prints the wall-time ratios (process to process, and
rti-taichi's loop alone), the load average around each run and the largest spike-tip
difference over t* = 1..4; the JSON keeps both solvers' results (see peer_gerris.py).
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import peer_gerris  # noqa: E402  (benchmarks/ is not a package)
from results_file import result_path  # noqa: E402


def spike_tips(diagnostics: Path) -> dict:
    """y_spike (m above the bottom wall) at t* = 1..4 from a run's diagnostics.csv."""
    with open(diagnostics, newline="") as f:
        series = [(float(r["t_star"]), float(r["y_spike"])) for r in csv.DictReader(f)]
    return peer_gerris.tips_at(series)


def run_case(nx: int, t_end: float, render: bool, extra: list[str],
             case: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"bench_{nx}"
        cmd = [sys.executable, "-m", "rti_taichi", "run", *([case] if case else []),
               "--quiet", "-o", str(out),
               "--set", f"resolution.nx={nx}", "--set", f"time.t_end={t_end}"]
        if not render:
            cmd.append("--no-render")
        for e in extra:
            cmd += ["--set", e]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall_total = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        load_after = os.getloadavg()
        if res.returncode != 0:
            raise SystemExit(f"run nx={nx} failed ({res.returncode}):\n{res.stderr[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        tips = spike_tips(out / "diagnostics.csv")  # before the folder goes
    timers = summary["timers_s"]
    steps = summary["steps_this_session"]
    return {
        "nx": nx, "case": case or "default", "particles": summary["n_particles"],
        "grid": "x".join(str(c) for c in summary["grid"]), "steps": steps,
        "mean_dt_star": summary["mean_dt_star"], "dt_limits": summary["dt_limits"],
        "wall_loop_s": summary["wall_s"], "wall_process_s": round(wall_total, 2),
        "startup_s": summary["startup_s"],
        "particle_steps_per_s": summary["particle_steps_per_s"],
        "ppe_iterations_per_step": round(summary["ppe_iterations_mean"], 2),
        "phases_s": timers,
        "phase_share": {k: round(v / summary["wall_s"], 4) for k, v in timers.items()},
        "peak_rss_mb": round(after.ru_maxrss / 1024, 1),
        "cpu_s": round((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), 2),
        "status": summary["status"],
        "load_before": [round(v, 2) for v in load_before],
        "load_after": [round(v, 2) for v in load_after],
        "spike_tip_y": tips,
    }


def startup_time() -> float:
    """Import + ti.init + kernel compilation (offline cache warm) + first step."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "--no-render", "-o",
               str(Path(tmp) / "s"), "--set", "time.t_end=0.05", "--set", "resolution.nx=20"]
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        return time.perf_counter() - t0


def print_peer(rows: list[dict], g: dict) -> None:
    """Gerris's run and its comparison with each rti-taichi run."""
    print(f"peer Gerris ({g['version'] or 'version unknown'}), "
          f"`{g.get('command', g['executable'])}` serial, run after the rti-taichi runs:")
    if g["status"] != "ok":
        print(f"  Gerris failed: {g['error']}")
        return
    lb, la = g["load_before"][0], g["load_after"][0]
    cells = (f", cells mean {g['cells_mean']} max {g['cells_max']}"
             if "cells_mean" in g else "")
    print(f"  Gerris wall {g['wall_process_s']:.1f} s (process; CPU in time steps "
          f"{g.get('timestep_cpu_s', float('nan')):.1f} s), steps {g.get('steps', '?')}"
          f"{cells}, RSS {g['peak_rss_mb']:.0f} MB, load {lb:.2f} -> {la:.2f}")
    for r in rows:
        d, at = peer_gerris.max_tip_difference(r["spike_tip_y"], g["spike_tip_y"])
        tip = f"{d:.3f} H (t* {at})" if d is not None else "n/a"
        print(f"  nx={r['nx']}: rti-taichi/Gerris wall {r['wall_process_s']:.1f}/"
              f"{g['wall_process_s']:.1f} s = {r['wall_process_s'] / g['wall_process_s']:.2f}"
              f" (loop only {r['wall_loop_s']:.1f}/{g['wall_process_s']:.1f} s = "
              f"{r['wall_loop_s'] / g['wall_process_s']:.2f}); load {r['load_before'][0]:.2f}"
              f" -> {r['load_after'][0]:.2f}; max |y_spike diff| t* 1-4: {tip}")
    def fmt(tips: dict) -> str:
        return " ".join("-" if v is None else f"{v:.3f}" for v in tips.values())

    print(f"  y_spike at t* {' '.join(g['spike_tip_y'])}: Gerris {fmt(g['spike_tip_y'])}; "
          + "; ".join(f"nx={r['nx']} {fmt(r['spike_tip_y'])}" for r in rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", default="60,100", help="comma list of nx (60,100,200)")
    ap.add_argument("--t-end", type=float, default=5.0)
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--set", dest="extra", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--label", default="")
    ap.add_argument("--case", default=None, metavar="NAME|FILE",
                    help="a packaged case or case file (default: the default case)")
    ap.add_argument("--peer", choices=["gerris"], default=None,
                    help="also run this solver on the benchmark, after the rti-taichi runs")
    ap.add_argument("--gerris-input", type=Path, default=peer_gerris.DEFAULT_INPUT,
                    metavar="FILE", help="Gerris input for --peer gerris "
                    "(default benchmarks/peers/gerris/V_L6.gfs)")
    args = ap.parse_args()
    gerris = None
    if args.peer == "gerris":
        gerris = peer_gerris.find_gerris()  # says so in one line if it is not installed
        if gerris and not args.gerris_input.is_file():
            raise SystemExit(f"--gerris-input {args.gerris_input}: no such file")
    startup_time()  # warm the offline cache
    startup = startup_time()
    rows = [run_case(int(n), args.t_end, not args.no_render, args.extra, args.case)
            for n in args.resolutions.split(",")]
    peer = None
    if gerris:  # after the rti-taichi runs, never at the same time
        peer = peer_gerris.run_gerris(gerris, args.gerris_input, t_end=args.t_end)
    load = os.getloadavg()
    threads = os.environ.get("RTI_TAICHI_THREADS") or str(os.cpu_count())
    print(f"start-up (import, ti.init, warm-cache compile, one output step): {startup:.2f} s")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; threads {threads}")
    head = (f"{'grid':>11} {'particles':>9} {'steps':>6} {'dt*':>8} {'wall s':>7} "
            f"{'p-steps/s':>10} {'PPE it':>6} {'RSS MB':>7}  phases (share of wall)")
    print(head)
    for r in rows:
        share = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["phase_share"].items() if v >= 0.005)
        print(f"{r['grid']:>11} {r['particles']:>9} {r['steps']:>6} "
              f"{r['mean_dt_star']:>8.2e} {r['wall_loop_s']:>7.1f} "
              f"{r['particle_steps_per_s']:>10.3g} {r['ppe_iterations_per_step']:>6.1f} "
              f"{r['peak_rss_mb']:>7.0f}  {share}")
    if peer:
        print_peer(rows, peer)
    result = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "label": args.label,
              "load_average": load, "threads": threads, "startup_s": round(startup, 2),
              "t_end": args.t_end, "render": not args.no_render, "extra": args.extra,
              "case": args.case or "default",
              "runs": rows, "peer": peer}
    path = result_path(args.label)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
