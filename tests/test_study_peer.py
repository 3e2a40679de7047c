"""``study he1999 | convergence --peer gerris / --peer-dir``: the grid solution in the
studies' tables and figures (rti_taichi/app/studies/peer.py).

The peer folders are synthetic (written here: config.yaml, diagnostics.csv,
interface_t<T>.csv, summary.json of known shapes), so Gerris is never run and need not
be installed; the members are tiny (16 x 64 / 16 x 32 and 20 x 40 particles, one Taichi
thread), as in tests/test_studies.py."""
import csv
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from rti_taichi.analysis.interface import to_csv_text
from rti_taichi.config import load_config, packaged

ENV = dict(os.environ, RTI_TAICHI_THREADS="1")
HE_SNAPS = (0.0, 0.25, 0.5)


def rti(*args, env=ENV, timeout=600):
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def no_gerris_env(tmp_path):
    """The environment with a PATH on which there is no gerris2D."""
    empty = tmp_path / "empty-bin"
    empty.mkdir(exist_ok=True)
    return dict(ENV, PATH=str(empty))


def write_peer(folder, cfg, diag, interfaces, level=5, status="completed"):
    """A peer folder as rti-taichi peer gerris writes it: diag rows (t, spike, bubble),
    interfaces {t: [polyline (n, 2)]}."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(cfg.to_yaml())
    (folder / "diagnostics.csv").write_text(
        "t_star,y_spike,y_bubble,cells\n" + "".join(f"{t!r},{s!r},{b!r},100\n"
                                                    for t, s, b in diag))
    for t, lines in interfaces.items():
        (folder / f"interface_t{t:g}.csv").write_text(to_csv_text(lines))
    (folder / "summary.json").write_text(json.dumps(
        {"solver": "gerris", "status": status, "level": level}))
    return folder


def read_rows(path):
    with open(path) as f:
        return [{k: float(v) if k not in ("member", "pair") else v for k, v in r.items()}
                for r in csv.DictReader(f)]


def amp(t):
    return 0.1 + 0.2 * t        # the synthetic He interface: y = 2 + amp(t) cos(2 pi x)


def he_interface(t):
    """y = 2 + a cos(2 pi x) on x = 0, 0.05, ..., 1 (vertices on x = 0 and x = 0.5: the
    crossings are exact), and at t = 0.5 a drop around (0.5, 1.5): the lowest crossing of
    x = 0.5 is then 1.45, below the interface's 2 - a."""
    x = np.linspace(0.0, 1.0, 21)
    lines = [np.column_stack([x, 2.0 + amp(t) * np.cos(2 * np.pi * x)])]
    if t == 0.5:
        th = np.linspace(0.0, 2 * np.pi, 33)
        lines.append(np.column_stack([0.5 + 0.05 * np.sin(th), 1.5 + 0.05 * np.cos(th)]))
    return lines


def test_he1999_peer_dir(tmp_path):
    cfg = load_config(packaged.path("rti_he1999.yaml"),
                      overrides=["time.t_end=0.5", f"output.snapshot_times={list(HE_SNAPS)}"])
    peer = write_peer(tmp_path / "gerris", cfg, [(0.0, 1.9, 2.1), (0.5, 1.8, 2.2)],
                      {t: he_interface(t) for t in HE_SNAPS})
    out = tmp_path / "he"
    res = rti("study", "he1999", "--nx", "16", "--t-end", "0.5", "--out", str(out),
              "--peer-dir", str(peer))
    assert res.returncode == 0, res.stdout + res.stderr
    rows = read_rows(out / "tips.csv")
    assert [r["t_star"] for r in rows] == list(HE_SNAPS)
    expected_spike = [2 - amp(0.0), 2 - amp(0.25), 1.45]       # the table's way: the drop
    assert [r["gerris_y_spike"] for r in rows] == pytest.approx(expected_spike, abs=1e-7)
    assert [r["gerris_y_bubble"] for r in rows] == pytest.approx(
        [2 + amp(t) for t in HE_SNAPS], abs=1e-7)
    for r in rows:
        for tip in ("spike", "bubble"):
            assert r[f"dg_{tip}"] == pytest.approx(abs(r[f"y_{tip}"] - r[f"gerris_y_{tip}"]))
            he = r[f"he_y_{tip}"]
            assert math.isnan(he) or r[f"he_dg_{tip}"] == pytest.approx(
                abs(he - r[f"gerris_y_{tip}"]))
    num = json.loads((out / "study.json").read_text())
    p = num["peer"]
    assert p["level"] == 5 and p["status"] == "completed" and p["folder"] == str(peer)
    both = [r for r in rows if math.isfinite(r["dg_spike"]) and math.isfinite(r["dg_bubble"])]
    assert p["max_d_spike"] == pytest.approx(max(r["dg_spike"] for r in both))
    assert p["max_d_bubble"] == pytest.approx(max(r["dg_bubble"] for r in both))
    table = [r for r in rows if math.isfinite(r["he_dg_spike"] + r["he_dg_bubble"])]
    assert table, "the He table covers some of t* = 0, 0.25, 0.5"
    assert p["table_max_d_spike"] == pytest.approx(max(r["he_dg_spike"] for r in table))
    assert p["table_max_d_bubble"] == pytest.approx(max(r["he_dg_bubble"] for r in table))
    assert num["resolutions"][0]["max_d_spike_gerris"] == p["max_d_spike"]
    report = (out / "report.md").read_text()
    assert "| Gerris spike | from Gerris |" in report and "Gerris level 5" in report
    assert f"{p['max_d_spike']:.3g} H (spike)" in report
    assert (out / "he1999.png").is_file()


