"""The 3-D configuration (issue 17): ``case.dim``, ``case.depth``, the product interface,
the refusals of what 3-D does not have, the derived lengths and counts, the packaged 3-D
benchmark, the neighbour-table and ghost sizes, the memory estimate and ``--dry-run``.

Pure Python (no simulation); 2-D values are asserted equal to what they were before 3-D.
"""
import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from rti_taichi import config
from rti_taichi.config import (ConfigError, Derived, auto_neighbour_slots, ghost_capacity,
                               lattice_points_within, load_config, packaged, resolve_layout,
                               resource_estimate)

BENCH3D = "rti3d_benchmark"


def one_line(exc: Exception) -> str:
    text = str(exc)
    assert "\n" not in text and len(text) < 400, text
    return text


def refused(key, *overrides, data=None) -> str:
    """The message of the ConfigError that ``overrides`` make, checked to name ``key``."""
    with pytest.raises(ConfigError) as err:
        load_config(overrides=list(overrides), data=data)
    assert err.value.key == key, err.value
    return one_line(err.value)


def cube(*overrides):
    """A small 3-D case: the default rti case in a 1 x 1 x 2 box at 8 across."""
    return load_config(overrides=["case.dim=3", "resolution.nx=8", *overrides])


# ------------------------------------------------------------------ the keys
def test_dim_is_2_or_3():
    assert load_config().case.dim == 2 and cube().case.dim == 3
    assert "case.dim: must be >= 2, got 1" in refused("case.dim", "case.dim=1")
    assert "case.dim: must be <= 3, got 4" in refused("case.dim", "case.dim=4")
    assert "expected an integer" in refused("case.dim", "case.dim=2.5")
    assert "expected an integer" in refused("case.dim", "case.dim='3'")


def test_depth_only_in_3d_and_whole_rows():
    msg = refused("case.depth", "case.depth=1.0")
    assert "only in 3-D" in msg and "case.dim: 3" in msg
    assert cube("case.depth=0.5").derived().counts == (8, 4, 16)
    msg = refused("case.depth", "case.dim=3", "resolution.nx=8", "case.depth=0.3")
    assert "depth/width * nx = 2.4 must be a whole number" in msg
    assert "must be >= 1e-06, got 0.0" in refused("case.depth", "case.dim=3", "case.depth=0")


def test_product_shape_only_in_3d():
    msg = refused("case.interface.shape", "case.interface.shape=product")
    assert "product is a 3-D shape (case.dim: 3); in 2-D one of sin, cos" in msg
    cfg = cube("case.interface.shape=product")
    assert cfg.case.interface.shape == "product"
    for shape in ("sin", "cos"):        # the single-axis modes of 3-D
        assert cube(f"case.interface.shape={shape}").case.interface.shape == shape


def test_rings_refused_in_3d():
    msg = refused("case.layout", "case.dim=3", "resolution.nx=8", "case.kind=droplet",
                  "case.layout=rings")
    assert "rings is 2-D only" in msg and "lattice" in msg


def test_columns_in_3d_carry_an_amplitude_below_the_spacing():
    """columns in 3-D: every (x, y) lattice column split at eta(x, y), the light
    particles evenly on [0, eta], the heavy on [eta, H]: a0 = 0.01 H at 24 across (0.24 dx,
    invisible to the lattice) is carried exactly by the midpoint of the two straddling
    particles of every column."""
    from rti_taichi.isph.cases import column_layout, interface_height

    cfg = cube("case.interface.shape=product", "case.interface.amplitude=0.01",
               "case.layout=columns", "resolution.nx=24", "case.height=2.0")
    pos, colour = column_layout(cfg)
    d = cfg.derived()
    assert pos.shape == (d.n_particles, 3) and d.counts == (24, 24, 48)
    nz = d.counts[-1]
    z = pos[:, 2].reshape(-1, nz)
    c = colour.reshape(-1, nz)
    top_light = np.argmax(c, axis=1) - 1          # the last light particle of each column
    rows = np.arange(len(z))
    mid = 0.5 * (z[rows, top_light] + z[rows, top_light + 1])
    eta = interface_height(cfg, pos[::nz, 0], pos[::nz, 1])
    # the midpoint is within |s_h - s_l| / 4 of eta (the two spacings differ by < 1 %)
    assert np.abs(mid - eta).max() < 0.01 * d.dx
    assert eta.max() - eta.min() > 0.95 * 0.02     # (sampled at the columns: 0.0197)
    lat = cube("case.interface.shape=product", "case.interface.amplitude=0.01",
               "resolution.nx=24", "case.height=2.0")
    from rti_taichi.isph.cases import initial_state

    lat_colour = initial_state(lat)[2]
    # the lattice cannot show it: every row is entirely light or entirely heavy
    zl = initial_state(lat)[0][:, 2]
    for row in np.unique(zl):
        assert len(np.unique(lat_colour[zl == row])) == 1


