"""Sweeps: grid expansion, parallel members (local pool and dask), skipping, failures."""
import csv
import json
import shutil
import math
import subprocess
import sys

import pytest
import yaml

from rti_taichi.app.sweep import available_cores, load_sweep
from rti_taichi.io import output

# 16 x 32 particles to t* = 0.3: a few seconds per member, mostly Taichi start-up
TINY_BASE = {
    "resolution": {"nx": 16},
    "time": {"t_end": 0.3},
    "case": {"rho_light": 1000.0, "gravity": 0.09, "reynolds": 300, "viscosity_ratio": None,
             "interface": {"shape": "cos", "amplitude": 0.05}},
    "output": {"every": 0.05, "snapshot_times": [0.15, 0.3], "video": False},
}
GRID = {"case.density_ratio": [2, 5], "case.bond": [50, 100]}
NAMES = ["density_ratio=2_bond=50", "density_ratio=2_bond=100",
         "density_ratio=5_bond=50", "density_ratio=5_bond=100"]


def rti(*args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def write_sweep(path, out_dir, grid=GRID, members=None, base=TINY_BASE):
    base = json.loads(json.dumps(base))
    base["output"]["dir"] = str(out_dir)
    doc = {"base": base, "grid": grid}
    if members is not None:
        doc["members"] = members
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def read_table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def comparable(rows):
    return {r["name"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep_local")
    spec = write_sweep(tmp / "tiny.yaml", tmp / "out")
    res = rti("sweep", str(spec), "--engine", "local", "--workers", "2")
    return tmp, spec, res


# ---------------------------------------------------------------- fast checks
def test_grid_expansion_and_names(tmp_path):
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out",
                       members=[{"case.density_ratio": 3, "resolution.nx": 20}])
    sw = load_sweep(spec)
    assert [m.name for m in sw.members] == NAMES + ["density_ratio=3_nx=20"]
    assert sw.keys == ["case.density_ratio", "case.bond", "resolution.nx"]
    assert sw.members[0].set_args() == ["case.density_ratio=2", "case.bond=50"]
    assert all(m.run_dir.parent == (tmp_path / "out").absolute() for m in sw.members)
    cfg = sw.member_config(sw.members[3])
    assert cfg.case.density_ratio == 5 and cfg.case.bond == 100 and cfg.resolution.nx == 16


def test_unknown_grid_key_is_a_one_line_error(tmp_path):
    spec = write_sweep(tmp_path / "bad.yaml", tmp_path / "out",
                       grid={"case.densty_ratio": [2, 5]})
    res = rti("sweep", str(spec))
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0
    assert "grid: case.densty_ratio: unknown key" in res.stderr
    assert "case.density_ratio" in res.stderr   # the suggestion
    assert not (tmp_path / "out").exists()
    (tmp_path / "bad2.yaml").write_text("grid: {case.bond: 50}\n")
    res = rti("sweep", str(tmp_path / "bad2.yaml"))
    assert res.returncode == 2 and "case.bond: expected a non-empty list" in res.stderr


def test_base_config_by_packaged_case_name(tmp_path, monkeypatch):
    """base_config takes a packaged case by name, as run does, in a folder without case
    files; a checkout's relative path that is not there names the packaged case instead
    of substituting it."""
    from rti_taichi.app.sweep import SweepError

    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "s.yaml"
    spec.write_text("base_config: bo100_r5\ngrid: {case.bond: [50, 100]}\n")
    sw = load_sweep(spec)
    assert sw.member_config(sw.members[0]).case.density_ratio == 5
    spec.write_text("base_config: rti_bo100_r5.yaml\ngrid: {case.bond: [50, 100]}\n")
    assert load_sweep(spec).member_config(sw.members[1]).case.bond == 100
    spec.write_text("base_config: ../rti_bo100_r5.yaml\ngrid: {case.bond: [50, 100]}\n")
    with pytest.raises(SweepError, match="the packaged case of that file name is "
                                         "base_config: bo100_r5"):
        load_sweep(spec)


def test_a_sweep_and_a_study_never_share_a_folder(tmp_path):
    """Both write sweep.yaml, base.yaml, sweep.csv and sweep.png; a study run into a
    sweep's folder used to rewrite them (both were marked "sweep").  Each is refused in
    the other's folder; a study folder of an earlier release (marked "sweep", with its
    study.json) is still a study's."""
    from rti_taichi.io.runfolder import RunFolderError, prepare_sweep_folder, write_marker

    sweep_dir, study_dir, old_study = tmp_path / "sw", tmp_path / "st", tmp_path / "old"
    prepare_sweep_folder(sweep_dir)
    prepare_sweep_folder(study_dir, kind="study")
    for d in (sweep_dir, study_dir):
        (d / "sweep.yaml").write_text("ours\n")
    with pytest.raises(RunFolderError, match="a sweep folder of rti-taichi, not a study"):
        prepare_sweep_folder(sweep_dir, kind="study")
    with pytest.raises(RunFolderError, match="a study folder of rti-taichi, not a sweep"):
        prepare_sweep_folder(study_dir)
    assert prepare_sweep_folder(sweep_dir) == sweep_dir.resolve()
    (sweep_dir / "report.md").write_text("my notes\n")     # a user's, not a study's
    assert prepare_sweep_folder(sweep_dir) == sweep_dir.resolve()
    old_study.mkdir()
    write_marker(old_study, "sweep")
    output.write_text(old_study / "study.json", "{}\n")       # (this program's)
    assert prepare_sweep_folder(old_study, kind="study") == old_study.resolve()
    with pytest.raises(RunFolderError, match="a study folder"):
        prepare_sweep_folder(old_study)
    res = rti("study", "convergence", "--resolutions", "16,20", "--out", str(sweep_dir),
              "--dry-run")
    assert res.returncode == 2 and "not a study folder" in res.stderr, res.stderr


def test_true_and_1_are_two_values_of_a_grid_and_1_and_1_0_one(tmp_path):
    spec = write_sweep(tmp_path / "g.yaml", tmp_path / "out",
                       grid={"output.video": [True, 1]})
    assert len(load_sweep(spec).members) == 2
    spec = write_sweep(tmp_path / "g.yaml", tmp_path / "out",
                       grid={"case.bond": [1, 1.0]})
    with pytest.raises(Exception, match="listed twice"):
        load_sweep(spec)


def test_the_table_uses_the_one_growth_fit():
    """sweep.csv's growth columns are analysis.growth.measure's (the fit of analyze and
    the studies); where there is no rate, growth_fit says why instead."""
    import numpy as np

    from rti_taichi.analysis.growth import fit_growth
    from rti_taichi.app.sweep import Member, MemberInfo, member_growth
    from rti_taichi.config import load_config

    cfg = load_config(data=json.loads(json.dumps(TINY_BASE)))
    unit = cfg.derived().time_unit
    t = np.arange(0.0, 3.0, 0.1) * unit
    a = 0.05 * np.cosh(0.9 * t / unit)
    rows = [{"t": ti, "t_star": ti / unit, "mode_amplitude": ai} for ti, ai in zip(t, a)]
    info = MemberInfo(member=Member("m", {}, None), cfg=cfg, cfg_error="", rows=rows)
    g = member_growth(info)
    assert g["n"] == fit_growth(t, a, 2 * math.pi)["n"]
    assert g["n"] * unit == pytest.approx(0.9, rel=1e-9)
    assert g["note"].startswith("a0 cosh(n t) on mode_amplitude") and g["viscous"] > 0
    info.rows = rows[:3]
    g = member_growth(info)
    assert math.isnan(g["n"]) and g["note"].startswith("no fit: 3 row(s) in the fit window")
    info.rows = [{k: v for k, v in r.items() if k != "mode_amplitude"} for r in rows]
    assert "no colour_mode_amplitude (or mode_amplitude) column" in member_growth(info)["note"]
    bad = MemberInfo(member=Member("m", {}, None), cfg=None, cfg_error="case.bond: must be > 0")
    assert member_growth(bad)["note"] == "no fit: invalid configuration (case.bond: must be > 0)"


# ------------------------------------------------------------- real sweeps
def test_local_sweep_runs_all_members_then_skips_them(local_sweep):
    tmp, spec, res = local_sweep
    assert res.returncode == 0, res.stdout + res.stderr
    out = tmp / "out"
    rows = read_table(out / "sweep.csv")
    assert [r["name"] for r in rows] == NAMES
    for r in rows:
        assert r["status"] == "completed" and r["error"] == "" and r["returncode"] == "0"
        assert float(r["wall_s"]) > 0 and float(r["t_star_end"]) == pytest.approx(0.3)
        assert 0 < float(r["growth_viscous"]) < float(r["growth_inviscid"])
        for t in ("0.15", "0.3"):
            assert 0.5 < float(r[f"y_spike_t{t}"]) < 1.0 < float(r[f"y_bubble_t{t}"]) < 1.5
        assert (out / r["run_dir"] / "summary.json").is_file()
        assert "growth_measured" in r and r["growth_fit"]
    # more tension (lower Bo), less growth; heavier, more growth
    by = {r["name"]: float(r["growth_viscous"]) for r in rows}
    assert by[NAMES[0]] < by[NAMES[1]] < by[NAMES[3]]
    assert rows[0]["case.density_ratio"] == "2" and rows[1]["case.bond"] == "100"
    assert (out / "sweep.png").stat().st_size > 10_000
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("[")]
    assert len(lines) == 4 and lines[-1].startswith("[4/4]")
    # threads per run: 2 workers share the cores
    rec = json.loads((out / "logs" / f"{NAMES[0]}.json").read_text())
    assert rec["threads"] == max(1, available_cores() // 2)

    before = {n: (out / n / "summary.json").stat().st_mtime_ns for n in NAMES}
    again = rti("sweep", str(spec), "--workers", "2")
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("skipped: already complete") == 4
    assert "4 already complete, 0 to run" in again.stdout
    assert {n: (out / n / "summary.json").stat().st_mtime_ns for n in NAMES} == before
    assert comparable(read_table(out / "sweep.csv")) == comparable(rows)


def test_dask_sweep_matches_local(local_sweep, tmp_path):
    pytest.importorskip("dask.distributed")
    tmp, spec, res = local_sweep
    assert res.returncode == 0, res.stderr
    out = tmp_path / "dask_out"
    d = rti("sweep", str(spec), "--engine", "dask", "--workers", "2", "-o", str(out))
    assert d.returncode == 0, d.stdout + d.stderr
    assert "LocalCluster, 2 worker(s)" in d.stdout
    local_rows = read_table(tmp / "out" / "sweep.csv")
    dask_rows = read_table(out / "sweep.csv")
    assert comparable(dask_rows) == comparable(local_rows)   # deterministic solver
    again = rti("sweep", str(spec), "--engine", "dask", "--workers", "2", "-o", str(out))
    assert again.returncode == 0 and again.stdout.count("skipped: already complete") == 4


def test_a_log_changed_since_we_wrote_it_is_set_aside_not_truncated(tmp_path):
    """A user's notes added to a member's log were lost when the member ran again (its
    log was truncated because it still began as every log does); a log that the
    manifest lists as it was before is set aside as NAME.earlier-1.log."""
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER)
    assert rti("sweep", str(spec)).returncode == 0
    out = tmp_path / "out"
    (name,) = [p.name for p in out.iterdir() if (p / "summary.json").is_file()]
    log = out / "logs" / f"{name}.log"
    with open(log, "a") as f:
        f.write("\nMY NOTES: keep me\n")
    shutil.rmtree(out / name)                      # to force the member to run again
    res = rti("sweep", str(spec))
    assert res.returncode == 0, res.stdout + res.stderr
    kept = out / "logs" / f"{name}.earlier-1.log"
    assert "MY NOTES: keep me" in kept.read_text()
    assert "MY NOTES" not in log.read_text() and log.read_text().startswith("$ ")


def test_a_failing_member_does_not_stop_the_others(tmp_path):
    spec = write_sweep(tmp_path / "f.yaml", tmp_path / "out",
                       grid={"case.density_ratio": [2, 3, 5]},
                       members=[{"case.density_ratio": -3}])
    res = rti("sweep", str(spec), "--workers", "2")
    assert res.returncode == 1, res.stdout + res.stderr   # some member failed
    rows = {r["name"]: r for r in read_table(tmp_path / "out" / "sweep.csv")}
    assert len(rows) == 4
    bad = rows.pop("density_ratio=-3")
    assert bad["status"] == "failed" and bad["returncode"] == "2"
    assert bad["error"] == "case.density_ratio: must be > 0, got -3.0"
    assert all(r["status"] == "completed" for r in rows.values())
    assert "failed" in res.stdout and "case.density_ratio: must be > 0" in res.stdout


# ------------------------------------------- what a review found (session 17)
ONE = {"resolution": {"nx": 16}, "time": {"t_end": 0.1},
       "output": {"every": 0.05, "snapshot_times": [0.1], "video": False}}


def test_a_members_log_is_never_written_through_a_link(tmp_path):
    out = tmp_path / "out"
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50]}, base=ONE)
    assert rti("sweep", str(spec)).returncode == 0
    mine = tmp_path / "notes.txt"
    mine.write_text("my notes\n")
    (out / "logs" / "bond=100.log").symlink_to(mine)
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50, 100]}, base=ONE)
    res = rti("sweep", str(spec))
    assert res.returncode == 1, res.stdout + res.stderr
    assert mine.read_text() == "my notes\n"
    rows = {r["name"]: r for r in read_table(out / "sweep.csv")}
    assert rows["bond=100"]["status"] == "failed"
    assert "symlink" in rows["bond=100"]["error"]
    assert rows["bond=50"]["status"] == "completed"
    # a plain file of the user's under the name: refused too; a log as a member writes
    # it (an earlier release's, which recorded none in the manifest): taken as ours
    (out / "logs" / "bond=100.log").unlink()
    (out / "logs" / "bond=100.log").write_text("my other notes\n")
    res = rti("sweep", str(spec))
    assert res.returncode == 1 and "was not written by rti-taichi" in res.stdout
    assert (out / "logs" / "bond=100.log").read_text() == "my other notes\n"
    (out / "logs" / "bond=100.log").write_text("$ /usr/bin/python3 -m rti_taichi run "
                                                "--quiet base.yaml\n")
    res = rti("sweep", str(spec))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "completed" in (out / "logs" / "bond=100.log").read_text()


