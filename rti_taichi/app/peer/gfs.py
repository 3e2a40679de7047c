"""The Gerris input of a case: the translation of a resolved configuration (see the
package docstring)."""

from __future__ import annotations

import math
import signal
from dataclasses import dataclass


from ... import __version__
from ...config import Config, ConfigError
from ...io import output


EXE = "gerris2D"
INSTALL_HINT = "apt-get install -y gerris openmpi-bin"
# Gerris' field output: temporary files of this program (TMP_PREFIX), so that a kill
# at any moment leaves only files that runfolder's clean-up knows to be ours
FIELD_PREFIX = output.TMP_PREFIX + "gerris-T-"
LOG_NAME = "gerris.log"
LEVEL_RANGE = (3, 11)        # below 3 an interface has no room; 11: 2048 cells per box side
MAX_BOXES = 64
REFINE_BAND_CELLS = 8        # the initial band at full level, in finest cells
# Gerris' time step <= DT_COURANT h / sqrt(g W), h the finest cell (time_step_cap):
# 0.01 at level 6, the step of the hand-written benchmark input (issue 16)
DT_COURANT = 0.64
POLL_S = 0.2                 # how often the run's outputs are looked at
DIAG_COLUMNS = ["t_star", "y_spike", "y_bubble", "cells"]
EXIT_FAILED = 1
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


# ============================================================= the translation
@dataclass(frozen=True)
class Boxes:
    """The Gerris boxes tiling the domain: nx x ny unit squares of side ``side`` (m)."""
    nx: int
    ny: int
    side: float

    @property
    def count(self) -> int:
        return self.nx * self.ny

    def index(self, i: int, j: int) -> int:
        """Gerris' number of the box in column i, row j (1-based, row by row)."""
        return j * self.nx + i + 1


def _whole(ratio: float) -> int | None:
    n = round(ratio)
    return int(n) if n >= 1 and abs(ratio - n) <= 1e-9 * max(1.0, ratio) else None


def refuse_3d(cfg: Config) -> None:
    """ConfigError (one line) for a 3-D case: this command writes gerris2D inputs; a 3-D
    translation (gerris3D, GfsBox cubes) is not written."""
    if cfg.case.dim != 2:
        raise ConfigError("case.dim", f"peer gerris writes 2-D inputs only (gerris2D); "
                                      f"this case is {cfg.case.dim}-D")


def box_layout(cfg: Config) -> Boxes:
    """The boxes of the case's domain; ConfigError if unit squares cannot tile it (or the
    case is 3-D: every use of a case starts here or at check_expressible)."""
    refuse_3d(cfg)
    W, H = cfg.case.width, cfg.case.height
    side = min(W, H)
    nx, ny = _whole(W / side), _whole(H / side)
    if nx is None or ny is None:
        raise ConfigError("case.height", f"Gerris tiles the box with squares: height/width "
                          f"({H:g}/{W:g}) or width/height must be a whole number")
    if nx * ny > MAX_BOXES:
        raise ConfigError("case.height", f"{nx * ny} Gerris boxes; at most {MAX_BOXES} "
                          f"(an aspect ratio of {max(nx, ny)} is beyond this command)")
    return Boxes(nx, ny, side)


def default_level(cfg: Config) -> int:
    """The coarsest level whose finest cells are no larger than the particle spacing."""
    boxes = box_layout(cfg)
    per_box = cfg.resolution.nx * boxes.side / cfg.case.width
    return int(min(max(math.ceil(math.log2(per_box) - 1e-9), LEVEL_RANGE[0]),
                   LEVEL_RANGE[1]))


def default_min_level(level: int) -> int:
    return min(level - 1, 5)


def check_expressible(cfg: Config, level: int, min_level: int) -> Boxes:
    """Refuse (ConfigError, one line) what this translation cannot express."""
    c = cfg.case
    refuse_3d(cfg)
    if c.kind not in ("rti", "stratified", "droplet"):
        raise ConfigError("case.kind", f"no Gerris translation for kind {c.kind}")
    lo, hi = LEVEL_RANGE
    if not lo <= level <= hi:
        raise ConfigError("--level", f"must be within {lo}..{hi}, got {level}")
    if not 2 <= min_level <= level:
        raise ConfigError("--min-level", f"must be within 2..level ({level}), got {min_level}")
    return box_layout(cfg)


