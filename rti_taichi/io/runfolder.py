"""Run folders: which folder a run may use, what ``--overwrite`` may delete, the lock.

The rules (README, "Robust runs"):

* A run folder is one this program created and marked (:data:`output.MARKER`, its first
  file).  ``--overwrite`` replaces only a marked folder, and in it deletes only what the
  folder's manifest says this program wrote, unchanged since (size and mtime as
  recorded).  If anything else is there -- a user's file, a file edited since, a symlink
  -- it deletes nothing and names what it found.
* ``-o .``, the working folder, a folder above it, the home folder and ``/`` are refused
  for every run, whatever they hold.
* A symlink given as the folder is followed for a new run or a resume (the target is the
  folder), and refused for ``--overwrite``: nothing is deleted through a link.
* Temporary files start with :data:`output.TMP_PREFIX`; the clean-up before a resume
  removes only those.
* A run holds its folder with an flock for as long as it writes.
"""
from __future__ import annotations

import datetime
import errno
import fcntl
import json
import os
import socket
import stat
import sys
import uuid
from pathlib import Path

from . import output
from .output import LOCK_NAME, MANIFEST, MARKER, OWN_FILES, TMP_PREFIX

MAX_LISTED = 5   # files named in a refusal: enough to act on, one line still


class RunFolderError(Exception):
    """The run folder cannot be used (exists without --overwrite/--resume, is not this
    program's, is in use, ...): one line, exit 2."""


def expand(path) -> Path:
    """``~`` expanded, made absolute (not resolved: a symlink stays visible)."""
    return Path(os.path.abspath(expand_user(path)))


def expand_user(path) -> Path:
    """``~`` and ``~user`` expanded (relative stays relative); RunFolderError naming the
    path where that cannot be done (~nosuchuser, a NUL, bytes the file system cannot
    encode) instead of pathlib's RuntimeError or ValueError."""
    text = str(path)
    try:
        if "\0" in text:
            raise ValueError("a NUL character")
        text.encode(sys.getfilesystemencoding(), "strict")
        out = os.path.expanduser(text)
        if text.startswith("~") and out == text:
            # os.path leaves an unknown ~user as it is: a folder named "~user" in the
            # working folder is never what was meant
            raise ValueError(f"no home folder for {text.split(os.sep, 1)[0]}")
        return Path(out)
    except (ValueError, UnicodeError, RuntimeError) as exc:  # RuntimeError: ~nosuchuser
        raise RunFolderError(f"folder {text[:80]!r} cannot be used as a path ({exc})") from None


def refuse_dangerous(folder: Path, what: str = "output folder") -> None:
    """The working folder, any folder above it, the home folder and ``/`` are never a
    run folder: a run writes (and an overwrite deletes) files by fixed names there."""
    real = Path(os.path.realpath(folder))
    cwd = Path(os.path.realpath(os.getcwd()))
    home = Path(os.path.realpath(os.path.expanduser("~")))
    why = None
    if real == Path(real.anchor):
        why = "the root folder"
    elif real == cwd:
        why = "the working folder"
    elif cwd.is_relative_to(real):
        why = "a folder above the working folder"
    elif real == home:
        why = "the home folder"
    if why:
        raise RunFolderError(f"{what} {folder} is {why}; give a folder of its own, e.g. "
                             f"-o runs/NAME")


def read_marker(folder: Path, kind: str = "run") -> dict | None:
    """The marker's content if ``folder`` is marked as this program's folder of ``kind``
    (run | peer | sweep | study | compare | rerender | figures)."""
    path = Path(folder) / MARKER
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if isinstance(data, dict) and data.get("program") == output.PROGRAM \
            and data.get("kind") == kind:
        return data
    return None


def write_marker(folder: Path, kind: str = "run") -> str:
    """Mark ``folder`` as a folder of this program (a new id); returns the id."""
    run_id = uuid.uuid4().hex
    output.write_json(Path(folder) / MARKER, {
        "program": output.PROGRAM, "kind": kind, "run_id": run_id,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "note": "created by rti-taichi; --overwrite deletes only the files listed in "
                f"{MANIFEST}"})
    return run_id


def _walk(folder: Path):
    """(relative path, lstat) of every entry below ``folder``; symlinks are entries,
    never followed."""
    for top, dirs, files in os.walk(folder, followlinks=False):
        for name in dirs + files:
            p = Path(top) / name
            yield p.relative_to(folder).as_posix(), os.lstat(p)


def foreign_files(folder: Path) -> list[str]:
    """Entries of a marked folder that this program did not write as they are now."""
    manifest = output.read_manifest(folder)
    out = []
    for rel, st in _walk(folder):
        if stat.S_ISDIR(st.st_mode):
            continue  # a folder is not a file; one of the user's is kept (see clear_own)
        if not stat.S_ISREG(st.st_mode):
            out.append(rel + (" (a symlink)" if stat.S_ISLNK(st.st_mode) else ""))
        elif rel in OWN_FILES or Path(rel).name.startswith(TMP_PREFIX):
            continue
        elif (st.st_size, st.st_mtime_ns) not in manifest.get(rel, ()):
            out.append(rel)
    return sorted(out)


