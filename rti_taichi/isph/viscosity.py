"""Predictor accelerations: viscous stress and gravity, eqs. (10) and (16).

The viscous force is div T with T = mu (grad v + grad v^T), eq. (10).  With div v = 0 it
splits into div(mu grad v) + (grad v)^T . grad mu.  The first part is a pairwise
Laplacian with the harmonic pair viscosity mu_ij = 2 mu_i mu_j / (mu_i + mu_j), which
keeps the shear-stress flux continuous where the viscosity jumps (Cleary's form).  The
second part is zero inside each phase and lives in the interface band, where the
viscosity ratio is not 1; ``solver.viscous_stress: full`` (default) adds it as the
product of the corrective gradients of v and mu at the particle, ``laplacian`` drops it
(the earlier releases; at 100 x 200 it put the linear growth of the ratio-5 case 1.6 %
above the exact solution, against 0.2 % with it, tests/test_growth_rate.py).

Two Laplacians are available (``solver.viscous_form``):

* ``morris`` (default): the renormalised Brookshaw/Morris form applied per component,
  lap v_i = 2 (d/D_i) sum_j (v_i - v_j) F_ij / psi_j -- exact for quadratic fields
  because it needs only the second moments of the stencil, which are isotropic on the
  initial square lattice.
* ``divfree``: the seed paper's form for divergence-free fields (Monaghan & Gingold),
  2 (d+2) (d/D_i) sum_j (v_ij . x_ij) F_ij x_ij / (r_ij^2 psi_j).  Its accuracy rests on
  the *fourth* moments of the stencil, which a square lattice with h = dx makes far from
  isotropic: for v = (x^2 - y^2, -2xy) (lap v = 0) it returns 1.35 instead of 0, and for
  v = (y^2, x^2) 1.66 instead of 2 (tests/test_operators.py measures both).  It is kept
  for comparison with the paper.
"""

import taichi as ti

from ..sph.kernel import kernel_f


@ti.func
def _down(st: ti.template(), gravity: ti.f64):
    """The gravity vector (0, -g) or (0, 0, -g) (m/s^2): the vertical is the last axis."""
    g = ti.Vector.zero(ti.f64, st.dim)
    g[st.dim - 1] = -gravity
    return g


@ti.kernel
def viscous_and_gravity(st: ti.template(), h: ti.f64, gravity: ti.f64, divfree: ti.i32,
                        full_stress: ti.i32, rho_interface: ti.f64):
    """acc_i = (1/rho) div(T)_i + g, with g = -gravity along the vertical, the last
    axis (m/s^2), T of eq. (10).
    Needs no-slip ghost velocities (boundary.fill_ghost_velocity_noslip).

    full_stress adds (grad v)^T . grad mu, the part of div(mu (grad v + grad v^T)) that
    the pairwise Laplacian (div(mu grad v)) leaves out where mu varies; grad mu and grad v
    are the corrective gradients of eq. (5) at i, from the same neighbour loop.  That part
    is an interfacial force smeared over the band, and it is divided by rho_interface
    (kg/m^3, the phases' mean density), not rho_i, like the density-scaled CSF force: over
    1/rho_i a light particle next to the heavy phase would feel an explicit diffusion of
    strength (mu_h - mu_l)/rho_l, 100 nu at density ratio 100, far past the viscous time
    step limit (the ratio-100 case diverged at t* = 0.95)."""
    for i in range(st.n_fluid):
        s = ti.Vector.zero(ti.f64, st.dim)
        g_mu = ti.Vector.zero(ti.f64, st.dim)
        g_v = ti.Matrix.zero(ti.f64, st.dim, st.dim)
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            xij = st.x[i] - st.x[j]
            r2 = xij.norm_sqr()
            mu_ij = 2.0 * st.mu[i] * st.mu[j] / (st.mu[i] + st.mu[j])
            f = kernel_f(ti.sqrt(r2), h, st.dim) / st.psi[j]
            vij = st.v[i] - st.v[j]
            if divfree:
                s += (st.dim + 2) * mu_ij * vij.dot(xij) * f / r2 * xij
            else:
                s += mu_ij * vij * f
            if full_stress:
                # operators.gradient and velocity_gradient, inlined: calling them would
                # cost two more neighbour loops.  grad_i W_ij / psi_j = f x_ij.
                g_mu -= (st.mu[i] - st.mu[j]) * f * xij
                g_v -= vij.outer_product(f * xij)
        lap = 2.0 * st.lap_norm[i] * s / st.rho[i]
        st.visc[i] = lap
        acc = lap + _down(st, gravity)
        if full_stress:
            c = st.corr[i]
            acc += (g_v @ c.transpose()).transpose() @ (c @ g_mu) / rho_interface
        st.acc[i] = acc


@ti.func
def _morris_laplacian(st: ti.template(), u: ti.template(), i: ti.i32, h: ti.f64):
    """(1/rho_i) div(mu grad u)_i with the renormalised Morris form (m/s^2 for u in m/s),
    as in viscous_and_gravity."""
    s = ti.Vector.zero(ti.f64, st.dim)
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        mu_ij = 2.0 * st.mu[i] * st.mu[j] / (st.mu[i] + st.mu[j])
        s += mu_ij * (u[i] - u[j]) * kernel_f((st.x[i] - st.x[j]).norm(), h, st.dim) / st.psi[j]
    return 2.0 * st.lap_norm[i] * s / st.rho[i]


@ti.kernel
def viscous_substep(st: ti.template(), h: ti.f64, dt_sub: ti.f64, u: ti.template(),
                    out: ti.template()):
    """One explicit viscous sub-step out = u + dt_sub (1/rho) div(mu grad u) over the
    fluid (isph/timestep.py); ``u`` needs its no-slip ghost values."""
    for i in range(st.n_fluid):
        out[i] = u[i] + dt_sub * _morris_laplacian(st, u, i, h)


@ti.kernel
def start_substeps(st: ti.template(), dt_sub: ti.f64):
    """The first viscous sub-step from the Laplacian of v^n that viscous_and_gravity left
    in ``visc``: vsub = v + dt_sub visc."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.vsub[i] = st.v[i] + dt_sub * st.visc[i]


@ti.kernel
def finish_substeps(st: ti.template(), u: ti.template(), dt: ti.f64):
    """v* = u + (f/rho - visc) dt: the sub-stepped viscous velocity ``u`` plus every other
    acceleration of eq. (16) over the whole step (acc less its viscous Laplacian)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.vstar[i] = u[i] + (st.acc[i] - st.visc[i]) * dt


@ti.kernel
def intermediate_velocity(st: ti.template(), dt: ti.f64):
    """v* = v^n + (f/rho) dt, eq. (16)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.vstar[i] = st.v[i] + st.acc[i] * dt
