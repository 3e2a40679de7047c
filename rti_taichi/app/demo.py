"""``rti-taichi demo``: a classroom Rayleigh-Taylor mushroom in well under a minute.

A coarse run (36 x 72 particles) of the two-phase instability with density ratio 3,
Re = 300 and Bo = 100 (the numbers of a study of Shadloo et al. (2011); in the
benchmark's units H = 1 m, g = 1 m/s^2, rho_light = 1 kg/m^3, so t* = t).  The interface
starts as a cosine of amplitude 0.08 H whose lowest point -- the seed of the spike -- is
in the middle of the box, so the mushroom grows in the centre and the picture's split
(particles left, pressure right) cuts it in two halves.  The run stops by itself
(status ``stopped_at_wall``) when the spike tip is 2 dx above the bottom wall, by then
the mushroom cap has rolled up; t_end = 5 is only a backstop.

Writes into ``renders/demo/`` (``--out``): the whole run folder (config.yaml,
diagnostics.csv, frames/, video.mp4, summary.json, ...) plus

* ``demo.gif`` -- every second frame, re-rendered 300 px high (small: ~1 MB), looping;
* ``still.png`` -- the final mushroom, re-rendered 720 px high: the last frame in which
  the spike tip is still at least 0.15 H above the bottom wall (:data:`STILL_CLEARANCE`;
  after that the cap flattens against the wall), or the last frame if none is.

The configuration is :data:`DEMO_CONFIG` (the same as ``configs/demo.yaml`` in the
repository, which ``rti-taichi run configs/demo.yaml`` runs without the GIF and still).
The demo replaces its own earlier output; another run folder of this program only with
``--overwrite``, and never a folder this program did not create (runfolder.py's rules).
"""
from __future__ import annotations

import time
from pathlib import Path


DEMO_CONFIG = {
    "name": "demo",
    "case": {
        "kind": "rti", "width": 1.0, "height": 2.0, "gravity": 1.0, "rho_light": 1.0,
        "density_ratio": 3.0, "viscosity_ratio": 3.0, "reynolds": 300.0, "bond": 100.0,
        "interface": {"mean": 1.0, "amplitude": 0.08, "shape": "cos", "mode": 1},
    },
    "resolution": {"nx": 36},
    "time": {"t_end": 5.0},
    "solver": {"cfl": 0.4, "stop_at_wall": True},   # (cfl: as validated, demo.yaml)
    "output": {"every": 0.05, "snapshot_times": [], "checkpoint_every": 10.0,
               "frame_height": 480, "right_field": "pressure", "progress": True},
}

GIF_HEIGHT = 300
GIF_STRIDE = 2
GIF_FPS = 10.0
STILL_HEIGHT = 720
STILL_CLEARANCE = 0.15      # spike tip height, in units of the box width H, for the still


def demo_config(overrides: list[str] | None = None):
    from ..config import load_config

    return load_config(data=DEMO_CONFIG, overrides=overrides)


def _is_demo_folder(path: Path) -> bool:
    """An earlier demo's folder: this program's demo.gif or still.png is in it, or it is
    this program's run folder of a demo that did not get that far (it failed, or was
    stopped before its GIF): marked, with a config.yaml named as the demo's."""
    from ..config import ConfigError, load_config
    from ..io import output
    from ..io.runfolder import read_marker

    if output.is_own(path / "demo.gif") or output.is_own(path / "still.png"):
        return True
    if read_marker(path, "run") is None or not (path / "config.yaml").is_file():
        return False
    try:
        return load_config(path / "config.yaml").name == DEMO_CONFIG["name"]
    except (ConfigError, OSError):
        return False


