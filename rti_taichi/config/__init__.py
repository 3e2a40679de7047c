"""Run configuration: typed dataclasses, YAML loading, ``--set`` overrides, validation.

Every key has a default here (this module is the one defaults file); case files only
override what differs.  Physical parameters are derived in one place,
:meth:`Config.derived`, with the project's conventions:

* Re = rho_heavy * sqrt(g H^3) / mu_heavy          (seed paper, section IV)
* Bo = (rho_heavy - rho_light) g H^2 / sigma        (seed paper, section III)
* t* = t sqrt(g / H)  (if g = 0, as for the static drop, t* = t in seconds)

User errors raise :class:`ConfigError`, which names the key; the CLI turns it into one
line and exit code 2.  The input may be hostile or mistaken, so nothing it says is
trusted before it is bounded:

* YAML is read through one loader (:func:`_load_yaml`, for files and ``--set`` values):
  at most :data:`_MAX_FILE_BYTES` of strict UTF-8, at most :data:`_MAX_YAML_NODES` nodes
  counted with every alias expanded *before* anything is constructed (an alias bomb of
  a few hundred bytes is refused in milliseconds), merge keys (``<<: *base``) allowed,
  an explicit key given twice refused;
* ``name`` is a plain folder name (:func:`check_name`);
* every numeric key has one documented range, in :data:`BOUNDS`;
* what a run will write and allocate (:func:`resource_estimate`) is counted, from the
  numbers alone, and refused past the limits before anything proportional is built;
* a message shows user values through :func:`_shown`, so no message is long.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import reprlib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A user error in the configuration: ``key`` names the offending key."""

    def __init__(self, key: str, message: str):
        self.key = key
        # an unknown key is user text: shown bounded and on one line, like a value
        plain = isinstance(key, str) and key.isprintable() and len(key) <= _MAX_KEY_SHOWN
        shown = key if plain else _shown(key)
        super().__init__(f"{shown}: {message}" if key else message)


# Every message that shows a user value shows it through _shown: a value may be a
# megabyte string or a list of thousands, and the CLI prints an error as one line.
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 40     # characters of a string / of any other repr
_REPR.maxlong = 40                        # digits of an integer
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4   # items shown
_REPR.maxlevel = 3                        # nesting shown
_MAX_SHOWN = 120                          # characters of a shown value, in all
_MAX_KEY_SHOWN = 80                       # a dotted key longer than this is user text


