"""Validation studies: ``rti-taichi study convergence | density-ratio | bond | he1999``.

Each study is a small set of runs (its *members*) executed by the sweep machinery
(:func:`rti_taichi.app.sweep.execute`: one ``rti-taichi run`` process per member, a local pool
of ``--workers`` processes, default 1, since each run already uses several Taichi
threads; members already complete are skipped on a re-run, interrupted ones resumed),
then post-processed into the study folder (default ``renders/studies/<study>/``)::

    report.md          parameter table, member table (status, wall time), the figures
                       (relative links), measured numbers next to theory
    study.json         every number of report.md, machine-readable
    *.png, *.csv       the study's figures and tables (below)
    <member>/          one ordinary run folder per member (config.yaml, diagnostics.csv,
                       snapshots/, interface_t<T>.csv, ...)
    logs/, sweep.csv, sweep.png, sweep.yaml, base.yaml   (from the sweep machinery)

convergence   the seed paper's benchmark (the embedded default: Re 420, rho2/rho1 = 1.8,
              mu2/mu1 = 1.8, y = 1 - 0.15 sin 2 pi x) at several resolutions (members
              ``nx=<N>``), with the initial interface on the conforming layout
              (``case.layout: columns``, see ``cases.column_layout``; ``--set
              case.layout=lattice`` for the paper's colour swap on the lattice).  ``interfaces.png``: the 0.5 contours of the smoothed colour
              at the last time overlaid (the paper's Fig. 1, t* = 5); ``tips.png``: tip
              positions against t*; ``tips.csv``: y_spike / y_bubble at each report time
              per resolution, from the particles (diagnostics.csv: lowest heavy / highest
              light particle) and from the interface (min / max y of the contour);
              ``differences.csv``: |y(N_k+1) - y(N_k)| per time and the maximum over
              t* <= 4.  The convergence statement uses the *interface* tips (they vary
              continuously; the particle tips jump by about dx).
density-ratio the paper's section V (Figs. 3-5): ``configs/rti_bo100_r<R>.yaml`` (Re 300,
              Bo 100, equal kinematic viscosity, cos mode of amplitude 0.05 H) for each
              ratio R (members ``density_ratio=<R>``; a ratio without a case file is the
              r2 file with case.density_ratio set).  ``stages.png``: the montage (one
              column per ratio, rows: the three stages, instants chosen by
              :func:`stage_times`); ``growth.png``: mode amplitude against t*, and the
              growth rate (analysis.fit_growth) against the Atwood number with the
              viscous and inviscid linear theory; ``spike_pressure.png``: the spike-tip
              pressure of the last saved state against the ratio; ``results.csv``.
bond          rho2/rho1 = 2 (``configs/rti_bo100_r2.yaml``) at several Bond numbers
              (``inf``: no surface tension), optionally a smaller perturbation
              (``--amplitude``).  ``amplitude.png``: mode amplitude against t* with the
              linear-theory curves; ``growth_vs_bond.png``: measured growth rate against
              Bo with the theory n(Bo) and the cut-off Bo_c = (2 pi)^2; ``results.csv``.
he1999        He, Chen & Zhang (1999) (``configs/rti_he1999.yaml``: At 0.5, Re 256,
              periodic sides): bubble and spike tips against the reference table
              ``rti_taichi/data/he1999.csv``; ``he1999.png``, ``tips.csv``.
"""
from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from ..analysis import interface

from ..io import output
from ..config import Config, ConfigError, load_config

STUDIES = ("convergence", "density-ratio", "bond", "he1999")
DEFAULT_ROOT = Path("renders") / "studies"
TIP_PARTICLES = 5          # spike-tip pressure: mean over this many lowest heavy particles
STAGE_AMPLITUDE = 2.0      # stage 1: the mode amplitude first reaches this multiple of a0
STAGE_DEPTH = 0.5          # stage 2: the spike tip has covered this fraction of the way
#                            from the initial mean interface to the bottom wall


class StudyError(ConfigError):
    """A user error on the study command line (one line, exit code 2)."""

    def __init__(self, message: str):
        super().__init__("", message)


# ============================================================ configuration helpers
def config_path(name: str) -> Path:
    """A packaged case file (:mod:`rti_taichi.config.packaged`): nothing depends on the
    working folder."""
    from ..config import packaged
    try:
        return packaged.path(name)
    except KeyError:
        raise StudyError(f"no packaged case {name!r} (rti-taichi cases lists them)") from None


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _differences(base: dict, other: dict) -> dict:
    """Dotted keys (and the values of ``other``) where two config mappings differ."""
    fb, fo = _flatten(base), _flatten(other)
    return {k: v for k, v in fo.items()
            if k not in ("name", "output.dir") and fb.get(k, object()) != v}


def _yaml_list(values: Sequence[float]) -> str:
    return json.dumps([float(v) for v in values])


def whole_times(t_end: float, extra_end: bool = True) -> list[float]:
    """t* = 1, 2, ... up to t_end, and t_end itself (so a short run has one time)."""
    ts = [float(k) for k in range(1, int(math.floor(t_end + 1e-9)) + 1)]
    if extra_end and (not ts or t_end - ts[-1] > 1e-9):
        ts.append(float(t_end))
    return ts


def parse_floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise StudyError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise StudyError(f"{what}: give at least one value")
    return vals


# ============================================================ running the members
@dataclass
class StudyRun:
    kind: str
    folder: Path
    base_cfg: Config
    sweep: object                       # rti_taichi.app.sweep.Sweep
    configs: dict                       # member name -> Config
    sources: dict = field(default_factory=dict)   # member name -> where its config is from
    returncode: int = 0
    wall_s: float = 0.0

    @property
    def members(self):
        return self.sweep.members


def build(kind: str, folder, base_path, base_overrides: list[str],
          members: list[tuple[str, dict]], sources: dict | None = None) -> StudyRun:
    """The study as a :class:`rti_taichi.app.sweep.Sweep` (validated: a bad value is a
    StudyError before anything runs)."""
    from .sweep import Member, Sweep

    folder = Path(folder).absolute()
    try:
        base_cfg = load_config(base_path, overrides=base_overrides)
    except ConfigError as exc:
        raise StudyError(f"study {kind}: {exc}") from None
    base = base_cfg.to_dict()
    base["output"]["dir"] = None
    keys: list[str] = []
    mems = []
    for name, ov in members:
        for k in ov:
            if k not in keys:
                keys.append(k)
        mems.append(Member(name=name, overrides=dict(ov), run_dir=folder / name))
    text = yaml.safe_dump({"study": kind, "base_config": str(base_path) if base_path else
                           "(embedded default)", "base_overrides": list(base_overrides),
                           "members": {n: ov for n, ov in members}}, sort_keys=False)
    sw = Sweep(path=folder / "study.yaml", name=f"study-{kind}", folder=folder, base=base,
               keys=keys, members=mems, text=text)
    configs = {}
    for m in mems:
        try:
            configs[m.name] = sw.member_config(m)
        except ConfigError as exc:
            raise StudyError(f"study {kind}: member {m.name}: {exc}") from None
    return StudyRun(kind=kind, folder=folder, base_cfg=base_cfg, sweep=sw, configs=configs,
                    sources=sources or {})


def _threads(threads: int | None) -> int | None:
    if threads:
        return int(threads)
    from ..sph.runtime import threads_from_env
    return threads_from_env()


def run_members(st: StudyRun, workers: int = 1, threads: int | None = None,
                render: bool = False, log=print) -> int:
    from .sweep import execute

    t0 = time.perf_counter()
    code = execute(st.sweep, engine="local", workers=max(1, int(workers)), render=render,
                   threads_per_run=_threads(threads),
                   log=lambda msg, flush=True: log(msg))
    st.returncode = code
    st.wall_s = time.perf_counter() - t0
    return code


def dry_run(st: StudyRun, log=print) -> int:
    from .sweep import member_state

    for m in st.members:
        state, why = member_state(m.run_dir, st.configs[m.name].to_dict())
        log(f"{m.name:<24s} {state:<8s} {m.run_dir}  ({st.sources.get(m.name, '')})")
    log(f"{len(st.members)} member(s); study folder {st.folder}")
    return 0


# ============================================================ reading a member
@dataclass
class MemberData:
    name: str
    run_dir: Path
    cfg: Config
    rows: list
    summary: dict
    wall_s: float

    @property
    def status(self) -> str:
        return self.summary.get("status", "missing") if self.summary else "missing"

    def column(self, key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in self.rows]) if self.rows else np.zeros(0)

    def row_at(self, t: float) -> dict | None:
        for r in self.rows:
            if abs(float(r["t_star"]) - t) < 1e-6:
                return r
        return None


def _read_json(path) -> dict:
    """A JSON record (summary.json, logs/NAME.json), or {} if absent or unreadable (a
    member without a summary has the status "missing")."""
    try:
        data = json.loads(output.read_text(path, "JSON record"))
        return data if isinstance(data, dict) else {}
    except ValueError:          # (output.DataError is one)
        return {}


