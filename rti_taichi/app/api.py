"""The Python API: configure, run and read runs without a shell in between.

    import rti_taichi
    cfg = rti_taichi.load_case("demo", nx=24, t_end=1.0)
    result = rti_taichi.run(cfg, "runs/demo", overwrite=True)
    result.diagnostics["mode_amplitude"]        # a NumPy array, one value per row
    rti_taichi.load_run("runs/demo")            # the same object, from the folder

A run goes through the very path of ``rti-taichi run``: the same folder checks and lock
(:func:`rti_taichi.io.runfolder.prepare_folder`: a folder that is not a run folder of
this program is never written into, a user's file in one is never deleted), the same
run loop (:class:`rti_taichi.app.runner.Run`), the same files.  Taichi is started once
per process; a run's fields go back to a pool when it ends (sph/particles.py), so many
runs of one case in one process (a notebook, a parameter scan) keep the memory flat.

Errors are the package's own, each one line: :class:`~rti_taichi.config.ConfigError`
(a bad key or value, with a did-you-mean), :class:`~rti_taichi.io.runfolder.RunFolderError`
(a folder that cannot be used), :class:`~rti_taichi.io.output.DataError` (a damaged
file read back).
"""
from __future__ import annotations

import base64
import copy
import csv
import html
import io
import math
import os
import re
import threading
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..config import ALL_KEYS, Config, ConfigError, load_config, validate
from ..config.loading import _merge, _unknown, overrides_to_dict, parse_override
from ..io import output
from ..io.runfolder import (RunFolderError, load_run_config, prepare_folder, require_run_folder,
                            resolve)

# A video larger than this is linked from the notebook, not embedded in it: base64 makes
# it a third larger again, and the notebook file carries it.
EMBED_VIDEO_BYTES = 20 << 20

# a bare keyword of load_case (``nx=24``) -> its dotted key (``resolution.nx``); the
# last parts of the keys are unique, so each names one key
_LEAF = {k.rpartition(".")[2]: k for k in ALL_KEYS}

FrameCallback = Callable[[float, "np.ndarray | None", dict], Any]


