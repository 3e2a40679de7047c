"""Command line: ``rti-taichi run | cases | analyze | render | figure | study | sweep | demo
| peer | compare``.

Every command ends in one line on an error, never a traceback (a traceback means a bug):

* exit 2, bad input: a configuration key, a damaged or foreign file read, a run folder
  that is not ours, exists or is in use, a checkpoint that does not match;
* exit 1, the environment: a full disk, a read-only file system, a permission -- a run
  keeps its last checkpoint and can be continued with ``--resume``.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

# NumPy's OpenBLAS would otherwise keep a worker thread per core spinning between the
# dot products of the PPE's Krylov solver.  On vectors of 1e4-1e5 entries that buys
# nothing (100x200 benchmark: 97 ms per step with two BLAS threads, 100 ms with one) but
# it doubles the CPU time (188 -> 107 ms per step) and takes the core that Taichi's
# kernels and the other members of a sweep need.  Set here, for the command line and the
# processes it starts, before anything imports NumPy; not by ``import rti_taichi``, whose
# importer (a script, a notebook) keeps its own BLAS threads, capped only while a run
# goes (linalg/blas.py).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from .. import __version__  # noqa: E402
from ..config import ConfigError, load_config, packaged, parse_override, validate  # noqa: E402
from .casefile import case_file  # noqa: E402


EXIT_USAGE, EXIT_ENVIRONMENT, EXIT_BROKEN_PIPE = 2, 1, 141


def _fail(message: str, code: int = EXIT_USAGE) -> int:
    print(f"rti-taichi: error: {' '.join(str(message).split())}", file=sys.stderr)
    return code


def _os_message(exc: OSError) -> str:
    """'<file>: <cause>' for an OSError (the file it names, if it names one)."""
    cause = exc.strerror or type(exc).__name__
    if exc.filename is not None:
        return f"{exc.filename}: {cause}"
    return cause


class _Parser(argparse.ArgumentParser):
    """argparse's own errors are user errors too: the usage line of the (sub)command
    they concern, then the error in one line; exit 2."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"rti-taichi: error: {' '.join(str(message).split())}\n")


# the top-level --help's description (the module docstring is for readers of the code)
DESCRIPTION = ("Incompressible SPH simulations of the Rayleigh-Taylor instability: run a "
               "case, analyse, render, compare, study and sweep.")


class _MainParser(_Parser):
    def parse_args(self, args=None, namespace=None):
        # an unknown option after a command is the command's error (argparse would show
        # the usage of the top level, which does not list the command's options)
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            _chosen(self, ns).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns


