"""The diagnostics' divergence (diagnostics.csv's div_error): div v^{n+1} at the positions
r* where the step projected, taken by the step itself when it lands on an output time,
so that an output costs no second neighbour search, number density and correction."""
import numpy as np
import pytest

from rti_taichi.sph import boundary, operators
from tests.helpers import make_sim


def _landed_step(sim):
    """Steps of the default case at 20 across until one lands on t* = 0.1 (an output)."""
    t_stop = 0.1 * sim.d.time_unit
    while True:
        info = sim.step(t_stop)
        if info.landed:
            return info


def test_a_landed_step_leaves_the_divergence_of_its_projection():
    """The step's value equals div v^{n+1} recomputed on a geometry rebuilt at r* =
    r^n + v^n dt (predict_positions' own arithmetic on the step's saved r^n, v^n), to the
    last bit: the same neighbours, correction tensors and velocities."""
    sim = make_sim("resolution.nx=20")
    info = _landed_step(sim)
    ours = sim.divergence_after_projection().copy()
    st, n = sim.st, sim.st.n_fluid
    r_star = st.x_old.to_numpy()[:n] + st.v_old.to_numpy()[:n] * info.dt
    x = st.x.to_numpy()
    x[:n] = r_star
    st.x.from_numpy(x)
    sim.refresh_geometry(interface=False)
    boundary.fill_ghost_velocity_reflected(st, st.v)
    operators.divergence_field(st, st.v, st.div, sim.h)
    again = st.div.to_numpy()[:n]
    assert np.abs(ours).max() > 0          # a moving fluid: not a trivial zero
    np.testing.assert_array_equal(ours, again)


def test_between_outputs_the_divergence_is_taken_at_the_current_positions():
    """After a step that did not land (and at the start) there is no step geometry to
    use: the value is computed on a geometry refreshed at r^{n+1}."""
    sim = make_sim("resolution.nx=20")
    info = sim.step(1.0 * sim.d.time_unit)
    assert not info.landed
    ours = sim.divergence_after_projection().copy()
    st = sim.st
    sim.refresh_geometry(interface=False)
    boundary.fill_ghost_velocity_reflected(st, st.v)
    operators.divergence_field(st, st.v, st.div, sim.h)
    np.testing.assert_array_equal(ours, st.div.to_numpy()[: st.n_fluid])


@pytest.mark.parametrize("extra", [(), ("solver.shifting_velocity_correction=true",),
                                   ("solver.pair_density=step",)])
def test_taking_the_divergence_does_not_change_the_run(extra):
    """The diagnostics only read: a run that takes the divergence at its landed steps and
    asks for it after every step (the landed steps' value, and a refreshed geometry
    between outputs) steps exactly as one that never takes nor asks for it -- also with
    the shift's velocity correction (which reads ghost velocities) and the step pair
    density (which reads the geometry's step distances)."""
    a, b = make_sim("resolution.nx=20", *extra), make_sim("resolution.nx=20", *extra)
    b._velocity_divergence = lambda: None          # b never takes it
    landed = 0
    for t_stop in (0.2, 0.4):
        t_stop *= a.d.time_unit
        while a.t < t_stop - 1e-12:
            landed += a.step(t_stop).landed
            a.divergence_after_projection()
            b.step(t_stop)
    assert landed == 2 and a.step_count > 4        # both paths were taken
    for name in ("x", "v"):
        np.testing.assert_array_equal(getattr(a.st, name).to_numpy()[: a.st.n_fluid],
                                      getattr(b.st, name).to_numpy()[: b.st.n_fluid])
    np.testing.assert_array_equal(a.p, b.p)
