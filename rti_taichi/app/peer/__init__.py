"""``rti-taichi peer gerris CASE|RUN_DIR``: the same case, re-run by a grid VOF solver.

Gerris (``gerris2D``, Popinet's adaptive quadtree VOF solver; Debian package ``gerris``,
which needs ``openmpi-bin`` to start) is an independent judge of a run: a different
discretisation (finite volumes on an adaptive grid, a sharp VOF interface) of the same
equations.  This command writes the Gerris input for a case *from its resolved
configuration* (:func:`gfs_text`), runs it serially in the output folder and converts
what Gerris writes into the files our runs have, so ``rti-taichi compare`` can hold the
two side by side.

Output folder (default ``renders/<name>_gerris_L<level>``, made and marked as a peer
folder, which ``run --overwrite`` does not replace, nor ``peer --overwrite`` an SPH run:
:func:`rti_taichi.io.runfolder.prepare_folder`)::

    config.yaml          the resolved configuration the input was generated from
    <name>_L<level>.gfs  the Gerris input
    diagnostics.csv      t_star, y_spike, y_bubble (m), cells: a row every output.every
    interface_t<T>.csv   the interface at each snapshot time (segment,x,y in m; the
                         format of rti_taichi.analysis.interface)
    gerris.log           Gerris' stderr (time steps, projection statistics, timing)
    summary.json         status, wall time, Gerris CPU time, steps, cells, level, version

The translation (every number in the input's header comment):

* **Boxes.**  Gerris tiles the domain with unit squares (``GfsBox``), so the box must be
  a whole number of squares of side ``s = min(W, H)`` (H/W or W/H a whole number; else
  refused).  Boxes are numbered row by row from the bottom left and joined by
  ``GfsGEdge`` (``i j right`` / ``i j top``); periodic sides join the last box of each row
  to its first (a one-box row: ``k k right``).
* **Units.**  Length s, time ``sqrt(W/g)`` (the project's t*, so Gerris' t *is* t*; 1 s
  when g = 0), density rho_light: Gerris sees rho = rho/rho_light, mu' = mu tau /
  (rho_light s^2), sigma' = sigma tau^2 / (rho_light s^3), g' = g tau^2 / s.  A Gerris
  coordinate X (box 1 spans [-0.5, 0.5]) is the physical x = (X + 0.5) s.
* **Phases.**  T = volume fraction of the heavy fluid (``VariableTracerVOFHeight``),
  initialised from the case's interface function (``InitFraction``: heavy where it is
  positive): rti ``y - eta(x)`` with the configured shape, stratified ``mean - y``,
  droplet ``R - |r - r_c|``.  Density and viscosity follow the filtered tracer T1
  (``VariableFiltered T1 T 1``), arithmetic means as in Gerris' own examples; surface
  tension, when sigma > 0, is ``SourceTension`` with the height-function curvature
  (``VariableCurvature``).
* **Walls.**  A Gerris box side without a neighbour is a slip wall (zero normal
  velocity); a no-slip wall adds ``BcDirichlet`` of the tangential component (V on the
  left and right, U on the bottom and top).  The top and bottom are always no-slip walls.
* **Grid.**  ``Refine`` to ``level`` within 8 finest cells of the initial interface and to
  ``min_level`` elsewhere, then ``AdaptGradient`` of T (cmax 1e-3) and
  ``AdaptVorticity`` (cmax 1e-2) between the two at every step.  The default level is
  the coarsest whose cells are no larger than the run's particle spacing (60 across:
  level 6, 64 cells per H); the default ``min_level`` is ``min(level - 1, 5)``, the
  choice of both hand-written inputs this replaces (level 5 away from the interface at
  levels 6 and 7): the two criteria refine wherever T varies or the flow turns, so the
  coarse cells hold quiescent fluid only.
* **Time step.**  At most 0.64 finest cells per sqrt(g W) (:func:`time_step_cap`;
  0.01 t* at level 6, 0.005 at level 7), or ``solver.dt_max`` if smaller.  Gerris' own
  CFL limit follows the flow's speed, which is near zero while the perturbation grows
  from rest, and let the step reach the output interval: measured on the benchmark at
  level 6, the tips moved by up to 0.0097 H between that and this cap, and by at most
  0.0015 H when the cap is halved.
* **What is not translated**: a 3-D case (``case.dim: 3``: refused in one line; this
  command writes gerris2D inputs), the SPH discretisation (``resolution.nx`` only picks the
  default level; ``solver.*`` keys except ``solver.dt_max``) and ``case.layout``: a
  layout says where SPH particles start, not what the fluid is -- Gerris initialises
  the exact volume fractions of the same interface or drop, which every layout
  approximates.  ``solver.stop_at_wall`` is an SPH guard (the particle tip near the
  wall); Gerris runs to t_end.

The interface (:func:`interface_from_fraction`): Gerris writes the leaf cells' centres
and T at every output time (``OutputSimulation`` in text format, to temporary files of
this program that are read and removed as they appear); a cell's level follows from its
centre (:func:`leaf_levels`), the cells are injected into a uniform grid of the finest
cells (a coarse leaf fills its block: it holds one phase), and the 0.5 level of T,
linearly interpolated between cell centres, is contoured with contourpy as our own
interface is (:func:`rti_taichi.analysis.interface.contour_lines`).  A border of nodes
on the box edges makes the contour reach them: at a wall the value of the cell next to
it (no gradient across it: the 90-degree contact of Gerris' default VOF boundary),
across a periodic side the mean of the two cells it separates (the linear
interpolation across it).  For a flat interface this level is within (3/2 - sqrt 2) h
= 0.086 h of the exact one (h the finest cell; exact when the interface passes a cell
centre or face): tests/test_peer.py.  The tips are the lowest and highest points of
that contour.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path


from ...config import Config, load_config
from ...io import output
# the package's names: the translation, the reading of Gerris' output, the run
from .gfs import (EXE, EXIT_FAILED, INSTALL_HINT, Boxes, box_layout,  # noqa: F401
                  default_level, default_min_level, gfs_text)
from .fields import fraction_grid, interface_from_fraction, parse_field  # noqa: F401
from .run import PeerRun  # noqa: F401


# =================================================================== the CLI
def add_peer_parser(sub) -> None:
    from ..cli import output_option
    p = sub.add_parser("peer", help="re-run a case with an independent grid solver "
                       "(Gerris) and write its outputs as a run folder",
                       description="Write the Gerris input of a case from its resolved "
                       "configuration, run gerris2D serially and write diagnostics.csv, "
                       "interface_t<T>.csv and summary.json; compare with rti-taichi "
                       "compare RUN_DIR PEER_DIR.")
    p.add_argument("solver", choices=("gerris",), help="the peer solver")
    p.add_argument("config", metavar="CASE|RUN_DIR",
                   help="a case file, a packaged case name, or a run folder (its config.yaml)")
    p.add_argument("--level", type=int, help="finest quadtree level at the interface "
                   "(2^L cells per box side; default: the coarsest no coarser than the "
                   "particle spacing)")
    p.add_argument("--min-level", type=int, help="level away from the interface "
                   "(default min(L-1, 5))")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a key (dotted path, YAML value)")
    output_option(p, "output folder (default renders/<name>_gerris_L<level>)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output folder of rti-taichi")
    p.add_argument("--dry-run", action="store_true",
                   help="print the Gerris input and exit (nothing is written or run)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--executable", default=EXE, metavar="EXE",
                   help=f"the Gerris executable (default {EXE})")


def load_case(arg: str, overrides: list[str]) -> Config:
    """The configuration ``peer gerris ARG`` means: a run folder's config.yaml, a case
    file or a packaged case name."""
    from ..casefile import case_file

    from ...io.runfolder import expand_user

    path = expand_user(arg)
    if path.is_dir():
        cfg_path = path / "config.yaml"
        if not cfg_path.is_file():
            raise output.DataError(f"{path} is a folder without config.yaml (not a run "
                                   f"folder)")
        return load_config(cfg_path, overrides)
    return load_config(case_file(arg), overrides)


def _adopt_earlier_peer_folder(folder: Path) -> None:
    """Earlier releases marked a peer folder as a run folder: one whose summary.json
    says Gerris wrote it is marked as the peer folder it is, so that --overwrite may
    replace it (an SPH run, or a folder without that summary, is left as it is)."""
    from ...io.runfolder import read_marker, write_marker

    if read_marker(folder, "run") is None:
        return
    summary = output.read_json_record(folder / "summary.json", "summary") or {}
    if summary.get("solver") == "gerris" and not (folder / "checkpoints").exists():
        write_marker(folder, "peer")


def cmd_peer(args) -> int:
    from ...io.runfolder import prepare_folder, resolve

    cfg = load_case(args.config, args.overrides)
    level = default_level(cfg) if args.level is None else args.level
    min_level = default_min_level(level) if args.min_level is None else args.min_level
    text = gfs_text(cfg, level, min_level)         # every refusal before anything exists
    if args.dry_run:
        sys.stdout.write(text)
        return 0
    exe = shutil.which(args.executable)
    if exe is None:
        there = Path(args.executable).expanduser()
        why = ("is not an executable file" if there.is_file() else
               f"not found: {INSTALL_HINT}")
        print(f"rti-taichi: error: {args.executable} {why}", file=sys.stderr)
        return EXIT_FAILED
    folder = Path(args.output) if args.output else \
        Path("renders") / f"{cfg.name}_gerris_L{level}"
    if args.overwrite:
        _adopt_earlier_peer_folder(folder)
    lock = prepare_folder(folder, args.overwrite, False, kind="peer")
    folder = resolve(folder)
    with lock:
        output.write_text(folder / "config.yaml", cfg.to_yaml())
        gfs_name = f"{cfg.name}_L{level}.gfs"
        output.write_text(folder / gfs_name, text)
        print(f"gerris: {cfg.name} at level {level} (min {min_level}) to t* = "
              f"{cfg.time.t_end:g} in {folder}", file=sys.stderr)
        run = PeerRun(cfg, folder, level, min_level, exe, progress=not args.quiet,
                      log=lambda m: print(m, file=sys.stderr))
        code = run.execute(gfs_name)
    s = output.read_json(folder / "summary.json", "summary")
    print(f"gerris {s['status']}: {s['diagnostics_rows']} diagnostics rows, "
          f"{len(s['interface_times'])} interfaces, {s['wall_s']:.1f} s wall"
          + (f", {s['cells_mean']} cells on average" if s.get("cells_mean") else "")
          + (f" ({s['reason']})" if s["reason"] else "") + f"; wrote {folder}",
          file=sys.stderr)
    return code
