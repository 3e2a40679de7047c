"""Pictures made from a finished run folder: re-rendered frames and movies, the stage figure.

``rti-taichi render RUN_DIR``
    Re-renders every saved frame (``frames/framedata_*.npz``) with another right-half
    field, pixel height or colour range, into ``RUN_DIR/rerender/`` (``frames/`` +
    ``video.mp4`` + ``rerender.json``).  Each file is written in place atomically (so
    none is ever half-written) and recorded as this program's; ``rerender.json`` says
    ``"status": "incomplete"`` until the last file is written.  Nothing else in the
    output folder is touched: stale frames of a longer earlier re-render are removed
    only if this program wrote them (:func:`rti_taichi.io.output.remove_own`).

``rti-taichi figure stages RUN_DIR...``
    One column per run, one row per instant: the frame (left half particles, right half
    pressure) nearest to each requested t*, as in Figs. 3-5 of Shadloo et al. (2011);
    written as PNG and PDF.

Which fields can be re-rendered from a frame
--------------------------------------------
Frame data written by this version hold ``x, y, phase, values`` (the run's own right-half
field) and ``vx, vy, p`` (float32).  So:

* ``pressure`` is ``p`` (older frame data: only if the run rendered pressure);
* ``speed`` is ``|(vx, vy)|`` (older frame data: only if the run rendered speed);
* ``vorticity`` is the run's own ``values`` when the run rendered vorticity (the solver's
  corrective-gradient estimate with its no-slip ghosts).  Otherwise it is estimated here,
  on the host, by :func:`vorticity_estimate`: the same corrective SPH gradient (quintic
  kernel, support 3h, volumes 1/psi) with mirror ghosts of reversed velocity at the walls
  (periodic images for periodic sides), which is how the solver's ghosts are made; on a
  30 x 60 run rendered with vorticity it reproduces the solver's field to 1e-6 of max|w|
  (float32 rounding of the saved positions and velocities), next to the walls included.

Nothing here changes the physics data: the run folder is only read.
"""
from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io import output
from ..config import BOUNDS
from ..io.output import DataError
from ..io.runfolder import write_marker

from ..config import CHOICES  # noqa: E402

# a video's frame rate: below 0.1 a frame lasts 10 s, above 120 players drop frames
MIN_FPS, MAX_FPS = 0.1, 120.0
FIELDS = CHOICES["output.right_field"]   # (the one option list: config/schema.py)

# Image height bounds (px) of a re-render or a figure panel: the run's own
# output.frame_height range (64: the caption; 4320: 8K).  Checked before anything is
# allocated (a 200000-px frame would need tens of gigabytes).
MIN_IMAGE_HEIGHT = int(BOUNDS["output.frame_height"].low)
MAX_IMAGE_HEIGHT = int(BOUNDS["output.frame_height"].high)

# the per-particle arrays of frame data and snapshots (all of one length when present)
_PARTICLE_KEYS = ("x", "y", "phase", "values", "vx", "vy", "p")
STATE_KEYS = ("t_star", "x", "y", "phase")


class RunDataError(DataError):
    """A run folder lacks what is needed, or an option does not fit it (a user error: one
    line, exit code 2).  A :class:`~rti_taichi.io.output.DataError`, so the CLI boundary
    turns it into one line wherever it is raised (the demo and the studies use these
    functions too)."""


def check_image_height(height: int, what: str = "--height") -> int:
    """``height`` if within [MIN_IMAGE_HEIGHT, MAX_IMAGE_HEIGHT], else RunDataError."""
    if not MIN_IMAGE_HEIGHT <= height <= MAX_IMAGE_HEIGHT:
        raise RunDataError(f"{what} must be within {MIN_IMAGE_HEIGHT}..{MAX_IMAGE_HEIGHT} px "
                           f"(as output.frame_height), got {height}")
    return int(height)


