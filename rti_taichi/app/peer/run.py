"""One Gerris run of a case into a marked folder, with a progress line, outputs as our
runs have them, and a clean stop on Ctrl-C (see the package docstring)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np

from ... import __version__
from ...config import Config
from ...io import output
from .gfs import (DIAG_COLUMNS, EXIT_FAILED, EXIT_SIGNAL, FIELD_PREFIX, LOG_NAME, POLL_S,
                  box_layout, output_times)
from ..processes import die_with_parent
from .fields import (_NITER, _STEP, field_interface, gerris_env,
                     gerris_version, parse_timing)


# ================================================================== the run
class _Stop(Exception):
    def __init__(self, signum: int):
        self.signum = signum


class PeerRun:
    """Run Gerris on the case in ``folder`` (prepared and locked by the caller) and
    convert its outputs as they appear."""

    def __init__(self, cfg: Config, folder: Path, level: int, min_level: int, exe: str,
                 progress: bool = True, log=print):
        self.cfg, self.folder, self.level, self.min_level = cfg, Path(folder), level, min_level
        self.exe, self.log = exe, log
        self.boxes = box_layout(cfg)
        self.grid, self.snaps = output_times(cfg)
        self.rows: list[dict] = []
        self.interfaces: list[float] = []
        self.cells: list[int] = []
        self.niter = 0
        self.step_t = (0.0, 0.0)
        self.cpu_s: float | None = None
        from ..progress import Progress
        self.progress = Progress(cfg.time.t_end, progress and cfg.output.progress)

    # ------------------------------------------------------------ the outputs
    def _match(self, t: float, times: list[float]) -> float | None:
        """The scheduled time that Gerris' printed time ``t`` (%g: 6 digits) is."""
        if not times:
            return None
        k = int(np.argmin(np.abs(np.asarray(times) - t)))
        return times[k] if abs(times[k] - t) <= 1e-5 * max(1.0, abs(t)) else None

    def _fields(self) -> list[tuple[str, int, Path]]:
        """(event, step, path) of Gerris' field files: event 'g' the periodic one, 's<k>'
        the single ones."""
        out = []
        for p in self.folder.iterdir():
            m = re.fullmatch(re.escape(FIELD_PREFIX) + r"(g|s\d+)-?(\d+)\.txt", p.name)
            if m:
                out.append((m.group(1), int(m.group(2)), p))
        return sorted(out, key=lambda e: (e[1], e[0]))

    def _convert(self, final: bool, stopped: bool = False) -> None:
        """Convert every complete field file, then remove it: while Gerris runs, those of
        the periodic event but its newest (Gerris closes an event's file when it opens
        the event's next one); once it has ended, all.  A file that cannot be read is
        left out with a warning only when Gerris was ``stopped`` by a signal (it may have
        been writing it); otherwise the DataError stands: the run failed."""
        from ...analysis.interface import interface_path, tips, write_interface_csv

        found = self._fields()
        if final:
            ready = found
        else:
            periodic = [f for f in found if f[0] == "g"]
            ready = periodic[:-1]
        changed = False
        for _, _, path in ready:
            try:
                t, lines, cells = field_interface(path, self.cfg, self.level, self.boxes)
            except output.DataError as exc:
                if not (final and stopped):
                    raise
                self.log(f"rti-taichi: warning: {exc} (Gerris stopped while writing it; "
                         f"left out)")
                path.unlink()
                continue
            t_diag, t_snap = self._match(t, self.grid), self._match(t, self.snaps)
            if t_diag is not None and not any(r["t_star"] == t_diag for r in self.rows):
                ys, yb = tips(lines)
                self.rows.append({"t_star": t_diag, "y_spike": ys, "y_bubble": yb,
                                  "cells": cells})
                self.cells.append(cells)
                changed = True
            if t_snap is not None and t_snap not in self.interfaces:
                write_interface_csv(interface_path(self.folder, t_snap), lines)
                self.interfaces.append(t_snap)
            path.unlink()        # (ours: a temporary of this program)
            self.progress.update(max(t, self.step_t[0]), self.step_t[1], "gerris", self.niter)
        if changed:
            self.rows.sort(key=lambda r: r["t_star"])
            output.write_csv(self.folder / "diagnostics.csv", DIAG_COLUMNS, self.rows)

    def _follow_log(self, log_path: Path, state: dict) -> None:
        """Read what Gerris added to its log: the last step's t and dt, the last
        projection's iterations (for the progress line)."""
        try:
            with open(log_path, "rb") as f:
                f.seek(state["offset"])
                new = f.read()
        except FileNotFoundError:
            return
        state["offset"] += len(new)
        text = state["rest"] + new.decode("utf-8", errors="replace")
        cut = text.rfind("\n") + 1
        state["rest"] = text[cut:]
        done = text[:cut]
        steps = _STEP.findall(done)
        if steps:
            _, t, dt = steps[-1]
            self.step_t = (float(t), float(dt))
        niter = _NITER.findall(done)
        if niter:
            self.niter = int(niter[-1])
        if steps:
            self.progress.update(self.step_t[0], self.step_t[1], "gerris", self.niter)

    # ------------------------------------------------------------------ run
    def execute(self, gfs_name: str) -> int:
        """Run Gerris to the end (or a signal), converting as it goes; then the log,
        diagnostics.csv and summary.json.  Returns the exit code: 0 completed, 1 Gerris
        failed, 130 / 143 interrupted (SIGINT / SIGTERM: Gerris is stopped, what it
        wrote until then is converted)."""
        log_tmp = output.tmp_path(self.folder / LOG_NAME)
        version = gerris_version(self.exe)
        status, reason, code = "failed", "", EXIT_FAILED
        t0 = time.perf_counter()
        previous = {s: signal.getsignal(s) for s in EXIT_SIGNAL}

        def stop(signum, frame):
            raise _Stop(signum)

        proc, error = None, None
        try:
            for s in EXIT_SIGNAL:
                signal.signal(s, stop)
            with open(log_tmp, "wb") as logf:
                # "./": a case name may begin with '-', which gerris2D would read as
                # an option
                proc = subprocess.Popen([self.exe, "./" + gfs_name], cwd=self.folder,
                                        stdout=logf,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        env=gerris_env(), preexec_fn=die_with_parent)
            state = {"offset": 0, "rest": ""}
            while True:
                pid, wstatus, ru = os.wait4(proc.pid, os.WNOHANG)
                self._follow_log(log_tmp, state)
                if pid:
                    self._reaped(proc, wstatus, ru)
                    self._convert(final=True)
                    break
                self._convert(final=False)
                time.sleep(POLL_S)
            short = self._short_of_end()
            if proc.returncode == 0 and not short:
                status, code = "completed", 0
            elif proc.returncode == 0:
                reason = (f"{Path(self.exe).name} exited with 0 but {short}; its log: "
                          f"{LOG_NAME}")
            else:
                tail = " | ".join(log_tmp.read_text(errors="replace").strip()
                                  .splitlines()[-3:])
                reason = f"{Path(self.exe).name} exited with {proc.returncode}: {tail}"[:400]
        except (_Stop, KeyboardInterrupt) as exc:
            for s in EXIT_SIGNAL:        # the clean-up below is short: let it finish
                signal.signal(s, signal.SIG_IGN)
            signum = exc.signum if isinstance(exc, _Stop) else signal.SIGINT
            status, code = "interrupted", EXIT_SIGNAL[signum]
            reason = (f"{signal.Signals(signum).name} at t* = {self.step_t[0]:g}: Gerris "
                      f"stopped, its outputs until then converted")
            if proc is not None:
                self._end(proc)
                self._convert(final=True, stopped=True)
        except Exception as exc:         # recorded in summary.json, then raised again
            error = exc
            reason = f"{type(exc).__name__}: {exc}"[:400]
        finally:
            if proc is not None and proc.returncode is None:
                self._end(proc)          # Gerris never outlives this command
            for _, _, p in self._fields():  # what was not converted (temporaries of ours)
                p.unlink()
            if self.rows:
                output.write_csv(self.folder / "diagnostics.csv", DIAG_COLUMNS, self.rows)
            log_text = log_tmp.read_text(errors="replace") if log_tmp.exists() else ""
            if log_tmp.exists():
                output.commit(log_tmp, self.folder / LOG_NAME)
            self.progress.close(status)
            output.write_json(self.folder / "summary.json",
                              self._summary(status, reason, time.perf_counter() - t0,
                                            proc, version, log_text, gfs_name))
            for s, h in previous.items():
                signal.signal(s, h)
        if error is not None:
            raise error
        return code

    def _short_of_end(self) -> str:
        """'' if the diagnostics reach the last scheduled output time, else what is
        missing (Gerris can exit 0 without having run: an input it did not read)."""
        if not self.rows:
            return "no output of it could be read"
        last, end = self.rows[-1]["t_star"], self.grid[-1] if self.grid else None
        if end is not None and last < end - 1e-9 * max(1.0, abs(end)):
            return f"its outputs end at t* = {last:g}, before t_end = {end:g}"
        return ""

    def _reaped(self, proc, wstatus: int, ru) -> None:
        proc.returncode = os.waitstatus_to_exitcode(wstatus)
        self.cpu_s = ru.ru_utime + ru.ru_stime

    def _end(self, proc) -> None:
        """Stop Gerris (by its pid: SIGTERM, SIGKILL after 5 s) and reap it."""
        if proc.returncode is not None:
            return
        try:
            proc.send_signal(signal.SIGTERM)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + 5.0
        while True:
            pid, wstatus, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                return self._reaped(proc, wstatus, ru)
            if time.monotonic() > deadline:
                proc.kill()
                pid, wstatus, ru = os.wait4(proc.pid, 0)
                return self._reaped(proc, wstatus, ru)
            time.sleep(0.05)

    def _summary(self, status, reason, wall, proc, version, log, gfs_name) -> dict:
        timing = parse_timing(log)
        steps = _STEP.findall(log)
        cells = np.asarray(self.cells, np.float64)
        return {
            "name": self.cfg.name, "solver": "gerris", "status": status, "reason": reason,
            "level": self.level, "min_level": self.min_level,
            "cells_per_width_finest": self.boxes.nx * 2 ** self.level,
            "boxes": [self.boxes.nx, self.boxes.ny], "box_side_m": self.boxes.side,
            "input": gfs_name, "gerris_version": version, "executable": self.exe,
            "returncode": None if proc is None else proc.returncode,
            "rti_taichi_version": __version__, "wall_s": round(wall, 3),
            "gerris_cpu_s": None if self.cpu_s is None else round(self.cpu_s, 3),
            "steps": timing.get("steps"),
            "last_logged_step": int(steps[-1][0]) if steps else None,
            "cells_min": timing.get("cells_min"), "cells_mean": timing.get("cells_mean"),
            "cells_max": timing.get("cells_max"),
            "cells_at_outputs": {"min": int(cells.min()) if cells.size else None,
                                 "mean": round(float(cells.mean()), 1) if cells.size else None,
                                 "max": int(cells.max()) if cells.size else None},
            "cell_steps_per_s": timing.get("cell_steps_per_s"),
            "t_star_end": self.rows[-1]["t_star"] if self.rows else None,
            "diagnostics_rows": len(self.rows),
            "interface_times": sorted(self.interfaces),
            "tips": "y_spike / y_bubble: lowest / highest point of the 0.5 level of the "
                    "volume fraction (linear interpolation between cell centres)",
        }


