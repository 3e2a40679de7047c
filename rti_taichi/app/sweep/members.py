"""Sweep files: reading, validating and expanding them into members; a member's state.

The file format, the folder layout and the table's columns are in
:mod:`rti_taichi.app.sweep`.  Errors that would fail every member (a malformed file, an
unknown *grid* key, an invalid base) are a :class:`SweepError` before anything runs;
errors of one member (a bad value in the grid, a bad override in ``members:``) are left
to that member's run.
"""
from __future__ import annotations

import copy
import difflib
import itertools
import math
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...config import (ConfigError, check_name, load_config, packaged, parse_override,
                       plain_name, read_yaml)
from ...io import output

SWEEP_KEYS = ("name", "base", "base_config", "grid", "members")
SUCCESS = ("completed", "stopped_at_wall")
RESUMABLE = ("interrupted",)
# keys the sweep sets itself for every member
RESERVED = {"output.dir": "the sweep gives every member its own folder",
            "name": "the sweep names every member from its overrides"}
# configuration keys that change how a run is shown, not what it computes: a completed
# member whose stored config differs only in these is still "done"
_COSMETIC = ("output.dir", "output.progress", "output.video", "output.frame_height",
             "output.right_field", "name")


class SweepError(ConfigError):
    """A user error in a sweep file or the sweep command line (one line, exit code 2)."""

    def __init__(self, message: str):
        super().__init__("", message)


# ------------------------------------------------------------------- the file
@dataclass
class Member:
    name: str
    overrides: dict            # dotted key -> value, in the order they were given
    run_dir: Path

    def set_args(self) -> list[str]:
        """``KEY=VALUE`` strings for ``rti-taichi run --set`` (values as YAML/JSON)."""
        return [f"{k}={_yaml_value(v)}" for k, v in self.overrides.items()]


@dataclass
class Sweep:
    path: Path
    name: str
    folder: Path
    base: dict                 # resolved base configuration (output.dir cleared)
    keys: list[str]            # every swept key: grid keys, then keys only members set
    members: list[Member] = field(default_factory=list)
    text: str = ""
    kind: str = "sweep"        # or "study": the folder's marker (runfolder.prepare_sweep_folder)

    def member_config(self, m: Member):
        """The member's validated Config (raises ConfigError for a bad override, or
        for more steps than a run may take: isph.timestep.check_step_count)."""
        from ...isph.timestep import check_step_count

        cfg = load_config(data=copy.deepcopy(self.base),
                          overrides=m.set_args() + [f"name={config_name(m.name)}"])
        check_step_count(cfg)
        return cfg

    def value(self, m: Member, key: str):
        """The member's value of a swept key: its override (``case.bond``, or inside one
        of a whole section, ``case: {bond: 200}``), else the base's value."""
        if key in m.overrides:
            return m.overrides[key]
        parts = key.split(".")
        for cut in range(len(parts) - 1, 0, -1):      # the longest overridden section
            section = ".".join(parts[:cut])
            if section in m.overrides:
                found = _walk(m.overrides[section], parts[cut:])
                if found is not _MISSING:
                    return found
        found = _walk(self.base, parts)
        return None if found is _MISSING else found


_MISSING = object()


def _walk(node: Any, parts: list[str]):
    """``node[parts[0]][parts[1]]...``, or _MISSING."""
    for part in parts:
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


def _yaml_value(v) -> str:
    # JSON is YAML: exact float repr, null/true/false, quoted strings, flow lists/maps
    return json.dumps(v)


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif v is None:
        s = "null"
    elif isinstance(v, int):
        s = str(v)
    elif isinstance(v, float):
        s = f"{v:g}"
    elif isinstance(v, (list, tuple)):
        s = "-".join(_fmt_value(x) for x in v) or "empty"
    elif isinstance(v, dict):
        s = "-".join(f"{k}{_fmt_value(x)}" for k, x in v.items()) or "empty"
    else:
        s = str(v)
    return re.sub(r"[^A-Za-z0-9.+\-]", "-", s)


