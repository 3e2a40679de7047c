"""Observables of a run, computed from host copies of the fluid state.

The height is y in 2-D and z in 3-D (:func:`vertical`); the column names are the same in
both, so that every 2-D tool reads a 3-D run.

y_spike  lowest height of the heavy phase (m above the bottom wall)
y_bubble highest height of the light phase (m)
amplitude (y_bubble - y_spike) / 2 (m)
mode_amplitude |first Fourier mode| of the interface height (m), from the heavy particles:
          for a heavy layer above y = eta(x), sum_heavy e^{i k x} dx^2 = -(W/2) eta_k, so
          a_k = (2 / W) |sum_heavy e^{i k x_i}| dx^2.  Smooth and exact in the linear stage,
          where the particle-quantised tips are not (they move in steps of about dx).
          In 3-D the same projection over the box's horizontal section
          (:func:`mode_amplitude_3d`).  Each heavy particle counts as dx^d, so the sum
          drifts when shifting crowds particles (it reads 0.971 of the exact growth where
          the next column reads 0.989 and the 0.5 contour 0.990:
          :mod:`rti_taichi.sph.colour_grid`).
colour_mode_amplitude  the same mode from the smoothed colour on a grid of cells dx
          (:func:`rti_taichi.sph.colour_grid.colour_mode_amplitude`): the heavy volume
          fraction integrated up each column, so it weighs volumes, not particles.  The
          growth fit (:mod:`rti_taichi.analysis.growth`) reads this column.
kinetic_energy  sum m |v|^2 / 2 (J per m of depth in 2-D, J in 3-D); potential_energy
          sum m g y
max_speed (m/s); div_error max |div v^{n+1}| (1/s) over the fluid after the projection,
          at the positions r* the step projected at
          (:meth:`rti_taichi.isph.solver.Simulation.divergence_after_projection`)

and, for a drop, :func:`laplace` (in summary.json): the pressure jump across its surface
against Laplace's sigma / R (2-D) or 2 sigma / R (3-D).
"""
from __future__ import annotations

import math

import numpy as np

from ..sph.colour_grid import colour_mode_amplitude
from ..sph.twins import SUPPORT

COLUMNS = ["t_star", "t", "dt", "steps", "y_spike", "y_bubble", "amplitude", "mode_amplitude",
           "colour_mode_amplitude",
           "kinetic_energy", "potential_energy", "max_speed", "div_error",
           "ppe_iterations", "ppe_residual", "dt_limit"]


def vertical(arrays: dict) -> np.ndarray:
    """The height coordinate of fluid_arrays: z in 3-D, y in 2-D (m)."""
    return arrays["z"] if "z" in arrays else arrays["y"]


def tips(y: np.ndarray, phase: np.ndarray) -> tuple[float, float]:
    heavy = phase == 1
    y_spike = float(y[heavy].min()) if heavy.any() else math.nan
    y_bubble = float(y[~heavy].max()) if (~heavy).any() else math.nan
    return y_spike, y_bubble


def mode_amplitude(x: np.ndarray, phase: np.ndarray, width: float, dx: float,
                   mode: int = 1) -> float:
    k = 2.0 * math.pi * mode / width
    xh = x[phase == 1]
    return float(2.0 / width * dx * dx * abs(np.sum(np.exp(1j * k * xh))))


def mode_amplitude_3d(x: np.ndarray, y: np.ndarray, phase: np.ndarray, width: float,
                      depth: float, dx: float, mode: int = 1,
                      product: bool = True) -> float:
    """The interface's first-mode amplitude (m) in a 3-D box from the heavy particles:
    for a heavy layer above z = eta(x, y), sum_heavy f dx^3 = -int f eta dx dy for a
    zero-mean f, so that for eta = mean - a cos(k x) cos(k y) (``product``)
    a = (4 / (W D)) |sum_heavy cos(k_x x) cos(k_y y)| dx^3, and for a single-axis mode
    a cos(k x), a = (2 / (W D)) |sum_heavy e^{i k x}| dx^3."""
    heavy = phase == 1
    kx, ky = 2.0 * math.pi * mode / width, 2.0 * math.pi * mode / depth
    vol = dx * dx * dx
    if product:
        s = np.sum(np.cos(kx * x[heavy]) * np.cos(ky * y[heavy]))
        return float(4.0 / (width * depth) * vol * abs(s))
    return float(2.0 / (width * depth) * vol * abs(np.sum(np.exp(1j * kx * x[heavy]))))


