"""Issue 7: runs that never lose work and never fail silently.

* bad configurations exit 2 with one line naming the key, and leave no folder;
* SIGINT / SIGTERM checkpoint the current step (exit 130 / 143) and ``--resume``
  continues to a result bit-identical to an uninterrupted run's;
* SIGKILL at random moments never leaves a truncated file under a final name;
* a diverging run exits 3 with the cause, the step and a loadable good checkpoint;
* two runs of one configuration are bit-identical (also with another thread count).

Every run is tiny (16 x 32 particles, t* <= 0.4 or a few steps) and starts with
RTI_TAICHI_THREADS=1 (one determinism run uses 2 threads).
"""
import csv
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rti_taichi.io import checkpoint

from rti_taichi.io import output
from rti_taichi.config import load_config
from rti_taichi.isph.diagnostics import COLUMNS

N_PARTICLES = 16 * 32
# dt alternates between the body-force and the CFL limit (so it depends on the restored
# max speed), a diagnostics row every 0.02 (21 rows, ~70 steps), checkpoints every 0.04
BASE = ["--quiet", "--set", "resolution.nx=16", "--set", "time.t_end=0.4",
        "--set", "output.every=0.02", "--set", "output.checkpoint_every=0.04",
        "--set", "solver.force_coeff=0.03", "--set", "solver.cfl=0.005",
        "--set", "output.snapshot_times=[0.2,0.4]", "--set", "output.frame_height=64"]
N_ROWS = 21
SNAPSHOT_KEYS = {"t_star", "x", "y", "vx", "vy", "p", "phase"}
FRAMEDATA_KEYS = {"t_star", "x", "y", "phase", "values"}
CKPT_KEYS = {"x", "v", "p", "t", "step", "rows", "frame_index", "ppe", "config"}
# the SIGINT/SIGTERM/SIGKILL moments are random, but reproducible: the seed is printed
# with every failure and can be fixed with RTI_TEST_SEED
SEED = int(os.environ.get("RTI_TEST_SEED", random.SystemRandom().randrange(2 ** 32)))


def rng_for(test: str) -> random.Random:
    print(f"\n{test}: RTI_TEST_SEED={SEED}")
    return random.Random(f"{SEED}-{test}")


def _env(threads=1):
    return dict(os.environ, RTI_TAICHI_THREADS=str(threads), PYTHONUNBUFFERED="1")


def rti(*args, cwd=None, threads=1, timeout=300):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], cwd=cwd,
                          env=_env(threads), capture_output=True, text=True, timeout=timeout)


