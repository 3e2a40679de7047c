"""Where the start-up goes, in the process: bench.py's start-up command run with timers
around Taichi's kernel front end (materialize: the Python AST transform, and within it
the source snippets of its error messages) and around each kernel's first launch (the
offline cache's LLVM IR compiled to machine code), per kernel, and a timeline of the
run: ``import taichi``, the other imports, ``ti.init``, the particle state built, the
first output (t = 0), the first step, main's return.

    python benchmarks/startup_profile.py [--tree DIR ...] [--rounds 2] [--frames] [--label L]

Each tree (default: this checkout) is imported through PYTHONPATH from an empty folder,
after one warm-up run; with several trees the runs alternate.  The run goes through the
console script's entry (``console_main``: its exit included in the process time);
``--frames`` renders frames (the renderer's kernels are compiled at the first one).  The
timers wrap Taichi 1.7's private methods (taichi.lang.kernel_impl.Kernel.materialize and
.launch_kernel, taichi.lang.ast.ast_transformer_utils.ASTTransformerContext.get_pos_info):
a tool for measuring, not part of the package.  Prints a table per run; writes
benchmarks/results/<date>_<label>.json.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path  # noqa: E402  (benchmarks/ is not a package)

CHILD = r"""
import atexit, json, sys, time
T0 = time.perf_counter()
OUT, RUN, FRAMES = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
marks = []
def mark(name):
    marks.append([name, round(time.perf_counter() - T0, 4)])
import rti_taichi     # first, as the console script imports it: before Taichi
import taichi
mark("import taichi")
import taichi.lang.kernel_impl as ki
import taichi.lang.ast.ast_transformer_utils as au
acc = {"materialize_s": 0.0, "snippets_s": 0.0, "first_launch_s": 0.0}
kernels = {}
seen = set()
m0, l0, p0 = ki.Kernel.materialize, ki.Kernel.launch_kernel, au.ASTTransformerContext.get_pos_info

def materialize(self, *a, **k):
    t = time.perf_counter()
    try:
        return m0(self, *a, **k)
    finally:
        dt = time.perf_counter() - t
        acc["materialize_s"] += dt
        kernels.setdefault(self.func.__qualname__, [0.0, 0.0, 0])[0] += dt

def launch(self, t_kernel, *a, **k):
    t = time.perf_counter()
    try:
        return l0(self, t_kernel, *a, **k)
    finally:
        if id(t_kernel) not in seen:
            seen.add(id(t_kernel))
            dt = time.perf_counter() - t
            acc["first_launch_s"] += dt
            e = kernels.setdefault(self.func.__qualname__, [0.0, 0.0, 0])
            e[1] += dt
            e[2] += 1

def pos_info(self, node):
    t = time.perf_counter()
    try:
        return p0(self, node)
    finally:
        acc["snippets_s"] += time.perf_counter() - t

ki.Kernel.materialize, ki.Kernel.launch_kernel = materialize, launch
au.ASTTransformerContext.get_pos_info = pos_info

import rti_taichi.app.cli, rti_taichi.app.runner, rti_taichi.isph.solver as so
import rti_taichi.sph.runtime as rt
mark("the other imports")
init0 = rt.init_taichi
def init(*a, **k):
    started = rt._initialised
    r = init0(*a, **k)
    if not started:       # (the renderer calls it again: idempotent)
        mark("ti.init")
    return r
rt.init_taichi = init
sim_init0, step0 = so.Simulation.__init__, so.Simulation.step
def sim_init(self, *a, **k):
    sim_init0(self, *a, **k)
    mark("particle state built")
def step(self, *a, **k):
    if self.step_count == 0:
        mark("first output (t = 0)")
    r = step0(self, *a, **k)
    if self.step_count == 1:
        mark("first step")
    return r
so.Simulation.__init__, so.Simulation.step = sim_init, step

def report():
    acc["in_process_s"] = time.perf_counter() - T0
    acc["timeline"] = marks
    acc["kernels"] = {k: {"front_end_s": round(v[0], 4), "first_launch_s": round(v[1], 4),
                          "instances": v[2]} for k, v in kernels.items()}
    with open(OUT, "w") as f:
        json.dump(acc, f)

atexit.register(report)
sys.argv = ["rti-taichi", "run", "--quiet", *([] if FRAMES else ["--no-render"]), "-o", RUN,
            "--set", "time.t_end=0.05", "--set", "resolution.nx=20"]
from rti_taichi.app import cli
main0 = cli.main
def main():
    try:
        return main0()
    finally:
        mark("main returned")
cli.main = main
if hasattr(cli, "console_main"):
    cli.console_main()
sys.exit(main())      # (a tree from before the console script's own exit)
"""


def one(tree: Path, frames: bool = False) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "profile.json"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", CHILD, str(out), str(Path(tmp) / "run"),
                        "1" if frames else "0"],
                       env=env, cwd=tmp, capture_output=True, check=True)
        wall = time.perf_counter() - t0
        data = json.loads(out.read_text())
    data["process_s"] = wall
    return data


def show(name: str, d: dict, top: int = 12) -> None:
    print(f"{name}: process {d['process_s']:.2f} s; front end {d['materialize_s']:.3f} s "
          f"(source snippets {d['snippets_s']:.3f} s); first launches "
          f"{d['first_launch_s']:.3f} s, {len(d['kernels'])} kernels")
    last = 0.0
    for what, t in d.get("timeline", []):
        print(f"    {t:6.3f} s  {what:24s} (+{t - last:.3f} s)")
        last = t
    rows = sorted(d["kernels"].items(),
                  key=lambda kv: -(kv[1]["front_end_s"] + kv[1]["first_launch_s"]))
    for k, v in rows[:top]:
        print(f"    {k:42s} front end {1e3 * v['front_end_s']:6.1f} ms   first launch "
              f"{1e3 * v['first_launch_s']:6.1f} ms   x{v['instances']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, action="append", default=[])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--label", default="startup_profile")
    ap.add_argument("--frames", action="store_true", help="render frames (the renderer's "
                    "kernels compiled at the first)")
    args = ap.parse_args()
    trees = [t.resolve() for t in (args.tree or [HERE.parent])]
    for tree in trees:
        one(tree, args.frames)                      # warm the offline cache
    runs = []
    for r in range(1, args.rounds + 1):
        for tree in (trees if r % 2 else trees[::-1]):
            d = one(tree, args.frames)
            d.update(round=r, tree=str(tree), frames=args.frames)
            show(f"round {r} {tree}", d)
            runs.append(d)
    out = result_path(args.label)
    out.write_text(json.dumps({"date": time.strftime("%Y-%m-%dT%H:%M:%S"),
                               "label": args.label, "runs": runs}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
