"""The schema: every key of a run, its default and what it means; the derived quantities.

This module is the one defaults file: case files only override what differs.  A string
key that takes one of a few values declares them on its field (:func:`choice`, each with
what it means); :data:`CHOICES` collects them, and validation and its messages use that,
nowhere else a copy.  Physical parameters are derived in one place,
:meth:`Derived.from_config`, with the project's conventions:

* Re = rho_heavy * sqrt(g H^3) / mu_heavy          (seed paper, section IV)
* Bo = (rho_heavy - rho_light) g H^2 / sigma        (seed paper, section III)
* t* = t sqrt(g / H)  (if g = 0, as for the static drop, t* = t in seconds)

and the particle layout ``case.layout: auto`` is resolved there too
(:data:`LAYOUTS_OF_KIND`).

Dimensions (``case.dim``): in 2-D the box is x in [0, width], y in [0, height], gravity
in -y; in 3-D it is x in [0, width], y in [0, depth], z in [0, height], gravity in -z:
the vertical axis is always the last (:func:`box_lengths`, :func:`lattice_counts`), and
``height``, the interface's ``mean`` and the drop's centre are measured along it.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field

import yaml

# t*: output times closer than this are one time (the output grid, the schedule's events
# in app/schedule.py, the default snapshots).  Far below any output interval (BOUNDS:
# output.every >= 1e-4), far above the rounding of k * every (1e-15 relative).
TIME_EPS = 1e-9


def choice(default: str, **options: str):
    """A string field whose value must be one of ``options`` (option name = what it
    means), ``default`` among them; collected in :data:`CHOICES`."""
    assert default in options, (default, options)
    return field(default=default, metadata={"choices": options})


# The particle layouts each case kind can start from, the one it was validated on first:
# ``case.layout: auto`` picks that one.  droplet: concentric rings (the static drop at 60
# across, density ratio 1: the Laplace jump +0.2 % of sigma/R, against +1.7 % on the
# lattice's staircase interface at t = 0.2 s; tests/test_surface_tension.py); rti and
# stratified: the seed paper's lattice, on which the README's growth and rest numbers
# were measured (the convergence study asks for columns itself).  Rings and columns are
# 2-D layouts: in 3-D ``auto`` is spherical shells for the droplet and the lattice for
# every other kind (resolve_layout).
LAYOUTS_OF_KIND: dict[str, tuple[str, ...]] = {
    "rti": ("lattice", "columns", "dithered"),
    "stratified": ("lattice",),
    "droplet": ("rings", "lattice", "shells"),
}


# What a case kind changes of the defaults below, for the keys a user leaves unset: the
# set-up the kind was validated on, so that ``case.kind: droplet`` alone is the static
# drop of tests/test_surface_tension.py (no gravity, sigma = 1 N/m, R = H/4 in a 1x1 box,
# mu = 0.1 Pa s in both phases, density ratio 1, for 1 s): its Laplace jump is +0.2 % of
# sigma / R at 60 across (with the rings layout, LAYOUTS_OF_KIND).  A value is left out
# where the user set its alternative (``unless``): bond instead of sigma, reynolds
# instead of viscosity.  In 3-D the same keys make the static drop a sphere in a 1x1x1 box
# (the depth defaults to the width).
KIND_DEFAULTS: dict[str, dict[str, typing.Any]] = {
    "droplet": {"case.gravity": 0.0, "case.height": 1.0, "case.sigma": 1.0,
                "case.viscosity": 0.1, "case.viscosity_ratio": 1.0,
                "case.density_ratio": 1.0, "time.t_end": 1.0,
                "solver.cfl": 0.4},     # as validated (the benchmark's 1.0: README)
}
KIND_DEFAULTS_UNLESS = {"case.sigma": "case.bond", "case.viscosity": "case.reynolds"}


@dataclass
class InterfaceConfig:
    mean: float = 1.0          # m, mean height of the interface above the bottom wall
    amplitude: float = 0.15    # m, amplitude of the single-mode perturbation
    shape: str = choice("sin", sin="y = mean - a sin(2 pi m x/H) (3-D: z, uniform in y)",
                        cos="y = mean + a cos(2 pi m x/H) (3-D: z, uniform in y)",
                        product="z = mean - a cos(2 pi m x/W) cos(2 pi m y/D) (3-D)")
    mode: int = 1              # number of wavelengths across the width


@dataclass
class CaseConfig:
    kind: str = choice("rti", rti="heavy above light, a perturbed interface: it grows",
                       stratified="heavy below, flat: stays at rest",
                       droplet="a heavy drop in the box centre (the static-drop test)")
    dim: int = 2                   # 2 (x, y up) or 3 (x, y, z up): the spatial dimension
    width: float = 1.0             # H, m: the x extent
    depth: float | None = None     # m, 3-D only: the y extent; null: equal to the width
    height: float = 2.0            # m: the vertical extent (y in 2-D, z in 3-D)
    gravity: float = 1.0           # g, m/s^2, acting down (-y in 2-D, -z in 3-D)
    rho_light: float = 1.0         # kg/m^3, the lower (light) fluid
    density_ratio: float = 1.8     # rho_heavy / rho_light
    viscosity_ratio: float | None = 1.8  # mu_heavy / mu_light; null: equal kinematic viscosity
    reynolds: float = 420.0        # Re = rho_heavy sqrt(g H^3) / mu_heavy
    bond: float | None = None      # Bo = (rho_heavy - rho_light) g H^2 / sigma; null: no tension
    sigma: float | None = None     # N/m; if set, overrides bond (the way to set tension at g = 0)
    viscosity: float | None = None  # Pa s, mu_heavy directly; overrides reynolds (needed at g = 0)
    drop_radius: float = 0.25      # droplet case: radius in units of H (a sphere in 3-D)
    layout: str = choice(
        "auto", auto="the layout the kind was validated on (LAYOUTS_OF_KIND): droplet "
                     "rings, rti and stratified lattice; in 3-D droplet shells, the others "
                     "the lattice",
        lattice="the square (3-D: cubic) lattice, colours swapped at the interface (the "
                "seed paper)",
        rings="droplet: concentric rings, a round drop (2-D only)",
        shells="droplet: concentric spherical shells, a round drop (3-D only)",
        columns="rti: each lattice column split at the interface",
        dithered="rti: the lattice, each column's heavy count error-diffused so that an "
                 "amplitude below dx survives (isph/cases.py)")
    sides: str = choice("walls", walls="no-slip walls left and right (3-D: on all four sides)",
                        periodic="periodic left/right boundaries (3-D: periodic in x and y)")
    interface: InterfaceConfig = field(default_factory=InterfaceConfig)


@dataclass
class ResolutionConfig:
    nx: int = 60                   # particles across the width; ny = nx * height / width
                                   # (3-D: ny = nx * depth / width, nz = nx * height / width)


@dataclass
class TimeConfig:
    t_end: float = 5.0             # in t*


@dataclass
class SolverConfig:
    h_over_dx: float = 1.0         # smoothing length / particle spacing (support 3h)
    # dt <= cfl * h / u_max.  1.0: on the benchmark the viscous limit then sets every
    # step to t* = 4 (100x200 and 200x400) and the interface tips stay within 0.003 H
    # of 0.4's (benchmarks/step_tips.py; issue 16); the other packaged cases keep 0.4
    cfl: float = 1.0
    viscous_coeff: float = 0.25    # dt <= viscous_coeff * h^2 / nu_max (explicit limit: 0.52)
    viscous_substeps: int = 1      # up to this many explicit viscous sub-steps per step
                                   # (isph/timestep.py); 1: the viscous limit bounds dt
    force_coeff: float = 0.25      # dt <= force_coeff * sqrt(h / |a|max)
    capillary_coeff: float = 0.5   # dt <= capillary_coeff * sqrt(rho_mean h^3 / (2 pi sigma))
    dt_max: float | None = None    # t*, optional cap on the time step
    dt_fixed: float | None = None  # t*, force a constant step (for tests); ignores the limits
    viscous_form: str = choice(
        "morris", morris="the renormalised Brookshaw/Morris Laplacian (see viscosity.py)",
        divfree="the seed paper's form for divergence-free fields (Monaghan & Gingold)")
    viscous_stress: str = choice(
        "full", full="div(mu (grad v + grad v^T))",
        laplacian="div(mu grad v) (morris form; the divfree pair form is the full stress)")
    shifting: float = 0.2          # Xu et al. (2009) shifting coefficient C; 0 switches it off
    shifting_interface: str = choice(
        "tangential", tangential="on the interface, only along it: dr -= (dr . n) n",
        full="on the interface as anywhere else")
    shifting_max: float = 0.1      # largest shift per step, in units of dx
    shifting_velocity_correction: bool = False  # v += (grad v) . dr after a shift
    density_relaxation: float = 0.05  # gamma of the PPE's density-invariance term; 0: off
    ppe_tol: float = 1.0e-6        # relative residual of the PPE Krylov solve
    ppe_maxiter: int = 300
    amg_rebuild_every: int = 25    # steps between AMG hierarchy rebuilds
    amg_rebuild_iters: int = 40    # ... or when the Krylov iterations exceed this
    sort_every: int = 50           # steps between renumberings of the particles by cell; 0: never
    neighbour_capacity: int = 0    # 0: sized automatically from h/dx
    interface_threshold: float = 0.1  # |grad C| h above which a particle is "on the interface"
    density_scaled_csf: bool = True   # Brackbill's density-weighted delta (uniform acceleration)
    pair_density: str = choice(
        "mean", mean="(rho_i + rho_j)/2 for every pair of the PPE and the projection (the "
                     "validated default)",
        step="across the interface each side weighted by its distance to the colour step: "
             "exact hydrostatics across a flat density jump (isph/pressure.py)")
    max_speed_factor: float = 20.0    # watchdog: stop if |v| > factor * sqrt(g H)
    ppe_fail_limit: int = 5           # watchdog: stop after this many PPE failures in a row
    stop_at_wall: bool = True      # stop when the spike tip is within 2 dx of the bottom wall


@dataclass
class OutputConfig:
    dir: str | None = None         # run folder; default renders/<config name>
    every: float = 0.05            # t* between diagnostics rows and frames
    snapshot_times: list | None = None  # t*; null: every whole t* up to t_end (1..5 by default)
    checkpoint_every: float = 1.0  # t* between checkpoints
    video: bool = True             # frames + video.mp4
    frame_height: int = 720        # px
    # the right half of a frame
    right_field: str = choice("pressure", pressure="the pressure", speed="|v|",
                              vorticity="the vorticity (2-D only: a scalar)")
    vtk: bool = False              # also write snapshots as .vtp + .pvd
    progress: bool = True          # progress bar on stderr


@dataclass
class Config:
    name: str = "rti_default"
    case: CaseConfig = field(default_factory=CaseConfig)
    resolution: ResolutionConfig = field(default_factory=ResolutionConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    # ------------------------------------------------------------------ derived
    def snapshot_times(self) -> list[float]:
        if self.output.snapshot_times is not None:
            return sorted(set(float(t) for t in self.output.snapshot_times))
        return [float(k) for k in range(1, int(math.floor(self.time.t_end + TIME_EPS)) + 1)]

    def derived(self) -> "Derived":
        return Derived.from_config(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def resolve_layout(kind: str, layout: str, dim: int = 2) -> str:
    """The particle layout a case of ``kind`` starts from: ``layout``, or for ``auto``
    the one the kind was validated on (the first of :data:`LAYOUTS_OF_KIND`); in 3-D
    spherical shells for the droplet, the lattice for the others."""
    if layout != "auto":
        return layout
    if dim == 3:
        # the drop on spherical shells, the 3-D rings; every other kind on the lattice
        return "shells" if kind == "droplet" else "lattice"
    return LAYOUTS_OF_KIND.get(kind, ("lattice",))[0]


def box_lengths(case: CaseConfig) -> tuple[float, ...]:
    """The box's extent along each axis (m), the vertical last: (width, height) in 2-D,
    (width, depth, height) in 3-D, the depth the width where it is not set."""
    if case.dim == 3:
        return (case.width, case.width if case.depth is None else case.depth, case.height)
    return (case.width, case.height)


def interface_wavevector(case: CaseConfig) -> tuple[float, ...]:
    """The horizontal wavevector (1/m) of the initial interface's mode, one component per
    horizontal axis: (2 pi m / W,) in 2-D; in 3-D (2 pi m / W, 2 pi m / D) for the product
    mode and (2 pi m / W, 0) for the single-axis modes along x (sin, cos).  The one
    definition: the initial interface and the linear theory's |k| are computed from it."""
    kx = 2.0 * math.pi * case.interface.mode / case.width
    if case.dim != 3:
        return (kx,)
    if case.interface.shape == "product":
        return (kx, 2.0 * math.pi * case.interface.mode / box_lengths(case)[1])
    return (kx, 0.0)