def start(*args, cwd=None):
    return subprocess.Popen([sys.executable, "-m", "rti_taichi", *args], cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def n_rows(run_dir):
    try:
        return len(csv_rows(run_dir / "diagnostics.csv")) - 1
    except (OSError, csv.Error):
        return 0


def wait_rows(proc, run_dir, k, timeout=120):
    t0 = time.time()
    while n_rows(run_dir) < k:
        assert proc.poll() is None, f"the run ended before {k} rows: {proc.stderr.read()}"
        assert time.time() - t0 < timeout
        time.sleep(0.01)


def summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


def final_state(run_dir):
    ckpt = checkpoint.listing(run_dir / "checkpoints")[-1][1]
    return ckpt.name, checkpoint.load(ckpt)


def assert_same_result(run_dir, ref_dir):
    """Bit-identical: the CSV text, the final checkpoint's fields, the t* = 0.4 snapshot."""
    assert (run_dir / "diagnostics.csv").read_text() == (ref_dir / "diagnostics.csv").read_text()
    name_a, a = final_state(run_dir)
    name_b, b = final_state(ref_dir)
    assert name_a == name_b
    for key in ("x", "v", "p"):
        assert np.array_equal(a[key], b[key]), (key, np.abs(a[key] - b[key]).max())
    assert a["t"] == b["t"] and a["step"] == b["step"]
    sa = np.load(run_dir / "snapshots" / "snapshot_t0.4.npz")
    sb = np.load(ref_dir / "snapshots" / "snapshot_t0.4.npz")
    for key in SNAPSHOT_KEYS:
        assert np.array_equal(sa[key], sb[key]), key


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run of BASE (without frames)."""
    out = tmp_path_factory.mktemp("robust") / "ref"
    t0 = time.perf_counter()
    res = rti("run", *BASE, "--no-render", "-o", str(out))
    assert res.returncode == 0, res.stderr
    print(f"\nreference run: {time.perf_counter() - t0:.1f} s, {summary(out)['steps']} steps")
    return out


# --------------------------------------------------------------- bad configurations
SYNTAX = "case:\n  density_ratio: 2\n   reynolds: 3\n"
TYPO = "case:\n  densty_ratio: 2\n"
DUPLICATE = "case:\n  reynolds: 100\ncase:\n  bond: 5\n"

BAD = [  # (id, YAML file text or None, extra arguments, expected parts of the message)
    ("yaml-syntax", SYNTAX, [], ["YAML syntax error", "line 3, column 12"]),
    ("yaml-unknown-key", TYPO, [], ["case.densty_ratio", "did you mean 'case.density_ratio'"]),
    ("yaml-duplicate-key", DUPLICATE, [], ["case", "given twice", "line 3"]),
    ("missing-file", None, ["missing.yaml"], ["config file not found", "missing.yaml"]),
    ("set-unknown-key", None, ["--set", "solver.dtfixed=0.1"],
     ["solver.dtfixed", "did you mean 'solver.dt_fixed'"]),
    ("set-no-equals", None, ["--set", "case.reynolds"], ["case.reynolds", "KEY=VALUE"]),
    ("wrong-type-number", None, ["--set", "case.reynolds=abc"], ["case.reynolds", "number"]),
    ("wrong-type-int", None, ["--set", "resolution.nx=2.5"], ["resolution.nx", "integer"]),
    ("wrong-type-section", None, ["--set", "case=3"], ["case", "mapping"]),
    ("rho-light-zero", None, ["--set", "case.rho_light=0"], ["case.rho_light", "> 0"]),
    ("density-ratio-zero", None, ["--set", "case.density_ratio=0"], ["case.density_ratio"]),
    ("density-ratio-negative", None, ["--set", "case.density_ratio=-2"],
     ["case.density_ratio"]),
    ("viscosity-zero", None, ["--set", "case.viscosity=0"], ["case.viscosity", "> 0"]),
    ("viscosity-negative", None, ["--set", "case.viscosity=-1e-3"], ["case.viscosity"]),
    ("reynolds-zero", None, ["--set", "case.reynolds=0"], ["case.reynolds", "> 0"]),
    ("bond-zero", None, ["--set", "case.bond=0"], ["case.bond", "> 0"]),
    ("nx-too-small", None, ["--set", "resolution.nx=4"], ["resolution.nx", ">= 8"]),
    ("nx-too-large", None, ["--set", "resolution.nx=100000"], ["resolution.nx", "GB"]),
    ("t-end-zero", None, ["--set", "time.t_end=0"], ["time.t_end", "> 0"]),
    ("t-end-negative", None, ["--set", "time.t_end=-1"], ["time.t_end"]),
    ("h-over-dx-low", None, ["--set", "solver.h_over_dx=0.5"], ["solver.h_over_dx", "range"]),
    ("h-over-dx-high", None, ["--set", "solver.h_over_dx=2.0"], ["solver.h_over_dx"]),
    ("viscous-stress-unknown", None, ["--set", "solver.viscous_stress=symmetric"],
     ["solver.viscous_stress", "full"]),
    ("height-not-whole-rows", None, ["--set", "case.height=2.05", "--set", "resolution.nx=10"],
     ["case.height", "whole number"]),
    ("columns-not-rti", None, ["--set", "case.kind=droplet", "--set", "case.layout=columns"],
     ["case.layout", "rti"]),
    ("amplitude-out-of-box", None, ["--set", "case.interface.amplitude=1.5"],
     ["case.interface.amplitude", "outside the box"]),
    ("snapshot-after-t-end", None, ["--set", "time.t_end=1", "--set",
                                    "output.snapshot_times=[0.5,3]"],
     ["output.snapshot_times", "t_end"]),
    ("bad-choice", None, ["--set", "case.kind=bubble"], ["case.kind", "one of"]),
    ("every-zero", None, ["--set", "output.every=0"], ["output.every"]),
]


@pytest.mark.parametrize("text,extra,expected", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_configuration_exits_2_with_one_line(tmp_path, text, extra, expected):
    args = list(extra)
    if text is not None:
        (tmp_path / "case.yaml").write_text(text)
        args = ["case.yaml"] + args
    res = rti("run", *args, "-o", "out", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("rti-taichi: error: ")
    assert "Traceback" not in res.stderr + res.stdout
    for part in expected:
        assert part in lines[0], lines[0]
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "renders").exists()


def test_density_ratio_below_one_is_a_warning(tmp_path):
    res = rti("run", "--dry-run", "--set", "case.density_ratio=0.5", "-o", "out", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "warning" in res.stderr and "case.density_ratio" in res.stderr
    assert not (tmp_path / "out").exists()


def test_dry_run_reports_what_the_run_uses(reference):
    res = rti("run", *BASE, "--dry-run", "-o", str(reference))  # an existing folder: fine
    assert res.returncode == 0, res.stderr
    report = res.stdout
    for part in ("particles      512 (16 x 32)", "masses", "mu_light", "mu_heavy", "sigma",
                 "first dt", "limited by force", "memory", "MB"):
        assert part in report, part
    first_dt = float(re.search(r"first dt\s+(\S+) s", report).group(1))
    row1 = csv_rows(reference / "diagnostics.csv")[2]   # header, t* = 0, first step
    assert first_dt == pytest.approx(float(row1[COLUMNS.index("dt")]), rel=1e-3)
    assert row1[COLUMNS.index("dt_limit")] == "force"


def test_run_folder_is_protected(tmp_path, reference):
    before = sorted(p.name for p in reference.rglob("*"))
    res = rti("run", *BASE, "-o", str(reference))
    assert res.returncode == 2 and "--overwrite" in res.stderr and "--resume" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in reference.rglob("*")) == before
    # --overwrite never deletes a folder that is not a run folder
    other = tmp_path / "precious"
    other.mkdir()
    (other / "thesis.tex").write_text("do not delete")
    res = rti("run", *BASE, "--overwrite", "-o", str(other))
    assert res.returncode == 2 and "refusing" in res.stderr
    assert (other / "thesis.tex").exists()
    # --resume takes its configuration from the folder, cannot change the case, needs
    # a checkpoint
    for args, part in ((["case.yaml", "--resume", str(reference)], "drop a config file"),
                       (["--resume", str(reference), "--set", "case.reynolds=100"],
                        "case.reynolds"),
                       (["--resume", str(other)], "config.yaml not found")):
        res = rti("run", *args)
        assert res.returncode == 2, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and part in res.stderr, res.stderr
    empty = tmp_path / "no_ckpt"
    empty.mkdir()
    for name in ("config.yaml", output.MARKER):
        shutil.copy(reference / name, empty / name)
    res = rti("run", "--resume", str(empty))
    assert res.returncode == 2 and "no checkpoint" in res.stderr and "--overwrite" in res.stderr


def test_a_run_folder_in_use_is_refused(tmp_path, reference):
    """While a run holds its folder (the flock of its lock file), a second run may neither
    overwrite nor resume it, and nothing in it is touched; the lock goes with the
    process that held it."""
    from rti_taichi.io.runfolder import lock_folder

    busy = tmp_path / "busy"
    shutil.copytree(reference, busy)
    before = {p.name: p.stat().st_mtime_ns for p in busy.rglob("*") if p.name != output.LOCK_NAME}
    held = lock_folder(busy)
    try:
        for args in (["run", *BASE, "--overwrite", "-o", str(busy)],
                     ["run", "--resume", str(busy)]):
            res = rti(*args)
            assert res.returncode == 2 and "in use" in res.stderr, res.stderr
            assert f"pid {os.getpid()}" in res.stderr
            assert len(res.stderr.strip().splitlines()) == 1
        after = {p.name: p.stat().st_mtime_ns for p in busy.rglob("*") if p.name != output.LOCK_NAME}
        assert after == before
    finally:
        held.close()
    res = rti("run", *BASE, "--overwrite", "--no-render", "-o", str(busy))
    assert res.returncode == 0, res.stderr


# ------------------------------------------------------------------ determinism
def test_two_runs_are_bit_identical(tmp_path, reference):
    """Same configuration, another process and another thread count, --overwrite of an
    existing run folder: identical diagnostics.csv and final fields, bit for bit."""
    out = tmp_path / "again"
    shutil.copytree(reference, out)
    res = rti("run", *BASE, "--no-render", "--overwrite", "-o", str(out), threads=2)
    assert res.returncode == 0, res.stderr
    assert_same_result(out, reference)


# ------------------------------------------------------- interruption and resume
def test_sigint_at_a_random_step_then_resume_is_bit_identical(tmp_path, reference):
    rng = rng_for("sigint")
    k = rng.randint(2, N_ROWS - 6)
    out = tmp_path / "int"
    proc = start("run", *BASE, "--no-render", "-o", str(out))
    wait_rows(proc, out, k)
    time.sleep(rng.uniform(0.0, 0.05))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = summary(out)
    assert s["status"] == "interrupted" and "SIGINT" in s["reason"]
    stopped_at = s["steps"]
    assert 0 < stopped_at < summary(reference)["steps"]
    # the checkpoint of the very step the signal arrived in
    assert final_state(out)[1]["step"] == stopped_at
    res = rti("run", "--resume", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    assert summary(out)["status"] == "completed"
    rows = csv_rows(out / "diagnostics.csv")
    t_star = [float(r[0]) for r in rows[1:]]
    assert len(t_star) == N_ROWS and t_star == sorted(set(t_star))  # each row exactly once
    assert_same_result(out, reference)
    print(f"\nSIGINT after row {k} (step {stopped_at}): resumed run bit-identical")


def test_sigterm_with_frames_then_resume(tmp_path, reference):
    """Rendering on: 143, then --resume leaves frames without gaps and a video."""
    out = tmp_path / "term"
    proc = start("run", *BASE, "-o", str(out))
    wait_rows(proc, out, rng_for("sigterm").randint(3, N_ROWS - 8))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    s = summary(out)
    assert s["status"] == "interrupted" and "SIGTERM" in s["reason"]
    res = rti("run", "--resume", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    frames = sorted(p.name for p in (out / "frames").glob("frame_*.png"))
    assert frames == [f"frame_{i:05d}.png" for i in range(N_ROWS)]
    assert len(list((out / "frames").glob("framedata_*.npz"))) == N_ROWS
    assert (out / "video.mp4").stat().st_size > 0
    assert_same_result(out, reference)
    # resuming a finished run changes nothing
    before = (out / "summary.json").read_text()
    res = rti("run", "--resume", str(out), "--quiet")
    assert res.returncode == 0 and "nothing to do" in res.stdout
    assert (out / "summary.json").read_text() == before


# --------------------------------------------------------------------- SIGKILL
def check_run_folder(run_dir):
    """Every file under a final name is complete (temporary files may remain)."""
    for path in run_dir.rglob("*.npz"):
        if path.name.startswith(".") or path.parent.name == "checkpoints":
            continue  # (checkpoints: checked below, with their checksum)
        with np.load(path) as z:
            keys = SNAPSHOT_KEYS if path.parent.name == "snapshots" else FRAMEDATA_KEYS
            assert keys <= set(z.files), path
            for key in keys - {"t_star"}:
                assert z[key].shape[0] == N_PARTICLES, (path, key)
            assert np.isfinite(float(z["t_star"]))
    assert not checkpoint.pickles(run_dir / "checkpoints")
    for step, path in checkpoint.listing(run_dir / "checkpoints"):
        state = checkpoint.load(path)    # the checksum holds: complete
        assert CKPT_KEYS <= set(state), path
        assert state["x"].shape == (N_PARTICLES, 2) and state["p"].shape == (N_PARTICLES,)
        assert step == state["step"]
    if (run_dir / "diagnostics.csv").exists():
        assert (run_dir / "diagnostics.csv").read_text().endswith("\n")
        rows = csv_rows(run_dir / "diagnostics.csv")
        assert rows[0] == COLUMNS
        for r in rows[1:]:
            assert len(r) == len(COLUMNS), r
            [float(v) for v in r[:-1]]
            assert r[-1] in ("", "force", "cfl", "viscous", "capillary", "dt_max", "fixed"), r
        t = [float(r[0]) for r in rows[1:]]
        assert t == sorted(set(t))
    if (run_dir / "summary.json").exists():
        json.loads((run_dir / "summary.json").read_text())
    if (run_dir / "config.yaml").exists():
        load_config(run_dir / "config.yaml")
    import imageio.v3 as iio
    for path in (run_dir / "frames").glob("frame_*.png"):
        if re.fullmatch(r"frame_\d{5}\.png", path.name):
            assert path.read_bytes().endswith(b"IEND\xaeB`\x82"), path  # complete PNG
            assert iio.imread(path).ndim == 3, path


def test_sigkill_never_leaves_truncated_files(tmp_path, reference):
    """SIGKILL at random moments (5 times; a checkpoint every row, frames on), each
    time continuing the same run with --resume; then resume to the end."""
    rng = rng_for("sigkill")
    out = tmp_path / "kill"
    args = [*BASE, "--set", "output.checkpoint_every=0.02"]
    kills = []
    for attempt in range(5):
        fresh = not checkpoint.listing(out / "checkpoints")
        cmd = ["run", *args, "--overwrite", "-o", str(out)] if fresh else \
              ["run", "--resume", str(out), "--quiet"]
        rows_before = n_rows(out) if out.exists() and not fresh else 0
        t0 = time.time()
        proc = start(*cmd)
        if rng.random() < 0.2:   # during the start-up
            time.sleep(rng.uniform(0.2, 1.0))
        else:                    # while writing: a few rows on, then a random moment
            target = rows_before + rng.randint(1, 3)
            while proc.poll() is None and n_rows(out) < target and time.time() - t0 < 120:
                time.sleep(0.005)
            time.sleep(rng.uniform(0.0, 0.1))
        if proc.poll() is None:
            proc.kill()
            kills.append(f"{time.time() - t0:.2f} s, row {n_rows(out)}")
        proc.communicate(timeout=120)
        check_run_folder(out)
    assert kills, "no run was killed"
    if checkpoint.listing(out / "checkpoints"):
        res = rti("run", "--resume", str(out), "--quiet")
    else:
        res = rti("run", *args, "--overwrite", "-o", str(out))
    assert res.returncode == 0, res.stderr
    check_run_folder(out)
    assert summary(out)["status"] == "completed"
    assert not [p.name for p in out.rglob("*") if p.name.startswith(output.TMP_PREFIX)
                or ".partial" in p.name]
    frames = sorted(p.name for p in (out / "frames").glob("frame_*.png")
                    if re.fullmatch(r"frame_\d{5}\.png", p.name))
    assert frames == [f"frame_{i:05d}.png" for i in range(N_ROWS)]
    assert (out / "video.mp4").stat().st_size > 0
    assert_same_result(out, reference)
    print(f"\nSIGKILL at {kills}: no truncated file, final result bit-identical")


# ------------------------------------------------------------------- divergence
def test_divergence_stops_with_exit_3_and_a_good_checkpoint(tmp_path):
    """dt_fixed = 0.5 t*, ~70 times the step the limits give here (force_coeff 0.03)."""
    out = tmp_path / "div"
    res = rti("run", *BASE, "--no-render", "-o", str(out), "--set", "time.t_end=3",
              "--set", "output.every=0.5", "--set", "output.checkpoint_every=0.5",
              "--set", "output.snapshot_times=null", "--set", "solver.dt_fixed=0.5")
    assert res.returncode == 3, res.stderr
    assert "Traceback" not in res.stderr
    s = summary(out)
    assert s["status"] == "diverged"
    m = re.search(r"at step (\d+), t\* = [0-9.]+; last good checkpoint (ckpt_\d+\.json)",
                  s["reason"])
    assert m, s["reason"]
    assert re.search(r"left the box|non-finite|max speed|PPE missed", s["reason"])
    step, name = int(m.group(1)), m.group(2)
    state = checkpoint.load(out / "checkpoints" / name)
    assert state["step"] < step
    for key in ("x", "v", "p"):
        assert np.all(np.isfinite(state[key])), key
    assert np.all((state["x"] >= 0) & (state["x"][:, :1] <= 1) & (state["x"][:, 1:] <= 2))
    rows = csv_rows(out / "diagnostics.csv")
    assert float(rows[-1][COLUMNS.index("steps")]) < step  # only good states in the table
    print(f"\ndiverged: {s['reason']}")


def test_output_failure_ends_the_run_as_failed_without_a_later_checkpoint(tmp_path,
                                                                          monkeypatch):
    """A write that fails on the output thread (here: the 3rd PNG frame, as on a full
    disk) stops the run with the error, status ``failed`` naming it, diagnostics.csv
    written, and no checkpoint newer than the lost frame."""
    from rti_taichi.io import output
    from rti_taichi.app.runner import Run
    from rti_taichi.io.runfolder import prepare_folder

    calls = []
    real = output.atomic_write_bytes

    def flaky(path, *a, **k):
        if path.name.startswith("frame_") and path.suffix == ".png":
            calls.append(path)
            if len(calls) == 3:
                raise OSError("No space left on device (simulated)")
        return real(path, *a, **k)

    monkeypatch.setattr(output, "atomic_write_bytes", flaky)
    overrides = BASE[2::2] + ["output.checkpoint_every=0.02", "output.progress=false"]
    cfg = load_config(overrides=overrides)
    out = tmp_path / "run"
    prepare_folder(out, overwrite=False, resume=False)
    with pytest.raises(OSError, match="simulated"):
        Run(cfg, out, log=lambda *a: None).execute()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "simulated" in summary["reason"]
    assert len(csv_rows(out / "diagnostics.csv")) >= 2
    lost = int(calls[2].name[6:11])                   # frame index of the lost PNG
    for _, ck in checkpoint.listing(out / "checkpoints"):
        assert checkpoint.load(ck)["frame_index"] <= lost
    assert not (out / "video.mp4").exists()
