"""``--peer gerris``: a study's case solved by the grid VOF solver Gerris, in its figures
and tables (the studies that take it: ``Study.peer``).

``--peer gerris`` runs ``rti-taichi peer gerris`` on the study's base case (its resolved
configuration: the case file with the study's --t-end, --nx and --set) at ``--peer-level``
(default: the peer's own default for that case, :func:`rti_taichi.app.peer.default_level`)
into ``<study folder>/peer_gerris_L<level>``, after the members.  Like a member, that
folder is skipped when it already holds a completed run of the same case (summary.json
status ``completed``), re-run when its run is incomplete, and never replaced when it
holds a run of another case (a one-line error before anything runs).  What counts as the
same case: every configuration key Gerris is given -- the SPH keys (``resolution.*``,
``solver.*`` but ``solver.dt_max``, ``case.layout``) and the display keys aside.
``--peer-dir DIR`` uses an existing peer folder instead (nothing is run).  Gerris is
looked for only when it has to run: without it, a one-line error before any member runs.

The peer (:class:`Peer`) is what ``rti-taichi compare`` reads of a folder
(:func:`rti_taichi.app.compare.load_folder`): the tips of diagnostics.csv (the lowest and
highest point of the 0.5 level of the volume fraction, m), its interfaces
(``interface_t<T>.csv``), and the level and status of its summary.json.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...config import Config, ConfigError, read_yaml
from ...io import output
from .protocol import StudyError, StudyRun

SOLVERS = ("gerris",)
PEER_COMPLETE = "completed"
# keys of a configuration that Gerris is not given (an SPH choice, or how a run is shown)
_NOT_GIVEN = ("resolution.", "solver.", "case.layout", "output.checkpoint_every",
              "output.vtk")
_GIVEN = ("solver.dt_max",)
_EDGE = 1e-9        # t*: a report time this close to the peer's first / last is inside


def largest(values) -> float:
    """The largest finite value, NaN if there is none."""
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    return max(vals) if vals else math.nan


# ============================================================ the command line
def add_arguments(s) -> None:
    s.add_argument("--peer", choices=SOLVERS,
                   help="also solve the study's case with the grid VOF solver Gerris "
                        "(rti-taichi peer gerris, into <study folder>/peer_gerris_L<L>; "
                        "skipped when complete) and add it to the figures and tables")
    s.add_argument("--peer-level", type=int, metavar="L",
                   help="Gerris' finest level (default: peer gerris' default for the case)")
    s.add_argument("--peer-dir", metavar="DIR",
                   help="use this existing peer folder (rti-taichi peer gerris -o DIR) "
                        "instead of running Gerris")


@dataclass(frozen=True)
class PeerPlan:
    """Where the study's peer is and what is to be done with it: ``state`` is "given"
    (--peer-dir), "done" (complete: skipped), "fresh" or "re-run" (Gerris runs)."""
    folder: Path
    level: int | None
    state: str
    why: str = ""
    exe: str | None = None

    @property
    def runs(self) -> bool:
        return self.state in ("fresh", "re-run")


def plan(args, st: StudyRun) -> PeerPlan | None:
    """The peer of the command line (None without --peer / --peer-dir); every error is
    a StudyError here, before any member runs."""
    from ..peer import EXE, INSTALL_HINT, default_level, default_min_level, gfs_text

    solver, given, level = getattr(args, "peer", None), getattr(args, "peer_dir", None), \
        getattr(args, "peer_level", None)
    if given:
        if level is not None:
            raise StudyError("--peer-level chooses the level of a Gerris run, --peer-dir "
                             "uses an existing one: not both")
        peer = load(given)
        return PeerPlan(Path(given).absolute(), peer.level, "given", "--peer-dir")
    if solver is None:
        if level is not None:
            raise StudyError("--peer-level needs --peer gerris")
        return None
    cfg = st.base_cfg
    try:
        level = default_level(cfg) if level is None else int(level)
        gfs_text(cfg, level, default_min_level(level))   # what Gerris cannot express
    except ConfigError as exc:
        raise StudyError(f"--peer gerris: {exc}") from None
    folder = st.folder / f"peer_gerris_L{level}"
    state, why = folder_state(folder, cfg)
    if state == "conflict":
        raise StudyError(why)
    exe = None
    if state != "done":
        exe = shutil.which(EXE)
        if exe is None:
            raise StudyError(f"--peer gerris: {EXE} not found ({INSTALL_HINT}), or give "
                             f"--peer-dir")
    return PeerPlan(folder, level, state, why, exe)


def folder_state(folder: Path, cfg: Config) -> tuple[str, str]:
    """('done' | 'fresh' | 're-run' | 'conflict', why) of the study's peer folder."""
    from ..sweep.members import config_differences

    if not folder.exists() or not any(folder.iterdir()):
        return "fresh", "new"
    try:
        stored = read_yaml(folder / "config.yaml")
    except ConfigError:
        stored = None
    if not isinstance(stored, dict):
        return "re-run", "no readable config.yaml"
    diff = [d for d in config_differences(stored, cfg.to_dict())
            if d.split(":")[0] in _GIVEN or not d.startswith(_NOT_GIVEN)]
    if diff:
        return "conflict", (f"{folder} holds a Gerris run of another case "
                            f"({'; '.join(diff[:3])}); remove it to re-run")
    status = _summary(folder).get("status")
    if status == PEER_COMPLETE:
        return "done", status
    return "re-run", f"re-running ({status or 'incomplete'})"


