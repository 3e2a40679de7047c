"""Run configuration: typed dataclasses, YAML loading, ``--set`` overrides, validation.

The package's bottom layer (it imports nothing of the package).  Its modules:

* :mod:`.schema` -- the one defaults file: every key, its default and what it means (a
  choice key with its options), and :class:`Derived`, the physical parameters derived
  from them in one place, ``case.layout: auto`` resolved;
* :mod:`.errors` -- :class:`ConfigError` (names the key; the CLI prints it as one line,
  exit code 2) and the bounded display of user values in messages;
* :mod:`.yaml_loading` -- the one YAML reader (files, sweep files, ``--set`` values):
  size, UTF-8, alias expansion bounded before construction, merge keys, duplicate keys;
* :mod:`.loading` -- defaults <- file <- overrides, type checks, unknown keys with a
  did-you-mean suggestion;
* :mod:`.names` -- ``name`` is a plain folder name;
* :mod:`.bounds` -- the range of every numeric key (:data:`BOUNDS`) and what a run will
  write and allocate (:func:`resource_estimate`), refused past the limits;
* :mod:`.validation` -- :func:`validate`: choices, bounds, relations, resources;
* :mod:`.packaged` -- the case files shipped in the package.

This module re-exports what the rest of the package and the tests use.
"""
from __future__ import annotations

from .bounds import (_BYTES_PER_PARTICLE, _FALLBACK_MEMORY, _MAX_PARTICLES, BOUNDS,
                     SUPPORT_OVER_H, Bound, _auto_neighbour_slots, _frame_shape,
                     _physical_memory, auto_neighbour_slots, resource_estimate)
from .errors import ConfigError, _clip, _shown
from .loading import (_MAX_LIST_ITEMS, _coerce, _unknown, default_config, load_config,
                      overrides_to_dict, parse_override)
from .names import check_name, plain_name
from .schema import (ALL_KEYS, CHOICES, LAYOUTS_OF_KIND, CaseConfig, Config, Derived,
                     InterfaceConfig, OutputConfig, ResolutionConfig, SolverConfig,
                     TimeConfig, _get, flatten, resolve_layout)
from .validation import validate
from .yaml_loading import _MAX_FILE_BYTES, _MAX_YAML_NODES, _load_yaml, read_yaml

__all__ = [
    "ALL_KEYS", "BOUNDS", "Bound", "CHOICES", "CaseConfig", "Config", "ConfigError",
    "Derived", "InterfaceConfig", "LAYOUTS_OF_KIND", "OutputConfig", "ResolutionConfig",
    "SUPPORT_OVER_H", "SolverConfig", "TimeConfig", "auto_neighbour_slots", "check_name",
    "default_config", "flatten", "load_config", "overrides_to_dict", "parse_override", "plain_name",
    "read_yaml", "resolve_layout", "resource_estimate", "validate",
]