def test_auto_layout_in_3d():
    """The drop on spherical shells (its 2-D rings), every other kind on the lattice."""
    for kind in config.LAYOUTS_OF_KIND:
        want = "shells" if kind == "droplet" else "lattice"
        assert resolve_layout(kind, "auto", 3) == want
        assert cube(f"case.kind={kind}").derived().layout == want
    msg = refused("case.layout", "case.kind=droplet", "case.layout=shells")
    assert "shells is 3-D only" in msg
    # 2-D unchanged
    assert [resolve_layout(k, "auto") for k in ("droplet", "rti", "stratified")] == \
        ["rings", "lattice", "lattice"]
    assert load_config(overrides=["case.kind=droplet"]).derived().layout == "rings"


def test_vorticity_frames_refused_in_3d():
    msg = refused("output.right_field", "case.dim=3", "resolution.nx=8",
                  "output.right_field=vorticity")
    assert "vorticity is a scalar only in 2-D" in msg
    assert cube("output.right_field=speed").output.right_field == "speed"
    assert load_config(overrides=["output.right_field=vorticity"]).output.right_field == \
        "vorticity"


def test_droplet_in_3d_takes_the_kind_defaults_and_fits_the_box():
    cfg = load_config(overrides=["case.kind=droplet", "case.dim=3", "resolution.nx=8"])
    assert (cfg.case.height, cfg.case.gravity, cfg.case.sigma) == (1.0, 0.0, 1.0)
    assert cfg.derived().lengths == (1.0, 1.0, 1.0)
    assert cfg.derived().counts == (8, 8, 8)
    # the drop must fit the depth too
    msg = refused("case.drop_radius", "case.kind=droplet", "case.dim=3", "resolution.nx=8",
                  "case.depth=0.5", "case.drop_radius=0.3")
    assert "the drop must fit in the box" in msg
    msg = refused("case.interface.amplitude", "case.dim=3", "resolution.nx=8",
                  "case.interface.amplitude=1.5")
    assert "the interface spans z in" in msg


# ------------------------------------------------------------------- derived
def test_derived_2d_is_unchanged():
    d = load_config().derived()
    assert (d.nx, d.ny, d.n_particles, d.dx) == (60, 120, 7200, 1.0 / 60)
    assert (d.dim, d.lengths, d.counts) == (2, (1.0, 2.0), (60, 120))
    d = load_config(overrides=["resolution.nx=16"], data={"case": {"width": 1.0, "height": 4.0}}
                    ).derived()
    assert (d.nx, d.ny, d.n_particles, d.counts) == (16, 64, 1024, (16, 64))
    # the fields before dim, lengths, counts still build a Derived positionally
    old = [getattr(d, f.name) for f in dataclasses.fields(Derived)][:13]
    legacy = Derived(*old)
    assert (legacy.dim, legacy.lengths, legacy.counts) == (2, (), ())
    assert [f.name for f in dataclasses.fields(Derived)][-3:] == ["dim", "lengths", "counts"]


def test_derived_3d():
    d = cube().derived()           # depth null: the width
    assert (d.dim, d.lengths, d.counts) == (3, (1.0, 1.0, 2.0), (8, 8, 16))
    assert (d.nx, d.ny, d.n_particles, d.dx) == (8, 8, 8 * 8 * 16, 1.0 / 8)
    d = cube("case.depth=0.75", "case.width=2.0", "resolution.nx=16").derived()
    assert d.lengths == (2.0, 0.75, 2.0) and d.counts == (16, 6, 16)
    assert d.ny == d.counts[1] == 6 and d.n_particles == 16 * 6 * 16 and d.dx == 0.125


# ------------------------------------------------------------ packaged case
def test_packaged_3d_benchmark_loads_by_name():
    from rti_taichi.app.casefile import case_file

    assert BENCH3D in packaged.names()
    assert packaged.description(BENCH3D).startswith("The 3-D benchmark")
    for arg in (BENCH3D, BENCH3D + ".yaml"):
        cfg = load_config(case_file(arg))
        c = cfg.case
        assert cfg.name == BENCH3D
        assert (c.kind, c.dim, c.width, c.depth, c.height, c.gravity) == \
            ("rti", 3, 1.0, 1.0, 2.0, 1.0)
        assert (c.density_ratio, c.viscosity_ratio, c.reynolds, c.bond, c.sigma) == \
            (1.8, None, 420.0, None, None)
        assert (c.sides, c.interface.mean, c.interface.amplitude, c.interface.shape,
                c.interface.mode) == ("walls", 1.0, 0.05, "product", 1)
        assert (cfg.resolution.nx, cfg.time.t_end) == (32, 4.0)
        d = cfg.derived()
        assert d.counts == (32, 32, 64) and d.n_particles == 65536
        assert d.mu_light == pytest.approx(d.mu_heavy / 1.8, rel=1e-15)   # equal nu
        assert d.sigma == 0.0