def _summary(folder: Path) -> dict:
    from .members import _read_json
    return _read_json(folder / "summary.json")


def state_line(p: PeerPlan) -> str:
    """The peer's line of ``--dry-run``."""
    shown = {"done": "done", "given": "given"}.get(p.state, "fresh")
    return (f"{p.folder.name:<24s} {shown:<8s} {p.folder}  (peer gerris, level "
            f"{p.level if p.level is not None else '?'}: {p.why})")


# ============================================================ running and reading it
def attach(st: StudyRun, p: PeerPlan, log=print) -> int:
    """Run Gerris if the plan says so, then read the peer into ``st.peer`` (None if it
    left nothing usable: the report is written without it).  Returns the peer's exit
    code (0 if nothing ran)."""
    code = run(st, p, log) if p.runs else 0
    if p.state == "done":
        log(f"peer gerris: {p.folder} complete (level {p.level}), not re-run")
    try:
        st.peer = load(p.folder)
    except StudyError as exc:
        log(f"rti-taichi: warning: {exc}; the report has no grid solution")
        st.peer = None
        return code or 1
    diff = _case_differences(st.base_cfg, st.peer.cfg)
    if diff:
        log(f"rti-taichi: warning: the peer's case differs from the study's in "
            f"{', '.join('case.' + k for k in diff[:6])}")
    return code


def run(st: StudyRun, p: PeerPlan, log=print) -> int:
    """``rti-taichi peer gerris`` on the study's base configuration (a file of it in a
    temporary folder) into ``p.folder``; Ctrl-C stops Gerris (it gets the signal too)
    and what it wrote until then is used."""
    log(f"peer gerris: {st.base_cfg.name} at level {p.level} into {p.folder} ({p.why})")
    with tempfile.TemporaryDirectory(prefix="rti-peer-") as tmp:
        case = Path(tmp) / f"{st.base_cfg.name}.yaml"
        case.write_text(st.base_cfg.to_yaml())
        cmd = [sys.executable, "-m", "rti_taichi", "peer", "gerris", str(case), "--level",
               str(p.level), "-o", str(p.folder), "--executable", str(p.exe)]
        if p.state == "re-run":
            cmd.append("--overwrite")
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
        try:
            code = proc.wait()
        except KeyboardInterrupt:
            code = proc.wait()
    if code:
        log(f"rti-taichi: warning: peer gerris exited with {code}")
    return code


def _case_differences(a: Config, b: Config) -> list[str]:
    from ..compare import case_differences
    return case_differences(a, b)


@dataclass
class Peer:
    """A peer folder's tips (m, from diagnostics.csv) and interfaces."""
    folder: Path
    cfg: Config
    level: int | None
    status: str | None
    t: np.ndarray
    spike: np.ndarray
    bubble: np.ndarray

    @property
    def label(self) -> str:
        return "Gerris" + (f" level {self.level}" if self.level is not None else "")

    def tips_at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """(y_spike, y_bubble) interpolated linearly at ``times`` (NaN outside the
        peer's time range, rows without a value left out)."""
        times = np.asarray(times, np.float64)
        inside = (times >= self.t[0] - _EDGE) & (times <= self.t[-1] + _EDGE)
        out = []
        for y in (self.spike, self.bubble):
            ok = np.isfinite(y)
            v = np.interp(np.clip(times, self.t[0], self.t[-1]), self.t[ok], y[ok]) \
                if ok.any() else np.full(times.shape, np.nan)
            out.append(np.where(inside, v, np.nan))
        return out[0], out[1]

    def interface(self, t: float):
        """The peer's interface polylines at t* (None if it has none there)."""
        from ...analysis.interface import load_or_extract
        return load_or_extract(self.folder, t, self.cfg)

    def record(self) -> dict:
        """What study.json says of the peer."""
        return {"solver": "gerris", "folder": str(self.folder), "level": self.level,
                "status": self.status, "t_star_range": [float(self.t[0]), float(self.t[-1])]}


def load(folder) -> Peer:
    """The peer folder (StudyError, one line, if it is not one)."""
    from ..compare import load_folder

    try:
        side = load_folder(folder, "peer folder")
    except output.DataError as exc:
        raise StudyError(f"peer: {exc}") from None
    s = _summary(Path(folder))
    level = s.get("level")
    return Peer(Path(folder).absolute(), side["cfg"],
                int(level) if isinstance(level, int) else None, s.get("status"),
                side["t"], side["spike"], side["bubble"])
