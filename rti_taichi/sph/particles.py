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


@ti.data_oriented
class ParticleState:
    """All per-particle fields of one simulation (SI units).

    x, v      position (m), velocity (m/s)
    x_old, v_old  the state at time level n, kept for the averaged advection, eq. (20)
    vstar     intermediate velocity v*, eq. (16)
    acc       non-pressure acceleration f/rho (m/s^2)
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
        self.x = ti.Vector.field(DIM, ti.f64, cap)
        self.v = ti.Vector.field(DIM, ti.f64, cap)
        self.vstar = ti.Vector.field(DIM, ti.f64, cap)
        self.x_old = ti.Vector.field(DIM, ti.f64, n)
        self.v_old = ti.Vector.field(DIM, ti.f64, n)
        self.acc = ti.Vector.field(DIM, ti.f64, n)
        self.shift = ti.Vector.field(DIM, ti.f64, n)
        self.shift_dv = ti.Vector.field(DIM, ti.f64, n)
        self.p = ti.field(ti.f64, cap)
        self.rho = ti.field(ti.f64, cap)
        self.mu = ti.field(ti.f64, cap)
        self.colour = ti.field(ti.i32, cap)
        self.smooth_colour = ti.field(ti.f64, cap)
        self.psi = ti.field(ti.f64, cap)
        self.corr = ti.Matrix.field(DIM, DIM, ti.f64, n)
        self.lap_norm = ti.field(ti.f64, n)
        self.grad_c = ti.Vector.field(DIM, ti.f64, cap)
        self.normal = ti.Vector.field(DIM, ti.f64, cap)
        self.interface = ti.field(ti.i32, cap)
        self.curvature = ti.field(ti.f64, n)
        self.curvature_raw = ti.field(ti.f64, n)
        self.div = ti.field(ti.f64, n)
        self.src = ti.field(ti.i32, cap)
        self.refl = ti.Vector.field(DIM, ti.i32, cap)
        self.gdisp = ti.Vector.field(DIM, ti.f64, cap)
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
