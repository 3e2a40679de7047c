"""Multiple Boundary Tangent (MBT) walls: mirror particles across the box walls.

Yildiz, Rook & Suleman (2009) MBT: every fluid particle within the kernel support 3h of
a wall is mirrored across it, and particles near a corner are also reflected across both
walls, so that every fluid particle sees a full kernel support.  With periodic sides
(`case.sides: periodic`) the left/right walls are replaced by periodic images.

What a ghost carries depends on the operator that reads it (``refl`` records which axes
were reflected):

* viscous stress, no slip:   v_g = 2 v_wall - v_src = -v_src
* divergence of v* (PPE right-hand side and the div-error diagnostic): the ghost copies
  its source's velocity (an even extension).  The wall-normal flux is then carried by
  the Neumann condition below, not by the divergence, and a uniform v* (a fluid at rest
  under gravity, v* = g dt) has exactly zero discrete divergence, walls and corners
  included.  (An odd, no-slip extension here would see a jump of 2 v* across the wall
  and put a spurious source into the PPE along every wall.)
* pressure: the Neumann condition of eq. (19), grad p . n = (rho/dt) v* . n, integrated
  across the mirror:  p_g = p_src + rho_src v*_src . (x_g - x_src) / dt.  At rest
  v* = g dt and this is exactly the hydrostatic mirror, so walls hold a fluid at rest.

:func:`make_ghosts` is written for 2-D (the 3 x 3 images of a rectangle); the rest takes
the dimension from ``twins.DIM``.
"""

import taichi as ti

from .particles import ParticleState
from .twins import DIM


@ti.kernel
def make_ghosts(st: ti.template(), width: ti.f64, height: ti.f64, reach: ti.f64,
                periodic: ti.i32) -> ti.i32:
    """Rebuild all ghosts from the fluid positions; returns the ghost count, or -1 on
    overflow.  Serial on purpose: the ghost order then never changes between runs, which
    keeps every neighbour sum, and so the whole run, bit-for-bit reproducible."""
    n = st.n_fluid
    st.n_ghost[None] = 0
    st.nbr_overflow[None] = 0
    ti.loop_config(serialize=True)
    for i in range(n):
        xi = st.x[i]
        # candidate images along x: [original, left, right]; along y: [orig, bottom, top]
        for ax in range(3):
            for ay in range(3):
                if ax == 0 and ay == 0:
                    continue
                gx = xi[0]
                gy = xi[1]
                rx = 0
                ry = 0
                ok = 1
                if ax == 1:
                    ok = ok * (xi[0] < reach)
                    if periodic:
                        gx = xi[0] + width
                    else:
                        gx = -xi[0]
                        rx = 1
                elif ax == 2:
                    ok = ok * (xi[0] > width - reach)
                    if periodic:
                        gx = xi[0] - width
                    else:
                        gx = 2.0 * width - xi[0]
                        rx = 1
                if ay == 1:
                    ok = ok * (xi[1] < reach)
                    gy = -xi[1]
                    ry = 1
                elif ay == 2:
                    ok = ok * (xi[1] > height - reach)
                    gy = 2.0 * height - xi[1]
                    ry = 1
                if ok:
                    count = st.n_ghost[None]
                    g = n + count
                    if count < st.ghost_cap:
                        st.x[g] = ti.Vector([gx, gy])
                        st.src[g] = i
                        st.refl[g] = ti.Vector([rx, ry])
                        st.gdisp[g] = ti.Vector([(gx - xi[0]) * rx, (gy - xi[1]) * ry])
                        st.colour[g] = st.colour[i]
                        st.rho[g] = st.rho[i]
                        st.mu[g] = st.mu[i]
                        st.n_ghost[None] = count + 1
                    else:
                        st.nbr_overflow[None] = 1
    res = st.n_ghost[None]
    if st.nbr_overflow[None]:
        res = -1
    return res


@ti.func
def ghost_velocity_noslip(st: ti.template(), f: ti.template(), g: ti.i32) -> ti.math.vec2:
    s = st.src[g]
    out = f[s]
    if st.refl[g][0] + st.refl[g][1] > 0:
        out = -f[s]
    return out


@ti.kernel
def fill_ghost_scalars(st: ti.template()):
    """Copy number density and smoothed colour from the sources."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        s = st.src[g]
        st.psi[g] = st.psi[s]
        st.smooth_colour[g] = st.smooth_colour[s]
        st.grad_c[g] = st.grad_c[s]
        st.interface[g] = st.interface[s]
        n = st.normal[s]
        r = st.refl[g]
        for c in ti.static(range(DIM)):
            if r[c] == 1:
                n[c] = -n[c]
        st.normal[g] = n


@ti.kernel
def fill_ghost_velocity_noslip(st: ti.template(), f: ti.template()):
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        f[g] = ghost_velocity_noslip(st, f, g)


@ti.kernel
def fill_ghost_velocity_div(st: ti.template(), f: ti.template()):
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        f[g] = f[st.src[g]]


@ti.kernel
def fill_ghost_pressure(st: ti.template(), dt: ti.f64):
    """p_g = p_src + rho_src v*_src . (x_g - x_src) / dt, the Neumann condition of eq. (19)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        s = st.src[g]
        st.p[g] = st.p[s] + st.rho[s] * st.vstar[s].dot(st.gdisp[g]) / dt


def rebuild(st: ParticleState, width: float, height: float, reach: float,
            periodic: bool) -> int:
    count = make_ghosts(st, width, height, reach, int(periodic))
    if count < 0:
        raise RuntimeError(f"ghost capacity {st.ghost_cap} exceeded: the fluid is compressed "
                           "against a wall far beyond its initial spacing")
    return count
