"""Bounds: the supported range of every numeric key (:data:`BOUNDS`), and what a run
will write and allocate (:func:`resource_estimate`), counted from the numbers alone and
refused past the limits before anything proportional is built.

Generous for real physics, but a value past these is a typo or an attack: refused in one
line naming the key.
"""
from __future__ import annotations

import itertools
import math
import os
import typing

from .errors import ConfigError, _shown
from .schema import TIME_EPS, Config, _get, lattice_counts

# Memory per particle (fields, neighbour table with ~80 slots, CSR) is ~3 kB in 2-D (about
# 10 kB in 3-D: resource_estimate); refuse runs that cannot fit in a few GB rather than
# let them die in the middle.
_BYTES_PER_PARTICLE = 3000
_MAX_PARTICLES = 4_000_000


class Bound(typing.NamedTuple):
    """The supported range of one numeric key: [low, high], or (low, high] with
    ``low_open``; ``reason`` says where the numbers come from."""
    low: float
    high: float
    reason: str
    low_open: bool = False


# Every numeric key of the dataclasses, once (tests/test_config_safety.py checks that
# none is missing).  Generous for real physics, but a value past these is a typo or an
# attack: refused in one line before it can size an allocation or a loop.  Keys that may
# be null are checked when set.
BOUNDS: dict[str, Bound] = {
    # ---- box and fluids (SI units)
    "case.dim": Bound(2, 3, "the spatial dimension: 2 or 3"),
    "case.width": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
    "case.depth": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
    "case.height": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
    "case.gravity": Bound(0.0, 1e6, "m/s^2: 0 for the static drop; an ultracentrifuge "
                                    "reaches ~1e6"),
    "case.rho_light": Bound(0.0, 1e5, "kg/m^3: the densest metal (osmium) is 22 600",
                            low_open=True),
    "case.density_ratio": Bound(0.0, 1e3, "water over air is ~830; below 1 the interface "
                                          "is stable (a warning)", low_open=True),
    "case.viscosity_ratio": Bound(0.0, 1e6, "glycerol over air is ~8e4", low_open=True),
    "case.reynolds": Bound(0.0, 1e6, "far past any resolution a particle run reaches",
                           low_open=True),
    "case.bond": Bound(0.0, 1e6, "Bo 1e6: tension negligible (null switches it off)",
                       low_open=True),
    "case.sigma": Bound(0.0, 1e6, "N/m: mercury is 0.49; room for scaled units"),
    "case.viscosity": Bound(0.0, 1e6, "Pa s: honey ~10, molten glass ~1e4", low_open=True),
    "case.drop_radius": Bound(0.0, 0.5, "units of H: the drop must fit in the box",
                              low_open=True),
    "case.interface.mean": Bound(0.0, 1e6, "m: a height in the box (checked against "
                                           "case.height below)"),
    "case.interface.amplitude": Bound(-1e6, 1e6, "m: a height in the box (checked "
                                                 "against case.height below)"),
    "case.interface.mode": Bound(1, 1000, "wavelengths across the width: 1000 needs "
                                          "nx >> 1000 to resolve"),
    # ---- resolution and time
    "resolution.nx": Bound(8, _MAX_PARTICLES, "at least a support 3h across; the "
                                              "particle count nx*ny(*nz) is checked below"),
    "time.t_end": Bound(0.0, 1e3, "t*: the cases end at 5; the default snapshots are "
                                  "every whole t*", low_open=True),
    # ---- solver
    "solver.h_over_dx": Bound(0.9, 1.6, "the range the operators are validated in: "
                                        "fewer neighbours below, (3h)^2 cost above"),
    "solver.cfl": Bound(0.0, 1.0, "beyond 1 a particle crosses h in one step",
                        low_open=True),
    "solver.viscous_coeff": Bound(0.0, 1.0, "the explicit viscous limit is 0.52",
                                  low_open=True),
    "solver.viscous_substeps": Bound(1, 16, "viscous sub-steps; other limits bind first"),
    "solver.force_coeff": Bound(0.0, 1.0, "dt <= coeff sqrt(h/|a|): 1 is the limit itself",
                                low_open=True),
    "solver.capillary_coeff": Bound(0.0, 1.0, "Brackbill's capillary limit is 1",
                                    low_open=True),
    "solver.dt_max": Bound(0.0, 1e3, "t*: no longer than the longest run", low_open=True),
    "solver.dt_fixed": Bound(0.0, 1e3, "t*: no longer than the longest run", low_open=True),
    "solver.shifting": Bound(0.0, 2.0, "Xu et al. use 0.01-0.2; 0 switches it off"),
    "solver.shifting_max": Bound(0.0, 1.0, "dx per step: more reorders the lattice"),
    "solver.density_relaxation": Bound(0.0, 1.0, "a fraction of the density error per "
                                                 "step"),
    "solver.ppe_tol": Bound(1e-15, 0.1, "float64 cannot resolve a relative residual below "
                                        "~1e-15; above 0.1 the pressure is noise"),
    "solver.ppe_maxiter": Bound(1, 100_000, "Krylov iterations: the AMG-preconditioned "
                                            "solve needs tens"),
    "solver.amg_rebuild_every": Bound(1, 1_000_000, "steps; 1e6: never, in practice"),
    "solver.amg_rebuild_iters": Bound(1, 100_000, "Krylov iterations, as ppe_maxiter"),
    "solver.sort_every": Bound(0, 1_000_000, "steps; 0: never"),
    "solver.neighbour_capacity": Bound(0, 1024, "0 = automatic; support 3h at h/dx 1.6 "
                                                "holds ~130 neighbours with compression "
                                                "headroom (automatic: 132)"),
    "solver.interface_threshold": Bound(0.0, 1.0, "|grad C| h: a unit colour jump smoothed "
                                                  "over ~h stays below 1"),
    "solver.max_speed_factor": Bound(0.0, 1e4, "x sqrt(gH): free fall over the box reaches "
                                               "~1.4", low_open=True),
    "solver.ppe_fail_limit": Bound(1, 1000, "PPE failures in a row before the watchdog "
                                            "stops"),
    # ---- output
    "output.every": Bound(1e-6, 1e6, "t*: far below any time step; the row and frame "
                                     "counts are limited below"),
    "output.checkpoint_every": Bound(1e-6, 1e6, "t*: far below any time step; the "
                                                "checkpoint count is limited below"),
    "output.frame_height": Bound(64, 4320, "px: the caption needs 64; 4320 is 8K video"),
}


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _check_bounds(cfg: Config) -> None:
    """Every key of BOUNDS in its range (a null one is not checked)."""
    for key, b in BOUNDS.items():
        value = _get(cfg, key)
        if value is None:
            continue
        span = (f"supported range {'(' if b.low_open else '['}{_num(b.low)}, "
                f"{_num(b.high)}]: {b.reason}")
        if value < b.low or (b.low_open and value == b.low):
            op = ">" if b.low_open else ">="
            if b.low == 0 and b.low_open:  # a positive quantity: no reason needed
                raise ConfigError(key, f"must be > 0, got {_shown(value)}")
            raise ConfigError(key, f"must be {op} {_num(b.low)}, got {_shown(value)} "
                                   f"({span})")
        if value > b.high:
            raise ConfigError(key, f"must be <= {_num(b.high)}, got {_shown(value)} ({span})")


