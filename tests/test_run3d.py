"""3-D runs end to end (issue 17): the run folder of a 3-D case, resume, the reorder, the
3-D benchmark's start, the 2-D/3-D consistency of the method at rest.

Tiny boxes (8 x 8 x 16 particles) so that the fast suite stays fast; the physics checks
at the issue's resolutions are in tests/test_physics3d.py (slow)."""
import csv
import json

import numpy as np
import pytest

from rti_taichi.analysis.interface import read_interface_ply
from rti_taichi.config import load_config
from tests.helpers import make_sim, rest_speed
from tests.test_run_cli import rti

TINY = ("resolution.nx=8",)


def test_3d_benchmark_run_writes_video_surface_and_3d_snapshots(tmp_path):
    out = tmp_path / "run"
    # (amplitude 0.2: the benchmark's 0.05 is below half the spacing 1/8 of this lattice)
    res = rti("run", "rti3d_benchmark", "--quiet", "-o", str(out), "--set", "resolution.nx=8",
              "--set", "case.interface.amplitude=0.2",
              "--set", "time.t_end=0.3", "--set", "output.every=0.1",
              "--set", "output.snapshot_times=[0.2]", "--set", "output.frame_height=240",
              "--set", "output.vtk=true")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["n_particles"] == 8 * 8 * 16
    rows = list(csv.DictReader(open(out / "diagnostics.csv")))
    assert [float(r["t_star"]) for r in rows] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    # the tips are heights (z) from the bottom wall: the spike below the mean 1.0, the
    # bubble above it, by about the amplitude 0.2 (quantised to the lattice, dx = 1/8)
    z_spike, z_bubble = float(rows[0]["y_spike"]), float(rows[0]["y_bubble"])
    assert 1.0 - 0.2 - 1 / 8 <= z_spike < 1.0 < z_bubble <= 1.0 + 0.2 + 1 / 8
    assert float(rows[0]["mode_amplitude"]) > 0 and float(rows[0]["colour_mode_amplitude"]) > 0
    snap = np.load(out / "snapshots" / "snapshot_t0.2.npz")
    assert {"x", "y", "z", "vx", "vy", "vz", "p", "phase"} <= set(snap.files)
    assert len(snap["z"]) == 1024 and 0 < snap["z"].min() and snap["z"].max() < 2.0
    verts, faces = read_interface_ply(out / "interface_t0.2.ply")[:2]
    assert len(faces) > 0 and verts.shape[1] == 3
    assert 0.8 < verts[:, 2].min() and verts[:, 2].max() < 1.2     # the interface near z = 1
    frames = sorted((out / "frames").glob("frame_*.png"))
    assert len(frames) == 4 and (out / "video.mp4").stat().st_size > 0
    data = np.load(out / "frames" / "framedata_00001.npz")
    assert {"z", "vz"} <= set(data.files)
    assert (out / "vtk" / "snapshot_t0.2.vtp").stat().st_size > 0


def test_3d_resume_is_bit_identical(tmp_path):
    """Stopped at t* = 0.2 and resumed to 0.4 equals the run straight to 0.4."""
    straight, split = tmp_path / "a", tmp_path / "b"
    common = ("--no-render", "--quiet", "--set", "case.dim=3", "--set", "resolution.nx=8",
              "--set", "case.interface.shape=product", "--set", "case.interface.amplitude=0.1",
              "--set", "output.every=0.1", "--set", "output.checkpoint_every=0.1")
    assert rti("run", "-o", str(straight), *common, "--set", "time.t_end=0.4").returncode == 0
    assert rti("run", "-o", str(split), *common, "--set", "time.t_end=0.2").returncode == 0
    res = rti("run", "--resume", str(split), "--no-render", "--set", "time.t_end=0.4")
    assert res.returncode == 0, res.stderr
    assert (straight / "diagnostics.csv").read_text().splitlines()[1:] == \
        (split / "diagnostics.csv").read_text().splitlines()[1:]


def test_3d_reorder_is_a_pure_permutation():
    sim = make_sim("case.dim=3", *TINY, "case.interface.shape=product",
                   "case.interface.amplitude=0.2", "solver.sort_every=0")
    for _ in range(6):
        sim.step(1e9)
    before = sim.fluid_arrays()
    sim.reorder()
    after = sim.fluid_arrays()
    for key in before:
        assert np.array_equal(before[key], after[key]), key


