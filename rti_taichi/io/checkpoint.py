"""Checkpoints: the state a resumed run needs to repeat an uninterrupted one bit for bit,
in formats that cannot execute code.

A checkpoint is two files in ``RUN/checkpoints/``, written in this order:

* ``ckpt_<step>.npz`` -- the arrays (positions, velocities, pressure, particle ids, the
  CSR matrix the PPE's AMG hierarchy was built from), read with ``allow_pickle=False``;
* ``ckpt_<step>.json`` -- scalars, the diagnostics rows so far, the run's configuration,
  a SHA-256 of the configuration's identity keys, a SHA-256 of the ``.npz`` and one of
  its own content (a flipped byte inside a value still parses as JSON).

The JSON is written last, so a checkpoint counts only once both files are complete and
the checksum matches: a damaged newest checkpoint (truncated, emptied, a byte flipped)
is reported and the previous one used -- that is why two are kept.

A pickle found in ``checkpoints/`` (an older release wrote them, or someone planted one)
is refused by its name and never opened: run folders are shared, and unpickling runs
whatever code the file names.

Resume compares the folder's configuration with the checkpoint's on every *identity*
key -- all but ``time.*``, ``output.*`` and the step-control and solver-tolerance keys of
:data:`RESUME_MUTABLE`, which change how the run proceeds, not the case it computes --
and refuses a mismatch naming the key.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from ..config import flatten
from . import output
from .output import DataError

FORMAT = "rti-taichi-checkpoint"
VERSION = 1
KEEP = 2                 # checkpoints kept: a crash during a write still leaves one
_NAME = re.compile(r"ckpt_(\d{8})\.json")
# never opened, whatever they hold: the suffixes pickle files go by
PICKLE_SUFFIXES = (".pkl", ".pickle", ".pck")
# keys that may change between the sessions of one run (the README's "Robust runs"):
# when and what is written, how long it runs, how big a step it takes, how exactly the
# PPE is solved, when the watchdog stops it.  Everything else is the run's identity.
RESUME_MUTABLE = ("time.", "output.", "solver.cfl", "solver.viscous_coeff",
                  "solver.viscous_substeps",
                  "solver.force_coeff", "solver.capillary_coeff", "solver.dt_max",
                  "solver.dt_fixed", "solver.ppe_tol", "solver.ppe_maxiter",
                  "solver.amg_rebuild_every", "solver.amg_rebuild_iters",
                  "solver.max_speed_factor", "solver.ppe_fail_limit", "solver.stop_at_wall")
# output keys that may not change all the same: the video of the run goes on with frames
# of the first session's size and field
RESUME_FIXED_OUTPUT = ("output.frame_height", "output.right_field", "output.video")


# a checkpoint's "ended": None while the run goes on, or how it stopped for good there
ENDINGS = (None, "stopped_at_wall")


class CheckpointError(DataError):
    """No usable checkpoint, a pickle, or a configuration that does not match."""




def is_mutable(key: str) -> bool:
    """May ``key`` (dotted) change when a run is resumed?"""
    if key in RESUME_FIXED_OUTPUT:
        return False
    return any(key == m or (m.endswith(".") and key.startswith(m)) for m in RESUME_MUTABLE)


def identity(config: dict) -> dict:
    """The dotted identity keys of a configuration mapping and their values."""
    return {k: v for k, v in sorted(flatten(config).items()) if not is_mutable(k)}


def identity_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(identity(config), sort_keys=True).encode()).hexdigest()


def mismatches(stored: dict, current: dict) -> list[tuple[str, object, object]]:
    """(key, stored value, current value) of the identity keys that differ.  A key the
    stored configuration lacks (written by a release before the key existed, e.g.
    case.dim) counts as holding its default, which is what that release ran with."""
    from ..config.schema import Config

    defaults = identity(Config().to_dict())
    a, b = identity(stored), identity(current)
    a = {**{k: v for k, v in defaults.items() if k not in a}, **a}
    return [(k, a.get(k), b.get(k)) for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]


# ---------------------------------------------------------------------- writing
def save(folder: Path, state: dict, config: dict) -> Path:
    """Write ``state`` (as Simulation.get_state() plus rows and frame_index) as
    checkpoint ``ckpt_<step>``; returns the JSON's path."""
    folder = Path(folder)
    step = int(state["step"])
    stem = folder / f"ckpt_{step:08d}"
    arrays = {"x": state["x"], "v": state["v"], "p": state["p"], "ids": state["ids"]}
    ppe = state["ppe"]
    ppe_meta = {k: ppe[k] for k in ("sparse", "steps_since_build", "last_iterations")}
    # the stored matrix is the one the hierarchy was built on (isph/pressure.py's state());
    # absent in an earlier release's checkpoint, whose matrix is the full one
    ppe_meta["built_on_matrix"] = bool(ppe.get("built_on_matrix", False))
    ppe_meta["shape"] = None
    if ppe["matrix"] is not None:
        data, indices, indptr, shape = ppe["matrix"]
        arrays.update(ppe_data=data, ppe_indices=indices, ppe_indptr=indptr)
        ppe_meta["shape"] = [int(shape[0]), int(shape[1])]
    data = output.npz_bytes(**arrays)   # hashed here, not read back from the disk
    npz = output.atomic_write_bytes(stem.with_suffix(".npz"), data)
    meta = {"format": FORMAT, "version": VERSION, "program": output.PROGRAM,
            "npz": npz.name, "npz_sha256": hashlib.sha256(data).hexdigest(),
            "n_particles": int(len(state["x"])), "step": step, "t": float(state["t"]),
            "max_speed": float(state["max_speed"]), "max_acc": float(state["max_acc"]),
            "ppe_failures": int(state["ppe_failures"]), "ppe": ppe_meta,
            "frame_index": int(state["frame_index"]), "rows": state["rows"],
            "ended": state.get("ended"),
            # whether the run renders frames (None: not said, as before this release)
            "rendered": state.get("rendered"),
            "config_sha256": identity_hash(config), "config": config}
    # over what the file will hold: write_json stores a NaN (a diagnostics value that
    # could not be computed) as null, and the check is made on the parsed file
    meta["json_sha256"] = _content_hash(output.json_ready(meta))
    return output.write_json(stem.with_suffix(".json"), meta)


