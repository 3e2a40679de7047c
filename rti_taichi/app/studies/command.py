"""``rti-taichi study NAME``: one subcommand per study, each with the shared options
(:func:`.protocol.add_common_arguments`) and its own, run by :func:`.protocol.execute`."""
from __future__ import annotations

import sys

from ...config import ConfigError
from . import bond, convergence, density_ratio, he1999
from .protocol import StudyError, add_common_arguments, execute

# every study, in the order of ``rti-taichi study --help``
STUDIES = {s.name: s for s in (convergence.STUDY, density_ratio.STUDY, bond.STUDY,
                               he1999.STUDY)}


def add_study_parser(sub) -> None:
    p = sub.add_parser("study", help="validation studies: " + ", ".join(STUDIES)
                       + " (runs + report.md)",
                       description="Run a validation study's members in parallel (sweep "
                       "machinery; completed members are skipped on a re-run) and write "
                       "its figures, tables and report.md.")
    ssub = p.add_subparsers(dest="study", required=True, parser_class=type(p))
    for study in STUDIES.values():
        s = ssub.add_parser(study.name, help=study.summary)
        study.add_arguments(s)
        add_common_arguments(s, study)


def cmd_study(args) -> int:
    study = STUDIES.get(args.study)
    if study is None:
        return _error(f"unknown study {args.study!r}")
    try:
        return execute(study, args)
    except (StudyError, ConfigError) as exc:
        return _error(str(exc))


def _error(msg: str) -> int:
    print(f"rti-taichi: error: {msg}", file=sys.stderr)
    return 2
