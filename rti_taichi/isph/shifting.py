"""Artificial particle displacement (Xu, Stansby & Laurence 2009, J. Comput. Phys. 228).

After the advection of eq. (20) each particle is moved by

    dr_i = C alpha sum_j (rbar_i^2 / r_ij^2) e_ij,   alpha = U_max dt,

where rbar_i is the mean distance to the neighbours and e_ij = x_ij / r_ij, which pushes
particles from crowded to sparse regions and keeps the distribution close to uniform
(the seed paper's remedy for "particle disorderness and fracture", section II.D).

Two-phase remedy: on interface particles (|grad C~| h above the CSF threshold) the
displacement is made tangential, dr -= (dr . n) n, so shifting never carries a particle
across the interface and never smears it.  The shift is capped at ``shifting_max * dx``
per step, and it may not push a particle through a wall.

A shift moves a particle, not the fluid: left alone, the particle would carry its velocity
to a place where the flow is different, an error of dr . grad v every step that acts as
an artificial viscosity (it grows with C and with the number of steps).  As Xu et al.
(2009, section 3.3) do, the velocity is corrected to first order, v_i += (grad v)_i . dr_i,
with the corrective gradient of eq. (5) (``solver.shifting_velocity_correction``).
"""

import taichi as ti

from ..sph.operators import velocity_gradient
from ..sph.twins import R_COINCIDENT


@ti.kernel
def compute_shift(st: ti.template(), coeff: ti.f64, umax_dt: ti.f64, max_shift: ti.f64,
                  tangential: ti.template(), correct_velocity: ti.template(), h: ti.f64):
    """st.shift = dr_i (m) and st.shift_dv = (grad v)_i . dr_i (m/s); the ghosts' velocities
    must be filled (no-slip) when correct_velocity is set.  ``tangential`` and
    ``correct_velocity`` (0 or 1) are compile-time: the velocity gradient's code is
    compiled only where it is used (it was half of this kernel's compile time, at every
    start-up, with the correction off by default; benchmarks/HISTORY.md)."""
    for i in range(st.n_fluid):
        nn = st.n_nbr[i]
        d = ti.Vector.zero(ti.f64, st.dim)
        if nn > 0:
            rsum = 0.0
            for k in range(nn):
                rsum += (st.x[i] - st.x[st.nbr[i, k]]).norm()
            rbar = rsum / nn
            acc = ti.Vector.zero(ti.f64, st.dim)
            for k in range(nn):
                xij = st.x[i] - st.x[st.nbr[i, k]]
                r = xij.norm()
                if r > R_COINCIDENT * h:   # coincident pairs push nowhere
                    acc += rbar * rbar / (r * r * r) * xij
            d = coeff * umax_dt * acc
            if ti.static(tangential):
                if st.interface[i]:
                    n = st.normal[i]
                    d -= d.dot(n) * n
            dn = d.norm()
            if dn > max_shift:
                d *= max_shift / dn
        dv = ti.Vector.zero(ti.f64, st.dim)
        if ti.static(correct_velocity):
            if nn > 0:
                dv = velocity_gradient(st, i, h) @ d
        st.shift[i] = d
        st.shift_dv[i] = dv


@ti.kernel
def apply_shift(st: ti.template(), margin: ti.f64, periodic: ti.i32):
    """x += shift, v += shift_dv, kept within ``margin`` (m) of the walls of st.box (the
    horizontal axes are not walls when ``periodic``)."""
    box = st.box[None]
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for i in range(st.n_serial[None]):
        st.v[i] += st.shift_dv[i]
        x = st.x[i] + st.shift[i]
        for a in ti.static(range(st.dim)):
            wall = 1
            if ti.static(a < st.dim - 1):   # a horizontal axis: walls unless periodic
                wall = 1 - periodic
            if wall:
                # a shift is a smoothing move, not dynamics: it must not cross a wall
                x[a] = ti.min(ti.max(x[a], ti.min(margin, st.x[i][a])),
                              ti.max(box[a] - margin, st.x[i][a]))
        st.x[i] = x