def conv_peer(folder, cfg):
    """Tips linear in t (so known at any report time) and a flat interface at t* = 0.3."""
    diag = [(t, 0.9 - 0.1 * t, 1.1 + 0.2 * t) for t in (0.0, 0.1, 0.2, 0.3, 0.4)]
    return write_peer(folder, cfg, diag, {0.3: [np.array([[0.0, 1.0], [1.0, 1.0]])]})


def test_convergence_peer_dir_then_skipped_when_complete(tmp_path):
    cfg = load_config(overrides=["case.layout=columns", "time.t_end=0.3"])
    peer = conv_peer(tmp_path / "gerris", cfg)
    out = tmp_path / "conv"
    args = ("study", "convergence", "--resolutions", "16,20", "--t-end", "0.3", "--times",
            "0.15,0.3", "--out", str(out))
    res = rti(*args, "--peer-dir", str(peer))
    assert res.returncode == 0, res.stdout + res.stderr
    rows = read_rows(out / "tips.csv")
    assert [(r["nx"], r["t_star"]) for r in rows] == [(16, 0.15), (16, 0.3), (20, 0.15),
                                                      (20, 0.3)]
    gerris = {0.15: (0.885, 1.13), 0.3: (0.87, 1.16)}      # the lines at the report times
    for r in rows:
        assert (r["gerris_y_spike"], r["gerris_y_bubble"]) == pytest.approx(gerris[r["t_star"]])
        assert r["dg_spike_interface"] == pytest.approx(
            abs(r["y_spike_interface"] - r["gerris_y_spike"]))
        assert r["dg_bubble_interface"] == pytest.approx(
            abs(r["y_bubble_interface"] - r["gerris_y_bubble"]))
    p = json.loads((out / "study.json").read_text())["peer"]
    assert p["level"] == 5 and p["max_over_t"] == 0.3
    assert [v for t in p["tips"] for v in (t["t_star"], t["y_spike"], t["y_bubble"])] == \
        pytest.approx([0.15, 0.885, 1.13, 0.3, 0.87, 1.16])
    for dev in p["deviation"]:
        mine = [r for r in rows if r["nx"] == dev["nx"]]
        assert dev["max_d_spike"] == pytest.approx(max(r["dg_spike_interface"] for r in mine))
        assert dev["max_d_bubble"] == pytest.approx(max(r["dg_bubble_interface"] for r in mine))
        assert dev["max_d"] == max(dev["max_d_spike"], dev["max_d_bubble"])
    report = (out / "report.md").read_text()
    assert "## Against the grid solution (Gerris level 5)" in report
    assert "| Gerris spike | Gerris bubble |" in report

    # --peer gerris with a complete peer_gerris_L5 of the study's case in the study
    # folder: used as it is, Gerris is not needed (none on PATH)
    base = load_config(out / "base.yaml")
    shutil.copytree(peer, out / "peer_gerris_L5")
    (out / "peer_gerris_L5" / "config.yaml").write_text(base.to_yaml())
    env = no_gerris_env(tmp_path)
    again = rti(*args, "--peer", "gerris", "--peer-level", "5", env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "2 already complete, 0 to run" in again.stdout
    assert "complete (level 5), not re-run" in again.stdout
    p2 = json.loads((out / "study.json").read_text())["peer"]
    assert p2["folder"] == str(out / "peer_gerris_L5") and p2["deviation"] == p["deviation"]
    dry = rti(*args, "--peer", "gerris", "--peer-level", "5", "--dry-run", env=env)
    assert dry.returncode == 0 and "peer_gerris_L5" in dry.stdout and " done " in dry.stdout

    # ... but a peer folder of another case is never replaced: one line, nothing runs
    (out / "peer_gerris_L5" / "config.yaml").write_text(
        load_config(out / "base.yaml", overrides=["case.density_ratio=3"]).to_yaml())
    bad = rti(*args, "--peer", "gerris", "--peer-level", "5", "--dry-run", env=env)
    assert bad.returncode == 2 and "another case" in bad.stderr and "density_ratio" in bad.stderr
    assert bad.stderr.strip().count("\n") == 0


def test_peer_errors_are_one_line_before_any_member(tmp_path, monkeypatch, capsys):
    from rti_taichi.app.cli import main

    monkeypatch.setenv("PATH", str(no_gerris_env(tmp_path)["PATH"]))
    cases = {("--peer", "gerris"): "gerris2D not found",
             ("--peer-dir", str(tmp_path / "nothing")): "not found",
             ("--peer-level", "6"): "needs --peer gerris",
             ("--peer-dir", str(tmp_path), "--peer-level", "6"): "not both",
             ("--peer", "gerris", "--peer-level", "1"): "--level"}
    for study in ("he1999", "convergence"):
        for extra, why in cases.items():
            out = tmp_path / f"{study}-out"
            code = main(["study", study, "--t-end", "0.3", "--out", str(out), *extra])
            err = capsys.readouterr().err
            assert code == 2, (study, extra, err)
            assert err.strip().count("\n") == 0 and why in err, (study, extra, err)
            assert not out.exists()          # no member ran (nor anything was written)
