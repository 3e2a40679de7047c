"""Krylov solvers for the PPE (pure NumPy/SciPy, no Taichi)."""
import numpy as np
import scipy.sparse as sp

# How often the recurrence residual r -= alpha A p is replaced by the true b - A x
# (pyamg.krylov.cg's choice, kept so that the residual history is pyamg's).
RECOMPUTE_EVERY = 8


def pcg(a: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, m, tol: float, maxiter: int,
        residuals: list | None = None) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients (Saad 2003, alg. 9.1), the iteration of
    ``pyamg.krylov.cg`` with its default criterion ||r|| < tol ||b|| and its recurrence
    (r recomputed as b - A x every 8th iteration against drift), without its per-call
    argument checks.  Returns (x, info): info 0 converged, ``maxiter`` not converged,
    -1 breakdown (p.Ap < 0 or r.Mr < 0: an indefinite matrix or preconditioner).
    ``residuals`` receives ||r|| before the first and after every iteration."""
    x = np.array(x0, dtype=np.float64, copy=True)
    r = b - a @ x
    z = m @ r
    p = z.copy()
    rz = float(np.dot(r, z))
    normr = float(np.linalg.norm(r))
    if residuals is not None:
        residuals[:] = [normr]
    normb = float(np.linalg.norm(b)) or 1.0
    rtol = tol * normb
    if normr < rtol:
        return x, 0
    for it in range(1, maxiter + 1):
        ap = a @ p
        pap = float(np.dot(ap, p))
        if pap <= 0.0:  # (pyamg: < 0, then a division by zero at exactly 0)
            return x, -1
        alpha = rz / pap
        x += alpha * p
        if (it - 1) % RECOMPUTE_EVERY and it > 1:
            r -= alpha * ap
        else:
            r = b - a @ x
        z = m @ r
        rz_old, rz = rz, float(np.dot(r, z))
        if rz <= 0.0:   # (rz = 0 with r != 0 would make the next beta 0/0)
            return x, -1
        p *= rz / rz_old
        p += z
        normr = float(np.linalg.norm(r))
        if residuals is not None:
            residuals.append(normr)
        if normr < rtol:
            return x, 0
    return x, maxiter
