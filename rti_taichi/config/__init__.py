"""Run configuration: typed dataclasses, YAML loading, ``--set`` overrides, validation.

The package's bottom layer (it imports nothing of the package).  Its modules:

* :mod:`.schema` -- the one defaults file: every key, its default and what it means (a
  choice key with its options), and :class:`Derived`, the physical parameters derived
  from them in one place, ``case.layout: auto`` resolved; the box's lengths and the
  lattice's counts per axis in 2-D and 3-D (:func:`box_lengths`, :func:`lattice_counts`);
* :mod:`.errors` -- :class:`ConfigError` (names the key; the CLI prints it as one line,
  exit code 2) and the bounded display of user values in messages;
* :mod:`.yaml_loading` -- the one YAML reader (files, sweep files, ``--set`` values):
  size, UTF-8, alias expansion bounded before construction, merge keys, duplicate keys;
* :mod:`.loading` -- defaults <- file <- overrides, type checks, unknown keys with a
  did-you-mean suggestion;
* :mod:`.names` -- ``name`` is a plain folder name;
* :mod:`.bounds` -- the range of every numeric key (:data:`BOUNDS`) and what a run will
  write and allocate (:func:`resource_estimate`), refused past the limits; the sizes of
  the neighbour table and of the ghost arrays (:func:`auto_neighbour_slots`,
  :func:`ghost_capacity`), the one definition the particle state is sized with;
* :mod:`.validation` -- :func:`validate`: choices, bounds, relations, resources;
* :mod:`.packaged` -- the case files shipped in the package.

This module re-exports what the rest of the package and the tests use.
"""
from __future__ import annotations

from .bounds import (_BYTES_PER_PARTICLE, _FALLBACK_MEMORY, _MAX_PARTICLES, BOUNDS,
                     SUPPORT_OVER_H, Bound, _auto_neighbour_slots, _frame_shape,
                     _physical_memory, auto_neighbour_slots, ghost_capacity,
                     lattice_points_within, resource_estimate)
from .errors import ConfigError, _clip, _shown
from .loading import (_MAX_LIST_ITEMS, _coerce, _unknown, default_config, load_config,
                      overrides_to_dict, parse_override, requested_value)
from .names import check_name, plain_name
from .schema import (ALL_KEYS, CHOICES, LAYOUTS_OF_KIND, CaseConfig, Config, Derived,
                     InterfaceConfig, OutputConfig, ResolutionConfig, SolverConfig,
                     TimeConfig, _get, box_lengths, flatten, interface_wavevector,
                     lattice_counts, resolve_layout)
from .validation import validate
from .yaml_loading import _MAX_FILE_BYTES, _MAX_YAML_NODES, _load_yaml, read_yaml

__all__ = [
    "ALL_KEYS", "BOUNDS", "Bound", "CHOICES", "CaseConfig", "Config", "ConfigError",
    "Derived", "InterfaceConfig", "LAYOUTS_OF_KIND", "OutputConfig", "ResolutionConfig",
    "SUPPORT_OVER_H", "SolverConfig", "TimeConfig", "auto_neighbour_slots", "box_lengths",
    "check_name", "default_config", "flatten", "ghost_capacity", "interface_wavevector",
    "lattice_counts",
    "lattice_points_within", "load_config", "overrides_to_dict", "parse_override",
    "plain_name", "read_yaml", "requested_value", "resolve_layout", "resource_estimate",
    "validate",
]