def member_data(st: StudyRun, m) -> MemberData:
    """The member's outputs; a folder holding a run of another configuration (the study
    was re-run with other options: the sweep machinery leaves it alone) gives none."""
    from .sweep import member_state

    rd = m.run_dir
    state, why = member_state(rd, st.configs[m.name].to_dict())
    if state == "conflict":
        return MemberData(m.name, rd, st.configs[m.name], [],
                          {"status": "conflict", "reason": why}, math.nan)
    rows = (output.read_csv(rd / "diagnostics.csv", required=("t_star",))
            if (rd / "diagnostics.csv").is_file() else [])      # DataError if damaged
    summary = _read_json(rd / "summary.json")
    rec = _read_json(st.folder / "logs" / f"{m.name}.json")
    wall = rec.get("wall_s")
    if not isinstance(wall, (int, float)):
        wall = float(summary.get("wall_s", math.nan)) + float(summary.get("startup_s", 0.0))
    return MemberData(m.name, rd, st.configs[m.name], rows, summary, float(wall))


def particle_tips(md: MemberData, t: float) -> tuple[float, float]:
    """(y_spike, y_bubble) of the particles at t*: the diagnostics row, else the snapshot."""
    r = md.row_at(t)
    if r is not None:
        return float(r["y_spike"]), float(r["y_bubble"])
    snap = md.run_dir / "snapshots" / f"snapshot_t{t:g}.npz"
    if snap.is_file():
        from ..isph.diagnostics import tips
        z = output.load_npz(snap, keys=("y", "phase"), what="snapshot")
        return tips(z["y"], z["phase"])
    return math.nan, math.nan


def interface_at(md: MemberData, t: float):
    return interface.load_or_extract(md.run_dir, t, md.cfg)


def crossings_at_x(lines, x0: float) -> np.ndarray:
    """y where the polylines cross the vertical line x = x0 (linear interpolation)."""
    ys = []
    for seg in lines or []:
        xa, xb, ya, yb = seg[:-1, 0], seg[1:, 0], seg[:-1, 1], seg[1:, 1]
        cross = ((xa - x0) * (xb - x0) <= 0) & (xa != xb)
        s = (x0 - xa[cross]) / (xb[cross] - xa[cross])
        ys.append(ya[cross] + s * (yb[cross] - ya[cross]))
        on = (xa == x0) & (xb == x0)
        ys.append(ya[on])
        ys.append(yb[on])
    return np.concatenate(ys) if ys else np.zeros(0)


def tip_abscissae(cfg: Config) -> tuple[float, float]:
    """x of the spike (lowest initial interface) and of the bubble (highest)."""
    from ..isph.cases import interface_height

    xs = np.linspace(0.0, cfg.case.width, 2001)
    yi = interface_height(cfg, xs)
    return float(xs[np.argmin(yi)]), float(xs[np.argmax(yi)])


def growth(md: MemberData) -> dict:
    """Measured (analysis.fit_growth on mode_amplitude) and theory growth rates, 1/s and
    per unit t* (``*_star``)."""
    from ..analysis.growth import compare_with_initial_value, fit_growth, theory_rates

    c = md.cfg
    unit = c.derived().time_unit
    k = 2.0 * math.pi * c.case.interface.mode / c.case.width
    th = theory_rates(c)
    fit = {"n": math.nan, "points": 0, "a0": math.nan, "t_window": [math.nan, math.nan]}
    if len(md.rows) >= 2:
        try:
            fit = fit_growth(md.column("t"), md.column("mode_amplitude"), k)
        except (RuntimeError, ValueError) as exc:  # curve_fit gave up
            fit = dict(fit, error=str(exc))
    iv = {"ratio": math.nan}
    if fit.get("points", 0) >= 5 and th["viscous"] > 0:
        try:
            iv = compare_with_initial_value(c, md.column("t"), md.column("mode_amplitude"),
                                            fit, k)
        except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
            iv = {"ratio": math.nan, "error": str(exc)}
    return {"n": fit["n"], "n_star": fit["n"] * unit, "viscous": th["viscous"],
            "ratio_to_initial_value": iv["ratio"],
            "inviscid": th["inviscid"], "viscous_star": th["viscous"] * unit,
            "inviscid_star": th["inviscid"] * unit, "points": fit.get("points", 0),
            "a0": fit.get("a0", math.nan),
            "t_window_star": [w / unit for w in fit.get("t_window", [math.nan, math.nan])],
            "ratio_to_viscous": (fit["n"] / th["viscous"]) if th["viscous"] > 0 else math.nan}


IV_NOTE = ("'measured / exact from rest': the same fit, on the same rows, of the exact "
           "linear solution started from rest (`theory.interface_amplitude`; no-slip top and "
           "bottom; with side walls the free-slip box's eigenmodes, of which a cosine is one): "
           "a cosh fit of the first e-folds reads 5-8 % above the normal-mode rate even on "
           "that exact curve. The walls' no-slip layers, which slow the mode, are what the "
           "reference leaves out.")


# ============================================================ report helpers
def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "n/a" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return f"{v:.{digits}g}"
    return str(v)


def md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(v) for v in r) + " |")
    return "\n".join(lines)


def parameter_table(cfg: Config, varied: str) -> str:
    c, d, s = cfg.case, cfg.derived(), cfg.solver
    itf = c.interface
    shape = (f"y = {itf.mean:g} - {itf.amplitude:g} sin(2 pi {itf.mode} x/H)" if itf.shape == "sin"
             else f"y = {itf.mean:g} + {itf.amplitude:g} cos(2 pi {itf.mode} x/H)")
    rows = [
        ["box", f"{c.width:g} m x {c.height:g} m, sides {c.sides}, no-slip bottom/top"],
        ["gravity g", f"{c.gravity:g} m/s^2"],
        ["rho_light, rho2/rho1", f"{c.rho_light:g} kg/m^3, {c.density_ratio:g}"],
        ["mu2/mu1", "equal kinematic viscosity" if c.viscosity_ratio is None
         else f"{c.viscosity_ratio:g}"],
        ["Re = rho2 sqrt(g H^3)/mu2", f"{c.reynolds:g}"],
        ["Bo = (rho2 - rho1) g H^2/sigma", "inf (no tension)" if d.sigma == 0 else f"{c.bond:g}"
         if c.bond is not None else f"sigma = {d.sigma:g} N/m"],
        ["initial interface", shape + f", particle layout {c.layout}"],
        ["resolution", (f"nx = {d.nx} ({d.nx} x {d.ny}, {d.n_particles} particles)"
                        if "resolution.nx" not in varied else "per member (below)")
         + f", h/dx = {s.h_over_dx:g}"],
        ["time", f"t_end = {cfg.time.t_end:g} t* (t* = t sqrt(g/H)), stop at the wall: "
                 f"{'yes' if s.stop_at_wall else 'no'}"],
        ["solver", f"cfl {s.cfl:g}, viscous_coeff {s.viscous_coeff:g}, shifting {s.shifting:g}, "
                   f"density_relaxation {s.density_relaxation:g}, ppe_tol {s.ppe_tol:g}, "
                   f"viscous form {s.viscous_form}, stress {s.viscous_stress}"],
    ]
    return (md_table(["parameter", "value (base configuration)"], rows)
            + f"\n\nVaried per member: {varied}.")


def member_table(st: StudyRun, data: list[MemberData]) -> str:
    rows = []
    for md in data:
        d = md.cfg.derived()
        rows.append([md.name, st.sources.get(md.name, ""), f"{d.nx} x {d.ny}", d.n_particles,
                     md.status, md.summary.get("t_star_end", math.nan),
                     md.summary.get("steps", ""), md.wall_s])
    return md_table(["member", "configuration", "particles", "N", "status", "t* end",
                     "steps", "wall time (s)"], rows)


def _wall_line(st: StudyRun, data: list[MemberData]) -> str:
    total = sum(md.wall_s for md in data if math.isfinite(md.wall_s))
    return (f"Wall time: {total:.1f} s summed over the members' run processes; this "
            f"invocation {st.wall_s:.1f} s (members already complete were skipped).")


def write_report(st: StudyRun, title: str, sections: list[str], numbers: dict) -> Path:
    text = f"# {title}\n\n" + "\n\n".join(s.strip() for s in sections if s) + "\n"
    output.write_text(st.folder / "report.md", text)
    output.write_json(st.folder / "study.json", numbers)
    return st.folder / "report.md"


def _savefig(fig, path: Path) -> Path:
    """The figure as PNG at ``path`` (atomic, recorded as this program's)."""
    return output.save_figure(fig, path, format="png")


def _figure(*args, **kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def _colors(n: int):
    import matplotlib
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(0.85 * j / max(1, n - 1)) for j in range(n)]


def _status_note(data: list[MemberData]) -> str:
    def why(md):
        return f": {md.summary['reason']}" if md.status == "conflict" else ""
    bad = [f"{md.name} ({md.status}{why(md)})" for md in data
           if md.status not in ("completed", "stopped_at_wall")]
    return ("**Incomplete members:** " + ", ".join(bad) + " -- their numbers are partial "
            "or missing; see logs/.") if bad else ""


