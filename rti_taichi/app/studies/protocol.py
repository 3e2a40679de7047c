"""What a study is, and how every study runs.

A study (:class:`Study`) is a named set of runs -- its *members* -- built from a packaged
case file and the command line (:meth:`Study.plan` gives a :class:`StudyRun`: a
:class:`rti_taichi.app.sweep.Sweep` whose members are validated before anything runs),
executed by the sweep machinery (:func:`run_members`: one ``rti-taichi run`` process per
member, members already complete skipped, interrupted ones resumed), then reported
(:meth:`Study.report`): the study's figures and tables, ``report.md`` and ``study.json``
(:func:`write_report`; every number of the prose comes from the computed results, and
study.json is strict JSON: a number that could not be computed is ``null``).  A study
with ``Study.peer`` also takes ``--peer gerris`` / ``--peer-dir`` (:mod:`.peer`): the
case re-run by a grid solver after the members, given to the report as ``st.peer``.

:func:`execute` is that sequence for every study; the command line (:mod:`.command`)
adds the options every study shares (:func:`add_common_arguments`) to each study's own.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import yaml

from ...config import Config, ConfigError, flatten, load_config, requested_value
from ...io import output
from ..sweep.members import SweepError

DEFAULT_ROOT = Path("renders") / "studies"


class StudyError(SweepError):
    """A user error on the study command line (one line, exit code 2)."""


@dataclass
class StudyRun:
    """One invocation of a study: its folder, base configuration and members."""
    kind: str
    folder: Path
    base_cfg: Config
    sweep: object                       # rti_taichi.app.sweep.Sweep
    configs: dict                       # member name -> Config
    sources: dict = field(default_factory=dict)   # member name -> where its config is from
    options: dict = field(default_factory=dict)   # the study's own choices (report times)
    returncode: int = 0
    wall_s: float = 0.0
    peer: object = None                 # the grid solution (.peer.Peer), with --peer

    @property
    def members(self):
        return self.sweep.members


@dataclass(frozen=True)
class Study:
    """A study of the command line ``rti-taichi study NAME``.

    ``plan(args, folder)`` builds the members from the parsed options (a StudyError for a
    bad option, before anything runs); ``report(st, log)`` writes the figures, tables,
    report.md and study.json from the members' outputs and returns report.md's path.
    ``render``: True if the study needs every member's frames (a montage), None if the
    ``--render`` option decides, False if it never renders.  ``peer``: the study takes
    ``--peer gerris`` (:mod:`.peer`): ``report`` finds the grid solution in ``st.peer``."""
    name: str
    folder: str                          # default folder below DEFAULT_ROOT
    summary: str                         # one line of ``rti-taichi study --help``
    add_arguments: Callable[[argparse.ArgumentParser], None]
    plan: Callable[[argparse.Namespace, Path], StudyRun]
    report: Callable[..., Path]
    render: bool | None = None
    has_nx: bool = True                  # a --nx option
    peer: bool = False                   # --peer gerris / --peer-dir (.peer)
    t_end_help: str = "t* end (default: the case file's)"


# ============================================================ configuration helpers
def config_path(name: str) -> Path:
    """A packaged case file (:mod:`rti_taichi.config.packaged`): nothing depends on the
    working folder."""
    from ...config import packaged
    try:
        return packaged.path(name)
    except KeyError:
        raise StudyError(f"no packaged case {name!r} (rti-taichi cases lists them)") from None


def case_summary(name: str, line: Callable[["object"], str], fallback: str) -> str:
    """A study's ``--help`` line ``line(case)`` from the packaged case file ``name``'s
    case section; ``fallback`` if that file cannot be read, so that a damaged case file
    breaks only its study, not the command line."""
    try:
        return line(load_config(config_path(name)).case)
    except (ConfigError, OSError):
        return fallback


def source_name(path: Path) -> str:
    """How a report names a packaged case file: by its case name, which works wherever
    the package is installed (``rti-taichi run NAME``), and its link in a checkout's
    ``configs/``."""
    from ...config.packaged import case_name

    return f"case {case_name(Path(path).name)} (configs/{Path(path).name} in a checkout)"


def differences(base: dict, other: dict) -> dict:
    """Dotted keys (and the values of ``other``) where two config mappings differ."""
    fb, fo = flatten(base), flatten(other)
    return {k: v for k, v in fo.items()
            if k not in ("name", "output.dir") and fb.get(k, object()) != v}


def yaml_list(values: Sequence[float]) -> str:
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
    if not all(math.isfinite(v) for v in vals):
        raise StudyError(f"{what}: every value must be finite, got {text!r:.80}")
    return vals


def parse_resolutions(text: str, what: str = "--resolutions", minimum: int = 8) -> list[int]:
    vals = parse_floats(text, what)
    if any(r != int(r) or r < minimum for r in vals):
        raise StudyError(f"{what}: integers >= {minimum}, got {text!r}")
    return [int(r) for r in vals]


FRAME_HEIGHT = 480     # px: the frames of a member that renders (the montage's panels)


def check_sets(sets: Sequence[str], controlled: dict[str, str]) -> None:
    """A --set of a key that the study sets itself (``controlled``: key -> the option or
    reason) would be overridden without a word: a StudyError naming both."""
    for text in sets:
        key = text.split("=", 1)[0].strip()
        # the key itself, or a section holding it (case={bond: 5} sets case.bond)
        hit = next((k for k in controlled if k == key or k.startswith(key + ".")), None)
        if hit is not None:
            raise StudyError(f"--set {text}: the study sets {hit} itself "
                             f"({controlled[hit]}); leave it out of --set")


def common_overrides(base_path, sets, t_end=None, nx=None,
                     controlled: dict[str, str] | None = None, what: str = "") -> list[str]:
    """--set, --t-end and --nx as overrides of a case file, with snapshots at whole t*
    (and at the end) and the frame height of the montages; a --set of a key the study
    sets (these, and ``controlled``: the members' keys) is refused."""
    check_sets(sets, {**({"time.t_end": "--t-end"} if t_end is not None else {}),
                      **({"resolution.nx": "--nx"} if nx is not None else {}),
                      "output.snapshot_times": "at every whole t* to the end",
                      "output.frame_height": f"{FRAME_HEIGHT} px, the montages' panels",
                      **(controlled or {})})
    ov = list(sets)
    if t_end is not None:
        ov.append(f"time.t_end={float(t_end)!r}")
    if nx is not None:
        ov.append(f"resolution.nx={int(nx)}")
    cfg = load(base_path, ov, what)
    ov.append(f"output.snapshot_times={yaml_list(whole_times(cfg.time.t_end))}")
    ov.append(f"output.frame_height={FRAME_HEIGHT}")
    return ov


def _not_2d(what: str) -> StudyError:
    # their reports read contours and centre lines (a 3-D run's y is the depth), and the
    # montages render 2-D
    return StudyError(f"{what}: the studies are 2-D (their reports read contours and "
                      f"centre lines, the montages render 2-D; a 3-D grid of runs: "
                      f"rti-taichi sweep)")


def load(base_path, overrides: list[str], what: str = "") -> Config:
    """The configuration, a bad override as a StudyError; a 3-D one is refused as such
    first (not for what its resolution would need in 3-D)."""
    try:
        dim = requested_value(base_path, overrides, "case.dim", 2)
    except ConfigError as exc:
        raise StudyError(f"{what}{exc}") from None
    if dim == 3:
        raise _not_2d(f"{what}case.dim: 3")
    try:
        return load_config(base_path, overrides=overrides)
    except ConfigError as exc:
        raise StudyError(f"{what}{exc}") from None


def variant(st: StudyRun, **case) -> Config:
    """The base configuration with some ``case`` keys changed (theory curves)."""
    base = copy.deepcopy(st.sweep.base)
    base["case"].update(case)
    return load_config(data=base)


# ============================================================ running the members
def build(kind: str, folder, base_path, base_overrides: list[str],
          members: list[tuple[str, dict]], sources: dict | None = None,
          options: dict | None = None) -> StudyRun:
    """The study as a :class:`rti_taichi.app.sweep.Sweep` (validated: a bad value is a
    StudyError before anything runs)."""
    from ..sweep import Member, Sweep

    folder = Path(folder).absolute()
    base_cfg = load(base_path, base_overrides, f"study {kind}: ")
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
               keys=keys, members=mems, text=text, kind="study")
    configs = {}
    for m in mems:
        try:
            configs[m.name] = sw.member_config(m)
        except ConfigError as exc:
            raise StudyError(f"study {kind}: member {m.name}: {exc}") from None
        if configs[m.name].case.dim != 2:
            raise _not_2d(f"study {kind}: member {m.name} is 3-D (case.dim: 3)")
    return StudyRun(kind=kind, folder=folder, base_cfg=base_cfg, sweep=sw, configs=configs,
                    sources=sources or {}, options=options or {})


