"""Continuum Surface Force (Brackbill, Kothe & Zemach 1992), seed paper section II.C.

    f_S = sigma kappa n delta_S                    eq. (11)
    C~_i = sum_j W_ij C_j / sum_j W_ij             eq. (12)  smoothed colour (computed
                                                   with psi: operators.number_density)
    n = grad C~ / |grad C~|                        eq. (13)  corrective gradient, eq. (5)
    kappa = -div n                                 eq. (14)
    delta_S ~ |grad C~|                            [21]

A particle is an *interface particle* when |grad C~| h exceeds ``interface_threshold``
(0.1 by default).  Across a sharp colour step the smoothed colour ramps over the support
(about 4h): on the lattice (h = dx) |grad C~| h is 0.37 on the row next to the step, 0.12
on the second and 0.011 on the third, so 0.1 keeps the two rows on each side that carry
most of the delta function (the second only 20 % above the threshold: in a disordered
flow it may flicker in and out), and drops the bulk where
|grad C~| is round-off and its direction is noise.  The curvature uses only the normals of
interface particles, with the moment matrix of eq. (5) rebuilt over that subset so that
the divergence stays exact for a linearly varying normal.  That divergence is the
curvature of the level set of C~ where the fit evaluates it, up to a band's width from
the interface; it is carried to the interface (the step of the colour C, not the
C~ = 1/2 level) as a sphere's or a circle's curvature would be (see ``curvature``),
which removes the bias of a band that is one-sided on a particle scale.

Force distribution: with ``density_scaled_csf`` the volume force is weighted by
2 rho_i / (rho_l + rho_h) (Brackbill's density-scaled delta), so both phases get the same
acceleration sigma kappa grad C~ * 2/(rho_l + rho_h).  Plain CSF divides f_S by rho_i,
which at a density ratio of 100 accelerates the light side 100 times more than the heavy
side for the same force and drives spurious currents there.
"""

import taichi as ti

from ..sph.kernel import kernel_w
from ..sph.operators import grad_w, gradient

# Guards of the curvature's moment matrix M, which is summed over the interface
# neighbours only (a band a few rows wide), so it is far from the identity of a
# full support (det 1, trace d = 2 or 3) and smaller guards than twins.MOMENT_DET_MIN
# apply:
# CURVATURE_DET_MIN, of det M (full-support value 1): below it the band is too thin or
#   one-sided to invert M, and the isotropic estimate div n = d tr(G) / tr(M) is used;
# CURVATURE_TRACE_MIN, of tr M (full-support value d): below it particle i has
#   (almost) no interface neighbours, and its raw curvature is 0.
CURVATURE_DET_MIN = 1e-3
CURVATURE_TRACE_MIN = 1e-6
# CURVATURE_OFFSET_MAX, of |kappa_i d_i| / (dim - 1), the distance from where kappa_i is
#   evaluated to the interface as a fraction of the radius of curvature (see
#   curvature): a band a few h wide on a radius of a few h (a drop of two or three
#   particles across) leaves the correction itself uncertain, and it amplifies the noise
#   of kappa, so it is capped at half the radius, kappa times 2/3 to 2.
CURVATURE_OFFSET_MAX = 0.5
# STEP_DISTANCE_MIN, of dx: the least distance to the colour step a particle is given
#   (colour_step_distances).  A particle whose nearest unlike neighbour lies less than
#   dx/2 away along n (compressed or mixed) would otherwise get no weight, or a negative
#   one, in its pair densities; a twentieth of a spacing keeps it counted.
STEP_DISTANCE_MIN = 0.05


