"""Initial particle layouts of the cases (the solver never sees a case's geometry).

The layout is ``case.layout`` as resolved by the configuration (``Derived.layout``:
``auto`` is the layout the kind was validated on, config's ``LAYOUTS_OF_KIND``):

* ``lattice`` (rti, stratified): a uniform lattice of spacing dx = H/nx (particle centres
  at ((i + 1/2) dx, (j + 1/2) dx), in 3-D ((i + 1/2) dx, (j + 1/2) dx, (k + 1/2) dx)), the
  colour of each particle set: 0 light, 1 heavy.  The perturbed interface is made, as in
  the seed paper (section III), by swapping colours of the particles near it -- the
  lattice itself is not deformed;
* ``rings`` (droplet, 2-D): the drop on concentric rings, the lattice beyond
  (:func:`ring_layout`); ``shells`` (droplet, 3-D): on spherical shells
  (:func:`shell_layout`);
* ``columns`` (rti): each lattice column split at the interface (:func:`column_layout`);
* ``dithered`` (rti): the lattice, the interface error-diffused over the columns
  (:func:`dithered_colour`).

In 3-D (``case.dim: 3``) a case starts from the cubic lattice (or its columns); the vertical axis is z,
the last coordinate, and x, y the horizontal ones.  All particles have the same volume
dx^dim, so mass = rho dx^dim.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import Config, box_lengths, interface_wavevector


def lattice(*args) -> np.ndarray:
    """The cell-centred lattice of spacing dx = lengths[0] / counts[0] (m), positions
    (n, dim): ``lattice(lengths, counts)`` in any dimension (counts: particles along each
    axis, as ``Derived.counts``), or ``lattice(width, height, nx, ny)`` in 2-D.  Ordered
    with x fastest, then y, then z; particle (i, j[, k]) at ((i + 1/2) dx, (j + 1/2) dx
    [, (k + 1/2) dx])."""
    if len(args) == 4:
        width, height, nx, ny = args
        lengths, counts = (width, height), (nx, ny)
    else:
        lengths, counts = args
    dx = lengths[0] / counts[0]
    # indices over ([z,] y, x) in C order make x the fastest; reversed back to (x, y[, z])
    idx = np.indices(tuple(reversed(counts))).reshape(len(counts), -1)[::-1]
    return np.stack([(i + 0.5) * dx for i in idx], axis=1)


def ring_layout(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The droplet on concentric rings of spacing dx about the box centre, out to eight
    rings beyond the drop's edge (which lies half-way between two rings), and the square
    lattice beyond: the interface is a true circle instead of the lattice's staircase,
    which would otherwise drive the first moments of a static-drop test.  2-D only."""
    _two_d_only(cfg, "rings")
    c, d = cfg.case, cfg.derived()
    dx, radius = d.dx, c.drop_radius * c.width
    cx, cy = 0.5 * c.width, 0.5 * c.height
    pts, col = [], []
    n_in = int(round(radius / dx))
    # eight rings beyond the edge, but never closer than one spacing to a wall
    n_rings = max(n_in + 1, min(n_in + 8, int((min(cx, cy) - dx) / dx)))
    for k in range(n_rings):
        r = (k + 0.5) * dx
        m = max(1, int(round(2 * math.pi * r / dx)))
        th = (np.arange(m) + 0.5 * (k % 2)) * 2 * math.pi / m
        pts.append(np.stack([cx + r * np.cos(th), cy + r * np.sin(th)], 1))
        col.append(np.full(m, 1 if k < n_in else 0, dtype=np.int32))
    grid = lattice(c.width, c.height, d.nx, d.ny)
    keep = np.hypot(grid[:, 0] - cx, grid[:, 1] - cy) > n_rings * dx
    pts.append(grid[keep])
    col.append(np.zeros(int(keep.sum()), dtype=np.int32))
    return np.concatenate(pts), np.concatenate(col)


