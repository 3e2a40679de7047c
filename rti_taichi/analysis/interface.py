"""The interface as polylines: the 0.5 level of the SPH-smoothed colour on a grid.

Method (host side, NumPy + SciPy, vectorised; nothing here touches the solver):

1. **Images.**  As the solver's ghosts: particles within the kernel support (3h) of a
   wall are mirrored across it (colour kept), so the smoothed colour meets a wall at a
   right angle; with ``case.sides: periodic`` the left/right images are shifted copies
   instead (the colour field, hence the contour, is then periodic).  Corners get both.
2. **Grid.**  Nodes ``(i dg, j dg)``, ``i = 0..2 nx``, ``dg = dx/2`` (the box's edges
   included), so the field is sampled at twice the particle resolution.
3. **Shepard interpolation** of the colour (0 light, 1 heavy) with the quintic spline of
   :mod:`rti_taichi.sph.twins` (eq. 8 of the seed paper, support 3h):
   ``C(g) = sum_j C_j W(|g - r_j|, h) / sum_j W(|g - r_j|, h)`` -- eq. (12) of the paper
   evaluated at grid nodes instead of particles.  Neighbours: ``scipy.spatial.cKDTree``
   (``sparse_distance_matrix`` between a block of nodes and the particles, block by block
   so memory stays bounded at any resolution).
4. **Contour** at C = 0.5 with contourpy (matplotlib's own contouring engine; marching
   squares with linear interpolation along cell edges): a list of ``(N, 2)`` arrays
   ``[x, y]`` in metres.  Closed curves repeat their first point at the end.

File format (``RUN_DIR/interface_t<T>.csv``, written by the runner at every snapshot
time): a header line ``segment,x,y`` then one row per polyline vertex; ``segment`` is the
polyline's index (0, 1, ...), consecutive rows of one segment are consecutive vertices.
:func:`read_interface_csv` turns a file back into the list of arrays.

Accuracy (``tests/test_interface.py``): a flat interface between two lattice rows and a
circle of radius 0.25 H made by colouring a square lattice are recovered within dx/4
(measured: 1e-16 and about 0.05 dx).

Tip positions from the interface (:func:`tips`): the lowest and highest point of the
contour, ``y_spike = min y``, ``y_bubble = max y``.  Unlike the particle tips of
diagnostics.csv (the lowest heavy / highest light *particle centre*, which move in jumps
of about dx and sit about dx/2 inside their own phase) they vary continuously.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..config.names import time_label

_BLOCK_NODES = 20000        # grid nodes per cKDTree block (about 30 pairs each)


# ------------------------------------------------------------------------ the field
def _with_images(x, y, c, width, height, reach, periodic):
    """Particles plus their wall mirrors (or periodic images in x) within ``reach``
    (:func:`rti_taichi.sph.twins.wall_images`, the solver's ghosts; colour kept)."""
    from ..sph.twins import wall_images

    src, px, py, _ = wall_images(x, y, width, height, reach, periodic)
    return px, py, c[src]


def grid_axes(width: float, height: float, dx: float, refine: int = 2):
    """Node coordinates (1-D) of the sampling grid: spacing dx/refine, edges included."""
    mx = max(2, int(round(refine * width / dx)))
    dg = width / mx
    my = max(2, int(round(height / dg)))
    return np.linspace(0.0, width, mx + 1), np.linspace(0.0, my * dg, my + 1)


def smoothed_colour_grid(x, y, phase, width: float, height: float, dx: float, h: float,
                         periodic: bool = False, refine: int = 2):
    """(gx, gy, C): grid axes and the Shepard-smoothed colour, ``C.shape == (len(gy), len(gx))``."""
    from scipy.spatial import cKDTree

    from ..sph.twins import SUPPORT, w_numpy

    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    c = np.asarray(phase, np.float64)
    reach = SUPPORT * h
    px, py, pc = _with_images(x, y, c, width, height, reach, periodic)
    gx, gy = grid_axes(width, height, dx, refine)
    nodes = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1).reshape(-1, 2)
    tree_p = cKDTree(np.stack([px, py], axis=1))
    num = np.zeros(len(nodes))
    den = np.zeros(len(nodes))
    for start in range(0, len(nodes), _BLOCK_NODES):
        block = nodes[start:start + _BLOCK_NODES]
        pairs = cKDTree(block).sparse_distance_matrix(tree_p, reach, output_type="ndarray")
        w = w_numpy(pairs["v"], h)
        num[start:start + len(block)] = np.bincount(pairs["i"], weights=w * pc[pairs["j"]],
                                                    minlength=len(block))
        den[start:start + len(block)] = np.bincount(pairs["i"], weights=w,
                                                    minlength=len(block))
        # (output_type="ndarray" keeps zero distances: a node on a particle counts it)
    with np.errstate(invalid="ignore", divide="ignore"):
        col = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return gx, gy, col.reshape(len(gy), len(gx))


