"""Parameter sweeps: a grid of runs, run in parallel locally or on a dask cluster.

A sweep file (``configs/sweeps/*.yaml``)::

    name: density_bond            # optional; default: the file's stem
    base_config: ../r1.yaml       # optional: a case file (relative to this file, or to the cwd)
    base:                         # optional: a config mapping, merged over base_config
      resolution: {nx: 60}
      output: {dir: renders/sweeps/density_bond}   # the sweep's folder
    grid:                         # dotted keys (as --set) -> lists: the Cartesian product
      case.density_ratio: [2, 5, 10, 100]
      case.bond: [50, 100]
    members:                      # optional: irregular extra members (override mappings)
      - {case.density_ratio: 3, case.bond: 200}

Sweep folder (``output.dir`` of the base, or ``renders/<sweep name>``)::

    sweep.yaml, base.yaml     the sweep file as given; the resolved base configuration
    <member>/                 one ordinary run folder per member, named from its overrides
                              (e.g. ``density_ratio=5_bond=100``)
    logs/<member>.log         the member's stdout + stderr; logs/<member>.json its record
    sweep.csv                 one row per member (rewritten as each member finishes)
    sweep.png                 amplitude vs t* per member; growth rate vs a swept parameter

sweep.csv columns: ``name``; one column per swept key (the member's value); ``status``
(completed | stopped_at_wall | diverged | interrupted | failed | pending); ``error`` (one
line); ``returncode``; ``wall_s`` (wall time of the member's process); ``steps``,
``t_star_end``, ``n_particles`` (from summary.json); ``a0``, ``growth_measured`` [1/s],
``growth_fit_points``, ``growth_fit`` (the method, see :func:`measured_growth`);
``growth_viscous``, ``growth_inviscid`` [1/s] (linear theory,
:func:`rti_taichi.analysis.theory.growth_rate_for_case`); the same three per unit t*
(``*_star``); ``y_spike_t<T>``, ``y_bubble_t<T>`` [m] at each snapshot time T (from the
snapshot files); ``run_dir`` (relative to the sweep folder).

Every member is one ``python -m rti_taichi run`` process (one Taichi runtime per run) with
``RTI_TAICHI_THREADS`` set so the runs in parallel do not oversubscribe the cores.  A member
whose folder holds a completed run (summary.json status ``completed`` or ``stopped_at_wall``)
of the same configuration is skipped; one with checkpoints but no finished summary (a
crash, an interrupt) is resumed; an incomplete one (diverged, failed) is run again.  A
folder holding a run of *another* configuration (the sweep file was edited since) is never
deleted: that member is reported failed, with the keys that differ.

Errors that would fail every member (a malformed sweep file, an unknown *grid* key, an
invalid base) stop the sweep before anything runs: one line, exit code 2.  Errors of one
member (a bad value in the grid, a bad override in ``members:``) only fail that member,
reported in the table with the run's own one-line error message.
"""
from __future__ import annotations

import copy
import difflib
import itertools
import json
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from ..io import output
from ..config import (ConfigError, check_name, load_config, parse_override, plain_name,
                     read_yaml)

SWEEP_KEYS = ("name", "base", "base_config", "grid", "members")
SUCCESS = ("completed", "stopped_at_wall")
RESUMABLE = ("interrupted",)
# keys the sweep sets itself for every member
RESERVED = {"output.dir": "the sweep gives every member its own folder",
            "name": "the sweep names every member from its overrides"}
# configuration keys that change how a run is shown, not what it computes: a completed
# member whose stored config differs only in these is still "done"
_COSMETIC = ("output.dir", "output.progress", "output.video", "output.frame_height",
             "output.right_field", "name")
FIT_LOW, FIT_HIGH, FIT_MIN_POINTS = 1.2, 3.0, 3
FIXED_COLUMNS = ["status", "error", "returncode", "wall_s", "steps", "t_star_end",
                 "n_particles", "a0", "growth_measured", "growth_fit_points", "growth_fit",
                 "growth_viscous", "growth_inviscid", "growth_measured_star",
                 "growth_viscous_star", "growth_inviscid_star"]


class SweepError(ConfigError):
    """A user error in a sweep file or the sweep command line (one line, exit code 2)."""

    def __init__(self, message: str):
        super().__init__("", message)


# ------------------------------------------------------------------- the file
@dataclass
class Member:
    name: str
    overrides: dict            # dotted key -> value, in the order they were given
    run_dir: Path

    def set_args(self) -> list[str]:
        """``KEY=VALUE`` strings for ``rti-taichi run --set`` (values as YAML/JSON)."""
        return [f"{k}={_yaml_value(v)}" for k, v in self.overrides.items()]


