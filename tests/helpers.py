"""Shared helpers for the tests: small simulations and host-side field access."""
import numpy as np

from rti_taichi.config import load_config
from rti_taichi.isph.solver import Simulation


def make_sim(*overrides, data=None):
    cfg = load_config(overrides=list(overrides), data=data)
    return Simulation(cfg)


def run_until(sim, t_star: float) -> None:
    """Step ``sim`` to t* = ``t_star``, landing on it."""
    t_end = t_star * sim.d.time_unit
    while sim.t < t_end - 1e-12:
        sim.step(t_end)


def rest_speed(dim: int, nx: int, *overrides) -> float:
    """Max speed / sqrt(gH) of the stratified case (heavy below, at rest) after t* = 2."""
    sim = make_sim(f"case.dim={dim}", "case.kind=stratified", f"resolution.nx={nx}",
                   *overrides)
    run_until(sim, 2.0)
    return sim.max_speed / np.sqrt(sim.d.gravity * sim.width)


def all_positions(sim):
    """Positions of fluid particles and current ghosts, (n_fluid + n_ghost, dim)."""
    n = sim.st.n_fluid + sim.st.n_ghost[None]
    return sim.st.x.to_numpy()[:n]


def set_scalar(field, values, cap):
    buf = np.zeros(cap)
    buf[: len(values)] = values
    field.from_numpy(buf)


def set_vector(field, values, cap):
    values = np.asarray(values)
    buf = np.zeros((cap, values.shape[1]))
    buf[: len(values)] = values
    field.from_numpy(buf)


def jitter(sim, amount, seed=1):
    """Displace fluid particles randomly by up to ``amount`` dx (kept inside the box)."""
    rng = np.random.default_rng(seed)
    st = sim.st
    x = st.x.to_numpy()
    n = st.n_fluid
    dx = sim.d.dx
    x[:n] += rng.uniform(-amount, amount, size=(n, sim.dim)) * dx
    for a, length in enumerate(sim.lengths):
        x[:n, a] = np.clip(x[:n, a], 0.05 * dx, length - 0.05 * dx)
    st.x.from_numpy(x)
    sim.refresh_geometry()
