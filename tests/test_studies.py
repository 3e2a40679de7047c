"""Validation studies (rti_taichi/app/studies/): orchestration on tiny configurations.

Each study runs 16 x 32 (or 20 x 40) particles to t* = 0.3 with one Taichi thread per
member: a few seconds per member, mostly Taichi start-up."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from rti_taichi.analysis import interface as itf
from rti_taichi.app.studies import MemberData, observed_order, stage_times, whole_times

ENV = dict(os.environ, RTI_TAICHI_THREADS="1")


def rti(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV)


def study_json(folder):
    return json.loads((folder / "study.json").read_text())


def test_convergence_tiny(tmp_path):
    out = tmp_path / "conv"
    res = rti("study", "convergence", "--resolutions", "20,16", "--t-end", "0.3",
              "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    for f in ("report.md", "interfaces.png", "tips.png", "tips.csv", "differences.csv",
              "study.json", "sweep.csv"):
        assert (out / f).is_file(), f
    for m in ("nx=16", "nx=20"):
        # the runner writes the interface at every snapshot time
        lines = itf.read_interface_csv(out / m / "interface_t0.3.csv")
        assert len(lines) >= 1
        ys, yb = itf.tips(lines)
        assert 0.75 < ys < 0.9 and 1.1 < yb < 1.25
    num = study_json(out)
    assert num["resolutions"] == [16, 20] and num["times"] == [0.3]
    assert num["claim"]["measure"].startswith("interface")
    assert all(math.isfinite(v) for v in num["claim"]["max_difference_per_pair"])
    # every t_star of the per-time rows is a number; the maxima are apart, per pair
    assert [r["t_star"] for r in num["differences"]] == [0.3]
    (mx,) = num["max_differences"]
    assert mx["pair"] == "16->20" and mx["max_over_t"] == 0.3
    assert mx["d_y_spike_interface"] == num["differences"][0]["d_y_spike_interface"]
    report = (out / "report.md").read_text()
    assert "![interfaces](interfaces.png)" in report and "uses the interface tips" in report
    assert "| 16->20 |" in report
    # a re-run skips the completed members and rewrites the report
    again = rti("study", "convergence", "--resolutions", "16,20", "--t-end", "0.3",
                "--out", str(out))
    assert again.returncode == 0
    assert "2 already complete, 0 to run" in again.stdout
    # re-run with another option: the members are refused (conflict), and their old
    # runs' tips are not this configuration's (before: reported under the new one)
    other = rti("study", "convergence", "--resolutions", "16,20", "--t-end", "0.3",
                "--out", str(out), "--set", "solver.cfl=0.5")
    assert other.returncode == 1
    num = study_json(out)
    assert num["claim"]["max_difference_per_pair"] == [None]
    assert num["claim"]["decreasing"] is None
    assert all(v is None for r in num["tips"] for k, v in r.items()
               if k.startswith("y_")), num["tips"]
    report = (out / "report.md").read_text()
    assert "nothing is said about the trend" in report and "decreases" not in report


def test_density_ratio_tiny(tmp_path):
    out = tmp_path / "dr"
    res = rti("study", "density-ratio", "--ratios", "2,5", "--nx", "16", "--t-end", "0.3",
              "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    for f in ("report.md", "stages.png", "growth.png", "spike_pressure.png", "results.csv"):
        assert (out / f).is_file(), f
    rows = study_json(out)["results"]
    assert [r["density_ratio"] for r in rows] == [2.0, 5.0]
    for r in rows:
        assert math.isfinite(r["n_star_measured"]) and r["n_star_viscous"] > 0
        assert len(r["stage_times"]) == 3 and r["stage_times"][-1] == pytest.approx(0.3)
        assert r["p_tip"] > 0 and r["p_source"]
    assert rows[1]["n_star_viscous"] > rows[0]["n_star_viscous"]
    assert rows[1]["p_tip"] > rows[0]["p_tip"]
    report = (out / "report.md").read_text()
    assert "configs/rti_bo100_r5.yaml" in report and "![stages](stages.png)" in report


def test_bond_tiny(tmp_path):
    out = tmp_path / "bond"
    res = rti("study", "bond", "--bonds", "20,inf", "--nx", "16", "--t-end", "0.3",
              "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    for f in ("report.md", "amplitude.png", "growth_vs_bond.png", "results.csv"):
        assert (out / f).is_file(), f
    num = study_json(out)
    assert num["critical_bond"] == pytest.approx((2 * math.pi) ** 2)
    by = {r["member"]: r for r in num["results"]}
    assert set(by) == {"bond=20", "bond=inf"}
    assert by["bond=20"]["n_star_viscous"] == 0.0 and not by["bond=20"]["unstable_in_theory"]
    assert by["bond=inf"]["n_star_viscous"] > 1.0
    assert by["bond=inf"]["n_star_measured"] > 5 * abs(by["bond=20"]["n_star_measured"])
    cfg = (out / "bond=inf" / "config.yaml").read_text()
    assert "bond: null" in cfg


def test_he1999_resolutions_tiny(tmp_path):
    """--resolutions: one member per nx, each against the table, the finest gives the
    verdict, the report compares them with each other."""
    out = tmp_path / "he"
    res = rti("study", "he1999", "--resolutions", "20,16", "--t-end", "0.5",
              "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    num = study_json(out)
    assert [r["nx"] for r in num["resolutions"]] == [16, 20]
    assert all(math.isfinite(r["max_d_spike"]) for r in num["resolutions"])
    assert num["max_d_spike"] == num["resolutions"][-1]["max_d_spike"]
    rows = (out / "tips_by_resolution.csv").read_text().splitlines()
    assert rows[0].startswith("nx,t_star") and {ln.split(",")[0] for ln in rows[1:]} == {"16", "20"}
    report = (out / "report.md").read_text()
    assert "## Resolution" in report and "16 -> 20:" in report and "He et al." in report
    both = rti("study", "he1999", "--resolutions", "16,20", "--nx", "16", "--out",
               str(tmp_path / "x"), "--dry-run")
    assert both.returncode == 2 and "not both" in both.stderr


def test_user_errors_are_one_line(tmp_path):
    for args in (["convergence", "--resolutions", "16"],
                 ["bond", "--bonds", "20,abc"],
                 ["bond", "--amplitude", "-1"],
                 ["density-ratio", "--ratios", "0.5"],
                 ["convergence", "--set", "case.densty_ratio=2"]):
        res = rti("study", *args, "--out", str(tmp_path / "x"), "--dry-run")
        assert res.returncode == 2, (args, res.stderr)
        assert res.stderr.strip().count("\n") == 0 and "error" in res.stderr
    assert not (tmp_path / "x").exists()


def test_a_set_of_a_key_the_study_sets_is_refused(tmp_path):
    """--set of a key that the study sets for its members (or through one of its own
    options) was overridden without a word; it is refused, naming the option."""
    for args, option in ((["he1999", "--nx", "16", "--set", "resolution.nx=24"], "--nx"),
                         (["density-ratio", "--ratios", "2", "--set",
                           "case.density_ratio=7"], "--ratios"),
                         (["bond", "--set", "case.bond=3"], "--bonds"),
                         (["bond", "--set", "case={bond: 5}"], "--bonds"),
                         (["bond", "--amplitude", "0.01", "--set",
                           "case.interface.amplitude=0.02"], "--amplitude"),
                         (["convergence", "--set", "resolution.nx=30"], "--resolutions")):
        res = rti("study", *args, "--out", str(tmp_path / "x"), "--dry-run")
        assert res.returncode == 2, (args, res.stderr)
        assert "the study sets" in res.stderr and f"({option})" in res.stderr, res.stderr
    assert not (tmp_path / "x").exists()
    # a key the study leaves alone is still a --set of every member
    res = rti("study", "he1999", "--set", "resolution.nx=24", "--out", str(tmp_path / "y"),
              "--dry-run")
    assert res.returncode == 0 and "nx=24" in res.stdout, res.stdout + res.stderr


def test_dry_run_lists_members(tmp_path):
    res = rti("study", "bond", "--out", str(tmp_path / "b"), "--dry-run")
    assert res.returncode == 0
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("[Taichi]")]
    assert [ln.split()[0] for ln in lines[:5]] == \
        ["bond=20", "bond=50", "bond=100", "bond=500", "bond=inf"]
    assert all(ln.split()[1] == "fresh" for ln in lines[:5])
    res = rti("study", "he1999", "--out", str(tmp_path / "h"), "--dry-run")
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("[Taichi]")]
    assert res.returncode == 0 and lines[0].startswith("nx=128")


def test_stage_rule_and_helpers():
    from rti_taichi.config import load_config

    cfg = load_config(data={"case": {"interface": {"mean": 1.0, "amplitude": 0.05,
                                                   "shape": "cos"}}})
    t = np.round(np.arange(0, 4.01, 0.05), 2)
    a = 0.05 * np.cosh(1.2 * t)
    ys = 0.95 - 0.05 * (np.cosh(1.2 * t) - 1)
    rows = [{"t_star": ti, "mode_amplitude": ai, "y_spike": yi} for ti, ai, yi in zip(t, a, ys)]
    md = MemberData("m", None, cfg, rows, {}, 0.0)
    (l1, t1, _), (l2, t2, _), (l3, t3, _) = stage_times(md)
    assert t1 == t[np.argmax(a >= 0.1)] and t2 == t[np.argmax(ys <= 0.5)] and t3 == 4.0
    assert t1 < t2 < t3
    short = MemberData("m", None, cfg, rows[:5], {}, 0.0)
    assert [round(s[1], 6) for s in stage_times(short)] == [round(0.2 / 3, 6),
                                                              round(0.4 / 3, 6), 0.2]
    assert whole_times(5.0) == [1, 2, 3, 4, 5] and whole_times(0.3) == [0.3]
    assert whole_times(2.5) == [1, 2, 2.5]
    # observed order: differences of a second-order quantity y = 1 + h^2
    h = [1 / 60, 1 / 100, 1 / 200]
    y = [1 + hh ** 2 for hh in h]
    assert observed_order([abs(y[1] - y[0]), abs(y[2] - y[1])], h) == pytest.approx(2.0, rel=1e-6)


def test_dry_run_refuses_what_the_run_refuses(tmp_path):
    """A folder that is not a study's: the dry run said 'fresh' for every member, the
    run then refused the folder."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    res = rti("study", "convergence", "--resolutions", "16,20", "--out", str(mine), "--dry-run")
    assert res.returncode == 2 and "was not created by an rti-taichi study" in res.stderr
    empty = tmp_path / "new"
    res = rti("study", "convergence", "--resolutions", "16,20", "--out", str(empty), "--dry-run")
    assert res.returncode == 0 and not empty.exists()        # a dry run creates nothing
