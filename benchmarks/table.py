"""The README's scaling table from bench.py result files: cost per particle-step and
where the time goes, one row per run.

    python benchmarks/table.py benchmarks/results/A.json [B.json ...]

Prints a Markdown table: grid, particles, steps, loop wall time, microseconds per
particle-step (loop wall time / (particles x steps)), peak RSS, and each phase's share
of the loop (the phase timers of summary.json), with the file and the load it ran at.
"""
from __future__ import annotations

import json
from pathlib import Path

PHASES = ("krylov", "ppe_assembly", "amg_setup", "forces", "neighbours", "correction",
          "render", "output")


def rows(paths: list[str]) -> list[str]:
    out = ["| grid | particles | steps | loop s | µs per particle-step | peak RSS MB | "
           + " | ".join(PHASES) + " | file (load) |",
           "|" + "---|" * (7 + len(PHASES))]
    for p in paths:
        d = json.loads(Path(p).read_text())
        for r in d["runs"]:
            cost = 1e6 * r["wall_loop_s"] / (r["particles"] * r["steps"])
            share = [f"{100 * r['phase_share'].get(k, 0.0):.0f} %" for k in PHASES]
            out.append(f"| {r['nx']}×{2 * r['nx']} | {r['particles']} | {r['steps']} | "
                       f"{r['wall_loop_s']:.1f} | {cost:.2f} | {r['peak_rss_mb']:.0f} | "
                       + " | ".join(share)
                       + f" | `{Path(p).name}` ({d['load_average'][0]:.1f}) |")
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", metavar="RESULT.json",
                    help="bench.py result files (benchmarks/results/)")
    print("\n".join(rows(ap.parse_args().results)))
