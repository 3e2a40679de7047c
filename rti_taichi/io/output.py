"""Run-folder I/O: atomic writes, the record of what this program wrote, safe reads.

Every file is written atomically -- to a temporary name in the same folder, flushed,
then renamed over the target -- so a crash or SIGKILL never leaves a half-written file
under a final name (``os.replace`` is atomic on POSIX).  Temporary names start with
:data:`TMP_PREFIX`, a prefix nobody else uses, so that clean-up after a kill touches
only this program's own leftovers.

Ownership.  A run folder is one this program created and marked: :data:`MARKER` (JSON:
the program's name, a run id) is its first file.  Every file written into a marked
folder (or into a sub-folder of one, up to :data:`OWNER_DEPTH` levels) is recorded in
its :data:`MANIFEST` -- relative path, size and mtime -- just before it appears under its
final name.  ``--overwrite`` deletes only files that the manifest lists *with the size
and mtime recorded*; anything else in the folder is a user's (see :mod:`runfolder`).

Reading.  Everything read back (tables, arrays) goes through :func:`read_csv` and
:func:`load_npz`, which raise :class:`DataError` -- one line naming the file and the
cause -- for a truncated, empty or foreign file.  Arrays are never unpickled
(``allow_pickle=False``): a run folder received from someone else cannot run code.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
import threading
import zipfile
from pathlib import Path

import numpy as np

PROGRAM = "rti-taichi"
TMP_PREFIX = ".rti-taichi-tmp-"
MARKER = ".rti-taichi-run.json"
MANIFEST = ".rti-taichi-manifest.jsonl"
LOCK_NAME = ".rti-taichi.lock"
# the program's own bookkeeping files: always this program's in a marked folder
OWN_FILES = (MARKER, MANIFEST, LOCK_NAME)
# how far above a written file its run folder may be: RUN/frames/frame_00000.png is
# one level down; two leaves room for e.g. RUN/rerender/frames/
OWNER_DEPTH = 3


class DataError(ValueError):
    """A file this program reads is missing, truncated or not what it should be (a user
    error: the CLI prints one line and exits 2)."""


def _file_mode() -> int:
    """The mode an ordinary open() would give a new file (0666 less the umask):
    mkstemp's private 0600 would hide results from colleagues on a shared cluster."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_MODE = _file_mode()
_manifest_lock = threading.Lock()  # the loop's thread and the writer's both record


# ------------------------------------------------------------------- ownership
def owning_run_folder(path) -> Path | None:
    """The marked run folder holding ``path`` (itself, or a parent up to OWNER_DEPTH
    levels above it), or None."""
    folder = Path(path).parent
    for _ in range(OWNER_DEPTH):
        if (folder / MARKER).is_file():
            return folder
        if folder.parent == folder:
            break
        folder = folder.parent
    return None


def record(path, st: os.stat_result | None = None) -> None:
    """Note in the owning run folder's manifest that this program wrote ``path`` with
    the size and mtime of ``st`` (default: the file as it is now)."""
    path = Path(path)
    root = owning_run_folder(path)
    if root is None:
        return
    st = st or os.stat(path)
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root))
    line = json.dumps({"path": rel, "size": st.st_size, "mtime_ns": st.st_mtime_ns}) + "\n"
    with _manifest_lock, open(root / MANIFEST, "a") as f:
        f.write(line)


def read_manifest(root) -> dict[str, set[tuple[int, int]]]:
    """Relative path -> every (size, mtime_ns) this program gave it.  Lines that do not
    parse (a write cut short by a kill) are skipped: their file then counts as not
    ours, which is the safe side."""
    out: dict[str, set[tuple[int, int]]] = {}
    try:
        text = (Path(root) / MANIFEST).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return out
    for line in text.splitlines():
        try:
            e = json.loads(line)
            out.setdefault(str(e["path"]), set()).add((int(e["size"]), int(e["mtime_ns"])))
        except (ValueError, KeyError, TypeError):
            continue
    return out


# ---------------------------------------------------------------------- writing
def tmp_path(path) -> Path:
    """A fresh, unique temporary sibling of ``path``, keeping its suffix (some writers
    pick the format by it); the caller creates it (see :func:`commit`)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX, suffix="-" + path.name)
    os.close(fd)
    return Path(tmp)


def commit(tmp, path) -> Path:
    """Record ``tmp`` (complete, flushed) under the name ``path``, then rename it there."""
    os.chmod(tmp, _MODE)
    record(path, os.stat(tmp))
    os.replace(tmp, path)
    return Path(path)


def atomic_write_bytes(path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX, suffix="-" + path.name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        return commit(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # (a write on an fd)
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


_atomic_write_bytes = atomic_write_bytes   # (older name, used across the package)


def write_text(path, text: str) -> Path:
    return atomic_write_bytes(Path(path), text.encode("utf-8"))


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return float(o)


def write_json(path, obj) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=False,
                                       default=_json_default) + "\n")


def save_npz(path, **arrays) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return atomic_write_bytes(Path(path), buf.getvalue())


def save_figure(fig, path, **savefig_kwargs) -> Path:
    """A Matplotlib figure, rendered in memory, written atomically (format by suffix)."""
    path = Path(path)
    buf = io.BytesIO()
    savefig_kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    fig.savefig(buf, **savefig_kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def write_csv(path, columns: list[str], rows: list[dict]) -> Path:
    """The whole table rewritten atomically (tables are at most a few thousand rows)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v)
                    for k, v in r.items()})
    return write_text(path, buf.getvalue())


