"""The Python API's speed when NumPy was imported first (linalg/blas.py).

    python benchmarks/api_blas_threads.py [--nx 100] [--rounds 2]

Runs the default case to t* = 5 through ``rti_taichi.run`` (frames on) in a fresh Python
for each of: NumPy imported before rti_taichi, with the run's one-BLAS-thread cap
(``numpy_first``) and with the cap switched off (``numpy_first_uncapped``, the previous
release's behaviour), and rti_taichi imported first (``rti_first``); the variants
interleaved, ``--rounds`` times.  OPENBLAS_NUM_THREADS and its kin are removed from the
children's environment, as in a user's shell.  Prints wall and CPU seconds per run and
writes benchmarks/results/<date>_api_blas_threads.json.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path  # noqa: E402  (benchmarks/ is not a package)

CHILD = '''
import json, sys, time, contextlib
variant, nx, folder = sys.argv[1], int(sys.argv[2]), sys.argv[3]
if variant.startswith("numpy_first"):
    import numpy
import rti_taichi
if variant == "numpy_first_uncapped":
    import rti_taichi.app.runner as runner
    runner.one_blas_thread = contextlib.nullcontext
t0 = time.perf_counter()
r = rti_taichi.run(None, folder, {"resolution.nx": nx, "time.t_end": 5.0})
print(json.dumps({"variant": variant, "wall_s": round(time.perf_counter() - t0, 2),
                  "loop_s": r.summary["wall_s"], "cpu_s": round(time.process_time(), 1),
                  "steps": r.summary["steps"], "status": r.status}))
'''
VARIANTS = ("numpy_first", "numpy_first_uncapped", "rti_first")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for v in VARIANTS:
                load = os.getloadavg()[0]
                res = subprocess.run([sys.executable, "-c", CHILD, v, str(args.nx),
                                      str(Path(tmp) / f"{v}_{k}")], env=env,
                                     capture_output=True, text=True, check=True)
                row = json.loads(res.stdout.strip().splitlines()[-1])
                row.update(round=k, load_before=round(load, 2))
                runs.append(row)
                print(f"round {k} {v:22s} wall {row['wall_s']:6.1f} s  CPU {row['cpu_s']:6.1f} s"
                      f"  steps {row['steps']}  load {load:.2f}", flush=True)
    out = result_path("api_blas_threads")
    out.write_text(json.dumps({"date": _dt.datetime.now().isoformat(timespec="seconds"),
                               "nx": args.nx, "runs": runs}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
