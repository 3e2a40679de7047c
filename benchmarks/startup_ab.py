"""Start-up of two checkouts, interleaved: bench.py's start-up command (import, ti.init,
warm-cache compile, one output step), run alternately from each checkout's source tree.

    python benchmarks/startup_ab.py --base /tmp/old --new . --label s14
    python benchmarks/startup_ab.py --base . --new . --base-env TI_SKIP_VERSION_CHECK=OFF

Each checkout is imported through PYTHONPATH (the same venv, the same offline cache);
one warm-up run of each comes first, so that every timed run finds its kernels in the
cache; the order within a round alternates.  ``--base-env`` / ``--new-env KEY=VALUE``
set environment variables for one side (one tree against itself, with and without a
setting).  Prints every run and the means; writes
benchmarks/results/<date>_<label>.json with each tree's commit.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path  # noqa: E402  (benchmarks/ is not a package)
CMD = ["-m", "rti_taichi", "run", "--quiet", "--no-render", "--set", "time.t_end=0.05",
       "--set", "resolution.nx=20"]


def commit(tree: Path) -> str:
    """The tree's HEAD commit, with "+" if it has uncommitted changes ("?" if not git)."""
    try:
        head = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"
    return head + ("+" if dirty else "")


def one(tree: Path, extra_env: dict) -> float:
    """Wall seconds of the start-up command with ``tree`` first on the import path.  It
    runs in an empty folder: ``python -m`` puts the working folder before PYTHONPATH, and
    from a checkout that would import the checkout's package whatever ``tree`` is."""
    env = dict(os.environ, PYTHONPATH=str(tree), **extra_env)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *CMD, "-o", str(Path(tmp) / "s")], env=env,
                       cwd=tmp, capture_output=True, check=True)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="checkout of the reference")
    ap.add_argument("--new", type=Path, required=True, help="checkout of the change")
    ap.add_argument("--base-env", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--new-env", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--label", default="startup_ab")
    args = ap.parse_args()
    trees = {"base": args.base.resolve(), "new": args.new.resolve()}
    envs = {name: dict(kv.split("=", 1) for kv in getattr(args, f"{name}_env"))
            for name in trees}
    for name, tree in trees.items():
        one(tree, envs[name])                       # warm the offline cache
    runs = []
    for r in range(1, args.rounds + 1):
        order = list(trees) if r % 2 else list(trees)[::-1]
        for name in order:
            tree = trees[name]
            load = os.getloadavg()[0]
            wall = one(tree, envs[name])
            runs.append({"round": r, "release": name, "wall_s": round(wall, 3),
                         "load": round(load, 2)})
            print(f"round {r} {name:4s} {wall:6.2f} s  (load {load:.2f})")
    means = {name: statistics.mean(x["wall_s"] for x in runs if x["release"] == name)
             for name in trees}
    print("means: " + ", ".join(f"{k} {v:.2f} s" for k, v in means.items())
          + f"; new/base {means['new'] / means['base']:.3f}")
    out = result_path(args.label)
    out.write_text(json.dumps({
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"), "label": args.label,
        "command": "python " + " ".join(CMD) + " -o DIR",
        "trees": {k: str(v) for k, v in trees.items()},
        "commits": {k: commit(v) for k, v in trees.items()}, "env": envs,
        "runs": runs, "mean_s": {k: round(v, 3) for k, v in means.items()}}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
