"""The run loop: schedule outputs, write the run folder, never lose work.

Run folder layout (``renders/<name>/`` or ``output.dir``)::

    config.yaml        the resolved configuration (everything needed to reproduce)
    diagnostics.csv    a row every output.every (see diagnostics.COLUMNS)
    snapshots/         snapshot_t<T>.npz at output.snapshot_times (t_star, x, y, vx, vy, p,
                       phase; z and vz in 3-D, where z is the vertical)
    interface_t<T>.csv the interface at each snapshot time (2-D polylines; in 3-D
                       interface_t<T>.ply, a triangulated surface)
    frames/            frame_00000.png ... and framedata_00000.npz (t_star, x, y, phase,
                       the shown field, vx, vy, p, and z, vz in 3-D: enough to re-render)
    video.mp4          H.264 / yuv420p, encoded while the run goes (from the PNG frames
                       at the end after a --resume), closed at the end and on early stop
    checkpoints/       ckpt_<step>.npz + .json every output.checkpoint_every and at the end
                       (see checkpoint.py: arrays and JSON, checksummed, never pickles)
    .rti-taichi-run.json, .rti-taichi-manifest.jsonl, .rti-taichi.lock
                       the marker (written first), the record of every file written
                       here, the lock (see runfolder.py)
    summary.json       n_particles, grid (the lattice's counts per axis), steps, wall_s,
                       particle_steps_per_s, t_star_end, status

Status values: completed, stopped_at_wall (the spike reached 2 dx above the bottom wall:
a clean, successful stop), interrupted (SIGINT/SIGTERM: exit 130/143, a checkpoint of
the last step, continue with --resume), diverged (watchdog: exit 3, the reason names the
cause and the step, the checkpoints hold the last good state), failed (an unexpected
exception, i.e. a bug: recorded here, then the traceback).
"""
from __future__ import annotations

import os
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io import checkpoint, output
from ..config import Config
from ..config.names import time_label
from ..isph.diagnostics import COLUMNS, laplace, row
from ..io.runfolder import RunFolderError
from ..linalg.blas import one_blas_thread
from ..io.writer import BackgroundWriter
from . import schedule
from .progress import Progress

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED = 0, 2, 3
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


def default_run_dir(cfg: Config) -> Path:
    """``output.dir`` (``~`` expanded), or ``renders/<name>``."""
    from ..io.runfolder import expand_user

    return expand_user(cfg.output.dir) if cfg.output.dir else Path("renders") / cfg.name


def newest_checkpoint_name(run_dir: Path) -> str | None:
    found = checkpoint.listing(Path(run_dir) / "checkpoints")
    return found[-1][1].name if found else None