# ----------------------------------------------------- neighbour slots, ghosts
def _lattice_neighbours(h_over_dx: float, dim: int) -> int:
    """The lattice points j != i with |x_j - x_i| < 3h, the neighbour search's test
    (sph/neighbours.py), counted with NumPy."""
    reach = int(math.ceil(3 * h_over_dx))
    axes = np.meshgrid(*[np.arange(-reach, reach + 1)] * dim, indexing="ij")
    r2 = sum(a.astype(float) ** 2 for a in axes)
    return int(np.count_nonzero((r2 > 0) & (r2 < (3 * h_over_dx) ** 2)))


def test_neighbour_slots_2d_are_unchanged():
    for h in (0.9, 1.0, 1.2, 1.3, 1.5, 1.6):
        assert auto_neighbour_slots(h) == auto_neighbour_slots(h, 2) == \
            math.ceil(1.4 * math.pi * (3 * h + 0.5) ** 2) + 8
    assert auto_neighbour_slots(1.0) == 62


@pytest.mark.parametrize("h_over_dx", [1.0, 1.2, 1.3, 1.5])
def test_neighbour_slots_3d_hold_the_lattice_and_the_margin(h_over_dx):
    exact = _lattice_neighbours(h_over_dx, 3)
    slots = auto_neighbour_slots(h_over_dx, 3)
    assert slots >= 1.4 * exact + 8
    # the count it starts from: the closed ball, the particle itself included
    assert lattice_points_within(3 * h_over_dx, 3) >= exact + 1
    print(f"h/dx = {h_over_dx}: {exact} lattice neighbours within 3h, {slots} slots")


def test_lattice_points_within_is_exact():
    assert lattice_points_within(3.0, 3) == 123   # |r|^2 = 0..9: 1+6+12+8+6+24+24+12+30
    assert lattice_points_within(3.0, 2) == 29
    assert lattice_points_within(1.0, 3) == 7 and lattice_points_within(0.5, 3) == 1
    for r in (1.5, 2.9, 3.6, 3.9, 4.5, 4.8):
        for dim in (2, 3):
            axes = np.meshgrid(*[np.arange(-5, 6)] * dim, indexing="ij")
            r2 = sum(a.astype(float) ** 2 for a in axes)
            assert lattice_points_within(r, dim) == np.count_nonzero(r2 <= r * r), (r, dim)


def test_ghost_capacity_is_the_particle_states():
    """One definition: config's ghost_capacity, which the memory estimate counts with,
    is the bound particles.py sizes its fields with (2-D: the bound of before)."""
    from rti_taichi.sph import particles

    for h in (1.0, 1.3, 1.6):
        band = math.ceil(3 * h) + 2
        assert ghost_capacity((60, 120), h) == 2 * band * 180 + 10 * band * band
        for counts in ((60, 120), (16, 64), (8, 8, 16), (32, 32, 64), (12, 7, 30)):
            assert ghost_capacity(counts, h) == particles.ghost_capacity(counts, h), counts
    # 3-D: at least the shell of mirrors (or images) band particles thick
    nx, ny, nz, band = 32, 32, 64, 5
    shell = (nx + 2 * band) * (ny + 2 * band) * (nz + 2 * band) - nx * ny * nz
    assert ghost_capacity((nx, ny, nz), 1.0) >= shell


# ---------------------------------------------------------------- memory
def test_itemised_fields_are_the_particle_states():
    """The 3-D memory model counts the particle state's fields (sph/particles._FIELDS)."""
    from rti_taichi.config import bounds
    from rti_taichi.sph import particles

    count = {"all": {}, "fluid": {}}
    for kind, over, names in particles._FIELDS:
        count[over][kind] = count[over].get(kind, 0) + len(names.split())
    fluid = dict(count["fluid"])
    fluid["int"] = fluid.get("int", 0) + 1      # n_nbr, the neighbour count
    assert count["all"] == bounds._STATE_ALL
    assert fluid == bounds._STATE_FLUID


