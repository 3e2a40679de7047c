"""How far Xu's shift (isph/shifting.compute_shift) pushes a particle in 3-D against 2-D,
for the same gradient of the particle density -- the numbers behind README, "What 3-D
does not yet do" (the 3-D shifting coefficient).

    python benchmarks/shift_response.py [--gradient 0.02] [--nx 16]

The lattice of a stratified box (one fluid, at rest) is stretched along x about the middle
so that the spacing grows by ``--gradient`` per spacing there; the shift of the particle
nearest the box centre is computed by the kernel with alpha = 1 and no cap, at C = 0.2 and
at C = 0.0747 (0.2 times the ratio of the lattice sums rbar^2 sum x^2 / r^3 within 3h,
26.34 in 2-D and 70.36 in 3-D, also printed), with its neighbour count.  Prints a table;
writes nothing.
"""
import argparse
import itertools
import math

import numpy as np


def lattice_sum(dim: int, reach: float = 3.0) -> tuple[float, int]:
    """rbar^2 sum_j x_j^2 / r_j^3 over the unit lattice's points with 0 < r < reach."""
    n = int(math.floor(reach))
    pts = [p for p in itertools.product(range(-n, n + 1), repeat=dim)
           if any(p) and sum(c * c for c in p) < reach * reach]
    r = [math.sqrt(sum(c * c for c in p)) for p in pts]
    rbar = sum(r) / len(r)
    return rbar * rbar * sum(p[0] ** 2 / rj ** 3 for p, rj in zip(pts, r)), len(pts)


def push(dim: int, nx: int, gradient: float, coeffs) -> tuple[list[float], int]:
    from rti_taichi.config import load_config
    from rti_taichi.isph import shifting
    from rti_taichi.isph.solver import Simulation

    sim = Simulation(load_config(overrides=[f"case.dim={dim}", f"resolution.nx={nx}",
                                            "case.kind=stratified", "case.density_ratio=1.0"]))
    st = sim.st
    x = st.x.to_numpy()
    n, dx, width = st.n_fluid, sim.d.dx, sim.width
    s = x[:n, 0] / width - 0.5
    # x = W (1/2 + s + a s^2): the spacing grows by 2 a dx / W per spacing at s = 0
    x[:n, 0] = width * (0.5 + s + 0.5 * gradient * width / dx * s * s)
    st.x.from_numpy(x)
    sim.refresh_geometry()
    mid = int(np.argmin(np.sum((x[:n] - np.array(sim.lengths) / 2) ** 2, axis=1)))
    out = []
    for c in coeffs:
        shifting.compute_shift(st, c, 1.0, 1e9, 0, 0, sim.h)
        out.append(float(st.fluid("shift")[mid, 0]))
    nn = int(st.n_nbr.to_numpy()[mid])
    sim.close()
    return out, nn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gradient", type=float, default=0.02)
    ap.add_argument("--nx", type=int, default=16)
    args = ap.parse_args()
    from rti_taichi.sph.runtime import init_taichi
    init_taichi()
    (s2, n2), (s3, n3) = lattice_sum(2), lattice_sum(3)
    scaled = 0.2 * s2 / s3
    print(f"lattice sums rbar^2 sum x^2/r^3 (r < 3h): 2-D {s2:.2f} ({n2} neighbours), "
          f"3-D {s3:.2f} ({n3}); C = 0.2 x {s2:.2f}/{s3:.2f} = {scaled:.4f}")
    p2, nn2 = push(2, args.nx, args.gradient, (0.2,))
    p3, nn3 = push(3, args.nx, args.gradient, (0.2, scaled))
    print(f"stretched lattice, spacing +{100 * args.gradient:g} % per spacing, {args.nx} across:")
    print(f"  2-D, C = 0.2:     push {p2[0]:.4f} m (alpha = U dt = 1 m), {nn2} neighbours")
    print(f"  3-D, C = 0.2:     push {p3[0]:.4f}, {nn3} neighbours: {p3[0] / p2[0]:.2f} x 2-D")
    print(f"  3-D, C = {scaled:.4f}: push {p3[1]:.4f}: {p3[1] / p2[0]:.2f} x 2-D")


if __name__ == "__main__":
    main()
