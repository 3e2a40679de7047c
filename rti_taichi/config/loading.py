"""Loading: defaults <- a YAML file (or a mapping) <- ``--set KEY=VALUE`` overrides, each
value checked against its dataclass type (:func:`_coerce`), an unknown key refused with a
did-you-mean suggestion (:func:`_unknown`), the result validated.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from pathlib import Path
from typing import Any

from .errors import ConfigError, _shown
from .names import check_name, plain_name
from .schema import ALL_KEYS, KIND_DEFAULTS, KIND_DEFAULTS_UNLESS, SECTIONS, Config, flatten
from .validation import validate
from .yaml_loading import _MAX_FILE_BYTES, _load_yaml, read_yaml


def _unknown(path: str) -> ConfigError:
    """The error of an unknown key, with the closest known one as a suggestion."""
    if path in ALL_KEYS:   # a dotted key where a file or a mapping nests its sections
        parts = path.split(".")
        nested = ": {".join(parts) + ": ..." + "}" * (len(parts) - 1)
        return ConfigError(path, f"a dotted key is for --set (or the API's overrides); in "
                                 f"a file or a mapping nest it: {nested}")
    if path.lower() in ALL_KEYS:
        return ConfigError(path, f"unknown key (did you mean '{path.lower()}'?)")
    parent, _, last = path.rpartition(".")
    # first a sibling in the same section ("case.densty_ratio" -> "case.density_ratio"),
    # then the same name in another section ("solver.reynolds" -> "case.reynolds"), then
    # the whole dotted path; a shared "case." prefix alone must not make a suggestion
    siblings = {k.rpartition(".")[2]: k for k in ALL_KEYS if k.rpartition(".")[0] == parent}
    hit = difflib.get_close_matches(last, list(siblings), n=1, cutoff=0.6)
    close = [siblings[hit[0]]] if hit else []
    if not close:
        names = {k.rpartition(".")[2]: k for k in ALL_KEYS}
        hit = difflib.get_close_matches(last, list(names), n=1, cutoff=0.8)
        close = [names[hit[0]]] if hit else []
    if not close:
        close = difflib.get_close_matches(path, ALL_KEYS, n=1, cutoff=0.85)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return ConfigError(path, f"unknown key{hint}")


# every key that is a section (case, case.interface, ...): those with keys below them
_SECTION_KEYS = frozenset(k.rpartition(".")[0] for k in ALL_KEYS if "." in k)

_FLOAT_TEXT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+")
# The one list key, output.snapshot_times: the longest case asks for 21 times; a list
# is sorted and scanned at every output time, so its length is bounded too.
_MAX_LIST_ITEMS = 1000


def _number_text(value: Any) -> Any:
    """PyYAML (YAML 1.1) reads ``1e-8`` -- an exponent without a dot -- as a string;
    accept it as the number everyone means.  Only a short string is tried: the pattern
    backtracks quadratically on a long run of digits."""
    if isinstance(value, str) and len(value) < 64 and _FLOAT_TEXT.fullmatch(value.strip()):
        return float(value)
    return value


def _as_float(value: int | float) -> float:
    """float(value); nan (refused as not finite) for an int too large for a float."""
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _finite(path: str, value: Any, expected: str, finite: str) -> float:
    """``value`` (a number, or a YAML-spelled one such as ``1e-3``) as a finite float."""
    value = _number_text(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(path, f"expected {expected}, got {_shown(value)}")
    if not math.isfinite(_as_float(value)):
        raise ConfigError(path, f"{finite}, got {_shown(value)}")
    return float(value)


def _coerce(path: str, value: Any, hint) -> Any:
    """Check ``value`` against the dataclass type ``hint``; ints are accepted as floats."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(types, "UnionType", None)):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin = typing.get_origin(hint)
    if value is None:
        raise ConfigError(path, "must not be null")
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true/false, got {_shown(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {_shown(value)}")
        return value
    if hint is float:
        return _finite(path, value, "a number", "must be finite")
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_shown(value)}")
        return value
    if hint is list or origin is list:
        if not isinstance(value, list):
            raise ConfigError(path, f"expected a list, got {_shown(value)}")
        if len(value) > _MAX_LIST_ITEMS:
            raise ConfigError(path, f"{len(value)} items; at most {_MAX_LIST_ITEMS}")
        return [_finite(path, v, "a list of numbers", "every item must be finite")
                for v in value]
    return value


def _build(cls, data: dict, prefix: str):
    """``cls`` (a section's dataclass) from the mapping ``data``, every value checked."""
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip("."), f"expected a mapping, got {_shown(data)}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise _unknown(f"{prefix}{key}")
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        path = f"{prefix}{name}"
        if dataclasses.is_dataclass(hint):
            kwargs[name] = _build(hint, value or {}, path + ".")
        else:
            kwargs[name] = _coerce(path, value, hint)
    return cls(**kwargs)


def _merge(base: dict, over: dict) -> dict:
    """``base`` with ``over`` merged in, section by section (``over`` wins)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a dotted key and a YAML value."""
    if "=" not in text:
        raise ConfigError(text, "an override must look like KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(text, "an override must look like KEY=VALUE (no key before =)")
    if key not in ALL_KEYS:
        raise _unknown(key)
    if len(raw) > _MAX_FILE_BYTES:
        raise ConfigError(key, f"the value is longer than {_MAX_FILE_BYTES >> 20} MiB")
    try:
        value = _load_yaml(raw, "the value") if raw.strip() else None
    except ConfigError as exc:
        raise ConfigError(key, f"cannot parse value {_shown(raw)} as YAML: {exc}") from None
    if key in _SECTION_KEYS and not isinstance(value, dict):
        # (null would drop every key the case file gives the section)
        raise ConfigError(key, f"a section: set one of its keys ({key}.KEY=VALUE) or give "
                               f"a mapping, got {_shown(value)}")
    return key, value


def overrides_to_dict(pairs: list[tuple[str, Any]]) -> dict:
    """Nested mappings of (dotted key, value) pairs: ``case.bond`` -> {case: {bond: }}."""
    out: dict = {}
    for key, value in pairs:
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def _kind_defaults(merged: dict) -> dict:
    """``merged`` with its case kind's validated set-up (:data:`KIND_DEFAULTS`) under it:
    every key the user did not set, nor its alternative, takes the kind's value."""
    case = merged.get("case")
    kind = case.get("kind") if isinstance(case, dict) else None
    if not isinstance(kind, str) or kind not in KIND_DEFAULTS:
        return merged
    given = flatten(merged)
    under = {key: value for key, value in KIND_DEFAULTS[kind].items()
             if key not in given and KIND_DEFAULTS_UNLESS.get(key) not in given}
    return _merge(overrides_to_dict(list(under.items())), merged)


def _merged(path, overrides, data) -> dict:
    """The YAML file (or ``data``) <- ``--set`` overrides, before the defaults and checks."""
    merged: dict = {}
    if path is not None:
        merged = read_yaml(path)
        # the file's own name is not a choice the user made: make it a valid one
        # ("my case.yaml" runs as my-case); an explicit name must be valid as given
        merged.setdefault("name", plain_name(Path(path).stem))
    if data is not None:
        merged = _merge(merged, data)
    if overrides:
        merged = _merge(merged, overrides_to_dict([parse_override(o) for o in overrides]))
    return merged


def requested_value(path: str | Path | None, overrides: list[str] | None, key: str,
                    default: Any = None) -> Any:
    """The value the file and the overrides give the dotted ``key``, before any check
    (``default`` where neither sets it): what a caller refuses on before the checks of
    the whole configuration speak (a study asked for 3-D is refused as 3-D, not for the
    memory its largest member would need).  Raises ConfigError as load_config does for
    an unreadable file or a malformed override."""
    node: Any = _merged(path, overrides, None)
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                data: dict | None = None) -> Config:
    """Defaults <- YAML file (or ``data``) <- ``--set`` overrides, validated."""
    merged = _kind_defaults(_merged(path, overrides, data))
    names = {f.name for f in dataclasses.fields(Config)}
    for key in merged:
        if key not in names:
            raise _unknown(str(key))
    kwargs = {}
    for key, value in merged.items():
        if key == "name":
            kwargs["name"] = check_name("name", value)
        else:
            kwargs[key] = _build(SECTIONS[key], value or {}, key + ".")
    cfg = Config(**kwargs)
    validate(cfg)
    return cfg


def default_config() -> Config:
    """The embedded default: the benchmark of the seed paper (Re 420, ratio 1.8, 60x120)."""
    return load_config()