@dataclass
class Sweep:
    path: Path
    name: str
    folder: Path
    base: dict                 # resolved base configuration (output.dir cleared)
    keys: list[str]            # every swept key: grid keys, then keys only members set
    members: list[Member] = field(default_factory=list)
    text: str = ""

    def member_config(self, m: Member):
        """The member's validated Config (raises ConfigError for a bad override)."""
        return load_config(data=copy.deepcopy(self.base),
                           overrides=m.set_args() + [f"name={config_name(m.name)}"])

    def value(self, m: Member, key: str):
        """The member's value of a swept key: its override, else the base's value."""
        if key in m.overrides:
            return m.overrides[key]
        node: Any = self.base
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node


def _yaml_value(v) -> str:
    # JSON is YAML: exact float repr, null/true/false, quoted strings, flow lists/maps
    return json.dumps(v)


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif v is None:
        s = "null"
    elif isinstance(v, int):
        s = str(v)
    elif isinstance(v, float):
        s = f"{v:g}"
    elif isinstance(v, (list, tuple)):
        s = "-".join(_fmt_value(x) for x in v) or "empty"
    elif isinstance(v, dict):
        s = "-".join(f"{k}{_fmt_value(x)}" for k, x in v.items()) or "empty"
    else:
        s = str(v)
    return re.sub(r"[^A-Za-z0-9.+\-]", "-", s)


