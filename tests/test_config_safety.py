"""The configuration loader against hostile or mistaken input: every user error is one
ConfigError line naming the key (the CLI: one stderr line, exit 2), found before anything
large is built.

* YAML: alias bombs refused from the composed graph, merge keys, duplicates, non-UTF-8
  and oversized files, recursive aliases, deep nesting;
* ``name`` is one plain path component;
* every numeric key has a range in ``config.BOUNDS`` -- covered field by field, each
  bound tested on both sides;
* output counts and memory are estimated from the numbers and refused past the limits.

Pure Python, in-process (a few CLI runs at the end); the whole file runs in seconds.
"""
import dataclasses
import math
import os
import resource
import subprocess
import sys
import time
import tracemalloc
import typing

import pytest

from rti_taichi import config
from rti_taichi.config import (BOUNDS, Config, ConfigError, check_name, load_config,
                               overrides_to_dict, parse_override, plain_name, read_yaml,
                               resource_estimate)

MiB = 1 << 20

# the "billion laughs": nine levels of nine aliases, 9^9 = 387 million leaves expanded
BOMB = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{b}: &{b} [{', '.join(['*' + a] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi"))


def one_line(exc: Exception) -> str:
    text = str(exc)
    assert "\n" not in text and len(text) < 400, text
    return text


class Budget:
    """Wall time and Python allocation peak (tracemalloc) of the block; with
    ru_maxrss as a second, whole-process witness."""

    def __enter__(self):
        self.rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        tracemalloc.start()
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
        self.peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        self.rss_growth = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - self.rss0
        return False


@pytest.fixture(autouse=True)
def plenty_of_memory(monkeypatch):
    """Results must not depend on this machine's memory (tests of the limit set it)."""
    monkeypatch.setattr(config.bounds, "_physical_memory", lambda: 1 << 50)


def with_keys(**dotted):
    return overrides_to_dict([(k.replace("__", "."), v) for k, v in dotted.items()])


# ------------------------------------------------------------------------ YAML
def test_alias_bomb_is_refused_fast_and_small(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    assert len(BOMB.encode()) < 500
    with Budget() as b, pytest.raises(ConfigError) as err:
        read_yaml(path)
    print(f"\nalias bomb ({len(BOMB.encode())} bytes): refused in {b.seconds * 1e3:.2f} ms, "
          f"peak {b.peak / 1e6:.2f} MB traced, RSS growth {b.rss_growth / 1e6:.1f} MB")
    assert b.seconds < 1.0
    assert b.peak < 100e6 and b.rss_growth < 100e6
    msg = one_line(err.value)
    assert str(path) in msg and "aliases" in msg and str(config._MAX_YAML_NODES) in msg


def test_alias_bomb_in_a_set_value_is_refused():
    flow = "{" + BOMB.strip().replace("\n", ", ") + "}"
    with Budget() as b, pytest.raises(ConfigError) as err:
        parse_override(f"case={flow}")
    assert b.seconds < 1.0 and b.peak < 100e6
    assert err.value.key == "case" and "aliases" in one_line(err.value)


def test_a_merge_of_aliases_is_counted_too():
    text = "a: &a {k0: 0, k1: 1, k2: 2, k3: 3, k4: 4, k5: 5, k6: 6, k7: 7, k8: 8}\n"
    for lvl, (p, n) in enumerate(zip("abcdefgh", "bcdefghi")):
        text += f"{n}: &{n} {{<<: [{', '.join(['*' + p] * 9)}], own{lvl}: 1}}\n"
    with Budget() as b, pytest.raises(ConfigError, match="aliases"):
        config._load_yaml(text, "merges")
    assert b.seconds < 1.0 and b.peak < 100e6


@pytest.mark.parametrize("text", ["a: &a [*a]", "a: &a {b: [1, *a]}"])
def test_recursive_alias_is_refused(text):
    with pytest.raises(ConfigError, match="alias used inside its own anchor"):
        config._load_yaml(text, "cyclic")


def test_deep_nesting_is_refused_in_one_line():
    with pytest.raises(ConfigError) as err:
        config._load_yaml("a: " + "[" * 5000 + "]" * 5000, "deep")
    assert "nested too deeply" in one_line(err.value)


MERGED = """\
name: merged
solver: {cfl: 0.3, force_coeff: 0.2}
case:
  <<: &fluids {density_ratio: 3.0, reynolds: 300}
  reynolds: 256                      # overrides the merged value: not a duplicate
  interface:
    <<: [&shape {shape: cos, mode: 1}, {mean: 1.0, amplitude: 0.05, mode: 2}]
    amplitude: 0.08
output:
  <<: {every: 0.1, frame_height: 480}
"""
EXPANDED = """\
name: merged
solver: {cfl: 0.3, force_coeff: 0.2}
case:
  density_ratio: 3.0
  reynolds: 256
  interface: {shape: cos, mode: 1, mean: 1.0, amplitude: 0.08}
output: {every: 0.1, frame_height: 480}
"""


def test_merge_keys_give_the_expanded_file(tmp_path):
    (tmp_path / "merged.yaml").write_text(MERGED)
    (tmp_path / "expanded.yaml").write_text(EXPANDED)
    assert read_yaml(tmp_path / "merged.yaml") == read_yaml(tmp_path / "expanded.yaml")
    a = load_config(tmp_path / "merged.yaml")
    b = load_config(tmp_path / "expanded.yaml")
    assert a.to_dict() == b.to_dict()
    assert a.case.reynolds == 256 and a.case.interface.mode == 1   # the first map wins


def test_a_merged_anchor_used_again_is_not_a_duplicate():
    text = ("base: &base {a: 1, b: 2}\n"
            "top: {<<: &mid {<<: *base, b: 3}, c: 4}\n"
            "again: *mid\n")
    assert config._load_yaml(text, "t") == {"base": {"a": 1, "b": 2},
                                            "top": {"a": 1, "b": 3, "c": 4},
                                            "again": {"a": 1, "b": 3}}


@pytest.mark.parametrize("text,key,line", [
    ("case:\n  reynolds: 100\ncase:\n  bond: 5\n", "case", 3),
    ("base: &b {x: 1}\nc: {<<: *b, x: 2, x: 3}\n", "c.x", 2),
    ("case:\n  <<: {reynolds: 1}\n  <<: {bond: 2}\n", "case.<<", 3),
    ("case:\n  bond: 3\n  bond: 4\n", "case.bond", 3),           # named by its path
    ("case:\n  interface: {mean: 1, mean: 2}\n", "case.interface.mean", 2),
])
def test_an_explicit_duplicate_is_still_refused(tmp_path, text, key, line):
    (tmp_path / "dup.yaml").write_text(text)
    with pytest.raises(ConfigError) as err:
        read_yaml(tmp_path / "dup.yaml")
    assert err.value.key == key
    assert "given twice" in one_line(err.value) and f"line {line}" in str(err.value)


def test_non_utf8_file_is_refused_with_the_offset(tmp_path):
    path = tmp_path / "latin1.yaml"
    head = b"case:\n  kind: rti\nname: caf"
    path.write_bytes(head + "é\n".encode("latin-1"))
    with pytest.raises(ConfigError) as err:
        read_yaml(path)
    msg = one_line(err.value)
    assert str(path) in msg and "not UTF-8 text" in msg
    assert f"byte offset {len(head)}" in msg and "0xe9" in msg


@pytest.mark.parametrize("char", ["\x00", "\x01", "\x1b", "\x7f"])
def test_a_control_character_is_one_line_in_a_file_and_in_a_value(tmp_path, char):
    """PyYAML's reader refuses a control character when the loader is made, which was
    outside the parser's error handling: a traceback (a fuzzing review's find)."""
    path = tmp_path / "ctrl.yaml"
    path.write_text(f"case:\n  kind: r{char}ti\n")
    with pytest.raises(ConfigError) as err:
        read_yaml(path)
    assert str(path) in one_line(err.value) and "unacceptable character" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[f"name=a{char}"])
    assert err.value.key == "name" and "unacceptable character" in one_line(err.value)


def test_utf8_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbfcase: {reynolds: 300}\n")
    assert load_config(path).case.reynolds == 300


def test_a_2_mib_file_is_refused_unread(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"# " + b"x" * (2 * MiB) + b"\ncase: {reynolds: 300}\n")
    with Budget() as b, pytest.raises(ConfigError) as err:
        read_yaml(path)
    assert b.seconds < 1.0 and b.peak < 4 * MiB   # reads at most the limit + 1 byte
    msg = one_line(err.value)
    assert str(path) in msg and "larger than 1 MiB" in msg


def test_a_huge_set_value_is_refused():
    with pytest.raises(ConfigError) as err:
        parse_override("name=" + "x" * (2 * MiB))
    assert err.value.key == "name"
    one_line(err.value)


def test_unsafe_tags_are_refused():
    with pytest.raises(ConfigError, match="constructor"):
        config._load_yaml("a: !!python/object/apply:os.system [echo hi]", "t")


def test_messages_show_bounded_values():
    huge = "x" * 100_000
    cases = [
        (with_keys(case__kind=huge), "case.kind"),
        (with_keys(case__reynolds=huge), "case.reynolds"),
        (with_keys(output__snapshot_times=[huge]), "output.snapshot_times"),
        (with_keys(case__interface={"shape": {huge: [huge] * 1000}}), "case.interface.shape"),
        ({"case": {huge: 1}}, None),
        ({"case": {"a\nb": 1}}, None),
        (with_keys(name=list(range(10_000))), "name"),
    ]
    for data, key in cases:
        with pytest.raises(ConfigError) as err:
            load_config(data=data)
        one_line(err.value)
        if key:
            assert err.value.key == key
    with pytest.raises(ConfigError) as err:
        load_config(data={"case": {"reynolds": 10 ** 5000}})
    assert err.value.key == "case.reynolds" and "finite" in one_line(err.value)


# ----------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["../../x", "/abs/path", "..", ".", "a/b", "", "a\\b",
                                  "x" * 101, "a b", "tab\t", "名前", None, 3])
def test_bad_names_are_refused(name):
    with pytest.raises(ConfigError) as err:
        load_config(data={"name": name})
    assert err.value.key == "name"
    one_line(err.value)


@pytest.mark.parametrize("name", ["rti-ok_1.2", "a", "x" * 100, ".hidden", "-dash"])
def test_plain_names_are_accepted(name):
    assert load_config(data={"name": name}).name == name
    assert plain_name(name) == name


def test_an_invalid_name_in_a_file_or_set_is_refused(tmp_path):
    (tmp_path / "case.yaml").write_text("name: /abs/path\n")
    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "case.yaml")
    assert err.value.key == "name" and "/abs/path" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(overrides=["name=../../x"])
    assert err.value.key == "name"


