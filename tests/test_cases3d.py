"""The 3-D initial state (isph/cases.py) and the 3-D linear theory (analysis): the cubic
lattice, the product interface, the colours of the three case kinds, the hydrostatic
pressure, and the growth rate at k = |k| (issue 17).  2-D paths are asserted equal, bit
for bit, to the formulas they had before 3-D.  NumPy only; tiny boxes.
"""
import math
import time

import numpy as np
import pytest

from rti_taichi.analysis import theory
from rti_taichi.analysis.growth import theory_rates, wall_modes, wavenumber
from rti_taichi.config import load_config, packaged
from rti_taichi.isph.cases import (hydrostatic_pressure, initial_colour, initial_state,
                                   interface_height, lattice)


def cube(*overrides, nx=16):
    """The default rti case in 3-D, a 1 x 1 x 2 box (depth: the width) at nx across."""
    return load_config(overrides=["case.dim=3", f"resolution.nx={nx}", *overrides])


def product(*overrides, nx=16):
    return cube("case.interface.shape=product", "case.interface.amplitude=0.05", *overrides,
                nx=nx)


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ------------------------------------------------------------------ lattice
def test_lattice_3d_count_spacing_order_bounds():
    lengths, counts = (1.0, 0.75, 2.0), (8, 6, 16)
    pos = lattice(lengths, counts)
    dx = 1.0 / 8
    assert pos.shape == (8 * 6 * 16, 3) and pos.dtype == np.float64
    # x fastest, then y, then z: particle (i, j, k) is row i + nx (j + ny k)
    for i, j, k in ((0, 0, 0), (7, 0, 0), (0, 1, 0), (3, 5, 0), (0, 0, 1), (7, 5, 15)):
        assert np.array_equal(pos[i + 8 * (j + 6 * k)], [(i + .5) * dx, (j + .5) * dx,
                                                         (k + .5) * dx])
    for a, (length, n) in enumerate(zip(lengths, counts)):
        assert np.array_equal(np.unique(pos[:, a]), (np.arange(n) + 0.5) * dx)
        assert pos[:, a].min() == 0.5 * dx and pos[:, a].max() == length - 0.5 * dx
    assert len(np.unique(pos, axis=0)) == len(pos)


def test_lattice_2d_is_unchanged():
    for width, height, nx, ny in ((1.0, 2.0, 60, 120), (0.3, 1.7, 37, 210)):
        dx = width / nx
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
        before = np.stack([(ix.ravel() + 0.5) * dx, (iy.ravel() + 0.5) * dx], axis=1)
        assert same_bits(lattice(width, height, nx, ny), before)
        assert same_bits(lattice((width, height), (nx, ny)), before)


def test_initial_state_2d_is_unchanged():
    """The default case's state, rebuilt with the 2-D formulas of before."""
    cfg = load_config()
    d, itf = cfg.derived(), cfg.case.interface
    pos, vel, colour, rho, mu, p = initial_state(cfg)
    assert same_bits(pos, lattice(1.0, 2.0, 60, 120))
    k = 2.0 * math.pi * itf.mode / cfg.case.width
    heavy = pos[:, 1] > itf.mean - itf.amplitude * np.sin(k * pos[:, 0])
    assert same_bits(colour, heavy.astype(np.int32))
    assert same_bits(vel, np.zeros((7200, 2)))
    assert same_bits(rho, np.where(heavy, d.rho_heavy, d.rho_light))
    assert same_bits(mu, np.where(heavy, d.mu_heavy, d.mu_light))
    expect = np.zeros(7200)
    for i in range(60):         # the column loop of before
        idx = np.nonzero(np.round(pos[:, 0] / d.dx - 0.5).astype(int) == i)[0]
        idx = idx[np.argsort(-pos[idx, 1], kind="stable")]
        w = rho[idx] * d.gravity * d.dx
        expect[idx] = np.cumsum(w) - 0.5 * w
    assert same_bits(p, expect)


