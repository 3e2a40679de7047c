"""Defaults that are the validated ones, and each option list in one place.

* every choice key declares its options once (config.CHOICES, from the schema's fields);
  validation and its messages use that list, and each default is one of its options;
* ``case.layout: auto`` (the default) resolves, in one place (``Derived.layout``), to the
  layout each kind was validated on: droplet rings, rti and stratified the lattice -- so
  the rti and stratified defaults start from exactly the particles they did before;
* a layout the kind does not have is refused, naming the kind's options.

NumPy only (no Taichi); the droplet run on the default layout is in
tests/test_surface_tension.py.
"""
import typing

import numpy as np
import pytest

from rti_taichi.config import (CHOICES, LAYOUTS_OF_KIND, Config, ConfigError, load_config,
                               resolve_layout)
from rti_taichi.config.schema import _fields
from rti_taichi.isph.cases import initial_state

FREE_TEXT = {"name", "output.dir"}   # the string keys that are not a choice


def test_every_string_key_but_the_free_text_ones_is_a_choice():
    strings = {path for path, _, hint in _fields(Config)
               if str in ({hint} | set(typing.get_args(hint)))}
    assert strings - FREE_TEXT == set(CHOICES)
    assert {"case.kind", "case.layout", "case.sides", "solver.viscous_form",
            "output.right_field"} <= set(CHOICES)


def test_each_default_is_one_of_its_options():
    for key, f in ((path, f) for path, f, _ in _fields(Config) if path in CHOICES):
        assert f.default in CHOICES[key], key
        assert all(isinstance(v, str) and v for v in f.metadata["choices"].values()), key


@pytest.mark.parametrize("key", sorted(CHOICES))
def test_a_bad_choice_names_the_key_and_the_options_from_the_one_list(key):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[f"{key}=nonsense"])
    assert err.value.key == key
    assert f"must be one of {', '.join(CHOICES[key])}; got 'nonsense'" in str(err.value)


def test_auto_is_the_default_and_resolves_to_the_validated_layout():
    assert Config().case.layout == "auto"
    assert set(CHOICES["case.layout"]) == {"auto"}.union(*LAYOUTS_OF_KIND.values())
    expect = {"droplet": "rings", "rti": "lattice", "stratified": "lattice"}
    for kind, layout in expect.items():
        assert resolve_layout(kind, "auto") == layout
        cfg = load_config(overrides=[f"case.kind={kind}"])
        assert cfg.case.layout == "auto"            # the written config.yaml keeps auto
        assert cfg.derived().layout == layout
        assert "layout: auto" in cfg.to_yaml()
    for kind, layouts in LAYOUTS_OF_KIND.items():   # an explicit layout is kept
        for layout in layouts:
            dim = 3 if layout == "shells" else 2     # (the 3-D drop's; rings is 2-D's)
            cfg = load_config(overrides=[f"case.kind={kind}", f"case.layout={layout}",
                                         f"case.dim={dim}"])
            assert cfg.derived().layout == layout


@pytest.mark.parametrize("kind,explicit", [("rti", "lattice"), ("stratified", "lattice"),
                                           ("droplet", "rings")])
def test_the_default_layout_is_exactly_the_explicit_one(kind, explicit):
    """The default run starts from the same particles as before ``auto`` (rti,
    stratified: the lattice, bit for bit) and the droplet from its rings."""
    auto = initial_state(load_config(overrides=[f"case.kind={kind}"]))
    named = initial_state(load_config(overrides=[f"case.kind={kind}",
                                                 f"case.layout={explicit}"]))
    for a, b in zip(auto, named):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    if kind == "droplet":   # not the lattice: rings about the centre
        lattice = initial_state(load_config(overrides=["case.kind=droplet",
                                                       "case.layout=lattice"]))
        assert len(lattice[0]) != len(auto[0]) or not np.array_equal(lattice[0], auto[0])


@pytest.mark.parametrize("kind,layout", [("rti", "rings"), ("stratified", "rings"),
                                         ("stratified", "columns"), ("droplet", "columns")])
def test_a_layout_of_another_kind_is_refused(kind, layout):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[f"case.kind={kind}", f"case.layout={layout}"])
    msg = str(err.value)
    assert err.value.key == "case.layout" and "\n" not in msg
    owners = [k for k, v in LAYOUTS_OF_KIND.items() if layout in v]
    assert f"{layout} is a layout of the {' and '.join(owners)} case, not of kind {kind}" in msg
    assert f"one of auto, {', '.join(LAYOUTS_OF_KIND[kind])}" in msg


# The CFL number of each packaged case: the value it was validated at.  The benchmark's
# (the schema default) comes from benchmarks/step_tips.py (benchmarks/HISTORY.md, "Fewer steps"); the
# other cases were validated at 0.4 and keep it until they are studied the same way.
STUDIED_CFL = {"benchmark": 1.0}
VALIDATED_CFL = 0.4


def test_each_packaged_case_runs_at_the_cfl_number_it_was_validated_at():
    from rti_taichi.app.demo import demo_config
    from rti_taichi.config import packaged

    assert load_config().solver.cfl == STUDIED_CFL["benchmark"]
    names = packaged.names()
    assert "benchmark" in names and len(names) >= 7
    for name in names:
        cfg = load_config(packaged.path(name))
        assert cfg.solver.cfl == STUDIED_CFL.get(name, VALIDATED_CFL), name
    assert demo_config().solver.cfl == VALIDATED_CFL
    # the static drop's kind defaults (validated set-up), unless the user sets the key
    assert load_config(overrides=["case.kind=droplet"]).solver.cfl == VALIDATED_CFL
    assert load_config(overrides=["case.kind=droplet", "solver.cfl=0.9"]).solver.cfl == 0.9