def test_the_file_stem_becomes_a_plain_name(tmp_path):
    (tmp_path / "my case.yaml").write_text("case: {reynolds: 300}\n")
    assert load_config(tmp_path / "my case.yaml").name == "my-case"


@pytest.mark.parametrize("text,name", [
    ("my case", "my-case"), ("a//b  c", "a-b-c"), (" x ", "x"), ("..", "case"),
    ("", "case"), (".", "case"), ("é", "case"), ("density_ratio=-3", "density_ratio--3"),
    ("x" * 300, "x" * 100),
])
def test_plain_name(text, name):
    assert plain_name(text) == name
    assert check_name("name", plain_name(text)) == name


def test_check_name_names_the_given_key():
    with pytest.raises(ConfigError) as err:
        check_name("sweep.name", "../x")
    assert err.value.key == "sweep.name"


# ----------------------------------------------------------------------- lists
@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", "[.nan]", "[.inf]", "[0.5, .nan]"])
def test_snapshot_times_must_be_finite(value):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[f"output.snapshot_times={value}"])
    assert err.value.key == "output.snapshot_times"
    one_line(err.value)


def test_snapshot_times_length_is_bounded():
    limit = config._MAX_LIST_ITEMS
    times = [5.0 * k / limit for k in range(limit)]
    assert load_config(data=with_keys(output__snapshot_times=times))
    with pytest.raises(ConfigError) as err:
        load_config(data=with_keys(output__snapshot_times=times + [5.0]))
    assert err.value.key == "output.snapshot_times" and str(limit) in one_line(err.value)