@ti.func
def unlike_along_normal(st: ti.template(), i: ti.i32, n):
    """(1, its distance along the unit vector n (m)) for the nearest neighbour of particle
    i of the other phase, (0, 0) if i has none: where the colour step is (it lies half a
    spacing short of that particle)."""
    found = 0
    best = 0.0      # the nearest unlike neighbour's squared distance (m^2)
    dn = 0.0
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        if st.colour[st.src[j]] != st.colour[i]:
            r2 = (st.x[j] - st.x[i]).norm_sqr()
            if found == 0 or r2 < best:
                found = 1
                best = r2
                dn = ti.abs((st.x[j] - st.x[i]).dot(n))
    return ti.Vector([ti.cast(found, ti.f64), dn])


@ti.kernel
def colour_step_distances(st: ti.template(), dx: ti.f64):
    """st.step_dist = each particle's distance (m) to the colour step along grad C~, for the
    particles with a neighbour of the other phase (else 0), at least STEP_DISTANCE_MIN dx
    (pressure.pair_density: step)."""
    for i in range(st.n_fluid):
        d = 0.0
        g = st.grad_c[i]
        gn = g.norm()
        if gn > 0.0:
            u = unlike_along_normal(st, i, g / gn)
            if u[0] > 0.0:
                d = ti.max(u[1] - 0.5 * dx, STEP_DISTANCE_MIN * dx)
        st.step_dist[i] = d


@ti.func
def _flag(st: ti.template(), i: ti.i32, h: ti.f64, threshold: ti.f64):
    """The interface flag and the unit normal of eq. (13) of particle i from st.grad_c
    (grad C~, 1/m): on the interface where |grad C~| h > threshold
    (solver.interface_threshold)."""
    g = st.grad_c[i]
    gn = g.norm()
    st.interface[i] = 0
    st.normal[i] = ti.Vector.zero(ti.f64, st.dim)
    if gn * h > threshold:
        st.interface[i] = 1
        st.normal[i] = g / gn


@ti.kernel
def interface_normals(st: ti.template(), h: ti.f64, threshold: ti.f64):
    """grad C~ (1/m) by eq. (5), the interface flag and the unit normal, eq. (13)."""
    for i in range(st.n_fluid):
        st.grad_c[i] = gradient(st, st.smooth_colour, i, h)
        _flag(st, i, h, threshold)


@ti.kernel
def flag_interface(st: ti.template(), h: ti.f64, threshold: ti.f64):
    """The flags and normals of :func:`interface_normals` from a grad C~ already in
    st.grad_c (the time step's: operators.correction_and_gradient)."""
    for i in range(st.n_fluid):
        _flag(st, i, h, threshold)