def lattice_counts(cfg: Config) -> tuple[int, ...]:
    """Particles along each axis of the lattice of spacing dx = width / nx: nx across the
    width, round(length / dx) along the others (the box is checked to hold a whole number
    of them).  Cheap at any value: no array."""
    nx = int(cfg.resolution.nx)
    dx = cfg.case.width / nx
    return (nx,) + tuple(int(round(length / dx)) for length in box_lengths(cfg.case)[1:])


@dataclass
class Derived:
    """Quantities computed once from the configuration (SI units).

    ``nx``, ``ny``: the lattice's counts along x and y, so in 2-D ``ny`` is the vertical
    count and in 3-D the depth count; ``counts`` has every axis, the vertical last
    (``counts[-1]``), ``lengths`` the box's extents (m) in the same order."""

    nx: int
    ny: int
    n_particles: int
    dx: float
    h: float
    rho_light: float
    rho_heavy: float
    mu_light: float
    mu_heavy: float
    sigma: float
    gravity: float
    time_unit: float     # s per unit of t*
    layout: str          # case.layout with auto resolved (resolve_layout)
    # (appended with defaults: a positional construction of the 2-D fields above works)
    dim: int = 2         # the spatial dimension, 2 or 3
    lengths: tuple = ()  # m: (width, height) or (width, depth, height), box_lengths
    counts: tuple = ()   # particles per axis: (nx, ny) or (nx, ny, nz), lattice_counts

    @staticmethod
    def from_config(cfg: Config) -> "Derived":
        c = cfg.case
        counts = lattice_counts(cfg)
        nx, ny = counts[0], counts[1]
        dx = c.width / nx
        rho_l = c.rho_light
        rho_h = c.rho_light * c.density_ratio
        if c.viscosity is not None:
            mu_h = c.viscosity
        else:
            mu_h = rho_h * math.sqrt(c.gravity * c.width ** 3) / c.reynolds
        vr = c.viscosity_ratio if c.viscosity_ratio is not None else c.density_ratio
        mu_l = mu_h / vr
        if c.sigma is not None:
            sigma = c.sigma
        elif c.bond is not None:
            sigma = abs(rho_h - rho_l) * c.gravity * c.width ** 2 / c.bond
        else:
            sigma = 0.0
        time_unit = math.sqrt(c.width / c.gravity) if c.gravity > 0 else 1.0
        return Derived(nx=nx, ny=ny, n_particles=math.prod(counts), dx=dx,
                       h=cfg.solver.h_over_dx * dx, rho_light=rho_l, rho_heavy=rho_h,
                       mu_light=mu_l, mu_heavy=mu_h, sigma=sigma, gravity=c.gravity,
                       time_unit=time_unit, layout=resolve_layout(c.kind, c.layout, c.dim),
                       dim=c.dim, lengths=box_lengths(c), counts=counts)