# --------------------------------------------------------------------------- run folder
def load_run_config(run_dir):
    """The run's resolved configuration (``RUN_DIR/config.yaml``)."""
    from ..config import ConfigError, load_config

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise RunDataError(f"{path} not found (is {run_dir} a run folder?)")
    try:
        return load_config(path)
    except ConfigError as exc:
        raise RunDataError(f"{path}: {exc}")


def run_meta(cfg) -> dict:
    """The renderer's caption and pressure-range metadata, as the runner builds it."""
    c, d = cfg.case, cfg.derived()
    return {"density_ratio": c.density_ratio, "reynolds": c.reynolds,
            "bond": c.bond if d.sigma > 0 else None, "rho_heavy": d.rho_heavy,
            "rho_light": d.rho_light, "gravity": d.gravity, "sigma": d.sigma}


def case_title(cfg, unicode: bool = True) -> str:
    """'rho2/rho1 = 3, Re = 300, Bo = 100' (Bo left out without surface tension)."""
    m = run_meta(cfg)
    parts = [("\u03c1\u2082/\u03c1\u2081" if unicode else "rho2/rho1")
             + f" = {m['density_ratio']:g}", f"Re = {m['reynolds']:g}"]
    if m["bond"] is not None:
        parts.append(f"Bo = {m['bond']:g}")
    return ", ".join(parts)


def framedata_files(run_dir) -> list[Path]:
    return sorted((Path(run_dir) / "frames").glob("framedata_*.npz"))


def snapshot_files(run_dir) -> list[Path]:
    return sorted((Path(run_dir) / "snapshots").glob("snapshot_t*.npz"))


def _what(path) -> str:
    return "snapshot" if Path(path).name.startswith("snapshot") else "frame data file"


def read_state(path, keys: tuple[str, ...] = STATE_KEYS) -> dict:
    """The arrays of a frame-data or snapshot file (:func:`rti_taichi.io.output.load_npz`:
    never unpickled), checked: ``keys`` present, ``t_star`` a finite number, the
    per-particle arrays 1-D and of one length.  DataError naming the file otherwise."""
    path = Path(path)
    z = output.load_npz(path, keys=keys, what=_what(path))
    if "t_star" in z:
        z["t_star"] = output.finite_scalar(z, "t_star", path)
    n = None
    for k in _PARTICLE_KEYS:
        if k in z:
            a = z[k]
            if a.ndim != 1 or (n is not None and a.shape[0] != n):
                raise DataError(f"{path}: {k} has shape {a.shape}, expected ({n},) "
                                f"(damaged, or not written by this program?)")
            n = a.shape[0] if n is None else n
    return z


# t* of each file read so far, by (path, size, mtime): stage_panel asks for every file
# once per requested instant, and load_npz reads whole files
_t_star_cache: dict = {}


def t_star_of(path) -> float:
    """t* stored in a frame-data or snapshot file (DataError if damaged)."""
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key is not None and key in _t_star_cache:
        return _t_star_cache[key]
    t = float(read_state(path, keys=("t_star",))["t_star"])
    if key is not None:
        _t_star_cache[key] = t
    return t


# ------------------------------------------------------------------------ the fields
def vorticity_estimate(x, y, vx, vy, width: float, height: float, h: float,
                       periodic: bool = False) -> np.ndarray:
    """omega = dv_y/dx - dv_x/dy (1/s) per particle, host-side (SciPy k-d tree).

    The solver's operator (``operators.vorticity_field``): corrective gradient
    ``G_i = sum_j (v_j - v_i) (x) grad W_ij / psi_j``, times ``L_i^T`` with
    ``L_i = (sum_j (x_j - x_i) (x) grad W_ij / psi_j)^-T`` (identity where that moment
    matrix is near singular), ``psi_i = sum_j W_ij``.  Walls: mirror images of the
    particles within 3h, with reversed velocity (no slip); periodic sides: shifted copies.
    One formula with the solver's: :func:`rti_taichi.sph.twins.velocity_gradient_noslip`.
    """
    from ..sph.twins import velocity_gradient_noslip

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    vx, vy = np.asarray(vx, np.float64), np.asarray(vy, np.float64)
    # a particle outside the box (a diverged run's last frame) or non-finite has no
    # vorticity (NaN: drawn as the lowest band) and takes no part in the neighbour search,
    # which a coordinate of 1e300 m would break
    inside = (np.isfinite(x) & np.isfinite(y) & np.isfinite(vx) & np.isfinite(vy)
              & (x >= 0) & (x <= width) & (y >= 0) & (y <= height))
    out = np.full(x.size, np.nan)
    if inside.any():
        g = velocity_gradient_noslip(x[inside], y[inside], vx[inside], vy[inside], width,
                                     height, h, periodic)
        out[inside] = g[:, 1, 0] - g[:, 0, 1]
    return out


