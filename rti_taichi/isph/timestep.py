"""The time step: its limits, the viscous sub-steps, the landing on output times.

Taichi-free (the dry run and the run loop use it without a simulation).  Every limit is
in seconds; ``h`` is the smoothing length (m).

    cfl        dt <= cfl h / |v|max                                  (advection)
    viscous    dt <= viscous_coeff h^2 / nu_max, times the number of viscous sub-steps
               allowed (``solver.viscous_substeps``; see below)
    stress     dt <= viscous_coeff h^2 / nu_stress, nu_stress = |mu_h - mu_l| / rho_mean:
               the explicit (grad v)^T . grad mu part of the full stress (viscosity.py),
               which is not sub-stepped; only with ``viscous_stress: full`` and the
               Morris form (the divfree form carries the stress in its pair term)
    force      dt <= force_coeff sqrt(h / |a|max)                    (body forces)
    capillary  dt <= capillary_coeff sqrt(rho_mean h^3 / (2 pi sigma))  (Brackbill 1992)
    dt_max     an optional cap (``solver.dt_max`` in t*)

Viscous sub-steps.  The explicit viscous limit (~0.52 h^2 / nu for this Laplacian, used
at 0.25) is a stability bound of the diffusion alone; at 100x200 it set 210 of the 739
steps of the benchmark and at 200x400 1557 of 2020 with CFL 0.4 (with the default 1.0:
nearly all of them), each a full projection step.  A step
longer than that limit advances the pairwise viscous Laplacian instead in k equal
explicit sub-steps of dt/k (forward Euler, each at most the viscous limit, so stable), on
the neighbour list and kernel values of the step, before the projection: the same
first-order splitting as a single viscous update, at a fraction of the cost of k
projections.  ``solver.viscous_substeps`` is the largest k; 1 gives the earlier
releases' behaviour, where the viscous limit bounds the step itself.
"""
from __future__ import annotations

import math

# remaining / dt (a number of steps) may exceed a whole number by rounding; up to
# STEP_COUNT_SLACK steps above it, it counts as that whole number (no extra tiny step)
STEP_COUNT_SLACK = 1e-9

# The density-invariance source of the PPE, gamma (psi0 - psi*) / (psi0 dt^2), asks for
# the number density back within about 1/gamma *steps* (isph/pressure.py): over a step of
# 1e-7 t* the velocity it sets is 1/dt times larger, and one such step wrecks a run (two
# output times 1e-7 apart: max speed 26 sqrt(gH) at 16 across).  The source relaxes over
# at least RELAX_STEP_FLOOR of the limits' step.  Landing alone keeps a step near that
# step: the first of an interval's equal steps is at least half of it, and the last can
# be shorter only as far as the limits' step grew meanwhile (the default run: 0.48 of it
# at 60x120, 0.95 at 100x200, at worst).  So a quarter is never reached there, and those
# runs keep their bits; only an output time just after another makes such a step.
RELAX_STEP_FLOOR = 0.25


def nu_max(d) -> float:
    """The larger kinematic viscosity of the two phases (m^2/s)."""
    return max(d.mu_heavy / d.rho_heavy, d.mu_light / d.rho_light)


def viscous_limit(d, s) -> float:
    """One explicit viscous update's stable step (s): viscous_coeff h^2 / nu_max."""
    return s.viscous_coeff * d.h ** 2 / nu_max(d)


def limits(d, s, max_speed: float, max_acc: float) -> dict:
    """{limit name: dt (s)} for the derived quantities ``d``, solver section ``s``, the
    largest speed (m/s) and acceleration (m/s^2) of the last step."""
    h = d.h
    lim = {}
    if max_speed > 0:
        lim["cfl"] = s.cfl * h / max_speed
    k = max_substeps(s)
    lim["viscous"] = k * viscous_limit(d, s)
    # the explicit stress part is not sub-stepped, and at a density ratio above ~3 with
    # equal kinematic viscosities its coefficient passes nu_max (ratio 100: 1.96 nu_max):
    # its limit holds whatever k, for the Morris form that adds it (viscosity.py)
    if s.viscous_stress == "full" and s.viscous_form == "morris":
        rho_mean = 0.5 * (d.rho_light + d.rho_heavy)
        nu_stress = abs(d.mu_heavy - d.mu_light) / rho_mean
        if nu_stress > 0:
            lim["stress"] = s.viscous_coeff * h ** 2 / nu_stress
    amax = max(max_acc, d.gravity)
    if amax > 0:
        lim["force"] = s.force_coeff * math.sqrt(h / amax)
    if d.sigma > 0:
        rho_mean = 0.5 * (d.rho_light + d.rho_heavy)
        lim["capillary"] = s.capillary_coeff * math.sqrt(
            rho_mean * h ** 3 / (2 * math.pi * d.sigma))
    if s.dt_max is not None:
        lim["dt_max"] = s.dt_max * d.time_unit
    return lim