# -------------------------------------------------------------------- resources
# What a run writes and allocates follows from a few numbers; count it from them (no
# list of times, no array) and refuse past these limits before anything is built.
_MAX_ROWS = 200_000       # diagnostics rows: the cases write ~100; every row is also kept
#                           in memory and copied into each checkpoint
_MAX_FRAMES = 100_000     # frame_00000.png ...: the names have five digits
_MAX_CHECKPOINTS = 10_000  # the cases write ~5; each is a full copy of the state
_FALLBACK_MEMORY = 8 << 30  # bytes, when the OS does not say how much it has
# Per particle (2-D): ~1 kB of fields + 32 B per neighbour slot (table, PPE rows, CSR).
_BYTES_PER_PARTICLE_FIELDS = 1000
_BYTES_PER_NEIGHBOUR_SLOT = 32
# Per frame pixel: the Renderer's box buffers (two float64 fields, two float64 scratch
# buffers, an int32 mask, an RGB image: ~39 B), its canvas and base (6 B) and up to 8
# frames queued on the writer (24 B).
_BYTES_PER_FRAME_PIXEL = 70
# On disk (rough): a PNG frame ~0.3 B per pixel; per particle, framedata_*.npz holds
# float32 positions and velocities (dim each) and four more arrays (8 in 2-D), a snapshot
# float64 positions, velocities, p and phase (6 in 2-D), a checkpoint (.npz, x2 for its
# rotation) float64 positions and velocities and 24 B more (56 B in 2-D).
_PNG_BYTES_PER_PIXEL = 0.3


