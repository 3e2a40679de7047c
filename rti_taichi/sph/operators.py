"""SPH operators of the seed paper, section II.A.

* number density  psi_i = sum_j W_ij                                       eq. (3)
* corrective gradient  df/dx^k = a^{-1}_{ks} sum_j (f_j - f_i)/psi_j dW_ij/dx^s,
  a_{ks} = sum_j (x_j - x_i)^k / psi_j  dW_ij/dx^s  (exact for linear fields)   eq. (5)
* two corrective second derivatives (eqs. (6)-(7)); both are renormalised by
  D_i = -sum_j (x_ij . grad_i W_ij)/psi_j, whose continuous value is the dimension d, so
  that they are exact for quadratic fields on a symmetric stencil:
    - for pressure (any scalar):  lap f_i = 2 (d/D_i) sum_j (f_i - f_j) F_ij / psi_j,
      with F_ij = x_ij . grad_i W_ij / r_ij^2 (Brookshaw's form);
    - for the velocity, see :mod:`viscosity` (the Morris form per component by default,
      or the paper's divergence-free form).

Here grad_i W_ij = F(r_ij) x_ij with x_ij = x_i - x_j and F = (dW/dr)/r (kernel.kernel_f).
"""

import taichi as ti

from .kernel import kernel_f, kernel_w
from .twins import LAP_NORM_D_MIN, MOMENT_DET_MIN

# The spatial dimension is the particle state's, st.dim (2 or 3), a compile-time constant
# of every kernel: vectors and matrices below have st.dim components; the vorticity (a
# scalar only in 2-D) is the one 2-D-only operator here.


@ti.kernel
def number_density(st: ti.template(), h: ti.f64):
    """psi_i = W(0) + sum_j W_ij over fluid and ghost neighbours, eq. (3) (1/m^d), and in
    the same pass the smoothed colour of eq. (12), C~_i = (W(0) C_i + sum_j W_ij C_j) /
    psi_i (its denominator is psi_i): one loop over the neighbours instead of two."""
    for i in range(st.n_fluid):
        w0 = kernel_w(0.0, h, st.dim)
        s = w0
        num = w0 * st.colour[i]
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            w = kernel_w((st.x[i] - st.x[j]).norm(), h, st.dim)
            s += w
            num += w * st.colour[j]
        st.psi[i] = s
        st.smooth_colour[i] = num / s


@ti.func
def _finish_correction(st: ti.template(), i: ti.i32, m, d_i: ti.f64):
    """Store (and return) the correction of eq. (5) and d/D_i from the moment sums of
    particle i: m = sum_j (x_j - x_i) (x) grad W_ij / psi_j, d_i = -sum_j F_ij r_ij^2 /
    psi_j.  Near singular (|det m| <= twins.MOMENT_DET_MIN, a particle with too few
    neighbours, e.g. flung into a gap) the uncorrected gradient is used; D_i is floored
    at twins.LAP_NORM_D_MIN."""
    corr = ti.Matrix.identity(ti.f64, st.dim)
    if ti.abs(m.determinant()) > MOMENT_DET_MIN:
        corr = m.transpose().inverse()
    st.corr[i] = corr
    st.lap_norm[i] = st.dim / ti.max(d_i, LAP_NORM_D_MIN)
    return corr


@ti.func
def _correct(st: ti.template(), i: ti.i32, h: ti.f64, field: ti.template(),
             with_gradient: ti.template()):
    """The moment sums of particle i in one pass over its neighbours, stored as its
    correction (:func:`_finish_correction`); with ``with_gradient`` also the corrective
    gradient of ``field`` (eq. (5), as :func:`gradient`), returned (else zero): the
    gradient's sum does not need the correction, only its last step does."""
    m = ti.Matrix.zero(ti.f64, st.dim, st.dim)
    d_i = 0.0
    g = ti.Vector.zero(ti.f64, st.dim)
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        xij = st.x[i] - st.x[j]
        r = xij.norm()
        f = kernel_f(r, h, st.dim) / st.psi[j]
        m += (-xij).outer_product(f * xij)
        d_i -= f * r * r
        if ti.static(with_gradient):
            g += (field[j] - field[i]) * f * xij
    return _finish_correction(st, i, m, d_i) @ g