def test_3d_dry_run_estimates_memory(tmp_path):
    res = rti("run", "rti3d_benchmark", "--dry-run", "-o", str(tmp_path / "x"))
    assert res.returncode == 0, res.stderr
    assert "65536 (32 x 32 x 64)" in res.stdout
    assert "memory" in res.stdout.lower()


def test_periodic_3d_box_wraps_in_x_and_y():
    """Periodic sides in 3-D: images across x and y, walls only at the bottom and top;
    particles stay inside the box and nobody is lost."""
    sim = make_sim("case.dim=3", *TINY, "case.sides=periodic", "case.interface.shape=product",
                   "case.interface.amplitude=0.2")
    for _ in range(5):
        sim.step(1e9)
    a = sim.fluid_arrays()
    for key, length in zip("xyz", sim.lengths):
        assert a[key].min() >= 0 and a[key].max() < length
    assert len(a["x"]) == 1024


def test_rest_in_3d_is_the_rest_in_2d_at_the_same_resolution():
    """The method is the same in 3-D: a stable stratification (ratio 1.8) keeps, after
    t* = 2, the same spurious speed in 3-D as in 2-D at the same resolution.  Measured
    (max speed / sqrt(gH), 2-D / 3-D): 12 across 1.12e-2 / 1.12e-2, 16: 7.09e-3 /
    7.28e-3, 20: 4.82e-3 / 4.71e-3, 30: 2.22e-3 / 2.32e-3 -- within 5 %, converging as
    about dx^2 in both; it lives at the density jump (ratio 1.0001: 1.3e-6), which a flat
    interface makes one-dimensional."""
    speeds = [rest_speed(dim, 12) for dim in (2, 3)]
    print(f"\nmax speed at t* = 2, 12 across: 2-D {speeds[0]:.3e}, 3-D {speeds[1]:.3e}")
    assert speeds[0] > 0 and abs(speeds[1] / speeds[0] - 1) < 0.05
    assert speeds[1] < 1.5 * 1.12e-2              # the README's 1.12e-2 at 12 across


def test_rest_in_3d_is_exact_with_the_step_pair_density():
    """With ``solver.pair_density: step`` (isph/pressure.py) the pressure force across the
    flat jump is exact in 3-D too, mirrors on all six faces included: at 12 across, t* = 2,
    the max speed is 4.5e-15 sqrt(gH) (the mean pair density: 1.1e-2).  A rounding
    bound, 1e-12."""
    speed = rest_speed(3, 12, "solver.pair_density=step")
    print(f"\n3-D rest, step pair density, 12 across: {speed:.2e} sqrt(gH)")
    assert speed < 1e-12


def test_3d_config_sizes_the_state():
    cfg = load_config(overrides=["case.dim=3", *TINY])
    d = cfg.derived()
    assert d.dim == 3 and d.counts == (8, 8, 16) and d.n_particles == 1024
    sim = make_sim("case.dim=3", *TINY)
    assert sim.st.dim == 3 and sim.st.x.n == 3 and sim.st.corr.n == 3
    np.testing.assert_allclose(sim.mass, sim.rho * d.dx ** 3, rtol=1e-15)


def test_3d_density_ratio_100_with_tension_runs():
    """Density ratio 100 with surface tension (Bo 100, the 2-D ratio-100 case's set-up)
    in 3-D: 15 steps at 8 across without a watchdog stop and with finite fields."""
    sim = make_sim("case.dim=3", *TINY, "case.interface.shape=product",
                   "case.interface.amplitude=0.2", "case.density_ratio=100",
                   "case.reynolds=300", "case.bond=100")
    for _ in range(15):
        info = sim.step(1e9)
        assert info.ppe_converged
    a = sim.fluid_arrays()
    assert all(np.isfinite(a[k]).all() for k in ("x", "y", "z", "vx", "vy", "vz", "p"))


def test_rerender_says_it_is_2d_only(tmp_path):
    out = tmp_path / "run"
    assert rti("run", "--no-render", "--quiet", "-o", str(out), "--set", "case.dim=3",
               "--set", "resolution.nx=8", "--set", "time.t_end=0.1").returncode == 0
    for args in (("render", str(out)), ("figure", "stages", str(out))):
        res = rti(*args)
        assert res.returncode != 0
        assert "3-D run" in res.stderr and "2-D only" in res.stderr
        # one line, before anything runs (Taichi's banner went to stdout first)
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert "Taichi" not in res.stdout, args
