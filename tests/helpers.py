"""Shared helpers for the tests: small simulations and host-side field access."""
import numpy as np

from rti_taichi.config import load_config
from rti_taichi.isph.solver import Simulation


def make_sim(*overrides, data=None):
    cfg = load_config(overrides=list(overrides), data=data)
    return Simulation(cfg)


def all_positions(sim):
    """Positions of fluid particles and current ghosts, (n_fluid + n_ghost, 2)."""
    n = sim.st.n_fluid + sim.st.n_ghost[None]
    return sim.st.x.to_numpy()[:n]


def set_scalar(field, values, cap):
    buf = np.zeros(cap)
    buf[: len(values)] = values
    field.from_numpy(buf)


def set_vector(field, values, cap):
    buf = np.zeros((cap, 2))
    buf[: len(values)] = values
    field.from_numpy(buf)


def jitter(sim, amount, seed=1):
    """Displace fluid particles randomly by up to ``amount`` dx (kept inside the box)."""
    rng = np.random.default_rng(seed)
    st = sim.st
    x = st.x.to_numpy()
    n = st.n_fluid
    dx = sim.d.dx
    x[:n] += rng.uniform(-amount, amount, size=(n, 2)) * dx
    x[:n, 0] = np.clip(x[:n, 0], 0.05 * dx, sim.width - 0.05 * dx)
    x[:n, 1] = np.clip(x[:n, 1], 0.05 * dx, sim.height - 0.05 * dx)
    st.x.from_numpy(x)
    sim.refresh_geometry()
