"""How far the interface tips move when the time step grows (issue 16: "fewer steps").

A script, not a test:

    python benchmarks/step_tips.py --resolutions 100,200 --cfl 0.4,0.6,0.8,1.0 \
        [--variant KEY=VALUE[,KEY=VALUE...] ...] [--set KEY=VALUE ...] [--work DIR]
        [--t-end 4] [--label NAME]

Runs the default case (the seed paper's benchmark) at each resolution and CFL number
(``python -m rti_taichi run --no-render``: frames do not change the solution) and each
``--variant`` (more keys on top of the last CFL number, e.g. ``solver.viscous_coeff=0.4``);
``--set`` applies to every member.  From each run folder it reads the convergence study's
measure: the interface tips, the lowest and highest point of the 0.5 contour of the
smoothed colour (:func:`rti_taichi.analysis.interface.tips`), at every whole t* up to
``--t-end``.  Prints, per resolution, each member's steps, the limits that set them and the
largest tip change against the first CFL number of the list (the reference), in units of H
(the box width), and writes benchmarks/results/<date>_step_tips[_NAME].json.

A run folder under ``--work`` that holds a completed run of the same configuration is
reused (the sweeps' rule: :func:`rti_taichi.app.sweep.members.member_state`), so a study
can be extended without re-running what it has; one of another configuration is never
replaced.  The rule compares configurations, not code: after a change to the solver, use a
new ``--work``.

Criterion of issue 16 (item 3): every tip within 0.003 H of the reference at every t* <= 4.
A change at the rounding level already moves the t* = 4 spike by about 0.004 H (benchmarks/HISTORY.md,
"Fewer steps"), so t* = 4 is reported but read with that in mind.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_file import result_path  # noqa: E402  (benchmarks/ is not a package)
CRITERION_H = 0.003     # issue 16, item 3 (H = 1 m in the benchmark)


def run_folder(work: Path, nx: int, member: list[str]) -> Path:
    """``r<nx>_<keys>``: the member's keys (and ``--set``'s), e.g. r100_cfl1_viscous_coeff0.4."""
    tag = "_".join(k.replace("solver.", "").replace("=", "") for k in member)
    return work / f"r{nx}_{tag}"


def ensure_run(folder: Path, nx: int, t_end: float, keys: list[str]) -> dict:
    """Run one member, or reuse its folder by the sweeps' rule
    (:func:`rti_taichi.app.sweep.members.member_state`): a completed run of the same
    configuration (up to cosmetic keys) is reused, an interrupted one resumed; a folder
    holding a run of another configuration is never replaced (SystemExit naming the
    difference).  Returns the run's summary.json."""
    from rti_taichi.app.sweep.members import member_state
    from rti_taichi.config import load_config

    overrides = [f"resolution.nx={nx}", f"time.t_end={t_end}", *keys]
    state, why = member_state(folder, load_config(None, overrides).to_dict())
    if state == "conflict":
        raise SystemExit(f"{folder}: {why}")
    if state != "done":
        cmd = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "--no-render"]
        if state == "resume":
            cmd += ["--resume", str(folder)]
        else:
            cmd += ["-o", str(folder)] + [a for o in overrides for a in ("--set", o)]
            if folder.exists():     # (a run of this configuration that did not finish)
                cmd.append("--overwrite")
        print(f"  running nx={nx} {' '.join(keys)} ({why})", flush=True)
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(f"run {folder} failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return json.loads((folder / "summary.json").read_text())


def interface_tips(folder: Path, t_end: float) -> dict:
    """{t*: [spike, bubble] in H} at every whole t* in [1, t_end]."""
    from rti_taichi.analysis import interface
    from rti_taichi.config import load_config

    cfg = load_config(folder / "config.yaml")
    out = {}
    for t in range(1, int(t_end + 1e-9) + 1):
        lines = interface.load_or_extract(folder, float(t), cfg)
        if not lines:
            raise SystemExit(f"{folder}: no interface at t* = {t} (no snapshot there?)")
        out[f"{t:g}"] = [v / cfg.case.width for v in interface.tips(lines)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", default="100,200")
    ap.add_argument("--cfl", default="0.4,0.6,0.8,1.0",
                    help="comma list; the first is the reference")
    ap.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE[,...]",
                    help="a member with these keys on top of the last CFL number")
    ap.add_argument("--t-end", type=float, default=4.0)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--work", type=Path, default=Path("step_tips_runs"))
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    nxs = [int(v) for v in args.resolutions.split(",")]
    cfls = [float(v) for v in args.cfl.split(",")]
    members = [[f"solver.cfl={c:g}"] for c in cfls]
    members += [members[-1] + v.split(",") for v in args.variant]
    args.work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    result = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "t_end": args.t_end,
              "sets": args.sets, "criterion_H": CRITERION_H, "load_average": load,
              "reference_cfl": cfls[0], "runs": []}
    for nx in nxs:
        rows = []
        for member in members:
            folder = run_folder(args.work, nx, member + args.sets)
            t0 = time.perf_counter()
            s = ensure_run(folder, nx, args.t_end, member + args.sets)
            rows.append({"nx": nx, "member": member, "steps": s.get("steps"),
                         "dt_limits": s.get("dt_limits"), "wall_s": s.get("wall_s"),
                         "ppe_iterations_mean": s.get("ppe_iterations_mean"),
                         "tips": interface_tips(folder, args.t_end), "folder": str(folder),
                         "this_call_s": round(time.perf_counter() - t0, 1)})
        ref = rows[0]["tips"]
        print(f"nx={nx} (reference cfl {cfls[0]:g}): the largest change of the interface tips "
              f"(spike, bubble), in H")
        for r in rows:
            diffs = {t: max(abs(a - b) for a, b in zip(r["tips"][t], ref[t])) for t in ref}
            r["max_change_H"] = diffs
            r["within_criterion"] = max(
                (v for t, v in diffs.items() if float(t) <= 4), default=0.0) < CRITERION_H
            lims = ", ".join(f"{k} {v}" for k, v in (r["dt_limits"] or {}).items())
            print(f"  {' '.join(k.replace('solver.', '') for k in r['member'])}: steps "
                  f"{r['steps']} ({lims}); change at t* "
                  + " ".join(f"{t}: {v:.4f}" for t, v in diffs.items())
                  + f"; within {CRITERION_H} H at t* <= 4: {r['within_criterion']}")
        result["runs"] += rows
    path = result_path("step_tips", args.label)
    path.write_text(json.dumps(result, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
