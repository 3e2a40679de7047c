"""Reading a study member's outputs: diagnostics, summary, tips, interfaces, growth.

Shared by the studies; the numbers come from the run folder (diagnostics.csv,
summary.json, snapshots, interface_t<T>.csv) and, for the growth rate, from
:func:`rti_taichi.analysis.growth.measure` -- the same fit and theory as ``rti-taichi
analyze`` and the sweep table.
"""
from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...analysis import interface
from ...config import Config
from ...config.names import time_label
from ...io import output
from .protocol import StudyRun

COMPLETE = ("completed", "stopped_at_wall")
# how the runs extract their interface (interface_t<T>.csv): the contour level of the
# smoothed colour and the refinement of its grid (spacing dx / GRID_REFINE)
_EXTRACT = inspect.signature(interface.extract).parameters
CONTOUR_LEVEL = _EXTRACT["level"].default
GRID_REFINE = _EXTRACT["refine"].default


@dataclass
class MemberData:
    name: str
    run_dir: Path
    cfg: Config
    rows: list
    summary: dict
    wall_s: float

    @property
    def status(self) -> str:
        return self.summary.get("status", "missing") if self.summary else "missing"

    @property
    def blocked(self) -> bool:
        """Its folder holds a run of another configuration: nothing in it is this
        member's (its snapshots, interfaces and frames included)."""
        return self.status == "conflict"

    def column(self, key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in self.rows]) if self.rows else np.zeros(0)

    def amplitude(self) -> np.ndarray:
        """The interface mode the growth fit reads (analysis.growth.amplitude_column)."""
        from ...analysis.growth import amplitude_column

        column = amplitude_column(self.rows)
        return self.column(column) if column else np.full(len(self.rows), np.nan)

    def row_at(self, t: float) -> dict | None:
        for r in self.rows:
            if abs(float(r["t_star"]) - t) < 1e-6:
                return r
        return None


def _read_json(path) -> dict:
    """A JSON record (summary.json, logs/NAME.json), or {} if absent or unreadable (a
    member without a summary has the status "missing")."""
    return output.read_json_record(path) or {}


def member_data(st: StudyRun, m) -> MemberData:
    """The member's outputs; a folder holding a run of another configuration (the study
    was re-run with other options: the sweep machinery leaves it alone) gives none."""
    from ..sweep import member_state

    rd = m.run_dir
    state, why = member_state(rd, st.configs[m.name].to_dict())
    if state == "conflict":
        return MemberData(m.name, rd, st.configs[m.name], [],
                          {"status": "conflict", "reason": why}, math.nan)
    rows = (output.read_csv(rd / "diagnostics.csv", required=("t_star",))
            if (rd / "diagnostics.csv").is_file() else [])      # DataError if damaged
    summary = _read_json(rd / "summary.json")
    rec = _read_json(st.folder / "logs" / f"{m.name}.json")
    wall = rec.get("wall_s")
    if not isinstance(wall, (int, float)):
        wall = float(summary.get("wall_s", math.nan)) + float(summary.get("startup_s", 0.0))
    return MemberData(m.name, rd, st.configs[m.name], rows, summary, float(wall))


def all_members(st: StudyRun) -> list[MemberData]:
    return [member_data(st, m) for m in st.members]


def members_json(st: StudyRun, data: list[MemberData]) -> list[dict]:
    """The members' records for study.json."""
    return [{"name": md.name, "run_dir": md.run_dir.name, "source": st.sources.get(md.name, ""),
             "status": md.status, "n_particles": md.cfg.derived().n_particles,
             "t_star_end": md.summary.get("t_star_end"), "steps": md.summary.get("steps"),
             "wall_s": md.wall_s} for md in data]


# ============================================================ tips and interfaces
def particle_tips(md: MemberData, t: float) -> tuple[float, float]:
    """(y_spike, y_bubble) of the particles at t*: the diagnostics row, else the snapshot."""
    if md.blocked:
        return math.nan, math.nan
    r = md.row_at(t)
    if r is not None:
        return float(r["y_spike"]), float(r["y_bubble"])
    snap = md.run_dir / "snapshots" / f"snapshot_t{time_label(t)}.npz"
    if snap.is_file():
        from ...isph.diagnostics import tips, vertical
        z = output.load_npz(snap, keys=("y", "phase"), what="snapshot")
        return tips(vertical(z), z["phase"])
    return math.nan, math.nan


def interface_at(md: MemberData, t: float):
    if md.blocked:
        return None
    return interface.load_or_extract(md.run_dir, t, md.cfg)


def crossings_at_x(lines, x0: float) -> np.ndarray:
    """y where the polylines cross the vertical line x = x0 (linear interpolation)."""
    ys = []
    for seg in lines or []:
        xa, xb, ya, yb = seg[:-1, 0], seg[1:, 0], seg[:-1, 1], seg[1:, 1]
        cross = ((xa - x0) * (xb - x0) <= 0) & (xa != xb)
        s = (x0 - xa[cross]) / (xb[cross] - xa[cross])
        ys.append(ya[cross] + s * (yb[cross] - ya[cross]))
        on = (xa == x0) & (xb == x0)
        ys.append(ya[on])
        ys.append(yb[on])
    return np.concatenate(ys) if ys else np.zeros(0)


def centreline_tips(lines, x_spike: float, x_bubble: float) -> tuple[float, float]:
    """The tips of He et al.'s table on an interface: (the lowest crossing of x = x_spike,
    the highest of x = x_bubble), NaN where there is none (no interface: both)."""
    cs, cb = crossings_at_x(lines, x_spike), crossings_at_x(lines, x_bubble)
    return (float(cs.min()) if cs.size else math.nan,
            float(cb.max()) if cb.size else math.nan)


def tip_abscissae(cfg: Config) -> tuple[float, float]:
    """x of the spike (lowest initial interface) and of the bubble (highest)."""
    from ...isph.cases import interface_height

    xs = np.linspace(0.0, cfg.case.width, 2001)
    yi = interface_height(cfg, xs)
    return float(xs[np.argmin(yi)]), float(xs[np.argmax(yi)])


# ============================================================ growth
def growth(md: MemberData) -> dict:
    """Every growth number of the member (:func:`rti_taichi.analysis.growth.measure`: the
    fit of ``colour_mode_amplitude``, the linear theory, the comparison with the exact curve
    from rest), 1/s and per unit t* (``*_star``), plus ``points``, ``a0`` and the fit
    window in t* (``t_window_star``)."""
    from ...analysis.growth import measure

    m = measure(md.cfg, md.rows)
    fit, unit = m["fit"], m["time_unit"]
    return dict(m, points=fit["points"], a0=fit["a0"],
                t_window_star=[w / unit for w in fit["t_window"]])


def growth_columns(g: dict) -> dict:
    """The growth columns of a study's results.csv / study.json row."""
    return {"n_star_measured": g["n_star"], "n_star_viscous": g["viscous_star"],
            "n_star_inviscid": g["inviscid_star"], "ratio_to_viscous": g["ratio_to_viscous"],
            "ratio_to_initial_value": g["ratio_to_initial_value"],
            "initial_value_over_viscous": g["initial_value_over_viscous"],
            "fit_points": g["points"], "fit_error": g["fit_why"]}