def _threads(threads: int | None) -> int | None:
    if threads is not None:      # 0 and negatives go on to the sweep's one-line refusal
        return int(threads)
    from ...sph.runtime import threads_from_env
    return threads_from_env()


def run_members(st: StudyRun, workers: int = 1, threads: int | None = None,
                render: bool = False, log=print) -> int:
    from ..sweep import execute as execute_sweep

    t0 = time.perf_counter()
    code = execute_sweep(st.sweep, engine="local", workers=max(1, int(workers)),
                         render=render, threads_per_run=_threads(threads),
                         log=lambda msg, flush=True: log(msg))
    st.returncode = code
    st.wall_s = time.perf_counter() - t0
    return code


def dry_run(st: StudyRun, log=print, peer_plan=None) -> int:
    from ...io.runfolder import prepare_sweep_folder
    from ..sweep import member_state

    prepare_sweep_folder(st.folder, check_only=True, kind="study")  # as the real run
    for m in st.members:
        state, why = member_state(m.run_dir, st.configs[m.name].to_dict())
        log(f"{m.name:<24s} {state:<8s} {m.run_dir}  ({st.sources.get(m.name, '')})")
    if peer_plan is not None:
        from .peer import state_line
        log(state_line(peer_plan))
    log(f"{len(st.members)} member(s); study folder {st.folder}")
    return 0


