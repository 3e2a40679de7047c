"""He, Chen & Zhang (1999) benchmark: configs/rti_he1999.yaml, periodic sides, the table.

Fast: the case file expresses the table's set-up in this code's keys; periodic sides work
(particles wrap, none leaves, the interface stays periodic) on a tiny run.
Slow: the full comparison, ``python -m pytest -m slow tests/test_he1999.py``: one run of
128 x 512 particles to t* = 4.99 (about 6 minutes on 2 cores), shared by three tests:
both tips to the table's end within the issue's tolerance, 0.02 of the table's height
(its domain is 1 m = 4 H tall, so 0.08 H); within the stricter 0.02 H up to t* = 1; and
to the end within 0.02 H of the grid solver Gerris on the same case (the table's late
spike is 0.064 H below both solvers: reported, not asserted)."""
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
from rti_taichi.analysis.theory import atwood, load_he1999, load_he1999_gerris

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
    """Measured at nx = 128: spike 0.064 H, bubble 0.012 H at most (0.0095 before the wall
    condition of 2026-12-22), against 0.08 H (96 x
    384: 0.056 / 0.018 H; at 128, cfl 0.2: 0.066 / 0.009, ppe_tol 1e-7: 0.061 / 0.014,
    shifting 0.05: 0.057 / 0.024 H)."""
    out, num = he1999_study
    msg = f"{_worst(num, 'd_spike')}, {_worst(num, 'd_bubble')}; see {out / 'report.md'}"
    assert num["max_d_spike"] <= TOL and num["max_d_bubble"] <= TOL, msg


@pytest.mark.slow
def test_he1999_tips_match_the_grid_solver(he1999_study):
    """The independent judge (issue 19): the same case in the grid VOF solver Gerris at
    128 cells per H (rti_taichi/analysis/data/he1999_gerris.csv, from ``rti-taichi peer
    gerris``), tips measured the table's way, at every 0.25 t* to the end.  Bound: the
    larger of 0.02 H and Gerris' own change from 64 to 128 cells per H (0.0107 H): 0.02 H.
    Measured with nx = 128: spike 0.0098 H (t* = 3.25), bubble 0.012 H (t* = 4.99); before
    the wall condition of 2026-12-22, 0.015 and 0.018 H.

    The table is reported, not asserted, under the stricter 0.02 H: both solvers put the
    late spike above it by about the same amount (ours 0.064 H, Gerris 0.064 H at
    t* = 4.99), so the table, not the SPH solution, is the outlier there."""
    out, num = he1999_study
    g = load_he1999_gerris()
    level_change = max(np.abs(g["y_spike_L6"] - g["y_spike_L7"]).max(),
                       np.abs(g["y_bubble_L6"] - g["y_bubble_L7"]).max())
    bound = max(TOL_STRICT, level_change)
    ours = {round(r["t_star"], 5): r for r in num["rows"]}
    worst_s = worst_b = (0.0, None)
    for k, t in enumerate(g["t_star"]):
        r = ours.get(round(float(t), 5))
        assert r is not None, f"no tips of ours at t* = {t:g}"
        ds, db = abs(r["y_spike"] - g["y_spike_L7"][k]), abs(r["y_bubble"] - g["y_bubble_L7"][k])
        worst_s, worst_b = max(worst_s, (ds, t)), max(worst_b, (db, t))
    table = f"against the table: {_worst(num, 'd_spike')}, {_worst(num, 'd_bubble')}"
    print(f"\nagainst Gerris L7: spike {worst_s[0]:.4f} H (t* = {worst_s[1]:g}), bubble "
          f"{worst_b[0]:.4f} H (t* = {worst_b[1]:g}), bound {bound:.4f} H; {table}")
    assert worst_s[0] <= bound and worst_b[0] <= bound, f"see {out / 'report.md'}"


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
