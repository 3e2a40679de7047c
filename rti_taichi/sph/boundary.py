"""Multiple Boundary Tangent (MBT) walls: mirror particles across the box walls.

Yildiz, Rook & Suleman (2009) MBT: every fluid particle within the kernel support 3h of
a wall is mirrored across it, and particles near a corner are also reflected across both
walls, so that every fluid particle sees a full kernel support.  With periodic sides
(`case.sides: periodic`) the left/right walls are replaced by periodic images.

What a ghost carries depends on the operator that reads it (``refl`` records which axes
were reflected):

* viscous stress, no slip:   v_g = 2 v_wall - v_src = -v_src
* divergence of v* (PPE right-hand side): v*_g = R v^n_src + (v*_src - v^n_src), R the
  mirror (the components along the reflected axes reversed).  The level-n velocity,
  which has no normal component at the wall, is extended as a wall-normal field is: its
  normal part odd (continuous through zero at the wall), its tangential part even; the
  step's increment dt a* = v* - v^n is copied (even), so a uniform increment (a fluid
  at rest under gravity, v* = g dt) has exactly zero discrete divergence, walls and
  corners included.  (An odd, no-slip extension of v* would see a jump of 2 v* across
  the wall and put a spurious source into the PPE along every wall; an even copy of
  v^n reads a false divergence wherever the normal velocity changes towards the wall:
  +0.54 in the first row of a unit-strain stagnation flow.)
* divergence of v (the div-error diagnostic): R v_src, as v^n above.
* pressure: the Neumann condition of eq. (19) at the wall, where v^n . n = 0:
  grad p . n = (rho/dt) (v* - v^n) . n = rho a* . n, integrated across the mirror:
  p_g = p_src + rho_src (v*_src - v^n_src) . (x_g - x_src) / dt.  At rest v* - v^n =
  g dt and this is exactly the hydrostatic mirror, so walls hold a fluid at rest.
  (Until 2026-12 the offset used v*_src, so the particles next to a wall had their
  own normal velocity v^n_src . n removed at every step, as if the wall ran through
  them: a divergence-free flow with v . n = 0 on the walls changed by 3.2e-2 of max|v|
  in one projection at 20 across, first order in dx; tests/test_pressure.py.)

Every kernel here works in 2-D and 3-D (the state's ``dim``): mirrors across the faces,
and across two or three of them at the edges and corners of a 3-D box.
"""

import itertools

import taichi as ti

from .neighbours import NeighbourOverflow
from .particles import ParticleState


# The image offsets of a box, one per axis: 0 the particle's own coordinate, 1 its image
# across the low wall (or the periodic copy from the high side), 2 across the high wall;
# every combination but all zeros, first axis outermost.  In 2-D that is the loop
# "for ax in 0..2: for ay in 0..2" of before, so the ghost order (and every neighbour
# sum) is unchanged; in 3-D the 26 images of faces, edges and corners.
_IMAGES = {dim: [o for o in itertools.product(range(3), repeat=dim) if any(o)]
           for dim in (2, 3)}


@ti.kernel
def make_ghosts(st: ti.template(), reach: ti.f64, periodic: ti.i32) -> ti.i32:
    """Rebuild all ghosts from the fluid positions in the box ``st.box``; returns the
    ghost count, or -1 on overflow.  Periodic sides are the horizontal axes (all but the
    last).  Serial on purpose: the ghost order then never changes between runs, which
    keeps every neighbour sum, and so the whole run, bit-for-bit reproducible."""
    n = st.n_fluid
    box = st.box[None]
    st.n_ghost[None] = 0
    st.nbr_overflow[None] = 0
    ti.loop_config(serialize=True)
    for i in range(n):
        xi = st.x[i]
        for o in ti.static(_IMAGES[st.dim]):
            g = xi
            r = ti.Vector.zero(ti.i32, st.dim)
            ok = 1
            for a in ti.static(range(st.dim)):
                if ti.static(o[a] == 1):
                    ok = ok * (xi[a] < reach)
                    if ti.static(a < st.dim - 1):
                        if periodic:
                            g[a] = xi[a] + box[a]
                        else:
                            g[a] = -xi[a]
                            r[a] = 1
                    else:
                        g[a] = -xi[a]
                        r[a] = 1
                elif ti.static(o[a] == 2):
                    ok = ok * (xi[a] > box[a] - reach)
                    if ti.static(a < st.dim - 1):
                        if periodic:
                            g[a] = xi[a] - box[a]
                        else:
                            g[a] = 2.0 * box[a] - xi[a]
                            r[a] = 1
                    else:
                        g[a] = 2.0 * box[a] - xi[a]
                        r[a] = 1
            if ok:
                count = st.n_ghost[None]
                gi = n + count
                if count < st.ghost_cap:
                    st.x[gi] = g
                    st.src[gi] = i
                    st.refl[gi] = r
                    st.gdisp[gi] = (g - xi) * ti.cast(r, ti.f64)
                    st.colour[gi] = st.colour[i]
                    st.rho[gi] = st.rho[i]
                    st.mu[gi] = st.mu[i]
                    st.n_ghost[None] = count + 1
                else:
                    st.nbr_overflow[None] = 1
    res = st.n_ghost[None]
    if st.nbr_overflow[None]:
        res = -1
    return res