def write_gif_and_still(run_dir, cfg, log=print) -> tuple[Path | None, Path | None]:
    """demo.gif (every GIF_STRIDE-th frame and the last, GIF_HEIGHT px) and still.png
    (STILL_HEIGHT px, see the module docstring), re-rendered from frames/framedata_*.npz."""
    from .figures import field_values, framedata_files, make_renderer, read_state
    from ..io.video import save_png, write_gif

    run_dir = Path(run_dir)
    files = framedata_files(run_dir)
    if not files:
        return None, None
    field = cfg.output.right_field
    pick = files[::GIF_STRIDE]
    if pick[-1] != files[-1]:
        pick.append(files[-1])
    rd = make_renderer(cfg, field, GIF_HEIGHT)
    frames = []
    for f in pick:
        z = read_state(f)             # (output.load_npz: DataError naming a damaged file)
        frames.append(rd.render(z["x"], z["y"], z["phase"],
                                field_values(z, field, cfg, field), z["t_star"]))
    frames += [frames[-1]] * 10          # hold the final mushroom for a second
    gif = write_gif(frames, run_dir / "demo.gif", fps=GIF_FPS)
    big = make_renderer(cfg, field, STILL_HEIGHT)
    still_file = files[-1]
    for f in files:
        z = read_state(f, keys=("y", "phase"))
        heavy = z["phase"] != 0
        if heavy.any() and float(z["y"][heavy].min()) >= STILL_CLEARANCE * cfg.case.width:
            still_file = f
    z = read_state(still_file)
    log(f"demo: still at t* = {z['t_star']:.2f}")
    img = big.render(z["x"], z["y"], z["phase"], field_values(z, field, cfg, field),
                     z["t_star"])
    still = save_png(img, run_dir / "still.png")
    return gif, still


def run_demo(out="renders/demo", overwrite: bool = False, quiet: bool = False,
             overrides: list[str] | None = None, log=print, observers=()) -> int:
    """Run the demo into ``out``; returns the run's exit code.  ``observers``: see
    :class:`~rti_taichi.app.runner.Run` (the live view is one)."""
    from ..io.runfolder import prepare_folder
    from .runner import EXIT_SIGNAL, Run
    from ..sph.runtime import init_taichi

    from ..io.runfolder import RunFolderError, expand_user, resolve
    from ..sph.runtime import threads_from_env

    t0 = time.perf_counter()
    threads_from_env()  # a bad RTI_TAICHI_THREADS is refused before any folder exists

    out = expand_user(out)
    if out.is_dir() and any(out.iterdir()) and not (overwrite or _is_demo_folder(out)):
        raise RunFolderError(f"{out} exists and is not a demo folder: choose another --out "
                             f"(--overwrite replaces only a folder that rti-taichi wrote)")
    cfg = demo_config(overrides)
    cfg.output.dir = str(out)
    if quiet:
        cfg.output.progress = False
    lock = prepare_folder(out, overwrite=True, resume=False)
    out = resolve(out)
    with lock:  # the folder is this run's until it ends
        init_taichi()
        code = Run(cfg, out, render=True, log=log, observers=observers).execute()
        if code in EXIT_SIGNAL.values():      # stopped by a signal before the end
            log(f"demo: stopped; rti-taichi demo --out {out} starts it again (its GIF and "
                f"still are made at the end of a demo)")
            return code
        gif, still = write_gif_and_still(out, cfg, log=log)
    wall = time.perf_counter() - t0
    if gif:
        log(f"demo: {out / 'video.mp4'}, {gif} ({gif.stat().st_size / 1e6:.2f} MB), {still}")
    log(f"demo: {wall:.1f} s wall time")
    return code


def add_demo_parser(sub) -> None:
    p = sub.add_parser("demo", help="a coarse classroom run: video, GIF and still of the "
                       "mushroom in under a minute",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", default="renders/demo", help="output folder (default renders/demo)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out even if it is not an earlier demo's folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the demo configuration; repeatable")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from .live import add_arguments
    add_arguments(p)


def cmd_demo(args) -> int:
    # errors (a bad --set, a folder that is not ours, a full disk, a taken --port) are
    # turned into one line by cli.main
    from . import live
    with live.session(args, demo_config(args.overrides), args.out) as view:
        code = run_demo(args.out, overwrite=args.overwrite, quiet=args.quiet,
                        overrides=args.overrides, observers=view.observers)
        return view.linger(code)