def _chosen(parser: argparse.ArgumentParser, ns) -> argparse.ArgumentParser:
    """The innermost (sub)command parser that ``ns`` was parsed with
    (``rti-taichi study he1999``: the parser of he1999)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(getattr(ns, action.dest, None))
            if sub is not None:
                return _chosen(sub, ns)
    return parser


def _add_run(sub):
    p = sub.add_parser("run", help="run a case (default: the benchmark of the seed paper)")
    p.add_argument("config", nargs="?", metavar="CASE",
                   help="a YAML case file, or the name of a packaged case (rti-taichi cases "
                        "lists them); default: the benchmark, from the built-in defaults")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key (dotted path, YAML value); repeatable")
    output_option(p, "run folder (overrides output.dir)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue RUN_DIR from its last checkpoint")
    p.add_argument("--no-render", action="store_true", help="no frames and no video")
    p.add_argument("--dry-run", action="store_true",
                   help="validate, print the derived quantities and exit")
    p.add_argument("--quiet", action="store_true", help="no resolved config, no progress bar")
    from .live import add_arguments
    add_arguments(p)


def cmd_run(args) -> int:
    from ..io.runfolder import resolve
    from .dryrun import dry_run_report
    from ..io.runfolder import prepare_folder
    from .runner import Run, default_run_dir
    from ..sph.runtime import threads_from_env

    threads_from_env()  # a bad RTI_TAICHI_THREADS is refused before any folder exists
    if args.resume:
        from ..io.runfolder import expand_user

        run_dir = expand_user(args.resume)
        cfg_path = run_dir / "config.yaml"
        clash = [name for name, given in (("a config file", args.config),
                                          ("--output", args.output),
                                          ("--overwrite", args.overwrite)) if given]
        if clash:
            return _fail(f"--resume takes its configuration and folder from RUN_DIR; "
                         f"drop {' and '.join(clash)} (change keys with --set)")
        if not cfg_path.is_file():
            return _fail(f"--resume: {cfg_path} not found")
        from ..io.checkpoint import is_mutable
        for key, _ in (parse_override(o) for o in args.overrides):
            if not is_mutable(key):
                raise ConfigError(key, "cannot change in a resumed run (the checkpoint "
                                       "holds a state of the original case); start a "
                                       "new run instead")
        from ..io.runfolder import load_run_config
        cfg = load_run_config(run_dir, args.overrides)
    else:
        cfg = load_config(case_file(args.config), args.overrides)
        if args.output:
            cfg.output.dir = args.output
        run_dir = default_run_dir(cfg)
    warnings = validate(cfg)
    from ..isph.timestep import check_step_count
    check_step_count(cfg)
    for w in warnings:
        print(f"rti-taichi: warning: {w}", file=sys.stderr)
    if args.dry_run:
        print(cfg.to_yaml())
        print(dry_run_report(cfg))
        return 0
    from . import live
    # the live view binds its port first: a taken port is refused before the folder changes
    with live.session(args, cfg, run_dir, resume=bool(args.resume)) as view:
        lock = prepare_folder(run_dir, args.overwrite, bool(args.resume))
        run_dir = resolve(run_dir)
        if args.quiet:
            cfg.output.progress = False
        else:
            print("# resolved configuration")
            print(cfg.to_yaml())
        with lock:  # the folder is this run's until it ends
            try:
                code = Run(cfg, run_dir, resume=bool(args.resume), render=not args.no_render,
                           observers=view.observers).execute()
            except OSError as exc:
                return _fail(f"{_os_message(exc)}; the run stopped, its last checkpoint is "
                             f"kept: continue with rti-taichi run --resume {run_dir}",
                             EXIT_ENVIRONMENT)
        return view.linger(code)


def _add_cases(sub):
    sub.add_parser("cases", help="list the packaged cases (run one: rti-taichi run NAME)",
                   description="The case files shipped with the package, one a line: "
                               "the name (for rti-taichi run NAME) and what it is.")


def cmd_cases(args) -> int:
    names = packaged.names()
    width = max(map(len, names), default=0)
    for name in names:
        print(f"{name:<{width}}  {packaged.description(name)}")
    return 0


def _add_render(sub):
    from .figures import add_render_parser
    add_render_parser(sub)


def _add_figure(sub):
    from .figures import add_figure_parser
    add_figure_parser(sub)


def _add_demo(sub):
    from .demo import add_demo_parser
    add_demo_parser(sub)


def cmd_render(args) -> int:
    from .figures import cmd_render as run
    return run(args)


def output_option(p, help: str) -> None:
    """``--output/-o DIR``, the folder of a command that writes one (run, sweep, peer,
    compare): one spelling everywhere."""
    p.add_argument("--output", "-o", metavar="DIR", help=help)


def _lazy(module: str, name: str):
    """``name`` of the app module ``module``, imported when first called: a command's
    handler or parser builder (the CLI's start-up imports only what the command uses)."""
    def call(arg):
        import importlib
        return getattr(importlib.import_module(f".{module}", __package__), name)(arg)
    call.__name__ = name
    return call


cmd_figure = _lazy("figures", "cmd_figure")
cmd_demo = _lazy("demo", "cmd_demo")
_add_study, cmd_study = _lazy("studies", "add_study_parser"), _lazy("studies", "cmd_study")
_add_peer, cmd_peer = _lazy("peer", "add_peer_parser"), _lazy("peer", "cmd_peer")
_add_compare = _lazy("compare", "add_compare_parser")
cmd_compare = _lazy("compare", "cmd_compare")


def _add_sweep(sub):
    p = sub.add_parser("sweep", help="run a grid of cases in parallel (local pool or dask)")
    p.add_argument("sweep", metavar="SWEEP.yaml",
                   help="sweep file (base/base_config, grid, members)")
    p.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local: a pool of run processes (default); dask: dask.distributed tasks")
    p.add_argument("--workers", type=int, metavar="N",
                   help="members run at once (local pool, or dask LocalCluster workers); "
                        "default: min(cores, members)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --engine dask: an existing scheduler, e.g. tcp://host:8786 "
                        "(or its --scheduler-file JSON)")
    p.add_argument("--threads-per-run", type=int, metavar="T",
                   help="Taichi threads per member (default: max(1, cores // workers))")
    output_option(p, "sweep folder (overrides the base's output.dir)")
    p.add_argument("--render", action="store_true",
                   help="render frames and video of every member")
    p.add_argument("--dry-run", action="store_true",
                   help="list the members and their state, run nothing")


def cmd_sweep(args) -> int:
    from ..io.runfolder import in_use, prepare_sweep_folder
    from .sweep import load_sweep, member_state, execute

    sw = load_sweep(args.sweep, output_dir=args.output)
    if args.dry_run:
        prepare_sweep_folder(sw.folder, check_only=True)   # what the real run would refuse
        for m in sw.members:
            try:
                expected = sw.member_config(m).to_dict()
                note = ""
            except ConfigError as exc:
                expected, note = None, f"  (will fail: {exc})"
            state, why = member_state(m.run_dir, expected)
            if state == "conflict" and why:   # (the run says why; so does its dry run)
                note = f"  ({why})" + note
            owner = in_use(m.run_dir)
            if owner is not None:
                state, note = "running", f"  ({owner})" + note
            print(f"{m.name:<40s} {state:<7s} {m.run_dir}{note}")
        print(f"{len(sw.members)} member(s); sweep folder {sw.folder}")
        return 0
    return execute(sw, engine=args.engine, workers=args.workers, scheduler=args.scheduler,
                   render=args.render, threads_per_run=args.threads_per_run)


def _add_analyze(sub):
    p = sub.add_parser("analyze", help="fit the linear growth rate of a run, against theory")
    p.add_argument("run_dir")
    p.add_argument("--upper", type=float, default=3.0,
                   help="fit window ends where the amplitude passes this multiple of a0")


def cmd_analyze(args) -> int:
    from ..analysis.growth import analyze, main_print

    if not (math.isfinite(args.upper) and args.upper > 1):
        raise ConfigError("--upper", f"the window's end in units of a0 must be a finite "
                                     f"number > 1, got {args.upper}")
    run_dir = Path(args.run_dir)
    if not (run_dir / "diagnostics.csv").is_file() or not (run_dir / "config.yaml").is_file():
        return _fail(f"{run_dir} is not a run folder (no diagnostics.csv / config.yaml)")
    result = analyze(run_dir, upper=args.upper)
    print(main_print(result))
    print(f"wrote {run_dir / 'analysis.json'} and {run_dir / 'growth.png'}")
    return 0


# Each command: (its parser builder, its handler), in the order of ``rti-taichi --help``.
# Some builders import their command's module (studies: the sweep machinery, SciPy's
# integrators; figures: the plotting), which costs ~0.5 s of a run's start-up, so a
# command line that names its command gets that command's parser alone (build_parser).
COMMANDS = {"run": (_add_run, cmd_run), "cases": (_add_cases, cmd_cases),
            "analyze": (_add_analyze, cmd_analyze), "sweep": (_add_sweep, cmd_sweep),
            "render": (_add_render, cmd_render), "figure": (_add_figure, cmd_figure),
            "demo": (_add_demo, cmd_demo), "study": (_add_study, cmd_study),
            "peer": (_add_peer, cmd_peer), "compare": (_add_compare, cmd_compare)}


def _command_of(argv: list[str]) -> str | None:
    """The command that ``argv`` names: its first word that is not an option (the top
    level's options, --help and --version, take no value); None when the top level's
    help or ``--`` comes first (the help lists every command)."""
    for a in argv:
        if a in ("-h", "--help", "--"):
            return None
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser for the command line ``argv``: with every command when ``argv`` is None
    or names no known command (help, usage errors, the list of choices), else with the
    named command's alone -- the result of parsing ``argv`` is the same."""
    parser = _MainParser(prog="rti-taichi", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"rti-taichi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    named = None if argv is None else _command_of(argv)
    for name, (add, _) in COMMANDS.items():
        if named not in COMMANDS or name == named:
            add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The one boundary where errors become one line and an exit code."""
    from ..io.output import DataError
    from ..io.runfolder import RunFolderError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    handler = COMMANDS[args.command][1]
    try:
        return handler(args)
    except (ConfigError, DataError, RunFolderError) as exc:
        return _fail(str(exc))
    except BrokenPipeError:
        # the reader of our output has gone (rti-taichi cases | head -1): nothing to say,
        # and no one to say it to; the rest of the output goes nowhere, so the final
        # flush does not fail again.  141 = 128 + SIGPIPE, what a shell reports for a
        # program that the same pipe stopped.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        return _fail(_os_message(exc), EXIT_ENVIRONMENT)
    except MemoryError:
        return _fail("out of memory (lower resolution.nx or output.frame_height; "
                     "--dry-run shows the estimate)", EXIT_ENVIRONMENT)
    except KeyboardInterrupt:  # (a run handles its own signals; this is any other command)
        print("rti-taichi: interrupted", file=sys.stderr)
        return 130


def console_main() -> None:
    """The console script and ``python -m rti_taichi``: :func:`main`, then the exit.

    The interpreter's teardown takes 0.12-0.15 s after a run: it finalises every
    module of NumPy, SciPy, pyamg and Taichi one by one, and its objects, for a process
    about to end.  Once main has returned, everything of the run is written, flushed and
    closed (the files by io/output.py's atomic writes, the video, logs and lock by their
    own writers before main returns; none is left to garbage collection), so it skips
    that: Taichi's program is ended first (:func:`..sph.runtime.shutdown_taichi`: it
    writes the offline cache then), the ``atexit`` functions run, the standard streams
    are flushed, then ``os._exit``.  Only with no other thread alive (a thread still
    running is waited for by the usual exit, as without this) and never for ``main``
    called from Python (the tests, the API); any failure on the way falls back to the
    usual exit.  Measured in benchmarks/startup_ab.py (benchmarks/HISTORY.md)."""
    code = main()
    code = 0 if code is None else int(code)
    try:
        import atexit
        import os
        import threading

        if threading.active_count() != 1:
            sys.exit(code)
        from ..sph.runtime import shutdown_taichi

        shutdown_taichi()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
    except SystemExit:
        raise
    except BaseException as exc:   # (a Ctrl-C in Taichi's cache write, a full disk...)
        try:
            print(f"rti-taichi: warning: the quick exit failed ({type(exc).__name__}: "
                  f"{' '.join(str(exc).split())[:200]}); exiting the usual way",
                  file=sys.stderr)
        except Exception:   # (no stderr to say it on)
            pass
        sys.exit(code)
    os._exit(code)


if __name__ == "__main__":
    console_main()