def _content_hash(meta: dict) -> str:
    """SHA-256 of the JSON content without its own checksum, in a canonical form (so
    that it is the parsed values that are checked, not their layout)."""
    body = {k: v for k, v in meta.items() if k != "json_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, allow_nan=True).encode()).hexdigest()


def _rows_with_nan(rows):
    """The diagnostics rows as the run had them: a null is a NaN written as strict JSON
    (diagnostics.row gives numbers and strings, never None)."""
    if not isinstance(rows, list):
        return rows
    return [{k: (math.nan if v is None else v) for k, v in r.items()}
            if isinstance(r, dict) else r for r in rows]


def _checksum_holds(meta: dict) -> bool:
    """The JSON's checksum matches its content -- or, for a checkpoint of a release
    before 2026-12-22, which hashed its rows' NaN values before they were written as
    null, the content with those nulls read as NaN."""
    want = meta.get("json_sha256")
    if want == _content_hash(meta):
        return True
    return "rows" in meta and want == _content_hash(dict(meta, rows=_rows_with_nan(meta["rows"])))


def rotate(folder: Path, newest_step: int) -> None:
    """Keep the KEEP newest checkpoints up to ``newest_step``; delete older ones that
    this program wrote (a damaged or foreign file is left alone, and so are checkpoints
    past ``newest_step``: those are damaged ones a resume fell back over, which this
    run rewrites when it reaches their step)."""
    steps = sorted(s for s, _ in listing(folder) if s <= newest_step)
    for s in steps[:-KEEP]:
        for suffix in (".json", ".npz"):
            output.remove_own(Path(folder) / f"ckpt_{s:08d}{suffix}")


# ---------------------------------------------------------------------- reading
def listing(folder: Path) -> list[tuple[int, Path]]:
    """(step, JSON path) of the checkpoints in ``folder``, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    out = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.fullmatch(p.name))]
    return sorted(out)


def pickles(folder: Path) -> list[Path]:
    """Pickle files in ``folder`` (by name only: they are never opened)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in PICKLE_SUFFIXES)


def refuse_pickles(run_dir: Path) -> None:
    found = pickles(Path(run_dir) / "checkpoints")
    if found:
        raise CheckpointError(
            f"{found[0]} is a pickle; rti-taichi never opens pickles (loading one can run "
            f"any code) and has written checkpoints as .npz + .json since 0.2: remove it "
            f"and start the run again")


