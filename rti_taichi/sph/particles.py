"""Particle state: Taichi fields, struct of arrays, sized once from the case.

Indices ``[0, n_fluid)`` are fluid particles; ``[n_fluid, n_fluid + n_ghost)`` are the
MBT mirror (or periodic image) particles rebuilt every step by :mod:`boundary`.  Ghosts
live in the same arrays so that every loop over neighbours treats them alike.

A state's fields are one SNode tree of their own.  When its simulation ends
(``Simulation.close``) the state goes to :data:`IDLE`, and the next simulation of the same
shape takes it again, zeroed, with its kernels already compiled: many runs in one process
keep the memory flat (see :class:`_IdlePool`; ``IDLE.clear()`` frees what it holds).
"""

import math

import numpy as np
import taichi as ti

from ..config import auto_neighbour_slots as neighbour_capacity  # noqa: F401 (one home)
from ..config.bounds import ghost_capacity  # noqa: F401 (one home: the memory estimate's)


def _shape(n_fluid: int, counts, h_over_dx: float, nbr_capacity: int = 0):
    """(dimension, n_fluid, ghost capacity, neighbour capacity): what sizes a state's
    fields, and every number about it that a kernel compiles in as a constant."""
    dim = len(counts)
    return (dim, int(n_fluid), ghost_capacity(counts, h_over_dx),
            int(nbr_capacity) or neighbour_capacity(h_over_dx, dim))


class _IdlePool:
    """The field owners (particle states and their neighbour grids) that ended
    simulations handed back, for the next simulation of the same shape.

    Why not simply free them: Taichi compiles a kernel anew for every new field it is
    given, and keeps every compiled kernel until the process ends (several MB for a
    simulation's kernels, far more than the fields of a small case), and destroying
    a tree makes it drop and recompile all kernels.  A state taken again from here keeps
    its fields, so its kernels are found compiled: ten runs of one case in a process
    cost the memory of one.  Past ``budget`` bytes of idle fields, the least recently
    used are destroyed, and past ``max_items`` states (Taichi has room for 512 trees
    in a process, and each state takes two, with its grid)."""

    def __init__(self, budget: int, max_items: int):
        self.budget, self.max_items = budget, max_items
        self.items: list = []   # (shape, owner), least recently used first

    def take(self, shape):
        for k, (s, owner) in enumerate(self.items):
            if s == shape:
                del self.items[k]
                owner._idle = False
                return owner
        return None

    def put(self, shape, owner) -> None:
        owner._idle = True
        self.items.append((shape, owner))
        while len(self.items) > self.max_items or \
                sum(o.held_bytes() for _, o in self.items) > self.budget:
            _, old = self.items.pop(0)
            old.destroy()

    def clear(self) -> None:
        """Free every idle state."""
        while self.items:
            self.items.pop(0)[1].destroy()


# a budget well above the small cases that are run many times in one process (a 60x120
# case takes about 6 MB), far below the memory of a machine that runs the large ones;
# a notebook or a study runs a few shapes, not eight
IDLE = _IdlePool(budget=256 << 20, max_items=8)


def _by_shape(fields) -> list:
    """``fields`` grouped by shape, in order of first appearance (lists of fields)."""
    groups: dict = {}
    for f in fields:
        groups.setdefault(tuple(f.shape), []).append(f)
    return list(groups.values())


@ti.kernel
def zero_fields(owner: ti.template()):
    """Every field of ``owner._fields`` set to zero, as new fields are: one kernel for
    all of them (``field.fill`` would compile one per field, and each compiled kernel
    stays in memory), one loop for all the fields of one shape (a loop a field, 34 of
    them, took LLVM ~0.3 s to compile at each process start)."""
    for group in ti.static(_by_shape(owner._fields)):
        for I in ti.grouped(group[0]):
            for f in ti.static(group):
                # (not f[I] * 0: that keeps a NaN)
                if ti.static(not hasattr(f, "m")):
                    f[I] = ti.cast(0, f.dtype)
                elif ti.static(f.ndim == 1):
                    f[I] = ti.Vector.zero(f.dtype, f.n)
                else:
                    f[I] = ti.Matrix.zero(f.dtype, f.n, f.m)


_f64_1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_f64_2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
_i32_1 = ti.types.ndarray(dtype=ti.i32, ndim=1)


