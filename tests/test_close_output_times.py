"""Output times close together (a reviewer's finding): a snapshot 1e-7 t* after a frame
forced one step that short, and the PPE's density-invariance term, gamma (psi0 - psi*) /
(psi0 dt^2), then set a velocity 1/dt times too large: the run diverged (max speed 26
sqrt(gH) at 16 across).  The term now relaxes over at least half the limits' step
(isph/timestep.py RELAX_STEP_FLOOR), the run warns of such times, and two snapshot times
that would share a file name are refused."""
import numpy as np
import pytest

from rti_taichi.config import ConfigError, load_config
from rti_taichi.isph import timestep

SMALL = ["resolution.nx=16", "time.t_end=0.2", "output.every=0.1", "output.progress=false"]


def run(tmp_path, name, snapshots):
    from rti_taichi.app.runner import Run
    from rti_taichi.io.runfolder import prepare_folder

    cfg = load_config(overrides=SMALL + [f"output.snapshot_times={snapshots}"])
    logged = []
    with prepare_folder(tmp_path / name, overwrite=False, resume=False):
        r = Run(cfg, tmp_path / name, render=False, log=logged.append)
        assert r.execute() == 0, logged
    snap = np.load(next((tmp_path / name / "snapshots").glob("snapshot_t*.npz")))
    return r, snap, logged


def test_relaxation_step_floor():
    assert timestep.relaxation_step(0.1, 1.0) == 0.25 == timestep.RELAX_STEP_FLOOR
    assert timestep.relaxation_step(0.3, 1.0) == 0.3          # the step itself
    assert timestep.relaxation_step(1e-9, 2.0) == 0.5


def test_density_term_relaxes_over_the_floor_not_the_short_step():
    """The source's density part scales by dt/dt_r; its divergence part does not."""
    from rti_taichi.isph.solver import Simulation

    cfg = load_config(overrides=SMALL)
    sim = Simulation(cfg)
    sim.refresh_geometry()
    rng = np.random.default_rng(3)
    psi = sim.st.psi.to_numpy()
    n = sim.st.n_fluid
    psi[:n] *= 1 + 0.01 * rng.standard_normal(n)            # a density error to correct
    sim.st.psi.from_numpy(psi)
    dt = 1e-4
    matrix = sim.ppe.assemble(sim.h, dt).toarray()
    full = sim.ppe.b.copy()
    assert np.array_equal(sim.ppe.assemble(sim.h, dt, dt).toarray(), matrix)
    assert np.array_equal(sim.ppe.b, full)                   # dt_r = dt: the same bits
    relax = sim.ppe.relax
    sim.ppe.relax = 0.0
    sim.ppe.assemble(sim.h, dt)
    divergence = sim.ppe.b.copy()
    sim.ppe.relax = relax
    sim.ppe.assemble(sim.h, dt, 4 * dt)
    density = full - divergence
    assert np.abs(density).max() > 100 * np.abs(divergence).max()   # the term matters
    assert np.allclose(sim.ppe.b - divergence, density / 4, rtol=1e-9,
                       atol=1e-12 * np.abs(density).max())


def test_snapshot_just_after_a_frame(tmp_path):
    """A snapshot 1e-7 t* after the frame at 0.1: the run completes, with the speeds of
    the same run without it, and says why its pressure may look odd."""
    r0, s0, quiet = run(tmp_path, "control", "[0.1]")
    r1, s1, logged = run(tmp_path, "close", "[0.1000001]")
    v0 = np.hypot(s0["vx"], s0["vy"]).max()
    v1 = np.hypot(s1["vx"], s1["vy"]).max()
    # the 1e-7 t* step adds one projection, which removes the divergence the step before
    # left: the max speed moves by 1.2 % (bound 1.5 times that); before the floor the
    # run diverged at 26 sqrt(gH), 1160 times the control's speed
    assert v1 == pytest.approx(v0, rel=0.018), (v0, v1)
    assert r1.summary["status"] == "completed"
    assert any("output times t* = 0.1 and 0.1000001 are 1e-07 t* apart" in m
               for m in logged), logged
    assert not any("output times" in m for m in quiet), quiet


def test_snapshot_times_sharing_a_file_name_are_refused():
    with pytest.raises(ConfigError, match="0.1 and 0.1000001 would share the file "
                                          "snapshot_t0.1.npz"):
        load_config(overrides=SMALL + ["output.snapshot_times=[0.1, 0.1000001]"])
    load_config(overrides=SMALL + ["output.snapshot_times=[0.1, 0.100001]"])  # 0.100001