def _need(cond: bool, path: Path, what: str) -> None:
    if not cond:
        raise DataError(f"{path}: damaged checkpoint ({what})")


def load(json_path: Path, columns: list[str] | None = None) -> dict:
    """One checkpoint, checked (DataError naming the file and what is wrong); with
    ``columns``, every diagnostics row must have exactly those keys."""
    json_path = Path(json_path)
    try:
        meta = json.loads(output.read_text(json_path, "checkpoint"))
    except (ValueError, RecursionError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"{json_path}: damaged checkpoint (not JSON: "
                        f"{str(exc)[:80]})") from None
    _need(isinstance(meta, dict) and meta.get("format") == FORMAT, json_path, "not a checkpoint")
    _need(meta.get("version") == VERSION, json_path, f"format version {meta.get('version')!r:.20}")
    _need(_checksum_holds(meta), json_path, "checksum mismatch")
    try:
        name = str(meta["npz"])
        _need(name == json_path.with_suffix(".npz").name, json_path, "npz name")
        npz = json_path.with_name(name)
        try:
            digest = hashlib.sha256(npz.read_bytes()).hexdigest()
        except OSError:
            raise DataError(f"{npz}: checkpoint arrays missing") from None
        _need(digest == meta["npz_sha256"], npz, "checksum mismatch")
        z = output.load_npz(npz, ("x", "v", "p", "ids"), "checkpoint")
        n = int(meta["n_particles"])
        x, v, p, ids = z["x"], z["v"], z["p"], z["ids"]
        # the dimension is the stored configuration's (checkpoints of releases before
        # 3-D have no case.dim: 2-D)
        case = meta["config"].get("case", {}) if isinstance(meta.get("config"), dict) else {}
        dim = case.get("dim", 2) if isinstance(case, dict) else 2
        _need(dim in (2, 3) and x.shape == (n, dim) and v.shape == (n, dim)
              and p.shape == (n,) and ids.shape == (n,), npz, "array shapes")
        _need(x.dtype.kind == "f" and v.dtype.kind == "f" and p.dtype.kind == "f"
              and ids.dtype.kind in "iu", npz, "array types")
        _need(np.array_equal(np.sort(ids), np.arange(n)), npz, "particle ids")
        _need(bool(np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(p).all()),
              npz, "non-finite values")
        ppe = dict(meta["ppe"])
        matrix = None
        if ppe.pop("shape") is not None:
            import scipy.sparse as sp
            shape = tuple(int(s) for s in meta["ppe"]["shape"])
            try:
                m = sp.csr_matrix((z["ppe_data"], z["ppe_indices"], z["ppe_indptr"]),
                                  shape=shape)
                m.check_format(full_check=True)
            except (KeyError, ValueError, TypeError):
                raise DataError(f"{npz}: damaged checkpoint (PPE matrix)") from None
            # the PPE has one row per particle (a hand-edited shape reached the AMG setup)
            _need(shape == (n, n), npz, f"PPE matrix shape {shape} for {n} particles")
            matrix = (z["ppe_data"], z["ppe_indices"], z["ppe_indptr"], shape)
        ppe["matrix"] = matrix
        for key in ("steps_since_build", "last_iterations"):
            _need(type(ppe.get(key)) is int and ppe[key] >= 0, json_path, f"ppe.{key}")
        for key in ("sparse", "built_on_matrix"):
            _need(type(ppe.get(key, True)) is bool, json_path, f"ppe.{key}")
        rows = meta["rows"]
        _need(isinstance(rows, list) and all(isinstance(r, dict) for r in rows), json_path,
              "rows")
        rows = _rows_with_nan(rows)
        if columns is not None:
            _need(all(list(r) == list(columns) for r in rows), json_path, "row columns")
        state = {"x": x, "v": v, "p": p, "ids": ids, "t": float(meta["t"]),
                 "step": int(meta["step"]), "max_speed": float(meta["max_speed"]),
                 "max_acc": float(meta["max_acc"]),
                 "ppe_failures": int(meta["ppe_failures"]), "ppe": ppe, "rows": rows,
                 "frame_index": int(meta["frame_index"]), "config": meta["config"],
                 # absent before this release: None, the run goes on
                 "ended": meta.get("ended"),
                 # absent before this release: None, told by the frames on disk
                 "rendered": meta.get("rendered"),
                 "config_sha256": str(meta["config_sha256"])}
    except (KeyError, TypeError, AttributeError, ValueError, OverflowError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"{json_path}: damaged checkpoint (missing or wrong "
                        f"{str(exc)[:80]})") from None
    _need(state["frame_index"] >= 0 and state["step"] >= 0 and np.isfinite(state["t"])
          and state["t"] >= 0 and state["ppe_failures"] >= 0, json_path,
          "negative or non-finite counters")
    # the time step is chosen from these (a max_acc of 1e308 made a step count divide by
    # zero); the watchdog's own bounds are far below 1e300
    _need(all(np.isfinite(state[k]) and 0 <= state[k] < 1e300
              for k in ("max_speed", "max_acc")), json_path, "max_speed / max_acc")
    # a frame is drawn at a diagnostics row (output.every), never more often
    _need(state["frame_index"] <= len(state["rows"]), json_path,
          "frame_index beyond one frame a diagnostics row")
    _need(state["ended"] in ENDINGS, json_path, f"ended: {str(state['ended'])[:40]!r}")
    _need(state["rendered"] in (None, True, False), json_path, "rendered")
    _need(_NAME.fullmatch(json_path.name) and int(json_path.name[5:13]) == state["step"],
          json_path, "step differs from its name")
    _need(isinstance(state["config"], dict)
          and identity_hash(state["config"]) == state["config_sha256"], json_path,
          "configuration hash mismatch")
    return state


