"""Validation studies: ``rti-taichi study convergence | density-ratio | bond | he1999``.

Each study is a small set of runs (its *members*) executed by the sweep machinery
(:func:`rti_taichi.app.sweep.execute`: one ``rti-taichi run`` process per member, a local
pool of ``--workers`` processes, default 1, since each run already uses several Taichi
threads; members already complete are skipped on a re-run, interrupted ones resumed),
then post-processed into the study folder (default ``renders/studies/<study>/``)::

    report.md          parameter table, member table (status, wall time), the figures
                       (relative links), measured numbers next to theory
    study.json         every number of report.md, machine-readable (strict JSON: null
                       where a number could not be computed)
    *.png, *.csv       the study's figures and tables
    <member>/          one ordinary run folder per member (config.yaml, diagnostics.csv,
                       snapshots/, interface_t<T>.csv, ...)
    logs/, sweep.csv, sweep.png, sweep.yaml, base.yaml   (from the sweep machinery)

Modules: :mod:`.protocol` (what a study is, how it runs and writes its report),
:mod:`.members` (reading a member's outputs; its growth numbers come from
:func:`rti_taichi.analysis.growth.measure`, as ``analyze`` and the sweep table),
:mod:`.report` (shared report text), :mod:`.plotting` (shared figure helpers),
:mod:`.peer` (``--peer gerris``: the grid solution of the case in the figures and tables),
:mod:`.command` (the command line), and one module per study: :mod:`.convergence`,
:mod:`.density_ratio`, :mod:`.bond`, :mod:`.he1999` (each documents its members and
outputs).
"""
from .command import STUDIES, add_study_parser, cmd_study
from .convergence import observed_order
from .density_ratio import stage_times
from .he1999 import HE_TOLERANCE, HE_TOLERANCE_STRICT
from .members import MemberData, crossings_at_x, growth
from .protocol import DEFAULT_ROOT, Study, StudyError, StudyRun, config_path, whole_times

__all__ = ["DEFAULT_ROOT", "HE_TOLERANCE", "HE_TOLERANCE_STRICT", "STUDIES", "MemberData",
           "Study", "StudyError", "StudyRun", "add_study_parser", "cmd_study", "config_path",
           "crossings_at_x", "growth", "observed_order", "stage_times", "whole_times"]
