"""The interface mode from the smoothed colour (sph/colour_grid.colour_mode_amplitude), the
diagnostics column the growth fit reads.

On a uniform lattice every heavy particle is a volume dx^d, so the particle sum of
``mode_amplitude`` is the exact mode of the coloured lattice there; the colour's mode must
equal it times the smoothing's transform at k, a constant 1 - O((k h)^2): independent of
the amplitude, and its deficit falling as dx^2.  Where particles crowd (as shifting makes
them) the two part: the colour weighs the volume, not the number of particles."""
import math

import numpy as np
import pytest

from rti_taichi.isph.diagnostics import mode_amplitude, mode_amplitude_3d
from rti_taichi.sph.colour_grid import colour_mode_amplitude

K = 2.0 * math.pi


def _lattice(nx: int, dim: int):
    dx = 1.0 / nx
    g = (np.arange(nx) + 0.5) * dx
    gz = (np.arange(2 * nx) + 0.5) * dx
    axes = [g] * (dim - 1) + [gz]
    return [c.ravel() for c in np.meshgrid(*axes, indexing="ij")], dx


def _ratio_2d(nx, a, periodic):
    (x, z), dx = _lattice(nx, 2)
    phase = (z > 1.0 + a * np.cos(K * x)).astype(float)
    colour = colour_mode_amplitude((x, z), phase, (1.0, 2.0), dx, dx, 1, False, periodic)
    return colour / mode_amplitude(x, phase, 1.0, dx)


@pytest.mark.parametrize("periodic", [True, False])
def test_colour_mode_is_the_lattice_mode_times_a_constant(periodic):
    """Measured 0.98403 (30 across), 0.99599 (60), 0.99900 (120), the same to 1e-5 at
    a = 0.05 and 0.2 H, with walls or periodic sides: a linear smoothing, second order."""
    r = {nx: _ratio_2d(nx, 0.05, periodic) for nx in (30, 60, 120)}
    for nx in r:
        assert _ratio_2d(nx, 0.2, periodic) == pytest.approx(r[nx], abs=1e-5)
    assert 0.0 < 1.0 - r[60] < 0.005
    for coarse, fine in ((30, 60), (60, 120)):
        assert (1.0 - r[coarse]) / (1.0 - r[fine]) == pytest.approx(4.0, rel=0.1)


@pytest.mark.parametrize("periodic", [True, False])
def test_colour_mode_of_a_flat_interface_is_zero(periodic):
    """(With the two tests around it, which fix the scale.)"""
    (x, z), dx = _lattice(60, 2)
    assert colour_mode_amplitude((x, z), (z > 1.0).astype(float), (1.0, 2.0), dx, dx,
                                 periodic=periodic) < 1e-14
    (x, y, z), dx = _lattice(12, 3)
    for product in (True, False):
        assert colour_mode_amplitude((x, y, z), (z > 1.0).astype(float), (1.0, 1.0, 2.0),
                                     dx, dx, 1, product, periodic) < 1e-14


@pytest.mark.parametrize("band, colour_moves", [(0.1, 1e-3), (None, 1e-12)])
def test_crowded_particles_weigh_their_volume_not_their_number(band, colour_moves):
    """Twice the particles on the left half, heavy and light, within 0.1 H of the
    interface (where shifting crowds them) or in the heavy bulk above 1.3 H: the particle
    sum's mode grows by 1.97x and 8.7x, the colour's moves by 0.06 % and not at all."""
    (x, z), dx = _lattice(60, 2)
    phase = (z > 1.0 + 0.05 * np.cos(K * x)).astype(float)
    before = colour_mode_amplitude((x, z), phase, (1.0, 2.0), dx, dx, periodic=True)
    more = (x < 0.5) & ((np.abs(z - 1.0) < band) if band else (z > 1.3))
    x2 = np.concatenate([x, x[more] + dx / 2])
    z2 = np.concatenate([z, z[more] + dx / 2])
    ph2 = np.concatenate([phase, phase[more]])
    after = colour_mode_amplitude((x2, z2), ph2, (1.0, 2.0), dx, dx, periodic=True)
    assert after == pytest.approx(before, rel=colour_moves)
    assert mode_amplitude(x2, ph2, 1.0, dx) > 1.9 * mode_amplitude(x, phase, 1.0, dx)


@pytest.mark.parametrize("product", [True, False])
def test_colour_mode_3d_converges_to_the_lattice_mode(product):
    """The 3-D product mode cos(2 pi x) cos(2 pi y) and the single-axis cos(2 pi x):
    measured 0.952 / 0.976 at 24 across and 0.973 / 0.986 at 32, deficits in the ratio
    (32/24)^2 = 1.78 (the product's |k| is sqrt 2 larger)."""
    deficit = {}
    for nx in (24, 32):
        (x, y, z), dx = _lattice(nx, 3)
        eta = np.cos(K * x) * (np.cos(K * y) if product else 1.0)
        phase = (z > 1.0 - 0.05 * eta).astype(float)
        colour = colour_mode_amplitude((x, y, z), phase, (1.0, 1.0, 2.0), dx, dx, 1,
                                       product, periodic=True)
        assert colour == pytest.approx(colour_mode_amplitude(
            (x, y, z), phase, (1.0, 1.0, 2.0), dx, dx, 1, product, periodic=False), rel=1e-9)
        deficit[nx] = 1.0 - colour / mode_amplitude_3d(x, y, phase, 1.0, 1.0, dx, 1, product)
    assert 0.0 < deficit[32] < (0.03 if product else 0.015)
    assert deficit[24] / deficit[32] == pytest.approx((32 / 24) ** 2, rel=0.1)


def test_the_fit_reads_one_estimator_for_the_whole_run():
    """The colour's column where every row has it; the heavy-particle sum for a run begun
    before the column existed (its first rows restored blank on resume) or written then."""
    from rti_taichi.analysis.growth import amplitude_column

    new = [{"t": 0.0, "mode_amplitude": 1.0, "colour_mode_amplitude": 0.9}] * 3
    assert amplitude_column(new) == "colour_mode_amplitude"
    resumed = [dict(new[0], colour_mode_amplitude="")] + new
    assert amplitude_column(resumed) == "mode_amplitude"
    assert amplitude_column([{"t": 0.0, "mode_amplitude": 1.0}]) == "mode_amplitude"
    assert amplitude_column([{"t": 0.0}]) is None and amplitude_column([]) is None