def latest(run_dir: Path, columns: list[str] | None = None
           ) -> tuple[Path, dict, list[tuple[Path, str]]] | None:
    """The newest checkpoint that loads and checks, as (JSON path, state, damaged): the
    damaged newer ones passed over, each with its problem, left where they are (the
    caller sets them aside with :func:`set_aside` once it has decided to resume: a
    resume refused for another reason must leave the folder as it found it).  None if
    there is none at all; CheckpointError if there are some but none is usable, or a
    pickle is present."""
    run_dir = Path(run_dir)
    refuse_pickles(run_dir)
    found = listing(run_dir / "checkpoints")
    damaged = []
    for _, path in reversed(found):
        try:
            state = load(path, columns)
        except DataError as exc:
            damaged.append((path, str(exc)))
            continue
        return path, state, damaged
    if damaged:
        raise CheckpointError(f"no usable checkpoint in {run_dir / 'checkpoints'} "
                              f"({'; '.join(m for _, m in damaged[:2])})")
    return None


def set_aside(damaged: list[tuple[Path, str]], resumed_from: Path, warn=None) -> None:
    """Rename the damaged checkpoints :func:`latest` passed over to
    ``ckpt_<step>.damaged.json``/``.npz``: not deleted -- someone may want to look -- and
    out of the way of the rewrite when the resumed run reaches their step."""
    for bad, problem in damaged:
        aside = _set_aside(bad)
        if warn:
            warn(f"{problem}; set aside as {aside}, resuming from {resumed_from.name}")


def _set_aside(json_path: Path) -> str:
    """Rename a damaged checkpoint's two files to ``<stem>.damaged[-k].<suffix>``."""
    k, tag = 1, "damaged"
    while any(json_path.with_name(f"{json_path.stem}.{tag}{s}").exists()
              for s in (".json", ".npz")):
        k += 1
        tag = f"damaged-{k}"
    for suffix in (".json", ".npz"):
        src = json_path.with_suffix(suffix)
        if os.path.lexists(src):
            os.rename(src, json_path.with_name(f"{json_path.stem}.{tag}{suffix}"))
    return f"{json_path.stem}.{tag}.json/.npz"


def check_config(json_path: Path, state: dict, config: dict) -> None:
    """Refuse to resume ``state`` under ``config`` if an identity key differs."""
    diff = mismatches(state["config"], config)
    if diff:
        key, was, now = diff[0]
        more = f" (and {len(diff) - 1} more key{'s' if len(diff) > 2 else ''})" \
            if len(diff) > 1 else ""
        raise CheckpointError(
            f"--resume: {key} is {now!r:.60} in the run's configuration but {was!r:.60} in "
            f"{json_path.name}, whose state was computed with it{more}; only time, output "
            f"and step-control keys may change on resume: restore the value or start a "
            f"new run")