# ------------------------------------------------------------------------ keys
SECTIONS = {"case": CaseConfig, "resolution": ResolutionConfig, "time": TimeConfig,
            "solver": SolverConfig, "output": OutputConfig}


def _fields(cls, prefix=""):
    """(dotted key, field, type) of every leaf and section of ``cls``, depth first."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        yield path, f, hints[f.name]
        if dataclasses.is_dataclass(hints[f.name]):
            yield from _fields(hints[f.name], path + ".")


def _get(cfg: Config, key: str) -> typing.Any:
    """The value of a dotted key: ``_get(cfg, "case.interface.mode")``."""
    node: typing.Any = cfg
    for part in key.split("."):
        node = getattr(node, part)
    return node


ALL_KEYS: list[str] = [path for path, _, _ in _fields(Config)]
# {dotted key: its options, in the order declared}: the one list of each choice
CHOICES: dict[str, tuple[str, ...]] = {path: tuple(f.metadata["choices"])
                                       for path, f, _ in _fields(Config)
                                       if "choices" in f.metadata}
assert set(CHOICES["case.layout"]) == {"auto"}.union(*LAYOUTS_OF_KIND.values())
assert set(CHOICES["case.kind"]) == set(LAYOUTS_OF_KIND)
assert all(set(d) <= set(ALL_KEYS) for d in KIND_DEFAULTS.values())
assert set(KIND_DEFAULTS_UNLESS) | set(KIND_DEFAULTS_UNLESS.values()) <= set(ALL_KEYS)


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested configuration mapping as {dotted key: value}."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