# -------------------------------------------------------------- absurd values
@pytest.mark.parametrize("override,key", [
    ("time.t_end=1e9", "time.t_end"),
    ("output.every=1e-9", "output.every"),
    ("output.frame_height=100000", "output.frame_height"),
    ("solver.neighbour_capacity=1000000000", "solver.neighbour_capacity"),
    ("resolution.nx=1000000000", "resolution.nx"),
    ("case.width=1e-300", "case.width"),
    ("output.checkpoint_every=1e-300", "output.checkpoint_every"),
])
def test_absurd_values_are_refused_instantly(override, key):
    with Budget() as b, pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == key, err.value
    assert b.seconds < 2.0 and b.peak < 10e6 and b.rss_growth < 50e6
    one_line(err.value)


# ------------------------------------------------------------------- resources
def test_resource_estimate_of_the_default():
    est = resource_estimate(load_config())
    assert est["diagnostics_rows"] == 101 and est["frames"] == 101   # 5 t* every 0.05
    assert est["checkpoints"] == 5 and est["snapshots"] == 5
    assert est["particles"] == 60 * 120
    assert est["neighbour_slots"] == math.ceil(1.4 * math.pi * 3.5 ** 2) + 8
    h, w = est["frame_shape"]
    assert est["frame_pixels"] == h * w and h == 720 and w % 2 == 0
    assert est["memory_bytes"] >= 60 * 120 * config._BYTES_PER_PARTICLE
    assert est["disk_bytes"] > 0
    no_video = resource_estimate(load_config(overrides=["output.video=false"]))
    assert no_video["frames"] == 0 and no_video["memory_bytes"] < est["memory_bytes"]
    capped = resource_estimate(load_config(overrides=["solver.neighbour_capacity=200"]))
    assert capped["neighbour_slots"] == 200