def _labels(keys: list[str]) -> dict[str, str]:
    """Short labels for the keys in member names: the last component when unambiguous.
    Only letters, digits and ``.-_`` survive (a key is user text, and a member's name
    is a folder: ``/`` or ``..`` in a key must not lead out of the sweep folder)."""
    last = [k.split(".")[-1] for k in keys]
    return {k: _SAFE.sub("-", s if last.count(s) == 1 else k).strip(".") or "key"
            for k, s in zip(keys, last)}


_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
# members of one sweep: a grid of 6 keys x 40 values would otherwise build 4e9 of them
MAX_MEMBERS = 10_000
MAX_MEMBER_NAME = 200   # characters: file systems allow 255 bytes per name


def config_name(member: str) -> str:
    """The member's ``name`` key: its folder name as a plain name (``=`` -> ``-``; the
    ``+`` of an exponent dropped, so that 1e+02 reads 1e02, not 1e-02)."""
    return plain_name(member.replace("+", "").replace("=", "-"))


def member_name(overrides: dict, labels: dict[str, str]) -> str:
    if not overrides:
        return "base"
    return "_".join(f"{labels.get(k, k)}={_fmt_value(v)}" for k, v in overrides.items())


def _check_key(where: str, key) -> str:
    if not isinstance(key, str) or not key.strip():
        raise SweepError(f"{where}: a key must be a dotted name like case.bond, got {key!r}")
    key = key.strip()
    try:
        parse_override(f"{key}=0")
    except ConfigError as exc:
        raise SweepError(f"{where}: {exc}") from None
    if key in RESERVED:
        raise SweepError(f"{where}: {key}: cannot be swept ({RESERVED[key]})")
    return key


def _resolve_base_path(sweep_path: Path, value) -> Path:
    if not isinstance(value, str) or not value:
        raise SweepError(f"{sweep_path}: base_config: expected a path to a case YAML, "
                         f"got {value!r}")
    p = Path(value)
    if p.is_absolute():
        candidates = [p]
    else:
        candidates = [sweep_path.parent / p, Path.cwd() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    if len(p.parts) == 1:
        # a packaged case by name (bo100_r5, rti_bo100_r5.yaml), as rti-taichi run takes it
        try:
            return packaged.path(value)
        except KeyError:
            pass
    tried = " or ".join(str(c) for c in candidates)
    # a path to a case file of the checkout (../rti_bo100_r5.yaml) outside it: the
    # packaged case of that file name, if there is one, is named, not substituted
    name = packaged.case_name(p.name)
    hint = (f"; the packaged case of that file name is base_config: {name}"
            if name in packaged.names() else
            f"; a packaged case by name: one of {', '.join(packaged.names())}")
    raise SweepError(f"{sweep_path}: base_config: file not found ({tried}){hint}")


def _read_base(path: Path, data: dict) -> dict:
    """The resolved base configuration: base_config (a case file) <- base (a mapping)."""
    where = str(path)
    base_path = _resolve_base_path(path, data["base_config"]) if "base_config" in data else None
    base_map = data.get("base", {}) or {}
    if not isinstance(base_map, dict):
        raise SweepError(f"{where}: base: expected a config mapping, got {base_map!r}")
    try:
        base_cfg = load_config(base_path, data=copy.deepcopy(base_map))
    except ConfigError as exc:
        raise SweepError(f"{where}: base: {exc}") from None
    return base_cfg.to_dict()


def _read_grid(where: str, data: dict) -> list[tuple[str, list]]:
    """grid: [(dotted key, values)], every key checked, no value listed twice."""
    grid = data.get("grid", {}) or {}
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid: expected a mapping of dotted keys to lists, "
                         f"got {grid!r}")
    grid_items = []
    for key, values in grid.items():
        k = _check_key(f"{where}: grid", key)
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: grid: {k}: expected a non-empty list of values, "
                             f"got {values!r}")
        seen = []
        for v in values:
            # true == 1 in Python, but they are different settings (1 and 1.0 are not)
            if any(s == v and isinstance(s, bool) == isinstance(v, bool) for s in seen):
                raise SweepError(f"{where}: grid: {k}: value {v!r} is listed twice")
            seen.append(v)
        grid_items.append((k, values))
    if len({k for k, _ in grid_items}) != len(grid_items):
        raise SweepError(f"{where}: grid: a key is listed twice")
    return grid_items