@ti.kernel
def curvature(st: ti.template(), h: ti.f64, dx: ti.f64):
    """kappa_i = -div n over interface neighbours only (1/m), eq. (14), carried from the
    level set where it is evaluated to the interface; dx is the particle spacing (m)."""
    for i in range(st.n_fluid):
        kappa = 0.0
        if st.interface[i]:
            m = ti.Matrix.zero(ti.f64, st.dim, st.dim)
            g = ti.Matrix.zero(ti.f64, st.dim, st.dim)  # sum (n_j - n_i) (x) grad W / psi_j
            wsum = 0.0         # sum |grad W_ij| / psi_j over the interface neighbours
            csum = ti.Vector.zero(ti.f64, st.dim)   # ... of those weights times x_j - x_i
            for k in range(st.n_nbr[i]):
                j = st.nbr[i, k]
                if st.interface[j]:
                    gw = grad_w(st, i, j, h) / st.psi[j]
                    m += (st.x[j] - st.x[i]).outer_product(gw)
                    g += (st.normal[j] - st.normal[i]).outer_product(gw)
                    wn = gw.norm()
                    wsum += wn
                    csum += wn * (st.x[j] - st.x[i])
            det = m.determinant()
            div = 0.0
            if ti.abs(det) > CURVATURE_DET_MIN:
                # grad n = g M^{-1}; div n = trace
                div = (g @ m.inverse()).trace()
            else:
                tr = m.trace()
                if tr > CURVATURE_TRACE_MIN:
                    div = st.dim * g.trace() / tr
            kappa = -div
            unlike = unlike_along_normal(st, i, st.normal[i])
            if unlike[0] > 0.0:
                # Carry kappa to the interface.  -div n is the curvature of the level sets
                # near x_i, evaluated where the fit's weights sit: at the |grad W|-weighted
                # centroid c_i of the interface neighbours, which is off x_i wherever the
                # band is one-sided.  The colour step lies half a spacing short of the
                # nearest unlike particle, so it is d_i = (that particle's distance along
                # n - dx/2) from x_i along n (ahead of a light particle, behind a heavy
                # one), and d_i - c_i . n from c_i.  (The distance along n, not the
                # straight one: on staggered shells the nearest unlike particle is off
                # the normal, and the straight distance made kappa's spread 2.6 times
                # larger.)  A circle or sphere of radius R has curvature (dim-1)/r on the
                # level set at r, which gives kappa_I = kappa_i / (1 - kappa_i d /
                # (dim-1)); for a 3-D cylinder that is half the correction it needs, for
                # a saddle none.  Measured on a sphere at R = 7.5 dx (the 3-D drop at 30
                # across), where the shell at R - 1.5 dx is on the interface and the one
                # at R + 1.5 dx is not (|grad C~| h 0.149 vs 0.096): the band's mean kappa
                # from +4.2 % to +0.5 % of 2/R, its spread from 2.0 % to 0.3 %; on the
                # 2-D rings at 60 across from +0.15..0.30 % to +0.08..0.18 % of 1/R.
                d_i = unlike[1] - 0.5 * dx
                if st.colour[i] == 1:
                    d_i = -d_i
                if wsum > 0.0:
                    d_i -= (csum / wsum).dot(st.normal[i])
                shift = kappa * d_i / (st.dim - 1)
                shift = ti.min(ti.max(shift, -CURVATURE_OFFSET_MAX), CURVATURE_OFFSET_MAX)
                kappa = kappa / (1.0 - shift)
        st.curvature_raw[i] = kappa


@ti.kernel
def smooth_curvature(st: ti.template(), h: ti.f64):
    """kappa_i <- sum_j kappa_j |grad C~_j| W_ij / sum_j |grad C~_j| W_ij over the
    interface neighbours j (and i itself if it is one).

    Two reasons.  The divergence of the normal differentiates a field that is itself a
    derivative of a step, so the raw curvature carries particle-scale noise; weighting by
    |grad C~| (the delta function) lets the particles nearest the 0.5 level, whose normals
    are the most accurate, dominate.  And it extends kappa to the particles in the tails
    of |grad C~| below the interface threshold: the force sigma kappa grad C~ must act on
    them too, or the delta function loses the part of its unit integral that lies in the
    tails (measured: the Laplace jump of a drop came out 7 % low without it)."""
    for i in range(st.n_fluid):
        kappa = 0.0
        num = 0.0
        den = 0.0
        if st.interface[i]:
            w0 = kernel_w(0.0, h, st.dim) * st.grad_c[i].norm()
            num = w0 * st.curvature_raw[i]
            den = w0
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            if st.interface[j]:
                w = kernel_w((st.x[i] - st.x[j]).norm(), h, st.dim) * st.grad_c[j].norm()
                num += w * st.curvature_raw[st.src[j]]
                den += w
        if den > 0.0:
            kappa = num / den
        st.curvature[i] = kappa


@ti.kernel
def add_surface_force(st: ti.template(), sigma: ti.f64, scaled: ti.i32, rho_mean: ti.f64):
    """acc_i += f_S / rho_i with f_S = sigma kappa grad C~ (eq. (11), delta_S n = grad C~),
    on every particle that has a curvature (interface particles and their neighbours)."""
    for i in range(st.n_fluid):
        if st.curvature[i] != 0.0:
            f = sigma * st.curvature[i] * st.grad_c[i]
            if scaled:
                st.acc[i] += f / rho_mean
            else:
                st.acc[i] += f / st.rho[i]
