"""Particle state: Taichi fields, struct of arrays, sized once from the case.

Indices ``[0, n_fluid)`` are fluid particles; ``[n_fluid, n_fluid + n_ghost)`` are the
MBT mirror (or periodic image) particles rebuilt every step by :mod:`boundary`.  Ghosts
live in the same arrays so that every loop over neighbours treats them alike.
"""

import math

import numpy as np
import taichi as ti

from ..config import auto_neighbour_slots as neighbour_capacity  # noqa: F401 (one home)
from .kernel import SUPPORT
from .twins import DIM


def ghost_capacity(nx: int, ny: int, h_over_dx: float) -> int:
    """Upper bound on the number of ghosts: bands of width 3h along the four walls,
    plus the four corner blocks, plus periodic images of the bottom/top ghosts."""
    band = int(math.ceil(SUPPORT * h_over_dx)) + 2
    return 2 * band * (nx + ny) + 8 * band * band + 2 * band * band


# The per-particle fields (described in ParticleState): (shape of a value, over "all"
# particles, ghosts included, or the "fluid" only, names).  Ghosts need only what their
# neighbours read of them.
_FIELDS = (
    ("vector", "all", "x v vstar vsub grad_c normal gdisp"),
    ("vector", "fluid", "x_old v_old acc visc shift shift_dv"),
    ("matrix", "fluid", "corr"),
    ("scalar", "all", "p rho mu smooth_colour psi"),
    ("scalar", "fluid", "lap_norm curvature curvature_raw div"),
    ("int", "all", "colour interface src"),
    ("ivector", "all", "refl"),
)


@ti.data_oriented
class ParticleState:
    """All per-particle fields of one simulation (SI units).

    x, v      position (m), velocity (m/s)
    x_old, v_old  the state at time level n, kept for the averaged advection, eq. (20)
    vstar     intermediate velocity v*, eq. (16)
    acc       non-pressure acceleration f/rho (m/s^2); visc its viscous Laplacian part
    vsub      the velocity between viscous sub-steps (isph/timestep.py)
    p         pressure (Pa); rho, mu the phase density and viscosity
    colour    phase (0 light, 1 heavy); smooth_colour the smoothed colour, eq. (12)
    psi       number density sum_j W_ij (1/m^2), eq. (3)
    corr      the inverse transposed moment matrix of the corrective gradient, eq. (5)
    lap_norm  d / D_i, the renormalisation of the second-derivative operators
    normal, curvature, grad_c   interface geometry for CSF, eqs. (12)-(14)
    src, refl, gdisp  ghost bookkeeping: source particle, reflected axes, mirror offset
    """

    def __init__(self, n_fluid: int, nx: int, ny: int, h_over_dx: float,
                 nbr_capacity: int = 0):
        self.n_fluid = int(n_fluid)
        self.ghost_cap = ghost_capacity(nx, ny, h_over_dx)
        self.cap = self.n_fluid + self.ghost_cap
        self.nbr_cap = int(nbr_capacity) or neighbour_capacity(h_over_dx)
        n, cap = self.n_fluid, self.cap
        make = {"vector": lambda m: ti.Vector.field(DIM, ti.f64, m),
                "ivector": lambda m: ti.Vector.field(DIM, ti.i32, m),
                "matrix": lambda m: ti.Matrix.field(DIM, DIM, ti.f64, m),
                "scalar": lambda m: ti.field(ti.f64, m),
                "int": lambda m: ti.field(ti.i32, m)}
        for kind, over, names in _FIELDS:
            for name in names.split():
                setattr(self, name, make[kind](cap if over == "all" else n))
        self.n_ghost = ti.field(ti.i32, ())
        # neighbour table of fluid particles (ghosts need none)
        self.nbr = ti.field(ti.i32, (n, self.nbr_cap))
        self.n_nbr = ti.field(ti.i32, n)
        self.nbr_overflow = ti.field(ti.i32, ())

    # ------------------------------------------------------------ host access
    def load(self, x: np.ndarray, v: np.ndarray, colour: np.ndarray, rho: np.ndarray,
             mu: np.ndarray, p: np.ndarray | None = None) -> None:
        """Copy a fluid state from NumPy (arrays of length n_fluid) into the fields."""
        n, cap = self.n_fluid, self.cap

        def pad(a, shape, dtype):
            out = np.zeros(shape, dtype=dtype)
            out[:n] = a
            return out

        self.x.from_numpy(pad(x, (cap, DIM), np.float64))
        self.v.from_numpy(pad(v, (cap, DIM), np.float64))
        self.colour.from_numpy(pad(colour, cap, np.int32))
        self.rho.from_numpy(pad(rho, cap, np.float64))
        self.mu.from_numpy(pad(mu, cap, np.float64))
        self.p.from_numpy(pad(p if p is not None else np.zeros(n), cap, np.float64))
        self.src.from_numpy(np.arange(cap, dtype=np.int32))
        self.n_ghost[None] = 0

    def fluid(self, name: str) -> np.ndarray:
        """A copy of a field restricted to the fluid particles."""
        return getattr(self, name).to_numpy()[: self.n_fluid]
