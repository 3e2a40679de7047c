"""Bounds: the supported range of every numeric key (:data:`BOUNDS`), and what a run
will write and allocate (:func:`resource_estimate`), counted from the numbers alone and
refused past the limits before anything proportional is built.

Generous for real physics, but a value past these is a typo or an attack: refused in one
line naming the key.
"""
from __future__ import annotations

import math
import os
import typing

from .errors import ConfigError, _shown
from .schema import TIME_EPS, Config, _get

# Memory per particle (fields, neighbour table with ~80 slots, CSR) is ~3 kB; refuse runs
# that cannot fit in a few GB rather than let them die in the middle.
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
    "case.width": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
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
                                              "particle count nx*ny is checked below"),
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
# Per particle: ~1 kB of fields + 32 B per neighbour slot (table, PPE rows, CSR).
_BYTES_PER_PARTICLE_FIELDS = 1000
_BYTES_PER_NEIGHBOUR_SLOT = 32
# Per frame pixel: the Renderer's box buffers (two float64 fields, two float64 scratch
# buffers, an int32 mask, an RGB image: ~39 B), its canvas and base (6 B) and up to 8
# frames queued on the writer (24 B).
_BYTES_PER_FRAME_PIXEL = 70
# On disk (rough): a PNG frame ~0.3 B per pixel; framedata_*.npz 8 float32 arrays per
# particle; a snapshot 6 float64 arrays; a checkpoint (.npz, x2 for its rotation) 56 B.
_PNG_BYTES_PER_PIXEL = 0.3
_FRAMEDATA_BYTES_PER_PARTICLE = 8 * 4
_SNAPSHOT_BYTES_PER_PARTICLE = 48
_CHECKPOINT_BYTES_PER_PARTICLE = 2 * 56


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


def auto_neighbour_slots(h_over_dx: float) -> int:
    """Slots in the neighbour table (solver.neighbour_capacity = 0): the lattice points in
    a disc of radius 3h, with room for the compression a flow can produce (~40 % more).
    The one definition: particles.py sizes its table with it."""
    return int(math.ceil(1.4 * math.pi * (SUPPORT_OVER_H * h_over_dx + 0.5) ** 2)) + 8


_auto_neighbour_slots = auto_neighbour_slots


def _physical_memory() -> int:
    try:
        n = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return _FALLBACK_MEMORY
    return n if n > 0 else _FALLBACK_MEMORY


def resource_estimate(cfg: Config) -> dict:
    """What a run of ``cfg`` will produce and allocate, from the numbers alone (cheap at
    any value: nothing proportional to a count is built)."""
    c, s, o = cfg.case, cfg.solver, cfg.output
    nx = int(cfg.resolution.nx)
    particles = nx * int(round(c.height / (c.width / nx)))     # as Derived
    rows = _grid_count(o.every, cfg.time.t_end)
    frames = rows if o.video else 0
    checkpoints = _grid_count(o.checkpoint_every, cfg.time.t_end) - 1   # not at t* = 0
    if o.snapshot_times is not None:
        snapshots = len(set(o.snapshot_times))
    else:
        snapshots = int(math.floor(cfg.time.t_end + TIME_EPS))
    slots = s.neighbour_capacity or _auto_neighbour_slots(s.h_over_dx)
    frame_h, frame_w = _frame_shape(o.frame_height, c.width, c.height)
    pixels = frame_h * frame_w
    per_particle = max(_BYTES_PER_PARTICLE,
                       _BYTES_PER_PARTICLE_FIELDS + _BYTES_PER_NEIGHBOUR_SLOT * slots)
    frame_bytes = pixels * _BYTES_PER_FRAME_PIXEL if o.video else 0
    disk = (frames * (_PNG_BYTES_PER_PIXEL * pixels
                      + _FRAMEDATA_BYTES_PER_PARTICLE * particles)
            + snapshots * _SNAPSHOT_BYTES_PER_PARTICLE * particles
            + checkpoints * _CHECKPOINT_BYTES_PER_PARTICLE * particles)
    return {"diagnostics_rows": rows, "frames": frames, "checkpoints": checkpoints,
            "snapshots": snapshots, "particles": particles, "neighbour_slots": slots,
            "frame_pixels": pixels, "frame_shape": (frame_h, frame_w),
            "bytes_per_particle": per_particle, "particle_bytes": particles * per_particle,
            "frame_bytes": frame_bytes,
            "memory_bytes": particles * per_particle + frame_bytes,
            "disk_bytes": int(disk)}


def _check_resources(cfg: Config, est: dict) -> None:
    o, t_end = cfg.output, cfg.time.t_end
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
    have = _physical_memory()
    need = est["memory_bytes"]
    if need > have:
        h, w = est["frame_shape"]
        what = (f"{est['particles']} particles x {est['bytes_per_particle']} B"
                + (f" + frames of {w} x {h} px" if est["frame_bytes"] else ""))
        if est["frame_bytes"] > est["particle_bytes"]:
            key = "output.frame_height"
        elif cfg.solver.neighbour_capacity and est["frame_bytes"] + est["particles"] * max(
                _BYTES_PER_PARTICLE, _BYTES_PER_PARTICLE_FIELDS + _BYTES_PER_NEIGHBOUR_SLOT
                * _auto_neighbour_slots(cfg.solver.h_over_dx)) <= have:
            key = "solver.neighbour_capacity"   # the automatic capacity would fit
        else:
            key = "resolution.nx"
        raise ConfigError(key, f"the run needs about {need / 1e9:.1f} GB ({what}); this "
                               f"machine has {have / 1e9:.1f} GB")