def natural_step(d, s, max_speed: float, max_acc: float) -> tuple[float, str]:
    """(dt, the name of the limit that set it): the smallest limit, or the fixed step
    (s), before any landing on an output time."""
    if s.dt_fixed is not None:
        return s.dt_fixed * d.time_unit, "fixed"
    lim = limits(d, s, max_speed, max_acc)
    name = min(lim, key=lim.get)
    return lim[name], name


def relaxation_step(dt: float, natural: float) -> float:
    """The step (s) over which the PPE's density-invariance term relaxes: ``dt``, but no
    shorter than RELAX_STEP_FLOOR times the ``natural`` step (see RELAX_STEP_FLOOR)."""
    return max(dt, RELAX_STEP_FLOOR * natural)


def choose(d, s, max_speed: float, max_acc: float,
           remaining: float) -> tuple[float, str, bool]:
    """(dt, the name of the limit that set it, landed): :func:`natural_step`, shortened
    so that ``remaining`` seconds to the next output time are covered by equal steps;
    ``landed`` when this step is the last of them (the run is then at the output time:
    the schedule's event is reached, app/schedule.py)."""
    dt, name = natural_step(d, s, max_speed, max_acc)
    if remaining <= 0:
        return dt, name, False
    n = max(1, math.ceil(remaining / dt - STEP_COUNT_SLACK))
    return remaining / n, name, n == 1


def max_substeps(s) -> int:
    """The most viscous sub-steps a step may take: ``solver.viscous_substeps`` for the
    Morris Laplacian; the seed paper's divfree pair form is not sub-stepped (1)."""
    return max(1, s.viscous_substeps) if s.viscous_form == "morris" else 1


def viscous_substeps(d, s, dt: float) -> int:
    """How many explicit viscous sub-steps a step of ``dt`` seconds takes: the fewest
    that keep each within the viscous limit (1 if ``dt`` is within it)."""
    if max_substeps(s) == 1:
        return 1
    return min(max_substeps(s),
               max(1, math.ceil(dt / viscous_limit(d, s) - STEP_COUNT_SLACK)))


# The most steps a run may be configured to take, counted at its first step (which the
# flow only shortens: the speed and the acceleration grow from rest).  The benchmark takes
# 268 steps at 60x120 and 2000 at 200x400, He et al. at 128x512 ~5000; 1e8 steps are
# weeks of a 2-D run at its smallest (~35 ms a step at 60x120).  A value inside every
# key's bounds can still ask for far more (solver.dt_fixed = 1e-300 s, a force_coeff of
# 1e-20, a Reynolds number of 1e-300): such a run never ends, or breaks at its first
# step (a 1/dt^2 source overflows), so it is refused before anything is written.
MAX_STEPS = 1e8
# the key that sets each limit (what a refusal names), and what else does
LIMIT_KEYS = {"cfl": ("solver.cfl", ""),
              "viscous": ("solver.viscous_coeff", "; with case.reynolds"),
              "stress": ("solver.viscous_coeff", "; with case.reynolds"),
              "force": ("solver.force_coeff", "; with case.gravity"),
              "capillary": ("solver.capillary_coeff", "; with case.bond or case.sigma"),
              "dt_max": ("solver.dt_max", ""), "fixed": ("solver.dt_fixed", "")}


def check_step_count(cfg) -> None:
    """Refuse (ConfigError naming the key of the limit that sets the first step) a
    configuration whose first step already makes more than :data:`MAX_STEPS` of its
    t_end."""
    from ..config import ConfigError

    d, s = cfg.derived(), cfg.solver
    dt, name = natural_step(d, s, 0.0, d.gravity)
    t_end = cfg.time.t_end * d.time_unit
    steps = t_end / dt if dt > 0 else math.inf
    if steps > MAX_STEPS:
        key, also = LIMIT_KEYS.get(name, ("solver", ""))
        what = "the fixed step" if name == "fixed" else f"the {name} limit{also}"
        raise ConfigError(key, f"the first step is {dt:.3g} s ({what}), so "
                               f"t_end = {cfg.time.t_end:g} t* takes at least {steps:.3g} "
                               f"steps, more than the {MAX_STEPS:.0e} a run may take")
