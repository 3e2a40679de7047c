"""The cell-list neighbour search (sph/neighbours.py) against a brute-force k-d tree."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from rti_taichi.sph.neighbours import NeighbourOverflow
from tests.helpers import all_positions, jitter, make_sim


@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_lists_are_exactly_the_particles_within_the_support(sides):
    """Every fluid particle's list holds each particle (fluid or ghost) closer than 3h
    but itself, once, in the order of the cells (deterministic); on a disordered set so
    that particles sit anywhere in their cells."""
    sim = make_sim("resolution.nx=24", f"case.sides={sides}")
    jitter(sim, 0.3)
    sim.refresh_geometry()
    st = sim.st
    pos = all_positions(sim)
    nbr, count = st.nbr.to_numpy(), st.n_nbr.to_numpy()
    pairs = cKDTree(pos).query_ball_point(pos[: st.n_fluid], sim.reach * (1 - 1e-12))
    for i, expected in enumerate(pairs):
        got = nbr[i, : count[i]]
        assert len(set(got)) == len(got)
        assert set(got) == set(expected) - {i}
    first = nbr.copy()
    sim.grid.build()
    assert np.array_equal(st.nbr.to_numpy(), first)


def test_overflow_is_a_clear_error():
    """A table that holds the lattice's neighbours (28 at h = dx; fewer is refused by the
    configuration) overflows when the particles crowd together: here all of them
    squeezed into 0.7 of the box, twice the lattice's density."""
    from rti_taichi.config import ConfigError

    with pytest.raises(ConfigError, match="fewer than the 28 neighbours"):
        make_sim("resolution.nx=16", "solver.neighbour_capacity=27")
    sim = make_sim("resolution.nx=16", "solver.neighbour_capacity=28")
    st = sim.st
    x = st.x.to_numpy()
    x[: st.n_fluid] *= 0.7
    st.x.from_numpy(x)
    with pytest.raises(NeighbourOverflow, match=r"set solver.neighbour_capacity to at "
                                                r"least \d+ to go on"):
        sim.refresh_geometry()


def test_ghost_overflow_stops_the_run_as_an_overflow():
    """Every particle packed into the corner within 3h of two walls: more ghosts than the
    case is sized for.  Before: a plain RuntimeError, a traceback naming nothing."""
    sim = make_sim("resolution.nx=12")
    st = sim.st
    x = st.x.to_numpy()
    n = st.n_fluid
    rng = np.random.default_rng(5)
    x[:n, :2] = rng.uniform(0.001, 2.5 * sim.h, (n, 2))
    st.x.from_numpy(x)
    with pytest.raises(NeighbourOverflow, match="wall ghosts the case is sized for"):
        sim.refresh_geometry()


def test_tables_beyond_int32_indices_are_refused():
    from rti_taichi.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="resolution.nx: .* more than the 2\\^31 - 1 that "
                                          "32-bit indices reach"):
        load_config(overrides=["case.dim=3", "resolution.nx=125", "solver.h_over_dx=1.6"])
