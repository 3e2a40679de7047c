"""The README's tables against the grid solver Gerris, from runs (the "Interface pair
density" table, and the benchmark at 100x200 and 200x400 against Gerris at 64 and 128
cells per H).

    python benchmarks/gerris_tables.py [--work DIR] [--label NAME] [--skip-200]

Runs, each one process after the other (an existing completed folder of the same member
under ``--work`` is reused; after a change to the solver use a new ``--work``):

* R60, R100, R200: ``rti-taichi run benchmark --no-render --set resolution.nx=N``;
* R60s, R100s: the same with ``solver.pair_density=step``;
* G6, G7: ``rti-taichi peer gerris benchmark --level 6 | 7`` (Debian: gerris).

then :func:`rti_taichi.app.compare.compare` of each run with each Gerris level, and
prints and writes (benchmarks/results/<date>_gerris_tables[_NAME].json) per pair: the
largest |tip difference| of the diagnostics (lowest heavy / highest light particle
against the lowest / highest point of Gerris' 0.5 level) over t* <= 4, |d| at t* = 5,
and the area between the two interfaces at t* = 4 (H = 1 m: metres are H).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path, stamp as now_stamp  # noqa: E402  (not a package)
RUNS = {"R60": ["--set", "resolution.nx=60"],
        "R60s": ["--set", "resolution.nx=60", "--set", "solver.pair_density=step"],
        "R100": ["--set", "resolution.nx=100"],
        "R100s": ["--set", "resolution.nx=100", "--set", "solver.pair_density=step"],
        "R200": ["--set", "resolution.nx=200"]}
PEERS = {"G6": 6, "G7": 7}
PAIRS = [("R60", "G7"), ("R60s", "G7"), ("R100", "G6"), ("R100", "G7"), ("R100s", "G7"),
         ("R200", "G6"), ("R200", "G7"), ("G6", "G7")]


def _completed(folder: Path) -> bool:
    try:
        return json.loads((folder / "summary.json").read_text())["status"] == "completed"
    except (OSError, ValueError, KeyError):
        return False


def _run(cmd: list[str]) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def _upto(tips: dict, key: str, t_max: float) -> float:
    vals = [abs(d) for t, d in zip(tips["t_star"], tips[f"d_{key}"]) if t <= t_max + 1e-9]
    return max(vals) if vals else float("nan")


def _at(tips: dict, key: str, t: float) -> float:
    k = min(range(len(tips["t_star"])), key=lambda i: abs(tips["t_star"][i] - t))
    return abs(tips[f"d_{key}"][k]) if abs(tips["t_star"][k] - t) < 1e-6 else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/rti_gerris_tables")
    ap.add_argument("--label", default="")
    ap.add_argument("--skip-200", action="store_true", help="leave out R200 (7 min)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    py = [sys.executable, "-m", "rti_taichi"]
    runs = {k: v for k, v in RUNS.items() if not (args.skip_200 and k == "R200")}
    for name, sets in runs.items():
        if not _completed(work / name):
            _run(py + ["run", "benchmark", "--no-render", "--quiet", "-o", str(work / name),
                       "--overwrite", *sets])
    for name, level in PEERS.items():
        if not _completed(work / name):
            _run(py + ["peer", "gerris", "benchmark", "--level", str(level), "--output",
                       str(work / name), "--overwrite", "--quiet"])
    from rti_taichi.app.compare import compare

    rows = []
    for run, peer in PAIRS:
        if run not in runs and run not in PEERS:
            continue
        r = compare(work / run, work / peer)
        area4 = [s["area"] for s in r["snapshots"] if abs(s["t_star"] - 4.0) < 1e-6]
        row = {"run": run, "peer": peer,
               "max_d_spike_upto4": _upto(r["tips"], "spike", 4.0),
               "max_d_bubble_upto4": _upto(r["tips"], "bubble", 4.0),
               "d_spike_t5": _at(r["tips"], "spike", 5.0),
               "d_bubble_t5": _at(r["tips"], "bubble", 5.0),
               "area_t4": area4[0] if area4 else float("nan")}
        rows.append(row)
        print(f"{run:6s} vs {peer}: spike {row['max_d_spike_upto4']:.4f}, bubble "
              f"{row['max_d_bubble_upto4']:.4f} (t* <= 4); at t* = 5 {row['d_spike_t5']:.4f}, "
              f"{row['d_bubble_t5']:.4f}; area at t* = 4 {row['area_t4']:.3f}", flush=True)
    commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "?"
    stamp = now_stamp()
    out = result_path("gerris_tables", args.label, when=stamp)
    out.write_text(json.dumps({
        "date": stamp, "commit": commit,
        "what": "the README's Gerris tables: compare RUN PEER (max |d| of the diagnostics "
                "tips over t* <= 4, |d| at t* = 5, area between the interfaces at t* = 4; "
                "H = 1 m, so m = H)",
        "commands": {k: "rti-taichi run benchmark --no-render " + " ".join(v[1::2])
                     for k, v in runs.items()}
        | {k: f"rti-taichi peer gerris benchmark --level {v}" for k, v in PEERS.items()},
        "rows": rows}, indent=1, allow_nan=True) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