# ---------------------------------------------------------------------- reading
def read_text(path, what: str = "file") -> str:
    """UTF-8 text of ``path``; DataError naming it if absent, unreadable or not text."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise DataError(f"{path}: is a folder, expected a {what}") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def read_csv(path, required: tuple[str, ...] = (), min_rows: int = 0) -> list[dict]:
    """A table written by :func:`write_csv`, numbers as floats.  DataError (one line
    naming the file) for a missing or truncated file, a missing column, a ragged row,
    or fewer than ``min_rows`` rows."""
    path = Path(path)
    text = read_text(path, "table")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        rows = list(reader)
    except csv.Error as exc:
        raise DataError(f"{path}: not a CSV table ({exc})") from None
    if not header:
        raise DataError(f"{path}: empty (no header line)")
    missing = [c for c in required if c not in header]
    if missing:
        raise DataError(f"{path}: no column {', '.join(missing)} (truncated, or not this "
                        f"program's table?)")
    out = []
    for k, r in enumerate(rows, start=2):
        if None in r or any(v is None for v in r.values()):
            raise DataError(f"{path}: line {k} has {len([v for v in r.values() if v is not None])}"
                            f" fields, the header {len(header)} (truncated?)")
        conv = {}
        for key, v in r.items():
            try:
                conv[key] = float(v)
            except (TypeError, ValueError):
                conv[key] = v
        out.append(conv)
    for key in required:
        for k, r in enumerate(out, start=2):
            if not isinstance(r[key], float):
                raise DataError(f"{path}: line {k}: {key} = {r[key]!r:.40} is not a number")
    if len(out) < min_rows:
        raise DataError(f"{path}: {len(out)} data row{'s' if len(out) != 1 else ''}, at "
                        f"least {min_rows} needed")
    return out


_NPZ_ERRORS = (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile,
               zipfile.LargeZipFile, RuntimeError)


def load_npz(path, keys: tuple[str, ...] = (), what: str = "array file") -> dict:
    """Every array of an ``.npz`` file, loaded now (never unpickled).  DataError naming
    the file for a missing, truncated or foreign file or a missing key."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: {what} not found")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:1] == b"\x80":   # the pickle protocol's first byte
        raise DataError(f"{path}: a pickle, not an .npz {what}; pickles are never loaded")
    if head != b"PK\x03\x04":
        raise DataError(f"{path}: damaged {what} (not an .npz archive"
                        f"{', empty' if not head else ''})")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            missing = [k for k in keys if k not in names]
            if missing:
                raise DataError(f"{path}: no {', '.join(missing)} in this {what} (not "
                                f"written by this program?)")
            return {k: z[k] for k in z.files}
    except DataError:
        raise
    except _NPZ_ERRORS as exc:
        cause = "an array holds Python objects, never loaded" if "pickle" in str(exc) \
            else f"{type(exc).__name__}: {str(exc)[:100]}"
        raise DataError(f"{path}: damaged {what} ({cause})") from None


def finite_scalar(z: dict, key: str, path) -> float:
    """``z[key]`` as a finite float (DataError otherwise)."""
    try:
        v = float(np.asarray(z[key]).reshape(()))
    except (KeyError, TypeError, ValueError):
        raise DataError(f"{path}: {key} is not a number") from None
    if not math.isfinite(v):
        raise DataError(f"{path}: {key} = {v} is not finite")
    return v


def is_own(path) -> bool:
    """Did this program write ``path`` as it is now?  True only for a regular file (not
    a symlink) inside a marked run folder whose manifest lists its current size and
    mtime, or for the folder's own bookkeeping files and this program's temporaries."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    import stat as _stat
    if not _stat.S_ISREG(st.st_mode):
        return False
    root = owning_run_folder(path)
    if root is None:
        return False
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root))
    if rel in OWN_FILES or path.name.startswith(TMP_PREFIX):
        return True
    return (st.st_size, st.st_mtime_ns) in read_manifest(root).get(rel, ())


def remove_own(path) -> bool:
    """Delete ``path`` if and only if :func:`is_own`; returns whether it was deleted."""
    if is_own(path):
        os.unlink(path)
        return True
    return False