# ---------------------------------------------------------------------- the contour
def contour_lines(gx, gy, field, level: float = 0.5) -> list[np.ndarray]:
    """Polylines (list of (N, 2) arrays) of ``field == level`` on the grid (gx, gy)."""
    import contourpy

    gen = contourpy.contour_generator(gx, gy, np.ma.masked_invalid(field),
                                      line_type=contourpy.LineType.Separate)
    return [np.asarray(seg, np.float64) for seg in gen.lines(level) if len(seg) >= 2]


def extract(x, y, phase, width: float, height: float, dx: float, h: float,
            periodic: bool = False, level: float = 0.5, refine: int = 2) -> list[np.ndarray]:
    """The interface (``level`` of the smoothed colour) as a list of (N, 2) polylines."""
    if np.asarray(x).size == 0:
        return []
    gx, gy, col = smoothed_colour_grid(x, y, phase, width, height, dx, h, periodic, refine)
    return contour_lines(gx, gy, col, level)


def extract_cfg(arrays: dict, cfg) -> list[np.ndarray]:
    """:func:`extract` for a run's state (``x``, ``y``, ``phase``) and its Config."""
    d = cfg.derived()
    return extract(arrays["x"], arrays["y"], arrays["phase"], cfg.case.width,
                   cfg.case.height, d.dx, d.h, periodic=cfg.case.sides == "periodic")


# ---------------------------------------------------------------------------- files
def interface_path(run_dir, t: float) -> Path:
    return Path(run_dir) / f"interface_t{time_label(t)}.csv"


def to_csv_text(lines: list[np.ndarray]) -> str:
    out = ["segment,x,y"]
    for k, seg in enumerate(lines):
        out.extend(f"{k},{px:.9g},{py:.9g}" for px, py in seg)
    return "\n".join(out) + "\n"


def write_interface_csv(path, lines: list[np.ndarray]) -> Path:
    from ..io import output

    output.write_text(path, to_csv_text(lines))
    return Path(path)


def read_interface_csv(path) -> list[np.ndarray]:
    """The polylines of an interface file; :class:`rti_taichi.io.output.DataError` (one line
    naming the file) if it is missing, truncated or not such a table."""
    from ..io import output

    rows = output.read_csv(path, required=("segment", "x", "y"))
    if not rows:
        return []                                     # no interface (one phase only)
    data = np.array([[r["segment"], r["x"], r["y"]] for r in rows], np.float64)
    if not np.all(np.isfinite(data)) or np.any(data[:, 0] != np.round(data[:, 0])):
        raise output.DataError(f"{path}: non-finite coordinates or a non-integer segment "
                               f"number (damaged?)")
    seg = data[:, 0].astype(int)
    cuts = np.nonzero(np.diff(seg))[0] + 1
    return [part[:, 1:3].copy() for part in np.split(data, cuts)]


def write_for_snapshot(run_dir, t: float, arrays: dict, cfg) -> Path:
    """Extract the interface of a state and write ``RUN_DIR/interface_t<T>.csv``."""
    return write_interface_csv(interface_path(run_dir, t), extract_cfg(arrays, cfg))


def load_or_extract(run_dir, t: float, cfg=None) -> list[np.ndarray] | None:
    """The interface at snapshot time ``t``: from its CSV, else extracted from
    ``snapshots/snapshot_t<T>.npz`` (runs made before the runner wrote CSVs); None if
    neither exists."""
    run_dir = Path(run_dir)
    path = interface_path(run_dir, t)
    if path.is_file():
        return read_interface_csv(path)
    snap = run_dir / "snapshots" / f"snapshot_t{time_label(t)}.npz"
    if not snap.is_file():
        return None
    if cfg is None:
        from ..io.runfolder import load_run_config
        cfg = load_run_config(run_dir)
    from ..io import output

    if cfg.case.dim != 2:   # (y is the depth there; the surface is interface_t<T>.ply)
        raise output.DataError(f"{run_dir}: a 3-D run; its interface is a surface "
                               f"({interface_ply_path(run_dir, t).name}), not a contour")
    arrays = output.load_npz(snap, keys=("x", "y", "phase"), what="snapshot")
    return extract_cfg(arrays, cfg)


# --------------------------------------------------------------------- observables
def tips(lines: list[np.ndarray]) -> tuple[float, float]:
    """(y_spike, y_bubble) = (min y, max y) over every polyline (NaN if none)."""
    if not lines:
        return math.nan, math.nan
    ys = np.concatenate([seg[:, 1] for seg in lines])
    return float(ys.min()), float(ys.max())


def distance_to_polylines(points: np.ndarray, lines: list[np.ndarray]) -> np.ndarray:
    """Distance of each point (M, 2) to the nearest segment of the polylines."""
    points = np.asarray(points, np.float64)
    a = np.concatenate([seg[:-1] for seg in lines])
    b = np.concatenate([seg[1:] for seg in lines])
    ab = b - a
    best = np.full(len(points), np.inf)
    for start in range(0, len(points), 2000):
        p = points[start:start + 2000, None, :]
        ap = p - a[None]
        L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)[None]
        s = np.clip(np.sum(ap * ab[None], axis=2) / L2, 0.0, 1.0)
        d = np.linalg.norm(ap - s[..., None] * ab[None], axis=2)
        best[start:start + 2000] = d.min(axis=1)
    return best