@ti.func
def ghost_velocity_noslip(st: ti.template(), f: ti.template(), g: ti.i32):
    s = st.src[g]
    out = f[s]
    if st.refl[g].sum() > 0:
        out = -f[s]
    return out


@ti.kernel
def fill_ghost_scalars(st: ti.template()):
    """Copy number density, smoothed colour and the interface geometry from the
    sources (normals mirrored)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        s = st.src[g]
        st.psi[g] = st.psi[s]
        st.smooth_colour[g] = st.smooth_colour[s]
        st.step_dist[g] = st.step_dist[s]
        st.grad_c[g] = st.grad_c[s]
        st.interface[g] = st.interface[s]
        st.normal[g] = mirrored(st, st.normal, g)


@ti.func
def mirrored(st: ti.template(), f: ti.template(), g: ti.i32):
    """R f_src of ghost ``g``: its source's vector with the components along the axes it
    was reflected across reversed (a periodic copy keeps them)."""
    out = f[st.src[g]]
    r = st.refl[g]
    for c in ti.static(range(st.dim)):
        if r[c] == 1:
            out[c] = -out[c]
    return out


@ti.kernel
def fill_ghost_velocity_noslip(st: ti.template(), f: ti.template()):
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        f[g] = ghost_velocity_noslip(st, f, g)


@ti.kernel
def fill_ghost_vstar(st: ti.template()):
    """v*_g = R v^n_src + (v*_src - v^n_src) (m/s; module docstring), with st.v = v^n."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        s = st.src[g]
        st.vstar[g] = mirrored(st, st.v, g) + (st.vstar[s] - st.v[s])


@ti.kernel
def fill_ghost_velocity_reflected(st: ti.template(), f: ti.template()):
    """f_g = R f_src: the divergence's extension of a velocity (module docstring)."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        f[g] = mirrored(st, f, g)


@ti.func
def neumann_offset(st: ti.template(), g: ti.i32, dt: ti.f64) -> ti.f64:
    """p_g - p_src (Pa) of ghost ``g``: rho_src (v*_src - v^n_src) . (x_g - x_src) / dt, the
    Neumann condition of eq. (19) at the wall (module docstring), with st.v = v^n."""
    s = st.src[g]
    return st.rho[s] * (st.vstar[s] - st.v[s]).dot(st.gdisp[g]) / dt


@ti.kernel
def fill_ghost_pressure(st: ti.template(), dt: ti.f64):
    """p_g = p_src + the Neumann offset (:func:`neumann_offset`), with st.v = v^n."""
    ti.loop_config(serialize=True)  # O(n) and cheap: serial beats waking the pool
    for k in range(st.n_ghost[None]):
        g = st.n_fluid + k
        st.p[g] = st.p[st.src[g]] + neumann_offset(st, g, dt)


def rebuild(st: ParticleState, reach: float, periodic: bool) -> int:
    """All ghosts of the box ``st.box`` (ParticleState.set_box)."""
    count = make_ghosts(st, reach, int(periodic))
    if count < 0:
        # the run stops as for a neighbour overflow (diverged, with its checkpoint), not
        # as a bug; the capacity is sized from the case (config.bounds.ghost_capacity)
        raise NeighbourOverflow(f"more than the {st.ghost_cap} wall ghosts the case is sized "
                                f"for: the fluid is compressed against a wall far beyond its "
                                f"initial spacing (a smaller solver.cfl or a larger "
                                f"resolution.nx)")
    return count
