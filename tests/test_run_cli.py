"""End-to-end runs through the command line."""
import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rti_taichi.isph.diagnostics import COLUMNS


def rti(*args, cwd=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def test_small_run_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    res = rti("run", "--no-render", "--quiet", "-o", str(out), "--set", "resolution.nx=20",
              "--set", "time.t_end=0.3", "--set", "output.every=0.1",
              "--set", "output.snapshot_times=[0.2]")
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(open(out / "diagnostics.csv")))
    assert [float(r["t_star"]) for r in rows] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert set(COLUMNS) <= set(rows[0])
    snap = np.load(out / "snapshots" / "snapshot_t0.2.npz")
    assert set(["t_star", "x", "y", "vx", "vy", "p", "phase"]) <= set(snap.files)
    assert abs(float(snap["t_star"]) - 0.2) < 1e-9 and len(snap["x"]) == 20 * 40
    summary = json.load(open(out / "summary.json"))
    for key in ("n_particles", "steps", "wall_s", "particle_steps_per_s", "t_star_end", "status"):
        assert key in summary
    assert summary["status"] == "completed" and summary["n_particles"] == 800
    assert "resolution:" in (out / "config.yaml").read_text()


def test_dry_run_prints_derived_quantities(tmp_path):
    res = rti("run", "--dry-run", "-o", str(tmp_path / "x"))
    assert res.returncode == 0
    assert "particles      7200 (60 x 120)" in res.stdout
    assert "limited by" in res.stdout
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_default_benchmark_run(tmp_path):
    """The default case (60x120, Re 420, ratio 1.8) to t* = 5: the known mushroom shape."""
    out = tmp_path / "default"
    res = rti("run", "--quiet", "-o", str(out), timeout=3600)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(open(out / "diagnostics.csv")))
    assert len(rows) == 101 and abs(float(rows[-1]["t_star"]) - 5.0) < 1e-9
    last = rows[-1]
    print(f"\nt* = 5: y_spike {float(last['y_spike']):.3f}, y_bubble {float(last['y_bubble']):.3f}")
    assert float(last["y_spike"]) < 0.4 and float(last["y_bubble"]) > 1.6
    snap = np.load(out / "snapshots" / "snapshot_t5.npz")
    assert np.all((snap["x"] >= 0) & (snap["x"] <= 1) & (snap["y"] >= 0) & (snap["y"] <= 2))
    summary = json.load(open(out / "summary.json"))
    print(f"wall {summary['wall_s']} s, {summary['steps']} steps, "
          f"{summary['particle_steps_per_s']} particle-steps/s")


def test_progress_of_a_real_run_fits_80_columns_and_ends_at_100(tmp_path):
    """Not a terminal (captured): a line every 10 %, each within 80 columns, then the last
    state at 100 % and 'done'.  (The terminal case: test_cli_basics, with tmux.)"""
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--no-render",
                          "-o", str(tmp_path / "run"), "--set", "resolution.nx=16",
                          "--set", "time.t_end=0.3"], capture_output=True, text=True,
                         timeout=300, env=dict(os.environ, COLUMNS="80"))
    assert res.returncode == 0, res.stderr
    bars = [ln for ln in res.stderr.splitlines() if ln.startswith("t* ")]
    assert len(bars) >= 3 and "\r" not in res.stderr, res.stderr
    assert all(len(ln) < 80 for ln in bars), bars
    assert "100.0%" in bars[-2] and "100.0% done in" in bars[-1], bars
