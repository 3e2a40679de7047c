"""Artificial particle displacement (shifting.py): what a shift does to the particles and
to the velocity they carry."""
import numpy as np

from rti_taichi.isph import shifting
from tests.helpers import all_positions, jitter, make_sim, set_vector


def _linear_velocity(p):
    return np.stack([0.3 + 1.5 * p[:, 1] - 0.7 * p[:, 0], -0.2 + 0.4 * p[:, 0] + 0.7 * p[:, 1]], 1)


def _shift(sim, correct):
    st = sim.st
    set_vector(st.v, _linear_velocity(all_positions(sim)), st.cap)
    shifting.compute_shift(st, 0.2, 0.5 * sim.d.dx, 0.1 * sim.d.dx, 0, int(correct), sim.h)
    x0 = st.fluid("x").copy()
    shifting.apply_shift(st, 0.05 * sim.d.dx, 0)
    return x0, st.fluid("x"), st.fluid("v")


def test_velocity_correction_is_exact_for_a_linear_field():
    """With the Taylor correction the particle's velocity after the shift is the field's
    value at its new position (exact for a linear field, eq. (5)); without it, the error
    is the full dr . grad v."""
    for correct in (True, False):
        sim = make_sim("resolution.nx=24")
        jitter(sim, 0.2)
        x0, x1, v1 = _shift(sim, correct)
        err = np.abs(v1 - _linear_velocity(x1)).max(axis=1)
        drift = np.abs(_linear_velocity(x1) - _linear_velocity(x0)).max(axis=1)
        assert drift.max() > 1e-3 * sim.d.dx
        if correct:
            assert err.max() < 1e-13        # measured 8.9e-16: rounding
        else:                               # the particle keeps v(x0): err = drift exactly
            assert np.allclose(err, drift, rtol=1e-12, atol=1e-15)