def _disk_bytes_per_particle(dim: int) -> tuple[int, int, int]:
    """(framedata, snapshot, checkpoint) bytes per particle on disk (see above)."""
    return (4 + 2 * dim) * 4, (2 + 2 * dim) * 8, 2 * (2 * 8 * dim + 24)


# ------------------------------------------------------------ 3-D memory, item by item
# The 2-D model above is a measured total that 2-D refusals and --dry-run keep.  In 3-D
# the items grow at different rates (a third component of every vector, nine entries of
# the moment matrix, a ghost shell as large as the fluid in small boxes, four times as
# many neighbours), so each is counted.  The same items sum to 3.1 kB per particle for
# the 2-D benchmark at 60 x 120, against the measured model's 3.0 kB
# (tests/test_config3d.py).
# The particle state, sph/particles._FIELDS (the test counts them there): per entry of
# fluid and ghosts, and per fluid particle; "int" of the fluid is the neighbour count.
_STATE_ALL = {"vector": 7, "ivector": 1, "scalar": 6, "int": 3}
_STATE_FLUID = {"vector": 6, "matrix": 1, "scalar": 4, "int": 1}
_GRID_INTS = 2              # neighbours.py: each entry's cell and its place in the cell list
_BYTES_PER_SLOT = 4         # the neighbour table: an int32 a slot
# The PPE (isph/pressure.py): its assembly buffers, float64 value + int32 column for
# slots + 1 entries a row, and b and indptr; the AMG hierarchy per matrix entry (the
# at-rest row: the lattice neighbours and the diagonal): its own copy of the matrix (12 B)
# and pyamg's setup at its peak, 40 B -- measured with tracemalloc on lattice matrices of
# support 3 dx, 40.1 B per entry at 16x16x32 and 24x24x48 (79 and 83 entries a row) as at
# 60x120 and 100x200 in 2-D.
_CSR_BYTES_PER_ENTRY = 8 + 4
_PPE_BYTES_PER_ROW = 8 + 4
_AMG_BYTES_PER_ENTRY = 12 + 40
# Host copies: the state's positions, velocities (dim float64 each) and four scalars,
# twice (the step's NumPy copy for the outputs, and the one queued on the writer), and
# ten float64 vectors of the Krylov solve and its V-cycle.
_HOST_COPIES = 2
_KRYLOV_VECTORS = 10
_VALUE_BYTES = {"vector": lambda d: 8 * d, "ivector": lambda d: 4 * d,
                "matrix": lambda d: 8 * d * d, "scalar": lambda d: 8, "int": lambda d: 4}


def _state_bytes(items: dict, dim: int) -> int:
    return sum(count * _VALUE_BYTES[kind](dim) for kind, count in items.items())