# Host <-> fields in one kernel each, not field.from_numpy / to_numpy: Taichi compiles
# those once for every field they are called on, and the seven of a load and two of an
# export were ~0.27 s of every process's start-up (front end and first launch, warm
# cache: 2026-12-22, the per-kernel table of benchmarks/startup_profile.py).
@ti.kernel
def _load(st: ti.template(), x: _f64_2, v: _f64_2, colour: _i32_1, rho: _f64_1, mu: _f64_1,
          p: _f64_1):
    """The fluid slots [0, n) from the arrays (length n), the ghost slots zeroed, and
    src[i] = i for every slot (ParticleState.load)."""
    n = colour.shape[0]
    for i in range(st.x.shape[0]):
        if i < n:
            for a in ti.static(range(st.dim)):
                st.x[i][a] = x[i, a]
                st.v[i][a] = v[i, a]
            st.colour[i] = colour[i]
            st.rho[i] = rho[i]
            st.mu[i] = mu[i]
            st.p[i] = p[i]
        else:
            st.x[i] = ti.Vector.zero(ti.f64, st.dim)
            st.v[i] = ti.Vector.zero(ti.f64, st.dim)
            st.colour[i] = 0
            st.rho[i] = 0.0
            st.mu[i] = 0.0
            st.p[i] = 0.0
        st.src[i] = i


@ti.kernel
def _export_xv(st: ti.template(), x: _f64_2, v: _f64_2):
    """x, v of the fluid slots [0, len(x)) into the arrays (ParticleState.fluid_xv)."""
    for i in range(x.shape[0]):
        for a in ti.static(range(st.dim)):
            x[i, a] = st.x[i][a]
            v[i, a] = st.v[i][a]