def scales(cfg: Config, boxes: Boxes) -> dict:
    """Gerris' values of the case (see the module docstring, "Units")."""
    d = cfg.derived()
    tau, s, rho = d.time_unit, boxes.side, d.rho_light
    return {"length_m": s, "time_s": tau, "density": rho,
            "rho_heavy": d.rho_heavy / rho, "rho_light": 1.0,
            "mu_heavy": d.mu_heavy * tau / (rho * s ** 2),
            "mu_light": d.mu_light * tau / (rho * s ** 2),
            "sigma": d.sigma * tau ** 2 / (rho * s ** 3),
            "gravity": d.gravity * tau ** 2 / s}


def _n(v: float) -> str:
    """A number for a Gerris (C) expression: shortest round-trip form, always a float."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"non-finite value {v} in a Gerris input")
    text = repr(v)
    return text if any(ch in text for ch in ".en") else text + "."


def interface_function(cfg: Config, boxes: Boxes) -> str:
    """The Gerris expression positive in the heavy fluid, zero on the initial interface,
    in box units (X = x + 0.5, Y = y + 0.5 are the physical coordinates over s)."""
    c, s = cfg.case, boxes.side
    X, Y = "(x + 0.5)", "(y + 0.5)"
    if c.kind == "rti":
        itf = c.interface
        arg = f"2.*M_PI*{_n(itf.mode * s / c.width)}*{X}"
        sign, trig = ("-", "sin") if itf.shape == "sin" else ("+", "cos")
        return f"{Y} - ({_n(itf.mean / s)} {sign} {_n(itf.amplitude / s)}*{trig}({arg}))"
    if c.kind == "stratified":
        return f"{_n(c.interface.mean / s)} - {Y}"
    # droplet: the heavy drop of radius drop_radius W about the box centre
    r = c.drop_radius * c.width / s
    xc, yc = 0.5 * c.width / s, 0.5 * c.height / s
    return f"{_n(r)} - sqrt(({X} - {_n(xc)})*({X} - {_n(xc)}) + ({Y} - {_n(yc)})*({Y} - {_n(yc)}))"


def output_times(cfg: Config) -> tuple[list[float], list[float]]:
    """(the diagnostics grid 0, every, ..., t_end; the snapshot times), t*."""
    from ..schedule import grid

    return grid(cfg.output.every, cfg.time.t_end), cfg.snapshot_times()


def _on_grid(t: float, every: float) -> bool:
    k = round(t / every)
    return abs(k * every - t) <= 1e-9 * max(1.0, t)


def time_step_cap(cfg: Config, level: int, boxes: Boxes) -> float | None:
    """Gerris' largest time step, in its units (= t*): DT_COURANT finest cells per
    sqrt(g W) (Gerris' own CFL limit is set by the flow's speed, which is near zero while
    the perturbation grows from rest: it would let the step reach output.every), and
    solver.dt_max if that is smaller.  None (Gerris' limits only) with no gravity."""
    caps = [cfg.solver.dt_max] if cfg.solver.dt_max else []
    if cfg.case.gravity > 0:
        # the finest cell (2^-level box units) over sqrt(g W) (W/s in Gerris units)
        caps.append(DT_COURANT * 2.0 ** -level * boxes.side / cfg.case.width)
    return min(caps) if caps else None


def gfs_text(cfg: Config, level: int, min_level: int | None = None) -> str:
    # (~90 lines: most of it is the input file itself, one f-string block per Gerris
    # object in the order Gerris reads them; split up, the file would no longer read
    # as the file it writes)
    """The Gerris input of the case at ``level`` (see the package docstring)."""
    min_level = default_min_level(level) if min_level is None else min_level
    boxes = check_expressible(cfg, level, min_level)
    sc = scales(cfg, boxes)
    c, every = cfg.case, cfg.output.every
    phi = interface_function(cfg, boxes)
    band = REFINE_BAND_CELLS / 2 ** level
    grid_times, snaps = output_times(cfg)
    # events: the grid's times as one periodic event (Gerris lands its steps on them); a
    # snapshot off the grid, and t_end always, as one event each: Gerris adds up the
    # period, and a last time that comes out above t_end (6 x 0.05 > 0.3) never fires.
    # Each event writes files of its own name (%ld: the step number): Gerris keeps an
    # event's file open until that event's next one, so two events must never share a
    # name, and a file is complete once its event has begun the next (see _convert).
    extra = sorted({t for t in snaps if not _on_grid(t, every)} | {grid_times[-1]})
    fmt = "{ format = text variables = T }"
    time_line = f"Time {{ end = {_n(cfg.time.t_end)}"
    dt_cap = time_step_cap(cfg, level, boxes)
    if dt_cap is not None:
        time_line += f" dtmax = {_n(dt_cap)}"
    body = [
        time_line + " }",
        f"Refine (fabs({phi}) < {_n(band)} ? {level} : {min_level})",
        "VariableTracerVOFHeight T",
        "VariableFiltered T1 T 1",
        f"PhysicalParams {{ alpha = 1./(T1*{_n(sc['rho_heavy'])} + (1. - T1)*"
        f"{_n(sc['rho_light'])}) }}",
    ]
    if sc["mu_heavy"] > 0 or sc["mu_light"] > 0:
        body.append(f"SourceViscosity (T1*{_n(sc['mu_heavy'])} + (1. - T1)*"
                    f"{_n(sc['mu_light'])})")
    if sc["sigma"] > 0:
        body += ["VariableCurvature K T", f"SourceTension T {_n(sc['sigma'])} K"]
    if sc["gravity"] > 0:
        body.append(f"Source V {_n(-sc['gravity'])}")
    body += [
        f"InitFraction T ({phi})",
        f"AdaptGradient {{ istep = 1 }} {{ cmax = 1e-3 maxlevel = {level} "
        f"minlevel = {min_level} }} T",
        f"AdaptVorticity {{ istep = 1 }} {{ cmax = 1e-2 maxlevel = {level} "
        f"minlevel = {min_level} }}",
        "OutputTime { istep = 10 } stderr",
        "OutputProjectionStats { istep = 10 } stderr",
        "OutputTiming { start = end } stderr",
        f"OutputSimulation {{ step = {_n(every)} }} {FIELD_PREFIX}g%ld.txt {fmt}",
    ]
    body += [f"OutputSimulation {{ start = {_n(t)} }} {FIELD_PREFIX}s{k}-%ld.txt {fmt}"
             for k, t in enumerate(extra)]

    walls = c.sides == "walls"
    box_lines = []
    for j in range(boxes.ny):
        for i in range(boxes.nx):
            sides = []
            if walls and i == 0:
                sides.append("left = Boundary { BcDirichlet V 0 }")
            if walls and i == boxes.nx - 1:
                sides.append("right = Boundary { BcDirichlet V 0 }")
            if j == 0:
                sides.append("bottom = Boundary { BcDirichlet U 0 }")
            if j == boxes.ny - 1:
                sides.append("top = Boundary { BcDirichlet U 0 }")
            box_lines += ["GfsBox {"] + [f"  {x}" for x in sides] + ["}"]
    edges = []
    for j in range(boxes.ny):
        for i in range(boxes.nx):
            k = boxes.index(i, j)
            if i + 1 < boxes.nx:
                edges.append(f"{k} {boxes.index(i + 1, j)} right")
            elif not walls:
                edges.append(f"{k} {boxes.index(0, j)} right")      # periodic left/right
            if j + 1 < boxes.ny:
                edges.append(f"{k} {boxes.index(i, j + 1)} top")

    d = cfg.derived()
    head = [
        f"# Gerris 2D input generated by rti-taichi {__version__} (peer gerris) from the "
        f"configuration {cfg.name}; regenerate rather than edit.",
        f"# case {c.kind}: box {c.width:g} x {c.height:g} m = {boxes.nx} x {boxes.ny} Gerris "
        f"boxes of side s = {boxes.side:g} m, sides {c.sides}, no-slip bottom and top",
        f"# units: length s, time sqrt(W/g) = {sc['time_s']:.6g} s (Gerris t = t*), density "
        f"rho_light = {sc['density']:g} kg/m^3; x = (X + 0.5) s, y = (Y + 0.5) s",
        f"# T = volume fraction of the heavy fluid; rho_heavy/rho_light = "
        f"{d.rho_heavy / d.rho_light:.6g}; mu_heavy = {d.mu_heavy:.6g}, mu_light = "
        f"{d.mu_light:.6g} Pa s; sigma = {d.sigma:.6g} N/m; g = {d.gravity:g} m/s^2",
        f"# level {level} at the interface, {min_level} elsewhere; T of the leaf cells "
        f"every {every:g} t*, at the snapshot times and at t_end to {FIELD_PREFIX}*",
    ]
    sim = [f"{boxes.count} {len(edges)} GfsSimulation GfsBox GfsGEdge {{}} {{"]
    sim += [f"  {line}" for line in body] + ["}"]
    return "\n".join(head + sim + box_lines + edges) + "\n"