def test_a_member_resumes_with_frames_as_it_began(tmp_path):
    """A sweep run with --render, a member killed after its last checkpoint (no
    summary.json), the sweep re-run without --render: the member resumes with frames
    (it used to be passed --no-render, which the resume refuses)."""
    out = tmp_path / "out"
    base = json.loads(json.dumps(ONE))
    base["output"].update(video=True, frame_height=64)
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50]}, base=base)
    assert rti("sweep", str(spec), "--render").returncode == 0
    (out / "bond=50" / "summary.json").unlink()
    res = rti("sweep", str(spec))
    assert res.returncode == 0, res.stdout + res.stderr
    assert (out / "bond=50" / "video.mp4").stat().st_size > 0
    assert json.loads((out / "bond=50" / "summary.json").read_text())["status"] == "completed"


def test_a_folder_that_is_not_a_run_is_a_conflict_and_never_read(tmp_path):
    """A user's folder under a member's name (config.yaml holding only ``name``, a
    diagnostics.csv of theirs): the member fails saying so, the others complete, the
    table is written, nothing of the user's is read or touched."""
    out = tmp_path / "out"
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50]}, base=ONE)
    assert rti("sweep", str(spec)).returncode == 0
    theirs = out / "bond=100"
    theirs.mkdir()
    (theirs / "config.yaml").write_text("name: mine\n")
    (theirs / "diagnostics.csv").write_text("a,b\n1\n")
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50, 100]}, base=ONE)
    res = rti("sweep", str(spec))
    assert res.returncode == 1 and "Traceback" not in res.stdout + res.stderr
    rows = {r["name"]: r for r in read_table(out / "sweep.csv")}
    assert rows["bond=100"]["status"] == "failed"
    assert "not a run folder" in rows["bond=100"]["error"]
    assert (theirs / "diagnostics.csv").read_text() == "a,b\n1\n"
    assert sorted(p.name for p in theirs.iterdir()) == ["config.yaml", "diagnostics.csv"]