def _labels(keys: list[str]) -> dict[str, str]:
    """Short labels for the keys in member names: the last component when unambiguous."""
    last = [k.split(".")[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def config_name(member: str) -> str:
    """The member's ``name`` key: its folder name as a plain name (``=`` -> ``-``; the
    ``+`` of an exponent dropped, so that 1e+02 reads 1e02, not 1e-02)."""
    return plain_name(member.replace("+", "").replace("=", "-"))


def member_name(overrides: dict, labels: dict[str, str]) -> str:
    if not overrides:
        return "base"
    return "_".join(f"{labels.get(k, k)}={_fmt_value(v)}" for k, v in overrides.items())


def _check_key(where: str, key) -> str:
    if not isinstance(key, str) or not key.strip():
        raise SweepError(f"{where}: a key must be a dotted name like case.bond, got {key!r}")
    key = key.strip()
    try:
        parse_override(f"{key}=0")
    except ConfigError as exc:
        raise SweepError(f"{where}: {exc}") from None
    if key in RESERVED:
        raise SweepError(f"{where}: {key}: cannot be swept ({RESERVED[key]})")
    return key


def _resolve_base_path(sweep_path: Path, value) -> Path:
    if not isinstance(value, str) or not value:
        raise SweepError(f"{sweep_path}: base_config: expected a path to a case YAML, "
                         f"got {value!r}")
    p = Path(value)
    if p.is_absolute():
        candidates = [p]
    else:
        candidates = [sweep_path.parent / p, Path.cwd() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    tried = " or ".join(str(c) for c in candidates)
    raise SweepError(f"{sweep_path}: base_config: file not found ({tried})")


def load_sweep(path, output_dir=None) -> Sweep:
    """Read, validate and expand a sweep file (raises SweepError / ConfigError)."""
    path = Path(path)
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise SweepError(str(exc)) from None
    text = path.read_text()
    where = str(path)
    for key in data:
        if key not in SWEEP_KEYS:
            close = difflib.get_close_matches(str(key), SWEEP_KEYS, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise SweepError(f"{where}: unknown top-level key '{key}'{hint}; a sweep file has "
                             f"{', '.join(SWEEP_KEYS)}")
    try:
        name = check_name("name", data["name"]) if "name" in data else plain_name(path.stem)
    except ConfigError as exc:
        raise SweepError(f"{where}: {exc}") from None

    # base: base_config (a case file) <- base (a mapping)
    base_path = _resolve_base_path(path, data["base_config"]) if "base_config" in data else None
    base_map = data.get("base", {}) or {}
    if not isinstance(base_map, dict):
        raise SweepError(f"{where}: base: expected a config mapping, got {base_map!r}")
    try:
        base_cfg = load_config(base_path, data=copy.deepcopy(base_map))
    except ConfigError as exc:
        raise SweepError(f"{where}: base: {exc}") from None
    base = base_cfg.to_dict()
    folder = output_dir or base["output"]["dir"] or str(Path("renders") / name)
    base["output"]["dir"] = None

    # grid
    grid = data.get("grid", {}) or {}
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid: expected a mapping of dotted keys to lists, "
                         f"got {grid!r}")
    grid_items = []
    for key, values in grid.items():
        k = _check_key(f"{where}: grid", key)
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: grid: {k}: expected a non-empty list of values, "
                             f"got {values!r}")
        seen = []
        for v in values:
            if v in seen:
                raise SweepError(f"{where}: grid: {k}: value {v!r} is listed twice")
            seen.append(v)
        grid_items.append((k, values))
    if len({k for k, _ in grid_items}) != len(grid_items):
        raise SweepError(f"{where}: grid: a key is listed twice")

    # members
    extra = data.get("members", []) or []
    if not isinstance(extra, list):
        raise SweepError(f"{where}: members: expected a list of override mappings, got {extra!r}")
    member_overrides = []
    for i, m in enumerate(extra):
        if not isinstance(m, dict):
            raise SweepError(f"{where}: members[{i}]: expected a mapping of dotted keys to "
                             f"values, got {m!r}")
        ov = {}
        for key, value in m.items():
            if not isinstance(key, str) or not key.strip():
                raise SweepError(f"{where}: members[{i}]: a key must be a dotted name, "
                                 f"got {key!r}")
            key = key.strip()
            if key in RESERVED:
                raise SweepError(f"{where}: members[{i}]: {key}: cannot be set per member "
                                 f"({RESERVED[key]})")
            # unknown keys are left to the member's own run: it fails alone, with the
            # run's one-line message (an unknown grid key would fail all, so is refused)
            ov[key] = value
        member_overrides.append(ov)

    if grid_items:
        keys_g = [k for k, _ in grid_items]
        overrides = [dict(zip(keys_g, combo))
                     for combo in itertools.product(*[v for _, v in grid_items])]
    else:
        overrides = []
    overrides += member_overrides
    if not overrides:
        raise SweepError(f"{where}: no members: give a grid: and/or members:")
    keys: list[str] = []
    for ov in overrides:
        for k in ov:
            if k not in keys:
                keys.append(k)
    labels = _labels(keys)
    folder = Path(folder).absolute()
    members, used = [], set()
    for ov in overrides:
        nm = member_name(ov, labels)
        base_nm, n = nm, 2
        while nm in used or nm in ("logs",):
            nm, n = f"{base_nm}_{n}", n + 1
        used.add(nm)
        members.append(Member(name=nm, overrides=ov, run_dir=folder / nm))
    return Sweep(path=path, name=name, folder=folder, base=base, keys=keys,
                 members=members, text=text)


# --------------------------------------------------------------- member state
def config_differences(stored: dict, expected: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two configuration mappings, ignoring
    cosmetic keys and keys only one side has (a key added to the code since the run)."""
    out = []
    for k in stored.keys() & expected.keys():
        path = f"{prefix}{k}"
        if path in _COSMETIC:
            continue
        a, b = stored[k], expected[k]
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, path + ".")
        elif a != b:
            out.append(f"{path}: {a!r} -> {b!r}")
    return sorted(out)


def _read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def member_state(run_dir: Path, expected: dict | None) -> tuple[str, str]:
    """('done' | 'resume' | 'fresh' | 'conflict', why) for a member's run folder.

    ``expected`` is the member's resolved configuration (Config.to_dict()).  A folder that
    holds a run of another configuration (the sweep file was edited) is a conflict: it is
    never deleted; the member fails with a message saying what differs."""
    run_dir = Path(run_dir)
    if not run_dir.exists() or not any(run_dir.iterdir()):
        return "fresh", "new"
    if expected is None:  # invalid configuration: the run fails before touching the folder
        return "fresh", "invalid configuration"
    from ..io import checkpoint
    if checkpoint.pickles(run_dir / "checkpoints"):
        return "conflict", (f"{run_dir.name}/checkpoints holds a pickle, which rti-taichi "
                            f"never opens (it can run code); remove the folder to re-run")
    try:
        stored = read_yaml(run_dir / "config.yaml")
    except ConfigError:
        stored = None
    if not isinstance(stored, dict):
        return "conflict", (f"{run_dir} exists but holds no run of this sweep (no readable "
                            f"config.yaml); remove it or choose another sweep folder")
    diff = config_differences(stored, expected)
    if diff:
        more = f" and {len(diff) - 3} more" if len(diff) > 3 else ""
        return "conflict", (f"{run_dir.name}/ holds a run of another configuration "
                            f"({'; '.join(diff[:3])}{more}); remove it to re-run")
    summary = _read_json(run_dir / "summary.json")
    status = summary.get("status") if isinstance(summary, dict) else None
    if status in SUCCESS:
        return "done", status
    has_ckpt = bool(checkpoint.listing(run_dir / "checkpoints"))
    if has_ckpt and (status is None or status in RESUMABLE):
        return "resume", f"resuming ({status or 'no summary'})"
    return "fresh", f"re-running ({status or 'incomplete'})"


# -------------------------------------------------------------- running one
_children: set = set()
_children_lock = threading.Lock()
_stop = threading.Event()
_stop_signal: list = [None]


class _Interrupted(Exception):
    def __init__(self, signum):
        self.signum = signum


def _error_from_log(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ln.startswith("rti-taichi: error:"):
            return ln[len("rti-taichi: error:"):].strip()
    return lines[-1] if lines else ""


def _threads_here(threads):
    """Taichi threads for a member started on this host (dask: on the worker)."""
    if threads:
        return int(threads)
    from ..sph.runtime import threads_from_env
    env = threads_from_env()
    if env:
        return env
    return max(1, available_cores() // _dask_slots_on_this_host())


def _dask_slots_on_this_host() -> int:
    """Tasks that may run at once on this host: the threads of every dask worker on it
    (1 outside dask).  Asked of the scheduler when the task starts."""
    try:
        from distributed import get_client, get_worker
        worker = get_worker()
    except Exception:  # not in a dask task
        return 1
    own = max(1, int(getattr(worker, "nthreads", 1) or 1))
    try:
        client = get_client()
        try:
            info = client.scheduler_info(n_workers=-1)
        except TypeError:  # older distributed
            info = client.scheduler_info()
        host = info["workers"][worker.address]["host"]
        total = sum(int(w.get("nthreads", 1)) for w in info["workers"].values()
                    if w.get("host") == host)
        return max(own, total)
    except Exception:
        return own


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _stat_key(path: Path):
    """Identity of a file's current version (None if absent); compared before and after a
    run, so no clock -- a network file system's included -- is involved."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def run_member(spec: dict) -> dict:
    """Run one member in its own ``python -m rti_taichi run`` process; return its record.

    ``spec`` is plain data (it travels to dask workers): name, run_dir, base_yaml,
    set_args, mode ('fresh' | 'resume'), render, threads (None: decided here), log,
    record.  The record (name, status, error, returncode, wall_s, mode, threads, host)
    is also written to spec['record'] (JSON, atomically)."""
    run_dir = Path(spec["run_dir"])
    log_path = Path(spec["log"])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    threads = _threads_here(spec.get("threads"))
    cmd = [sys.executable, "-m", "rti_taichi", "run", "--quiet"]
    if spec["mode"] == "resume":
        cmd += ["--resume", str(run_dir)]
    else:
        cmd += [spec["base_yaml"], "-o", str(run_dir), "--overwrite"]
        for s in spec["set_args"] + [f"name={config_name(spec['name'])}"]:
            cmd += ["--set", s]
    if not spec.get("render"):
        cmd.append("--no-render")
    env = dict(os.environ, RTI_TAICHI_THREADS=str(threads))
    rec = {"name": spec["name"], "mode": spec["mode"], "threads": threads,
           "host": os.uname().nodename if hasattr(os, "uname") else ""}
    sp = run_dir / "summary.json"
    before = _stat_key(sp)
    t0 = time.time()
    if _stop.is_set():
        rec.update(status="interrupted", error="sweep interrupted before the member started",
                   returncode=None, wall_s=0.0)
        return rec
    with open(log_path, "w") as log:
        log.write("$ " + shlex.join(cmd) + "\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL)
        with _children_lock:
            _children.add(proc)
        try:
            code = proc.wait()
        finally:
            with _children_lock:
                _children.discard(proc)
    wall = time.time() - t0
    text = log_path.read_text(errors="replace")
    summary = None
    after = _stat_key(sp)
    if after is not None and after != before:  # written by this attempt, not a stale one
        summary = _read_json(sp)
    status = summary.get("status") if isinstance(summary, dict) else None
    error = ""
    if status in SUCCESS:  # the run's outputs are complete (even if a late signal hit)
        pass
    elif status in ("diverged", "interrupted"):
        error = summary.get("reason", "") or _error_from_log(text)
    elif code < 0:
        status = "interrupted" if -code in (signal.SIGINT, signal.SIGTERM) else "failed"
        error = f"killed by signal {signal.Signals(-code).name}"
    elif code in (130, 143):
        status, error = "interrupted", _error_from_log(text) or f"exit code {code}"
    else:
        status = "failed"
        error = _error_from_log(text) or f"exit code {code}"
        if code == 0:
            error = "the run exited 0 but wrote no summary.json"
    rec.update(status=status, error=error, returncode=code, wall_s=round(wall, 3))
    output.write_json(spec["record"], rec)
    return rec


def _forward_signal(signum, frame):
    """Local engine: pass SIGINT/SIGTERM on to the member processes (each checkpoints and
    stops; a re-run resumes it) and start no new member."""
    _stop.set()
    _stop_signal[0] = signum
    with _children_lock:
        procs = list(_children)
    for p in procs:
        try:
            p.send_signal(signum)
        except OSError:
            pass


# ------------------------------------------------------------------- engines
def run_local(specs: list[dict], workers: int, on_done: Callable[[dict], None]) -> None:
    """A pool of ``workers`` threads, each waiting on one member process at a time."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        futures = {pool.submit(run_member, s): s for s in specs}
        for fut in as_completed(futures):
            s = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # an OSError launching the process, a full disk...
                rec = {"name": s["name"], "status": "failed", "returncode": None,
                       "error": f"{type(exc).__name__}: {exc}", "wall_s": float("nan")}
            on_done(rec)


def _print(msg, flush=True):
    print(msg, flush=flush)


def run_dask(specs: list[dict], workers: int, scheduler: str | None,
             on_done: Callable[[dict], None], log=_print) -> None:
    """Members as dask.distributed tasks: on a LocalCluster of ``workers`` single-threaded
    worker processes, or on the cluster of an existing scheduler (``scheduler`` address,
    e.g. one started by dask-jobqueue)."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SweepError("--engine dask needs dask.distributed: pip install "
                         "'rti-taichi[cluster]'") from None
    cluster = None
    try:
        if scheduler:
            try:
                if scheduler.endswith(".json") and os.path.isfile(scheduler):
                    client = Client(scheduler_file=scheduler, timeout="30s")
                else:
                    client = Client(scheduler, timeout="30s")
            except Exception as exc:
                raise SweepError(f"--scheduler {scheduler}: cannot connect "
                                 f"({type(exc).__name__}: {exc})") from None
        else:
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            n = len(client.scheduler_info().get("workers", {}))
            log(f"dask: {'scheduler ' + scheduler if scheduler else 'LocalCluster'}, "
                f"{n} worker(s) now")
            futures = {}
            for s in specs:
                fut = client.submit(run_member, s, key=f"rti-member-{s['name']}-{time.time_ns()}",
                                    pure=False, retries=0)
                futures[fut] = s
            for fut in as_completed(list(futures)):
                s = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # KilledWorker (a lost node), no rti_taichi there...
                    rec = {"name": s["name"], "status": "failed", "returncode": None,
                           "error": f"dask: {type(exc).__name__}: {exc}".splitlines()[0],
                           "wall_s": float("nan")}
                on_done(rec)
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


# ------------------------------------------------------------------ the table
def fit_growth_rate(rows: list[dict], key: str = "amplitude") -> tuple[float, int, float]:
    """Exponential growth rate [1/s] from diagnostics rows: (n, points used, a0).

    Least squares of log(amplitude) against t over the rows where the amplitude is
    between FIT_LOW a0 and FIT_HIGH a0 (1.2 and 3 times its initial value a0, the
    amplitude of the first row), up to the first row beyond FIT_HIGH a0: past the very
    start (where the perturbation is still reorganising into the eigenmode) and before
    the nonlinear phase.  NaN if fewer than FIT_MIN_POINTS rows fall in the window."""
    if not rows:
        return math.nan, 0, math.nan
    a0 = float(rows[0].get(key, math.nan))
    if not (a0 > 0):
        return math.nan, 0, a0
    ts, logs = [], []
    for r in rows[1:]:
        a, t = float(r[key]), float(r["t"])
        if not math.isfinite(a):
            continue
        if a > FIT_HIGH * a0:
            break
        if a >= FIT_LOW * a0:
            ts.append(t)
            logs.append(math.log(a))
    if len(ts) < FIT_MIN_POINTS or max(ts) - min(ts) <= 0:
        return math.nan, len(ts), a0
    slope = float(np.polyfit(np.array(ts), np.array(logs), 1)[0])
    return slope, len(ts), a0


def _amplitude_key(rows: list[dict]) -> str:
    """The amplitude series to fit and plot: the interface's first Fourier mode when the
    diagnostics have it (smooth), else the tip half-distance (quantised by dx)."""
    return "mode_amplitude" if rows and "mode_amplitude" in rows[0] else "amplitude"


def measured_growth(rows: list[dict], cfg) -> tuple[float, int, float, str]:
    """(n [1/s], points, a0, method): :func:`rti_taichi.analysis.growth.fit_growth` on the
    mode amplitude when that module and column exist, else :func:`fit_growth_rate`."""
    if not rows:
        return math.nan, 0, math.nan, ""
    key = _amplitude_key(rows)
    try:
        from ..analysis.growth import fit_growth
    except ImportError:
        fit_growth = None
    if fit_growth is not None and key == "mode_amplitude" and cfg is not None:
        t = np.array([float(r["t"]) for r in rows])
        a = np.array([float(r[key]) for r in rows])
        k = 2.0 * math.pi * cfg.case.interface.mode / cfg.case.width
        try:
            res = fit_growth(t, a, k)
            return (float(res["n"]), int(res.get("points", 0)), float(res.get("a0", a[0])),
                    "analysis.fit_growth(mode_amplitude)")
        except Exception:  # a failed nonlinear fit: fall back to the log-linear one
            pass
    n, pts, a0 = fit_growth_rate(rows, key)
    return n, pts, a0, f"log-linear({key}, {FIT_LOW:g}-{FIT_HIGH:g} a0)"


def theory_rates(cfg) -> dict:
    """Linear-theory growth rates [1/s] of the member's mode (NaN where not defined)."""
    from ..analysis.theory import growth_rate_for_case

    nan = {"viscous": math.nan, "inviscid": math.nan}
    if cfg is None or cfg.case.kind != "rti":
        return nan
    c, d = cfg.case, cfg.derived()
    if d.gravity <= 0:
        return nan
    try:
        r = growth_rate_for_case(c.width, d.gravity, d.rho_light, c.density_ratio,
                                 d.mu_heavy, d.mu_light, d.sigma, c.interface.mode)
    except (ValueError, RuntimeError):
        return nan
    return {"viscous": r["viscous"], "inviscid": r["inviscid"]}


def _snapshot_tips(run_dir: Path, t: float, rows: list[dict]) -> tuple[float, float]:
    from ..isph.diagnostics import tips

    snap = run_dir / "snapshots" / f"snapshot_t{t:g}.npz"
    if snap.is_file():
        try:
            with np.load(snap) as z:
                return tips(z["y"], z["phase"])
        except (OSError, ValueError, KeyError):
            pass
    for r in rows:  # a diagnostics row at that time
        if abs(float(r["t_star"]) - t) < 1e-7:
            return float(r["y_spike"]), float(r["y_bubble"])
    return math.nan, math.nan


@dataclass
class MemberInfo:
    member: Member
    cfg: Any                 # Config, or None when the member's configuration is invalid
    cfg_error: str
    record: dict | None = None
    rows: list = field(default_factory=list)
    cached: tuple | None = None   # (record, row): a finished member's row is read once


def member_row(sw: Sweep, info: MemberInfo, snap_times: list[float]) -> dict:
    if info.cached is not None and info.cached[0] is info.record:
        return info.cached[1]
    m, rec = info.member, info.record or {}
    out: dict = {"name": m.name}
    for k in sw.keys:
        v = sw.value(m, k)
        out[k] = json.dumps(v) if isinstance(v, (list, dict)) else v
    summary = _read_json(m.run_dir / "summary.json") if rec else None
    summary = summary if isinstance(summary, dict) else {}
    rows = []
    if rec and (m.run_dir / "diagnostics.csv").is_file():
        rows = output.read_csv(m.run_dir / "diagnostics.csv")
    info.rows = rows
    out["status"] = rec.get("status", "pending")
    out["error"] = rec.get("error", "")
    out["returncode"] = rec.get("returncode", "")
    out["wall_s"] = rec.get("wall_s", math.nan)
    out["steps"] = summary.get("steps", "")
    out["t_star_end"] = summary.get("t_star_end", math.nan)
    out["n_particles"] = summary.get("n_particles", "")
    n, pts, a0, method = measured_growth(rows, info.cfg)
    th = theory_rates(info.cfg)
    unit = info.cfg.derived().time_unit if info.cfg is not None else math.nan
    out.update(a0=a0, growth_measured=n, growth_fit_points=pts, growth_fit=method,
               growth_viscous=th["viscous"], growth_inviscid=th["inviscid"],
               growth_measured_star=n * unit, growth_viscous_star=th["viscous"] * unit,
               growth_inviscid_star=th["inviscid"] * unit)
    for t in snap_times:
        ys, yb = _snapshot_tips(m.run_dir, t, rows) if rec else (math.nan, math.nan)
        out[f"y_spike_t{t:g}"] = ys
        out[f"y_bubble_t{t:g}"] = yb
    out["run_dir"] = m.name
    if info.record is not None:
        info.cached = (info.record, out)
    return out


def write_table(sw: Sweep, infos: list[MemberInfo]) -> Path:
    times = sorted({t for i in infos if i.cfg is not None for t in i.cfg.snapshot_times()})
    rows = [member_row(sw, i, times) for i in infos]
    columns = (["name"] + sw.keys + FIXED_COLUMNS
               + [c for t in times for c in (f"y_spike_t{t:g}", f"y_bubble_t{t:g}")]
               + ["run_dir"])
    path = sw.folder / "sweep.csv"
    output.write_csv(path, columns, rows)
    return path


def write_plot(sw: Sweep, infos: list[MemberInfo]) -> Path | None:
    """sweep.png: amplitude/a0 vs t* per member (log); measured and viscous-theory growth
    rate (per unit t*) against the first numeric swept key, a line per other combination."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    for j, info in enumerate(infos):
        rows = info.rows
        if not rows:
            continue
        t = np.array([float(r["t_star"]) for r in rows])
        a = np.array([float(r[_amplitude_key(rows)]) for r in rows])
        if not (a[0] > 0):
            continue
        ax1.plot(t, a / a[0], color=cmap(j / max(1, len(infos) - 1)),
                 label=info.member.name if len(infos) <= 12 else None)
    ax1.set_yscale("log")
    ax1.set_xlabel("t* = t sqrt(g/H)")
    keys = {_amplitude_key(i.rows) for i in infos if i.rows}
    ax1.set_ylabel(" / ".join(sorted(keys)) + " / a0" if keys else "amplitude / a0")
    ax1.set_title(f"sweep {sw.name}: amplitude")
    ax1.legend(fontsize=7)

    numeric = [k for k in sw.keys
               if all(isinstance(sw.value(i.member, k), (int, float))
                      and not isinstance(sw.value(i.member, k), bool) for i in infos)]
    xkey = numeric[0] if numeric else None
    others = [k for k in sw.keys if k != xkey]
    groups: dict = {}
    for idx, info in enumerate(infos):
        if info.cfg is None:
            continue
        label = ", ".join(f"{k.split('.')[-1]}={_fmt_value(sw.value(info.member, k))}"
                          for k in others) or "members"
        x = float(sw.value(info.member, xkey)) if xkey else float(idx)
        unit = info.cfg.derived().time_unit
        n = measured_growth(info.rows, info.cfg)[0]
        th = theory_rates(info.cfg)
        groups.setdefault(label, []).append((x, n * unit, th["viscous"] * unit,
                                             th["inviscid"] * unit))
    for j, (label, pts) in enumerate(groups.items()):
        pts.sort()
        x = [p[0] for p in pts]
        color = f"C{j % 10}"
        ax2.plot(x, [p[2] for p in pts], "-", color=color, label=f"{label}: viscous theory")
        ax2.plot(x, [p[3] for p in pts], ":", color=color, lw=1)
        ax2.plot(x, [p[1] for p in pts], "o", color=color, label=f"{label}: measured")
    if xkey:
        xs = [float(sw.value(i.member, xkey)) for i in infos]
        if min(xs) > 0 and max(xs) / min(xs) >= 10:
            ax2.set_xscale("log")
        ax2.set_xlabel(xkey)
    else:
        ax2.set_xticks(range(len(infos)))
        ax2.set_xticklabels([i.member.name for i in infos], rotation=60, fontsize=6, ha="right")
    ax2.set_ylabel("growth rate n sqrt(H/g)")
    ax2.set_title("measured (o), viscous (-) and inviscid (:) theory")
    if groups:
        ax2.legend(fontsize=7)
    fig.tight_layout()
    return output.save_figure(fig, sw.folder / "sweep.png")


# ------------------------------------------------------------------- driver
def execute(sw: Sweep, engine: str = "local", workers: int | None = None,
            scheduler: str | None = None, render: bool = False,
            threads_per_run: int | None = None, log=None) -> int:
    """Run the missing members of ``sw``; write sweep.csv and sweep.png.

    Exit code: 0 if every member completed (or stopped at the wall), 1 if any failed,
    diverged or was interrupted, 130/143 if the sweep itself was interrupted."""
    log = log or _print
    if engine not in ("local", "dask"):
        raise SweepError(f"--engine must be local or dask, got {engine!r}")
    if scheduler and engine != "dask":
        raise SweepError("--scheduler needs --engine dask")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    if threads_per_run is not None and threads_per_run < 1:
        raise SweepError(f"--threads-per-run must be >= 1, got {threads_per_run}")
    from ..io.runfolder import prepare_sweep_folder
    folder = prepare_sweep_folder(sw.folder)
    (folder / "logs").mkdir(exist_ok=True)
    output.write_text(folder / "sweep.yaml", sw.text)
    base_yaml = folder / "base.yaml"
    output.write_text(base_yaml, yaml.safe_dump(sw.base, sort_keys=False))

    infos: list[MemberInfo] = []
    for m in sw.members:
        try:
            cfg, err = sw.member_config(m), ""
        except ConfigError as exc:
            cfg, err = None, str(exc)
        infos.append(MemberInfo(member=m, cfg=cfg, cfg_error=err))
    by_name = {i.member.name: i for i in infos}
    total = len(infos)
    todo, done_count = [], [0]
    lock = threading.Lock()

    def report(rec: dict, note: str = ""):
        with lock:
            done_count[0] += 1
            by_name[rec["name"]].record = rec
            wall = rec.get("wall_s", math.nan)
            wall_s = f"{wall:8.1f} s" if isinstance(wall, (int, float)) and math.isfinite(wall) \
                else "       - s"
            err = f"  {rec['error']}" if rec.get("error") and rec["status"] not in SUCCESS else ""
            if rec.get("mode") == "resume" and not note:
                note = "  (resumed)"
            width = len(str(total))
            log(f"[{done_count[0]:{width}d}/{total}] {rec['name']:<{w_name}s} "
                f"{rec['status']:<16s}{wall_s}{note}{err}", flush=True)
            write_table(sw, infos)

    w_name = max(len(i.member.name) for i in infos)
    skipped, conflicts = [], []
    for info in infos:
        m = info.member
        expected = info.cfg.to_dict() if info.cfg is not None else None
        state, why = member_state(m.run_dir, expected)
        if state == "conflict":
            conflicts.append({"name": m.name, "status": "failed", "error": why,
                              "returncode": None, "wall_s": 0.0})
            continue
        if state == "done":
            rec = _read_json(folder / "logs" / f"{m.name}.json")
            summary = _read_json(m.run_dir / "summary.json") or {}
            if not isinstance(rec, dict) or rec.get("status") != summary.get("status"):
                rec = {"name": m.name, "status": summary.get("status"), "error": "",
                       "returncode": 0,
                       "wall_s": round(float(summary.get("wall_s", 0.0))
                                       + float(summary.get("startup_s", 0.0)), 3)}
            skipped.append(rec)
            continue
        todo.append({"name": m.name, "run_dir": str(m.run_dir), "base_yaml": str(base_yaml),
                     "set_args": m.set_args(), "mode": state, "render": bool(render),
                     "threads": None, "log": str(folder / "logs" / f"{m.name}.log"),
                     "record": str(folder / "logs" / f"{m.name}.json"), "why": why})
    # members at once: the pool's size, or fewer if fewer are left to run
    if workers is None:
        workers = max(1, min(available_cores(), len(todo)))
    at_once = max(1, min(workers, len(todo)))
    local_threads = threads_per_run or max(1, available_cores() // at_once)
    for spec in todo:  # an external cluster's workers decide on their own hosts
        spec["threads"] = threads_per_run if (engine == "dask" and scheduler) else local_threads
    where = (f"scheduler {scheduler}" if scheduler else
             f"{workers} worker(s) x {local_threads} thread(s)")
    blocked = f", {len(conflicts)} blocked by an existing folder" if conflicts else ""
    log(f"sweep {sw.name}: {total} member(s), {len(skipped)} already complete{blocked}, "
        f"{len(todo)} to run; engine {engine}, {where}; folder {folder}", flush=True)
    for rec in skipped:
        report(rec, "  (skipped: already complete)")
    for rec in conflicts:
        report(rec, "  (not run)")

    def raise_interrupt(signum, frame):  # dask: stop waiting, close the client/cluster
        _stop.set()
        _stop_signal[0] = signum
        raise _Interrupted(signum)

    old = {}
    _stop.clear()
    _stop_signal[0] = None
    if threading.current_thread() is threading.main_thread():
        handler = _forward_signal if engine == "local" else raise_interrupt
        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if todo:
            if engine == "local":
                run_local(todo, workers, report)
            else:
                run_dask(todo, workers, scheduler, report, log=log)
    except _Interrupted:
        log("sweep interrupted: running dask tasks may finish on their workers; "
            "re-run the sweep to complete it", flush=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    # members never reported (cancelled by an interrupt) stay "pending" in the table
    write_table(sw, infos)
    try:
        write_plot(sw, infos)
    except Exception as exc:  # a plot problem must not lose the table
        log(f"warning: sweep.png not written ({type(exc).__name__}: {exc})", flush=True)
    statuses = [i.record.get("status") if i.record else "pending" for i in infos]
    bad = [s for s in statuses if s not in SUCCESS]
    log(f"sweep {sw.name}: {len(statuses) - len(bad)}/{total} complete"
        + (f", {len(bad)} not ({', '.join(sorted(set(bad)))})" if bad else "")
        + f"; table {folder / 'sweep.csv'}", flush=True)
    if _stop.is_set():
        return 143 if _stop_signal[0] == signal.SIGTERM else 130
    return 1 if bad else 0