def test_memory_estimate_2d_is_unchanged():
    for overrides in ([], ["solver.neighbour_capacity=200"], ["solver.h_over_dx=1.5"],
                      ["output.video=false"], ["case.kind=droplet", "resolution.nx=30"]):
        cfg = load_config(overrides=overrides)
        est = resource_estimate(cfg)
        slots = cfg.solver.neighbour_capacity or math.ceil(
            1.4 * math.pi * (3 * cfg.solver.h_over_dx + 0.5) ** 2) + 8
        per = max(3000, 1000 + 32 * slots)
        h, w = est["frame_shape"]
        frame = 70 * h * w if cfg.output.video else 0
        assert (est["neighbour_slots"], est["bytes_per_particle"]) == (slots, per)
        assert est["memory_bytes"] == cfg.derived().n_particles * per + frame


def test_memory_estimate_3d_counts_the_items():
    from rti_taichi.config import bounds

    est = resource_estimate(load_config(packaged.path(BENCH3D)))
    n = 32 * 32 * 64
    assert est["particles"] == n and est["neighbour_slots"] == auto_neighbour_slots(1.0, 3)
    assert est["ghost_capacity"] == ghost_capacity((32, 32, 64), 1.0)
    slots, g = est["neighbour_slots"], est["ghost_capacity"] / n
    per = est["bytes_per_particle"]
    assert per == bounds.itemised_bytes_per_particle(3, slots, g, 1.0)
    # at least the fields (vectors of 3, the 3x3 moment matrix) over fluid and ghosts, the
    # neighbour table (4 B a slot) and the PPE's CSR buffers (12 B an entry)
    fields = (7 * 24 + 12 + 5 * 8 + 3 * 4) * (1 + g) + 6 * 24 + 72 + 4 * 8
    assert per > fields + 4 * slots + 12 * (slots + 1)
    assert est["memory_bytes"] == n * per + est["frame_bytes"]
    # the same items give the 2-D model's ~3 kB for the 2-D benchmark
    two = bounds.itemised_bytes_per_particle(2, 62, ghost_capacity((60, 120), 1.0) / 7200, 1.0)
    assert abs(two / 3000 - 1) < 0.1, two
    # on disk: positions and velocities of three components
    assert bounds._disk_bytes_per_particle(2) == (32, 48, 112)
    assert bounds._disk_bytes_per_particle(3) == (40, 64, 144)
    print(f"3-D benchmark: {per} B per particle ({g:.2f} ghosts per particle), "
          f"{est['memory_bytes'] / 1e6:.0f} MB")


def test_dry_run_of_the_3d_benchmark(tmp_path):
    from rti_taichi.app.dryrun import dry_run_report

    cfg = load_config(packaged.path(BENCH3D))
    text = dry_run_report(cfg)
    assert "particles      65536 (32 x 32 x 64)" in text
    d = cfg.derived()
    assert f"light {d.rho_light / 32 ** 3:.5g}, heavy {d.rho_heavy / 32 ** 3:.5g} kg\n" in text
    from rti_taichi.render.frame3d import frame_shape
    shape = frame_shape(d.lengths, cfg.output.frame_height)
    est = resource_estimate(cfg, shape)
    # the memory and the disk of the 3-D frames as printed (they were the 2-D layout's,
    # 576 px wide, next to the printed 1364 px)
    assert f"memory         about {est['memory_bytes'] / 1e6:.0f} MB" in text
    assert f"({shape[1]} x {shape[0]} px)" in text and shape[1] > 2 * 576
    assert f"about {est['disk_bytes'] / 1e6:.0f} MB on disk" in text
    assert est["frame_bytes"] > resource_estimate(cfg)["frame_bytes"]
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", BENCH3D, "--dry-run"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "dim: 3" in res.stdout and "memory         about" in res.stdout
    assert not any(tmp_path.iterdir())


# -------------------------------------------------------------- peer gerris
def test_peer_gerris_refuses_3d(tmp_path):
    from rti_taichi.app import peer

    cfg = load_config(packaged.path(BENCH3D))
    for call in (lambda: peer.gfs_text(cfg, 6), lambda: peer.default_level(cfg),
                 lambda: peer.box_layout(cfg)):
        with pytest.raises(ConfigError) as err:
            call()
        assert err.value.key == "case.dim"
        assert "peer gerris writes 2-D inputs only" in one_line(err.value)
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "peer", "gerris", BENCH3D,
                          "--dry-run"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=120)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith("rti-taichi: error: case.dim: peer gerris writes 2-D")
    assert not any(tmp_path.iterdir())