def _clip(text: str, limit: int = 2 * _MAX_SHOWN) -> str:
    """``text`` on one line of at most ``limit`` characters (a library's message may
    quote user text too)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _shown(value: Any) -> str:
    """A bounded repr of a user value for a message: at most _MAX_SHOWN characters."""
    try:
        text = _REPR.repr(value)
    except ValueError:  # an int past sys.get_int_max_str_digits() has no decimal repr
        return f"<an integer of {value.bit_length()} bits>" if isinstance(value, int) \
            else f"<a {type(value).__name__}>"
    return text if len(text) <= _MAX_SHOWN else text[: _MAX_SHOWN - 3] + "..."


@dataclass
class InterfaceConfig:
    mean: float = 1.0          # m, mean height of the interface above the bottom wall
    amplitude: float = 0.15    # m, amplitude of the single-mode perturbation
    shape: str = "sin"         # sin: y = mean - a sin(2 pi m x/H); cos: y = mean + a cos(2 pi m x/H)
    mode: int = 1              # number of wavelengths across the width


@dataclass
class CaseConfig:
    kind: str = "rti"              # rti | stratified (heavy below, flat: stays at rest) | droplet
    width: float = 1.0             # H, m
    height: float = 2.0            # m
    gravity: float = 1.0           # g, m/s^2, acting in -y
    rho_light: float = 1.0         # kg/m^3, the lower (light) fluid
    density_ratio: float = 1.8     # rho_heavy / rho_light
    viscosity_ratio: float | None = 1.8  # mu_heavy / mu_light; null: equal kinematic viscosity
    reynolds: float = 420.0        # Re = rho_heavy sqrt(g H^3) / mu_heavy
    bond: float | None = None      # Bo = (rho_heavy - rho_light) g H^2 / sigma; null: no tension
    sigma: float | None = None     # N/m; if set, overrides bond (the way to set tension at g = 0)
    viscosity: float | None = None  # Pa s, mu_heavy directly; overrides reynolds (needed at g = 0)
    drop_radius: float = 0.25      # droplet case: radius in units of H
    layout: str = "lattice"        # lattice | rings (droplet: concentric rings, a round drop)
    #                                | columns (rti: each lattice column split at the interface)
    sides: str = "walls"           # walls | periodic (left/right boundaries)
    interface: InterfaceConfig = field(default_factory=InterfaceConfig)


@dataclass
class ResolutionConfig:
    nx: int = 60                   # particles across the width; ny = nx * height / width


@dataclass
class TimeConfig:
    t_end: float = 5.0             # in t*


@dataclass
class SolverConfig:
    h_over_dx: float = 1.0         # smoothing length / particle spacing (support 3h)
    cfl: float = 0.4               # dt <= cfl * h / u_max
    viscous_coeff: float = 0.25    # dt <= viscous_coeff * h^2 / nu_max (explicit limit: 0.52)
    force_coeff: float = 0.25      # dt <= force_coeff * sqrt(h / |a|max)
    capillary_coeff: float = 0.5   # dt <= capillary_coeff * sqrt(rho_mean h^3 / (2 pi sigma))
    dt_max: float | None = None    # t*, optional cap on the time step
    dt_fixed: float | None = None  # t*, force a constant step (for tests); ignores the limits
    viscous_form: str = "morris"   # morris | divfree (see viscosity.py)
    viscous_stress: str = "full"   # full: div(mu (grad v + grad v^T)) | laplacian: div(mu grad v)
    #                                (morris form; the divfree pair form is the full stress)
    shifting: float = 0.2          # Xu et al. (2009) shifting coefficient C; 0 switches it off
    shifting_interface: str = "tangential"  # tangential | full: shifting on interface particles
    shifting_max: float = 0.1      # largest shift per step, in units of dx
    shifting_velocity_correction: bool = False  # v += (grad v) . dr after a shift
    density_relaxation: float = 0.05  # gamma of the PPE's density-invariance term; 0: off
    ppe_tol: float = 1.0e-6        # relative residual of the PPE Krylov solve
    ppe_maxiter: int = 300
    amg_rebuild_every: int = 25    # steps between AMG hierarchy rebuilds
    amg_rebuild_iters: int = 40    # ... or when the Krylov iterations exceed this
    sort_every: int = 50           # steps between renumberings of the particles by cell; 0: never
    neighbour_capacity: int = 0    # 0: sized automatically from h/dx
    interface_threshold: float = 0.1  # |grad C| h above which a particle is "on the interface"
    density_scaled_csf: bool = True   # Brackbill's density-weighted delta (uniform acceleration)
    max_speed_factor: float = 20.0    # watchdog: stop if |v| > factor * sqrt(g H)
    ppe_fail_limit: int = 5           # watchdog: stop after this many PPE failures in a row
    stop_at_wall: bool = True      # stop when the spike tip is within 2 dx of the bottom wall


@dataclass
class OutputConfig:
    dir: str | None = None         # run folder; default renders/<config name>
    every: float = 0.05            # t* between diagnostics rows and frames
    snapshot_times: list | None = None  # t*; null: every whole t* up to t_end (1..5 by default)
    checkpoint_every: float = 1.0  # t* between checkpoints
    video: bool = True             # frames + video.mp4
    frame_height: int = 720        # px
    right_field: str = "pressure"  # pressure | speed | vorticity
    vtk: bool = False              # also write snapshots as .vtp + .pvd
    progress: bool = True          # progress bar on stderr


@dataclass
class Config:
    name: str = "rti_default"
    case: CaseConfig = field(default_factory=CaseConfig)
    resolution: ResolutionConfig = field(default_factory=ResolutionConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    # ------------------------------------------------------------------ derived
    def snapshot_times(self) -> list[float]:
        if self.output.snapshot_times is not None:
            return sorted(set(float(t) for t in self.output.snapshot_times))
        return [float(k) for k in range(1, int(math.floor(self.time.t_end + _TIME_EPS)) + 1)]

    def derived(self) -> "Derived":
        return Derived.from_config(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


@dataclass
class Derived:
    """Quantities computed once from the configuration (SI units)."""

    nx: int
    ny: int
    n_particles: int
    dx: float
    h: float
    rho_light: float
    rho_heavy: float
    mu_light: float
    mu_heavy: float
    sigma: float
    gravity: float
    time_unit: float     # s per unit of t*

    @staticmethod
    def from_config(cfg: Config) -> "Derived":
        c = cfg.case
        nx = int(cfg.resolution.nx)
        dx = c.width / nx
        ny = int(round(c.height / dx))
        rho_l = c.rho_light
        rho_h = c.rho_light * c.density_ratio
        if c.viscosity is not None:
            mu_h = c.viscosity
        else:
            mu_h = rho_h * math.sqrt(c.gravity * c.width ** 3) / c.reynolds
        vr = c.viscosity_ratio if c.viscosity_ratio is not None else c.density_ratio
        mu_l = mu_h / vr
        if c.sigma is not None:
            sigma = c.sigma
        elif c.bond is not None:
            sigma = abs(rho_h - rho_l) * c.gravity * c.width ** 2 / c.bond
        else:
            sigma = 0.0
        time_unit = math.sqrt(c.width / c.gravity) if c.gravity > 0 else 1.0
        return Derived(nx=nx, ny=ny, n_particles=nx * ny, dx=dx,
                       h=cfg.solver.h_over_dx * dx, rho_light=rho_l, rho_heavy=rho_h,
                       mu_light=mu_l, mu_heavy=mu_h, sigma=sigma, gravity=c.gravity,
                       time_unit=time_unit)


# ---------------------------------------------------------------------- loading
_SECTIONS = {"case": CaseConfig, "resolution": ResolutionConfig, "time": TimeConfig,
             "solver": SolverConfig, "output": OutputConfig}


def _known_keys(cls, prefix="") -> list[str]:
    keys = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        keys.append(path)
        if dataclasses.is_dataclass(hints[f.name]):
            keys.extend(_known_keys(hints[f.name], path + "."))
    return keys


ALL_KEYS = _known_keys(Config)


def _unknown(path: str) -> ConfigError:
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


def _coerce(path: str, value: Any, hint) -> Any:
    """Check ``value`` against the dataclass type ``hint``; ints are accepted as floats."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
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
        value = _number_text(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {_shown(value)}")
        if not math.isfinite(_as_float(value)):
            raise ConfigError(path, f"must be finite, got {_shown(value)}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_shown(value)}")
        return value
    if hint is list or origin is list:
        if not isinstance(value, list):
            raise ConfigError(path, f"expected a list, got {_shown(value)}")
        if len(value) > _MAX_LIST_ITEMS:
            raise ConfigError(path, f"{len(value)} items; at most {_MAX_LIST_ITEMS}")
        out = []
        for v in value:
            v = _number_text(v)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(path, f"expected a list of numbers, got {_shown(v)}")
            if not math.isfinite(_as_float(v)):
                raise ConfigError(path, f"every item must be finite, got {_shown(v)}")
            out.append(float(v))
        return out
    return value


def _build(cls, data: dict, prefix: str):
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
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


# ------------------------------------------------------------------------- YAML
# A case file is a few hundred bytes (the largest, rti_he1999.yaml, 2 kB with its
# comments) and a sweep file about 1 kB: a megabyte is a mistake (or an attack), refused
# before it is parsed.
_MAX_FILE_BYTES = 1 << 20
# The largest case file is ~75 YAML nodes.  The limit counts every alias as a copy of
# what it names -- what the program would hold after construction -- so that a 421-byte
# "billion laughs" of nested anchors (9^9 nodes expanded) is refused before it exists.
_MAX_YAML_NODES = 10_000
_UTF8_BOM = b"\xef\xbb\xbf"
_MERGE_TAG = "tag:yaml.org,2002:merge"
_VALUE_TAG = "tag:yaml.org,2002:value"   # a plain "=" scalar; PyYAML reads it as a string


class _DuplicateKey(Exception):
    def __init__(self, key: str, line: int):
        self.key, self.line = key, line


class _RecursiveAlias(Exception):
    def __init__(self, line: int):
        self.line = line


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last)
    and resolves merge keys (``<<: *base``, ``<<: [*a, *b]``) by YAML's rule: the
    mapping's own keys override merged ones, and of the merged mappings the first listed
    wins.  Only a mapping's own explicit keys must be unique."""

    def __init__(self, stream):
        super().__init__(stream)
        self._flat: set[int] = set()   # ids of the mappings already checked and flattened

    def flatten_mapping(self, node):
        # PyYAML 6.0.3's own flatten_mapping drops merged keys by the id() of their text,
        # which depends on string interning: a key of one letter from a nested merge
        # keeps the base's value.  This one orders the pairs so that the dict's
        # last-one-wins gives the rule above.  The own keys are checked first, once per
        # node (an anchored base is flattened when a merge uses it and when it is built).
        if id(node) in self._flat:
            return
        self._flat.add(id(node))
        self._check_unique(node)
        merged, own = [], []
        for key_node, value_node in node.value:
            if key_node.tag != _MERGE_TAG:
                if key_node.tag == _VALUE_TAG:
                    key_node.tag = "tag:yaml.org,2002:str"
                own.append((key_node, value_node))
                continue
            sources = (value_node.value if isinstance(value_node, yaml.SequenceNode)
                       else [value_node])
            for sub in reversed(sources):   # the first listed goes last: it wins
                if not isinstance(sub, yaml.MappingNode):
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping", node.start_mark,
                        f"expected a mapping or a list of mappings to merge, found {sub.id}",
                        sub.start_mark)
                self.flatten_mapping(sub)
                merged.extend(sub.value)
        node.value = merged + own

    def _check_unique(self, node):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                key = "<<"
            elif key_node.tag == _VALUE_TAG:
                key = key_node.value
            else:
                key = self.construct_object(key_node)
            try:
                hash(key)
            except TypeError:   # an unhashable key: SafeLoader's own error follows
                continue
            if key in seen:
                raise _DuplicateKey(str(key), key_node.start_mark.line + 1)
            seen.add(key)


