"""Gerris (the grid VOF solver, gerris2D) as a peer of rti-taichi for benchmarks/bench.py.

Issue 16: ``python benchmarks/bench.py --peer gerris`` runs the same benchmark (seed
paper's RTI, Re 420, ratio 1.8, box 1x2, to t* = 5) in Gerris after the rti-taichi runs,
one process after the other, and compares wall times and spike tips.

The input (benchmarks/peers/gerris/V_L6.gfs) writes ``spike.dat`` in its working folder
with OutputScalarStats of v = (T > 0.5 ? y + 0.5 : 10): no header, a line per 0.01 t,
``(T... time: <t> min: <min> avg: <avg> | <stddev> max: <max>`` (the name is the
expression cut short; Gerris 1.3.2).  The min (the 5th whitespace field) is the lowest centre of a heavy cell, already shifted from the
Gerris boxes (y in [-0.5, 1.5]) to the project's coordinates (m above the bottom wall;
H = 1, g = 1, so t = t*).  A min of 10 (the sentinel) means no heavy cell.

Only the standard library: bench.py does not import rti_taichi.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

EXE = "gerris2D"
INSTALL_HINT = "apt-get install -y gerris openmpi-bin"
DEFAULT_INPUT = Path(__file__).resolve().parent / "peers" / "gerris" / "V_L6.gfs"
SPIKE_FILE = "spike.dat"
NO_HEAVY = 10.0            # the input's value of v where T <= 0.5
TIP_TIMES = (1.0, 2.0, 3.0, 4.0)


def find_gerris(exe: str = EXE) -> str | None:
    """Path of the Gerris executable, or None after one line saying how to install it."""
    path = shutil.which(exe)
    if path is None:
        print(f"{exe} not found: {INSTALL_HINT} (skipping the Gerris peer)")
    return path


def gerris_version(exe: str) -> str:
    """First line of ``gerris2D -V`` (it prints to stderr), e.g. 'gerris: using 2D libgfs
    version 1.3.2 (131206-155120)'; '' if it cannot be read."""
    try:
        res = subprocess.run([exe, "-V"], capture_output=True, text=True, timeout=60,
                             env=_env())
    except (OSError, subprocess.SubprocessError):
        return ""
    lines = (res.stderr + res.stdout).strip().splitlines()
    return lines[0].strip() if lines else ""


def parse_spike(path) -> list[tuple[float, float]]:
    """(t, lowest heavy cell centre y) of each line of a Gerris spike.dat, in file order.

    y is NaN where no cell is heavy (the sentinel 10).  Lines beginning with '#' and blank
    lines are skipped; a line without 'time:' and 'min:' fields raises ValueError."""
    rows = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        f = s.split()
        try:
            t = float(f[f.index("time:") + 1])
            y = float(f[f.index("min:") + 1])
        except (ValueError, IndexError):
            raise ValueError(f"{path}:{n}: not an OutputScalarStats line: {s[:80]!r}") from None
        rows.append((t, math.nan if y >= NO_HEAVY else y))
    return rows


def tips_at(series, times=TIP_TIMES) -> dict[str, float | None]:
    """Linear interpolation of a (t, y) series at each of ``times`` ({'1': y, ...});
    None outside the series or next to a NaN."""
    pts = sorted((float(t), float(y)) for t, y in series)
    out = {}
    for T in times:
        val = None
        for (t0, y0), (t1, y1) in zip(pts, pts[1:] + pts[-1:]):
            if abs(t0 - T) <= 1e-9:
                val = y0
                break
            if t0 < T < t1:
                val = y0 + (y1 - y0) * (T - t0) / (t1 - t0)
                break
        out[f"{T:g}"] = None if val is None or math.isnan(val) else round(val, 5)
    return out


def max_tip_difference(a: dict, b: dict) -> tuple[float | None, str | None]:
    """Largest |a - b| over the common t* keys with values in both, and its t*."""
    diffs = [(abs(a[k] - b[k]), k) for k in a if a.get(k) is not None and b.get(k) is not None]
    if not diffs:
        return None, None
    d, k = max(diffs)
    return round(d, 5), k