# ---------------------------------------------------------------- interface
def test_interface_height_3d():
    cfg = product("case.depth=0.5", "case.interface.mode=2")
    W, D, a = 1.0, 0.5, 0.05
    x = np.array([0.0, W / 4, W / 8, 0.3])
    y = np.array([0.0, 0.0, D / 8, 0.2])
    expect = 1.0 - a * np.cos(4 * np.pi * x / W) * np.cos(4 * np.pi * y / D)
    assert np.allclose(interface_height(cfg, x, y), expect, rtol=0, atol=1e-15)
    # mode 1: the spike (lowest) at the centre and at the corners, the bubbles (highest)
    # at the mid-points of the side walls
    cfg = product()
    pts = {"centre": (0.5, 0.5), "corner": (0.0, 1.0), "mid-side": (0.5, 0.0)}
    z = {k: float(interface_height(cfg, np.array([x]), np.array([y]))[0])
         for k, (x, y) in pts.items()}
    assert z["centre"] == pytest.approx(0.95) and z["corner"] == pytest.approx(0.95)
    assert z["mid-side"] == pytest.approx(1.05)
    # y omitted: the mid-plane y = D/2
    xs = np.linspace(0, 1, 11)
    assert np.array_equal(interface_height(cfg, xs), interface_height(cfg, xs, 0.5 + 0 * xs))
    # single-axis modes: the 2-D formulas in x, uniform in y
    for shape in ("sin", "cos"):
        c3 = cube(f"case.interface.shape={shape}")
        c2 = load_config(overrides=[f"case.interface.shape={shape}"])
        for yv in (0.1, 0.7):
            assert same_bits(interface_height(c3, xs, np.full(11, yv)), interface_height(c2, xs))


# ------------------------------------------------------------------ colours
def test_rti_product_heavy_volume_is_the_flat_ones():
    """z > eta(x, y): column by column the heavy count is nz - round(eta/dx) (the cells
    above the interface), and in all exactly the flat interface's nx ny nz/2: shifting
    by half a wavelength in x and reflecting about z = mean maps the lattice onto itself
    and the heavy particles onto the light ones (mean on a lattice plane, nx a multiple
    of 2m)."""
    for overrides in ([], ["case.depth=0.5"], ["case.interface.mode=2"],
                      ["case.sides=periodic", "case.interface.amplitude=0.2"]):
        cfg = product(*overrides)
        d = cfg.derived()
        pos = lattice(d.lengths, d.counts)
        colour = initial_colour(cfg, pos)
        nx, ny, nz = d.counts
        assert colour.sum() == nx * ny * nz // 2, overrides
        heavy = colour.reshape(nz, ny, nx).sum(axis=0)          # per (y, x) column
        x = (np.arange(nx) + 0.5) * d.dx
        y = (np.arange(ny) + 0.5) * d.dx
        eta = interface_height(cfg, x[None, :], y[:, None])
        assert np.array_equal(heavy, nz - np.floor(eta / d.dx + 0.5).astype(int))
        assert heavy.min() < nz // 2 < heavy.max()      # the interface is perturbed


def test_stratified_3d_heavy_below_the_mean():
    cfg = cube("case.kind=stratified", "case.interface.mean=0.75")
    d = cfg.derived()
    pos = lattice(d.lengths, d.counts)
    colour = initial_colour(cfg, pos)
    assert np.array_equal(colour, (pos[:, 2] < 0.75).astype(np.int32))
    assert colour.sum() == 16 * 16 * 12