# The per-particle fields (described in ParticleState): (shape of a value, over "all"
# particles, ghosts included, or the "fluid" only, names).  Ghosts need only what their
# neighbours read of them.
_FIELDS = (
    ("vector", "all", "x v vstar vsub grad_c normal gdisp"),
    ("vector", "fluid", "x_old v_old acc visc shift shift_dv"),
    ("matrix", "fluid", "corr"),
    ("scalar", "all", "p rho mu smooth_colour psi step_dist"),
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
    step_dist the distance (m) to the colour step (surface_tension.colour_step_distances)
    src, refl, gdisp  ghost bookkeeping: source particle, reflected axes, mirror offset
    box       the box's extent along each axis (m), the vertical last (set_box)

    Vectors have ``dim`` components (2 or 3, the length of ``counts``: particles along
    each axis), a compile-time constant of every kernel compiled for the state; the
    vertical axis is the last, ``dim - 1``.
    """

    def __new__(cls, n_fluid: int, counts, h_over_dx: float, nbr_capacity: int = 0):
        # an idle state of this very shape (closed by an earlier simulation) is taken
        # again, see _IdlePool; otherwise a new one is built by __init__
        shape = _shape(n_fluid, tuple(counts), h_over_dx, nbr_capacity)
        self = IDLE.take(shape)
        if self is None:
            self = super().__new__(cls)
            self._tree, self._idle = None, False
        self._shape = shape
        return self

    def __init__(self, n_fluid: int, counts, h_over_dx: float, nbr_capacity: int = 0):
        if self._tree is not None:  # from the pool: back to the state of new fields
            self._zero()
            return
        self.dim, self.n_fluid, self.ghost_cap, self.nbr_cap = self._shape
        dim = self.dim
        self.cap = self.n_fluid + self.ghost_cap
        self._idle_grids = {}   # this state's closed neighbour grids (neighbours.py)
        n, cap = self.n_fluid, self.cap
        # The fields of one simulation form one SNode tree of their own: fields placed
        # under ti.root can never be freed.  Each field has a dense node of its own, as
        # ti.field(shape=...) would give: the same memory layout.
        fb = ti.FieldsBuilder()
        # kind: (a new unplaced field, bytes of one value)
        make = {"vector": (lambda: ti.Vector.field(dim, ti.f64), 8 * dim),
                "ivector": (lambda: ti.Vector.field(dim, ti.i32), 4 * dim),
                "matrix": (lambda: ti.Matrix.field(dim, dim, ti.f64), 8 * dim * dim),
                "scalar": (lambda: ti.field(ti.f64), 8),
                "int": (lambda: ti.field(ti.i32), 4)}
        self._fields = []
        self.nbytes = 0  # of all the fields (the pool's budget counts it)

        def placed(kind, shape):
            field = make[kind][0]()
            if shape == ():
                fb.place(field)
            else:
                fb.dense(ti.ij if len(shape) == 2 else ti.i, shape).place(field)
            self._fields.append(field)
            self.nbytes += math.prod(shape) * make[kind][1]
            return field

        for kind, over, names in _FIELDS:
            for name in names.split():
                setattr(self, name, placed(kind, (cap if over == "all" else n,)))
        self.n_ghost = placed("int", ())
        # n_fluid again, as a run-time value (set by load): the trip count of the serial
        # O(n) loops (ti.loop_config(serialize=True): copies and updates, where waking
        # the thread pool costs more than the work).  LLVM unrolls and vectorises a
        # serial loop of a known trip count, and compiling that took 0.15-0.5 s a kernel
        # at *every* process start, offline cache or not (the cache keeps LLVM IR, not
        # machine code); over a run-time count 0.02-0.05 s.  Measured on a copy of
        # 20 000 2-vectors, warm cache: 330-510 ms against 46-51 ms; a launch 84 us both.
        self.n_serial = placed("int", ())
        self.box = placed("vector", ())
        # neighbour table of fluid particles (ghosts need none)
        self.nbr = placed("int", (n, self.nbr_cap))
        self.n_nbr = placed("int", (n,))
        self.nbr_overflow = placed("int", ())
        # allocated and zeroed here, like ti.field(shape=...); zero_fields is compiled
        # when a later simulation takes the state from the pool (not here: a one-run
        # process, the command line's, would pay ~0.25 s at start-up for nothing)
        self._tree = fb.finalize()

    def held_bytes(self) -> int:
        """Bytes of the fields, those of the idle grids kept with them included."""
        return self.nbytes + sum(g.nbytes for g in self._idle_grids.values())

    def _zero(self) -> None:
        zero_fields(self)

    def close(self) -> None:
        """End this simulation's use of the fields (idempotent): they go to the pool of
        idle states, for the next simulation of the same shape.  The object must not be
        used afterwards (a later simulation may hold it)."""
        if self._tree is not None and not getattr(self, "_idle", False):
            IDLE.put(self._shape, self)

    def destroy(self) -> None:
        """Free the fields and those of this state's idle grids (the pool does, past its
        budget)."""
        for grid in self._idle_grids.values():
            grid.destroy()
        self._idle_grids = {}
        tree, self._tree = self._tree, None
        if tree is not None:
            tree.destroy()

    # ------------------------------------------------------------ host access
    def set_box(self, lengths) -> None:
        """The box's extent along each axis (m), the vertical last."""
        if len(lengths) != self.dim:
            raise ValueError(f"a {self.dim}-D state in a box of {len(lengths)} lengths")
        self.box[None] = [float(a) for a in lengths]

    def load(self, x: np.ndarray, v: np.ndarray, colour: np.ndarray, rho: np.ndarray,
             mu: np.ndarray, p: np.ndarray | None = None) -> None:
        """Copy a fluid state from NumPy (arrays of length n_fluid) into the fields; the
        ghost slots are zeroed and every slot is its own source."""
        n, dim = self.n_fluid, self.dim

        def host(a, shape, dtype):
            a = np.ascontiguousarray(a, dtype=dtype)
            if a.shape != shape:
                raise ValueError(f"load: an array of shape {a.shape}, expected {shape}")
            return a

        vec, sca = (n, dim), (n,)
        _load(self, host(x, vec, np.float64), host(v, vec, np.float64),
              host(colour, sca, np.int32), host(rho, sca, np.float64),
              host(mu, sca, np.float64),
              host(p if p is not None else np.zeros(n), sca, np.float64))
        self.n_ghost[None] = 0
        self.n_serial[None] = n

    def fluid_xv(self) -> tuple[np.ndarray, np.ndarray]:
        """New (n_fluid, dim) arrays of the fluid particles' positions (m) and velocities
        (m/s), in slot order."""
        x = np.empty((self.n_fluid, self.dim), np.float64)
        v = np.empty_like(x)
        _export_xv(self, x, v)
        return x, v

    def fluid(self, name: str) -> np.ndarray:
        """A copy of a field restricted to the fluid particles."""
        return getattr(self, name).to_numpy()[: self.n_fluid]