def test_the_table_of_a_3d_sweep_takes_the_tips_from_z(tmp_path):
    """3-D: the snapshot's vertical is z (it was read from y, the depth); a damaged
    snapshot falls back to the diagnostics row instead of a traceback."""
    out = tmp_path / "out"
    base = {"case": {"dim": 3}, "resolution": {"nx": 8}, "time": {"t_end": 0.1},
            "output": {"every": 0.05, "snapshot_times": [0.1], "video": False}}
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.density_ratio": [1.8]},
                       base=base)
    res = rti("sweep", str(spec))
    assert res.returncode == 0, res.stdout + res.stderr
    member = out / "density_ratio=1.8"
    with open(member / "diagnostics.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["t_star"]) == pytest.approx(0.1)
    row = read_table(out / "sweep.csv")[0]
    assert float(row["y_spike_t0.1"]) == pytest.approx(float(last["y_spike"]), abs=1e-12)
    assert float(row["y_bubble_t0.1"]) == pytest.approx(float(last["y_bubble"]), abs=1e-12)
    snap = member / "snapshots" / "snapshot_t0.1.npz"
    snap.write_bytes(snap.read_bytes()[:100])
    (out / "sweep.csv").unlink()
    again = rti("sweep", str(spec))
    assert again.returncode == 0 and "Traceback" not in again.stdout + again.stderr
    row = read_table(out / "sweep.csv")[0]
    assert float(row["y_spike_t0.1"]) == pytest.approx(float(last["y_spike"]), abs=1e-12)


# ------------------------------------------- what a reviewer tried (each failed before)
ONE_MEMBER = {"case.bond": [100]}


def _hold_lock(folder):
    """A process holding ``folder``'s run lock, as a member run does (returned running)."""
    folder.mkdir(parents=True, exist_ok=True)
    code = ("import sys, time\nfrom rti_taichi.io.runfolder import lock_folder\n"
            "lock = lock_folder(sys.argv[1])\nprint('locked', flush=True)\ntime.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_sweep_into_a_running_sweeps_folder_is_refused(tmp_path):
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER)
    holder = _hold_lock(tmp_path / "out")         # the first sweep, still running
    try:
        from rti_taichi.io.runfolder import write_marker
        write_marker(tmp_path / "out", "sweep")
        res = rti("sweep", str(spec))
    finally:
        holder.kill()
        holder.wait()
    assert res.returncode == 2 and "is in use" in res.stderr, res.stdout + res.stderr
    assert not (tmp_path / "out" / "base.yaml").exists()     # nothing rewritten


def test_a_member_still_running_elsewhere_is_left_alone(tmp_path):
    """Its sweep was killed and its member runs on: a re-run neither truncates its log
    nor starts it again, and says so (before: the log was wiped, the member 'failed')."""
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER)
    out = tmp_path / "out"
    (out / "logs").mkdir(parents=True)
    from rti_taichi.io.runfolder import write_marker
    write_marker(out, "sweep")                    # the killed sweep's folder
    log = out / "logs" / "bond=100.log"
    log.write_text("$ python -m rti_taichi run --quiet base.yaml\nthe first session\n")
    holder = _hold_lock(out / "bond=100")
    write_marker(out / "bond=100")                # a member's run folder
    try:
        dry = rti("sweep", str(spec), "--dry-run")
        res = rti("sweep", str(spec))
    finally:
        holder.kill()
        holder.wait()
    assert "running" in dry.stdout and f"pid {holder.pid}" in dry.stdout, dry.stdout
    assert res.returncode == 1, res.stdout + res.stderr
    assert "already running in another process" in res.stdout
    assert log.read_text().endswith("the first session\n")
    row = read_table(out / "sweep.csv")[0]
    assert row["status"] == "running"