def field_values(data, field: str, cfg, recorded_field: str | None = None) -> np.ndarray:
    """Per-particle values of ``field`` from a frame-data or snapshot mapping.

    ``recorded_field``: the field stored as ``values`` (the run's output.right_field).
    Raises :class:`RunDataError` when the data cannot give that field.
    """
    keys = set(data.keys()) if hasattr(data, "keys") else set(data.files)
    recorded = recorded_field if "values" in keys else None
    if field == "pressure":
        if "p" in keys:
            return np.asarray(data["p"], np.float64)
        if recorded == "pressure":
            return np.asarray(data["values"], np.float64)
    elif field == "speed":
        if "vx" in keys and "vy" in keys:
            return np.hypot(np.asarray(data["vx"], np.float64), np.asarray(data["vy"], np.float64))
        if recorded == "speed":
            return np.asarray(data["values"], np.float64)
    elif field == "vorticity":
        if recorded == "vorticity":
            return np.asarray(data["values"], np.float64)
        if "vx" in keys and "vy" in keys:
            d = cfg.derived()
            return vorticity_estimate(data["x"], data["y"], data["vx"], data["vy"],
                                      cfg.case.width, cfg.case.height, d.h,
                                      periodic=cfg.case.sides == "periodic")
    else:
        raise RunDataError(f"unknown field {field!r}; choose one of {', '.join(FIELDS)}")
    raise RunDataError(f"the saved data hold no {field} (frames written before vx, vy and p "
                       f"were stored only have the run's own field, {recorded_field})")


def _two_d_only(cfg) -> None:
    """A 3-D run renders its frames, its video and its interface surfaces while it runs;
    re-rendering from the saved states is the 2-D renderer's (RunDataError)."""
    if cfg.case.dim == 3:
        raise RunDataError("a 3-D run: its frames and video.mp4 are written during the "
                           "run; rti-taichi render and figure stages are 2-D only")


def make_renderer(cfg, field: str, image_height: int, value_range=None,
                  per_frame: bool = False):
    """A :class:`~rti_taichi.render.renderer.Renderer` for this run's box and case.

    ``value_range``: fixed (lo, hi); ``per_frame``: each frame's own min/max; neither:
    the renderer's default (pressure: the hydrostatic range rho_heavy g H_box)."""
    _two_d_only(cfg)       # before the renderer's import starts Taichi
    from ..render.renderer import Renderer

    meta = run_meta(cfg)
    if per_frame:
        # without rho_heavy and gravity the renderer picks each frame's own range
        meta = {k: v for k, v in meta.items() if k not in ("rho_heavy", "gravity")}
    d = cfg.derived()
    return Renderer(cfg.case.width, cfg.case.height, d.dx, d.h, image_height=image_height,
                    right_field=field, value_range=value_range, meta=meta)


def _robust_max(v: np.ndarray) -> float:
    v = np.abs(v[np.isfinite(v)])
    return float(np.percentile(v, 99.5)) if v.size else 0.0


# ------------------------------------------------------------------- stale frames
_FRAME_NAME = re.compile(r"frame_(\d+)\.png")