@ti.kernel
def correction_tensor(st: ti.template(), h: ti.f64):
    """The inverse of the transposed moment matrix of eq. (5), and d/D_i for the
    second derivatives (see :func:`_finish_correction`)."""
    for i in range(st.n_fluid):
        _correct(st, i, h, st.psi, False)


@ti.kernel
def correction_and_gradient(st: ti.template(), h: ti.f64, field: ti.template(),
                            out: ti.template()):
    """correction_tensor and the corrective gradient of the scalar ``field`` into
    ``out`` (1/m times field), in one pass over each particle's neighbours."""
    for i in range(st.n_fluid):
        out[i] = _correct(st, i, h, field, True)


@ti.func
def grad_w(st: ti.template(), i: ti.i32, j: ti.i32, h: ti.f64):
    """grad_i W_ij (1/m^3)."""
    xij = st.x[i] - st.x[j]
    return kernel_f(xij.norm(), h, st.dim) * xij


@ti.func
def pair_f(st: ti.template(), i: ti.i32, j: ti.i32, h: ti.f64) -> ti.f64:
    """F_ij = x_ij . grad_i W_ij / r_ij^2 = (dW/dr)/r (1/m^4)."""
    return kernel_f((st.x[i] - st.x[j]).norm(), h, st.dim)


@ti.func
def gradient(st: ti.template(), f: ti.template(), i: ti.i32, h: ti.f64):
    """Corrective gradient of the scalar field f at fluid particle i, eq. (5)."""
    g = ti.Vector.zero(ti.f64, st.dim)
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        g += (f[j] - f[i]) / st.psi[j] * grad_w(st, i, j, h)
    return st.corr[i] @ g


@ti.func
def divergence(st: ti.template(), v: ti.template(), i: ti.i32, h: ti.f64) -> ti.f64:
    """Corrective divergence of the vector field v at fluid particle i, eq. (5)."""
    s = 0.0
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        s += (v[j] - v[i]).dot(st.corr[i] @ grad_w(st, i, j, h)) / st.psi[j]
    return s


@ti.func
def velocity_gradient(st: ti.template(), i: ti.i32, h: ti.f64):
    """Corrective gradient of st.v at fluid particle i, eq. (5): G[a, b] = dv_a/dx_b
    (1/s).  Wall ghosts must hold the velocity the caller wants mirrored."""
    g = ti.Matrix.zero(ti.f64, st.dim, st.dim)
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        g += (st.v[j] - st.v[i]).outer_product(grad_w(st, i, j, h)) / st.psi[j]
    return g @ st.corr[i].transpose()


@ti.func
def laplacian_scalar(st: ti.template(), f: ti.template(), i: ti.i32, h: ti.f64) -> ti.f64:
    """Renormalised Brookshaw Laplacian (the PPE's form), 1/m^2 times f."""
    s = 0.0
    for k in range(st.n_nbr[i]):
        j = st.nbr[i, k]
        s += (f[i] - f[j]) * pair_f(st, i, j, h) / st.psi[j]
    return 2.0 * st.lap_norm[i] * s


# ----------------------------------------------------------- kernels for fields
@ti.kernel
def gradient_field(st: ti.template(), f: ti.template(), out: ti.template(), h: ti.f64):
    for i in range(st.n_fluid):
        out[i] = gradient(st, f, i, h)


@ti.kernel
def divergence_field(st: ti.template(), v: ti.template(), out: ti.template(), h: ti.f64):
    for i in range(st.n_fluid):
        out[i] = divergence(st, v, i, h)


@ti.kernel
def laplacian_scalar_field(st: ti.template(), f: ti.template(), out: ti.template(), h: ti.f64):
    for i in range(st.n_fluid):
        out[i] = laplacian_scalar(st, f, i, h)


@ti.kernel
def vorticity_field(st: ti.template(), out: ti.template(), h: ti.f64):
    """omega = dv_y/dx - dv_x/dy (1/s) by the corrective gradient, with no-slip ghosts
    (the caller fills them: boundary.fill_ghost_velocity_noslip).  2-D only."""
    ti.static_assert(st.dim == 2, "the vorticity is a scalar only in 2-D")
    for i in range(st.n_fluid):
        g = velocity_gradient(st, i, h)
        out[i] = g[1, 0] - g[0, 1]