def test_a_member_decides_on_its_worker_whether_to_resume(tmp_path):
    """A task run again (dask reschedules a lost worker's) with the plan's 'fresh' finds
    the member's checkpoints and resumes, instead of --overwrite-ing them."""
    from rti_taichi.app.sweep import run_member
    spec_file = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER)
    assert rti("sweep", str(spec_file)).returncode == 0
    sw = load_sweep(spec_file)
    m = sw.members[0]
    summary = json.loads((m.run_dir / "summary.json").read_text())
    spec = {"name": m.name, "run_dir": str(m.run_dir), "base_yaml": str(sw.folder / "base.yaml"),
            "set_args": m.set_args(), "mode": "fresh", "render": False, "threads": 1,
            "log": str(sw.folder / "logs" / f"{m.name}.log"),
            "record": str(sw.folder / "logs" / f"{m.name}.json"),
            "expected": sw.member_config(m).to_dict()}
    rec = run_member(spec)                   # complete: nothing runs, nothing is replaced
    assert rec["status"] == "completed" and rec["wall_s"] == 0.0
    assert json.loads((m.run_dir / "summary.json").read_text()) == summary
    (m.run_dir / "summary.json").unlink()    # as if killed before the end
    rec = run_member(spec)
    assert rec["mode"] == "resume" and rec["status"] == "completed", rec