def _expanded_size(root, limit: int) -> int:
    """Nodes of the composed YAML graph with every alias expanded: size(node) = 1 + the
    children's sizes, memoised per node, so counting costs O(graph), not O(expansion).
    Stops as soon as the count passes ``limit``; raises _RecursiveAlias for an anchor
    used inside itself (its expansion is infinite)."""
    size: dict[int, int] = {}
    open_ids: set[int] = set()          # entered, not finished: the current path
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            children = node.value
        else:
            children = []
        if finished:
            open_ids.discard(id(node))
            size[id(node)] = total = 1 + sum(size[id(c)] for c in children)
            if total > limit:
                return total
            continue
        if id(node) in size:
            continue
        if id(node) in open_ids:
            raise _RecursiveAlias(node.start_mark.line + 1)
        open_ids.add(id(node))
        stack.append((node, True))
        for c in children:
            if id(c) in open_ids:
                raise _RecursiveAlias(c.start_mark.line + 1)
            if id(c) not in size:
                stack.append((c, False))
    return size[id(root)]


def _load_yaml(text: str, source: str) -> Any:
    """The one YAML parser of this program (case files, sweep files, ``--set`` values):
    safe tags only, the node graph composed and its expanded size checked before any
    object is constructed, merge keys, no duplicate keys.  Raises ConfigError naming
    ``source``; a duplicate key is the error's key."""
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_size(node, _MAX_YAML_NODES)
        if n > _MAX_YAML_NODES:
            raise ConfigError("", f"{source}: more than {_MAX_YAML_NODES} YAML nodes once "
                                  f"its aliases are expanded (a case file has ~75); "
                                  f"refusing it")
        return loader.construct_document(node)
    except _DuplicateKey as exc:
        raise ConfigError(exc.key, f"given twice in {source} (line {exc.line}); the first "
                                   f"value would be silently ignored") from None
    except _RecursiveAlias as exc:
        raise ConfigError("", f"{source}: an alias used inside its own anchor (line "
                              f"{exc.line}) has no finite value") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("", f"YAML syntax error in {source}{where}: "
                              f"{_clip(exc.problem or exc.context or '')}") from None
    except yaml.YAMLError as exc:
        raise ConfigError("", f"YAML error in {source}: {_clip(exc)}") from None
    except RecursionError:  # the composer recurses once per nesting level
        raise ConfigError("", f"{source}: nested too deeply") from None
    except ConfigError:
        raise
    except (ValueError, TypeError, OverflowError) as exc:  # e.g. an int of 5000 digits
        raise ConfigError("", f"cannot read {source}: {_clip(exc)}") from None
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", f"config file not found: {path}")
    try:
        with path.open("rb") as f:
            raw = f.read(_MAX_FILE_BYTES + 1)   # never more, whatever stat says
    except OSError as exc:
        raise ConfigError("", f"cannot read {path}: {exc.strerror or exc}") from None
    if len(raw) > _MAX_FILE_BYTES:
        raise ConfigError("", f"{path} is larger than {_MAX_FILE_BYTES >> 20} MiB; a case "
                              f"file is a few hundred bytes")
    skip = len(_UTF8_BOM) if raw.startswith(_UTF8_BOM) else 0
    try:
        text = raw[skip:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError("", f"{path} is not UTF-8 text (byte 0x{raw[skip + exc.start]:02x} "
                              f"at byte offset {skip + exc.start})") from None
    data = _load_yaml(text, str(path))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", f"{path}: the top level must be a mapping")
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a dotted key and a YAML value."""
    if "=" not in text:
        raise ConfigError(text, "an override must look like KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if key not in ALL_KEYS:
        raise _unknown(key)
    if len(raw) > _MAX_FILE_BYTES:
        raise ConfigError(key, f"the value is longer than {_MAX_FILE_BYTES >> 20} MiB")
    try:
        value = _load_yaml(raw, "the value") if raw.strip() else None
    except ConfigError as exc:
        raise ConfigError(key, f"cannot parse value {_shown(raw)} as YAML: {exc}") from None
    return key, value


def overrides_to_dict(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


# ------------------------------------------------------------------------ names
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


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                data: dict | None = None) -> Config:
    """Defaults <- YAML file (or ``data``) <- ``--set`` overrides, validated."""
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
    names = {f.name for f in dataclasses.fields(Config)}
    for key in merged:
        if key not in names:
            raise _unknown(str(key))
    kwargs = {}
    for key, value in merged.items():
        if key == "name":
            kwargs["name"] = check_name("name", value)
        else:
            kwargs[key] = _build(_SECTIONS[key], value or {}, key + ".")
    cfg = Config(**kwargs)
    validate(cfg)
    return cfg


# ----------------------------------------------------------------------- bounds
# Memory per particle (fields, neighbour table with ~80 slots, CSR) is ~3 kB; refuse runs
# that cannot fit in a few GB rather than let them die in the middle.
_BYTES_PER_PARTICLE = 3000
_MAX_PARTICLES = 4_000_000


class Bound(typing.NamedTuple):
    """The supported range of one numeric key: [low, high], or (low, high] with
    ``low_open``; ``reason`` says where the numbers come from."""
    low: float
    high: float
    reason: str
    low_open: bool = False


# Every numeric key of the dataclasses, once (tests/test_config_safety.py checks that
# none is missing).  Generous for real physics, but a value past these is a typo or an
# attack: refused in one line before it can size an allocation or a loop.  Keys that may
# be null are checked when set.
BOUNDS: dict[str, Bound] = {
    # ---- box and fluids (SI units)
    "case.width": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
    "case.height": Bound(1e-6, 1e6, "m: micrometre films to 1000 km layers"),
    "case.gravity": Bound(0.0, 1e6, "m/s^2: 0 for the static drop; an ultracentrifuge "
                                    "reaches ~1e6"),
    "case.rho_light": Bound(0.0, 1e5, "kg/m^3: the densest metal (osmium) is 22 600",
                            low_open=True),
    "case.density_ratio": Bound(0.0, 1e3, "water over air is ~830; below 1 the interface "
                                          "is stable (a warning)", low_open=True),
    "case.viscosity_ratio": Bound(0.0, 1e6, "glycerol over air is ~8e4", low_open=True),
    "case.reynolds": Bound(0.0, 1e6, "far past any resolution a particle run reaches",
                           low_open=True),
    "case.bond": Bound(0.0, 1e6, "Bo 1e6: tension negligible (null switches it off)",
                       low_open=True),
    "case.sigma": Bound(0.0, 1e6, "N/m: mercury is 0.49; room for scaled units"),
    "case.viscosity": Bound(0.0, 1e6, "Pa s: honey ~10, molten glass ~1e4", low_open=True),
    "case.drop_radius": Bound(0.0, 0.5, "units of H: the drop must fit in the box",
                              low_open=True),
    "case.interface.mean": Bound(0.0, 1e6, "m: a height in the box (checked against "
                                           "case.height below)"),
    "case.interface.amplitude": Bound(-1e6, 1e6, "m: a height in the box (checked "
                                                 "against case.height below)"),
    "case.interface.mode": Bound(1, 1000, "wavelengths across the width: 1000 needs "
                                          "nx >> 1000 to resolve"),
    # ---- resolution and time
    "resolution.nx": Bound(8, _MAX_PARTICLES, "at least a support 3h across; the "
                                              "particle count nx*ny is checked below"),
    "time.t_end": Bound(0.0, 1e3, "t*: the cases end at 5; the default snapshots are "
                                  "every whole t*", low_open=True),
    # ---- solver
    "solver.h_over_dx": Bound(0.9, 1.6, "the range the operators are validated in: "
                                        "fewer neighbours below, (3h)^2 cost above"),
    "solver.cfl": Bound(0.0, 1.0, "beyond 1 a particle crosses h in one step",
                        low_open=True),
    "solver.viscous_coeff": Bound(0.0, 1.0, "the explicit viscous limit is 0.52",
                                  low_open=True),
    "solver.force_coeff": Bound(0.0, 1.0, "dt <= coeff sqrt(h/|a|): 1 is the limit itself",
                                low_open=True),
    "solver.capillary_coeff": Bound(0.0, 1.0, "Brackbill's capillary limit is 1",
                                    low_open=True),
    "solver.dt_max": Bound(0.0, 1e3, "t*: no longer than the longest run", low_open=True),
    "solver.dt_fixed": Bound(0.0, 1e3, "t*: no longer than the longest run", low_open=True),
    "solver.shifting": Bound(0.0, 2.0, "Xu et al. use 0.01-0.2; 0 switches it off"),
    "solver.shifting_max": Bound(0.0, 1.0, "dx per step: more reorders the lattice"),
    "solver.density_relaxation": Bound(0.0, 1.0, "a fraction of the density error per "
                                                 "step"),
    "solver.ppe_tol": Bound(1e-15, 0.1, "float64 cannot resolve a relative residual below "
                                        "~1e-15; above 0.1 the pressure is noise"),
    "solver.ppe_maxiter": Bound(1, 100_000, "Krylov iterations: the AMG-preconditioned "
                                            "solve needs tens"),
    "solver.amg_rebuild_every": Bound(1, 1_000_000, "steps; 1e6: never, in practice"),
    "solver.amg_rebuild_iters": Bound(1, 100_000, "Krylov iterations, as ppe_maxiter"),
    "solver.sort_every": Bound(0, 1_000_000, "steps; 0: never"),
    "solver.neighbour_capacity": Bound(0, 1024, "0 = automatic; support 3h at h/dx 1.6 "
                                                "holds ~130 neighbours with compression "
                                                "headroom (automatic: 132)"),
    "solver.interface_threshold": Bound(0.0, 1.0, "|grad C| h: a unit colour jump smoothed "
                                                  "over ~h stays below 1"),
    "solver.max_speed_factor": Bound(0.0, 1e4, "x sqrt(gH): free fall over the box reaches "
                                               "~1.4", low_open=True),
    "solver.ppe_fail_limit": Bound(1, 1000, "PPE failures in a row before the watchdog "
                                            "stops"),
    # ---- output
    "output.every": Bound(1e-6, 1e6, "t*: far below any time step; the row and frame "
                                     "counts are limited below"),
    "output.checkpoint_every": Bound(1e-6, 1e6, "t*: far below any time step; the "
                                                "checkpoint count is limited below"),
    "output.frame_height": Bound(64, 4320, "px: the caption needs 64; 4320 is 8K video"),
}


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _get(cfg: Config, key: str):
    node: Any = cfg
    for part in key.split("."):
        node = getattr(node, part)
    return node


def _check_bounds(cfg: Config) -> None:
    for key, b in BOUNDS.items():
        value = _get(cfg, key)
        if value is None:
            continue
        span = (f"supported range {'(' if b.low_open else '['}{_num(b.low)}, "
                f"{_num(b.high)}]: {b.reason}")
        if value < b.low or (b.low_open and value == b.low):
            op = ">" if b.low_open else ">="
            if b.low == 0 and b.low_open:  # a positive quantity: no reason needed
                raise ConfigError(key, f"must be > 0, got {_shown(value)}")
            raise ConfigError(key, f"must be {op} {_num(b.low)}, got {_shown(value)} "
                                   f"({span})")
        if value > b.high:
            raise ConfigError(key, f"must be <= {_num(b.high)}, got {_shown(value)} ({span})")


# -------------------------------------------------------------------- resources
# What a run writes and allocates follows from a few numbers; count it from them (no
# list of times, no array) and refuse past these limits before anything is built.
_MAX_ROWS = 200_000       # diagnostics rows: the cases write ~100; every row is also kept
#                           in memory and copied into each checkpoint
_MAX_FRAMES = 100_000     # frame_00000.png ...: the names have five digits
_MAX_CHECKPOINTS = 10_000  # the cases write ~5; each is a full copy of the state
_TIME_EPS = 1e-9          # t*: as runner.EPS, the slack of the output-time grid
_FALLBACK_MEMORY = 8 << 30  # bytes, when the OS does not say how much it has
# Per particle: ~1 kB of fields + 32 B per neighbour slot (table, PPE rows, CSR).
_BYTES_PER_PARTICLE_FIELDS = 1000
_BYTES_PER_NEIGHBOUR_SLOT = 32
# Per frame pixel: the Renderer's box buffers (two float64 fields, two float64 scratch
# buffers, an int32 mask, an RGB image: ~39 B), its canvas and base (6 B) and up to 8
# frames queued on the writer (24 B).
_BYTES_PER_FRAME_PIXEL = 70
# On disk (rough): a PNG frame ~0.3 B per pixel; framedata_*.npz 8 float32 arrays per
# particle; a snapshot 6 float64 arrays; a checkpoint (.npz, x2 for its rotation) 56 B.
_PNG_BYTES_PER_PIXEL = 0.3
_FRAMEDATA_BYTES_PER_PARTICLE = 8 * 4
_SNAPSHOT_BYTES_PER_PARTICLE = 48
_CHECKPOINT_BYTES_PER_PARTICLE = 2 * 56


def _grid_count(every: float, t_end: float) -> int:
    """len(runner._grid(every, t_end)), without the list: the multiples of ``every`` up
    to t_end, and t_end itself when it is not one of them."""
    n = int(math.floor(t_end / every + _TIME_EPS))
    return n + 1 + (1 if t_end - round(n * every, 12) > _TIME_EPS else 0)


def _even(n: float) -> int:
    n = int(round(n))
    return n + (n % 2)


def _frame_shape(image_height: int, width: float, height: float) -> tuple[int, int]:
    """(rows, columns) of a frame: the layout of render.Renderer (the box scaled to the
    height left under the caption, then the colour-bar panel), without importing it."""
    H = _even(max(int(image_height), 64))
    fs = max(10, int(round(H / 40)))
    pad = max(8, int(round(0.035 * H)))
    box_h = H - int(round(fs * 1.9)) - pad
    box_w = _even(width * box_h / height)
    return H, _even(pad + box_w + pad + int(round(9.5 * fs)) + pad)


SUPPORT_OVER_H = 3.0   # the quintic kernel's support radius / h (kernel.SUPPORT; tested equal)


def auto_neighbour_slots(h_over_dx: float) -> int:
    """Slots in the neighbour table (solver.neighbour_capacity = 0): the lattice points in
    a disc of radius 3h, with room for the compression a flow can produce (~40 % more).
    The one definition: particles.py sizes its table with it."""
    return int(math.ceil(1.4 * math.pi * (SUPPORT_OVER_H * h_over_dx + 0.5) ** 2)) + 8


_auto_neighbour_slots = auto_neighbour_slots


def _physical_memory() -> int:
    try:
        n = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return _FALLBACK_MEMORY
    return n if n > 0 else _FALLBACK_MEMORY


def resource_estimate(cfg: Config) -> dict:
    """What a run of ``cfg`` will produce and allocate, from the numbers alone (cheap at
    any value: nothing proportional to a count is built)."""
    c, s, o = cfg.case, cfg.solver, cfg.output
    nx = int(cfg.resolution.nx)
    particles = nx * int(round(c.height / (c.width / nx)))     # as Derived
    rows = _grid_count(o.every, cfg.time.t_end)
    frames = rows if o.video else 0
    checkpoints = _grid_count(o.checkpoint_every, cfg.time.t_end) - 1   # not at t* = 0
    if o.snapshot_times is not None:
        snapshots = len(set(o.snapshot_times))
    else:
        snapshots = int(math.floor(cfg.time.t_end + _TIME_EPS))
    slots = s.neighbour_capacity or _auto_neighbour_slots(s.h_over_dx)
    frame_h, frame_w = _frame_shape(o.frame_height, c.width, c.height)
    pixels = frame_h * frame_w
    per_particle = max(_BYTES_PER_PARTICLE,
                       _BYTES_PER_PARTICLE_FIELDS + _BYTES_PER_NEIGHBOUR_SLOT * slots)
    frame_bytes = pixels * _BYTES_PER_FRAME_PIXEL if o.video else 0
    disk = (frames * (_PNG_BYTES_PER_PIXEL * pixels
                      + _FRAMEDATA_BYTES_PER_PARTICLE * particles)
            + snapshots * _SNAPSHOT_BYTES_PER_PARTICLE * particles
            + checkpoints * _CHECKPOINT_BYTES_PER_PARTICLE * particles)
    return {"diagnostics_rows": rows, "frames": frames, "checkpoints": checkpoints,
            "snapshots": snapshots, "particles": particles, "neighbour_slots": slots,
            "frame_pixels": pixels, "frame_shape": (frame_h, frame_w),
            "bytes_per_particle": per_particle, "particle_bytes": particles * per_particle,
            "frame_bytes": frame_bytes,
            "memory_bytes": particles * per_particle + frame_bytes,
            "disk_bytes": int(disk)}


def _check_resources(cfg: Config, est: dict) -> None:
    o, t_end = cfg.output, cfg.time.t_end
    if est["diagnostics_rows"] > _MAX_ROWS:
        raise ConfigError("output.every", f"t_end {t_end:g} / every {o.every:g} gives "
                          f"{est['diagnostics_rows']} diagnostics rows; the limit is "
                          f"{_MAX_ROWS}")
    if est["frames"] > _MAX_FRAMES:
        raise ConfigError("output.every", f"t_end {t_end:g} / every {o.every:g} gives "
                          f"{est['frames']} frames; the limit is {_MAX_FRAMES} (or set "
                          f"output.video: false)")
    if est["checkpoints"] > _MAX_CHECKPOINTS:
        raise ConfigError("output.checkpoint_every",
                          f"t_end {t_end:g} / checkpoint_every {o.checkpoint_every:g} gives "
                          f"{est['checkpoints']} checkpoints; the limit is "
                          f"{_MAX_CHECKPOINTS}")
    have = _physical_memory()
    need = est["memory_bytes"]
    if need > have:
        h, w = est["frame_shape"]
        what = (f"{est['particles']} particles x {est['bytes_per_particle']} B"
                + (f" + frames of {w} x {h} px" if est["frame_bytes"] else ""))
        if est["frame_bytes"] > est["particle_bytes"]:
            key = "output.frame_height"
        elif cfg.solver.neighbour_capacity and est["frame_bytes"] + est["particles"] * max(
                _BYTES_PER_PARTICLE, _BYTES_PER_PARTICLE_FIELDS + _BYTES_PER_NEIGHBOUR_SLOT
                * _auto_neighbour_slots(cfg.solver.h_over_dx)) <= have:
            key = "solver.neighbour_capacity"   # the automatic capacity would fit
        else:
            key = "resolution.nx"
        raise ConfigError(key, f"the run needs about {need / 1e9:.1f} GB ({what}); this "
                               f"machine has {have / 1e9:.1f} GB")


# ------------------------------------------------------------------- validation
def _choice(key, value, options):
    if value not in options:
        raise ConfigError(key, f"must be one of {', '.join(options)}; got {_shown(value)}")


def validate(cfg: Config) -> list[str]:
    """Raise ConfigError on invalid values; return a list of warnings."""
    c, s, o = cfg.case, cfg.solver, cfg.output
    warnings = []
    _choice("case.kind", c.kind, ("rti", "stratified", "droplet"))
    _choice("case.sides", c.sides, ("walls", "periodic"))
    _choice("case.layout", c.layout, ("lattice", "rings", "columns"))
    if c.layout == "columns" and c.kind != "rti":
        raise ConfigError("case.layout", "columns is a layout of the rti case (a perturbed "
                                         f"interface), not of kind {c.kind}")
    _choice("case.interface.shape", c.interface.shape, ("sin", "cos"))
    _choice("solver.shifting_interface", s.shifting_interface, ("tangential", "full"))
    _choice("solver.viscous_form", s.viscous_form, ("morris", "divfree"))
    _choice("solver.viscous_stress", s.viscous_stress, ("full", "laplacian"))
    _choice("output.right_field", o.right_field, ("pressure", "speed", "vorticity"))
    _check_bounds(cfg)
    if c.gravity == 0 and c.viscosity is None:
        raise ConfigError("case.gravity", "g = 0 makes Re meaningless: set case.viscosity (Pa s)")
    if c.bond is not None and c.sigma is None and c.gravity == 0:
        raise ConfigError("case.bond", "with g = 0 a Bond number is meaningless: set case.sigma")
    if c.density_ratio < 1 and c.kind == "rti":
        warnings.append("case.density_ratio < 1: the heavy fluid is below, the interface is "
                        "stable and nothing will grow")
    est = resource_estimate(cfg)
    n = est["particles"]
    if n > _MAX_PARTICLES:
        raise ConfigError("resolution.nx", f"{n} particles need about "
                          f"{n * _BYTES_PER_PARTICLE / 1e9:.0f} GB; the limit is "
                          f"{_MAX_PARTICLES} particles")
    cells = c.height / c.width * cfg.resolution.nx
    if abs(cells - round(cells)) > 1e-9 * max(cells, 1.0):
        raise ConfigError("case.height", f"height/width * nx = {cells:g} must be a whole number "
                          "of particle rows (the lattice must fill the box)")
    if c.bond is not None and c.sigma is None and c.density_ratio == 1:
        warnings.append("case.bond with density_ratio 1: Bo = 0 * g H^2 / sigma gives no "
                        "tension; set case.sigma")
    if c.kind in ("rti", "stratified"):
        lo = c.interface.mean - abs(c.interface.amplitude)
        hi = c.interface.mean + abs(c.interface.amplitude)
        if c.kind == "stratified":
            lo = hi = c.interface.mean
        if lo <= 0 or hi >= c.height:
            mean_inside = 0 < c.interface.mean < c.height
            raise ConfigError("case.interface.amplitude" if mean_inside else
                              "case.interface.mean",
                              f"the interface spans y in [{lo:g}, {hi:g}], outside the box "
                              f"(0, {c.height:g})")
    if c.kind == "droplet":
        r = c.drop_radius * c.width
        if not 0 < r < 0.5 * min(c.width, c.height):
            raise ConfigError("case.drop_radius", f"the drop must fit in the box, got {c.drop_radius}")
    for t in o.snapshot_times or []:
        if t < 0 or t > cfg.time.t_end + 1e-12:
            raise ConfigError("output.snapshot_times",
                              f"{t:g} is outside [0, t_end = {cfg.time.t_end:g}]")
    _check_resources(cfg, est)
    return warnings


def default_config() -> Config:
    """The embedded default: the benchmark of the seed paper (Re 420, ratio 1.8, 60x120)."""
    return load_config()