def execute(study: Study, args: argparse.Namespace, log=print) -> int:
    """Plan the study (and its peer, :mod:`.peer`), then (unless ``--dry-run``) run its
    members, then the peer, and write its report; the exit code is the sweep's (0: every
    member complete), else the peer's."""
    if args.workers < 1:
        raise StudyError(f"--workers must be >= 1, got {args.workers}")
    from ...io.runfolder import expand_user

    folder = expand_user(args.out) if args.out else DEFAULT_ROOT / study.folder
    st = study.plan(args, folder)   # (a 3-D study is refused there: load and build)
    peer_plan = None
    if study.peer:
        from .peer import plan as plan_peer
        peer_plan = plan_peer(args, st)
    if args.dry_run:
        return dry_run(st, log, peer_plan)
    render = study.render if study.render is not None else bool(getattr(args, "render", False))
    code = run_members(st, args.workers, args.threads_per_run, render, log)
    if peer_plan is not None:
        from .peer import attach
        peer_code = attach(st, peer_plan, log)
        code = code or peer_code
    study.report(st, log)
    return code


# ============================================================ the outputs
def write_report(st: StudyRun, title: str, sections: list[str], numbers: dict) -> Path:
    """report.md (the title and the non-empty sections) and study.json (``numbers``,
    strict JSON), in the study folder."""

    text = f"# {title}\n\n" + "\n\n".join(s.strip() for s in sections if s) + "\n"
    output.write_text(st.folder / "report.md", text)
    output.write_json(st.folder / "study.json", numbers)
    return st.folder / "report.md"


def add_common_arguments(s: argparse.ArgumentParser, study: Study) -> None:
    """The options every study has (--out, --t-end, --workers, ...)."""
    s.add_argument("--out", "-o", metavar="DIR",
                   help=f"study folder (default {DEFAULT_ROOT / study.folder})")
    s.add_argument("--t-end", type=float, metavar="T", help=study.t_end_help)
    if study.has_nx:
        s.add_argument("--nx", type=int, metavar="N",
                       help="particles across the width (default: the case file's)")
    if study.render is None:
        s.add_argument("--render", action="store_true", help="frames and video of every member")
    s.add_argument("--workers", type=int, default=1, metavar="N",
                   help="members run at once (default %(default)s: each run uses Taichi threads)")
    s.add_argument("--threads-per-run", type=int, metavar="T",
                   help="Taichi threads per member (default: $RTI_TAICHI_THREADS, "
                        "else cores // workers)")
    s.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of every member (as rti-taichi run --set)")
    s.add_argument("--dry-run", action="store_true",
                   help="list the members and their state, run nothing")
    if study.peer:
        from .peer import add_arguments
        add_arguments(s)
