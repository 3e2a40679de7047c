"""Running a sweep's members: one ``python -m rti_taichi run`` process per member, on a
local pool of threads or as dask.distributed tasks, and the driver :func:`execute`.

Every member gets ``RTI_TAICHI_THREADS`` so that the runs in parallel do not oversubscribe
the cores.  SIGINT/SIGTERM: the local engine passes the signal on to the member processes
(each checkpoints and stops; a re-run resumes it); the dask engine stops waiting.
"""
from __future__ import annotations

import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import yaml

from ...config import ConfigError
from ...io import output
from ..processes import die_with_parent
from .members import SUCCESS, Sweep, SweepError, _read_json, config_name, member_state
from .table import MemberInfo, write_plot, write_table

NO_DASK = "--engine dask needs dask.distributed: pip install 'rti-taichi[cluster]'"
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
    from ...sph.runtime import threads_from_env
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


def _open_log(path: Path, append: bool = False) -> int:
    """The member's log, opened for writing in place (so that it can be followed while
    the member runs): never through a link (a shared sweep folder may hold one under our
    name), never over a file that is not ours.  Ours: recorded in the sweep folder's
    manifest, or -- a log whose writer was killed before recording it, or an earlier
    release's, which recorded none -- a regular file that starts as every log does,
    with the command of a member run.  A log the manifest lists as it was before (changed
    since, by a killed member or by hand) is set aside, not truncated.  ``append`` (a
    resumed member): the new session goes after the earlier ones, whose lines (the
    interrupted session's last words) were lost to the truncation before."""
    output.inside_own_folder(path)
    if os.path.lexists(path) and not output.is_own(path) and output.was_recorded(path) \
            and not os.path.islink(path):
        # ours once, changed since: by a member killed while it wrote, or by someone who
        # added notes to it.  Not truncated: set aside under the first free name
        # NAME.earlier-K.log (nothing is lost either way), and a new log begun.
        k = 1
        while os.path.lexists(path.with_name(f"{path.stem}.earlier-{k}{path.suffix}")):
            k += 1
        os.rename(path, path.with_name(f"{path.stem}.earlier-{k}{path.suffix}"))
    if os.path.lexists(path) and not output.is_own(path):
        try:
            with open(path, "rb") as f:   # (inside_own_folder: not a link)
                head = f.read(200)
        except OSError:
            head = b""
        if not (head.startswith(b"$ ") and b" -m rti_taichi run " in head):
            output.refuse_foreign(path)
    mode = os.O_APPEND if append else os.O_TRUNC
    return output.open_no_follow(path, os.O_WRONLY | os.O_CREAT | mode)


def running_elsewhere(name: str, owner: str) -> dict:
    """The record of a member that still runs in another process (an earlier sweep was
    killed and its member ran on): its log and folder are left alone, and it is not
    started a second time."""
    return {"name": name, "status": "running", "returncode": None, "wall_s": 0.0,
            "summary_written": False, "blocked": True,
            "error": f"already running in another process ({owner}); not started again: "
                     f"re-run the sweep once it has ended"}