# The golden angle (rad): successive points of a Fibonacci sphere turn by it about the
# axis, which spreads m points over the sphere with nearly equal areas for any m.
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def shell_layout(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The 3-D droplet on concentric spherical shells, the 3-D analogue of
    :func:`ring_layout`: shells a spacing dx apart placed about the drop's edge R, at
    R -+ (j + 1/2) dx, so that the edge lies half-way between the last heavy and the first
    light shell whatever R/dx is (for R/dx = 7.5, as at 30 across, shells at (k + 1/2) dx
    would put one on the edge and make the drop 21 % too big); the last heavy radius below
    dx/4 is the centre, one point.  Shell r holds round(4 pi r^2 / dx^2) points on a
    Fibonacci sphere (so each has the lattice's volume dx^3), each shell turned by its
    own angle so that no two line up; eight light shells beyond the edge (never closer
    than a spacing to a wall), the cubic lattice beyond.  The interface is then a true
    sphere instead of the lattice's staircase."""
    c, d = cfg.case, cfg.derived()
    if d.dim != 3:
        raise ValueError("the shells layout is 3-D only")
    dx, radius = d.dx, c.drop_radius * c.width
    centre = 0.5 * np.asarray(d.lengths)
    n_in = int(math.floor(radius / dx - 0.25)) + 1          # heavy shells, the centre one's
    inner = [max(radius - (j + 0.5) * dx, 0.0) for j in range(n_in)]
    n_out = max(1, min(8, int((centre.min() - dx - radius) / dx + 0.5)))
    outer = [radius + (j + 0.5) * dx for j in range(n_out)]
    pts, col = [], []
    for k, (r, heavy) in enumerate([(r, 1) for r in inner] + [(r, 0) for r in outer]):
        m = 1 if r < 0.25 * dx else int(round(4.0 * math.pi * r * r / (dx * dx)))
        u = 1.0 - (2.0 * np.arange(m) + 1.0) / m          # cos(polar angle), equal areas
        phi = GOLDEN_ANGLE * np.arange(m) + k              # the shell's own turn: k rad
        s = np.sqrt(1.0 - u * u)
        pts.append(centre + r * np.stack([s * np.cos(phi), s * np.sin(phi), u], axis=1))
        col.append(np.full(m, heavy, dtype=np.int32))
    grid = lattice(d.lengths, d.counts)
    keep = np.linalg.norm(grid - centre, axis=1) > outer[-1] + 0.5 * dx
    pts.append(grid[keep])
    col.append(np.zeros(int(keep.sum()), dtype=np.int32))
    return np.concatenate(pts), np.concatenate(col)


def _two_d_only(cfg: Config, layout: str) -> None:
    if cfg.case.dim != 2:   # (validation refuses it first, with the key)
        raise ValueError(f"the {layout} layout is 2-D only")


def column_layout(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The lattice's columns, each split at the interface: in column i the ny particles
    are n_l light ones evenly spaced on [0, eta_i] and ny - n_l heavy ones evenly spaced on
    [eta_i, H], n_l = round(eta_i / dx): the boundary between the light and the heavy
    particles' cells is the interface in every column (the two straddling particles sit
    half a spacing either side, their midpoint within |s_h - s_l| / 4 < 0.01 dx of it).
    On the plain lattice that boundary lies anywhere within dx/2 of the interface,
    depending on how the rows fall against the crest and the trough -- an O(dx) error of
    the initial perturbation, not monotone in dx, that the instability then amplifies.
    The vertical spacing differs from dx by at most dx / (2 n) (n: particles of the
    phase in the column), i.e. < 1 % in the benchmark at 60 x 120.

    What it does not fix: every particle still has the volume dx^2 (mass rho dx^2, the
    PPE's number density 1/dx^2), so a column's light volume is n_l dx^2, quantised as on
    the lattice, and the particles relax towards that spacing in the first steps (a 2.5 %
    dip of the mode amplitude at a0 = 0.6 dx; see README, "Why the convergence study ...").

    In 3-D the columns stand on the (x, y) lattice and split at eta(x, y): the layout that
    carries an amplitude below the lattice spacing (a0 = 0.01 H at 24 across is 0.24 dx,
    which the lattice's colour swap cannot show: no row lies between 0.99 and 1.01)."""
    c, d = cfg.case, cfg.derived()
    dx, nv = d.dx, d.counts[-1]
    if d.dim == 3:
        base = lattice(d.lengths[:2], d.counts[:2])   # the (x, y) feet, x fastest
        eta = interface_height(cfg, base[:, 0], base[:, 1])
    else:
        base = ((np.arange(d.nx) + 0.5) * dx)[:, None]
        eta = interface_height(cfg, base[:, 0])
    n_l = np.clip(np.round(eta / dx).astype(int), 1, nv - 1)
    pts, col = [], []
    for foot, e, nl in zip(base, eta, n_l):   # (one per column, once at start-up)
        nh = nv - nl
        z = np.concatenate([(np.arange(nl) + 0.5) * (e / nl),
                            e + (np.arange(nh) + 0.5) * ((c.height - e) / nh)])
        pts.append(np.column_stack([np.broadcast_to(foot, (nv, len(foot))), z]))
        col.append(np.concatenate([np.zeros(nl, np.int32), np.ones(nh, np.int32)]))
    return np.concatenate(pts), np.concatenate(col)


# Floyd & Steinberg's (1976) error-diffusion weights: the rounding error of a column goes
# to its unvisited neighbours, (dx, dy): weight, so that every local average of the
# rounded counts follows the exact one (the error is pushed to the shortest wavelengths).
_FS_WEIGHTS = {(1, 0): 7 / 16, (-1, 1): 3 / 16, (0, 1): 5 / 16, (1, 1): 1 / 16}


def dithered_colour(cfg: Config, pos: np.ndarray) -> np.ndarray:
    """The rti colours on the lattice ``pos`` with the interface error-diffused: column
    c (a foot on the x line in 2-D, the (x, y) lattice in 3-D) holds the exact heavy
    volume (H - eta_c) / dx rows, rounded with the error carried to the columns not yet
    rounded (Floyd-Steinberg in 3-D, all to the next column in 2-D), and its top rows
    are heavy.  The colour swap of ``lattice`` rounds every column alone, so that an
    amplitude below half a spacing vanishes (a0 = 0.01 H at 24 across is 0.24 dx); here
    the first mode of the heavy volume keeps it, and the rounding's error lies at the
    particle scale, where viscosity damps it."""
    d = cfg.derived()
    dx, nv = d.dx, d.counts[-1]
    feet = d.counts[:-1]
    base = lattice(d.lengths[:-1], feet) if len(feet) == 2 else \
        ((np.arange(feet[0]) + 0.5) * dx)[:, None]
    eta = interface_height(cfg, *base.T)
    want = ((cfg.case.height - eta) / dx).reshape(tuple(reversed(feet)))  # (ny, nx) or (nx,)
    want = np.atleast_2d(want)
    counts = np.zeros(want.shape, int)
    err = np.zeros((want.shape[0] + 1, want.shape[1] + 2))      # padded: the edges drop it
    for j in range(want.shape[0]):          # (one per column, once at start-up)
        for i in range(want.shape[1]):
            exact = want[j, i] + err[j, i + 1]
            counts[j, i] = int(np.clip(np.round(exact), 1, nv - 1))
            e = exact - counts[j, i]
            if want.shape[0] == 1:
                err[j, i + 2] += e
            else:
                for (di, dj), w in _FS_WEIGHTS.items():
                    err[j + dj, i + 1 + di] += w * e
    heavy_rows = counts.ravel()             # per column, x fastest
    # particle -> its column and row (lattice order: x fastest, then y, the vertical last)
    n_cols = heavy_rows.size
    row = np.arange(len(pos)) // n_cols
    return (row >= nv - heavy_rows[np.arange(len(pos)) % n_cols]).astype(np.int32)


def interface_height(cfg: Config, x: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
    """Height (m, y in 2-D, z in 3-D) of the initial interface above (x, y) (m).

    2-D: sin: mean - a sin(k x), cos: mean + a cos(k x), k = 2 pi m / W.  3-D: sin and
    cos as in 2-D, uniform in y; product: mean - a cos(k_x x) cos(k_y y), k_y = 2 pi m / D,
    lowest (a heavy spike) at the box centre and the corners.  ``y`` None in 3-D: the
    mid-plane y = D/2, the slab the frames show."""
    c = cfg.case
    itf = c.interface
    k = interface_wavevector(c)
    if itf.shape == "sin":
        return itf.mean - itf.amplitude * np.sin(k[0] * x)
    if itf.shape == "cos":
        return itf.mean + itf.amplitude * np.cos(k[0] * x)
    # product (3-D; validation refuses it in 2-D)
    if y is None:
        y = np.full(np.shape(x), 0.5 * box_lengths(c)[1])
    return itf.mean - itf.amplitude * np.cos(k[0] * x) * np.cos(k[1] * y)


def initial_colour(cfg: Config, pos: np.ndarray) -> np.ndarray:
    """The phase of each particle at ``pos`` (n, dim) (m): 1 heavy, 0 light."""
    c = cfg.case
    if c.dim == 3:
        return _initial_colour_3d(cfg, pos)
    x, y = pos[:, 0], pos[:, 1]
    if c.kind == "rti":
        heavy = y > interface_height(cfg, x)
    elif c.kind == "stratified":
        heavy = y < c.interface.mean  # heavy below a flat interface: stable, stays at rest
    elif c.kind == "droplet":
        r = c.drop_radius * c.width
        heavy = (x - 0.5 * c.width) ** 2 + (y - 0.5 * c.height) ** 2 < r * r
    else:  # validated in config
        raise ValueError(c.kind)
    return heavy.astype(np.int32)


def _initial_colour_3d(cfg: Config, pos: np.ndarray) -> np.ndarray:
    """initial_colour in 3-D: z is the vertical; the drop a sphere about the box centre."""
    c = cfg.case
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    if c.kind == "rti":
        heavy = z > interface_height(cfg, x, y)
    elif c.kind == "stratified":
        heavy = z < c.interface.mean  # heavy below a flat interface: stable, stays at rest
    elif c.kind == "droplet":
        r = c.drop_radius * c.width
        centre = 0.5 * np.asarray(box_lengths(c))
        heavy = np.sum((pos - centre) ** 2, axis=1) < r * r
    else:  # validated in config
        raise ValueError(c.kind)
    return heavy.astype(np.int32)


def hydrostatic_pressure(cfg: Config, pos: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """p = integral of rho g from the particle to the top wall for the initial colours,
    column by column over the lattice's vertical columns (x in 2-D, (x, y) in 3-D): the
    sum of rho g dx over the particles above in the same column plus half the particle's
    own (Pa; a starting guess for the first PPE solve, and the reference of the tests)."""
    d = cfg.derived()
    rho = np.where(colour == 1, d.rho_heavy, d.rho_light)
    if cfg.case.dim == 3:
        return _hydrostatic_pressure_3d(d, pos, rho)
    p = np.zeros(len(pos))
    # sum rho g dx over the particles above in the same column (lattice columns)
    col = np.round(pos[:, 0] / d.dx - 0.5).astype(int)
    order = np.lexsort((-pos[:, 1], col))
    for c in np.unique(col):
        idx = order[col[order] == c]
        w = rho[idx] * d.gravity * d.dx
        p[idx] = np.cumsum(w) - 0.5 * w
    return p


def _hydrostatic_pressure_3d(d, pos: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """hydrostatic_pressure in 3-D, all columns at once: the particles sorted by column
    and from the top down, every column the same length on a lattice, so one cumulative
    sum along the rows of a (columns, nz) array -- the same sums, in the same order, as
    the 2-D loop does per column."""
    ix = np.round(pos[:, 0] / d.dx - 0.5).astype(int)
    iy = np.round(pos[:, 1] / d.dx - 0.5).astype(int)
    col = iy * d.counts[0] + ix
    order = np.lexsort((-pos[:, 2], col))
    _, sizes = np.unique(col, return_counts=True)
    if sizes.min() != sizes.max():
        raise ValueError("hydrostatic_pressure in 3-D needs the lattice's equal columns")
    w = (rho[order] * d.gravity * d.dx).reshape(len(sizes), sizes[0])
    p = np.empty(len(pos))
    p[order] = (np.cumsum(w, axis=1) - 0.5 * w).ravel()
    return p


def initial_state(cfg: Config, layout: tuple | None = None):
    """Positions (n, dim), velocities (n, dim), colours, densities, viscosities, pressures
    (NumPy, SI units), on the layout ``cfg.derived().layout`` unless ``layout`` =
    (positions, colours) is given."""
    d = cfg.derived()
    # d.layout: case.layout with auto resolved to the kind's validated layout (config's
    # LAYOUTS_OF_KIND; validation refuses a layout the kind does not have)
    if layout is None and d.layout == "rings":
        layout = ring_layout(cfg)
    if layout is None and d.layout == "shells":
        layout = shell_layout(cfg)
    if layout is None and d.layout == "columns":
        pos, colour = column_layout(cfg)
    elif layout is None and d.layout == "dithered":
        pos = lattice(d.lengths, d.counts)
        colour = dithered_colour(cfg, pos)
    elif layout is None:
        pos = lattice(d.lengths, d.counts)
        colour = initial_colour(cfg, pos)
    else:
        pos = np.asarray(layout[0], dtype=np.float64)
        colour = np.asarray(layout[1], dtype=np.int32)
    rho = np.where(colour == 1, d.rho_heavy, d.rho_light)
    mu = np.where(colour == 1, d.mu_heavy, d.mu_light)
    vel = np.zeros_like(pos)
    p = hydrostatic_pressure(cfg, pos, colour) if layout is None else np.zeros(len(pos))
    # (with columns: rho g dx per particle above, off by the < 1 % spacing change -- a
    # start for the first PPE solve only)
    return pos, vel, colour, rho, mu, p
