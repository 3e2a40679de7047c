"""The validated case files, shipped inside the package (``rti_taichi/config/cases/``).

They are read with :mod:`importlib.resources`, so ``rti-taichi run benchmark`` and the
studies work from an installed package in any working folder; ``configs/`` in the
repository holds links to the same files for people who browse the source.  A case's
name is its file's stem without the ``rti_`` prefix (``rti_benchmark.yaml``: benchmark);
its description is the first line of the file's leading comment.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

_PACKAGE = "rti_taichi.config"
_FOLDER = "cases"
_PREFIX = "rti_"


def case_name(file_name: str) -> str:
    """The case name of a case file name (``rti_bo100_r2.yaml`` -> ``bo100_r2``); a name
    is returned as it is."""
    key = file_name[: -len(".yaml")] if file_name.endswith(".yaml") else file_name
    return key[len(_PREFIX):] if key.startswith(_PREFIX) else key


def _files() -> dict[str, object]:
    """Case name -> the packaged file (an importlib Traversable)."""
    folder = resources.files(_PACKAGE).joinpath(_FOLDER)
    out = {case_name(f.name): f for f in folder.iterdir() if f.name.endswith(".yaml")}
    return dict(sorted(out.items()))


def names() -> list[str]:
    return list(_files())


def path(name: str) -> Path:
    """The packaged case file of ``name`` (a case name or a file name such as
    ``rti_bo100_r2.yaml``) as a file-system path; KeyError if there is none."""
    f = _files()[case_name(name)]
    # a wheel installs real files; as_file() would copy a zipped one out
    return Path(str(f))


def description(name: str) -> str:
    """The first line of the case file's leading comment."""
    first = path(name).read_text(encoding="utf-8").splitlines()[:1]
    return first[0].lstrip("#").strip() if first and first[0].startswith("#") else ""