def parse_log(text: str) -> dict:
    """Steps and cells from Gerris's stderr: the OutputTiming summary ('Timing summary: N
    timesteps ...', then 'domain size:' with min/avg/max cells) and the last OutputTime
    line ('step: N t: T dt: DT').  Missing items are absent."""
    out: dict = {}
    m = re.search(r"Timing summary:\s*(\d+) timesteps\s+([\d.eE+-]+) node\.timestep/s", text)
    if m:
        out["steps"] = int(m.group(1))
        out["cell_steps_per_s"] = float(m.group(2))
    m = re.search(r"timestep:\s*\n\s*min:\s*([\d.eE+-]+)\s+avg:\s*([\d.eE+-]+)", text)
    if m and "steps" in out:   # seconds of user CPU per time step (Gerris's clock)
        out["timestep_cpu_s"] = round(float(m.group(2)) * out["steps"], 2)
    m = re.search(r"domain size:\s*\n\s*min:\s*([\d.eE+-]+)\s+avg:\s*([\d.eE+-]+)"
                  r"\s*\|\s*[\d.eE+-]+\s+max:\s*([\d.eE+-]+)", text)
    if m:
        out["cells_min"], out["cells_mean"], out["cells_max"] = (int(float(g)) for g in m.groups())
    steps = re.findall(r"step:\s*(\d+)\s+t:\s*([\d.eE+-]+)\s+dt:\s*([\d.eE+-]+)", text)
    if steps:
        out["last_output_step"] = int(steps[-1][0])
        out["last_output_t"] = float(steps[-1][1])
    return out


def set_end_time(text: str, t_end: float) -> str:
    """The input with ``Time { end = ... }`` set to t_end (ValueError if there is none)."""
    new, n = re.subn(r"(Time\s*\{[^}]*?\bend\s*=\s*)[^\s}]+", rf"\g<1>{t_end:g}", text, count=1)
    if n == 0:
        raise ValueError("no 'Time { end = ... }' in the Gerris input")
    return new


def _env() -> dict:
    env = dict(os.environ)
    # gerris2D is built with Open MPI, which refuses to start as root unless told it may
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return env


def run_gerris(exe: str, gfs=DEFAULT_INPUT, t_end: float | None = None) -> dict:
    """Run ``gerris2D <input>`` serially in a temporary working folder; time the whole
    process.  Returns a dict (wall_process_s, user/sys CPU, peak RSS of that process, load
    average before and after, steps and cells from its log, the spike tips at t* = 1..4,
    status).  t_end, if given, replaces the input's end time."""
    gfs = Path(gfs)
    text = gfs.read_text()
    if t_end is not None:
        text = set_end_time(text, t_end)
    with tempfile.TemporaryDirectory(prefix="gerris_peer_") as tmp:
        work = Path(tmp)
        (work / gfs.name).write_text(text)
        load_before = os.getloadavg()
        with open(work / "stdout.txt", "w") as out, open(work / "stderr.txt", "w") as err:
            t0 = time.perf_counter()
            try:
                proc = subprocess.Popen([exe, gfs.name], cwd=work, stdout=out, stderr=err,
                                        env=_env())
            except OSError as exc:
                return {"solver": "gerris", "executable": exe, "version": "",
                        "input": str(gfs), "status": "failed",
                        "error": f"cannot start {exe}: {exc}"}
            # wait4: the rusage of this one process (RUSAGE_CHILDREN's peak RSS would be
            # the largest of all children so far, the rti-taichi runs included)
            _, status, ru = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        load_after = os.getloadavg()
        log = (work / "stderr.txt").read_text(errors="replace")
        result = {
            "solver": "gerris", "executable": exe, "version": gerris_version(exe),
            "input": str(gfs), "t_end": t_end, "command": f"{Path(exe).name} {gfs.name}",
            "wall_process_s": round(wall, 2),
            "cpu_s": round(ru.ru_utime + ru.ru_stime, 2),
            "peak_rss_mb": round(ru.ru_maxrss / 1024, 1),
            "load_before": [round(v, 2) for v in load_before],
            "load_after": [round(v, 2) for v in load_after],
            "returncode": proc.returncode,
            **parse_log(log),
        }
        spike = work / SPIKE_FILE
        if proc.returncode != 0 or not spike.is_file():
            tail = " | ".join(log.strip().splitlines()[-3:])
            result["status"] = "failed"
            result["error"] = (f"exit {proc.returncode}" if proc.returncode else
                               f"no {SPIKE_FILE}") + (f": {tail}" if tail else "")
            return result
        series = parse_spike(spike)
        result["spike_rows"] = len(series)
        result["t_last"] = series[-1][0] if series else None
        result["spike_tip_y"] = tips_at(series)
        result["status"] = "ok"
    return result