def itemised_bytes_per_particle(dim: int, slots: int, ghosts: float, h_over_dx: float) -> int:
    """Bytes per fluid particle, item by item (see above): ``ghosts`` ghost entries per
    fluid particle (:func:`ghost_capacity` / particles), ``slots`` neighbour slots."""
    entries = lattice_points_within(SUPPORT_OVER_H * h_over_dx, dim)   # a row at rest
    return int((_state_bytes(_STATE_ALL, dim) + 4 * _GRID_INTS) * (1.0 + ghosts)
               + _state_bytes(_STATE_FLUID, dim)
               + _BYTES_PER_SLOT * slots
               + _CSR_BYTES_PER_ENTRY * (slots + 1) + _PPE_BYTES_PER_ROW
               + _AMG_BYTES_PER_ENTRY * entries
               + 8 * (_HOST_COPIES * (2 * dim + 4) + _KRYLOV_VECTORS))


def bytes_per_particle(dim: int, slots: int, ghosts: float, h_over_dx: float) -> int:
    """Memory per fluid particle (bytes): in 2-D the measured model (a floor of
    _BYTES_PER_PARTICLE, 1 kB of fields and 32 B a slot), in 3-D the itemised one."""
    if dim == 2:
        return max(_BYTES_PER_PARTICLE,
                   _BYTES_PER_PARTICLE_FIELDS + _BYTES_PER_NEIGHBOUR_SLOT * slots)
    return itemised_bytes_per_particle(dim, slots, ghosts, h_over_dx)


def _grid_count(every: float, t_end: float) -> int:
    """len(runner._grid(every, t_end)), without the list: the multiples of ``every`` up
    to t_end, and t_end itself when it is not one of them."""
    n = int(math.floor(t_end / every + TIME_EPS))
    return n + 1 + (1 if t_end - round(n * every, 12) > TIME_EPS else 0)


def _even(n: float) -> int:
    n = int(round(n))
    return n + (n % 2)


def _frame_shape(image_height: int, width: float, height: float) -> tuple[int, int]:
    """(rows, columns) of a frame: the layout of render.Renderer (the box scaled to the
    height left under the caption, then the colour-bar panel), without importing it."""
    H = _even(max(int(image_height), 64))
    fs = max(10, int(round(H / 40)))
    pad = max(8, int(round(0.035 * H)))
    box_h = H - int(round(fs * 1.9)) - pad
    box_w = _even(width * box_h / height)
    return H, _even(pad + box_w + pad + int(round(9.5 * fs)) + pad)


SUPPORT_OVER_H = 3.0   # the quintic kernel's support radius / h (kernel.SUPPORT; tested equal)
# Room in the neighbour table for the compression a flow can produce (~40 % more
# neighbours than at rest), and a few slots more.
_COMPRESSION_MARGIN = 1.4
_EXTRA_SLOTS = 8


def lattice_points_within(radius: float, dim: int) -> int:
    """The points of the unit lattice Z^dim in the closed ball of ``radius`` (lattice
    spacings) about one of them, that one included: exact, counted point by point
    (at most 11^3 of them in the supported range of h/dx)."""
    reach = int(math.floor(radius))
    r2 = radius * radius
    axis = range(-reach, reach + 1)
    if dim == 2:
        return sum(1 for i in axis for j in axis if i * i + j * j <= r2)
    return sum(1 for i in axis for j in axis for k in axis if i * i + j * j + k * k <= r2)


def auto_neighbour_slots(h_over_dx: float, dim: int = 2) -> int:
    """Slots in the neighbour table (solver.neighbour_capacity = 0), with room for the
    compression a flow can produce (~40 % more) and 8 more: in 2-D the lattice points in
    a disc of radius 3h, bounded by its area grown by half a spacing, pi (3h/dx + 1/2)^2;
    in 3-D the lattice points within 3h counted exactly (:func:`lattice_points_within`;
    the ball grown by half a spacing would hold 46 % more at h = dx, 180 against 123, and
    every slot costs 16 B a particle in the table and the PPE's buffers).  The closed
    ball, the particle itself included: at h = dx the 30 points at exactly 3h, outside
    the search's strict test (92 neighbours), come inside at the first compression.
    The one definition: particles.py sizes its table with it."""
    if dim == 3:
        at_rest = lattice_points_within(SUPPORT_OVER_H * h_over_dx, 3)
        return int(math.ceil(_COMPRESSION_MARGIN * at_rest)) + _EXTRA_SLOTS
    return int(math.ceil(_COMPRESSION_MARGIN * math.pi * (SUPPORT_OVER_H * h_over_dx + 0.5) ** 2)) \
        + _EXTRA_SLOTS


