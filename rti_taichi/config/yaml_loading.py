"""The one YAML reader of this program: case files, sweep files, ``--set`` values.

The input may be hostile or mistaken, so nothing it says is trusted before it is bounded:
at most :data:`_MAX_FILE_BYTES` of strict UTF-8 (a BOM is skipped), at most
:data:`_MAX_YAML_NODES` nodes counted with every alias expanded *before* anything is
constructed (an alias bomb of a few hundred bytes is refused in milliseconds), merge keys
(``<<: *base``) allowed, an explicit key given twice refused, safe tags only.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError, _clip

# A case file is a few hundred bytes (the largest, rti_he1999.yaml, 2 kB with its
# comments) and a sweep file about 1 kB: a megabyte is a mistake (or an attack), refused
# before it is parsed.
_MAX_FILE_BYTES = 1 << 20
# The largest case file is ~75 YAML nodes.  The limit counts every alias as a copy of
# what it names -- what the program would hold after construction -- so that a 421-byte
# "billion laughs" of nested anchors (9^9 nodes expanded) is refused before it exists.
_MAX_YAML_NODES = 10_000
# PyYAML's scanner reads ~30 k tokens a second: a list of 300 k items (600 kB, under the
# size limit) took 19 s to reach the node count above.  Items of a sequence are separated
# by commas (flow) or begin with dashes (block), so the text's commas and dashes are
# counted first.  A string can hold them too ("2026-12-22", "-1"), hence the margin: no
# key takes a value with tens of thousands of them, and a packaged file has at most 50.
_MAX_SEPARATORS = 4 * _MAX_YAML_NODES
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
        self.paths: dict[int, str] = {}  # id of a mapping -> its dotted path ("case.")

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
                raise _DuplicateKey(self.paths.get(id(node), "") + str(key),
                                    key_node.start_mark.line + 1)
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


def _mapping_paths(root) -> dict[int, str]:
    """id of each mapping node -> the dotted path of the key it is the value of ("" for
    the top level, "case." for the case section), where it is first reached: so that a
    key given twice is named as the user knows it (case.bond, not bond).  Called after
    _expanded_size, so the graph has no cycle."""
    paths: dict[int, str] = {}
    stack = [(root, "")]
    while stack:
        node, prefix = stack.pop()
        if isinstance(node, yaml.SequenceNode):
            stack.extend((c, prefix) for c in node.value)
            continue
        if not isinstance(node, yaml.MappingNode) or id(node) in paths:
            continue
        paths[id(node)] = prefix
        for key_node, value_node in node.value:
            merged = key_node.tag == _MERGE_TAG
            name = "" if merged or not isinstance(key_node, yaml.ScalarNode) \
                else f"{key_node.value}."
            stack.append((value_node, prefix + name))
    return paths


def _load_yaml(text: str, source: str) -> Any:
    """The one YAML parser of this program (case files, sweep files, ``--set`` values):
    safe tags only, the node graph composed and its expanded size checked before any
    object is constructed, merge keys, no duplicate keys.  Raises ConfigError naming
    ``source``; a duplicate key is the error's key."""
    separators = text.count(",") + text.count("-")
    if separators > _MAX_SEPARATORS:
        raise ConfigError("", f"{source}: {separators} commas and dashes, more items than "
                              f"the {_MAX_YAML_NODES} YAML nodes a file may hold (a case "
                              f"file has ~75); refusing it")
    loader = None
    try:
        # (inside the try: PyYAML's reader refuses a control character in the constructor)
        loader = _UniqueKeyLoader(text)
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_size(node, _MAX_YAML_NODES)
        if n > _MAX_YAML_NODES:
            raise ConfigError("", f"{source}: more than {_MAX_YAML_NODES} YAML nodes once "
                                  f"its aliases are expanded (a case file has ~75); "
                                  f"refusing it")
        loader.paths = _mapping_paths(node)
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
        if loader is not None:
            loader.dispose()


def read_yaml(path: str | Path) -> dict:
    """The mapping of a YAML file (a case or a sweep file), read through _load_yaml."""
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
