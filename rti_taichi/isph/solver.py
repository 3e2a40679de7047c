"""The ISPH time step of the seed paper, section II.D (projection method).

    r*      = r^n + v^n dt                              eq. (15)  predictor position
    v*      = v^n + (f_visc + f_S)/rho dt + g dt        eq. (16)  at r*
    div(grad p^{n+1} / rho) = div v* / dt               eq. (19)  PPE (+ Neumann walls)
    v^{n+1} = v* - dt/rho grad p^{n+1}                  eq. (17)  correction
    r^{n+1} = r^n + (v^n + v^{n+1}) dt / 2              eq. (20)  averaged advection
    r^{n+1} += artificial particle displacement           (Xu et al. 2009)

The neighbour list is built once per step at r* and reused by every kernel of the step
(shifting reads the same list at r^{n+1}; particles move far less than h in a step).
The time step is the smallest of the CFL, viscous, body-force and capillary limits.
"""

import math
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..sph import boundary, operators

from . import shifting, surface_tension, timestep, viscosity
from .cases import initial_state
from ..config import Config
from ..sph.kernel import SUPPORT
from ..sph.neighbours import NeighbourGrid
from ..sph.particles import ParticleState
from .pressure import PressureSolver, project_velocity

# a shift is a smoothing move, not dynamics: it may not bring a particle closer to a wall
# than SHIFT_WALL_MARGIN dx (unless it already is), so it never reaches or crosses one
SHIFT_WALL_MARGIN = 0.05


class Diverged(RuntimeError):
    """The run left the physical regime (NaN, particle out of the box, runaway speed,
    PPE failing repeatedly); ``reason`` says which."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


@ti.kernel
def predict_positions(st: ti.template(), dt: ti.f64):
    """Keep level n and move to r* = r^n + v^n dt, eq. (15)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.x_old[i] = st.x[i]
        st.v_old[i] = st.v[i]
        st.x[i] = st.x[i] + st.v[i] * dt