def test_the_table_reads_a_section_override_and_not_a_blocked_folder(tmp_path):
    from rti_taichi.app.sweep.members import Member
    sw = load_sweep(write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER,
                                members=[{"case": {"bond": 200}}]))
    section = [m for m in sw.members if isinstance(m, Member) and "case" in m.overrides][0]
    assert sw.value(section, "case.bond") == 200          # before: the base's 100
    spec = write_sweep(tmp_path / "t.yaml", tmp_path / "out2", grid=ONE_MEMBER)
    assert rti("sweep", str(spec)).returncode == 0
    edited = json.loads(json.dumps(TINY_BASE))
    edited["case"]["reynolds"] = 1000                     # the sweep file edited
    spec = write_sweep(tmp_path / "t.yaml", tmp_path / "out2", grid=ONE_MEMBER, base=edited)
    assert rti("sweep", str(spec)).returncode == 1
    row = read_table(tmp_path / "out2" / "sweep.csv")[0]
    assert row["status"] == "failed" and row["growth_measured"] in ("", "nan")
    assert row["growth_fit"].startswith("not run")


def test_members_stop_when_the_sweep_is_killed(tmp_path):
    """SIGKILL of the sweep (no handler runs): its member gets SIGTERM from the kernel
    (PR_SET_PDEATHSIG), checkpoints and stops; before, it ran on into the folder (here:
    to the wall, at t* = 6.6, 'stopped_at_wall')."""
    import os
    import signal
    import time
    from rti_taichi.io.runfolder import in_use
    long = json.loads(json.dumps(TINY_BASE))
    long["time"]["t_end"] = 50.0
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER, base=long)
    proc = subprocess.Popen([sys.executable, "-m", "rti_taichi", "sweep", str(spec)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    member = tmp_path / "out" / "bond=100"
    deadline = time.time() + 120
    while time.time() < deadline and not (member / "diagnostics.csv").exists():
        time.sleep(0.2)
    assert in_use(member) is not None
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 60
    while time.time() < deadline and in_use(member) is not None:
        time.sleep(0.2)
    assert in_use(member) is None, "the member ran on after its sweep was killed"
    assert json.loads((member / "summary.json").read_text())["status"] == "interrupted"


def test_an_unreachable_scheduler_writes_nothing(tmp_path):
    """--scheduler at an address where nothing listens failed only after the sweep folder
    was prepared (30 s in); it is refused first, in one line."""
    pytest.importorskip("dask.distributed")
    import socket

    with socket.socket() as s:      # a port that was free a moment ago: nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER)
    res = rti("sweep", str(spec), "--engine", "dask", "--scheduler", f"tcp://127.0.0.1:{port}")
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"nothing answers at 127.0.0.1:{port}" in res.stderr
    assert not (tmp_path / "out").exists()


def test_without_dask_nothing_is_written(tmp_path, monkeypatch):
    from rti_taichi.app.sweep import execute
    from rti_taichi.app.sweep.members import SweepError
    monkeypatch.setitem(sys.modules, "dask.distributed", None)    # import fails
    sw = load_sweep(write_sweep(tmp_path / "s.yaml", tmp_path / "out", grid=ONE_MEMBER))
    with pytest.raises(SweepError, match="needs dask.distributed"):
        execute(sw, engine="dask")
    assert not (tmp_path / "out").exists()


def test_members_that_are_the_same_run_are_refused(tmp_path):
    """'1e2' is a YAML 1.1 string that the configuration coerces to 100: before, bond=1e2
    and bond=100 ran the same run twice; so did a members: entry repeating a grid point."""
    from rti_taichi.app.sweep.members import SweepError
    spec = tmp_path / "s.yaml"
    base = dict(TINY_BASE, output=dict(TINY_BASE["output"], dir=str(tmp_path / "out")))
    spec.write_text(yaml.safe_dump({"base": base}) + "grid:\n  case.bond: [1e2, 100]\n")
    with pytest.raises(SweepError, match="bond=1e2 and bond=100 are the same run"):
        load_sweep(spec)
    with pytest.raises(SweepError, match="are the same run"):
        load_sweep(write_sweep(tmp_path / "t.yaml", tmp_path / "out", grid={"case.bond": [50]},
                               members=[{"case.bond": 50}]))


def test_a_member_refused_at_its_start_shows_no_earlier_numbers(tmp_path):
    """A review's find: a diverged member whose re-run was refused (a user's file in its
    folder stops the fresh start's --overwrite) kept the old run's steps and tips in its
    row next to the new 'failed'.  An attempt that wrote no summary.json shows no
    measurements."""
    out = tmp_path / "out"
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"solver.max_speed_factor": [1e-6]},
                       base=ONE)
    assert rti("sweep", str(spec)).returncode == 1
    name = "max_speed_factor=1e-06"
    before = {r["name"]: r for r in read_table(out / "sweep.csv")}[name]
    assert before["status"] == "diverged" and before["steps"] not in ("", "nan"), before
    (out / name / "notes.txt").write_text("mine\n")
    res = rti("sweep", str(spec))
    assert res.returncode == 1, res.stdout + res.stderr
    row = {r["name"]: r for r in read_table(out / "sweep.csv")}[name]
    assert row["status"] == "failed", row
    assert row["steps"] == "" and row["t_star_end"] in ("", "nan"), row
    assert all(row[k] in ("", "nan") for k in row if k.startswith("y_spike_t")), row
    assert "no result" in row["growth_fit"], row
    assert (out / name / "notes.txt").read_text() == "mine\n"


