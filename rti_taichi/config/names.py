"""Plain names: ``name`` (and a sweep's) becomes a folder, so it is one portable path
component (:func:`check_name`); :func:`plain_name` makes one of any text."""
from __future__ import annotations

import re

from .errors import ConfigError, _shown

# ``name`` becomes a folder, renders/<name>: one path component, portable, never "." or
# ".." (``name: ../../x`` or ``name: /abs/path`` would write outside renders/).
_NAME_CHARS = "A-Za-z0-9_.-"
_NAME_MAX = 100          # far below the 255 bytes of common file systems: room for suffixes
_NAME = re.compile(f"[{_NAME_CHARS}]{{1,{_NAME_MAX}}}")
_NOT_NAME = re.compile(f"[^{_NAME_CHARS}]+")
_NAME_FALLBACK = "case"  # plain_name of a text with nothing usable in it


def check_name(key: str, value) -> str:
    """``value`` if it is a plain name (letters, digits, ``-_.``; 1 to 100 characters;
    not ``.`` or ``..``), else ConfigError naming ``key``."""
    if not isinstance(value, str) or not value:
        raise ConfigError(key, f"expected a non-empty string, got {_shown(value)}")
    if not _NAME.fullmatch(value) or value in (".", ".."):
        raise ConfigError(key, f"must be a plain name (letters, digits, '-', '_', '.'; "
                               f"1 to {_NAME_MAX} characters; not '.' or '..'): it names a "
                               f"folder; got {_shown(value)}")
    return value


def plain_name(text: str) -> str:
    """A valid name made of ``text``: each run of other characters becomes one ``-``
    (dropped at the ends), cut to the length limit; nothing left, ``.`` or ``..`` give
    ``case``.  A valid name is returned unchanged."""
    name = "-".join(p for p in _NOT_NAME.split(str(text)) if p)[:_NAME_MAX]
    return name if name not in ("", ".", "..") else _NAME_FALLBACK


def time_label(t_star: float) -> str:
    """The t* in an output's file name (snapshot_t<label>.npz / .vtp, interface_t<label>
    .csv / .ply): ``:g``, six significant digits, so ``1`` and ``0.05`` read as typed.
    Two snapshot times with one label would share a file: the configuration refuses
    them (config/validation.py)."""
    return f"{t_star:g}"
