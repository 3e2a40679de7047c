"""He, Chen & Zhang (1999) benchmark: configs/rti_he1999.yaml, periodic sides, the table.

Fast: the case file expresses the table's set-up in this code's keys; periodic sides work
(particles wrap, none leaves, the interface stays periodic) on a tiny run.
Slow: the full comparison, ``python -m pytest -m slow tests/test_he1999.py``: one run of
128 x 512 particles to t* = 4.99 (about 6 minutes on 2 cores), shared by three tests:
both tips to the table's end within the issue's tolerance, 0.02 of the table's height
(its domain is 1 m = 4 H tall, so 0.08 H); within the stricter 0.02 H up to t* = 1; and
to the end within 0.02 H (xfail, strict: the spike lags after t* = 3.25, by 0.064 H at
the end)."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rti_taichi.analysis import interface as itf
from rti_taichi.config import load_config
from rti_taichi.app.studies import HE_TOLERANCE, HE_TOLERANCE_STRICT, crossings_at_x
from rti_taichi.analysis.theory import atwood, load_he1999

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "configs" / "rti_he1999.yaml"
ENV = dict(os.environ, RTI_TAICHI_THREADS=os.environ.get("RTI_TAICHI_THREADS", "1"))


def rti(*args, timeout=1800):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV, cwd=ROOT)


def test_case_file_is_the_table_setup():
    cfg = load_config(CASE)
    c, d = cfg.case, cfg.derived()
    t_he, yb, ys = load_he1999()
    assert c.sides == "periodic" and c.height == 4 * c.width
    assert atwood(d.rho_heavy, d.rho_light) == pytest.approx(0.5)
    # Re = sqrt(g H^3) / nu = 256 with the same nu in both fluids
    nu_h, nu_l = d.mu_heavy / d.rho_heavy, d.mu_light / d.rho_light
    assert nu_h == pytest.approx(nu_l)
    assert math.sqrt(c.gravity * c.width ** 3) / nu_h == pytest.approx(256)
    assert d.sigma == 0
    assert c.interface.mean == 2.0 and c.interface.amplitude == 0.1
    assert c.interface.shape == "cos"
    assert cfg.time.t_end == pytest.approx(t_he[-1])
    assert max(cfg.snapshot_times()) == pytest.approx(t_he[-1])
    # the table's initial state, in units of H = 0.25 m: 2 +/- 0.1 (digitised: +/- 0.01)
    assert yb[0] / 0.25 == pytest.approx(2.1, abs=0.015)
    assert ys[0] / 0.25 == pytest.approx(1.9, abs=0.015)


def test_periodic_sides_tiny_run(tmp_path):
    """16 x 64 particles, an asymmetric (sin) interface so that the flow crosses x = 0."""
    out = tmp_path / "run"
    times = [round(0.1 * k, 1) for k in range(1, 16)]
    res = rti("run", str(CASE), "-o", str(out), "--no-render", "--quiet",
              "--set", "resolution.nx=16", "--set", "time.t_end=1.5",
              "--set", "case.interface.shape=sin",
              "--set", f"output.snapshot_times={json.dumps(times)}", timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    prev, wraps = None, 0
    for t in times:
        with np.load(out / "snapshots" / f"snapshot_t{t:g}.npz") as z:
            x, y = z["x"], z["y"]
        assert len(x) == 16 * 64                               # no particle lost
        assert (x >= 0).all() and (x < 1).all()                 # wrapped into [0, H)
        assert (y > 0).all() and (y < 4).all()
        if prev is not None:
            wraps += int((np.abs(x - prev) > 0.5).sum())        # crossed a periodic side
        prev = x
        lines = itf.read_interface_csv(out / f"interface_t{t:g}.csv")
        left, right = np.sort(crossings_at_x(lines, 0.0)), np.sort(crossings_at_x(lines, 1.0))
        assert len(left) >= 1 and np.allclose(left, right, atol=1e-9)
    assert wraps > 0


# The tolerance, "0.02 (in units of the table's height)": the table's y is in metres
# of its 1 m = 4 H tall domain, so 0.08 H; and the stricter reading 0.02 H.
TOL = HE_TOLERANCE
TOL_STRICT = HE_TOLERANCE_STRICT


@pytest.fixture(scope="module")
def he1999_study(tmp_path_factory):
    """One run at the config's resolution (nx = 128, 128 x 512 particles) to the table's
    last time, t* = 4.99; tips at every 0.25 t*: the spike = lowest crossing of the 0.5
    contour with x = H/2, the bubble = highest crossing with x = 0 (the table's
    definition), against the table interpolated there."""
    out = tmp_path_factory.mktemp("he1999") / "study"
    res = rti("study", "he1999", "--out", str(out), "--threads-per-run", "2", timeout=3600)
    assert res.returncode == 0, res.stdout + res.stderr
    num = json.loads((out / "study.json").read_text())
    assert num["members"][0]["t_star_end"] == pytest.approx(num["table_t_end"], abs=1e-6)
    assert num["t_compared"][-1] == pytest.approx(num["table_t_end"], abs=1e-6)
    return out, num


def _worst(num, key):
    rows = [r for r in num["rows"] if r[key] is not None]        # (null: t* = 0, no table)
    worst = max(rows, key=lambda r: r[key])
    return f"max {key} {worst[key]:.4f} H at t* = {worst['t_star']:g}"


def test_the_tolerance_is_the_tables_height():
    """0.02 of the table's domain height (4 H, from the case's aspect ratio and the table's
    initial interface at 2 H = 0.5 m), in units of H."""
    c = load_config(CASE).case
    _, yb, ys = load_he1999()
    assert (yb[0] + ys[0]) / 2 == pytest.approx(0.5, abs=0.005)     # 2 H, H = 0.25 m
    assert TOL == pytest.approx(0.02 * c.height / c.width) == pytest.approx(0.08)
    assert TOL_STRICT == pytest.approx(0.02)


@pytest.mark.slow
def test_he1999_tips_match_the_table(he1999_study):
    """Measured at nx = 128: spike 0.064 H, bubble 0.0095 H at most, against 0.08 H (96 x
    384: 0.056 / 0.018 H; at 128, cfl 0.2: 0.066 / 0.009, ppe_tol 1e-7: 0.061 / 0.014,
    shifting 0.05: 0.057 / 0.024 H)."""
    out, num = he1999_study
    msg = f"{_worst(num, 'd_spike')}, {_worst(num, 'd_bubble')}; see {out / 'report.md'}"
    assert num["max_d_spike"] <= TOL and num["max_d_bubble"] <= TOL, msg


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "known disagreement at nx = 128 (128 x 512) under the stricter reading 0.02 H: both "
    "tips follow the table within 0.02 H up to t* = 3.25, the bubble to the end (0.0095 H); "
    "the spike then lags, 0.064 H at t* = 4.99 (the table 0.256 H against our 0.320 H; "
    "96 x 384: 0.056 H). Lethe's VOF solution of the case shows the same growing spike gap (its "
    "example's documentation). strict: passing would flag the change."))
def test_he1999_tips_match_the_table_to_0p02_H(he1999_study):
    out, num = he1999_study
    msg = f"{_worst(num, 'd_spike')}, {_worst(num, 'd_bubble')}; see {out / 'report.md'}"
    assert num["max_d_spike"] <= TOL_STRICT and num["max_d_bubble"] <= TOL_STRICT, msg


@pytest.mark.slow
def test_he1999_early_growth_matches_the_table(he1999_study):
    """The stage that holds with margin under the stricter reading: the first unit of time
    (t* <= 1, growth before the roll-up), both tips within 0.02 H (measured at nx = 128:
    0.011 H spike at t* = 0.5, 0.006 H bubble at t* = 0.25).  At nx = 64 this fails (0.022 H
    spike at t* = 0.5), so it guards the resolution the config uses."""
    out, num = he1999_study
    early = [r for r in num["rows"] if 0 < r["t_star"] <= 1.0 + 1e-9]
    assert len(early) == 4
    worst = max(max(r["d_spike"], r["d_bubble"]) for r in early)
    assert worst <= TOL_STRICT, f"{worst:.4f} H; see {out / 'report.md'}"