def test_the_dry_run_says_why_a_member_conflicts(tmp_path):
    out = tmp_path / "out"
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50]}, base=ONE)
    assert rti("sweep", str(spec)).returncode == 0
    base = json.loads(json.dumps(ONE))
    base.setdefault("case", {})["reynolds"] = 301
    spec = write_sweep(tmp_path / "s.yaml", out, grid={"case.bond": [50]}, base=base)
    res = rti("sweep", str(spec), "--dry-run")
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("bond=50"))
    assert "conflict" in line and "case.reynolds" in line, line


def test_a_run_folder_given_as_the_sweep_folder_is_named_so(tmp_path):
    run = tmp_path / "run"
    assert rti("run", "--quiet", "--no-render", "-o", str(run), "--set", "resolution.nx=8",
               "--set", "time.t_end=0.05").returncode == 0
    spec = write_sweep(tmp_path / "s.yaml", run, grid={"case.bond": [50]}, base=ONE)
    res = rti("sweep", str(spec))
    assert res.returncode == 2 and "is a run folder of rti-taichi, not a sweep folder" \
        in res.stderr, res.stderr


def test_a_resumed_member_adds_its_session_to_the_log(tmp_path):
    """A review's find: a member killed mid-run left its last lines in a log that the
    resume then truncated.  A resumed member's session goes after the earlier ones; the
    record's error is read from this session's lines only."""
    out = tmp_path / "out"
    spec = write_sweep(tmp_path / "s.yaml", out, grid=ONE_MEMBER)
    assert rti("sweep", str(spec)).returncode == 0
    (name,) = [p.name for p in out.iterdir() if (p / "summary.json").is_file()]
    log = out / "logs" / f"{name}.log"
    first = log.read_text()
    assert first.startswith("$ ") and first.count("$ ") == 1
    (out / name / "summary.json").unlink()         # as if killed after its last checkpoint
    res = rti("sweep", str(spec))
    assert res.returncode == 0, res.stdout + res.stderr
    text = log.read_text()
    assert text.startswith(first) and text.count("$ ") == 2 and "--resume" in text[len(first):]
    rec = json.loads((out / "logs" / f"{name}.json").read_text())
    assert rec["status"] == "completed" and rec["mode"] == "resume"