def test_counts_follow_the_runners_time_grid():
    cfg = load_config(overrides=["time.t_end=0.4", "output.every=0.02",
                                 "output.checkpoint_every=0.04"])
    est = resource_estimate(cfg)
    assert est["diagnostics_rows"] == 21 and est["checkpoints"] == 10
    cfg = load_config(overrides=["time.t_end=1.05", "output.every=0.1"])
    assert resource_estimate(cfg)["diagnostics_rows"] == 12   # 0, 0.1 .. 1.0, and 1.05


@pytest.mark.parametrize("height_px", [64, 481, 720, 1080, 4320])
@pytest.mark.parametrize("box", [(1.0, 2.0), (1.0, 4.0), (2.0, 1.0)])
def test_frame_shape_is_the_renderers(height_px, box):
    from rti_taichi.render.renderer import Renderer
    width, height = box
    expect = Renderer(width, height, width / 16, width / 16, image_height=height_px).image_shape
    assert config._frame_shape(height_px, width, height) == expect[:2]


@pytest.mark.parametrize("overrides,key,part", [
    (["output.video=false", "output.every=2e-5"], "output.every", "diagnostics rows"),
    (["output.every=4e-5"], "output.every", "frames"),
    (["output.checkpoint_every=1e-4"], "output.checkpoint_every", "checkpoints"),
])
def test_output_counts_are_limited(overrides, key, part):
    with Budget() as b, pytest.raises(ConfigError) as err:
        load_config(overrides=overrides)
    assert err.value.key == key and part in one_line(err.value)
    assert b.seconds < 2.0 and b.peak < 10e6