def clear_own(folder: Path) -> int:
    """Delete this program's files in a marked folder (after :func:`foreign_files` found
    none of anyone else's).  The order makes a kill at any moment safe: the files first,
    then the manifest that lists them (so a file still there is still listed); the marker
    is kept (rewritten by the caller: the folder stays ours) and so is the lock file,
    whose inode is the lock.  Folders are removed only when left empty and only if this
    program wrote into them."""
    manifest = output.read_manifest(folder)
    ours = {str(Path(r).parent.as_posix()) for r in manifest}
    removed = 0
    for top, dirs, files in os.walk(folder, topdown=False, followlinks=False):
        for name in files:
            p = Path(top) / name
            rel = p.relative_to(folder).as_posix()
            if rel in OWN_FILES:
                continue
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode) and (
                    name.startswith(TMP_PREFIX)
                    or (st.st_size, st.st_mtime_ns) in manifest.get(rel, ())):
                p.unlink()
                removed += 1
        for name in dirs:
            p = Path(top) / name
            rel = p.relative_to(folder).as_posix()
            if not p.is_symlink() and (rel in ours or any(o.startswith(rel + "/") for o in ours)):
                try:
                    p.rmdir()
                except OSError:
                    pass  # not empty: something of the user's is inside
    (Path(folder) / MANIFEST).unlink(missing_ok=True)
    return removed


def remove_temporaries(folder: Path) -> int:
    """Delete this program's temporary files below ``folder`` (left by a kill); nothing
    else, and nothing inside another run folder nested in it (that run may be writing).
    Returns how many."""
    removed = 0
    for top, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = [d for d in dirs if not os.path.lexists(Path(top) / d / MARKER)]
        for name in files:
            p = Path(top) / name
            if name.startswith(TMP_PREFIX) and stat.S_ISREG(os.lstat(p).st_mode):
                p.unlink()
                removed += 1
    return removed


def symlinks(folder: Path) -> list[str]:
    """The symlinks below ``folder``: a run writes into its folder by fixed names, and a
    link (``frames -> ~/photos``) would make those writes land elsewhere."""
    return sorted(rel for rel, st in _walk(folder) if stat.S_ISLNK(st.st_mode))