# ============================================================ convergence
def convergence(resolutions: Sequence[int] = (60, 100, 200), out=None, t_end: float | None = None,
                times: Sequence[float] | None = None, workers: int = 1,
                threads: int | None = None, render: bool = False, sets: Sequence[str] = (),
                dry: bool = False, log=print) -> int:
    res = sorted({int(n) for n in resolutions})
    if len(res) < 2:
        raise StudyError("--resolutions: give at least two different resolutions")
    folder = Path(out) if out else DEFAULT_ROOT / "convergence"
    # The initial interface on the conforming layout (case.layout = columns): on the
    # plain lattice the colour swap places the interface anywhere within dx/2 of the
    # curve, depending on how the rows fall against the crest and the trough -- an O(dx)
    # error of the initial data that is not monotone in dx (at 150 x 300 a row sits on
    # the crest) and that the instability amplifies.  Measured, 60/100/150/200, largest
    # tip change over t* <= 4: lattice 0.011, 0.026, 0.016; columns 0.020, 0.0083, 0.0033
    # (div(mu grad v) release); columns, full viscous stress: 0.021, 0.012, 0.0025.
    # `--set case.layout=lattice` reproduces the paper's colour swap.
    ov = ([] if any(x.split("=", 1)[0].strip() == "case.layout" for x in sets)
          else ["case.layout=columns"])
    ov += list(sets) + ([f"time.t_end={t_end!r}"] if t_end is not None else [])
    try:
        t_end_eff = load_config(overrides=ov).time.t_end
    except ConfigError as exc:
        raise StudyError(f"study convergence: {exc}") from None
    times = sorted(set(float(t) for t in times)) if times else whole_times(t_end_eff)
    if any(t <= 0 or t > t_end_eff + 1e-9 for t in times):
        raise StudyError(f"--times must lie in (0, t_end = {t_end_eff:g}], got {times}")
    ov.append(f"output.snapshot_times={_yaml_list(times)}")
    st = build("convergence", folder, None, ov, [(f"nx={n}", {"resolution.nx": n}) for n in res],
               sources={f"nx={n}": f"embedded default, resolution.nx={n}" for n in res})
    if dry:
        return dry_run(st, log)
    code = run_members(st, workers, threads, render, log)
    report_convergence(st, times, log)
    return code


