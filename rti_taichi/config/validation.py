"""Validation of a built :class:`Config`: the choices, the numeric bounds, the relations
between keys and the resources; every failure one :class:`ConfigError` naming a key."""
from __future__ import annotations

from .bounds import (_BYTES_PER_PARTICLE, _MAX_PARTICLES, SUPPORT_OVER_H, _check_bounds,
                     _check_resources, lattice_points_within, resource_estimate)
from .errors import ConfigError, _shown
from .names import time_label
from .schema import CHOICES, LAYOUTS_OF_KIND, Config, _get, box_lengths, resolve_layout


def _choice(key: str, value, options=None) -> None:
    options = CHOICES[key] if options is None else options
    if value not in options:
        raise ConfigError(key, f"must be one of {', '.join(options)}; got {_shown(value)}")


def _check_choices(cfg: Config) -> None:
    """Every choice key against its options (:data:`CHOICES`); a layout against the
    kind's (:data:`LAYOUTS_OF_KIND`)."""
    for key in CHOICES:
        _choice(key, _get(cfg, key))
    c = cfg.case
    own = LAYOUTS_OF_KIND[c.kind]
    if c.layout != "auto" and c.layout not in own:
        of = " and ".join(k for k, layouts in LAYOUTS_OF_KIND.items() if c.layout in layouts)
        raise ConfigError("case.layout", f"{c.layout} is a layout of the {of} case, not of "
                                         f"kind {c.kind} (one of auto, {', '.join(own)})")


# What 3-D does not have: the 2-D rings layout, and the vorticity field of a frame (a
# scalar only in 2-D; in 3-D a vector).
LAYOUTS_2D_ONLY = ("rings",)
LAYOUTS_3D_ONLY = ("shells",)
SHAPES_3D_ONLY = ("product",)


def _check_dimension(cfg: Config) -> None:
    """The keys that exist in one dimension only (case.dim itself is a bound)."""
    c = cfg.case
    if c.dim == 2:
        if c.depth is not None:
            raise ConfigError("case.depth", f"only in 3-D (case.dim: 3), got "
                                            f"{_shown(c.depth)}: the 2-D box has no depth")
        if c.layout in LAYOUTS_3D_ONLY:
            raise ConfigError("case.layout", f"{c.layout} is 3-D only (case.dim: 3); in 2-D "
                                             f"the drop's round layout is rings")
        if c.interface.shape in SHAPES_3D_ONLY:
            raise ConfigError("case.interface.shape",
                              f"{c.interface.shape} is a 3-D shape (case.dim: 3); in 2-D "
                              f"one of sin, cos")
        return
    if c.layout in LAYOUTS_2D_ONLY:
        own = [k for k in ("auto", *LAYOUTS_OF_KIND[c.kind]) if k not in LAYOUTS_2D_ONLY]
        raise ConfigError("case.layout", f"{c.layout} is 2-D only; in 3-D a {c.kind} case "
                                         f"takes one of {', '.join(own)}")
    if cfg.output.right_field == "vorticity":
        raise ConfigError("output.right_field", "vorticity is a scalar only in 2-D; in 3-D "
                                                "one of pressure, speed")


def _check_physics(cfg: Config) -> list[str]:
    """Keys that only make sense together; returns the warnings."""
    c = cfg.case
    warnings = []
    if c.gravity == 0 and c.viscosity is None:
        raise ConfigError("case.gravity", "g = 0 makes Re meaningless: set case.viscosity (Pa s)")
    if c.bond is not None and c.sigma is None and c.gravity == 0:
        raise ConfigError("case.bond", "with g = 0 a Bond number is meaningless: set case.sigma")
    if c.density_ratio < 1 and c.kind == "rti":
        warnings.append("case.density_ratio < 1: the heavy fluid is below, the interface is "
                        "stable and nothing will grow")
    return warnings


