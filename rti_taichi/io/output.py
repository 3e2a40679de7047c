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
import stat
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
# the largest text or table this program reads back (a diagnostics table of the longest
# allowed run is ~60 MB); a file beyond it -- a sparse file, a FIFO -- is refused unread
MAX_READ_BYTES = 256 << 20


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


def open_no_follow(path: Path, flags: int) -> int:
    """An fd of ``path`` that is a regular file (created if O_CREAT), never through a
    symlink: a shared run folder may hold a link to a user's file under one of our
    names."""
    fd = os.open(path, flags | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), _MODE)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise DataError(f"{path}: not a regular file")
    return fd


# the manifests this process has read or written: root -> (size read up to, entries);
# re-read when the file's size is not what this process left it at
_manifests: dict[str, tuple[int, dict]] = {}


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
    with _manifest_lock:
        entries = read_manifest(root)
        fd = open_no_follow(Path(root) / MANIFEST, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        try:
            os.write(fd, line.encode())
            size = os.fstat(fd).st_size
        finally:
            os.close(fd)
        entries.setdefault(rel, set()).add((st.st_size, st.st_mtime_ns))
        _manifests[os.path.abspath(root)] = (size, entries)


def read_manifest(root) -> dict[str, set[tuple[int, int]]]:
    """Relative path -> every (size, mtime_ns) this program gave it.  Lines that do not
    parse (a write cut short by a kill) are skipped: their file then counts as not
    ours, which is the safe side."""
    key = os.path.abspath(root)
    path = Path(root) / MANIFEST
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        _manifests.pop(key, None)
        return {}
    if not stat.S_ISREG(st.st_mode):
        return {}   # a symlink or a FIFO under our name: nothing is ours
    cached = _manifests.get(key)
    if cached and cached[0] == st.st_size:
        return cached[1]
    out: dict[str, set[tuple[int, int]]] = {}
    if st.st_size > MAX_READ_BYTES:
        return out
    fd = open_no_follow(path, os.O_RDONLY)
    with os.fdopen(fd, "rb") as f:
        text = f.read().decode("utf-8", errors="replace")
    for line in text.splitlines():
        try:
            e = json.loads(line)
            out.setdefault(str(e["path"]), set()).add((int(e["size"]), int(e["mtime_ns"])))
        except (ValueError, KeyError, TypeError, RecursionError, OverflowError):
            continue
    _manifests[key] = (st.st_size, out)
    return out


def inside_own_folder(path) -> None:
    """Refuse (DataError) to write ``path`` through a symlink inside its run folder (a
    ``frames`` link to a user's folder would make our writes land there)."""
    root = owning_run_folder(path)
    if root is None:
        return
    parent, real_root = os.path.realpath(Path(path).parent), os.path.realpath(root)
    if os.path.commonpath([parent, real_root]) != real_root or os.path.islink(path):
        raise DataError(f"{path}: a symlink inside the run folder {root} leads elsewhere; "
                        f"rti-taichi does not write through links")


def refuse_foreign(path) -> None:
    """Refuse (DataError) to replace an existing file that this program did not write:
    replacing a file is deleting it."""
    if os.path.lexists(path) and not is_own(path):
        if owning_run_folder(path) is None:
            # no manifest to tell this program's earlier file from anyone else's
            raise DataError(f"{path} exists; outside a run folder rti-taichi never "
                            f"replaces a file (it cannot tell its own from yours): move it "
                            f"away or choose another name")
        raise DataError(f"{path} exists and was not written by rti-taichi (or changed "
                        f"since); it is not replaced: move it away or choose another name")


def adopt(path) -> None:
    """Take ``path`` as this program's file as it is now (for a file it reads as its own
    input and rewrites with the same content, e.g. a resumed run's config.yaml)."""
    if os.path.isfile(path) and not os.path.islink(path):
        record(path)


# ---------------------------------------------------------------------- writing
def tmp_path(path) -> Path:
    """A fresh, unique temporary sibling of ``path``, keeping its suffix (some writers
    pick the format by it); the caller creates it (see :func:`commit`)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX, suffix="-" + path.name)
    os.close(fd)
    return Path(tmp)


def _check_target(path, replace_foreign: bool) -> None:
    """The checks before a write lands on ``path``: not through a link inside its run
    folder, and not over a file this program did not write (unless ``replace_foreign``,
    a user's explicit --overwrite of a named output)."""
    inside_own_folder(path)
    if not replace_foreign:
        refuse_foreign(path)


def _rename_recorded(tmp, path) -> Path:
    os.chmod(tmp, _MODE)
    record(path, os.stat(tmp))
    os.replace(tmp, path)
    return Path(path)


def commit(tmp, path, replace_foreign: bool = False) -> Path:
    """Record ``tmp`` (complete, flushed, written by another writer such as ffmpeg)
    under the name ``path``, then rename it there (DataError, and ``tmp`` removed, if
    :func:`_check_target` refuses ``path``)."""
    try:
        _check_target(path, replace_foreign)
    except DataError:
        os.unlink(tmp)
        raise
    return _rename_recorded(tmp, path)


def atomic_write_bytes(path, data: bytes, replace_foreign: bool = False) -> Path:
    path = Path(path)
    _check_target(path, replace_foreign)   # before anything is written
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX, suffix="-" + path.name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        return _rename_recorded(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # (a write on an fd)
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


def write_text(path, text: str) -> Path:
    return atomic_write_bytes(Path(path), text.encode("utf-8"))


def json_ready(obj):
    """``obj`` with every non-finite float as None and NumPy values as Python ones, for
    strict JSON (``json.dumps(..., allow_nan=False)``: NaN is not JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)       # (a Path)


def write_json(path, obj) -> Path:
    """``obj`` as strict JSON (a number that could not be computed, NaN or infinite, is
    null), atomically: every JSON file of this program is written here."""
    return write_text(path, json.dumps(json_ready(obj), indent=2, allow_nan=False) + "\n")


def npz_bytes(**arrays) -> bytes:
    """The bytes of an .npz of ``arrays`` (uncompressed, as np.savez)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def save_npz(path, **arrays) -> Path:
    return atomic_write_bytes(Path(path), npz_bytes(**arrays))


def save_figure(fig, path, replace_foreign: bool = False, **savefig_kwargs) -> Path:
    """A Matplotlib figure, rendered in memory, written atomically (format by suffix);
    ``replace_foreign``: see :func:`atomic_write_bytes` (a user's ``--overwrite``)."""
    path = Path(path)
    _check_target(path, replace_foreign)      # before the (slow) rendering
    buf = io.BytesIO()
    savefig_kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    fig.savefig(buf, **savefig_kwargs)
    return atomic_write_bytes(path, buf.getvalue(), replace_foreign)


def csv_text(columns: list[str], rows: list[dict], header: bool = True) -> str:
    """The CSV text of ``rows`` (floats by repr: every digit, read back exactly)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v)
                    for k, v in r.items()})
    return buf.getvalue()


def write_csv(path, columns: list[str], rows: list[dict]) -> Path:
    """The whole table rewritten atomically (tables are at most a few thousand rows)."""
    return write_text(path, csv_text(columns, rows))


class CsvTable:
    """A table that grows a row at a time and is written whole, atomically, after each
    (the file of :func:`write_csv`, byte for byte), with each row formatted once, when
    it is added.  Formatting the whole table at every write was O(rows^2): for a run's
    101 diagnostics rows 0.18 s of Python on the output thread (against 5 ms), which
    holds the GIL against the run loop; for 1010 rows 12.7 s."""

    def __init__(self, columns: list[str], rows: list[dict] = ()):
        self.columns = list(columns)
        self.rows: list[dict] = []
        self._lines = [csv_text(self.columns, [])]
        for r in rows:
            self.append(r)

    def append(self, row: dict) -> None:
        self.rows.append(row)
        self._lines.append(csv_text(self.columns, [row], header=False))

    def text(self) -> str:
        return "".join(self._lines)


# ---------------------------------------------------------------------- reading
def read_text(path, what: str = "file") -> str:
    """UTF-8 text of ``path``; DataError naming it if absent, unreadable or not text."""
    path = Path(path)
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise DataError(f"{path}: is a folder, expected a {what}")
        if not stat.S_ISREG(st.st_mode):
            raise DataError(f"{path}: not a regular file, expected a {what}")
        if st.st_size > MAX_READ_BYTES:
            raise DataError(f"{path}: {st.st_size / 1e6:.0f} MB, more than any {what} "
                            f"this program writes ({MAX_READ_BYTES >> 20} MiB)")
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{path}: {what} not found") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def read_json(path, what: str = "JSON record") -> dict:
    """The JSON object in ``path`` (read by :func:`read_text`: a regular file only, never
    a FIFO, size-capped); DataError naming the file if it is absent, not JSON, nested
    beyond the parser's recursion limit, or not an object."""
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except RecursionError:
        raise DataError(f"{path}: not a {what} (JSON nested too deep)") from None
    except ValueError as exc:
        raise DataError(f"{path}: not JSON ({' '.join(str(exc).split())[:120]})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: not a {what} (a JSON object expected)")
    return data


def read_json_record(path, what: str = "JSON record") -> dict | None:
    """:func:`read_json`, or None where it would fail: a damaged record reads as none."""
    try:
        return read_json(path, what)
    except DataError:
        return None


def read_csv(path, required: tuple[str, ...] = (), min_rows: int = 0,
             finite: tuple[str, ...] = ()) -> list[dict]:
    """A table written by :func:`write_csv`, numbers as floats.  DataError (one line
    naming the file) for a missing or truncated file, a missing column, a ragged row,
    a non-number in a ``required`` column or a non-finite one in a ``finite`` column
    (e.g. the times: a row at t* = inf or NaN would stretch or break every
    interpolation and fit over the others), or fewer than ``min_rows`` rows."""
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
    missing = [c for c in required + tuple(finite) if c not in header]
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
    for key in required + tuple(c for c in finite if c not in required):
        for k, r in enumerate(out, start=2):
            if not isinstance(r[key], float):
                raise DataError(f"{path}: line {k}: {key} = {r[key]!r:.40} is not a number")
            if key in finite and not math.isfinite(r[key]):
                raise DataError(f"{path}: line {k}: {key} = {r[key]!r} is not finite; every "
                                f"row needs a finite {key}")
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
    with open(path, "rb") as f:   # (is_file: a regular file, so no FIFO can block here)
        head = f.read(4)
    if head[:1] == b"\x80":   # the pickle protocol's first byte
        raise DataError(f"{path}: a pickle, not an .npz {what}; pickles are never loaded")
    if head != b"PK\x03\x04":
        raise DataError(f"{path}: damaged {what} (not an .npz archive"
                        f"{', empty' if not head else ''})")
    try:
        _check_expanded_size(path, what)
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


def _array_bytes_limit() -> int:
    """A quarter of the machine's memory: no file this program writes expands to more
    (the largest, a checkpoint of the largest allowed run, is ~2 GB)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 4
    except (ValueError, OSError, AttributeError):
        return 2 << 30


def _check_expanded_size(path: Path, what: str) -> None:
    """Refuse an .npz whose arrays would take more memory than :func:`_array_bytes_limit`
    -- a 2 MB deflated file can declare gigabytes -- from the headers alone, before
    anything is allocated."""
    total, limit = 0, _array_bytes_limit()
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            with zf.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
            total += int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
            if total > limit:
                raise DataError(f"{path}: its arrays would take {total / 1e9:.1f} GB, more "
                                f"than this program ever writes in a {what}")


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


def was_recorded(path) -> bool:
    """Does the manifest of the run folder holding ``path`` list it at all (as it is
    now, or as it was when this program last wrote it)?  A recorded file that is no
    longer :func:`is_own` was changed by someone else since."""
    path = Path(path)
    root = owning_run_folder(path)
    if root is None:
        return False
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root))
    return rel in read_manifest(root)


def remove_own(path) -> bool:
    """Delete ``path`` if and only if :func:`is_own`; returns whether it was deleted."""
    if is_own(path):
        os.unlink(path)
        return True
    return False