@pytest.mark.parametrize("nx,radius", [(20, 0.25), (30, 0.25), (24, 0.3)])
def test_droplet_3d_is_a_sphere_about_the_centre(nx, radius):
    """The heavy particles: those within R of the box centre.  Their count N against
    the sphere's volume in cells V / dx^3: N - V/dx^3 sums, over the cells, 1 (or 0) for
    the centre inside (or not) less the cell's share of the ball, which is zero unless the
    sphere cuts the cell and then at most 1 in size; a cut cell lies within half its
    diagonal, sqrt(3)/2 dx, of the sphere, so |N - V/dx^3| is at most the shell
    R +- sqrt(3)/2 dx in cells.  Column by column the count is exact: the particles whose
    z lies in the chord."""
    cfg = load_config(overrides=["case.kind=droplet", "case.dim=3", f"resolution.nx={nx}",
                                 f"case.drop_radius={radius}", "case.layout=lattice"])
    d = cfg.derived()
    assert d.lengths == (1.0, 1.0, 1.0)
    pos, vel, colour, rho, mu, p = initial_state(cfg)
    n_heavy = int(colour.sum())
    r = radius / d.dx                          # in cells
    s = math.sqrt(3) / 2
    volume = 4 / 3 * math.pi * r ** 3
    shell = 4 / 3 * math.pi * ((r + s) ** 3 - (r - s) ** 3)
    assert abs(n_heavy - volume) <= shell
    assert np.allclose(pos[colour == 1].mean(axis=0), 0.5, rtol=0, atol=1e-12)   # centred
    print(f"{nx} across, R = {r:g} dx: {n_heavy} heavy particles, V/dx^3 = {volume:.1f} "
          f"({100 * (n_heavy / volume - 1):+.1f} %), bound {shell:.0f}")
    nz = d.counts[2]
    heavy = colour.reshape(nz, nx, nx).sum(axis=0)
    c = (np.arange(nx) + 0.5) * d.dx - 0.5
    half = np.sqrt(np.maximum(radius ** 2 - c[None, :] ** 2 - c[:, None] ** 2, 0.0))
    z = (np.arange(nz) + 0.5) * d.dx - 0.5
    inside = (np.abs(z)[:, None, None] < half[None, :, :]).sum(axis=0)
    assert np.array_equal(heavy, inside)
    assert np.array_equal(rho, np.where(colour == 1, d.rho_heavy, d.rho_light))


def test_initial_state_3d_shapes():
    cfg = product(nx=8)
    pos, vel, colour, rho, mu, p = initial_state(cfg)
    n = 8 * 8 * 16
    assert pos.shape == vel.shape == (n, 3) and not vel.any()
    assert colour.shape == rho.shape == mu.shape == p.shape == (n,)
    assert colour.dtype == np.int32


# ------------------------------------------------------------ hydrostatics
def test_hydrostatic_pressure_3d_is_the_2d_formula_per_column():
    """Every y-slab of the 3-D state gets, bit for bit, the pressure the 2-D function
    gives that slab's (x, z) particles in a 2-D box of the same fluids and spacing."""
    cfg = product("case.depth=0.75", "case.density_ratio=3", "case.interface.amplitude=0.2",
                  nx=8)
    d = cfg.derived()
    pos, _, colour, *_ = initial_state(cfg)
    p = hydrostatic_pressure(cfg, pos, colour)
    flat = load_config(overrides=["resolution.nx=8", "case.density_ratio=3"])
    assert (flat.derived().dx, flat.derived().rho_heavy) == (d.dx, d.rho_heavy)
    for j in range(d.counts[1]):
        slab = np.isclose(pos[:, 1], (j + 0.5) * d.dx)
        p2 = hydrostatic_pressure(flat, pos[slab][:, [0, 2]], colour[slab])
        assert same_bits(p[slab], p2), j
    # and what it is: rho g dx for every particle above in the column, half its own
    top = np.argmax(pos[:, 2])
    assert p[top] == 0.5 * (d.rho_heavy if colour[top] else d.rho_light) * d.gravity * d.dx


def test_hydrostatic_pressure_3d_is_vectorised():
    """48 x 48 x 96 (221 k particles, the issue's larger benchmark) in well under a second
    (about 0.03 s here)."""
    cfg = product(nx=48)
    t0 = time.perf_counter()
    pos, _, colour, _, _, p = initial_state(cfg)
    elapsed = time.perf_counter() - t0
    assert len(pos) == 221184 and elapsed < 3.0, elapsed
    d = cfg.derived()
    bottom = pos[:, 2] < d.dx                  # (x fastest, then y: the columns' order)
    heavy = colour.reshape(96, 48 * 48).sum(axis=0)
    column = (heavy * d.rho_heavy + (96 - heavy) * d.rho_light) * d.gravity * d.dx
    assert np.allclose(p[bottom], column - 0.5 * d.rho_light * d.gravity * d.dx,
                       rtol=1e-13, atol=0)


