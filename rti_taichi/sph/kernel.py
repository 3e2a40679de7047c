"""The 2-D quintic spline kernel of the seed paper, eq. (8).

W(r, h) = alpha * [ (3-s)^5 - 6 (2-s)^5 + 15 (1-s)^5 ]   0 <= s < 1
                  [ (3-s)^5 - 6 (2-s)^5 ]                1 <= s < 2
                  [ (3-s)^5 ]                            2 <= s < 3
                  0                                      s >= 3,
with s = r/h and alpha = 7 / (478 pi h^2) (units 1/m^2), so that the support radius is 3h.

``kernel_w`` gives W; ``kernel_f`` gives F = (dW/dr)/r (1/m^4), so that the gradient with
respect to particle i is  grad_i W_ij = F(r_ij) (x_i - x_j)  without another division
(the habit of DualSPHysics' FunSphKernel).  Pure-NumPy twins serve the tests, I/O-side
interpolation and the renderer's checks.
"""

import math

import numpy as np
import taichi as ti

SUPPORT = 3.0  # support radius in units of h


def alpha(h: float) -> float:
    """Normalisation of eq. (8) in 2-D, 1/m^2."""
    return 7.0 / (478.0 * math.pi * h * h)


@ti.func
def kernel_w(r: ti.f64, h: ti.f64) -> ti.f64:
    s = r / h
    q3 = ti.max(3.0 - s, 0.0)
    q2 = ti.max(2.0 - s, 0.0)
    q1 = ti.max(1.0 - s, 0.0)
    a = 7.0 / (478.0 * ti.math.pi * h * h)
    return a * (q3 ** 5 - 6.0 * q2 ** 5 + 15.0 * q1 ** 5)


@ti.func
def kernel_f(r: ti.f64, h: ti.f64) -> ti.f64:
    """(dW/dr) / r; finite at r -> 0 (the bracket vanishes linearly there)."""
    s = r / h
    q3 = ti.max(3.0 - s, 0.0)
    q2 = ti.max(2.0 - s, 0.0)
    q1 = ti.max(1.0 - s, 0.0)
    a = 7.0 / (478.0 * ti.math.pi * h * h)
    dwds = -5.0 * (q3 ** 4 - 6.0 * q2 ** 4 + 15.0 * q1 ** 4)
    res = 0.0
    if r > 1e-12 * h:
        res = a * dwds / (h * r)
    else:
        # limit s -> 0: dW/ds ~ -120 a s, so F -> -120 a / h^2 (coincident particles)
        res = -120.0 * a / (h * h)
    return res


def w_numpy(r, h):
    s = np.asarray(r, dtype=float) / h
    q3 = np.clip(3.0 - s, 0, None)
    q2 = np.clip(2.0 - s, 0, None)
    q1 = np.clip(1.0 - s, 0, None)
    return alpha(h) * (q3 ** 5 - 6 * q2 ** 5 + 15 * q1 ** 5)


def dwdr_numpy(r, h):
    s = np.asarray(r, dtype=float) / h
    q3 = np.clip(3.0 - s, 0, None)
    q2 = np.clip(2.0 - s, 0, None)
    q1 = np.clip(1.0 - s, 0, None)
    return -5.0 * alpha(h) * (q3 ** 4 - 6 * q2 ** 4 + 15 * q1 ** 4) / h
