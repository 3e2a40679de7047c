"""Parameter sweeps: a grid of runs, run in parallel locally or on a dask cluster.

A sweep file (``configs/sweeps/*.yaml``)::

    name: density_bond            # optional; default: the file's stem
    base_config: ../r1.yaml       # optional: a case file (relative to this file, or to the cwd)
    base:                         # optional: a config mapping, merged over base_config
      resolution: {nx: 60}
      output: {dir: renders/sweeps/density_bond}   # the sweep's folder
    grid:                         # dotted keys (as --set) -> lists: the Cartesian product
      case.density_ratio: [2, 5, 10, 100]
      case.bond: [50, 100]
    members:                      # optional: irregular extra members (override mappings)
      - {case.density_ratio: 3, case.bond: 200}

Sweep folder (``output.dir`` of the base, or ``renders/<sweep name>``)::

    sweep.yaml, base.yaml     the sweep file as given; the resolved base configuration
    <member>/                 one ordinary run folder per member, named from its overrides
                              (e.g. ``density_ratio=5_bond=100``)
    logs/<member>.log         the member's stdout + stderr; logs/<member>.json its record
    sweep.csv                 one row per member (rewritten as each member finishes)
    sweep.png                 amplitude vs t* per member; growth rate vs a swept parameter

sweep.csv columns: ``name``; one column per swept key (the member's value); ``status``
(completed | stopped_at_wall | diverged | interrupted | failed | pending); ``error`` (one
line); ``returncode``; ``wall_s`` (wall time of the member's process); ``steps``,
``t_star_end``, ``n_particles`` (from summary.json); ``a0``, ``growth_measured`` [1/s],
``growth_fit_points``, ``growth_fit`` (the method, or why there is no rate), from
:func:`rti_taichi.analysis.growth.measure` (the package's one growth fit, as ``analyze``);
``growth_viscous``, ``growth_inviscid`` [1/s] (linear theory,
:func:`rti_taichi.analysis.growth.theory_rates`); the same three per unit t*
(``*_star``); ``y_spike_t<T>``, ``y_bubble_t<T>`` [m] at each snapshot time T (from the
snapshot files); ``run_dir`` (relative to the sweep folder).

Every member is one ``python -m rti_taichi run`` process (one Taichi runtime per run) with
``RTI_TAICHI_THREADS`` set so the runs in parallel do not oversubscribe the cores.  A member
whose folder holds a completed run (summary.json status ``completed`` or ``stopped_at_wall``)
of the same configuration is skipped; one with checkpoints but no finished summary (a
crash, an interrupt) is resumed; an incomplete one (diverged, failed) is run again.  A
folder holding a run of *another* configuration (the sweep file was edited since) is never
deleted: that member is reported failed, with the keys that differ.

Errors that would fail every member (a malformed sweep file, an unknown *grid* key, an
invalid base) stop the sweep before anything runs: one line, exit code 2.  Errors of one
member (a bad value in the grid, a bad override in ``members:``) only fail that member,
reported in the table with the run's own one-line error message.

Modules: :mod:`.members` (the file, its members, a member folder's state), :mod:`.run`
(one member's process, the local and dask engines, :func:`execute`), :mod:`.table`
(sweep.csv, sweep.png).
"""

from .members import (RESERVED, RESUMABLE, SUCCESS, SWEEP_KEYS, Member, Sweep, SweepError,
                      config_differences, config_name, load_sweep, member_name, member_state)
from .run import available_cores, execute, run_dask, run_local, run_member
from .table import FIXED_COLUMNS, MemberInfo, member_growth, member_row, write_plot, write_table

__all__ = ["FIXED_COLUMNS", "RESERVED", "RESUMABLE", "SUCCESS", "SWEEP_KEYS", "Member",
           "MemberInfo", "Sweep", "SweepError", "available_cores", "config_differences",
           "config_name", "execute", "load_sweep", "member_growth", "member_name",
           "member_row", "member_state", "run_dask", "run_local", "run_member",
           "write_plot", "write_table"]