def remove_stale_frames(frames_dir: Path, n: int) -> list[Path]:
    """Delete ``frame_K.png`` with K >= n in ``frames_dir`` -- only files this program
    wrote (:func:`rti_taichi.io.output.remove_own`); returns those it had to keep."""
    kept = []
    if not frames_dir.is_dir():
        return kept
    for p in sorted(frames_dir.iterdir()):
        m = _FRAME_NAME.fullmatch(p.name)
        if m and int(m.group(1)) >= n and not output.remove_own(p):
            kept.append(p)
    return kept


# --------------------------------------------------------------------------- rerender
def rerender_run(run_dir, field: str | None = None, image_height: int | None = None,
                 value_range: Sequence[float] | None = None, per_frame: bool = False,
                 fps: float = 20.0, out=None, log=print) -> dict:
    # (~90 lines: the checks, the read of every frame before anything is written, and the
    # ordered writes that keep an earlier re-render intact on failure belong together)
    """Re-render all frames of a finished run; returns a summary dict.

    Colour range: ``value_range`` if given, else each frame's own with ``per_frame``,
    else pressure: the hydrostatic range (as the run itself); speed / vorticity: one
    range for the whole movie, from the 99.5th percentile of |value| of every frame
    (speed [0, s], vorticity [-w, w]) so that colours mean the same in every frame.
    """
    from ..io.video import encode_frames, save_png

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    _two_d_only(cfg)
    recorded = cfg.output.right_field
    field = field or recorded
    if field not in FIELDS:
        raise RunDataError(f"unknown field {field!r}; choose one of {', '.join(FIELDS)}")
    files = framedata_files(run_dir)
    if not files:
        raise RunDataError(f"no frame data in {run_dir / 'frames'} (was the run made with "
                           f"--no-render or output.video: false?)")
    if image_height is not None:
        height = check_image_height(int(image_height), "--height")
    else:
        height = check_image_height(int(cfg.output.frame_height),
                                    "the run's output.frame_height (pass --height)")
    out = Path(out) if out else run_dir / "rerender"
    if out.resolve() == run_dir.resolve() or out.resolve() == (run_dir / "frames").resolve():
        raise RunDataError(f"--out {out} would overwrite the run's own frames")
    if out.exists() and not out.is_dir():
        raise RunDataError(f"--out {out} exists and is not a folder")
    from ..io.runfolder import read_marker, write_marker

    fresh = not out.is_dir() or not any(out.iterdir())
    if not fresh and not (out / "rerender.json").is_file() \
            and read_marker(out, kind="rerender") is None:
        raise RunDataError(f"--out {out} exists and is not an earlier re-render (no "
                           f"rerender.json); choose another folder")
    if not fresh and (out / "rerender.json").is_file():
        # an earlier re-render of another run: replacing it would lose that run's frames
        earlier = output.read_json_record(out / "rerender.json", "rerender record") or {}
        other = earlier.get("run_dir")
        if other and Path(other).resolve() != run_dir.resolve():
            raise RunDataError(f"--out {out} holds a re-render of another run ({other}); "
                               f"choose another folder")
    t0 = time.perf_counter()
    vr = tuple(value_range) if value_range is not None else None
    # every frame is read once before anything is written, so that a damaged file (or
    # one without the field) is refused with the earlier re-render left as it was
    one_range = vr is None and not per_frame and field in ("speed", "vorticity")
    top = 0.0
    for k, f in enumerate(files):
        z = read_state(f)
        if one_range:
            top = max(top, _robust_max(field_values(z, field, cfg, recorded)))
        elif k == 0:
            field_values(z, field, cfg, recorded)   # (RunDataError if the field is not there)
    if one_range:
        top = top if top > 0 else 1.0
        vr = (0.0, top) if field == "speed" else (-top, top)
    rd = make_renderer(cfg, field, height, value_range=vr, per_frame=per_frame)
    # Written in place, file by file (each atomically, through output.py, so recorded as
    # this program's); rerender.json says "incomplete" until the end, and the old video
    # (if this program's) goes first so that it never sits next to newer frames.
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    if fresh and output.owning_run_folder(frames_dir / "frame_00000.png") is None:
        # a new folder outside any run folder (--out elsewhere, or a run made before
        # run folders were marked): marked, so that what is written here is recorded
        # and a later re-render may remove its own stale frames
        write_marker(out, kind="rerender")
    output.write_json(out / "rerender.json", {"run_dir": str(run_dir), "field": field,
                                              "status": "incomplete"})
    output.remove_own(out / "video.mp4")
    pngs = []
    for k, f in enumerate(files):
        z = read_state(f)
        vals = field_values(z, field, cfg, recorded)
        img = rd.render(z["x"], z["y"], z["phase"], vals, z["t_star"])
        pngs.append(save_png(img, frames_dir / f"frame_{k:05d}.png"))
    encode_frames(pngs, out / "video.mp4", fps=fps)
    kept = remove_stale_frames(frames_dir, len(pngs))
    if kept:
        log(f"rti-taichi: warning: {frames_dir}: kept {len(kept)} older frame(s) from "
            f"{kept[0].name} on, not recorded as written by this program; delete them "
            f"yourself if they are stale")
    summary = {"run_dir": str(run_dir), "field": field, "frames": len(pngs),
               "image_shape": list(rd.image_shape), "fps": fps,
               "value_range": list(vr) if vr else ("per-frame" if per_frame else
                                                   list(rd.value_range or ())),
               "wall_s": round(time.perf_counter() - t0, 3), "status": "complete"}
    output.write_json(out / "rerender.json", summary)
    summary["out"] = str(out)
    log(f"{len(pngs)} frames of {field} ({rd.image_shape[1]} x {rd.image_shape[0]} px) and "
        f"video.mp4 in {out} ({summary['wall_s']:.1f} s)")
    return summary