# ================================================================= configuration
def _plain(value):
    """A NumPy scalar as the Python number it holds (the loader checks Python types);
    containers element by element."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _pairs(overrides, keywords: dict) -> list[tuple[str, Any]]:
    """(dotted key, value) pairs from ``overrides`` (a mapping of dotted keys, or a list
    of ``KEY=VALUE`` strings as ``--set`` takes them) and bare keywords (``nx=24``); an
    unknown key is a ConfigError with the nearest known one."""
    pairs = []
    if overrides is None:
        pass
    elif isinstance(overrides, Mapping):
        for key, value in overrides.items():
            if not isinstance(key, str) or key not in ALL_KEYS:
                raise _unknown(str(key))
            pairs.append((key, _plain(value)))
    elif isinstance(overrides, (list, tuple)):
        for text in overrides:
            if not isinstance(text, str):
                raise ConfigError("", f"an override in a list must be a 'KEY=VALUE' "
                                      f"string, got {type(text).__name__}")
            pairs.append(parse_override(text))
    else:
        raise ConfigError("", f"overrides must be a mapping of dotted keys to values or "
                              f"a list of 'KEY=VALUE' strings, got {type(overrides).__name__}")
    for name, value in keywords.items():
        if name not in _LEAF:
            raise _unknown(name)
        pairs.append((_LEAF[name], _plain(value)))
    return pairs


def load_case(case: str | os.PathLike | Mapping | Config | None = None,
              overrides: Mapping | list | None = None, **keywords) -> Config:
    """A validated configuration.

    ``case``: the name of a packaged case (``"benchmark"``, ``"demo"``; ``rti-taichi
    cases`` lists them), a YAML case file, a mapping laid out like one, a
    :class:`~rti_taichi.config.Config` (copied), or None for the built-in defaults (the
    benchmark).  Then ``overrides`` (``{"case.density_ratio": 3}`` or ``["case.bond=50"]``)
    and keywords named by a key's last part (``density_ratio=3, nx=24, t_end=1.0``),
    later ones winning.  Values are Python values (``bond=None``: no surface tension);
    times are in t*, lengths in m, as in the case files.  Raises ConfigError (one line
    naming the key, with a did-you-mean) for an unknown key or a bad value."""
    from .casefile import case_file

    pairs = _pairs(overrides, keywords)
    data = overrides_to_dict(pairs) if pairs else None
    if isinstance(case, Config):
        base = copy.deepcopy(case.to_dict())
        return load_config(data=base if data is None else _merge(base, data))
    if isinstance(case, Mapping):
        base = _plain(dict(case))
        return load_config(data=base if data is None else _merge(base, data))
    if case is not None and not isinstance(case, (str, os.PathLike)):
        raise ConfigError("", f"case must be a case name, a file, a mapping or a Config, "
                              f"got {type(case).__name__}")
    path = case_file(os.fspath(case)) if case is not None else None
    return load_config(path, data=data)


# ======================================================================= running
class _FrameObserver:
    """The run loop's observer (runner.Run) as the API's ``on_frame`` callback."""

    def __init__(self, on_frame: FrameCallback):
        self.on_frame = on_frame

    def frame(self, t_star, image, row, fraction, eta_s):
        self.on_frame(t_star, image, row)

    def finished(self, status, summary):
        pass


def _folder(value, what: str) -> Path:
    """A folder argument as a Path; TypeError naming the argument for anything but a
    str or os.PathLike (Path() alone says only what it expected)."""
    if not isinstance(value, (str, os.PathLike)):
        raise TypeError(f"{what}: a folder (str or os.PathLike), got "
                        f"{type(value).__name__} {value!r:.60}")
    from ..io.runfolder import expand_user

    return expand_user(value)


def _quiet_log(*_args, **_kwargs):
    pass


def run(case_or_config: str | os.PathLike | Mapping | Config | None = None,
        folder: str | os.PathLike | None = None, overrides: Mapping | list | None = None,
        overwrite: bool = False, render: bool = True,
        on_frame: FrameCallback | None = None, quiet: bool = True) -> "RunResult":
    """Run a case into ``folder`` and return its :class:`RunResult`.

    ``case_or_config``: anything :func:`load_case` takes; ``overrides`` as there.
    ``folder``: the run folder (default ``output.dir``, else ``renders/<name>``); a
    folder that exists is refused unless ``overwrite`` and it is a run folder of this
    program holding only its own files (as ``rti-taichi run --overwrite``).
    ``render``: frames and video.mp4 (and ``output.video``).  ``on_frame(t_star,
    frame, row)`` is called at every diagnostics row (every ``output.every`` t*) with
    t* (float), the frame (RGB uint8 array of shape (H, W, 3), or None without
    rendering) and the diagnostics row (dict); it runs on the run's thread, so it
    should be quick, and an exception in it stops the run (status failed) and is
    raised.  ``quiet``: no progress bar, no log lines.

    A run that stops early is still a result: status ``stopped_at_wall``
    (the spike reached the bottom wall), ``interrupted`` (Ctrl-C / "interrupt kernel":
    ``rti-taichi run --resume FOLDER`` continues it) or ``diverged`` (see
    ``summary["reason"]``).  ConfigError, RunFolderError and OSError are raised as
    they are."""
    # one run at a time (two threads starting at once before Taichi is up: one waits
    # for nothing, it is refused), on Taichi's thread
    if not _run_lock.acquire(blocking=False):
        raise RuntimeError("rti_taichi.run: another run is going in this process (Taichi's "
                           "runtime serves one at a time); wait for it to return")
    try:
        return _run(case_or_config, folder, overrides, overwrite, render, on_frame, quiet)
    finally:
        _run_lock.release()


def _run(case_or_config, folder, overrides, overwrite, render, on_frame, quiet):
    from ..sph.runtime import check_thread, threads_from_env
    from .runner import Run, default_run_dir

    check_thread("rti_taichi.run")
    cfg = load_case(case_or_config, overrides)
    threads_from_env()  # a bad RTI_TAICHI_THREADS is refused before any folder exists
    found = validate(cfg)
    from ..isph.timestep import check_step_count
    check_step_count(cfg)
    for w in found:
        warnings.warn(f"rti-taichi: {w}", stacklevel=2)
    if quiet:
        cfg.output.progress = False
    if on_frame is not None and not callable(on_frame):   # before any folder exists
        raise TypeError(f"run: on_frame must be callable (t_star, frame, row), got "
                        f"{type(on_frame).__name__} {on_frame!r:.60}")
    run_dir = _folder(folder, "run: folder") if folder is not None else default_run_dir(cfg)
    try:
        lock = prepare_folder(run_dir, overwrite, False)
    except RunFolderError as exc:  # the same refusal, in this API's words
        raise RunFolderError(str(exc).replace("--overwrite", "overwrite=True").replace(
            "--resume", "rti-taichi run --resume FOLDER")) from None
    run_dir = resolve(run_dir)
    observers = [_FrameObserver(on_frame)] if on_frame is not None else []
    with lock:  # the folder is this run's until it ends
        Run(cfg, run_dir, resume=False, render=render,
            log=_quiet_log if quiet else print, observers=observers).execute()
    return load_run(run_dir)


_run_lock = threading.Lock()    # held by the run() that is going


# ======================================================================== results
_SNAPSHOT = re.compile(r"snapshot_t(.+)\.npz")
_FRAME = re.compile(r"frame_\d{5}\.png")


def _columns(path: Path) -> dict[str, np.ndarray]:
    """diagnostics.csv as {column: array} (floats; a column of text stays text)."""
    if not path.is_file():
        return {}
    rows = output.read_csv(path)
    header = list(rows[0]) if rows else \
        next(csv.reader(io.StringIO(output.read_text(path, "table"))), [])
    out = {}
    for c in header:
        values = [r[c] for r in rows]
        if all(isinstance(v, float) for v in values):
            out[c] = np.array(values, dtype=np.float64)
        else:
            out[c] = np.array(values, dtype=object)
    return out


class RunResult:
    """A finished run folder, read back (see :func:`run`, :func:`load_run`).

    folder       the run folder (Path, resolved)
    status       completed | stopped_at_wall | interrupted | diverged | failed
    summary      summary.json (dict): steps, wall_s, t_star_end, reason, ...
    config       the run's configuration (Config, from its config.yaml)
    diagnostics  {column: NumPy array}, one value per diagnostics row (diagnostics.csv;
                 t_star in t*, t and dt in s, lengths in m)
    video        video.mp4 (Path), or None without rendering
    snapshots    {t*: snapshot_t<T>.npz (Path)}, sorted by time
    frames       the frame PNGs (Paths) in order
    """

    def __init__(self, folder: Path, summary: dict, config: Config,
                 diagnostics: dict[str, np.ndarray]):
        self.folder = Path(folder)
        self.summary = summary
        self.status = str(summary.get("status", ""))
        self.config = config
        self.diagnostics = diagnostics
        video = self.folder / "video.mp4"
        self.video = video if video.is_file() else None
        snaps = {}
        for p in (self.folder / "snapshots").glob("snapshot_t*.npz"):
            m = _SNAPSHOT.fullmatch(p.name)
            try:
                snaps[float(m.group(1))] = p
            except (AttributeError, ValueError):
                continue  # not one of this program's names
        self.snapshots = dict(sorted(snaps.items()))
        self.frames = sorted(p for p in (self.folder / "frames").glob("frame_*.png")
                             if _FRAME.fullmatch(p.name))

    # ------------------------------------------------------------------ tables
    def to_pandas(self):
        """The diagnostics as a pandas DataFrame (pandas is optional)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("RunResult.to_pandas() needs pandas, which is not "
                              "installed: pip install pandas (RunResult.diagnostics has "
                              "the same columns as NumPy arrays)") from None
        return pd.DataFrame(self.diagnostics)

    # ----------------------------------------------------------------- display
    def line(self) -> str:
        """One line: name, status, t* reached, particles, steps, wall time, folder."""
        s = self.summary
        t_end = s.get("t_star_end")
        t_text = f"{t_end:.3g}" if isinstance(t_end, (int, float)) and math.isfinite(t_end) \
            else "?"
        return (f"{self.config.name}: {self.status} at t* = {t_text}, "
                f"{s.get('n_particles', '?')} particles, {s.get('steps', '?')} steps in "
                f"{s.get('wall_s', '?')} s ({self.folder})")

    def __repr__(self) -> str:
        return f"<RunResult {self.line()}>"

    def __str__(self) -> str:
        return self.line()

    def html(self, width: int | None = None) -> str:
        """HTML for a notebook: the video (embedded up to EMBED_VIDEO_BYTES, else linked
        by its path relative to the working folder) and :meth:`line`.  ``width`` in px
        (default: the video's own); put several side by side in a flex row."""
        size = f' width="{int(width)}"' if width else ""
        # at a given width the line wraps under the video (side by side in a flex row)
        box = f"width: {int(width)}px; " if width else ""
        parts = []
        if self.video is not None:
            if self.video.stat().st_size < EMBED_VIDEO_BYTES:
                data = base64.b64encode(self.video.read_bytes()).decode("ascii")
                src = f"data:video/mp4;base64,{data}"
            else:
                try:
                    src = os.path.relpath(self.video)
                except ValueError:   # another drive: no relative path
                    src = str(self.video)
                src = html.escape(Path(src).as_posix(), quote=True)
            parts.append(f'<video controls autoplay loop muted playsinline{size}>'
                         f'<source src="{src}" type="video/mp4">'
                         f'your browser does not play MP4 video: {html.escape(str(self.video))}'
                         f'</video>')
        parts.append(f'<div style="font-family: monospace; font-size: 85%; '
                     f'overflow-wrap: anywhere">{html.escape(self.line())}</div>')
        return (f'<div style="display: inline-block; vertical-align: top; {box}'
                f'margin: 4px">' + "".join(parts) + "</div>")

    def _repr_html_(self) -> str:
        return self.html()


def load_run(folder: str | os.PathLike) -> RunResult:
    """The :class:`RunResult` of a finished run folder (one :func:`run` or ``rti-taichi
    run`` wrote).  RunFolderError (one line) if ``folder`` is not a run folder of this
    program or its run has not ended (no summary.json); DataError for a damaged file."""
    given = _folder(folder, "load_run: folder")
    require_run_folder(given, given, "load_run: ")
    real = resolve(given)
    summary_path = real / "summary.json"
    if not summary_path.is_file():
        raise RunFolderError(f"{given} has no summary.json: its run has not ended (still "
                             f"running, or killed: continue it with rti-taichi run "
                             f"--resume {given})")
    summary = output.read_json(summary_path, "summary")
    cfg = load_run_config(real)
    return RunResult(real, summary, cfg, _columns(real / "diagnostics.csv"))
