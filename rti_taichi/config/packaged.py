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


def _files() -> dict[str, object]:
    """Case name -> the packaged file (an importlib Traversable)."""
    folder = resources.files(_PACKAGE).joinpath(_FOLDER)
    out = {}
    for f in folder.iterdir():
        if f.name.endswith(".yaml"):
            stem = f.name[: -len(".yaml")]
            out[stem[len(_PREFIX):] if stem.startswith(_PREFIX) else stem] = f
    return dict(sorted(out.items()))


def names() -> list[str]:
    return list(_files())


def path(name: str) -> Path:
    """The packaged case file of ``name`` (a case name or a file name such as
    ``rti_bo100_r2.yaml``) as a file-system path; KeyError if there is none."""
    files = _files()
    key = name[: -len(".yaml")] if name.endswith(".yaml") else name
    key = key[len(_PREFIX):] if key.startswith(_PREFIX) else key
    f = files[key]
    # a wheel installs real files; as_file() would copy a zipped one out
    return Path(str(f))


def description(name: str) -> str:
    """The first line of the case file's leading comment."""
    first = path(name).read_text(encoding="utf-8").splitlines()[:1]
    return first[0].lstrip("#").strip() if first and first[0].startswith("#") else ""