class Run:
    """Execute one configured run into ``run_dir``."""

    def __init__(self, cfg: Config, run_dir: Path, resume: bool = False,
                 render: bool = True, log=print, observers: Sequence = ()):
        """``observers``: objects with ``frame(t_star, image, row, fraction, eta_s)``
        (called at every diagnostics row with the RGB frame, uint8 (H, W, 3), or None
        without rendering; the diagnostics row; the fraction of t_end done; the
        estimated seconds left or None) and ``finished(status, summary)`` (once, when
        the run has ended and summary.json is written): the live view and the Python
        API's callbacks.  An observer may also have ``frame_encoded(png, t_star)``: the PNG
        bytes of each frame as written to frames/ and its t*, called on the output thread
        (an exception there ends the run as failed, as a failed write does)."""
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.resume = resume
        self.render_enabled = render and cfg.output.video
        self.log = log
        self.stop_signal = None
        self.table = output.CsvTable(COLUMNS)   # diagnostics.csv
        self.renderer = None
        self.writer: BackgroundWriter | None = None
        self.video_writer = None
        self.observers = list(observers)
        self._t_loop0 = time.perf_counter()
        self._fraction0 = 0.0

    # ------------------------------------------------------------------ setup
    def _install_signals(self):
        def handler(signum, frame):
            self.stop_signal = signum
        if threading.current_thread() is not threading.main_thread():
            self._old = {}  # (signals reach only the main thread; a worker thread's run
            return          # is stopped by its owner)
        self._old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _restore_signals(self):
        for s, h in getattr(self, "_old", {}).items():
            signal.signal(s, h)

    def _make_renderer(self, sim):
        if not self.render_enabled:
            return None
        from ..render.renderer import Renderer, value_range_for
        c, d = self.cfg.case, sim.d
        meta = {"density_ratio": c.density_ratio, "reynolds": c.reynolds,
                "bond": c.bond if d.sigma > 0 else None, "rho_heavy": d.rho_heavy,
                "rho_light": d.rho_light, "gravity": d.gravity, "sigma": d.sigma}
        field = self.cfg.output.right_field
        if d.dim == 3:
            from ..render.frame3d import Renderer3D
            width, depth, height = d.lengths
            return Renderer3D(width, depth, height, d.dx, d.h,
                              image_height=self.cfg.output.frame_height, right_field=field,
                              value_range=value_range_for(field, meta, height), meta=meta,
                              periodic=c.sides == "periodic")
        return Renderer(c.width, c.height, d.dx, d.h, image_height=self.cfg.output.frame_height,
                        right_field=field, value_range=value_range_for(field, meta, c.height),
                        meta=meta)

    def _warn(self, message: str) -> None:
        """A warning: on stderr, as every command's (``rti-taichi: warning: ...``), when
        the run logs to stdout (the command line's print); into a caller's own ``log``
        otherwise (the tests, the demo)."""
        if self.log is print:
            print(f"rti-taichi: warning: {message}", file=sys.stderr, flush=True)
        else:
            self.log(f"warning: {message}")

    # ---------------------------------------------------------------- outputs
    def _frame(self, sim, index: int, arrays: dict, row: dict):
        """Frame ``index`` (PNG, frame data, video) of the current state, and the
        observers told (with the image, or None when the run does not render)."""
        if self.renderer is None:
            self._notify(sim, None, row)
            return
        t0 = time.perf_counter()
        values = right_values(self.cfg.output.right_field, arrays, sim)
        # the Taichi rasteriser here (kernels run on this thread); the encoding on the writer
        # (x, y) in 2-D, (x, y, z) in 3-D: the renderer of the run's dimension
        coords = [arrays[a] for a in ("x", "y", "z") if a in arrays]
        img = self.renderer.render(*coords, arrays["phase"], values, sim.t_star)
        data = dict(t_star=sim.t_star, phase=arrays["phase"].astype(np.int8),
                    values=values.astype(np.float32), p=arrays["p"].astype(np.float32))
        for key in ("x", "y", "z", "vx", "vy", "vz"):
            if key in arrays:
                data[key] = arrays[key].astype(np.float32)
        # The first frame goes to the video from this thread: it starts ffmpeg, and a
        # fork is safest from the main thread while the writer runs Python code.
        first = self.video_writer is not None and self.video_writer.n_frames == 0 \
            and index == 0
        if first:
            self.video_writer.write(img)
        self._submit(self._write_frame, index, img, data, not first)
        sim.timers.render += time.perf_counter() - t0
        self._notify(sim, img, row)

    def _notify(self, sim, img, row: dict):
        """Every observer's ``frame(t_star, image, row, fraction, eta_s)``: at each
        diagnostics row, on this thread (an observer must be quick or hand the work to a
        thread of its own; an exception stops the run as a failure)."""
        if not self.observers:
            return
        t_end = self.cfg.time.t_end
        fraction = min(sim.t_star / t_end, 1.0) if t_end > 0 else 1.0
        elapsed = time.perf_counter() - self._t_loop0
        done = fraction - self._fraction0
        eta = elapsed * (1.0 - fraction) / done if done > 0 else None
        for obs in self.observers:
            obs.frame(sim.t_star, img, dict(row), fraction, eta)

    def _write_frame(self, index: int, img: np.ndarray, data: dict, to_video: bool = True):
        from ..io.video import png_bytes
        png = png_bytes(img)
        output.atomic_write_bytes(self._frame_path(index), png)
        # the encoded frame to the observers that serve it (the live view), so that
        # watching a run costs no second encoding of each frame on the run's cores
        for obs in self.observers:
            if hasattr(obs, "frame_encoded"):
                obs.frame_encoded(png, data["t_star"])
        output.save_npz(self._frame_path(index, data=True), **data)
        if to_video and self.video_writer is not None:
            self.video_writer.write(img)

    def _submit(self, fn, *args, **kwargs):
        """Run ``fn`` on the output thread (inline when there is none, e.g. on the
        already-finished path of --resume)."""
        if self.writer is None:
            fn(*args, **kwargs)
        else:
            self.writer.submit(fn, *args, **kwargs)

    def _write_diagnostics(self, inline: bool = False):
        """diagnostics.csv from the rows so far; ``inline`` on this thread (when the
        writer has failed and takes no more jobs)."""
        args = (self.run_dir / "diagnostics.csv", self.table.text())
        if inline:
            output.write_text(*args)
        else:
            self._submit(output.write_text, *args)

    def _video(self):
        """Close the video encoded during the run, or (after a --resume, whose writer saw
        only the frames of this session) encode it from the PNG frames."""
        if not self.render_enabled:
            return
        if self.video_writer is not None:
            self.video_writer.close()
            self.video_writer = None
            return
        from ..io.video import encode_frames, missing_frames
        # the frames of this run by name, frame_00000.png ... frame_<n-1>.png (not a glob:
        # a resumed run rewrites the frames after its checkpoint, and a gap must show)
        problem = missing_frames(self.run_dir, self.frame_index)
        if problem is not None:   # (a gap made a video with a frame left out, silently)
            raise output.DataError(f"{problem}: video.mp4 is not re-encoded")
        if self.frame_index:
            encode_frames([self._frame_path(k) for k in range(self.frame_index)],
                          self.run_dir / "video.mp4", fps=20)

    def _diagnostics(self, sim):
        """A diagnostics row and the arrays of the current state (positions r^{n+1}; the
        divergence: Simulation.divergence_after_projection)."""
        div = sim.divergence_after_projection()
        arrays = sim.fluid_arrays()
        return row(sim, arrays, div), arrays

    def _checkpoint(self, sim, ended: str | None = None):
        """A checkpoint of the current step; ``ended``: the run stops here for good
        ("stopped_at_wall"), which a resume must know even if summary.json was never
        written (a kill while the video closes)."""
        t0 = time.perf_counter()
        state = sim.get_state()
        state["rows"] = list(self.table.rows)
        state["frame_index"] = self.frame_index
        state["ended"] = ended
        state["rendered"] = self.render_enabled
        self._submit(self._write_checkpoint, state)
        sim.timers.output += time.perf_counter() - t0

    def _write_checkpoint(self, state: dict):
        folder = self.run_dir / "checkpoints"
        checkpoint.save(folder, state, self.cfg.to_dict())
        checkpoint.rotate(folder, int(state["step"]))

    def _summary(self, sim, status: str, reason: str = "", wall: float = 0.0):
        steps = sim.step_count - self.start_step
        summary = {
            "name": self.cfg.name, "status": status, "reason": reason,
            "n_particles": sim.st.n_fluid, "grid": list(sim.d.counts), "steps": sim.step_count,
            "steps_this_session": steps, "wall_s": round(wall, 3),
            "particle_steps_per_s": round(sim.st.n_fluid * steps / wall, 1) if wall > 0 else 0.0,
            "t_star_end": sim.t_star, "startup_s": round(self.startup_s, 3),
            "mean_dt_star": (sim.t_star - self.start_t_star) / steps if steps else 0.0,
            "dt_limits": self.limit_counts,
            "ppe_iterations_mean": (self.ppe_iter_sum / steps) if steps else 0.0,
            "ppe_unconverged_steps": getattr(self, "ppe_unconverged", 0),
            "checkpoint": newest_checkpoint_name(self.run_dir),
            "timers_s": {k: round(v, 3) for k, v in sim.timers.as_dict().items()},
        }
        if self.cfg.case.kind == "droplet" and sim.d.sigma > 0:
            summary["laplace"] = laplace(sim.fluid_arrays(),
                                         self.cfg.case.drop_radius * sim.width, sim.h,
                                         sim.d.sigma)
        output.write_json(self.run_dir / "summary.json", summary)
        return summary

    def _interrupted(self) -> tuple[str, str, int]:
        name = signal.Signals(self.stop_signal).name
        if self.writer is not None:
            self.writer.drain()  # the checkpoint named below is on disk
        ckpt = newest_checkpoint_name(self.run_dir)
        return ("interrupted", f"signal {name}; continue with rti-taichi run --resume "
                               f"{self.run_dir} "
                               f"(from {ckpt or 'no checkpoint'})",
                EXIT_SIGNAL[self.stop_signal])

    def _check_render_matches(self, state: dict) -> None:
        """On --resume: frames on (or off) as in the sessions before, or the video would
        hold only some of the run (frames of one session, encoded over the other's
        video).  A run that did not render resumes without frames whatever the flag (it
        says so); one that rendered refuses --no-render, unless its frames can no longer
        make the video (one is missing or damaged): then --no-render is the way on, and
        video.mp4 stays as it was.  The checkpoint says whether the run renders
        (``rendered``); for a checkpoint of an earlier release, which did not say, a run
        that rendered has frame 0 on disk (it is written before the first checkpoint)."""
        from ..io.video import frames_problem, rendered

        began = rendered(self.run_dir, state)
        if began == self.render_enabled:
            return
        if not began:
            self.render_enabled = False
            self.log(f"{self.run_dir} began without frames (--no-render or output.video "
                     f"false): it resumes without them")
            return
        problem = frames_problem(self.run_dir, state["frame_index"])
        if problem is not None:
            self._warn(f"{problem}: the run goes on without frames, as asked (--no-render); "
                       f"video.mp4 stays as it was")
            return
        raise RunFolderError(f"--resume: {self.run_dir} rendered frames: resume it without "
                             f"--no-render, so that its video holds the whole run")

    def _snapshot_path(self, t: float) -> Path:
        return self.run_dir / "snapshots" / f"snapshot_t{time_label(t)}.npz"

    def _frame_path(self, index: int, data: bool = False) -> Path:
        from ..io.video import frame_path
        return frame_path(self.run_dir, index, data)

    def _check_resume_outputs(self, state: dict, ckpt: Path) -> None:
        """On --resume, before anything is computed or written: every file this session
        will replace is this program's (a user's or a damaged one is refused now, not
        after the steps, when summary.json would already say "failed"), and the frames
        the video is encoded from, 0 .. frame_index - 1, are all there and readable."""
        from ..io.video import frames_problem

        t_star = float(state["t"]) / self.cfg.derived().time_unit
        later = [t for t in self.cfg.snapshot_times() if t > t_star + schedule.MERGE]
        targets = [self.run_dir / "diagnostics.csv", self.run_dir / "summary.json"]
        targets += [self._snapshot_path(t) for t in later]
        if self.cfg.output.vtk and later:
            from ..io.vtk import snapshot_name
            targets += [self.run_dir / "vtk" / snapshot_name(t) for t in later]
            targets.append(self.run_dir / "vtk" / "snapshots.pvd")
        n = state["frame_index"]
        if self.render_enabled:
            targets.append(self.run_dir / "video.mp4")
            # the frames after the checkpoint, from a session that went on past it
            frames = self.run_dir / "frames"
            targets += [f for f in sorted(frames.glob("frame*_*")) if
                        re.fullmatch(r"frame(data)?_\d{5}\.(png|npz)", f.name)
                        and int(f.name.split("_")[1][:5]) >= n]
        for path in targets:
            if os.path.lexists(path):
                output.inside_own_folder(path)
                if not output.is_own(path):
                    raise RunFolderError(
                        f"--resume: {path} was not written by rti-taichi, or was changed "
                        f"since, and the resumed run would replace it: move it away (or put "
                        f"back the run's own) and resume again")
        if self.render_enabled:
            problem = frames_problem(self.run_dir, n)
            if problem is not None:
                raise RunFolderError(f"--resume: {problem} before {ckpt.name}: the video "
                                     f"cannot be made from them; put them back, or resume "
                                     f"with --no-render (no more frames, video.mp4 as it is)")

    def _finished(self, state: dict) -> bool:
        """On --resume: is the run already over (t_end reached, or stopped at the wall at
        this very checkpoint)?  Then nothing is recomputed or rewritten (summary.json
        keeps the timings of the sessions that did the work); only a missing video is
        encoded."""
        # damaged (or not a regular file: never opened): as if there were none
        summary = output.read_json_record(self.run_dir / "summary.json", "summary") or {}
        step, t_star = int(state["step"]), float(state["t"]) / self.cfg.derived().time_unit
        status, here = summary.get("status"), summary.get("steps") == step
        if not (here and (status == "stopped_at_wall" or (
                status == "completed" and t_star >= self.cfg.time.t_end - schedule.MERGE))):
            return False  # (also: killed after its last checkpoint, before summary.json)
        more = ("it stopped at the wall" if status == "stopped_at_wall" else
                "raise time.t_end with --set to continue it")
        self.log(f"nothing to do: {self.run_dir} already ended at t* = {t_star:.4f} "
                 f"(step {step}); {more}")
        self.frame_index = state["frame_index"]
        if not (self.run_dir / "video.mp4").exists():
            self._video()
        return True

    # -------------------------------------------------------------------- run
    def execute(self) -> int:
        """Run to the end (or a stop); returns the exit code (0, 3, 130 or 143)."""
        t_wall0 = time.perf_counter()
        # from the very start: a signal during the start-up (Taichi, kernel compilation)
        # also ends with a checkpoint and status interrupted, never a traceback
        self._install_signals()
        try:
            with one_blas_thread():   # the PPE's dot products (linalg/blas.py)
                code = self._execute(t_wall0)
        except BaseException:
            self._shutdown_output(quiet=True)  # the run's own error is the one to see
            raise
        else:
            self._shutdown_output(quiet=False)
            return code
        finally:
            self._restore_signals()
            sim, self.sim = getattr(self, "sim", None), None
            if sim is not None:
                # its fields back to the pool (sph/particles.py): many runs in one
                # process (the Python API, a notebook) keep the memory flat
                sim.close()

    def _drain_quietly(self) -> str:
        """Wait for the writer; an output error becomes text for summary.json's reason
        (used where a run is already stopping for another cause)."""
        try:
            if self.writer is not None:
                self.writer.drain()
        except Exception as exc:
            return f"; output also failed: {type(exc).__name__}: {exc}"
        return ""

    def _shutdown_output(self, quiet: bool):
        try:
            if self.writer is not None:
                self.writer.close()
        except Exception:
            if not quiet:
                raise
        finally:
            if self.video_writer is not None:  # still open: the run failed
                self.video_writer.abort()

    def _execute(self, t_wall0: float) -> int:
        # Long (~150 lines) on purpose: the order of its steps -- resume checks before
        # anything is written, the first outputs, then each step's outputs, checkpoint
        # and signal check -- is the crash and bit-identity guarantee of the README, and
        # it reads best as one sequence; the pieces that stand alone are methods above.
        from ..sph.neighbours import NeighbourOverflow
        from ..sph.runtime import init_taichi
        from ..isph.solver import Diverged, Simulation

        cfg = self.cfg
        state = None
        if self.resume:
            found = checkpoint.latest(self.run_dir)
            if found is None:
                raise RunFolderError(f"--resume: {self.run_dir} has no checkpoint (the run "
                                     f"stopped before its first one); start it again with "
                                     f"--overwrite")
            ckpt, state, damaged = found
            checkpoint.check_config(ckpt, state, cfg.to_dict())
            self._check_render_matches(state)
            if self._finished(state):
                return EXIT_OK
            self._check_resume_outputs(state, ckpt)
        init_taichi()
        sim = self.sim = Simulation(cfg)
        self.frame_index = 0
        if self.resume:
            if len(state["x"]) != sim.st.n_fluid:
                raise RunFolderError(f"--resume: {ckpt.name} holds {len(state['x'])} "
                                     f"particles, {self.run_dir}/config.yaml gives "
                                     f"{sim.st.n_fluid} (was the config edited?)")
            sim.set_state(state)
            try:
                self.table = output.CsvTable(COLUMNS, state["rows"])
            except ValueError as exc:   # csv: a row with a key that is not a column
                raise RunFolderError(f"--resume: {ckpt.name}: its diagnostics rows do not "
                                     f"fit this release's columns ({exc})") from None
            # only now, every check passed: a refused resume leaves the folder as it was
            checkpoint.set_aside(damaged, ckpt, warn=self._warn)
            self.frame_index = state["frame_index"]
            self.log(f"resuming from {ckpt.name} at t* = {sim.t_star:.4f} (step {sim.step_count})")
        # (re)written on resume too: a resume with --set overrides (a later t_end, another
        # dt) must be continued with the same overrides by the next --resume.  A user
        # may have edited config.yaml (a time or output key): the run read it as its
        # configuration, and what it writes holds every value of it, so it is adopted
        if self.resume:
            output.adopt(self.run_dir / "config.yaml")
        output.write_text(self.run_dir / "config.yaml", cfg.to_yaml())
        self.renderer = self._make_renderer(sim)
        self.writer = BackgroundWriter()
        if self.renderer is not None and not self.resume:
            from ..io.video import VideoWriter
            self.video_writer = VideoWriter(self.run_dir / "video.mp4", fps=20)
        self.start_step, self.start_t_star = sim.step_count, sim.t_star
        self.limit_counts: dict[str, int] = {}
        self.ppe_iter_sum = 0
        t_end = cfg.time.t_end
        events = schedule.build(cfg)
        k = schedule.first_after(events, sim.t_star)
        unit = sim.d.time_unit
        self._warn_crowded(events, sim)
        progress = Progress(t_end, cfg.output.progress)
        status, reason, code = "completed", "", EXIT_OK
        self.ppe_unconverged = 0
        self.startup_s = time.perf_counter() - t_wall0
        t_loop0 = self._t_loop0 = time.perf_counter()
        self._fraction0 = min(sim.t_star / t_end, 1.0) if t_end > 0 else 0.0
        try:
            if not self.resume:
                r, arrays = self._diagnostics(sim)
                self.table.append(r)
                for t in cfg.snapshot_times():
                    if t <= schedule.MERGE:
                        self._submit(self._write_snapshot, t, sim.t_star, arrays)
                self._frame(sim, self.frame_index, arrays, r)
                self.frame_index += 1
                self._write_diagnostics()
                self._checkpoint(sim)
            if self.resume and state["ended"] == "stopped_at_wall":
                # its last session stopped at the wall and was killed before summary.json
                k = len(events)
                status = "stopped_at_wall"
                reason = (f"the spike tip had reached the bottom wall's 2 dx at t* = "
                          f"{sim.t_star:.3f} ({ckpt.name}; the session that stopped there "
                          f"ended before it wrote summary.json)")
            while k < len(events):
                if self.stop_signal:  # arrived during the start-up: stop before a step
                    status, reason, code = self._interrupted()
                    break
                event = events[k]
                info = sim.step(event.t_star * unit)
                self.limit_counts[info.dt_limit] = self.limit_counts.get(info.dt_limit, 0) + 1
                self.ppe_iter_sum += info.ppe_iterations
                self.ppe_unconverged += not info.ppe_converged
                progress.update(sim.t_star, info.dt / unit, info.dt_limit, info.ppe_iterations)
                hit_wall = (cfg.solver.stop_at_wall and cfg.case.kind == "rti"
                            and sim.y_spike < 2.0 * sim.d.dx)
                if info.landed:
                    k += 1
                if info.landed or hit_wall:
                    due = event if info.landed else schedule.Event(sim.t_star)
                    if due.diagnostics or hit_wall or due.snapshot is not None:
                        t0 = time.perf_counter()
                        r, arrays = self._diagnostics(sim)
                        if due.snapshot is not None:
                            self._submit(self._write_snapshot, due.snapshot, sim.t_star, arrays)
                        if due.diagnostics or hit_wall:
                            self.table.append(r)
                            self._write_diagnostics()
                        sim.timers.output += time.perf_counter() - t0
                        if due.diagnostics or hit_wall:
                            self._frame(sim, self.frame_index, arrays, r)
                            self.frame_index += 1
                    if due.checkpoint or hit_wall:
                        self._checkpoint(sim, "stopped_at_wall" if hit_wall else None)
                # a signal during the last step changes nothing: the run is complete
                stop = self.stop_signal and k < len(events)
                if stop and not hit_wall:
                    # a checkpoint of this exact step (no extra diagnostics row, so a
                    # resumed run's table equals an uninterrupted one's)
                    self._checkpoint(sim)
                if hit_wall:  # first: the run is over, a resume must not step on
                    status = "stopped_at_wall"
                    axis = "z" if sim.dim == 3 else "y"   # the vertical
                    reason = (f"the spike tip reached {axis} = {sim.y_spike:.4f} m, within 2 "
                              f"dx of the bottom wall, at t* = {sim.t_star:.3f}")
                    break
                if stop:
                    status, reason, code = self._interrupted()
                    break
            # every file on disk before the video closes and summary.json is written (an
            # output error here is the run's failure, handled below)
            self.writer.drain()
        except (Diverged, NeighbourOverflow) as exc:
            out_error = self._drain_quietly()
            ckpt = newest_checkpoint_name(self.run_dir)
            status, reason, code = "diverged", (
                f"{getattr(exc, 'reason', exc)} at step {sim.step_count}, t* = "
                f"{sim.t_star:.4f}; last good checkpoint {ckpt or 'none'}"
                f"{out_error}"), EXIT_DIVERGED
            self._write_diagnostics(inline=self.writer.failed)
        except Exception as exc:
            # a bug, not a user error (or an output error): record it in summary.json,
            # then the traceback
            status = "failed"  # (for the progress line; the traceback follows)
            out_error = self._drain_quietly()
            try:  # inline: the writer may be the thing that failed
                self._write_diagnostics(inline=True)
            except Exception:
                pass
            failed = self._summary(sim, "failed", f"{type(exc).__name__}: {exc} at step "
                                                  f"{sim.step_count}{out_error}",
                                   time.perf_counter() - t_loop0)
            for obs in self.observers:   # (the live page shows how the run ended)
                try:
                    obs.finished("failed", failed)
                except Exception:
                    pass   # the run's own error is the one to raise
            raise
        finally:
            # the last state whatever the redraw throttle skipped (100 % when completed),
            # and how the run ended if it did not complete
            progress.close(status)
        self._video()
        wall = time.perf_counter() - t_loop0
        summary = self._summary(sim, status, reason, wall)
        self.log(f"{status}{': ' + reason if reason else ''}")
        self.log(f"{summary['steps_this_session']} steps in {wall:.1f} s "
                 f"({summary['particle_steps_per_s']:.3g} particle-steps/s); "
                 f"outputs in {self.run_dir}")
        if self.ppe_unconverged:
            self._warn(f"the PPE missed its tolerance in {self.ppe_unconverged} "
                     f"steps (summary.json: ppe_unconverged_steps)")
        self.summary = summary
        for obs in self.observers:
            obs.finished(status, summary)
        return code

    def _warn_crowded(self, events, sim) -> None:
        """A warning for output times so close that the step between them is shorter
        than the density term's floor (isph/timestep.py RELAX_STEP_FLOOR): that step's
        pressure carries the divergence the previous step left, over a step that short."""
        from ..isph.timestep import RELAX_STEP_FLOOR, natural_step

        d = sim.d
        dt, _ = natural_step(d, self.cfg.solver, 0.0, d.gravity)   # at rest: the longest
        close = schedule.crowded(events, RELAX_STEP_FLOOR * dt / d.time_unit)
        if close:
            a, b = close[0]
            more = f" (and {len(close) - 1} more pairs)" if len(close) > 1 else ""
            step = dt / d.time_unit
            self._warn(f"output times t* = {a:.9g} and {b:.9g} are {b - a:.3g} t* "
                     f"apart{more}, under {RELAX_STEP_FLOOR:g} of the first time step ({step:.3g} t*): the "
                     f"step between them is that short, and the pressure it writes "
                     f"carries the divergence the step before left, divided by that step "
                     f"(up to {step / max(b - a, 1e-300):.3g} times a full step's part); "
                     f"merge the times or move them apart")

    def _write_snapshot(self, t: float, t_star: float, arrays: dict):
        output.save_npz(self._snapshot_path(t), t_star=t_star, **arrays)
        if self.cfg.output.vtk:
            from ..io.vtk import write_snapshot_vtp
            write_snapshot_vtp(self.run_dir, t, arrays)
        d = self.cfg.derived()
        suffix = "ply" if d.dim == 3 else "csv"
        try:  # interface_t<T>.csv (.ply in 3-D): post-processing, it must never stop a run
            from ..analysis import interface
            if d.dim == 3:
                interface.write_interface_ply(
                    interface.interface_ply_path(self.run_dir, t), arrays["x"], arrays["y"],
                    arrays["z"], arrays["phase"], d.lengths, d.dx, d.h,
                    periodic=self.cfg.case.sides == "periodic", t_star=t_star)
            else:
                interface.write_for_snapshot(self.run_dir, t, arrays, self.cfg)
        except Exception as exc:
            self._warn(f"interface_t{time_label(t)}.{suffix} not written "
                     f"({type(exc).__name__}: {exc})")


def right_values(field: str, arrays: dict, sim) -> np.ndarray:
    """The per-particle field shown on the right half of a frame."""
    if field == "pressure":
        return arrays["p"]
    if field == "speed":
        if "vz" in arrays:
            return np.sqrt(arrays["vx"] ** 2 + arrays["vy"] ** 2 + arrays["vz"] ** 2)
        return np.hypot(arrays["vx"], arrays["vy"])
    from ..sph.boundary import fill_ghost_velocity_noslip
    from ..sph.operators import vorticity_field
    # the geometry at the current positions: the step left its own, at r*
    sim.refresh_geometry(interface=False)
    fill_ghost_velocity_noslip(sim.st, sim.st.v)
    vorticity_field(sim.st, sim.st.div, sim.h)
    return sim.by_id(sim.st.div.to_numpy()[: sim.st.n_fluid])
