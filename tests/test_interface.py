"""Interface extraction (rti_taichi/interface.py): the 0.5 contour of the smoothed colour."""
import math

import numpy as np
import pytest

from rti_taichi.analysis import interface as itf
from rti_taichi.isph.cases import lattice, ring_layout
from rti_taichi.config import load_config
from rti_taichi.app.studies import crossings_at_x


def _lattice(nx, width=1.0, height=2.0):
    dx = width / nx
    pos = lattice(width, height, nx, int(round(height / dx)))
    return pos[:, 0], pos[:, 1], dx


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("nx", [20, 60])
def test_flat_interface_is_exact(nx, periodic):
    x, y, dx = _lattice(nx)
    lines = itf.extract(x, y, (y > 1.0).astype(int), 1.0, 2.0, dx, dx, periodic=periodic)
    assert len(lines) == 1
    pts = lines[0]
    assert np.abs(pts[:, 1] - 1.0).max() < 0.25 * dx          # measured: ~1e-15
    assert pts[:, 0].min() == 0.0 and pts[:, 0].max() == 1.0   # wall to wall


@pytest.mark.parametrize("nx", [40, 60])
def test_circle_within_a_quarter_dx(nx):
    """A drop of radius 0.25 H on concentric rings (cases.ring_layout: the particles
    represent a true circle; a square lattice's staircase is itself up to dx/2 off)."""
    cfg = load_config(data={"case": {"kind": "droplet", "layout": "rings", "gravity": 0.0,
                                     "viscosity": 0.1, "height": 1.0, "drop_radius": 0.25},
                            "resolution": {"nx": nx}})
    pos, colour = ring_layout(cfg)
    d = cfg.derived()
    lines = itf.extract(pos[:, 0], pos[:, 1], colour, 1.0, 1.0, d.dx, d.h)
    assert len(lines) == 1
    closed = lines[0]
    assert np.allclose(closed[0], closed[-1])
    r = np.hypot(closed[:, 0] - 0.5, closed[:, 1] - 0.5)
    assert np.abs(r - 0.25).max() < 0.25 * d.dx                # measured: <= 0.07 dx
    th = np.linspace(0, 2 * math.pi, 720)
    circle = np.stack([0.5 + 0.25 * np.cos(th), 0.5 + 0.25 * np.sin(th)], axis=1)
    assert itf.distance_to_polylines(circle, lines).max() < 0.25 * d.dx


def test_periodic_field_and_contour_match_across_the_sides():
    x, y, dx = _lattice(30)
    phase = (y > 1.0 - 0.2 * np.sin(2 * np.pi * x) + 0.05 * np.sin(6 * np.pi * x)).astype(int)
    gx, gy, col = itf.smoothed_colour_grid(x, y, phase, 1.0, 2.0, dx, dx, periodic=True)
    assert np.abs(col[:, 0] - col[:, -1]).max() < 1e-12
    assert abs(gx[1] - gx[0] - dx / 2) < 1e-12                 # grid spacing dx/2
    lines = itf.contour_lines(gx, gy, col)
    left, right = np.sort(crossings_at_x(lines, 0.0)), np.sort(crossings_at_x(lines, 1.0))
    assert len(left) >= 1 and np.allclose(left, right, atol=1e-9)


def test_csv_round_trip_and_tips(tmp_path):
    a = np.array([[0.0, 1.0], [0.5, 0.8], [1.0, 1.0]])
    b = np.array([[0.2, 1.5], [0.3, 1.6], [0.2, 1.5]])
    path = itf.write_interface_csv(tmp_path / "interface_t1.csv", [a, b])
    assert path.read_text().splitlines()[0] == "segment,x,y"
    back = itf.read_interface_csv(path)
    assert len(back) == 2 and np.allclose(back[0], a) and np.allclose(back[1], b)
    assert itf.tips(back) == (0.8, 1.6)
    assert itf.read_interface_csv(itf.write_interface_csv(tmp_path / "e.csv", [])) == []
    assert np.allclose(crossings_at_x([a], 0.25), [0.9])


def test_no_python_loop_over_particles_is_fast():
    """200 x 400 particles (the finest convergence run): well under a few seconds."""
    import time
    x, y, dx = _lattice(200)
    t0 = time.perf_counter()
    lines = itf.extract(x, y, (y > 1.0 + 0.1 * np.cos(2 * np.pi * x)).astype(int),
                        1.0, 2.0, dx, dx)
    assert time.perf_counter() - t0 < 10.0                     # measured: about 1 s
    assert len(lines) == 1


def test_column_layout_puts_the_interface_half_way_in_every_column():
    """case.layout = columns: ny particles a column, light below / heavy above; the
    boundary of the light particles' cells is the interface (the straddling pair's
    midpoint within 0.01 dx of it); the spacing stays within dx/(2 n) of dx.  On the plain
    lattice the cell boundary misses the interface by up to dx/2 (at 150 x 300 the crest
    falls on a row: dx/2 low)."""
    from rti_taichi.isph.cases import column_layout, initial_state, interface_height
    from rti_taichi.config import load_config

    for nx in (60, 150):
        cfg = load_config(overrides=[f"resolution.nx={nx}", "case.layout=columns"])
        d = cfg.derived()
        pos, colour = column_layout(cfg)
        assert len(pos) == d.nx * d.ny
        worst_lattice = 0.0
        for i in range(d.nx):
            m = np.abs(pos[:, 0] - (i + 0.5) * d.dx) < 1e-12
            y, c = pos[m, 1], colour[m]
            order = np.argsort(y)
            y, c = y[order], c[order]
            assert len(y) == d.ny and (np.diff(c) >= 0).all()      # light below heavy
            k = int(np.argmax(c))                                  # first heavy particle
            eta = interface_height(cfg, np.array([(i + 0.5) * d.dx]))[0]
            s_l, s_h = y[1] - y[0], y[-1] - y[-2]
            assert y[k - 1] + 0.5 * s_l == pytest.approx(eta, abs=1e-12)
            assert y[k] - 0.5 * s_h == pytest.approx(eta, abs=1e-12)
            assert abs(0.5 * (y[k - 1] + y[k]) - eta) < 0.01 * d.dx
            assert np.abs(np.diff(y) / d.dx - 1).max() <= 0.5 / min(k, d.ny - k) + 1e-12
            lat = (np.arange(d.ny) + 0.5) * d.dx
            kl = int(np.searchsorted(lat, eta, side="right"))
            worst_lattice = max(worst_lattice, abs(0.5 * (lat[kl - 1] + lat[kl]) - eta))
        print(f"nx = {nx}: lattice half-way point off the interface by up to "
              f"{worst_lattice / d.dx:.2f} dx")
        pos2, _, colour2, *_ = initial_state(cfg)
        assert np.array_equal(pos2, pos) and np.array_equal(colour2, colour)
    assert worst_lattice > 0.49 * d.dx     # nx = 150: the crest on a row
