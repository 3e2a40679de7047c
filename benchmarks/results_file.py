"""Where the benchmark scripts keep what they measured (one naming rule for all).

    benchmarks/results/<date>_<part>[_<part>...].json

``<date>`` is the local time the script names its file (``YYYY-MM-DD_HHMMSS``); the
parts are the script's kind and the user's ``--label``, empty ones left out.  A script
imports it as a sibling module (``benchmarks/`` is not a package): ``sys.path`` holds
the script's folder when it runs as ``python benchmarks/NAME.py``.
"""
from __future__ import annotations

import datetime
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def stamp() -> str:
    """Now, as the results' file names begin (``2026-12-22_154417``)."""
    return datetime.datetime.now().strftime("%Y-%m-%d_%H%M%S")


def result_path(*parts: str, when: str | None = None) -> Path:
    """benchmarks/results/<when>_<parts>.json, ``when`` default now (:func:`stamp`)."""
    return RESULTS / ("_".join([when or stamp(), *[p for p in parts if p]]) + ".json")