def row(sim, arrays: dict, div: np.ndarray) -> dict:
    """One diagnostics.csv row for the current state of ``sim``."""
    height = vertical(arrays)
    y_spike, y_bubble = tips(height, arrays["phase"])
    speed2 = arrays["vx"] ** 2 + arrays["vy"] ** 2
    itf = sim.cfg.case.interface
    if "z" in arrays:
        speed2 = speed2 + arrays["vz"] ** 2
        a_mode = mode_amplitude_3d(arrays["x"], arrays["y"], arrays["phase"], sim.width,
                                   sim.lengths[1], sim.d.dx, itf.mode,
                                   itf.shape == "product")
    else:
        a_mode = mode_amplitude(arrays["x"], arrays["phase"], sim.width, sim.d.dx, itf.mode)
    coords = [arrays[a] for a in "xyz"[:sim.dim]]
    a_colour = colour_mode_amplitude(coords, arrays["phase"], sim.lengths, sim.d.dx, sim.h,
                                     itf.mode, itf.shape == "product",
                                     sim.cfg.case.sides == "periodic")
    m = sim.mass
    return {
        "t_star": sim.t_star, "t": sim.t, "dt": sim.last.dt, "steps": sim.step_count,
        "y_spike": y_spike, "y_bubble": y_bubble, "amplitude": 0.5 * (y_bubble - y_spike),
        "mode_amplitude": a_mode, "colour_mode_amplitude": a_colour,
        "kinetic_energy": float(0.5 * np.sum(m * speed2)),
        "potential_energy": float(np.sum(m * sim.d.gravity * height)),
        "max_speed": float(np.sqrt(speed2.max())),
        "div_error": float(np.abs(div).max()) if len(div) else 0.0,
        "ppe_iterations": sim.last.ppe_iterations, "ppe_residual": sim.last.ppe_residual,
        "dt_limit": sim.last.dt_limit,
    }


def laplace(arrays: dict, radius: float, h: float, sigma: float) -> dict:
    """The Laplace jump of a drop of radius ``radius`` (m): the mean pressure (Pa) of the
    particles more than one kernel support (3h) inside its surface minus that of those
    more than 3h outside (the CSF force is spread over the support), about the heavy
    phase's centroid so that a drifting drop is followed; against the Laplace law (seed
    eq. (11) integrated across the interface): sigma / R (Pa) in 2-D, 2 sigma / R for a
    sphere in 3-D (both principal curvatures 1/R)."""
    heavy = arrays["phase"] == 1
    axes = [arrays[a] - arrays[a][heavy].mean() for a in ("x", "y", "z") if a in arrays]
    # (hypot in 2-D, as before 3-D: the same rounding, the same summary.json)
    r = np.hypot(*axes) if len(axes) == 2 else np.sqrt(sum(a * a for a in axes))
    reach = SUPPORT * h
    inside, outside = r < radius - reach, r > radius + reach
    jump = (float(arrays["p"][inside].mean() - arrays["p"][outside].mean())
            if inside.any() and outside.any() else math.nan)
    expected = (len(axes) - 1) * sigma / radius
    # (the key keeps its 2-D name; "law" says which jump it holds)
    out = {"jump_pa": jump, "sigma_over_r_pa": expected,
           "law": "sigma/R" if len(axes) == 2 else "2 sigma/R",
           "relative_error": jump / expected - 1.0 if expected > 0 else math.nan}
    if not inside.any():
        out["note"] = (f"no particle lies more than 3h = {reach:.4g} m inside the drop of "
                       f"radius {radius:.4g} m: raise resolution.nx for a Laplace jump")
    elif not outside.any():
        out["note"] = (f"no particle lies more than 3h = {reach:.4g} m outside the drop of "
                       f"radius {radius:.4g} m: a smaller case.drop_radius (a fraction of "
                       f"the width) or a higher resolution.nx")
    return out


def isolated_particles(x, y, phase, h: float, threshold: float = 0.9) -> tuple[int, int]:
    """Particles of one phase whose neighbourhood (within 3h) is more than ``threshold``
    of the other phase: (count, number of interface particles).  Uses SciPy's k-d tree
    (host side, for validation only)."""
    from scipy.spatial import cKDTree

    pts = np.stack([x, y], axis=1)
    tree = cKDTree(pts)
    pairs = tree.query_ball_point(pts, 3.0 * h)
    isolated = 0
    interface = 0
    for i, nb in enumerate(pairs):  # validation helper, not in the time loop
        nb = [j for j in nb if j != i]
        if not nb:
            continue
        other = np.mean(phase[nb] != phase[i])
        if other > 0:
            interface += 1
        if other > threshold:
            isolated += 1
    return isolated, interface