@pytest.mark.parametrize("overrides,key", [
    (["resolution.nx=200"], "resolution.nx"),
    (["solver.neighbour_capacity=1024"], "solver.neighbour_capacity"),
    (["output.frame_height=4320"], "output.frame_height"),
])
def test_memory_beyond_the_machine_is_refused(monkeypatch, overrides, key):
    monkeypatch.setattr(config.bounds, "_physical_memory", lambda: 100_000_000)
    assert load_config()                                  # ~50 MB fits
    with pytest.raises(ConfigError) as err:
        load_config(overrides=overrides)
    assert err.value.key == key and "GB" in one_line(err.value)
    if key == "output.frame_height":
        assert load_config(overrides=overrides + ["output.video=false"])


def test_physical_memory_is_read():
    assert config.bounds._physical_memory() > 0   # (the fixture's value)
    assert config._FALLBACK_MEMORY == 8 << 30


# ---------------------------------------------------------------------- bounds
def numeric_fields(cls=Config, prefix=""):
    """{dotted key: int or float} of every numeric field, nullable or not (bool is no
    number here)."""
    out = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out.update(numeric_fields(hint, f"{prefix}{f.name}."))
            continue
        kinds = {a for a in (typing.get_args(hint) or (hint,)) if a is not type(None)}
        if kinds in ({int}, {float}):
            out[prefix + f.name] = kinds.pop()
    return out


def test_the_table_covers_every_numeric_key():
    fields = numeric_fields()
    assert len(fields) >= 35 and "resolution.nx" in fields and "case.bond" in fields
    assert sorted(set(fields) - set(BOUNDS)) == [], "numeric keys without a range"
    assert sorted(set(BOUNDS) - set(fields)) == [], "ranges of no numeric key"
    for key, b in BOUNDS.items():
        assert b.low < b.high and b.reason, key
        if fields[key] is int:
            assert type(b.low) is int and type(b.high) is int, key
        default = config._get(Config(), key)
        assert default is None or b.low <= default <= b.high, key


# Other checks relate keys; these companions make each bound a valid case on its own.
def companions(key, value):
    if key == "case.depth":   # a 3-D key: a cube of that size, a drop in it
        return {"case.dim": 3, "case.width": value, "case.height": value, "case.kind": "droplet"}
    if key in ("case.width", "case.height"):   # a square box, a drop in it
        other = "case.height" if key == "case.width" else "case.width"
        return {other: value, "case.kind": "droplet"}
    if key == "case.gravity" and value == 0:
        return {"case.viscosity": 0.01}
    if key.startswith("case.interface."):
        return {"case.kind": "droplet"}
    if key == "resolution.nx" and value > 1000:   # one row of particles: a wide flat box
        return {"case.width": 1e6, "case.height": 1e6 / value, "case.kind": "stratified",
                "case.interface.mean": 0.5e6 / value, "output.video": False}
    if key == "output.every" and value < 1e-3:
        return {"time.t_end": 0.05}
    if key == "output.checkpoint_every" and value < 1e-3:
        return {"time.t_end": 0.005}
    return {}


def cases_of_bounds():
    fields = numeric_fields()
    for key, b in BOUNDS.items():
        is_int = fields.get(key) is int
        step = (lambda x, d: x + d) if is_int else (lambda x, d: math.nextafter(x, d * math.inf))
        inside_low = step(b.low, 1) if b.low_open else b.low
        outside_low = b.low if b.low_open else step(b.low, -1)
        yield pytest.param(key, inside_low, outside_low, "low", id=f"{key}-low")
        yield pytest.param(key, b.high, step(b.high, 1), "high", id=f"{key}-high")


