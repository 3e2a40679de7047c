"""Initial particle layouts of the cases (the solver never sees a case's geometry).

The layout is ``case.layout`` as resolved by the configuration (``Derived.layout``:
``auto`` is the layout the kind was validated on, config's ``LAYOUTS_OF_KIND``):

* ``lattice`` (rti, stratified): a uniform lattice of spacing dx = H/nx (particle centres
  at ((i + 1/2) dx, (j + 1/2) dx)), the colour of each particle set: 0 light, 1 heavy.
  The perturbed interface is made, as in the seed paper (section III), by swapping
  colours of the particles near it -- the lattice itself is not deformed;
* ``rings`` (droplet): the drop on concentric rings, the lattice beyond (:func:`ring_layout`);
* ``columns`` (rti): each lattice column split at the interface (:func:`column_layout`).

All particles have the same volume dx^2, so mass = rho dx^2.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import Config


def lattice(width: float, height: float, nx: int, ny: int) -> np.ndarray:
    dx = width / nx
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    return np.stack([(ix.ravel() + 0.5) * dx, (iy.ravel() + 0.5) * dx], axis=1)


def ring_layout(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The droplet on concentric rings of spacing dx about the box centre, out to eight
    rings beyond the drop's edge (which lies half-way between two rings), and the square
    lattice beyond: the interface is a true circle instead of the lattice's staircase,
    which would otherwise drive the first moments of a static-drop test."""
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
    dip of the mode amplitude at a0 = 0.6 dx; see README, "Why the convergence study ...")."""
    c, d = cfg.case, cfg.derived()
    dx, ny = d.dx, d.ny
    xs = (np.arange(d.nx) + 0.5) * dx
    eta = interface_height(cfg, xs)
    n_l = np.clip(np.round(eta / dx).astype(int), 1, ny - 1)
    pts, col = [], []
    for x_i, e, nl in zip(xs, eta, n_l):   # (nx columns, once at start-up)
        nh = ny - nl
        y = np.concatenate([(np.arange(nl) + 0.5) * (e / nl),
                            e + (np.arange(nh) + 0.5) * ((c.height - e) / nh)])
        pts.append(np.stack([np.full(ny, x_i), y], axis=1))
        col.append(np.concatenate([np.zeros(nl, np.int32), np.ones(nh, np.int32)]))
    return np.concatenate(pts), np.concatenate(col)


def interface_height(cfg: Config, x: np.ndarray) -> np.ndarray:
    """y of the initial interface at abscissa x (m)."""
    itf = cfg.case.interface
    k = 2.0 * math.pi * itf.mode / cfg.case.width
    if itf.shape == "sin":
        return itf.mean - itf.amplitude * np.sin(k * x)
    return itf.mean + itf.amplitude * np.cos(k * x)


def initial_colour(cfg: Config, pos: np.ndarray) -> np.ndarray:
    c = cfg.case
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


def hydrostatic_pressure(cfg: Config, pos: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """p(y) = integral of rho g from y to the top wall for the initial colours, column by
    column (a starting guess for the first PPE solve, and the reference of the tests)."""
    d = cfg.derived()
    rho = np.where(colour == 1, d.rho_heavy, d.rho_light)
    p = np.zeros(len(pos))
    # sum rho g dx over the particles above in the same column (lattice columns)
    col = np.round(pos[:, 0] / d.dx - 0.5).astype(int)
    order = np.lexsort((-pos[:, 1], col))
    for c in np.unique(col):
        idx = order[col[order] == c]
        w = rho[idx] * d.gravity * d.dx
        p[idx] = np.cumsum(w) - 0.5 * w
    return p


def initial_state(cfg: Config, layout: tuple | None = None):
    """Positions, velocities, colours, densities, viscosities, pressures (NumPy), on the
    layout ``cfg.derived().layout`` unless ``layout`` = (positions, colours) is given."""
    d = cfg.derived()
    # d.layout: case.layout with auto resolved to the kind's validated layout (config's
    # LAYOUTS_OF_KIND; validation refuses a layout the kind does not have)
    if layout is None and d.layout == "rings":
        layout = ring_layout(cfg)
    if layout is None and d.layout == "columns":
        pos, colour = column_layout(cfg)
    elif layout is None:
        pos = lattice(cfg.case.width, cfg.case.height, d.nx, d.ny)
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