# ---------------------------------------------------------------------- stage figure
@dataclass
class Panel:
    image: np.ndarray
    t_star: float
    source: str
    requested: float = math.nan
    off: bool = False


def stage_panel(run_dir, cfg, t: float, renderer, field: str = "pressure") -> Panel:
    """The image of the run at the saved state nearest to t* = t: a snapshot or a frame's
    data, re-rendered with ``renderer`` (a snapshot wins a tie: it is full precision);
    without any saved data, the nearest frame PNG as it is."""
    cands = []
    for f in snapshot_files(run_dir):
        cands.append((abs(t_star_of(f) - t), 0, f))
    for f in framedata_files(run_dir):
        cands.append((abs(t_star_of(f) - t), 1, f))
    if cands:
        _, _, best = min(cands, key=lambda c: (c[0], c[1]))
        z = read_state(best)
        vals = field_values(z, field, cfg, cfg.output.right_field
                            if best.name.startswith("framedata") else None)
        ts = z["t_star"]
        img = renderer.render(z["x"], z["y"], z["phase"], vals, ts)
        return Panel(img, ts, best.name)
    pngs = sorted((Path(run_dir) / "frames").glob("frame_*.png"))
    if not pngs:
        raise RunDataError(f"{run_dir} has no snapshots, frame data or frames")
    diag = Path(run_dir) / "diagnostics.csv"
    if not diag.is_file():
        raise RunDataError(f"{run_dir}: frames without frame data or diagnostics.csv")
    times = [r["t_star"] for r in output.read_csv(diag, required=("t_star",),
                                                  min_rows=1)][: len(pngs)]
    k = int(np.argmin([abs(ts - t) for ts in times]))
    from ..io.video import read_frame

    return Panel(read_frame(pngs[k]), times[k], pngs[k].name)


