"""CG iterations of one PPE with three finest levels of the V-cycle (issue 16).

    python benchmarks/ppe_finest.py [--nx 100] [--t-star 3]

Runs the default case (the seed paper's benchmark) to t* (default 3), then catches the
PPE of the next step and solves it from the run's initial guess, to the run's tolerance,
with the run's hierarchy (built up to ``amg_rebuild_every`` steps before) and:

* ``stale``: its own finest level, the proxy of the matrix it was built from (the
  previous release's V-cycle);
* ``current``: this step's proxy as the finest level (``VCycle.with_finest``, the run's);
* ``fresh``: a hierarchy built for this step's matrix (the floor: a rebuild every step).

Then times the setup on this step's matrix: the run's (linalg.amg.smoothed_aggregation on
the Taichi proxy) against pyamg's smoothed_aggregation_solver on the NumPy proxy.

Prints the iterations and the steps since the hierarchy was built.  A script, not a test:
the counts are a property of the state, not a bound.
"""
from __future__ import annotations

import argparse


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=100)
    ap.add_argument("--t-star", type=float, default=3.0)
    args = ap.parse_args(argv)

    from rti_taichi.sph.runtime import init_taichi
    init_taichi()
    from rti_taichi.config import load_config
    from rti_taichi.isph import pressure
    from rti_taichi.isph.solver import Simulation
    from rti_taichi.linalg.amg import VCycle, build_hierarchy
    from rti_taichi.linalg.krylov import pcg

    sim = Simulation(load_config(overrides=[f"resolution.nx={args.nx}"]))
    t_stop = args.t_star * sim.d.time_unit
    while sim.t < t_stop - 1e-12:
        sim.step(t_stop)
    caught = {}

    def catch(a, b, x0, m, tol, maxiter, residuals=None):
        caught.update(a=a.copy(), b=b.copy(), x0=x0.copy(), m=m, tol=tol, maxiter=maxiter,
                      proxy=m.levels[0][0].copy())   # this step's proxy: the finest level
        return pcg(a, b, x0, m, tol, maxiter, residuals)

    pressure.pcg = catch
    try:
        sim.step(t_stop + 1.0)
    finally:
        pressure.pcg = pcg
    ppe = sim.ppe
    fresh_matrix = caught["a"].copy()
    fresh_matrix.sort_indices()
    finest = {"stale": VCycle(ppe.hierarchy), "current": caught["m"],
              "fresh": VCycle(build_hierarchy(fresh_matrix))}
    print(f"{args.nx}x{2 * args.nx} at t* = {sim.t_star:.3f}, hierarchy built "
          f"{ppe.steps_since_build} steps before, tolerance {caught['tol']:g}")
    for name, m in finest.items():
        residuals: list[float] = []
        _, info = pcg(caught["a"], caught["b"], caught["x0"], m, caught["tol"],
                      caught["maxiter"], residuals)
        print(f"  {name:8s} {len(residuals) - 1:3d} CG iterations (info {info})")
    setup_times(caught["proxy"], fresh_matrix, caught)


def setup_times(proxy, matrix, caught, repeats: int = 10) -> None:
    """The hierarchy's setup, timed on this step's matrix (median of ``repeats``), and
    the CG iterations of each hierarchy with this step's proxy as the finest level:
    the run's (linalg.amg.smoothed_aggregation on the Taichi proxy), and pyamg's
    smoothed_aggregation_solver on the NumPy proxy (linalg.amg.sparsified), which the
    release before 2026-12-21 built."""
    import statistics
    import time

    import pyamg

    from rti_taichi.linalg.amg import (MAX_COARSE, SMOOTHERS, SPARSIFY_TOL, VCycle,
                                       smoothed_aggregation, sparsified)
    from rti_taichi.linalg.krylov import pcg

    def pyamgs():
        return pyamg.smoothed_aggregation_solver(sparsified(matrix, SPARSIFY_TOL),
                                                 symmetry="symmetric",
                                                 max_coarse=MAX_COARSE, **SMOOTHERS)

    print("  setup, median of", repeats, "(ms), and CG iterations with that hierarchy:")
    for name, build in (("ours", lambda: smoothed_aggregation(proxy)),
                        ("pyamg's + NumPy proxy", pyamgs)):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            h = build()
            times.append(1e3 * (time.perf_counter() - t0))
        residuals: list[float] = []
        pcg(caught["a"], caught["b"], caught["x0"], VCycle(h).with_finest(proxy),
            caught["tol"], caught["maxiter"], residuals)
        print(f"    {name:22s} {statistics.median(times):6.1f} ms, "
              f"{len(residuals) - 1} iterations")


if __name__ == "__main__":
    main()
