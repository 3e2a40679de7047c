"""Reading Gerris: its field dumps, the interface at the 0.5 level of the volume
fraction, its timing summary and version (see the package docstring)."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import numpy as np

from ...config import Config
from ...io import output
from .gfs import Boxes


# ================================================================ reading Gerris
def parse_field(text: str, path="field") -> tuple[float, dict[str, np.ndarray]]:
    """(t, {column: values}) of one Gerris text output (``OutputSimulation { format =
    text }``: a header ``# 1:x 2:y 3:z 4:T <t>``, then a row per leaf cell: its centre
    in box coordinates and its values, %g).
    DataError for a file that is not one, or is cut short."""
    first, _, rest = text.partition("\n")
    head = first.split()
    if len(head) < 3 or head[0] != "#" or not head[1].startswith("1:"):
        raise output.DataError(f"{path}: not a Gerris text output (header {first[:60]!r})")
    try:
        t = float(head[-1])
        names = [h.split(":", 1)[1] for h in head[1:-1]]
    except (ValueError, IndexError):
        raise output.DataError(f"{path}: not a Gerris text output (header {first[:60]!r})") \
            from None
    values = np.array(rest.split(), dtype=np.float64) if rest.strip() else np.zeros(0)
    if values.size % len(names) or not rest.endswith("\n"):
        raise output.DataError(f"{path}: truncated ({values.size} values, "
                               f"{len(names)} columns)")
    table = values.reshape(-1, len(names))
    return t, {n: table[:, k] for k, n in enumerate(names)}


def leaf_levels(x: np.ndarray, y: np.ndarray, level: int, path="field") -> np.ndarray:
    """The level of each leaf from its centre (box coordinates, the boxes' corner at
    -0.5): a cell of level l <= L has its centre at (2i + 1) 2^(L-l) half-cells of level
    L from the corner, so the number of factors 2 in that whole number is L - l, and it
    must be the same for x and y.  Gerris prints 6 digits: far below a half-cell.
    (Gerris' own ``ftt_cell_level`` as a VariableFunction is no help: a cell made by
    coarsening keeps the mean of its children's values.)"""
    def halves(c):
        u = (c + 0.5) * 2.0 ** (level + 1)
        k = np.rint(u).astype(np.int64)
        if np.any(np.abs(u - k) > 0.25) or np.any(k < 1):
            raise output.DataError(f"{path}: cell centres finer than level {level}, or "
                                   f"not on the quadtree")
        return np.log2(k & -k).astype(np.int64)         # factors 2 in k
    zx, zy = halves(x), halves(y)
    if np.any(zx != zy):
        raise output.DataError(f"{path}: {int(np.sum(zx != zy))} cell centres not on "
                               f"the quadtree")
    lev = level - zx
    if np.any(lev < 0):
        raise output.DataError(f"{path}: a cell larger than a box")
    return lev


def fraction_grid(cols: dict[str, np.ndarray], level: int, boxes: Boxes,
                  path="field") -> np.ndarray:
    """T on the uniform grid of the finest cells, shape (ny, nx) = (boxes.ny, boxes.nx)
    * 2^level, row 0 at the bottom: every leaf fills the finest cells it covers.
    DataError if a cell is finer than ``level`` or the leaves do not tile the box."""
    x, y, T = cols["x"], cols["y"], cols["T"]
    lev = leaf_levels(x, y, level, path)
    n = 2 ** level
    fine = np.full((boxes.ny * n, boxes.nx * n), np.nan)
    covered = np.zeros(fine.shape, np.int64)
    for lv in np.unique(lev):
        sel = lev == lv
        m = 2 ** int(lv)
        ic = np.floor((x[sel] + 0.5) * m).astype(np.int64)   # leaf index at level lv
        jc = np.floor((y[sel] + 0.5) * m).astype(np.int64)
        ok = (ic >= 0) & (ic < boxes.nx * m) & (jc >= 0) & (jc < boxes.ny * m)
        if not ok.all():
            raise output.DataError(f"{path}: a cell centre outside the boxes")
        coarse = np.full((boxes.ny * m, boxes.nx * m), np.nan)
        count = np.zeros(coarse.shape, np.int64)
        coarse[jc, ic] = T[sel]
        np.add.at(count, (jc, ic), 1)
        b = n // m
        up = np.repeat(np.repeat(coarse, b, axis=0), b, axis=1)
        fine = np.where(np.isnan(up), fine, up)
        covered += np.repeat(np.repeat(count, b, axis=0), b, axis=1)
    if np.any(covered != 1):
        raise output.DataError(f"{path}: the leaf cells do not tile the box "
                               f"({int(np.sum(covered == 0))} finest cells uncovered, "
                               f"{int(np.sum(covered > 1))} covered twice)")
    return fine


def interface_from_fraction(frac: np.ndarray, width: float, height: float,
                            periodic: bool, level: float = 0.5) -> list[np.ndarray]:
    """The ``level`` contour (m) of a volume fraction given at the centres of a uniform
    grid of square cells covering [0, width] x [0, height] (``frac[j, i]``, row 0 at the
    bottom), linearly interpolated between centres; a border of nodes on the box edges
    (see the module docstring) makes the contour reach them."""
    from ...analysis.interface import contour_lines

    ny, nx = frac.shape
    hx, hy = width / nx, height / ny
    if periodic:
        edge = 0.5 * (frac[:, :1] + frac[:, -1:])     # halfway across the periodic side
        f = np.hstack([edge, frac, edge])
    else:
        f = np.hstack([frac[:, :1], frac, frac[:, -1:]])
    f = np.vstack([f[:1], f, f[-1:]])
    gx = np.concatenate([[0.0], (np.arange(nx) + 0.5) * hx, [width]])
    gy = np.concatenate([[0.0], (np.arange(ny) + 0.5) * hy, [height]])
    return contour_lines(gx, gy, f, level)


def field_interface(path: Path, cfg: Config, level: int, boxes: Boxes):
    """(t*, the interface polylines in m, leaf cells) of one Gerris field file."""
    t, cols = parse_field(output.read_text(path, "Gerris field output"), path)
    if cfg.case.sides == "periodic":
        # a row of periodic boxes is a cycle of edges, and Gerris may place any of its
        # boxes a whole period to the left (box 2 at x < -0.5 for two boxes): whole box
        # sides, so the quadtree stays aligned once x is wrapped into the row
        cols["x"] = np.mod(cols["x"] + 0.5, boxes.nx) - 0.5
    frac = fraction_grid(cols, level, boxes, path)
    lines = interface_from_fraction(frac, cfg.case.width, cfg.case.height,
                                    cfg.case.sides == "periodic")
    return t, lines, int(cols["T"].size)


_STEP = re.compile(r"step:\s*(\d+)\s+t:\s*([-\d.eE+]+)\s+dt:\s*([-\d.eE+]+)")
_NITER = re.compile(r"Approximate projection\s*\n\s*niter:\s*(\d+)")


def parse_timing(log: str) -> dict:
    """Steps and cells from Gerris' ``OutputTiming`` summary (absent items left out):
    'Timing summary: N timesteps R node.timestep/s', then 'domain size:' min avg | sd max."""
    out: dict = {}
    m = re.search(r"Timing summary:\s*(\d+) timesteps\s+([\d.eE+-]+) node\.timestep/s", log)
    if m:
        out["steps"] = int(m.group(1))
        out["cell_steps_per_s"] = float(m.group(2))
    m = re.search(r"domain size:\s*\n\s*min:\s*([\d.eE+-]+)\s+avg:\s*([\d.eE+-]+)"
                  r"\s*\|\s*[\d.eE+-]+\s+max:\s*([\d.eE+-]+)", log)
    if m:
        out["cells_min"], out["cells_mean"], out["cells_max"] = \
            (int(float(g)) for g in m.groups())
    return out


def gerris_version(exe: str) -> str:
    """The first line of ``gerris2D -V`` (on stderr), '' if it cannot be read."""
    try:
        res = subprocess.run([exe, "-V"], capture_output=True, text=True, timeout=60,
                             env=gerris_env())
    except (OSError, subprocess.SubprocessError):
        return ""
    lines = (res.stderr + res.stdout).strip().splitlines()
    return lines[0].strip() if lines else ""


def gerris_env() -> dict:
    env = dict(os.environ)
    # gerris2D is built with Open MPI, which refuses to start as root unless told it may
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return env