_auto_neighbour_slots = auto_neighbour_slots


def ghost_capacity(counts: tuple, h_over_dx: float) -> int:
    """Upper bound on the number of ghosts of a box of ``counts`` particles along each
    axis, (nx, ny) or (nx, ny, nz): bands of width 3h on every wall (or periodic images,
    as many), the blocks where two or three of them meet, with a margin for a fluid
    compressed against a wall (the +2 rows of ``band``).  The one definition: the
    memory estimate counts with it, particles.py sizes its fields with it."""
    band = int(math.ceil(SUPPORT_OVER_H * h_over_dx)) + 2
    if len(counts) == 2:
        nx, ny = counts
        # bands along the four walls, the four corner blocks, periodic images of the
        # bottom/top ghosts (the 2-D bound, unchanged: it sizes the pooled fields)
        return 2 * band * (nx + ny) + 8 * band * band + 2 * band * band
    # every image offset o in {-1, 0, 1}^3 \ {0}: as many ghosts as the block of
    # particles within a band of the walls it crosses, all of them along the others;
    # doubled where two or three walls meet, as the 2-D corner term is
    total = 0
    for o in itertools.product((-1, 0, 1), repeat=3):
        crossed = sum(1 for a in o if a)
        if crossed:
            total += (1 if crossed == 1 else 2) * math.prod(
                band if a else c for a, c in zip(o, counts))
    return total


def _physical_memory() -> int:
    try:
        n = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return _FALLBACK_MEMORY
    return n if n > 0 else _FALLBACK_MEMORY


def resource_estimate(cfg: Config, frame_shape: tuple[int, int] | None = None) -> dict:
    """What a run of ``cfg`` will produce and allocate, from the numbers alone (cheap at
    any value: nothing proportional to a count is built).  ``frame_shape`` (rows,
    columns): the frame's, where the caller knows it; by default the 2-D renderer's
    layout of the box (:func:`_frame_shape`), which this layer can compute.  A 3-D frame
    adds the perspective panel, whose width is the camera's (render.frame3d.frame_shape):
    2.4x the 2-D layout's columns for the benchmark's box.  Its buffers are small next
    to a 3-D run's particles (the 3-D benchmark at 32 x 32 x 64: 69 MB of frame buffers,
    29 MB by the 2-D layout, against 679 MB of particle data), so the validation's memory
    check takes the 2-D layout, and the dry run passes the 3-D shape."""
    c, s, o = cfg.case, cfg.solver, cfg.output
    dim = 3 if c.dim == 3 else 2
    counts = lattice_counts(cfg)
    particles = math.prod(counts)                              # as Derived
    ghosts = ghost_capacity(counts, s.h_over_dx)
    rows = _grid_count(o.every, cfg.time.t_end)
    frames = rows if o.video else 0
    checkpoints = _grid_count(o.checkpoint_every, cfg.time.t_end) - 1   # not at t* = 0
    if o.snapshot_times is not None:
        snapshots = len(set(o.snapshot_times))
    else:
        snapshots = int(math.floor(cfg.time.t_end + TIME_EPS))
    slots = s.neighbour_capacity or _auto_neighbour_slots(s.h_over_dx, dim)
    frame_h, frame_w = frame_shape or _frame_shape(o.frame_height, c.width, c.height)
    pixels = frame_h * frame_w
    per_particle = bytes_per_particle(dim, slots, ghosts / max(particles, 1), s.h_over_dx)
    frame_bytes = pixels * _BYTES_PER_FRAME_PIXEL if o.video else 0
    framedata, snapshot, checkpoint = _disk_bytes_per_particle(dim)
    disk = (frames * (_PNG_BYTES_PER_PIXEL * pixels + framedata * particles)
            + snapshots * snapshot * particles
            + checkpoints * checkpoint * particles)
    return {"diagnostics_rows": rows, "frames": frames, "checkpoints": checkpoints,
            "snapshots": snapshots, "particles": particles, "neighbour_slots": slots,
            "ghost_capacity": ghosts,
            "frame_pixels": pixels, "frame_shape": (frame_h, frame_w),
            "bytes_per_particle": per_particle, "particle_bytes": particles * per_particle,
            "frame_bytes": frame_bytes,
            "memory_bytes": particles * per_particle + frame_bytes,
            "disk_bytes": int(disk)}


