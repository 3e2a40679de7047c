"""Renumbering particles by cell (Simulation.reorder) changes memory order only."""
import numpy as np

from tests.helpers import make_sim

ARGS = ("resolution.nx=16", "case.interface.amplitude=0.3")


def _advance(sim, steps):
    for _ in range(steps):
        sim.step(1e9)


def test_reorder_is_a_pure_permutation():
    sim = make_sim(*ARGS, "solver.sort_every=0")
    _advance(sim, 15)
    before = sim.fluid_arrays()
    assert sim.reorder()  # the flow has scrambled the lattice order
    after = sim.fluid_arrays()
    for key in before:
        assert np.array_equal(before[key], after[key]), key


def test_resume_across_reorders_is_bit_identical():
    ref = make_sim(*ARGS, "solver.sort_every=4")
    _advance(ref, 22)
    first = make_sim(*ARGS, "solver.sort_every=4")
    _advance(first, 9)
    state = first.get_state()
    resumed = make_sim(*ARGS, "solver.sort_every=4")
    resumed.set_state(state)
    _advance(resumed, 13)
    a, b = ref.fluid_arrays(), resumed.fluid_arrays()
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def _reorder_deviation(tol: float) -> float:
    """max |x_plain - x_sorted| / dx after 22 steps, both runs with PPE tolerance tol."""
    plain = make_sim(*ARGS, "solver.sort_every=0", f"solver.ppe_tol={tol}")
    sorted_ = make_sim(*ARGS, "solver.sort_every=4", f"solver.ppe_tol={tol}")
    _advance(plain, 22)
    _advance(sorted_, 22)
    a, b = plain.fluid_arrays(), sorted_.fluid_arrays()
    return max(np.abs(a[k] - b[k]).max() for k in ("x", "y")) / plain.d.dx


def test_reordering_does_not_change_the_physics():
    """The two runs differ only through the PPE: other numbering, other AMG hierarchy,
    other CG iterates, each within the relative tolerance; so the positions differ by an
    amount that falls with the tolerance.  Measured after 22 steps (this strongly
    nonlinear 16-across case amplifies any difference, the deviation grows ~10x every
    5 steps from t* = 1): 3.3e-6 dx at 1e-6, 5.0e-8 at 1e-8, 4.0e-10 dx at 1e-10 (before
    the wall condition of 2026-12-22: 4.4e-7, 4.0e-9, 2.8e-11)."""
    loose, tight = _reorder_deviation(1e-6), _reorder_deviation(1e-10)
    print(f"\nmax position difference after 22 steps: {loose:.2e} dx (PPE tolerance "
          f"1e-6), {tight:.2e} dx (1e-10)")
    assert tight < 6e-10                  # 1.5 x the measured 4.0e-10
    assert tight < 1e-3 * loose           # 1e4 less tolerance: 8e3 less deviation