def _read_members(where: str, data: dict) -> list[dict]:
    """members: one override mapping per extra member."""
    extra = data.get("members", []) or []
    if not isinstance(extra, list):
        raise SweepError(f"{where}: members: expected a list of override mappings, got {extra!r}")
    member_overrides = []
    for i, m in enumerate(extra):
        if not isinstance(m, dict):
            raise SweepError(f"{where}: members[{i}]: expected a mapping of dotted keys to "
                             f"values, got {m!r}")
        ov = {}
        for key, value in m.items():
            if not isinstance(key, str) or not key.strip():
                raise SweepError(f"{where}: members[{i}]: a key must be a dotted name, "
                                 f"got {key!r}")
            key = key.strip()
            if key in RESERVED:
                raise SweepError(f"{where}: members[{i}]: {key}: cannot be set per member "
                                 f"({RESERVED[key]})")
            # unknown keys are left to the member's own run: it fails alone, with the
            # run's one-line message (an unknown grid key would fail all, so is refused)
            ov[key] = value
        member_overrides.append(ov)
    return member_overrides


def _expand(overrides: list[dict], folder: Path) -> tuple[list[str], list[Member]]:
    """Every swept key (in order of appearance) and the members, uniquely named."""
    keys: list[str] = []
    for ov in overrides:
        for k in ov:
            if k not in keys:
                keys.append(k)
    labels = _labels(keys)
    members, used = [], set()
    for ov in overrides:
        nm = member_name(ov, labels)
        base_nm, n = nm, 2
        while nm in used or nm in ("logs",):
            nm, n = f"{base_nm}_{n}", n + 1
        used.add(nm)
        members.append(Member(name=nm, overrides=ov, run_dir=folder / nm))
    return keys, members