def lock_folder(run_dir: Path):
    """Take the run folder's lock (an flock, released by the kernel when the process
    ends, however it ends: no stale locks).  Returns the open lock file, to be kept for
    as long as the run writes; RunFolderError if another process holds it -- two runs
    writing one folder would interleave checkpoints and frames."""
    path = Path(run_dir) / LOCK_NAME
    try:  # never through a symlink, never anything but a regular file (the pid is written)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise RunFolderError(f"{path} is a symlink; refusing to use {run_dir}") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise RunFolderError(f"{path} is not a regular file; refusing to use {run_dir}")
    f = os.fdopen(fd, "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        owner = f.read().strip() or "another process"
        f.close()
        raise RunFolderError(f"output folder {run_dir} is in use by a run ({owner}); wait "
                             f"for it to finish or stop it, or choose another folder")
    f.seek(0)
    f.truncate()
    f.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
    f.flush()
    return f


def in_use(run_dir: Path) -> str | None:
    """Who holds the folder's lock (its lock file's text, e.g. 'pid 123 on host'), or None
    if nobody does: a look, not a claim (the lock is released at once)."""
    path = Path(run_dir) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None              # no lock file (or a link: lock_folder refuses it)
    with os.fdopen(fd, "r") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return f.read(200).strip() or "another process"
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    return None


_KIND_NAMES = {"run": "a run folder", "peer": "a grid solver's (peer) folder",
               "sweep": "a sweep folder", "study": "a study folder",
               "compare": "a compare folder",
               "rerender": "a rerender folder", "figures": "a figures folder"}


def _marked_kind(folder: Path, but: str) -> str | None:
    """The kind of this program's marker in ``folder`` if it is not ``but``, else None."""
    return next((k for k in _KIND_NAMES if k != but and read_marker(folder, k) is not None),
                None)


def _listed(names: list[str]) -> str:
    more = f" and {len(names) - MAX_LISTED} more" if len(names) > MAX_LISTED else ""
    return ", ".join(names[:MAX_LISTED]) + more


def require_run_folder(folder: Path, given, prefix: str = "", hint: str = "") -> None:
    """RunFolderError (one line: ``prefix``, what is wrong with ``given``, ``hint``)
    unless ``folder`` is a folder marked as a run folder of this program."""
    if not folder.is_dir():
        raise RunFolderError(f"{prefix}{given} not found or not a folder{hint}")
    if read_marker(folder) is None:
        other = _marked_kind(folder, but="run")
        what = (f"a {other} folder of rti-taichi, not a run folder" if other else
                f"not a run folder of rti-taichi (no {MARKER})")
        raise RunFolderError(f"{prefix}{given} is {what}{hint}")


def prepare_folder(run_dir, overwrite: bool, resume: bool, kind: str = "run"):
    """Check and prepare the run folder; returns its lock (:func:`lock_folder`), which
    the caller keeps until the run ends.  Nothing is created or deleted before every
    check has passed.  ``kind`` is the marker's: "peer" for a grid solver's run, which
    ``--overwrite`` of an SPH run may not replace, nor the other way round."""
    given = expand(run_dir)
    if overwrite and given.is_symlink():
        raise RunFolderError(f"--overwrite: {given} is a symlink (to "
                             f"{os.path.realpath(given)}); nothing is deleted through a "
                             f"link: give the folder itself")
    folder = Path(os.path.realpath(given))
    refuse_dangerous(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"output folder {given} exists and is not a folder")
    if resume:
        require_run_folder(folder, given, "--resume: ", "; start a new run with -o")
        links = symlinks(folder)
        if links:
            raise RunFolderError(f"--resume: {given} holds symlinks ({_listed(links)}); "
                                 f"a run never writes through a link: remove them")
        lock = lock_folder(folder)
        try:
            remove_temporaries(folder)
        except BaseException:
            lock.close()
            raise
        return lock
    if folder.is_dir() and any(folder.iterdir()):
        if not overwrite:
            raise RunFolderError(f"output folder {given} exists; pass --overwrite to "
                                 f"replace it or --resume to continue it")
        if read_marker(folder, kind) is None:
            other = _marked_kind(folder, but=kind)
            if other is not None:
                raise RunFolderError(f"--overwrite: {given} is {_KIND_NAMES[other]} of "
                                     f"rti-taichi, not {_KIND_NAMES[kind]}; refusing to "
                                     f"delete anything in it: choose another folder")
            raise RunFolderError(f"--overwrite: {given} was not created by rti-taichi (no "
                                 f"{MARKER}); refusing to delete anything in it")
        lock = lock_folder(folder)  # before looking: a run in it may be writing
        try:
            foreign = foreign_files(folder)
            if foreign:
                raise RunFolderError(
                    f"--overwrite: {given} holds {len(foreign)} file"
                    f"{'s' if len(foreign) > 1 else ''} that rti-taichi did not write or "
                    f"that changed since ({_listed(foreign)}); nothing was deleted: move "
                    f"them out or choose another folder")
            clear_own(folder)
            write_marker(folder, kind)
        except BaseException:
            lock.close()
            raise
        return lock
    folder.mkdir(parents=True, exist_ok=True)
    write_marker(folder, kind)  # first, so that everything after it is recorded
    return lock_folder(folder)


def load_run_config(run_dir, overrides=()):
    """The configuration of a run folder (its ``config.yaml``, with ``overrides``).  A
    bad file is a DataError naming it (a ConfigError names only the key, and the file was
    not what the user typed); an error that the file alone does not have is the
    overrides', and stays the ConfigError naming their key."""
    from ..config import ConfigError, load_config

    path = Path(run_dir) / "config.yaml"
    try:
        return load_config(path, list(overrides))
    except ConfigError as exc:
        if overrides:
            try:
                load_config(path)
            except ConfigError:
                pass
            else:
                raise
        text = str(exc)
        raise output.DataError(text if str(path) in text else f"{path}: {text}") from None


def resolve(run_dir) -> Path:
    """The folder a run given ``run_dir`` uses: ``~`` expanded, symlinks followed."""
    return Path(os.path.realpath(expand(run_dir)))


def prepare_sweep_folder(folder, check_only: bool = False, kind: str = "sweep") -> Path:
    """A sweep's (or, ``kind`` "study", a study's) folder: new, empty, or marked as this
    program's folder of that kind (whose sweep.yaml, base.yaml and sweep.csv a re-run
    rewrites); anything else is refused, since those names are common, and a sweep is
    never run into a study's folder nor the other way round (each would rewrite the
    other's files).  Returns the folder, resolved; ``check_only`` (a dry run) creates
    nothing."""
    given = expand(folder)
    real = resolve(given)
    refuse_dangerous(real, f"{kind} folder")
    if real.exists() and not real.is_dir():
        raise RunFolderError(f"{kind} folder {given} exists and is not a folder")
    if real.is_dir() and any(real.iterdir()):
        found = _sweep_or_study(real) or _marked_kind(real, kind)
        if found == kind:
            return real
        if found is not None:
            raise RunFolderError(f"{given} is {_KIND_NAMES[found]} of rti-taichi, not "
                                 f"{_KIND_NAMES[kind]}; choose another folder")
        raise RunFolderError(f"{kind} folder {given} exists and was not created by an "
                             f"rti-taichi {kind} (no {MARKER}); choose another folder")
    if not check_only:
        real.mkdir(parents=True, exist_ok=True)
        write_marker(real, kind)
    return real


def _sweep_or_study(folder: Path) -> str | None:
    """"sweep" or "study" for a folder of this program of that kind, else None.  Before
    2026-12-22 a study's folder was marked "sweep": one with the study's study.json or
    report.md and that marker is a study's."""
    if read_marker(folder, "study") is not None:
        return "study"
    if read_marker(folder, "sweep") is not None:
        # (this program's own files: a user's notes named report.md are not a study)
        earlier_study = any(output.is_own(folder / f) for f in ("study.json", "report.md"))
        return "study" if earlier_study else "sweep"
    return None