@ti.kernel
def advect(st: ti.template(), dt: ti.f64):
    """r^{n+1} = r^n + (v^n + v^{n+1}) dt / 2, eq. (20)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.x[i] = st.x_old[i] + 0.5 * (st.v_old[i] + st.v[i]) * dt


@ti.kernel
def wrap_periodic(st: ti.template()):
    """Back into the box along the periodic (horizontal) axes."""
    box = st.box[None]
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        for a in ti.static(range(st.dim - 1)):
            x = st.x[i][a]
            if x < 0.0:
                st.x[i][a] = x + box[a]
            elif x >= box[a]:
                st.x[i][a] = x - box[a]


@ti.kernel
def extremes(st: ti.template(), periodic: ti.i32, out: ti.types.ndarray()):
    """out = [max |v|, max |acc|, #non-finite values, #particles outside the box
    st.box, lowest height (the last coordinate) of the heavy phase].  Max, min and
    integer counts are exact under any reduction order, so this stays deterministic."""
    box = st.box[None]
    up = st.dim - 1
    for q in range(4):
        out[q] = 0.0
    out[4] = box[up]
    for i in range(st.n_fluid):
        sp = st.v[i].norm()
        ac = st.acc[i].norm()
        x = st.x[i]
        bad = 0
        for c in ti.static(range(st.dim)):
            if not (ti.abs(st.v[i][c]) < 1e300) or not (ti.abs(x[c]) < 1e300):
                bad = 1
        if not (ti.abs(st.p[i]) < 1e300):
            bad = 1
        if bad:
            ti.atomic_add(out[2], 1.0)
        else:
            ti.atomic_max(out[0], sp)
            ti.atomic_max(out[1], ac)
        outside = (x[up] < 0.0) or (x[up] > box[up])
        if not periodic:
            for c in ti.static(range(st.dim - 1)):
                outside = outside or (x[c] < 0.0) or (x[c] > box[c])
        if outside:
            ti.atomic_add(out[3], 1.0)
        if st.colour[i] == 1:
            ti.atomic_min(out[4], x[up])


@ti.kernel
def top_row_offset(st: ti.template(), p: ti.types.ndarray(), y_top: ti.f64, height: ti.f64,
                   gravity: ti.f64) -> ti.math.vec2:
    """(sum, count) over particles above y_top of p_i - rho_i g (height - y_i), y the
    vertical (last) coordinate.  Serial: a fixed summation order keeps the gauge, and so
    the run, bit-reproducible."""
    acc = ti.Vector([0.0, 0.0])
    ti.loop_config(serialize=True)
    for i in range(st.n_fluid):
        y = st.x[i][st.dim - 1]
        if y > y_top:
            acc += ti.Vector([p[i] - st.rho[i] * gravity * (height - y), 1.0])
    return acc


@dataclass
class StepInfo:
    dt: float
    dt_limit: str
    ppe_iterations: int
    ppe_residual: float
    ppe_converged: bool
    landed: bool = False   # the last step to the t_stop it was given (an output time)


@dataclass
class Timers:
    """Wall seconds spent per phase of the step (for the benchmark's breakdown)."""
    neighbours: float = 0.0
    forces: float = 0.0
    ppe_assembly: float = 0.0
    amg_setup: float = 0.0
    krylov: float = 0.0
    correction: float = 0.0
    render: float = 0.0
    output: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Simulation:
    """One ISPH simulation of a configured case (state in Taichi fields)."""

    def __init__(self, cfg: Config, layout: tuple | None = None):
        """``layout`` = (positions (n, dim), colours (n,)) replaces the case's lattice
        (used by verification tests that need particles on other arrangements)."""
        self.cfg = cfg
        self.d = d = cfg.derived()
        c, s = cfg.case, cfg.solver
        # the box (m): width along x, (depth along y,) height along the vertical, the last
        self.dim, self.lengths = d.dim, tuple(d.lengths)
        self.width, self.height = c.width, c.height
        self.periodic = c.sides == "periodic"
        self.h = d.h
        self.reach = SUPPORT * d.h
        pos, vel, colour, rho, mu, p = initial_state(cfg, layout)
        self.st = ParticleState(len(pos), d.counts, s.h_over_dx, s.neighbour_capacity)
        self.st.set_box(self.lengths)
        self.st.load(pos, vel, colour, rho, mu, p)
        # Particles are renumbered by cell from time to time (see reorder); ``ids`` maps
        # the current slot to the particle's original number.  colour/rho are in slot
        # order; colour0/rho0/mass in original order, which is the order of every output.
        self.ids = np.arange(len(pos))
        self.colour0, self.rho0 = colour.copy(), rho.copy()
        self.rho = rho
        self.colour = colour
        # rho dx^dim, multiplied in this order ((rho dx) dx in 2-D, as ever: the energies
        # of diagnostics.csv stay bit-identical)
        self.mass = rho
        for _ in range(self.dim):
            self.mass = self.mass * d.dx
        self.grid = NeighbourGrid(self.st, self.lengths, self.reach)
        self.ppe = PressureSolver(self.st, tol=s.ppe_tol, maxiter=s.ppe_maxiter,
                                  rebuild_every=s.amg_rebuild_every,
                                  rebuild_iters=s.amg_rebuild_iters,
                                  psi0=1.0 / d.dx ** self.dim, relax=s.density_relaxation,
                                  at_step=int(s.pair_density == "step"))
        self.p = p.astype(np.float64).copy()
        self.t = 0.0
        self.step_count = 0
        self.ppe_failures = 0
        self.timers = Timers()
        self._ext = np.zeros(5)
        self.max_speed = 0.0
        self.max_acc = d.gravity
        self.last = StepInfo(0.0, "", 0, 0.0, True)
        self._y_top = self.height - d.dx
        # st.div holds div v^{n+1} of the last step, at the positions it projected at
        # (set by a step that lands on an output time; see divergence_after_projection)
        self._div_of_step = False

    # ----------------------------------------------------------- time step size
    def dt_limits(self) -> dict:
        """{limit: dt (s)} at the current state (:func:`timestep.limits`)."""
        return timestep.limits(self.d, self.cfg.solver, self.max_speed, self.max_acc)

    def choose_dt(self, t_stop: float) -> tuple[float, str, bool]:
        """(dt, its limit, landed), landing exactly on ``t_stop``
        (:func:`timestep.choose`)."""
        return timestep.choose(self.d, self.cfg.solver, self.max_speed, self.max_acc,
                               t_stop - self.t)

    # --------------------------------------------------------------- geometry
    def refresh_geometry(self, interface: bool = True) -> None:
        """Ghosts, neighbours, number density, correction tensors and (``interface``)
        the interface geometry at the current positions.  The diagnostics need no
        interface geometry (the divergence and vorticity read the correction tensors),
        and the next step refreshes all of it at its own positions."""
        st, h = self.st, self.h
        self._div_of_step = False   # a geometry of other positions than the step's r*
        t0 = time.perf_counter()
        boundary.rebuild(st, self.reach, self.periodic)
        self.grid.build()
        self.timers.neighbours += time.perf_counter() - t0
        t0 = time.perf_counter()
        operators.number_density(st, h)      # psi and the smoothed colour
        boundary.fill_ghost_scalars(st)
        # the correction and grad C~ in one pass (their neighbour sums are independent)
        operators.correction_and_gradient(st, h, st.smooth_colour, st.grad_c)
        if not interface:
            self.timers.forces += time.perf_counter() - t0
            return
        surface_tension.flag_interface(st, h, self.cfg.solver.interface_threshold)
        if self.ppe.at_step:
            surface_tension.colour_step_distances(st, self.d.dx)
        boundary.fill_ghost_scalars(st)
        if self.d.sigma > 0:
            surface_tension.curvature(st, h, self.d.dx)
            surface_tension.smooth_curvature(st, h)
        self.timers.forces += time.perf_counter() - t0

    def _gauge(self, p: np.ndarray) -> np.ndarray:
        """Fix the PPE's free constant: p = 0 on the top wall, extrapolated
        hydrostatically from the top row of particles."""
        total, count = top_row_offset(self.st, p, self._y_top, self.height, self.d.gravity)
        if count == 0:
            return p - p.mean()
        return p - total / count

    # ------------------------------------------------------------------- step
    def reorder(self) -> bool:
        """Renumber the particles in row-major order of cells of size h (x fastest).  The
        lattice starts in that order, but the flow scrambles it, and neighbour loops
        then read memory all over the arrays.  Stable sort: deterministic.  Returns
        whether the order changed (the AMG hierarchy, built for the old numbering, is
        dropped)."""
        st, n = self.st, self.st.n_fluid
        x, v = st.fluid_xv()
        key = np.zeros(n, np.int64)
        for a in reversed(range(self.dim)):
            key = key * (int(self.lengths[a] / self.h) + 2) \
                + np.floor(x[:, a] / self.h).astype(np.int64)
        perm = np.argsort(key, kind="stable")
        if np.array_equal(perm, np.arange(n)):
            return False
        self.ids = self.ids[perm]
        self.colour, self.rho = self.colour0[self.ids], self.rho0[self.ids]
        self.p = self.p[perm]
        mu = np.where(self.colour == 1, self.d.mu_heavy, self.d.mu_light)
        st.load(x[perm], v[perm], self.colour, self.rho, mu, self.p)
        self.ppe.hierarchy = None
        self.ppe.hierarchy_matrix = None
        return True

    def by_id(self, a: np.ndarray) -> np.ndarray:
        """A per-particle array in slot order -> original particle order."""
        out = np.empty_like(a)
        out[self.ids] = a
        return out

    def _substep_viscosity(self, dt: float, n_sub: int) -> None:
        """v* with the viscous Laplacian advanced in ``n_sub`` explicit sub-steps of
        dt / n_sub (isph/timestep.py), the other accelerations over dt."""
        st, dts = self.st, dt / n_sub
        viscosity.start_substeps(st, dts)
        u, out = st.vsub, st.vstar
        for _ in range(n_sub - 1):
            boundary.fill_ghost_velocity_noslip(st, u)
            viscosity.viscous_substep(st, self.h, dts, u, out)
            u, out = out, u
        viscosity.finish_substeps(st, u, dt)

    def step(self, t_stop: float) -> StepInfo:
        st, h, s, d = self.st, self.h, self.cfg.solver, self.d
        if s.sort_every and self.step_count and self.step_count % s.sort_every == 0:
            t0 = time.perf_counter()
            self.reorder()
            self.timers.neighbours += time.perf_counter() - t0
        dt, limit, landed = self.choose_dt(t_stop)
        dt_relax = timestep.relaxation_step(
            dt, timestep.natural_step(d, s, self.max_speed, self.max_acc)[0])
        predict_positions(st, dt)
        self.refresh_geometry()
        t0 = time.perf_counter()
        boundary.fill_ghost_velocity_noslip(st, st.v)
        rho_mean = 0.5 * (d.rho_light + d.rho_heavy)
        divfree = s.viscous_form == "divfree"  # its pair form carries the full stress itself
        viscosity.viscous_and_gravity(st, h, d.gravity, int(divfree),
                                      int(s.viscous_stress == "full" and not divfree), rho_mean)
        if d.sigma > 0:
            surface_tension.add_surface_force(st, d.sigma, int(s.density_scaled_csf), rho_mean)
        n_sub = timestep.viscous_substeps(d, s, dt)
        if n_sub == 1:
            viscosity.intermediate_velocity(st, dt)
        else:
            self._substep_viscosity(dt, n_sub)
        boundary.fill_ghost_vstar(st)
        self.timers.forces += time.perf_counter() - t0
        p, info = self.ppe.solve(h, dt, self.p, dt_relax)
        self.timers.ppe_assembly += info.t_assemble
        self.timers.amg_setup += info.t_setup
        self.timers.krylov += info.t_solve
        t0 = time.perf_counter()
        self.p = self._gauge(p)
        self.ppe.set_pressure(self.p)
        boundary.fill_ghost_pressure(st, dt)
        project_velocity(st, self.ppe.at_step, h, dt)
        if landed:
            self._velocity_divergence()   # the diagnostics', while this geometry is at hand
            self._div_of_step = True
        advect(st, dt)
        if s.shifting > 0:
            if s.shifting_velocity_correction:
                boundary.fill_ghost_velocity_noslip(st, st.v)
            shifting.compute_shift(st, s.shifting, self.max_speed * dt, s.shifting_max * d.dx,
                                   int(s.shifting_interface == "tangential"),
                                   int(s.shifting_velocity_correction), h)
            shifting.apply_shift(st, SHIFT_WALL_MARGIN * d.dx, int(self.periodic))
        if self.periodic:
            wrap_periodic(st)
        extremes(st, int(self.periodic), self._ext)
        self.timers.correction += time.perf_counter() - t0
        self.t += dt
        self.step_count += 1
        self.max_speed, self.max_acc = float(self._ext[0]), float(self._ext[1])
        self.ppe_failures = 0 if info.converged else self.ppe_failures + 1
        self.last = StepInfo(dt, limit, info.iterations, info.residual, info.converged,
                             landed)
        self.check_health()
        return self.last

    def check_health(self) -> None:
        """The divergence watchdog (raises :class:`Diverged`)."""
        s, d = self.cfg.solver, self.d
        if self._ext[2] > 0:
            raise Diverged(f"non-finite values in {int(self._ext[2])} particles")
        if self._ext[3] > 0:
            raise Diverged(f"{int(self._ext[3])} particles left the box")
        scale, name = math.sqrt(max(d.gravity, 0.0) * self.width), "sqrt(gH)"
        if scale == 0 and d.sigma > 0:  # no gravity: the capillary speed
            scale = math.sqrt(d.sigma / (0.5 * (d.rho_light + d.rho_heavy) * self.width))
            name = "sqrt(sigma/(rho_mean H))"
        if scale > 0 and self.max_speed > s.max_speed_factor * scale:
            raise Diverged(f"max speed {self.max_speed:.3g} m/s exceeds "
                           f"{s.max_speed_factor:g} {name} = {s.max_speed_factor * scale:.3g}")
        if self.ppe_failures >= s.ppe_fail_limit:
            raise Diverged(f"the PPE missed its tolerance {self.ppe_failures} steps in a row "
                           f"(last relative residual {self.last.ppe_residual:.2e})")

    # ------------------------------------------------------------ host views
    def divergence_after_projection(self) -> np.ndarray:
        """div v (1/s) of the fluid particles (slot order) after the last projection (and
        before a shift's velocity correction, which is off by default), by the
        corrective divergence (seed eq. (5)): at the positions r* where that step
        projected (eq. (19)), with its neighbours and correction tensors, when the step
        landed on an output time: it computes it then, for a fifth of what a geometry
        at r^{n+1} would add (neighbour search, number density, correction: at 100x200
        2.8 ms against 10.1 + 2.8 ms, the best of 3 x 30 calls; before this release
        every output made that geometry).  Otherwise (the initial state, a stop
        between output times) at the current positions, on a geometry refreshed for
        it.  r* and r^{n+1} differ by (v^{n+1} - v^n) dt / 2 plus the shift, far
        below h."""
        if not self._div_of_step:
            self.refresh_geometry(interface=False)
            self._velocity_divergence()
        return self.st.div.to_numpy()[: self.st.n_fluid]

    def _velocity_divergence(self) -> None:
        """st.div = div v on the current geometry (its ghosts take R v of their source:
        boundary's module docstring)."""
        boundary.fill_ghost_velocity_reflected(self.st, self.st.v)
        operators.divergence_field(self.st, self.st.v, self.st.div, self.h)

    @property
    def y_spike(self) -> float:
        """Lowest height (y in 2-D, z in 3-D) of the heavy phase after the last step (m)."""
        return float(self._ext[4])

    @property
    def t_star(self) -> float:
        return self.t / self.d.time_unit

    def fluid_arrays(self) -> dict:
        """Host copies in original particle order: x, y (, z), vx, vy (, vz) (m, m/s),
        p (Pa), phase; the vertical is y in 2-D and z in 3-D."""
        st = self.st
        x, v = (self.by_id(a) for a in st.fluid_xv())
        out = {}
        for a, name in enumerate("xyz"[:self.dim]):
            out[name] = x[:, a].copy()
        for a, name in enumerate(("vx", "vy", "vz")[:self.dim]):
            out[name] = v[:, a].copy()
        out["p"] = self.by_id(self.p)
        out["phase"] = self.colour0.copy()
        return out

    # ------------------------------------------------------------ checkpoints
    def get_state(self) -> dict:
        """Everything needed to continue bit-for-bit (see :mod:`output`)."""
        st = self.st
        x, v = st.fluid_xv()
        return {"x": x, "v": v, "p": self.p.copy(),
                "t": self.t, "step": self.step_count, "max_speed": self.max_speed,
                "max_acc": self.max_acc, "ppe_failures": self.ppe_failures,
                "ids": self.ids.copy(),
                "ppe": self.ppe.state()}

    def set_state(self, state: dict) -> None:
        st, n = self.st, self.st.n_fluid
        d = self.d
        self.ids = np.asarray(state.get("ids", np.arange(n)))
        self.colour, self.rho = self.colour0[self.ids], self.rho0[self.ids]
        mu = np.where(self.colour == 1, d.mu_heavy, d.mu_light)
        st.load(state["x"], state["v"], self.colour, self.rho, mu, state["p"])
        self.p = np.asarray(state["p"], dtype=np.float64).copy()
        self.t = float(state["t"])
        self.step_count = int(state["step"])
        self.max_speed = float(state["max_speed"])
        self.max_acc = float(state["max_acc"])
        self.ppe_failures = int(state["ppe_failures"])
        self.ppe.restore(state["ppe"])
        self._div_of_step = False      # st.div is not this state's

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """End the simulation (idempotent; the object is unusable afterwards): its
        particle state and neighbour grid go back to the pool of idle fields
        (sph/particles.py), where the next simulation of the same shape finds them
        with their kernels compiled.  The run loop calls it when a run ends, however
        it ends, so that many runs in one process (the Python API, a notebook) keep
        the memory flat.  Host arrays taken before (fluid_arrays, get_state) stay."""
        grid, st = getattr(self, "grid", None), getattr(self, "st", None)
        self.grid = self.st = None  # a use after close fails here, not in another run
        if grid is not None:
            grid.close()
        if st is not None:
            st.close()