def _check_geometry(cfg: Config, n_particles: int, bytes_per_particle: int) -> list[str]:
    """The particle count, the box against the lattice, the interface or the drop in
    the box, the snapshot times in the run; returns the warnings."""
    c, o = cfg.case, cfg.output
    warnings = []
    if n_particles > _MAX_PARTICLES:
        # (2-D: the floor of the measured model, as the message always said)
        per = _BYTES_PER_PARTICLE if c.dim == 2 else bytes_per_particle
        raise ConfigError("resolution.nx", f"{n_particles} particles need about "
                          f"{n_particles * per / 1e9:.0f} GB; the limit is "
                          f"{_MAX_PARTICLES} particles")
    cells = c.height / c.width * cfg.resolution.nx
    if abs(cells - round(cells)) > 1e-9 * max(cells, 1.0):
        raise ConfigError("case.height", f"height/width * nx = {cells:g} must be a whole number "
                          "of particle rows (the lattice must fill the box)")
    if c.dim == 3 and c.depth is not None:
        cells = c.depth / c.width * cfg.resolution.nx
        if abs(cells - round(cells)) > 1e-9 * max(cells, 1.0):
            raise ConfigError("case.depth", f"depth/width * nx = {cells:g} must be a whole "
                              "number of particle rows (the lattice must fill the box)")
    up = "z" if c.dim == 3 else "y"
    if c.bond is not None and c.sigma is None and c.density_ratio == 1:
        warnings.append("case.bond with density_ratio 1: Bo = 0 * g H^2 / sigma gives no "
                        "tension; set case.sigma")
    if c.kind in ("rti", "stratified"):
        lo = c.interface.mean - abs(c.interface.amplitude)
        hi = c.interface.mean + abs(c.interface.amplitude)
        if c.kind == "stratified":
            lo = hi = c.interface.mean
        if lo <= 0 or hi >= c.height:
            mean_inside = 0 < c.interface.mean < c.height
            raise ConfigError("case.interface.amplitude" if mean_inside else
                              "case.interface.mean",
                              f"the interface spans {up} in [{lo:g}, {hi:g}], outside the box "
                              f"(0, {c.height:g})")
    if c.kind == "rti" and resolve_layout(c.kind, c.layout, c.dim) == "lattice":
        # the lattice colours whole particles: the ripple shows only if it reaches the
        # centre of a particle row (rows at (j + 1/2) dx)
        dx = c.width / cfg.resolution.nx
        frac = (c.interface.mean / dx - 0.5) % 1.0
        gap = min(frac, 1.0 - frac) * dx
        if abs(c.interface.amplitude) < gap:
            warnings.append(f"case.interface.amplitude {c.interface.amplitude:g} m does not "
                            f"reach the nearest particle row ({gap:.3g} m away at nx = "
                            f"{cfg.resolution.nx}): the lattice starts the interface flat "
                            f"and there is no mode to follow; set case.layout: dithered "
                            f"or a finer resolution")
    if c.kind == "droplet":
        r = c.drop_radius * c.width
        dx = c.width / cfg.resolution.nx
        # the outer ring (shell) of the drop lies dx/2 outside R, and no particle starts
        # nearer a wall than the lattice's dx/2: R + dx at most half the shortest side
        room = 0.5 * min(box_lengths(c)) - dx
        if not 0 < r <= room * (1 + 1e-12):
            raise ConfigError("case.drop_radius",
                              f"the drop must fit in the box, one spacing from its walls: "
                              f"at most {room / c.width:.4g} at nx = {cfg.resolution.nx}, got "
                              f"{c.drop_radius}")
    cap = cfg.solver.neighbour_capacity
    # the lattice points of the closed ball: those at exactly 3h are within the search's
    # strict < 3h or not by rounding, so the table must hold them
    at_rest = lattice_points_within(SUPPORT_OVER_H * cfg.solver.h_over_dx, c.dim) - 1
    if 0 < cap < at_rest:
        raise ConfigError("solver.neighbour_capacity",
                          f"{cap} slots are fewer than the {at_rest} neighbours a particle "
                          f"has at rest (support 3h, h/dx = {cfg.solver.h_over_dx:g}, "
                          f"{c.dim}-D); 0 sizes the table automatically")
    for t in o.snapshot_times or []:
        if t < 0 or t > cfg.time.t_end + 1e-12:
            raise ConfigError("output.snapshot_times",
                              f"{t!r} is outside [0, t_end = {cfg.time.t_end!r}]")
    named: dict[str, float] = {}
    for t in cfg.snapshot_times():
        other = named.setdefault(time_label(t), t)
        if other != t:
            raise ConfigError("output.snapshot_times",
                              f"{other!r} and {t!r} would share the file snapshot_t"
                              f"{time_label(t)}.npz (six significant digits): give one of "
                              f"them, or times that differ in those digits")
    return warnings


def validate(cfg: Config) -> list[str]:
    """Raise ConfigError on invalid values; return a list of warnings."""
    _check_choices(cfg)
    _check_bounds(cfg)
    _check_dimension(cfg)
    warnings = _check_physics(cfg)
    est = resource_estimate(cfg)
    warnings += _check_geometry(cfg, est["particles"], est["bytes_per_particle"])
    _check_resources(cfg, est)
    return warnings