def _order(diffs: list[float], hs: list[float]) -> float:
    """Observed order p from three resolutions: |y1-y2| / |y2-y3| = (h1^p - h2^p)/(h2^p - h3^p)."""
    from scipy.optimize import brentq

    e12, e23 = diffs
    h1, h2, h3 = hs
    if not (e12 > 0 and e23 > 0 and e12 > e23):
        return math.nan
    target = e12 / e23

    def f(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - target
    try:
        return float(brentq(f, 1e-3, 20.0))
    except ValueError:
        return math.nan


def report_convergence(st: StudyRun, times: list[float], log=print) -> Path:
    data = [member_data(st, m) for m in st.members]
    nxs = [md.cfg.resolution.nx for md in data]
    tips = {}          # (name, t) -> dict
    for md in data:
        for t in times:
            ps, pb = particle_tips(md, t)
            lines = interface_at(md, t)
            is_, ib = interface.tips(lines) if lines is not None else (math.nan, math.nan)
            tips[md.name, t] = {"y_spike_particles": ps, "y_bubble_particles": pb,
                                "y_spike_interface": is_, "y_bubble_interface": ib}
    cols = ["y_spike_particles", "y_bubble_particles", "y_spike_interface",
            "y_bubble_interface"]
    tip_rows = [{"member": md.name, "nx": md.cfg.resolution.nx, "ny": md.cfg.derived().ny,
                 "t_star": t, **tips[md.name, t]} for md in data for t in times]
    output.write_csv(st.folder / "tips.csv", ["member", "nx", "ny", "t_star"] + cols, tip_rows)

    # differences between successive resolutions
    early = [t for t in times if t <= 4.0 + 1e-9] or times
    diff_rows, pair_max = [], []
    for a, b in zip(data, data[1:]):
        per_t = []
        for t in times:
            row = {"pair": f"{a.cfg.resolution.nx}->{b.cfg.resolution.nx}", "t_star": t}
            for c in cols:
                row["d_" + c] = abs(tips[b.name, t][c] - tips[a.name, t][c])
            per_t.append(row)
        mx = {"pair": per_t[0]["pair"], "t_star": f"max t*<={max(early):g}"}
        for c in cols:
            vals = [r["d_" + c] for r in per_t if r["t_star"] in early]
            vals = [v for v in vals if math.isfinite(v)]
            mx["d_" + c] = max(vals) if vals else math.nan
        diff_rows += per_t + [mx]
        pair_max.append(mx)
    output.write_csv(st.folder / "differences.csv", ["pair", "t_star"] + ["d_" + c for c in cols],
                     diff_rows)

    # the convergence claim: interface tips, max over the early times
    claim_vals = [max(m["d_y_spike_interface"], m["d_y_bubble_interface"]) for m in pair_max]
    decreasing = all(b < a for a, b in zip(claim_vals, claim_vals[1:])) if len(claim_vals) > 1 \
        else None
    order = math.nan
    if len(data) >= 3 and len(claim_vals) >= 2:
        hs = [1.0 / nx for nx in nxs[-3:]]
        order = _order(claim_vals[-2:], hs)

    t_over = times[-1]
    fig_over = _plot_overlay(st, data, t_over)
    fig_tips = _plot_tips(st, data, times, tips)

    # report
    base = st.base_cfg
    sec = [f"Study folder `{st.folder}`; the seed paper's benchmark (section IV, Fig. 1) "
           f"at {', '.join(f'{n} x {2 * n}' for n in nxs)} particles (paper: 60 x 120, "
           f"100 x 200, 200 x 400).",
           _status_note(data),
           "## Parameters\n\n" + parameter_table(base, "resolution.nx = " +
                                                 ", ".join(map(str, nxs))),
           "## Members\n\n" + member_table(st, data) + "\n\n" + _wall_line(st, data),
           f"## Interfaces at t* = {t_over:g} (as the paper's Fig. 1)\n\n"
           f"![interfaces]({fig_over.name})\n\nThe 0.5 level of the smoothed colour "
           f"(`rti_taichi/interface.py`: Shepard interpolation of the colour onto a grid of "
           f"spacing dx/2, quintic kernel, wall mirrors; contour by contourpy), from each "
           f"member's `interface_t{t_over:g}.csv`.",
           f"## Tip positions\n\n![tips]({fig_tips.name})\n\n"
           "Two measures of the tips (y in m above the bottom wall; H = 1 m): *particles* -- "
           "the lowest heavy / highest light particle centre (diagnostics.csv; moves in "
           "jumps of about dx, and sits about dx/2 inside its own phase); *interface* -- "
           "the lowest / highest point of the 0.5 contour (continuous). **The convergence "
           "statement below uses the interface tips.** Table: `tips.csv`.\n\n"
           + md_table(["nx", "t*", "spike (particles)", "bubble (particles)",
                       "spike (interface)", "bubble (interface)"],
                      [[r["nx"], r["t_star"]] + [r[c] for c in cols] for r in tip_rows]),
           "## Differences between successive resolutions\n\n"
           "|y(finer) - y(coarser)| in m, per time and the maximum over t* <= "
           f"{max(early):g} (`differences.csv`).\n\n"
           + md_table(["pair", "t*", "spike (particles)", "bubble (particles)",
                       "spike (interface)", "bubble (interface)"],
                      [[r["pair"], r["t_star"]] + [r["d_" + c] for c in cols]
                       for r in diff_rows]),
           "## Convergence\n\n" + _convergence_sentence(pair_max, claim_vals, decreasing,
                                                         order, early)]
    numbers = {"study": "convergence", "resolutions": nxs, "times": times,
               "tips": tip_rows, "differences": diff_rows,
               "claim": {"measure": "interface tips (min/max y of the 0.5 contour)",
                         "max_over_t": max(early), "max_difference_per_pair": claim_vals,
                         "decreasing": decreasing, "observed_order": order},
               "members": _members_json(st, data), "wall_s": st.wall_s}
    path = write_report(st, "Convergence study (Re = 420, rho2/rho1 = 1.8)", sec, numbers)
    log(f"study convergence: wrote {path}")
    return path


def _convergence_sentence(pair_max, claim_vals, decreasing, order, early) -> str:
    parts = [f"{m['pair']}: {_fmt(v, 3)} m" for m, v in zip(pair_max, claim_vals)]
    s = (f"Largest change of an interface tip (spike or bubble) between successive "
         f"resolutions over t* = {', '.join(f'{t:g}' for t in early)}: " + "; ".join(parts) + ".")
    if decreasing is True:
        s += " The change decreases with refinement"
        s += (f" (observed order {order:.2f} from the last three resolutions)." if
              math.isfinite(order) else ".")
    elif decreasing is False:
        s += " The change does **not** decrease with refinement."
    return s


def _members_json(st: StudyRun, data: list[MemberData]) -> list[dict]:
    return [{"name": md.name, "run_dir": md.run_dir.name, "source": st.sources.get(md.name, ""),
             "status": md.status, "n_particles": md.cfg.derived().n_particles,
             "t_star_end": md.summary.get("t_star_end"), "steps": md.summary.get("steps"),
             "wall_s": md.wall_s} for md in data]


def _plot_overlay(st: StudyRun, data: list[MemberData], t: float) -> Path:
    c = st.base_cfg.case
    fig = _figure(figsize=(4.2, 7.6), dpi=130)
    ax = fig.add_subplot(111)
    for md, col in zip(data, _colors(len(data))):
        lines = interface_at(md, t)
        d = md.cfg.derived()
        label = f"{d.nx} x {d.ny}"
        if not lines:
            label += " (no data)"
            ax.plot([], [], color=col, label=label)
            continue
        for j, seg in enumerate(lines):
            ax.plot(seg[:, 0], seg[:, 1], color=col, lw=1.1, label=label if j == 0 else None)
    ax.set_xlim(0, c.width)
    ax.set_ylim(0, c.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"interface (C = 0.5) at t* = {t:g}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _savefig(fig, st.folder / "interfaces.png")


def _plot_tips(st, data, times, tips) -> Path:
    fig = _figure(figsize=(7, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    for md, col in zip(data, _colors(len(data))):
        d = md.cfg.derived()
        if md.rows:
            ts = md.column("t_star")
            ax.plot(ts, md.column("y_spike"), color=col, lw=0.8, alpha=0.7)
            ax.plot(ts, md.column("y_bubble"), color=col, lw=0.8, alpha=0.7,
                    label=f"{d.nx} x {d.ny}: particles (diagnostics)")
        ax.plot(times, [tips[md.name, t]["y_spike_interface"] for t in times], "o",
                color=col, ms=4, mfc="none")
        ax.plot(times, [tips[md.name, t]["y_bubble_interface"] for t in times], "s",
                color=col, ms=4, mfc="none", label=f"{d.nx} x {d.ny}: interface")
    ax.set_xlabel("t* = t sqrt(g/H)")
    ax.set_ylabel("tip height y (m): bubble (upper), spike (lower)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "tips.png")


# ============================================================ density ratio
def density_ratio(ratios: Sequence[float] = (2, 5, 10, 100), out=None, t_end=None, nx=None,
                  workers: int = 1, threads=None, sets: Sequence[str] = (), dry=False,
                  log=print) -> int:
    ratios = list(dict.fromkeys(float(r) for r in ratios))
    if any(r <= 1 for r in ratios):
        raise StudyError(f"--ratios: every density ratio must be > 1, got {ratios}")
    folder = Path(out) if out else DEFAULT_ROOT / "density_ratio"
    base_path = config_path("rti_bo100_r2.yaml")
    ov = _common_overrides(base_path, sets, t_end, nx)
    members, sources = [], {}
    base_dict = load_config(base_path, overrides=ov).to_dict()
    for r in ratios:
        name = f"density_ratio={r:g}"
        try:
            path = config_path(f"rti_bo100_r{r:g}.yaml")
        except StudyError:
            path = None
        if path is not None:
            try:
                other = load_config(path, overrides=ov).to_dict()
            except ConfigError as exc:
                raise StudyError(f"{path}: {exc}") from None
            diff = _differences(base_dict, other)
            diff.setdefault("case.density_ratio", other["case"]["density_ratio"])
            sources[name] = f"configs/{path.name}"
        else:
            diff = {"case.density_ratio": r}
            sources[name] = f"configs/{base_path.name} with case.density_ratio={r:g}"
        members.append((name, diff))
    st = build("density-ratio", folder, base_path, ov, members, sources)
    if dry:
        return dry_run(st, log)
    code = run_members(st, workers, threads, render=True, log=log)  # frames: the montage
    report_density_ratio(st, log)
    return code


def _common_overrides(base_path, sets, t_end, nx) -> list[str]:
    ov = list(sets)
    if t_end is not None:
        ov.append(f"time.t_end={float(t_end)!r}")
    if nx is not None:
        ov.append(f"resolution.nx={int(nx)}")
    try:
        cfg = load_config(base_path, overrides=ov)
    except ConfigError as exc:
        raise StudyError(str(exc)) from None
    ov.append(f"output.snapshot_times={_yaml_list(whole_times(cfg.time.t_end))}")
    ov.append("output.frame_height=480")
    return ov


def stage_times(md: MemberData) -> list[tuple[str, float, str]]:
    """The three instants of the montage: (label, t*, how it was chosen).

    1. exponential growth: the first saved instant where the mode amplitude reaches
       STAGE_AMPLITUDE (2) times its initial value;
    2. circular crest: the first instant where the spike tip (lowest heavy particle) has
       covered STAGE_DEPTH (half) of the way from the initial mean interface to the
       bottom wall;
    3. final shape: the last saved instant (the run stops 2 dx above the bottom wall).
    A threshold never reached (a short run) falls back to 1/3 (stage 1) or 2/3 (stage 2)
    of the run's duration."""
    if not md.rows:
        return []
    ts = md.column("t_star")
    a = md.column("mode_amplitude")
    ys = md.column("y_spike")
    t_last = float(ts[-1])
    out = []
    hit = np.nonzero(a >= STAGE_AMPLITUDE * a[0])[0] if a[0] > 0 else np.zeros(0, int)
    if len(hit) and ts[hit[0]] < t_last:
        out.append(("exponential growth", float(ts[hit[0]]),
                    f"mode amplitude {STAGE_AMPLITUDE:g} a0"))
    else:
        out.append(("exponential growth", t_last / 3.0, "1/3 of the run (threshold not reached)"))
    target = md.cfg.case.interface.mean * (1.0 - STAGE_DEPTH)
    hit = np.nonzero(ys <= target)[0]
    if len(hit) and out[0][1] < ts[hit[0]] < t_last:
        out.append(("circular crest", float(ts[hit[0]]), f"spike tip at y = {target:g} m"))
    else:
        out.append(("circular crest", 2.0 * t_last / 3.0,
                    "2/3 of the run (threshold not reached)"))
    out.append(("final shape", t_last, "last saved state"))
    return out


def last_state(md: MemberData) -> tuple[dict | None, str]:
    """Arrays (x, y, p, phase, t_star) of the latest saved state: a snapshot or frame
    data, whichever is later (a snapshot wins a tie: full precision)."""
    from .figures import framedata_files, read_state, snapshot_files, t_star_of

    cands = [(t_star_of(f), 1, f) for f in snapshot_files(md.run_dir)]
    cands += [(t_star_of(f), 0, f) for f in framedata_files(md.run_dir)]
    if not cands:
        return None, ""
    t, _, f = max(cands, key=lambda c: (round(c[0], 7), c[1]))
    z = read_state(f, keys=("x", "y", "phase"))     # (DataError naming a damaged file)
    if "p" not in z:
        return None, f.name
    arr = {k: np.asarray(z[k], np.float64) for k in ("x", "y", "p", "phase")}
    arr["t_star"] = t
    return arr, f.name


def spike_pressure(md: MemberData) -> dict:
    """Pressure at the spike tip of the last saved state: the mean over the
    TIP_PARTICLES lowest heavy particles, the lowest one's, and the initial hydrostatic
    pressure at the same height (the layers at rest, p = 0 at the top wall)."""
    arr, src = last_state(md)
    nan = {"t_star": math.nan, "p_tip": math.nan, "p_lowest": math.nan, "y_tip": math.nan,
           "p_static": math.nan, "source": src}
    if arr is None:
        return nan
    heavy = arr["phase"] > 0.5
    if not heavy.any():
        return nan
    yh, ph = arr["y"][heavy], arr["p"][heavy]
    order = np.argsort(yh)[:TIP_PARTICLES]
    c, d = md.cfg.case, md.cfg.derived()
    y_tip = float(yh[order].mean())
    ym = c.interface.mean
    if y_tip < ym:
        p_static = d.gravity * (d.rho_heavy * (c.height - ym) + d.rho_light * (ym - y_tip))
    else:
        p_static = d.gravity * d.rho_heavy * (c.height - y_tip)
    return {"t_star": float(arr["t_star"]), "p_tip": float(ph[order].mean()),
            "p_lowest": float(ph[order[0]]), "y_tip": y_tip, "p_static": p_static,
            "source": src}


def montage(st: StudyRun, data: list[MemberData], stages: dict, name="stages.png",
            image_height: int = 480) -> Path | None:
    """One column per member, one row per stage (per-column instants), from figures."""
    from .figures import RunDataError, case_title, make_renderer, stage_panel

    cols = [(md, stages[md.name]) for md in data if stages.get(md.name)]
    if not cols:
        return None
    nr = max(len(s) for _, s in cols)
    panels = []
    for md, sts in cols:
        rd = make_renderer(md.cfg, "pressure", image_height)
        col = []
        for label, t, _ in sts:
            try:
                col.append((label, stage_panel(md.run_dir, md.cfg, t, rd)))
            except RunDataError:
                col.append((label, None))
        panels.append((md, col))
    first = next((p for _, col in panels for _, p in col if p is not None), None)
    if first is None:
        return None
    ih, iw = first.image.shape[:2]
    pw = 3.0
    ph = pw * ih / iw
    nc = len(panels)
    fig = _figure(figsize=(pw * nc, (ph + 0.5) * nr), dpi=max(100, min(250, int(iw / pw))))
    axes = fig.subplots(nr, nc, squeeze=False)
    for c, (md, col) in enumerate(panels):
        for r in range(nr):
            ax = axes[r][c]
            ax.set_axis_off()
            if r >= len(col) or col[r][1] is None:
                continue
            label, p = col[r]
            ax.imshow(p.image, interpolation="none")
            ax.set_title(f"{case_title(md.cfg)}\n{label}, $t^*$ = {p.t_star:.2f}", fontsize=8)
    fig.tight_layout(pad=0.3, h_pad=0.5, w_pad=0.3)
    return _savefig(fig, st.folder / name)


def _atwood_curve(st: StudyRun, n_points: int = 60):
    """Viscous / inviscid theory n* against A, at the base's Re, Bo and viscosity rule."""
    from ..analysis.growth import theory_rates

    base = copy.deepcopy(st.sweep.base)
    A = np.linspace(0.02, 0.985, n_points)
    visc, invisc = [], []
    for a in A:
        base["case"]["density_ratio"] = float((1 + a) / (1 - a))
        cfg = load_config(data=copy.deepcopy(base))
        th = theory_rates(cfg)
        unit = cfg.derived().time_unit
        visc.append(th["viscous"] * unit)
        invisc.append(th["inviscid"] * unit)
    return A, np.array(visc), np.array(invisc)


def report_density_ratio(st: StudyRun, log=print) -> Path:
    from ..analysis.theory import atwood

    data = [member_data(st, m) for m in st.members]
    res, stages = [], {}
    for md in data:
        g = growth(md)
        sp = spike_pressure(md)
        d = md.cfg.derived()
        p_light = d.rho_light * d.gravity * md.cfg.case.width
        stages[md.name] = stage_times(md)
        res.append({"member": md.name, "density_ratio": md.cfg.case.density_ratio,
                    "atwood": atwood(d.rho_heavy, d.rho_light), "status": md.status,
                    "t_star_end": md.summary.get("t_star_end", math.nan),
                    "n_star_measured": g["n_star"], "n_star_viscous": g["viscous_star"],
                    "n_star_inviscid": g["inviscid_star"], "ratio_to_viscous":
                    g["ratio_to_viscous"], "ratio_to_initial_value":
                    g["ratio_to_initial_value"], "fit_points": g["points"],
                    "p_tip": sp["p_tip"], "p_lowest": sp["p_lowest"], "y_tip": sp["y_tip"],
                    "p_static": sp["p_static"],
                    "p_tip_over_rho1gH": sp["p_tip"] / p_light,
                    "p_static_over_rho1gH": sp["p_static"] / p_light,
                    "p_excess_over_rho2gH": (sp["p_tip"] - sp["p_static"])
                    / (d.rho_heavy * d.gravity * md.cfg.case.width),
                    "p_t_star": sp["t_star"], "p_source": sp["source"],
                    "stage_times": [t for _, t, _ in stages[md.name]]})
    cols = [k for k in res[0] if k != "stage_times"] if res else []
    output.write_csv(st.folder / "results.csv", cols, [{k: r[k] for k in cols} for r in res])
    fig_stages = montage(st, data, stages)
    fig_growth = _plot_growth_atwood(st, data, res)
    fig_p = _plot_spike_pressure(st, res)

    stage_rule = (f"Stage instants, per run: (1) *exponential growth* -- the first saved "
                  f"instant where the mode amplitude reaches {STAGE_AMPLITUDE:g} a0; (2) "
                  f"*circular crest* -- the first instant where the spike tip (lowest heavy "
                  f"particle) has covered {STAGE_DEPTH:g} of the way from the initial mean "
                  f"interface to the bottom wall; (3) *final shape* -- the last saved state "
                  f"(the run stops when the spike tip is 2 dx above the bottom wall, or at "
                  f"t_end). A threshold a run never reaches falls back to 1/3 or 2/3 of its "
                  f"duration. Frames are saved every output.every = "
                  f"{st.base_cfg.output.every:g} t*.")
    stage_rows = [[md.name] + [f"{t:.2f} ({how})" for _, t, how in stages[md.name]]
                  for md in data if stages[md.name]]
    sec = [f"Study folder `{st.folder}`; the seed paper's section V (Figs. 3-5): "
           "Re = 300, Bo = 100, equal kinematic viscosities, a single cos mode.",
           _status_note(data),
           "## Parameters\n\n" + parameter_table(st.base_cfg, "case.density_ratio = " +
                                                 ", ".join(_fmt(r["density_ratio"]) for r in res)),
           "## Members\n\n" + member_table(st, data) + "\n\n" + _wall_line(st, data),
           "## Stages (as Figs. 3-5)\n\n"
           + (f"![stages]({fig_stages.name})\n\n" if fig_stages else "(no frames)\n\n")
           + stage_rule + "\n\n" + md_table(["member", "stage 1 t*", "stage 2 t*",
                                               "stage 3 t*"], stage_rows),
           "## Growth rate against the Atwood number\n\n" + f"![growth]({fig_growth.name})\n\n"
           "Measured: `analysis.fit_growth` on diagnostics `mode_amplitude` (a0 cosh(n t) "
           "on the window from a0 to min(3 a0, 0.5/k)). Theory: Chandrasekhar's two "
           "semi-infinite viscous fluids with surface tension (`theory.py`), and inviscid "
           "with tension; n* = n sqrt(H/g). " + IV_NOTE + "\n\n"
           + md_table(["member", "A", "n* measured", "n* viscous theory", "n* inviscid theory",
                       "measured / viscous", "measured / exact from rest", "fit points"],
                      [[r["member"], r["atwood"], r["n_star_measured"], r["n_star_viscous"],
                        r["n_star_inviscid"], r["ratio_to_viscous"],
                        r["ratio_to_initial_value"], r["fit_points"]]
                       for r in res]),
           "## Spike-tip pressure\n\n" + f"![spike pressure]({fig_p.name})\n\n"
           f"p_tip: mean pressure of the {TIP_PARTICLES} lowest heavy particles in the last "
           "saved state (frame data or snapshot, see `p_source` in results.csv; p = 0 on "
           "the top wall); p_static: the initial hydrostatic pressure at the same height; "
           "the excess is scaled by rho2 g H.\n\n"
           + md_table(["member", "t*", "y_tip (m)", "p_tip (Pa)", "p_tip / (rho1 g H)",
                       "p_static (Pa)", "(p_tip - p_static) / (rho2 g H)"],
                      [[r["member"], r["p_t_star"], r["y_tip"], r["p_tip"],
                        r["p_tip_over_rho1gH"], r["p_static"], r["p_excess_over_rho2gH"]]
                       for r in res])]
    numbers = {"study": "density-ratio", "results": res, "stage_rule": stage_rule,
               "members": _members_json(st, data), "wall_s": st.wall_s}
    path = write_report(st, "Density-ratio study (Re = 300, Bo = 100)", sec, numbers)
    log(f"study density-ratio: wrote {path}")
    return path


def _plot_growth_atwood(st, data, res) -> Path:
    fig = _figure(figsize=(11, 4.2), dpi=120)
    ax1, ax2 = fig.subplots(1, 2)
    for md, col in zip(data, _colors(len(data))):
        if not md.rows:
            continue
        a = md.column("mode_amplitude")
        ax1.semilogy(md.column("t_star"), a / a[0], color=col, label=md.name)
    ax1.set_xlabel("t* = t sqrt(g/H)")
    ax1.set_ylabel("mode amplitude / a0")
    ax1.legend(fontsize=7)
    A, visc, invisc = _atwood_curve(st)
    ax2.plot(A, visc, "-", color="k", label="viscous theory")
    ax2.plot(A, invisc, ":", color="k", label="inviscid theory")
    ax2.plot([r["atwood"] for r in res], [r["n_star_measured"] for r in res], "o",
             color="C3", label="measured (fit_growth)")
    for r in res:
        ax2.annotate(f"{r['density_ratio']:g}", (r["atwood"], r["n_star_measured"]),
                     textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax2.set_xlabel("Atwood number A = (rho2 - rho1)/(rho2 + rho1)")
    ax2.set_ylabel("growth rate n* = n sqrt(H/g)")
    ax2.set_xlim(0, 1)
    c = st.base_cfg.case
    ax2.set_title(f"Re {c.reynolds:g}, Bo {'inf' if c.bond is None else f'{c.bond:g}'}",
                  fontsize=9)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "growth.png")


def _plot_spike_pressure(st, res) -> Path:
    fig = _figure(figsize=(5.5, 4), dpi=120)
    ax = fig.add_subplot(111)
    r_ = [r["density_ratio"] for r in res]
    ax.plot(r_, [r["p_tip_over_rho1gH"] for r in res], "o-", label="spike tip (last state)")
    ax.plot(r_, [r["p_static_over_rho1gH"] for r in res], "s:", mfc="none",
            label="initial hydrostatic at the same height")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("density ratio rho2/rho1")
    ax.set_ylabel("p / (rho1 g H)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "spike_pressure.png")


# ============================================================ Bond number
def _bond_value(text: str):
    t = str(text).strip().lower()
    if t in ("inf", "infinity", "none", "null"):
        return None
    try:
        v = float(t)
    except ValueError:
        raise StudyError(f"--bonds: expected numbers or inf, got {text!r}") from None
    if not v > 0:
        raise StudyError(f"--bonds: a Bond number must be > 0, got {text!r}")
    return None if math.isinf(v) else v


def bond(bonds: Sequence = (20, 50, 100, 500, "inf"), out=None, amplitude: float | None = None,
         t_end=None, nx=None, workers: int = 1, threads=None, render=False,
         sets: Sequence[str] = (), dry=False, log=print) -> int:
    vals = list(dict.fromkeys(_bond_value(b) for b in bonds))
    folder = Path(out) if out else DEFAULT_ROOT / "bond"
    base_path = config_path("rti_bo100_r2.yaml")
    sets = list(sets)
    if amplitude is not None:
        if not amplitude > 0:
            raise StudyError(f"--amplitude must be > 0, got {amplitude}")
        sets.append(f"case.interface.amplitude={float(amplitude)!r}")
    ov = _common_overrides(base_path, sets, t_end, nx)
    members = [("bond=inf" if b is None else f"bond={b:g}", {"case.bond": b}) for b in vals]
    sources = {n: f"configs/{base_path.name} with case.bond="
                  + ("null" if o["case.bond"] is None else _fmt(o["case.bond"]))
               for n, o in members}
    st = build("bond", folder, base_path, ov, members, sources)
    if dry:
        return dry_run(st, log)
    code = run_members(st, workers, threads, render, log)
    report_bond(st, log)
    return code


def _bond_curve(st: StudyRun, bo: np.ndarray):
    from ..analysis.growth import theory_rates

    base = copy.deepcopy(st.sweep.base)
    visc, invisc = [], []
    for b in bo:
        base["case"]["bond"] = None if not math.isfinite(b) else float(b)
        cfg = load_config(data=copy.deepcopy(base))
        th = theory_rates(cfg)
        unit = cfg.derived().time_unit
        visc.append(th["viscous"] * unit)
        invisc.append(th["inviscid"] * unit)
    return np.array(visc), np.array(invisc)


def report_bond(st: StudyRun, log=print) -> Path:
    from ..analysis.theory import critical_bond

    data = [member_data(st, m) for m in st.members]
    bo_c = critical_bond(st.base_cfg.case.interface.mode)
    res = []
    for md in data:
        g = growth(md)
        b = md.cfg.case.bond
        a = md.column("mode_amplitude")
        res.append({"member": md.name, "bond": math.inf if b is None else b,
                    "status": md.status, "t_star_end": md.summary.get("t_star_end", math.nan),
                    "unstable_in_theory": (b is None) or b > bo_c,
                    "n_star_measured": g["n_star"], "n_star_viscous": g["viscous_star"],
                    "n_star_inviscid": g["inviscid_star"],
                    "ratio_to_viscous": g["ratio_to_viscous"],
                    "ratio_to_initial_value": g["ratio_to_initial_value"],
                    "fit_points": g["points"],
                    "a0": float(a[0]) if len(a) else math.nan,
                    "a_end_over_a0": float(a[-1] / a[0]) if len(a) and a[0] > 0 else math.nan})
    cols = list(res[0]) if res else []
    output.write_csv(st.folder / "results.csv", cols, res)
    fig_a = _plot_bond_amplitude(st, data, res)
    fig_g = _plot_bond_growth(st, res, bo_c)
    a0 = st.base_cfg.case.interface.amplitude
    dx = st.base_cfg.derived().dx
    resolved = ""
    if a0 < dx:
        resolved = (f"**Note:** the initial amplitude {a0:g} m is smaller than the particle "
                    f"spacing dx = {dx:.4g} m: the colour swap on the lattice represents the "
                    f"cosine only roughly (or not at all below dx/2); the measured initial "
                    f"mode amplitude a0 is in the table.")
    sec = [f"Study folder `{st.folder}`; rho2/rho1 = {st.base_cfg.case.density_ratio:g}, "
           f"Re = {st.base_cfg.case.reynolds:g}, initial amplitude {a0:g} H "
           f"(k a0 = {2 * math.pi * a0 / st.base_cfg.case.width:.3f}); linear theory: "
           f"the mode grows only for Bo > Bo_c = (2 pi)^2 = {bo_c:.2f}.",
           _status_note(data), resolved,
           "## Parameters\n\n" + parameter_table(st.base_cfg, "case.bond = " + ", ".join(
               "inf (null)" if r["bond"] == math.inf else _fmt(r["bond"]) for r in res)),
           "## Members\n\n" + member_table(st, data) + "\n\n" + _wall_line(st, data),
           f"## Amplitude\n\n![amplitude]({fig_a.name})\n\nDiagnostics `mode_amplitude` "
           "(first Fourier mode of the interface) against t*; dashed: a0 cosh(n t) with "
           "the viscous theory rate (stable modes: flat line at a0).",
           f"## Growth rate against the Bond number\n\n![growth]({fig_g.name})\n\n"
           "Measured: `analysis.fit_growth` on `mode_amplitude` (a stable or decaying "
           "mode gives n close to 0). Theory n(Bo): viscous (Chandrasekhar) and "
           "inviscid, both with tension; vertical line: the cut-off Bo_c. " + IV_NOTE + "\n\n"
           + md_table(["member", "Bo", "unstable in theory", "n* measured", "n* viscous theory",
                       "n* inviscid theory", "measured / viscous", "measured / exact from rest",
                       "a0 (m)", "a(end)/a0", "t* end"],
                      [[r["member"], r["bond"], r["unstable_in_theory"], r["n_star_measured"],
                        r["n_star_viscous"], r["n_star_inviscid"], r["ratio_to_viscous"],
                        r["ratio_to_initial_value"], r["a0"], r["a_end_over_a0"],
                        r["t_star_end"]] for r in res])]
    numbers = {"study": "bond", "critical_bond": bo_c, "amplitude": a0, "results": res,
               "members": _members_json(st, data), "wall_s": st.wall_s}
    path = write_report(st, f"Bond-number study (rho2/rho1 = "
                            f"{st.base_cfg.case.density_ratio:g})", sec, numbers)
    log(f"study bond: wrote {path}")
    return path


def _plot_bond_amplitude(st, data, res) -> Path:
    fig = _figure(figsize=(6.5, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    for md, r, col in zip(data, res, _colors(len(data))):
        if not md.rows:
            continue
        t = md.column("t_star")
        a = md.column("mode_amplitude")
        ax.semilogy(t, a, color=col, label=f"Bo = {_fmt(r['bond'])}")
        tt = np.linspace(0, t[-1], 200)
        n = r["n_star_viscous"]
        if math.isfinite(n):
            ax.semilogy(tt, a[0] * np.cosh(n * tt), "--", color=col, lw=0.8)
    ax.set_xlabel("t* = t sqrt(g/H)")
    ax.set_ylabel("mode amplitude (m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "amplitude.png")


def _plot_bond_growth(st, res, bo_c) -> Path:
    fig = _figure(figsize=(6.5, 4.2), dpi=120)
    ax = fig.add_subplot(111)
    finite = [r["bond"] for r in res if math.isfinite(r["bond"])]
    lo = min([bo_c / 2] + [b / 1.5 for b in finite])
    hi = max([1e3] + [b * 2 for b in finite])
    bo = np.geomspace(lo, hi, 120)
    visc, invisc = _bond_curve(st, bo)
    v_inf, i_inf = _bond_curve(st, np.array([math.inf]))
    x_inf = hi * 2.0
    ax.plot(bo, visc, "-", color="k", label="viscous theory n(Bo)")
    ax.plot(bo, invisc, ":", color="k", label="inviscid theory")
    ax.plot([hi, x_inf], [v_inf[0]] * 2, "-", color="0.5", lw=0.8)
    ax.axvline(bo_c, color="C3", lw=1, ls="--", label=f"Bo_c = (2 pi)^2 = {bo_c:.1f}")
    xs = [x_inf if not math.isfinite(r["bond"]) else r["bond"] for r in res]
    ax.plot(xs, [r["n_star_measured"] for r in res], "o", color="C0", label="measured")
    ax.set_xscale("log")
    ax.set_xlim(lo, x_inf * 1.4)
    ticks = [t for t in (10, 100, 1000, 10000) if lo <= t <= hi] + [x_inf]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks[:-1]] + ["inf"])
    ax.set_xlabel("Bond number Bo = (rho2 - rho1) g H^2 / sigma")
    ax.set_ylabel("growth rate n* = n sqrt(H/g)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "growth_vs_bond.png")


# ============================================================ He, Chen & Zhang 1999
HE_H = 0.25       # m: the width H of the table's (Lethe's) domain
HE_TABLE_HEIGHT = 1.0   # m: the height of the table's domain, 4 H
# Issue 4 asks for "0.02 of the table (in units of the table's height)": the table's y is in
# metres of its 1 m tall domain, so 0.02 of that height is 0.08 H.  The stricter reading,
# 0.02 H, is reported next to it.
HE_TOLERANCE = 0.02 * HE_TABLE_HEIGHT / HE_H    # in units of H
HE_TOLERANCE_STRICT = 0.02                      # in units of H


def he1999(out=None, nx=None, t_end=None, workers: int = 1, threads=None, render=False,
           sets: Sequence[str] = (), dry=False, log=print, resolutions=None) -> int:
    """One run at nx (default the case file's 128), or one per nx of ``resolutions``: the
    report then compares every one with the table and with each other (the finest gives
    the verdict and tips.csv)."""
    folder = Path(out) if out else DEFAULT_ROOT / "he1999"
    base_path = config_path("rti_he1999.yaml")
    ov = list(sets)
    if nx is not None and resolutions:
        raise StudyError("give --nx or --resolutions, not both")
    if nx is not None:
        ov.append(f"resolution.nx={int(nx)}")
    try:
        cfg = load_config(base_path, overrides=ov)
    except ConfigError as exc:
        raise StudyError(str(exc)) from None
    if t_end is not None:  # keep the file's snapshot grid, cut at the new end
        if not t_end > 0:
            raise StudyError(f"--t-end must be > 0, got {t_end}")
        snaps = [t for t in cfg.snapshot_times() if t < t_end - 1e-9]
        ov += [f"time.t_end={float(t_end)!r}",
               f"output.snapshot_times={_yaml_list(snaps + [float(t_end)])}"]
    nxs = sorted({int(n) for n in resolutions}) if resolutions else [cfg.resolution.nx]
    members = [(f"nx={n}", {} if n == cfg.resolution.nx else {"resolution.nx": n})
               for n in nxs]
    st = build("he1999", folder, base_path, ov, members,
               sources={name: f"configs/{base_path.name}" for name, _ in members})
    if dry:
        return dry_run(st, log)
    code = run_members(st, workers, threads, render, log)
    report_he1999(st, log)
    return code


def he1999_comparison(md: MemberData) -> dict:
    """Our tips (in units of H) at the snapshot times against the table interpolated
    there, over the table's time range; the centreline interface tips are compared."""
    from ..analysis.theory import load_he1999

    t_he, yb_he, ys_he = load_he1999()
    yb_he, ys_he = yb_he / HE_H, ys_he / HE_H
    W = md.cfg.case.width
    x_sp, x_bu = tip_abscissae(md.cfg)
    rows = []
    for t in md.cfg.snapshot_times():
        lines = interface_at(md, t)
        if lines is None:
            continue
        cs, cb = crossings_at_x(lines, x_sp), crossings_at_x(lines, x_bu)
        gs, gb = interface.tips(lines)
        ps, pb = particle_tips(md, t)
        row = {"t_star": t, "y_spike": float(cs.min()) / W if cs.size else math.nan,
               "y_bubble": float(cb.max()) / W if cb.size else math.nan,
               "y_spike_contour_min": gs / W, "y_bubble_contour_max": gb / W,
               "y_spike_particles": ps / W, "y_bubble_particles": pb / W}
        inside = t_he[0] - 1e-9 <= t <= t_he[-1] + 1e-9
        row["he_y_spike"] = float(np.interp(t, t_he, ys_he)) if inside else math.nan
        row["he_y_bubble"] = float(np.interp(t, t_he, yb_he)) if inside else math.nan
        row["d_spike"] = abs(row["y_spike"] - row["he_y_spike"])
        row["d_bubble"] = abs(row["y_bubble"] - row["he_y_bubble"])
        rows.append(row)
    ok = [r for r in rows if math.isfinite(r["d_spike"]) and math.isfinite(r["d_bubble"])]
    return {"rows": rows, "max_d_spike": max((r["d_spike"] for r in ok), default=math.nan),
            "max_d_bubble": max((r["d_bubble"] for r in ok), default=math.nan),
            "t_compared": [ok[0]["t_star"], ok[-1]["t_star"]] if ok else [],
            "table_t_end": float(t_he[-1]), "tolerance": HE_TOLERANCE,
            "tolerance_strict": HE_TOLERANCE_STRICT,
            "table": {"t_star": t_he.tolist(), "y_bubble": yb_he.tolist(),
                      "y_spike": ys_he.tolist()}}


def report_he1999(st: StudyRun, log=print) -> Path:
    mds = sorted((member_data(st, m) for m in st.members), key=lambda m: m.cfg.resolution.nx)
    cmps = [he1999_comparison(m) for m in mds]
    md, cmp_ = mds[-1], cmps[-1]       # the finest resolution gives the verdict
    rows = cmp_["rows"]
    cols = ["t_star", "y_spike", "y_bubble", "he_y_spike", "he_y_bubble", "d_spike", "d_bubble",
            "y_spike_contour_min", "y_bubble_contour_max", "y_spike_particles",
            "y_bubble_particles"]
    output.write_csv(st.folder / "tips.csv", cols, rows)
    fig = _plot_he(st, mds, cmps)
    by_res = [{"nx": m.cfg.resolution.nx, **{k: r[k] for k in ("t_star", "y_spike", "y_bubble",
                                                                "d_spike", "d_bubble")}}
              for m, c in zip(mds, cmps) for r in c["rows"]]
    output.write_csv(st.folder / "tips_by_resolution.csv",
                     ["nx", "t_star", "y_spike", "y_bubble", "d_spike", "d_bubble"], by_res)
    resolution_sec = _he_resolution_section(mds, cmps) if len(mds) > 1 else ""
    worst = max(cmp_["max_d_spike"], cmp_["max_d_bubble"])
    def verdict(tol):
        if not math.isfinite(worst):
            return "not compared (no data)"
        return "within" if worst <= tol else "**outside**"
    sec = [f"Study folder `{st.folder}`; He, Chen & Zhang (1999), J. Comput. Phys. 152, "
           "642-663, as tabulated in `rti_taichi/data/he1999.csv` (Lethe's reference data; "
           "the table's y divided by its H = 0.25 m).",
           _status_note([md]),
           "## Parameters\n\n" + parameter_table(
               st.base_cfg, "nothing (one run)" if len(mds) == 1 else
               "resolution.nx = " + ", ".join(str(m.cfg.resolution.nx) for m in mds)),
           "## Runs\n\n" + member_table(st, mds) + "\n\n" + _wall_line(st, mds),
           f"## Tips against He et al.\n\n![he1999]({fig.name})\n\n"
           "Compared: the interface (0.5 contour) on the centrelines, spike = its lowest "
           "crossing of x = H/2, bubble = its highest crossing of x = 0 (the table's "
           "definition), at the snapshot times, against the table interpolated linearly "
           f"there. Largest deviation: spike {_fmt(cmp_['max_d_spike'], 3)} H, bubble "
           f"{_fmt(cmp_['max_d_bubble'], 3)} H over t* = "
           + (f"{cmp_['t_compared'][0]:g}-{cmp_['t_compared'][1]:g}" if cmp_["t_compared"]
              else "-")
           + f" (table to t* = {cmp_['table_t_end']:g}): {verdict(HE_TOLERANCE)} the "
           f"tolerance 0.02 of the table's height ({HE_TABLE_HEIGHT:g} m = "
           f"{HE_TABLE_HEIGHT / HE_H:g} H, i.e. {HE_TOLERANCE:g} H); "
           f"{verdict(HE_TOLERANCE_STRICT)} the stricter {HE_TOLERANCE_STRICT:g} H.\n\n"
           + md_table(["t*", "spike", "He spike", "deviation", "bubble", "He bubble", "deviation",
                       "spike (particles)", "bubble (particles)"],
                      [[r["t_star"], r["y_spike"], r["he_y_spike"], r["d_spike"],
                        r["y_bubble"], r["he_y_bubble"], r["d_bubble"],
                        r["y_spike_particles"], r["y_bubble_particles"]] for r in rows])]
    if resolution_sec:
        sec.append(resolution_sec)
    numbers = {"study": "he1999", **{k: v for k, v in cmp_.items() if k != "table"},
               "members": _members_json(st, mds), "wall_s": st.wall_s,
               "resolutions": [{"nx": m.cfg.resolution.nx, "max_d_spike": c["max_d_spike"],
                                "max_d_bubble": c["max_d_bubble"]} for m, c in zip(mds, cmps)]}
    path = write_report(st, "He, Chen & Zhang (1999) benchmark (At = 0.5, Re = 256)", sec,
                        numbers)
    log(f"study he1999: spike {_fmt(cmp_['max_d_spike'], 3)} H, bubble "
        f"{_fmt(cmp_['max_d_bubble'], 3)} H from the table; wrote {path}")
    return path


def _he_resolution_section(mds, cmps) -> str:
    """Tips per resolution at whole t*, and the largest change between successive ones."""
    times = [t for t in (1.0, 2.0, 3.0, 4.0) if all(
        any(abs(r["t_star"] - t) < 1e-9 for r in c["rows"]) for c in cmps)]
    times.append(cmps[-1]["rows"][-1]["t_star"] if cmps[-1]["rows"] else math.nan)

    def at(c, t, key):
        hit = [r[key] for r in c["rows"] if abs(r["t_star"] - t) < 1e-9]
        return hit[0] if hit else math.nan
    head = ["nx"] + [f"spike / bubble, t* = {t:g}" for t in times] + ["max deviation spike",
                                                                      "max deviation bubble"]
    body = [[m.cfg.resolution.nx] + [f"{_fmt(at(c, t, 'y_spike'))} / {_fmt(at(c, t, 'y_bubble'))}"
                                     for t in times] + [c["max_d_spike"], c["max_d_bubble"]]
            for m, c in zip(mds, cmps)]
    body.append(["He et al."] + [f"{_fmt(at(cmps[-1], t, 'he_y_spike'))} / "
                                 f"{_fmt(at(cmps[-1], t, 'he_y_bubble'))}" for t in times]
                + ["", ""])
    steps = []
    for (m0, c0), (m1, c1) in zip(zip(mds, cmps), zip(mds[1:], cmps[1:])):
        d = [abs(at(c1, r["t_star"], k) - r[k]) for r in c0["rows"] for k in ("y_spike", "y_bubble")]
        d = [v for v in d if math.isfinite(v)]
        steps.append(f"{m0.cfg.resolution.nx} -> {m1.cfg.resolution.nx}: "
                     f"{_fmt(max(d) if d else math.nan, 3)} H")
    return ("## Resolution\n\nTips (y/H, centreline interface) per resolution; the largest "
            "change of either tip over the compared times between successive resolutions: "
            + ", ".join(steps) + ".\n\n" + md_table(head, body))


def _plot_he(st, mds, cmps) -> Path:
    fig = _figure(figsize=(6.5, 4.5), dpi=120)
    ax = fig.add_subplot(111)
    tab = cmps[-1]["table"]
    ax.plot(tab["t_star"], tab["y_bubble"], "k^", ms=4, label="He et al. 1999: bubble")
    ax.plot(tab["t_star"], tab["y_spike"], "kv", ms=4, label="He et al. 1999: spike")
    md = mds[-1]
    if md.rows and len(mds) == 1:
        W = md.cfg.case.width
        ts = md.column("t_star")
        ax.plot(ts, md.column("y_bubble") / W, color="C0", lw=0.7, alpha=0.6,
                label="particles (diagnostics)")
        ax.plot(ts, md.column("y_spike") / W, color="C1", lw=0.7, alpha=0.6)
    for i, (m, c) in enumerate(zip(mds, cmps)):
        rows = c["rows"]
        tt = [r["t_star"] for r in rows]
        if len(mds) == 1:
            ax.plot(tt, [r["y_bubble"] for r in rows], "o-", color="C0", ms=4,
                    label="interface, x = 0")
            ax.plot(tt, [r["y_spike"] for r in rows], "o-", color="C1", ms=4,
                    label="interface, x = H/2")
        else:
            d = m.cfg.derived()
            ax.plot(tt, [r["y_bubble"] for r in rows], "o-", color=f"C{i}", ms=3,
                    label=f"{d.nx} x {d.ny}: bubble (x = 0), spike (x = H/2)")
            ax.plot(tt, [r["y_spike"] for r in rows], "s-", color=f"C{i}", ms=3)
    d = md.cfg.derived()
    ax.set_xlabel("t* = t sqrt(g/H)")
    ax.set_ylabel("y / H")
    ax.set_title(f"He et al. (1999) benchmark, {d.nx} x {d.ny} particles" if len(mds) == 1
                 else "He et al. (1999) benchmark at " + ", ".join(
                     str(m.cfg.resolution.nx) for m in mds) + " particles across", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig, st.folder / "he1999.png")


# ============================================================ command line
def add_study_parser(sub) -> None:
    p = sub.add_parser("study", help="validation studies: convergence, density-ratio, bond, "
                                     "he1999 (runs + report.md)",
                       description="Run a validation study's members in parallel (sweep "
                       "machinery; completed members are skipped on a re-run) and write "
                       "its figures, tables and report.md.")
    ssub = p.add_subparsers(dest="study", required=True, parser_class=type(p))

    def common(s, default_out, nx=True, t_end_help="t* end (default: the case file's)"):
        s.add_argument("--out", "-o", metavar="DIR",
                       help=f"study folder (default {DEFAULT_ROOT / default_out})")
        s.add_argument("--t-end", type=float, metavar="T", help=t_end_help)
        if nx:
            s.add_argument("--nx", type=int, metavar="N",
                           help="particles across the width (default: the case file's)")
        s.add_argument("--workers", type=int, default=1, metavar="N",
                       help="members run at once (default 1: each run uses Taichi threads)")
        s.add_argument("--threads-per-run", type=int, metavar="T",
                       help="Taichi threads per member (default: $RTI_TAICHI_THREADS, "
                            "else cores // workers)")
        s.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                       help="override a key of every member (as rti-taichi run --set)")
        s.add_argument("--dry-run", action="store_true",
                       help="list the members and their state, run nothing")

    s = ssub.add_parser("convergence", help="the benchmark (Re 420, ratio 1.8) at several "
                                            "resolutions")
    s.add_argument("--resolutions", default="60,100,200", metavar="N,N,...",
                   help="nx of the members (default 60,100,200)")
    s.add_argument("--times", metavar="T,T,...",
                   help="report times t* (default 1, 2, ... up to t_end)")
    s.add_argument("--render", action="store_true", help="frames and video of every member")
    common(s, "convergence", nx=False, t_end_help="t* end (default 5)")

    s = ssub.add_parser("density-ratio", help="configs/rti_bo100_r*.yaml: stages, growth rate "
                                              "vs Atwood, spike pressure")
    s.add_argument("--ratios", default="2,5,10,100", metavar="R,R,...",
                   help="density ratios (default 2,5,10,100)")
    common(s, "density_ratio")

    s = ssub.add_parser("bond", help="rho2/rho1 = 2 at several Bond numbers: growth vs "
                                     "theory, the cut-off (2 pi)^2")
    s.add_argument("--bonds", default="20,50,100,500,inf", metavar="B,B,...",
                   help="Bond numbers, inf = no surface tension (default 20,50,100,500,inf)")
    s.add_argument("--amplitude", type=float, metavar="A",
                   help="initial amplitude in m (= units of H; default the config's 0.05; "
                        "e.g. 0.01 for a cleaner linear stage)")
    s.add_argument("--render", action="store_true", help="frames and video of every member")
    common(s, "bond")

    s = ssub.add_parser("he1999", help="He, Chen & Zhang (1999): At 0.5, Re 256, periodic; "
                                       "tips vs the reference table")
    s.add_argument("--render", action="store_true", help="frames and video")
    s.add_argument("--resolutions", metavar="N,N,...",
                   help="one run per nx, compared with the table and with each other "
                        "(instead of --nx)")
    common(s, "he1999")


def cmd_study(args) -> int:
    def err(msg):
        print(f"rti-taichi: error: {msg}", file=sys.stderr)
        return 2

    try:
        common = dict(out=args.out, workers=args.workers, threads=args.threads_per_run,
                      sets=args.sets, dry=args.dry_run)
        if args.workers < 1:
            raise StudyError(f"--workers must be >= 1, got {args.workers}")
        if args.study == "convergence":
            res = parse_floats(args.resolutions, "--resolutions")
            if any(r != int(r) or r < 8 for r in res):
                raise StudyError(f"--resolutions: integers >= 8, got {args.resolutions!r}")
            times = parse_floats(args.times, "--times") if args.times else None
            return convergence([int(r) for r in res], t_end=args.t_end, times=times,
                               render=args.render, **common)
        if args.study == "density-ratio":
            return density_ratio(parse_floats(args.ratios, "--ratios"), t_end=args.t_end,
                                 nx=args.nx, **common)
        if args.study == "bond":
            bonds = [b for b in args.bonds.split(",") if b.strip()]
            if not bonds:
                raise StudyError("--bonds: give at least one value")
            return bond(bonds, amplitude=args.amplitude, t_end=args.t_end, nx=args.nx,
                        render=args.render, **common)
        if args.study == "he1999":
            res = None
            if args.resolutions:
                res = parse_floats(args.resolutions, "--resolutions")
                if any(r != int(r) or r < 8 for r in res):
                    raise StudyError(f"--resolutions: integers >= 8, got {args.resolutions!r}")
            return he1999(nx=args.nx, t_end=args.t_end, render=args.render, resolutions=res,
                          **common)
    except (StudyError, ConfigError) as exc:
        return err(str(exc))
    return err(f"unknown study {args.study!r}")
