"""How far a change of the code moves the default run: this tree against a git revision.

A script, not a test:

    python benchmarks/release_diff.py --base REV [--nx 60] [--t-end 4] [--label NAME]

Exports ``REV`` of this repository (``git archive``) into a temporary folder, runs the
default case (the seed paper's benchmark) with ``python -m rti_taichi run --no-render``
from that folder and from this tree, one after the other, and compares the two
``diagnostics.csv``: the largest change of the particle tips (``y_spike``, ``y_bubble``, in
H, the box width) up to each whole t* and at it, and ``div_error`` at t* = 0.5 and at the end, with the
steps and the mean CG iterations of each run.  Frames do not change the solution, so they
are off.  Writes benchmarks/results/<date>_release_diff[_NAME].json.

The README quotes what a numerics change moved with this script's output (the wall
condition of 2026-12-22 against 403ffe5).
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from results_file import result_path  # noqa: E402  (benchmarks/ is not a package)


def run_default(tree: Path, out: Path, nx: int, t_end: float) -> dict:
    """Run the default case with the package of ``tree``; returns its summary.json."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "rti_taichi", "run", "--no-render", "--quiet", "-o", str(out),
           "--set", f"resolution.nx={nx}", "--set", f"time.t_end={t_end}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env=env, check=True)
    summary = json.loads((out / "summary.json").read_text())
    summary["wall_s_measured"] = round(time.perf_counter() - t0, 2)
    return summary


def read_rows(folder: Path) -> list[dict]:
    """diagnostics.csv's rows, numbers as floats (a cell that is not a number, such as
    the limit that set the step, or empty, as its text)."""
    def value(v: str):
        try:
            return float(v)
        except ValueError:
            return v

    with open(folder / "diagnostics.csv", newline="") as f:
        return [{k: value(v) for k, v in r.items()} for r in csv.DictReader(f)]


def compare(base: list[dict], new: list[dict], t_end: float, width: float) -> dict:
    """Largest |tip change| / width over t* <= T and at T, for every whole T <= t_end, and
    div_error at t* = 0.5 and at the end."""
    by_t = {round(r["t_star"], 9): r for r in base}
    pairs = [(by_t[round(r["t_star"], 9)], r) for r in new if round(r["t_star"], 9) in by_t]
    if len(pairs) != len(new) or len(pairs) != len(base):
        raise SystemExit(f"the two runs have different output times ({len(base)} against "
                         f"{len(new)} rows)")
    out = {}
    for k in range(1, int(t_end + 1e-9) + 1):
        upto = [(b, n) for b, n in pairs if b["t_star"] <= k + 1e-9]
        at = [(b, n) for b, n in upto if abs(b["t_star"] - k) < 1e-9]
        if not at:   # both runs ended before t* = k (stopped at the wall)
            break
        d = {}
        for col in ("y_spike", "y_bubble"):
            d[f"{col}_max_upto"] = max(abs(n[col] - b[col]) for b, n in upto) / width
            d[f"{col}_at"] = max(abs(n[col] - b[col]) for b, n in at) / width
        out[str(k)] = d
    half = [(b, n) for b, n in pairs if abs(b["t_star"] - 0.5) < 1e-9]
    div = {}
    if half:
        div["t0.5"] = {"base": half[0][0]["div_error"], "new": half[0][1]["div_error"]}
    div["end"] = {"base": pairs[-1][0]["div_error"], "new": pairs[-1][1]["div_error"]}
    return {"tips_H": out, "div_error": div}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the git revision to compare against")
    ap.add_argument("--nx", type=int, default=60)
    ap.add_argument("--t-end", type=float, default=4.0)
    ap.add_argument("--label", default="")
    args = ap.parse_args(argv)
    rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    head = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="release_diff_") as tmp:
        tmp = Path(tmp)
        archive = tmp / "base.tar"
        subprocess.run(["git", "archive", "-o", str(archive), rev], cwd=ROOT, check=True)
        base_tree = tmp / "base"
        with tarfile.open(archive) as tf:
            tf.extractall(base_tree, filter="data")
        runs = {}
        for name, tree in (("base", base_tree), ("new", ROOT)):
            print(f"{name}: {tree} ...", flush=True)
            runs[name] = run_default(tree, tmp / f"run_{name}", args.nx, args.t_end)
            runs[name]["rows"] = read_rows(tmp / f"run_{name}")
        sys.path.insert(0, str(ROOT))
        from rti_taichi.config import load_config
        width = load_config(None, [f"resolution.nx={args.nx}"]).case.width
        result = compare(runs["base"]["rows"], runs["new"]["rows"], args.t_end, width)
    for name in ("base", "new"):
        s = runs[name]
        result[name] = {k: s.get(k) for k in ("steps", "ppe_iterations_mean", "status",
                                              "wall_s_measured")}
    result.update(base_rev=rev, new_rev=head, nx=args.nx, t_end=args.t_end,
                  command=" ".join(["python", "benchmarks/release_diff.py", *sys.argv[1:]]),
                  date=_dt.datetime.now().isoformat(timespec="seconds"),
                  load_average=list(os.getloadavg()))
    print(f"{rev} -> {head}, {args.nx}x{2 * args.nx}, largest |tip change| in H (the box "
          f"width, {width:g} m):")
    for k, d in result["tips_H"].items():
        print(f"  t* <= {k}: spike {d['y_spike_max_upto']:.4f} bubble {d['y_bubble_max_upto']:.4f}"
              f"   at t* = {k}: spike {d['y_spike_at']:.4f} bubble {d['y_bubble_at']:.4f}")
    for k, v in result["div_error"].items():
        print(f"  div_error at {k}: {v['base']:.4g} -> {v['new']:.4g}")
    for name in ("base", "new"):
        print(f"  {name}: {result[name]}")
    path = result_path("release_diff", args.label)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