def run_member(spec: dict) -> dict:
    """Run one member in its own ``python -m rti_taichi run`` process; return its record.

    ``spec`` is plain data (it travels to dask workers): name, run_dir, base_yaml,
    set_args, mode ('fresh' | 'resume'), render, threads (None: decided here), log,
    record.  The record (name, status, error, returncode, wall_s, mode, threads, host)
    is also written to spec['record'] (JSON, atomically)."""
    from ...io.runfolder import in_use

    run_dir = Path(spec["run_dir"])
    log_path = Path(spec["log"])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    threads = _threads_here(spec.get("threads"))
    rec = {"name": spec["name"], "mode": spec["mode"], "threads": threads,
           "host": os.uname().nodename if hasattr(os, "uname") else ""}
    owner = in_use(run_dir)
    if owner is not None:
        return dict(rec, **running_elsewhere(spec["name"], owner))
    if "expected" in spec:
        # the plan's fresh/resume was decided on the driver before any member ran; a task
        # that dask runs again (its worker was lost) finds the member's checkpoints here
        state, why = member_state(run_dir, spec["expected"])
        if state == "conflict":
            rec.update(status="failed", error=why, returncode=None, wall_s=0.0,
                       summary_written=False)
            output.write_json(spec["record"], rec)
            return rec
        if state == "done":
            summary = _read_json(run_dir / "summary.json") or {}
            rec.update(status=summary.get("status"), error="", returncode=0, wall_s=0.0,
                       summary_written=True)
            output.write_json(spec["record"], rec)
            return rec
        spec = dict(spec, mode=state)
        rec["mode"] = state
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
    sp = run_dir / "summary.json"
    before = _stat_key(sp)
    t0 = time.time()
    if _stop.is_set():
        rec.update(status="interrupted", error="sweep interrupted before the member started",
                   returncode=None, wall_s=0.0)
        return rec
    append = spec["mode"] == "resume"
    try:
        fd = _open_log(log_path, append)
        start = os.fstat(fd).st_size      # this session's text begins here
    except output.DataError as exc:
        rec.update(status="failed", error=str(exc), returncode=None, wall_s=0.0)
        output.write_json(spec["record"], rec)
        return rec
    with os.fdopen(fd, "w") as log:
        log.write("$ " + shlex.join(cmd) + "\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL, preexec_fn=die_with_parent)
        with _children_lock:
            _children.add(proc)
        try:
            code = proc.wait()
        finally:
            with _children_lock:
                _children.discard(proc)
    wall = time.time() - t0
    output.record(log_path)
    with open(log_path, "rb") as f:   # this session's lines (an earlier one's error is not its)
        f.seek(start)
        text = f.read().decode(errors="replace")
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
    rec.update(status=status, error=error, returncode=code, wall_s=round(wall, 3),
               summary_written=summary is not None)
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
        raise SweepError(NO_DASK) from None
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


# ------------------------------------------------------------------- driver
def _check_options(engine, workers, scheduler, threads_per_run) -> None:
    if engine not in ("local", "dask"):
        raise SweepError(f"--engine must be local or dask, got {engine!r}")
    if scheduler and engine != "dask":
        raise SweepError("--scheduler needs --engine dask")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    if threads_per_run is not None and threads_per_run < 1:
        raise SweepError(f"--threads-per-run must be >= 1, got {threads_per_run}")
    if engine == "dask":
        try:                 # before the sweep folder is touched (run_dask imports it too)
            import dask.distributed  # noqa: F401
        except ImportError:
            raise SweepError(NO_DASK) from None
        if scheduler:
            _check_reachable(scheduler)


# How long the sweep waits for a TCP connection to the scheduler before it refuses to
# start (s): a scheduler on the network answers in milliseconds; run_dask's own Client
# then waits up to 30 s for the handshake.
REACH_TIMEOUT_S = 5.0


def _check_reachable(scheduler: str) -> None:
    """SweepError, before the sweep folder is touched, when nothing listens at the
    scheduler's address (``tcp://host:port``, or the address in a scheduler file): it
    used to fail only after the folder was prepared, 30 s in."""
    from urllib.parse import urlsplit

    address = scheduler
    if scheduler.endswith(".json") and os.path.isfile(scheduler):
        record = output.read_json_record(scheduler, "scheduler file") or {}
        address = str(record.get("address", ""))
    try:
        url = urlsplit(address if "://" in address else "tcp://" + address)
        scheme, host, port = url.scheme, url.hostname, url.port
    except ValueError:
        scheme = host = port = None
    if scheme not in ("tcp", "tls") or not host or not port:
        return        # another transport (ucx, inproc...): left to dask to judge
    try:
        socket.create_connection((host, port), timeout=REACH_TIMEOUT_S).close()
    except OSError as exc:
        raise SweepError(f"--scheduler {scheduler}: nothing answers at {host}:{port} "
                         f"({exc.strerror or type(exc).__name__}); nothing was written") \
            from None


def _prepare(sw: Sweep) -> tuple[Path, Path, list[MemberInfo], object]:
    """The sweep folder (sweep.yaml, base.yaml, logs/), every member's configuration and
    the folder's lock, taken before anything is written: a second sweep into the same
    folder would rewrite base.yaml under the first one's members and its table."""
    from ...io.runfolder import lock_folder, prepare_sweep_folder
    folder = prepare_sweep_folder(sw.folder, kind=sw.kind)
    lock = lock_folder(folder)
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
    return folder, base_yaml, infos, lock


def _plan(infos: list[MemberInfo], folder: Path, base_yaml: Path, render: bool):
    """(to run: specs, already complete: records, blocked by a folder: records)."""
    from ...io.runfolder import in_use

    todo, skipped, conflicts = [], [], []
    for info in infos:
        m = info.member
        expected = info.cfg.to_dict() if info.cfg is not None else None
        owner = in_use(m.run_dir)
        if owner is not None:
            conflicts.append(running_elsewhere(m.name, owner))
            continue
        state, why = member_state(m.run_dir, expected)
        if state == "conflict":
            conflicts.append({"name": m.name, "status": "failed", "error": why,
                              "returncode": None, "wall_s": 0.0, "blocked": True})
            continue
        if state == "done":
            rec = _read_json(folder / "logs" / f"{m.name}.json")
            summary = _read_json(m.run_dir / "summary.json") or {}
            if not isinstance(rec, dict) or rec.get("status") != summary.get("status"):
                rec = {"name": m.name, "status": summary.get("status"), "error": "",
                       "returncode": 0,
                       "wall_s": round(float(summary.get("wall_s", 0.0))
                                       + float(summary.get("startup_s", 0.0)), 3)}
            # complete: its outputs are its result (the table reads them)
            skipped.append(dict(rec, summary_written=True))
            continue
        member_render = bool(render)
        if state == "resume":
            # a resumed member renders as its first session did (else its video would
            # hold one session only, and the run refuses): --render is for new members
            member_render, lost = _resume_renders(m.run_dir)
            if lost:
                why += f"; without frames ({lost})"
            elif member_render != bool(render):
                why += f"; {'with' if member_render else 'without'} frames, as it began"
        todo.append({"name": m.name, "run_dir": str(m.run_dir), "base_yaml": str(base_yaml),
                     "set_args": m.set_args(), "mode": state, "render": member_render,
                     "threads": None, "log": str(folder / "logs" / f"{m.name}.log"),
                     "record": str(folder / "logs" / f"{m.name}.json"), "why": why,
                     "expected": expected})
    return todo, skipped, conflicts


def _resume_renders(run_dir: Path) -> tuple[bool, str]:
    """(frames on, why not) for the resume of a member: as its newest checkpoint says
    (``rendered``; an earlier release's: frame 0 on disk), and off when its frames can
    no longer make the video (the run's own rule: runner._check_render_matches)."""
    from ...io import checkpoint
    from ...io.video import frame_path, frames_problem, rendered

    try:
        found = checkpoint.latest(run_dir)
    except output.DataError:
        found = None
    if not found:   # (the run refuses such a resume itself, whatever the flag)
        return frame_path(run_dir, 0).exists(), ""
    state = found[1]
    if not rendered(run_dir, state):
        return False, ""
    problem = frames_problem(run_dir, state["frame_index"])
    return problem is None, problem or ""


def _reporter(sw: Sweep, infos: list[MemberInfo], log):
    """on_done(record, note): the progress line ``[k/N] name status wall`` and the table."""
    by_name = {i.member.name: i for i in infos}
    total, done_count = len(infos), [0]
    w_name = max(len(i.member.name) for i in infos)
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
    return report


def _run_engine(todo, engine, workers, scheduler, report, log) -> None:
    """Run ``todo`` with the signal handlers of the engine in place."""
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


def execute(sw: Sweep, engine: str = "local", workers: int | None = None,
            scheduler: str | None = None, render: bool = False,
            threads_per_run: int | None = None, log=None) -> int:
    """Run the missing members of ``sw``; write sweep.csv and sweep.png.

    Exit code: 0 if every member completed (or stopped at the wall), 1 if any failed,
    diverged or was interrupted, 130/143 if the sweep itself was interrupted."""
    log = log or _print
    _check_options(engine, workers, scheduler, threads_per_run)
    folder, base_yaml, infos, lock = _prepare(sw)
    with lock:
        return _execute(sw, engine, workers, scheduler, render, threads_per_run, log,
                        folder, base_yaml, infos)


def _execute(sw, engine, workers, scheduler, render, threads_per_run, log, folder,
             base_yaml, infos) -> int:
    todo, skipped, conflicts = _plan(infos, folder, base_yaml, render)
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
    total = len(infos)
    log(f"sweep {sw.name}: {total} member(s), {len(skipped)} already complete{blocked}, "
        f"{len(todo)} to run; engine {engine}, {where}; folder {folder}", flush=True)
    report = _reporter(sw, infos, log)
    for rec in skipped:
        report(rec, "  (skipped: already complete)")
    for rec in conflicts:
        report(rec, "  (not run)")
    _run_engine(todo, engine, workers, scheduler, report, log)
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