@pytest.mark.parametrize("key,inside,outside,side", list(cases_of_bounds()))
def test_each_bound_is_accepted_and_just_beyond_refused(key, inside, outside, side):
    cfg = load_config(data=overrides_to_dict([(key, inside)] +
                                             list(companions(key, inside).items())))
    assert config._get(cfg, key) == inside
    with pytest.raises(ConfigError) as err:
        load_config(data=overrides_to_dict([(key, outside)]))
    assert err.value.key == key, err.value
    msg = one_line(err.value)
    b = BOUNDS[key]
    if side == "high" or not (b.low == 0 and b.low_open):
        assert b.reason in msg      # the range is explained where it is not just "> 0"
    else:
        assert "must be > 0" in msg


def test_legacy_messages_are_kept():
    for override, part in [("case.density_ratio=-3", "case.density_ratio: must be > 0, got -3.0"),
                           ("resolution.nx=4", ">= 8"), ("solver.h_over_dx=0.5", "range"),
                           ("resolution.nx=100000", "GB"), ("case.rho_light=0", "> 0")]:
        with pytest.raises(ConfigError) as err:
            load_config(overrides=[override])
        assert part in str(err.value), (override, str(err.value))


# ------------------------------------------------------------------------- CLI
def rti_dry_run(*args, cwd):
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    return subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--dry-run", *args],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args,parts", [
    (["bomb.yaml"], ["bomb.yaml", "aliases"]),
    (["--set", "name=../../x"], ["name:", "plain name"]),
    (["--set", "output.every=1e-9"], ["output.every:"]),
], ids=["alias-bomb", "name-escapes", "every-tiny"])
def test_cli_prints_one_line_and_exits_2(tmp_path, args, parts):
    (tmp_path / "bomb.yaml").write_text(BOMB)
    t0 = time.perf_counter()
    res = rti_dry_run(*args, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rti-taichi: error: "), res.stderr
    for part in parts:
        assert part in lines[0], lines[0]
    assert "Traceback" not in res.stdout + res.stderr
    assert not (tmp_path / "renders").exists()
    assert time.perf_counter() - t0 < 60


# ----------------------------------------- what a review found (session 17)
def test_a_dotted_key_in_a_file_says_how_to_nest_it(tmp_path):
    """It used to suggest the very key it refused ("did you mean 'case.bond'?")."""
    path = tmp_path / "c.yaml"
    path.write_text("case.bond: 3\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert "nest it: case: {bond: ...}" in one_line(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(data={"case": {"interface.mean": 0.9}})
    assert "case: {interface: {mean: ...}}" in one_line(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(overrides=["CASE.BOND=3"])
    assert "did you mean 'case.bond'" in one_line(err.value)


@pytest.mark.parametrize("text", ["case=", "case=3", "solver=[1]"])
def test_a_section_set_to_a_non_mapping_is_refused(text):
    """``--set case=`` used to drop every case key of the file, silently."""
    with pytest.raises(ConfigError) as err:
        parse_override(text)
    assert "a section" in one_line(err.value)
    assert parse_override("case={bond: 3}") == ("case", {"bond": 3})


def test_an_override_without_a_key_is_refused():
    with pytest.raises(ConfigError) as err:
        parse_override("=3")
    assert "KEY=VALUE" in one_line(err.value)


def test_a_drop_keeps_one_spacing_from_the_walls():
    """The outer ring (shell) lies dx/2 outside R: R = 0.48 at 24 across started
    particles outside the box (exit 3 at step 1); R + dx <= half the side is accepted,
    a hair more refused, in 2-D and 3-D."""
    for dim, nx in ((2, 24), (3, 12)):
        room = 0.5 - 1 / nx
        base = ["case.kind=droplet", f"case.dim={dim}", f"resolution.nx={nx}"]
        load_config(overrides=base + [f"case.drop_radius={room}"])
        with pytest.raises(ConfigError) as err:
            load_config(overrides=base + [f"case.drop_radius={room + 1e-6}"])
        assert err.value.key == "case.drop_radius" and "one spacing" in str(err.value)


@pytest.mark.parametrize("dim,at_rest", [(2, 28), (3, 122)])
def test_a_neighbour_table_smaller_than_at_rest_is_refused(dim, at_rest):
    """It used to be accepted, then stop the run at step 0 (exit 3)."""
    base = [f"case.dim={dim}", "resolution.nx=12"]
    load_config(overrides=base + [f"solver.neighbour_capacity={at_rest}"])
    with pytest.raises(ConfigError) as err:
        load_config(overrides=base + [f"solver.neighbour_capacity={at_rest - 1}"])
    assert err.value.key == "solver.neighbour_capacity" and str(at_rest) in str(err.value)


def test_the_rings_hint_in_3d_lists_the_kinds_layouts():
    with pytest.raises(ConfigError) as err:
        load_config(overrides=["case.dim=3", "case.kind=droplet", "case.layout=rings"])
    assert "auto, lattice, shells" in one_line(err.value)


def test_a_ripple_that_reaches_no_particle_row_is_warned_of():
    """On the lattice a particle is heavy or light as a whole: a ripple that does not reach
    the centre of a row (dx/2 from the mean at mid-height) starts flat -- the notebook at
    16 across read a0 = 1e-16 m and fitted nothing, silently."""
    from rti_taichi.config import packaged, validate

    def warned(*over):
        cfg = load_config(packaged.path("demo"), list(over))
        return [w for w in validate(cfg) if "does not reach the nearest particle row" in w]

    assert warned("resolution.nx=16", "case.interface.amplitude=0.02")
    assert not warned("resolution.nx=40", "case.interface.amplitude=0.02")   # 0.0125 m
    assert not warned("resolution.nx=16", "case.interface.amplitude=0.02",
                      "case.layout=dithered")


@pytest.mark.parametrize("override,key", [("solver.dt_fixed=1e-300", "solver.dt_fixed"),
                                          ("solver.force_coeff=1e-20", "solver.force_coeff"),
                                          ("case.reynolds=1e-300", "solver.viscous_coeff")])
def test_a_run_of_more_steps_than_any_run_takes_is_refused(tmp_path, override, key):
    """Inside every key's bounds, a fuzzing review found runs that never end (10^21
    steps: a force_coeff of 1e-20) or break at the first step (dt_fixed = 1e-300 s): the
    first step is checked against t_end (isph.timestep.MAX_STEPS), before any folder."""
    from rti_taichi.config import packaged
    from rti_taichi.isph.timestep import MAX_STEPS, check_step_count

    with pytest.raises(ConfigError) as err:
        check_step_count(load_config(overrides=[override]))
    assert err.value.key == key and "steps" in one_line(err.value)
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--dry-run", "-o",
                          str(tmp_path / "x"), "--set", override], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and f"error: {key}:" in res.stderr, res.stderr
    assert not (tmp_path / "x").exists()
    # the packaged cases are far below it, and so is a long run with a short fixed step
    for name in packaged.names():
        check_step_count(load_config(packaged.path(name)))
    check_step_count(load_config(overrides=["solver.dt_fixed=1e-6", "time.t_end=50"]))
    assert 50 / 1e-6 < MAX_STEPS


def test_a_list_of_300k_items_is_refused_in_well_under_a_second(tmp_path):
    """Under the file-size limit, 300 k items took PyYAML 19 s to scan before the node
    count refused them (a fuzzing review's find); the separators are counted first."""
    path = tmp_path / "list.yaml"
    path.write_text("output: {snapshot_times: [" + ",".join(["1"] * 300_000) + "]}\n")
    with Budget() as b, pytest.raises(ConfigError) as err:
        read_yaml(path)
    assert b.seconds < 1.0 and "refusing it" in one_line(err.value)
    # the packaged files are far below the count
    from rti_taichi.config import packaged
    from rti_taichi.config.yaml_loading import _MAX_SEPARATORS
    for name in packaged.names():
        text = packaged.path(name).read_text()
        assert text.count(",") + text.count("-") < _MAX_SEPARATORS / 100, name