INT32_MAX = 2 ** 31 - 1    # the largest index of an int32 array (neighbour table, CSR)


def _check_resources(cfg: Config, est: dict) -> None:
    o, t_end = cfg.output, cfg.time.t_end
    dim, h_over_dx = (3 if cfg.case.dim == 3 else 2), cfg.solver.h_over_dx
    if est["diagnostics_rows"] > _MAX_ROWS:
        raise ConfigError("output.every", f"t_end {t_end:g} / every {o.every:g} gives "
                          f"{est['diagnostics_rows']} diagnostics rows; the limit is "
                          f"{_MAX_ROWS}")
    if est["frames"] > _MAX_FRAMES:
        raise ConfigError("output.every", f"t_end {t_end:g} / every {o.every:g} gives "
                          f"{est['frames']} frames; the limit is {_MAX_FRAMES} (or set "
                          f"output.video: false)")
    if est["checkpoints"] > _MAX_CHECKPOINTS:
        raise ConfigError("output.checkpoint_every",
                          f"t_end {t_end:g} / checkpoint_every {o.checkpoint_every:g} gives "
                          f"{est['checkpoints']} checkpoints; the limit is "
                          f"{_MAX_CHECKPOINTS}")
    # the neighbour table and the PPE's CSR arrays hold a row of slots + 1 entries for
    # every fluid particle (ghosts have none), indexed with int32 (Taichi's indices, the
    # CSR row pointers): beyond 2^31 - 1 they would wrap, whatever the machine's memory
    entries = est["particles"] * (est["neighbour_slots"] + 1)
    if entries > INT32_MAX:
        key = "solver.neighbour_capacity" if cfg.solver.neighbour_capacity else "resolution.nx"
        raise ConfigError(key, f"{est['particles']} particles x "
                               f"{est['neighbour_slots'] + 1} neighbour slots are "
                               f"{entries:.3g} table entries, more than the 2^31 - 1 that "
                               f"32-bit indices reach: lower resolution.nx (or "
                               f"solver.neighbour_capacity / h_over_dx)")
    have = _physical_memory()
    need = est["memory_bytes"]
    if need > have:
        h, w = est["frame_shape"]
        # (a 3-D frame's size is the renderer's: it is not claimed here)
        frames = f"frames of {w} x {h} px" if dim == 2 else "the frames"
        what = (f"{est['particles']} particles x {est['bytes_per_particle']} B"
                + (f" + {frames}" if est["frame_bytes"] else ""))
        if est["frame_bytes"] > est["particle_bytes"]:
            key = "output.frame_height"
        elif cfg.solver.neighbour_capacity and est["frame_bytes"] + est["particles"] * \
                bytes_per_particle(dim, _auto_neighbour_slots(h_over_dx, dim),
                                   est["ghost_capacity"] / max(est["particles"], 1),
                                   h_over_dx) <= have:
            key = "solver.neighbour_capacity"   # the automatic capacity would fit
        else:
            key = "resolution.nx"
        raise ConfigError(key, f"the run needs about {need / 1e9:.1f} GB ({what}); this "
                               f"machine has {have / 1e9:.1f} GB")