# ------------------------------------------------------------ linear theory
def test_theory_rates_3d_product_mode_at_k_modulus():
    """The 3-D benchmark's product mode has |k| = 2 pi sqrt(2): its rates are those of a
    2-D case of width 1/sqrt(2) (2 pi / width = |k|) with the same fluids."""
    cfg3 = load_config(packaged.path("rti3d_benchmark"))
    d3 = cfg3.derived()
    th3 = theory_rates(cfg3)
    assert th3["k"] == pytest.approx(2 * math.pi * math.sqrt(2), rel=1e-15)
    assert wavenumber(cfg3) == th3["k"]
    width = 1 / math.sqrt(2)
    cfg2 = load_config(data={"case": {"width": width, "height": 2 * width,
                                      "viscosity": d3.mu_heavy, "viscosity_ratio": None,
                                      "density_ratio": 1.8,
                                      "interface": {"mean": 0.7, "amplitude": 0.05}},
                             "resolution": {"nx": 20}})
    assert cfg2.derived().mu_light == d3.mu_light
    th2 = theory_rates(cfg2)
    assert th2["k"] == pytest.approx(th3["k"], rel=1e-14)
    for key in ("viscous", "inviscid"):
        assert th3[key] == pytest.approx(th2[key], rel=1e-10), key
        assert th3[key] > 0
    assert th3["viscous"] == theory.growth_rates(th3["k"], 1.0, 1.0, 1.8, d3.mu_heavy,
                                                 d3.mu_light, 0.0)["viscous"]
    # the free-slip box's eigenmode: the whole mode at |k|
    assert wall_modes(cfg3) == [(th3["k"], 1.0 + 0j)]


def test_theory_rates_3d_wavenumbers():
    cfg = product("case.depth=0.5", "case.interface.mode=2")
    assert wavenumber(cfg) == pytest.approx(4 * math.pi * math.sqrt(1 + 1 / 0.25), rel=1e-15)
    for shape in ("sin", "cos"):    # single-axis modes: k = 2 pi m / W, the 2-D rates
        c3 = cube(f"case.interface.shape={shape}", "case.depth=0.5")
        c2 = load_config(overrides=[f"case.interface.shape={shape}", "resolution.nx=16"])
        assert wavenumber(c3) == 2 * math.pi
        assert theory_rates(c3) == theory_rates(c2)
        assert wall_modes(c3) == wall_modes(c2)


def test_theory_rates_2d_is_unchanged():
    cfg = load_config()
    d, c = cfg.derived(), cfg.case
    assert wavenumber(cfg) == 2.0 * math.pi * c.interface.mode / c.width
    assert theory_rates(cfg) == theory.growth_rate_for_case(
        c.width, d.gravity, d.rho_light, c.density_ratio, d.mu_heavy, d.mu_light, d.sigma,
        c.interface.mode)
    assert theory_rates(cfg)["viscous"] == pytest.approx(1.1446251740, rel=1e-8)


@pytest.mark.parametrize("nx", [20, 30, 36])
def test_the_3d_drop_on_shells(nx):
    """``shells``, the 3-D drop's layout (auto): shells a spacing apart at R -+ (j + 1/2)
    dx, so the edge lies half-way between the last heavy and the first light shell for
    any R/dx (7.5 at 30 across, 9 at 36); round(4 pi r^2 / dx^2) points a shell, so the
    heavy count is the ball's volume in cells to the shells' rounding (within 2 %); the
    points evenly spread (nearest neighbours within a factor 2 of one another), and the
    lattice beyond."""
    from scipy.spatial import cKDTree

    cfg = load_config(overrides=["case.kind=droplet", "case.dim=3", f"resolution.nx={nx}"])
    d = cfg.derived()
    assert d.layout == "shells"
    pos, vel, colour, rho, mu, p = initial_state(cfg)
    r = np.linalg.norm(pos - 0.5, axis=1) / d.dx
    radius = cfg.case.drop_radius / d.dx
    assert r[colour == 1].max() == pytest.approx(radius - 0.5, abs=1e-9)
    assert r[colour == 0].min() == pytest.approx(radius + 0.5, abs=1e-9)
    assert abs(colour.sum() / (4 / 3 * math.pi * radius ** 3) - 1) < 0.02
    assert (pos > 0).all() and (pos < 1).all()
    nearest = cKDTree(pos).query(pos, k=2)[0][:, 1] / d.dx
    shell = r < radius + 8
    assert nearest[shell].min() > 0.4 and nearest[shell].max() < 2.5 * nearest[shell].min()