# ============================================================ 3-D: the interface surface
# The same definition as the polylines above -- the 0.5 level of the colour smoothed with
# the quintic spline, walls as mirrors -- one dimension up, as a triangle mesh.  The frames
# (rti_taichi.render.frame3d) and the interface_t<T>.ply files both call
# interface_surface, so what is drawn is what is written.
#
# Method: the smoothed colour on a grid of :mod:`rti_taichi.sph.colour_grid` (cloud-in-cell
# deposit and an FFT convolution with the quintic spline, walls as mirrors; the
# diagnostics' interface mode uses the same grid), then marching cubes
# (skimage.measure.marching_cubes, Lewiner et al. 2003) at C = 0.5, linear interpolation
# along the cell edges.


def smoothed_colour_grid_3d(x, y, z, phase, box, dx: float, h: float,
                            periodic: bool = False, refine: int = 2):
    """(gx, gy, gz, C): grid axes (m) and the smoothed colour (0 light .. 1 heavy),
    ``C.shape == (len(gx), len(gy), len(gz))`` (indexed [i, j, k] = (x, y, z)); NaN at nodes
    with no particle within the kernel's reach
    (:func:`rti_taichi.sph.colour_grid.smoothed_colour_grid` in 3-D).

    ``box`` = (W, D, H) [m], walls at 0 and W, D, H (``periodic``: x and y periodic, the
    case's periodic sides); ``dx`` the particle spacing, ``h`` the smoothing length [m]."""
    from ..sph.colour_grid import smoothed_colour_grid as grid

    axes, col = grid((x, y, z), phase, box, dx, h, periodic, refine)
    return (*axes, col)


def interface_surface(x, y, z, phase, box, dx: float, h: float, periodic: bool = False,
                      level: float = 0.5, refine: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The interface of a 3-D particle state: the ``level`` surface of the smoothed colour
    (see the method above) as a triangle mesh.

    Returns ``(vertices, faces)``: (V, 3) float64 coordinates [m] and (F, 3) int32 vertex
    indices, each face wound so that its right-hand normal points into the heavy fluid
    (along grad C, the CSF convention).  Both empty when the state has one phase only.
    ``refine``: grid cells of dx/refine (2 for files, as the 2-D interface; the frames
    may use 1, four times cheaper in the FFT and 8 times in memory)."""
    from skimage.measure import marching_cubes

    empty = np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    if np.asarray(x).size == 0:
        return empty
    gx, gy, gz, col = smoothed_colour_grid_3d(x, y, z, phase, box, dx, h, periodic, refine)
    ok = np.isfinite(col)
    if not ok.any() or not (np.nanmin(col) < level < np.nanmax(col)):
        return empty
    spacing = (gx[1] - gx[0], gy[1] - gy[0], gz[1] - gz[0])
    mask = None if ok.all() else ok
    verts, faces, _, _ = marching_cubes(np.where(ok, col, 0.0), level, spacing=spacing,
                                        mask=mask)
    # (marching_cubes winds faces towards increasing values: into the heavy fluid)
    return verts.astype(np.float64), faces.astype(np.int32)


def surface_area(vertices, faces) -> float:
    """Total area [m^2] of a triangle mesh."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    if f.size == 0:
        return 0.0
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def interface_ply_path(run_dir, t: float) -> Path:
    return Path(run_dir) / f"interface_t{time_label(t)}.ply"


def write_interface_ply(path, x, y, z, phase, box, dx: float, h: float,
                        periodic: bool = False, t_star: float | None = None) -> Path:
    """Extract the interface of a 3-D state (:func:`interface_surface`, cells dx/2) and
    write it to ``path`` as binary PLY (:mod:`rti_taichi.io.ply`, atomically), with the
    method, box and time in its header comments.  ``box`` = (W, D, H) [m]."""
    from ..io.ply import write_ply

    verts, faces = interface_surface(x, y, z, phase, box, dx, h, periodic, refine=2)
    comments = ["rti-taichi interface: 0.5 level of the smoothed colour (quintic spline), "
                "marching cubes on cells of dx/2; normals (right-hand) into the heavy "
                "fluid",
                "box W D H = " + " ".join(f"{float(b):.9g}" for b in box) + " m; dx = "
                f"{dx:.9g} m; h = {h:.9g} m" + ("; periodic x, y" if periodic else "")]
    if t_star is not None:
        comments.append(f"t* = {float(t_star):.9g}")
    return write_ply(path, verts, faces, tuple(comments))


def read_interface_ply(path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices [m], faces) of an interface_t<T>.ply
    (:func:`rti_taichi.io.ply.read_ply`)."""
    from ..io.ply import read_ply

    verts, faces, _ = read_ply(path)
    return verts, faces


def surface_tips(vertices) -> tuple[float, float]:
    """(z_spike, z_bubble) = (min z, max z) of the surface's vertices [m] (NaN if none),
    the 3-D counterpart of :func:`tips`."""
    v = np.asarray(vertices, np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v[:, 2].min()), float(v[:, 2].max())