def stages_figure(run_dirs: Sequence, times: Sequence[float] = (1.0, 3.0, 5.0), out=None,
                  image_height: int = 720, box_only: bool = False, dpi: int | None = None,
                  log=print, overwrite: bool = False) -> list[Path]:
    """The stage figure (one column per run, one row per t*); returns [png, pdf].

    A panel whose saved state is further than output.every/2 from the requested t* (a
    run that stopped early, or was not saved there) says so in its title.  ``dpi``
    default: the panels' own pixel size (images are not resampled, within 100-300 dpi).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not run_dirs:
        raise RunDataError("figure stages needs at least one run folder")
    if not times:
        raise RunDataError("--times needs at least one value")
    image_height = check_image_height(int(image_height), "--height")
    out = Path(out) if out else Path("renders") / "figures" / "stages.png"
    stem = out.with_suffix("") if out.suffix.lower() in (".png", ".pdf") else out
    configs = []
    for rdir in run_dirs:          # every folder checked before anything starts Taichi
        rdir = Path(rdir)
        if not rdir.is_dir():
            raise RunDataError(f"run folder {rdir} not found")
        configs.append((rdir, load_run_config(rdir)))
        _two_d_only(configs[-1][1])
    columns = []
    for rdir, cfg in configs:
        rd = make_renderer(cfg, "pressure", image_height)
        panels = []
        for t in times:
            p = stage_panel(rdir, cfg, float(t), rd)
            p.requested = float(t)
            p.off = abs(p.t_star - t) > 0.5 * cfg.output.every + 1e-9
            if p.off:
                log(f"rti-taichi: warning: {rdir}: nothing saved near t* = {t:g}; showing "
                    f"t* = {p.t_star:.3f} ({p.source})")
            if box_only:
                p.image = rd.box_view(p.image) if p.image.shape == rd.image_shape else p.image
            panels.append(p)
        columns.append((cfg, panels))
    nr, nc = len(times), len(columns)
    ih, iw = columns[0][1][0].image.shape[:2]
    pw = 2.6 if box_only else 3.2                           # inches per panel
    ph = pw * ih / iw
    fig, axes = plt.subplots(nr, nc, figsize=(pw * nc, (ph + 0.55) * nr), squeeze=False)
    for c, (cfg, panels) in enumerate(columns):
        for r, p in enumerate(panels):
            ax = axes[r][c]
            ax.imshow(p.image, interpolation="none")
            ax.set_axis_off()
            note = f" (nearest to {p.requested:g})" if p.off else ""
            ax.set_title(f"{case_title(cfg)}\n$t^*$ = {p.t_star:.2f}{note}", fontsize=9)
    fig.tight_layout(pad=0.4, h_pad=0.6, w_pad=0.4)
    if dpi is None:
        dpi = int(min(max(iw / pw, 100), 300))
    targets = [stem.with_name(stem.name + ext) for ext in (".png", ".pdf")]
    try:
        _check_targets(targets, overwrite)      # both, before either or a folder is written
        if not stem.parent.exists():
            # a new folder is this program's (marked): its figures are then replaced by
            # the next run of this command, while a file of the user's next to them never is
            stem.parent.mkdir(parents=True)
            write_marker(stem.parent, kind="figures")
        written = [output.save_figure(fig, path, replace_foreign=overwrite, dpi=dpi)
                   for path in targets]
    finally:
        plt.close(fig)
    log(f"wrote {written[0]} and {written[1]} ({nc} run(s) x {nr} instant(s))")
    return written


def _check_targets(paths, overwrite: bool) -> None:
    """DataError for a figure path inside a run, study or sweep folder of this program
    (its frames and figures are that folder's: --overwrite does not make them the
    figure's), or, without ``overwrite``, for an existing file this program may not
    replace."""
    from ..io.runfolder import read_marker

    for path in paths:
        root = output.owning_run_folder(path)
        if root is not None and read_marker(root, "figures") is None:
            raise output.DataError(f"{path} is inside {root}, a folder of rti-taichi's run, "
                                   f"study or sweep outputs; write figures elsewhere")
        if not overwrite:
            output.refuse_foreign(path)


# ------------------------------------------------------------------------------- CLI
def _fail(message: str) -> int:
    print(f"rti-taichi: error: {message}", file=sys.stderr)
    return 2


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise RunDataError(f"{what}: expected comma-separated numbers, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise RunDataError(f"{what}: values must be finite, got {text!r}")
    return vals


def add_render_parser(sub) -> None:
    p = sub.add_parser("render", help="re-render the frames and video of a finished run",
                       description="Re-render every saved frame of RUN_DIR (frames/"
                       "framedata_*.npz) into RUN_DIR/rerender/ (frames/ + video.mp4).")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--field", choices=FIELDS,
                   help="right-half field (default: the run's output.right_field)")
    p.add_argument("--height", type=int, help="image height in px (default: the run's)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--range", dest="value_range", metavar="LO,HI",
                   help="fixed colour range (negative values: --range=-1,1)")
    g.add_argument("--per-frame", action="store_true",
                   help="each frame's own min/max colour range")
    p.add_argument("--fps", type=float, default=20.0, help="video frame rate (default 20)")
    p.add_argument("--out", help="output folder (default RUN_DIR/rerender)")


def cmd_render(args) -> int:
    try:
        vr = None
        if args.value_range:
            vr = _floats(args.value_range, "--range")
            if len(vr) != 2 or not vr[1] > vr[0]:
                raise RunDataError(f"--range: expected LO,HI with HI > LO, "
                                   f"got {args.value_range!r}")
        if not MIN_FPS <= args.fps <= MAX_FPS:
            raise RunDataError(f"--fps must be in [{MIN_FPS:g}, {MAX_FPS:g}], got {args.fps}")
        if args.height is not None:
            check_image_height(args.height, "--height")
        if not Path(args.run_dir).is_dir():
            raise RunDataError(f"run folder {args.run_dir} not found")
        rerender_run(args.run_dir, field=args.field, image_height=args.height, value_range=vr,
                     per_frame=args.per_frame, fps=args.fps, out=args.out)
    except (RunDataError, DataError) as exc:
        return _fail(str(exc))
    return 0


def add_figure_parser(sub) -> None:
    p = sub.add_parser("figure", help="figures from run folders (stages)")
    fsub = p.add_subparsers(dest="figure", required=True, parser_class=type(p))
    s = fsub.add_parser("stages", help="one column per run, one row per instant (PNG + PDF)",
                        description="The frame nearest to each t* (left half particles, "
                        "right half pressure) for each run, as Figs. 3-5 of the seed paper.")
    s.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    s.add_argument("--times", default="1,3,5", help="instants t* (default 1,3,5)")
    s.add_argument("--out", help="output path; .png and .pdf are both written "
                   "(default renders/figures/stages.png)")
    s.add_argument("--height", type=int, default=720, help="panel height in px (default 720)")
    s.add_argument("--box-only", action="store_true",
                   help="only the box (no caption, legend or colour bar next to it)")
    s.add_argument("--dpi", type=int, help="resolution of the PNG (default: the panels' "
                   "own pixel size)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace the output files even if rti-taichi did not write them "
                   "(without it an existing file of someone else's is refused)")


def cmd_figure(args) -> int:
    try:
        if args.figure == "stages":
            times = _floats(args.times, "--times")
            check_image_height(args.height, "--height")
            if args.dpi is not None and not 10 <= args.dpi <= 1200:
                raise RunDataError(f"--dpi must be within 10..1200, got {args.dpi}")
            stages_figure(args.run_dirs, times, out=args.out, image_height=args.height,
                          box_only=args.box_only, dpi=args.dpi, overwrite=args.overwrite)
    except (RunDataError, DataError) as exc:
        hint = " (or pass --overwrite)" if "not replaced" in str(exc) else ""
        return _fail(f"{exc}{hint}")
    return 0