def load_sweep(path, output_dir=None) -> Sweep:
    """Read, validate and expand a sweep file (raises SweepError / ConfigError)."""
    path = Path(path)
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise SweepError(str(exc)) from None
    text = path.read_text()
    where = str(path)
    for key in data:
        if key not in SWEEP_KEYS:
            close = difflib.get_close_matches(str(key), SWEEP_KEYS, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise SweepError(f"{where}: unknown top-level key '{key}'{hint}; a sweep file has "
                             f"{', '.join(SWEEP_KEYS)}")
    try:
        name = check_name("name", data["name"]) if "name" in data else plain_name(path.stem)
    except ConfigError as exc:
        raise SweepError(f"{where}: {exc}") from None
    base = _read_base(path, data)
    folder = output_dir or base["output"]["dir"] or str(Path("renders") / name)
    base["output"]["dir"] = None
    grid_items = _read_grid(where, data)
    member_overrides = _read_members(where, data)
    count = math.prod(len(v) for _, v in grid_items) if grid_items else 0
    if count + len(member_overrides) > MAX_MEMBERS:
        raise SweepError(f"{where}: grid: {count + len(member_overrides)} members, more than "
                         f"{MAX_MEMBERS}; split the sweep")
    overrides = [dict(zip([k for k, _ in grid_items], combo))
                 for combo in itertools.product(*[v for _, v in grid_items])] \
        if grid_items else []
    overrides += member_overrides
    if not overrides:
        raise SweepError(f"{where}: no members: give a grid: and/or members:")
    from ...io.runfolder import RunFolderError, expand
    try:
        folder = expand(folder)
    except RunFolderError as exc:
        raise SweepError(f"{where}: {exc}") from None
    keys, members = _expand(overrides, folder)
    for m in members:
        if len(m.name) > MAX_MEMBER_NAME:
            raise SweepError(f"{where}: member name {m.name[:40]}... is {len(m.name)} "
                             f"characters, more than {MAX_MEMBER_NAME}; use shorter values")
        if m.run_dir.parent != folder or m.name in (".", ".."):
            raise SweepError(f"{where}: member name {m.name!r:.60} is not a plain name")
    sw = Sweep(path=path, name=name, folder=folder, base=base, keys=keys,
               members=members, text=text)
    _refuse_same_runs(where, sw)
    return sw


def _refuse_same_runs(where: str, sw: Sweep) -> None:
    """SweepError if two members resolve to one configuration (their names aside): a
    grid's ``1e2`` (a YAML string, coerced to 100) beside 100, or a ``members:`` entry
    that repeats a grid point, would run the same, deterministic, run twice.  A member
    whose configuration is invalid is left to fail on its own."""
    seen: dict[str, str] = {}
    for m in sw.members:
        try:
            resolved = sw.member_config(m).to_dict()
        except ConfigError:
            continue
        resolved.pop("name", None)
        key = json.dumps(resolved, sort_keys=True, default=str)
        if key in seen:
            raise SweepError(f"{where}: members {seen[key]} and {m.name} are the same run "
                             f"(the same configuration once resolved); give each once")
        seen[key] = m.name


# --------------------------------------------------------------- member state
def config_differences(stored: dict, expected: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two configuration mappings, ignoring
    cosmetic keys and keys only one side has (a key added to the code since the run)."""
    out = []
    for k in stored.keys() & expected.keys():
        path = f"{prefix}{k}"
        if path in _COSMETIC:
            continue
        a, b = stored[k], expected[k]
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, path + ".")
        elif a != b:
            out.append(f"{path}: {a!r} -> {b!r}")
    return sorted(out)


def _read_json(path: Path) -> dict | None:
    """The JSON mapping in ``path``; None if absent, unreadable or not a mapping (a
    damaged record reads as no record)."""
    return output.read_json_record(path)


def member_state(run_dir: Path, expected: dict | None) -> tuple[str, str]:
    """('done' | 'resume' | 'fresh' | 'conflict', why) for a member's run folder.

    ``expected`` is the member's resolved configuration (Config.to_dict()).  A folder that
    holds a run of another configuration (the sweep file was edited) is a conflict: it is
    never deleted; the member fails with a message saying what differs."""
    run_dir = Path(run_dir)
    if not run_dir.exists() or not any(run_dir.iterdir()):
        return "fresh", "new"
    if expected is None:  # invalid configuration: the run fails before touching the folder
        return "fresh", "invalid configuration"
    from ...io import checkpoint
    if checkpoint.pickles(run_dir / "checkpoints"):
        return "conflict", (f"{run_dir.name}/checkpoints holds a pickle, which rti-taichi "
                            f"never opens (it can run code); remove the folder to re-run")
    from ...io.runfolder import read_marker
    if read_marker(run_dir) is None:
        return "conflict", (f"{run_dir} exists but is not a run folder of rti-taichi (no "
                            f"marker); remove it or choose another sweep folder")
    try:
        stored = read_yaml(run_dir / "config.yaml")
    except ConfigError:
        stored = None
    if not isinstance(stored, dict):
        return "conflict", (f"{run_dir} exists but holds no run of this sweep (no readable "
                            f"config.yaml); remove it or choose another sweep folder")
    diff = config_differences(stored, expected)
    if diff:
        more = f" and {len(diff) - 3} more" if len(diff) > 3 else ""
        return "conflict", (f"{run_dir.name}/ holds a run of another configuration "
                            f"({'; '.join(diff[:3])}{more}); remove it to re-run")
    summary = _read_json(run_dir / "summary.json")
    status = summary.get("status") if isinstance(summary, dict) else None
    if status in SUCCESS:
        return "done", status
    has_ckpt = bool(checkpoint.listing(run_dir / "checkpoints"))
    if has_ckpt and (status is None or status in RESUMABLE):
        return "resume", f"resuming ({status or 'no summary'})"
    return "fresh", f"re-running ({status or 'incomplete'})"
