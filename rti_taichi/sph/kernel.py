"""The quintic spline kernel of the seed paper, eq. (8), in Taichi, in 2-D and 3-D.

The formula, its normalisation and support radius live in :mod:`twins` (Taichi-free);
here its plain-arithmetic pieces are compiled as ``ti.func`` so that the Taichi kernel
and its NumPy twins (``twins.w_numpy``, ``twins.f_numpy``) are one formula.

``kernel_w`` gives W (1/m^d); ``kernel_f`` gives F = (dW/dr)/r (1/m^(d+2)), so that the
gradient with respect to particle i is  grad_i W_ij = F(r_ij) (x_i - x_j)  without
another division (the habit of DualSPHysics' FunSphKernel).  ``dim`` (2 or 3) is a
compile-time argument: callers pass their particle state's ``st.dim``.
"""

import taichi as ti

from . import twins
from .twins import R_COINCIDENT, SPLINE_DS_SLOPE0, SUPPORT  # noqa: F401 (SUPPORT: re-export)
from .twins import alpha, dwdr_numpy, w_numpy  # noqa: F401 (re-exports: the NumPy twins)

_alpha_2d = ti.func(twins.alpha_2d)
_alpha_3d = ti.func(twins.alpha_3d)
_spline = ti.func(twins.spline)
_spline_ds = ti.func(twins.spline_ds)


@ti.func
def _positive_parts(s):
    """((3-s)_+, (2-s)_+, (1-s)_+): twins.positive_parts with ti.max."""
    return ti.max(SUPPORT - s, 0.0), ti.max(2.0 - s, 0.0), ti.max(1.0 - s, 0.0)


@ti.func
def _alpha(h, dim: ti.template()):
    a = 0.0
    if ti.static(dim == 3):
        a = _alpha_3d(h)
    else:
        a = _alpha_2d(h)
    return a


@ti.func
def kernel_w(r: ti.f64, h: ti.f64, dim: ti.template()) -> ti.f64:
    q3, q2, q1 = _positive_parts(r / h)
    return _alpha(h, dim) * _spline(q3, q2, q1)


@ti.func
def kernel_f(r: ti.f64, h: ti.f64, dim: ti.template()) -> ti.f64:
    """(dW/dr) / r; finite at r -> 0 (the bracket vanishes linearly there)."""
    q3, q2, q1 = _positive_parts(r / h)
    a = _alpha(h, dim)
    dwds = _spline_ds(q3, q2, q1)
    res = 0.0
    if r > R_COINCIDENT * h:
        res = a * dwds / (h * r)
    else:
        # limit s -> 0: dW/ds ~ -120 a s, so F -> -120 a / h^2 (coincident particles)
        res = SPLINE_DS_SLOPE0 * a / (h * h)
    return res
