"""``rti-taichi peer gerris`` and ``rti-taichi compare`` (issue 19).

Without Gerris: the generated input follows the configuration (density ratio, Bond
number, walls or periodic sides, length scaling), what cannot be expressed is refused in
one line, the 0.5 level of a synthetic Gerris field is interpolated, and compare's tip
differences and area are those of two synthetic folders.  With gerris2D installed: a
short real run (the benchmark at level 5 to t* = 0.3) and a Ctrl-C in the middle of one.
"""
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import rti_taichi
from rti_taichi.analysis.interface import read_interface_csv, write_interface_csv
from rti_taichi.app import cli, compare, peer
from rti_taichi.config import load_config
from rti_taichi.io import output
from rti_taichi.io.runfolder import read_marker, write_marker

HAVE_GERRIS = shutil.which("gerris2D") is not None
needs_gerris = pytest.mark.skipif(not HAVE_GERRIS, reason="gerris2D not installed "
                                  "(apt-get install -y gerris openmpi-bin)")
PACKAGE_PARENT = str(Path(rti_taichi.__file__).resolve().parents[1])


def case(name="benchmark", *overrides):
    return load_config(cli.case_file(name), list(overrides))


def numbers(text, pattern):
    """The floats of the first match of ``pattern`` (a regex with groups) in ``text``."""
    m = re.search(pattern, text)
    assert m, f"no {pattern!r} in the input"
    return [float(g) for g in m.groups()]


FLOAT = r"([-+0-9.eE]+)"


# ================================================================ the input
def test_input_follows_density_ratio_and_bond_number():
    """Acceptance 3: change the density ratio and the Bond number, the Gerris file's
    densities, viscosities and tension follow (values from the definitions: Re =
    rho_h sqrt(g H^3)/mu_h, mu_h/mu_l = 1.8, Bo = (rho_h - rho_l) g H^2 / sigma)."""
    base = peer.gfs_text(case(), 6)
    assert "SourceTension" not in base and "VariableCurvature" not in base
    assert numbers(base, r"alpha = 1\./\(T1\*" + FLOAT + r" \+ \(1\. - T1\)\*" + FLOAT) \
        == [1.8, 1.0]
    for ratio, bond in ((3.0, 100.0), (7.0, 25.0)):
        text = peer.gfs_text(case("benchmark", f"case.density_ratio={ratio}",
                                  f"case.bond={bond}"), 6)
        rho_h, rho_l = numbers(text, r"alpha = 1\./\(T1\*" + FLOAT + r" \+ \(1\. - T1\)\*"
                               + FLOAT)
        mu_h, mu_l = numbers(text, r"SourceViscosity \(T1\*" + FLOAT + r" \+ \(1\. - T1\)\*"
                             + FLOAT)
        (sigma,) = numbers(text, r"SourceTension T " + FLOAT + " K")
        assert "VariableCurvature K T" in text
        assert (rho_h, rho_l) == (ratio, 1.0)
        assert mu_h == pytest.approx(ratio / 420.0, rel=1e-12)
        assert mu_l == pytest.approx(ratio / 420.0 / 1.8, rel=1e-12)
        assert sigma == pytest.approx((ratio - 1.0) / bond, rel=1e-12)
        assert numbers(text, r"Source V " + FLOAT) == [-1.0]


def test_input_walls_and_periodic_sides():
    walls = peer.gfs_text(case(), 6)
    assert walls.count("left = Boundary { BcDirichlet V 0 }") == 2       # both boxes
    assert walls.count("right = Boundary { BcDirichlet V 0 }") == 2
    assert walls.count("bottom = Boundary { BcDirichlet U 0 }") == 1
    assert walls.count("top = Boundary { BcDirichlet U 0 }") == 1
    assert walls.strip().endswith("1 2 top") and "right\n" not in walls
    assert re.search(r"^2 1 GfsSimulation", walls, re.M)
    assert "sin(2.*M_PI*1.0*(x + 0.5))" in walls and "(1.0 - 0.15*sin" in walls
    # the time step: 0.64 finest cells per sqrt(g W), or solver.dt_max if smaller
    assert "Time { end = 5.0 dtmax = 0.01 }" in walls
    assert "dtmax = 0.005 }" in peer.gfs_text(case(), 7)
    assert "dtmax = 0.002 }" in peer.gfs_text(case("benchmark", "solver.dt_max=0.002"), 6)

    he = peer.gfs_text(case("he1999"), 7)
    assert "BcDirichlet V" not in he                    # no side walls
    edges = he.strip().splitlines()[-7:]
    assert sorted(edges) == sorted(["1 1 right", "2 2 right", "3 3 right", "4 4 right",
                                    "1 2 top", "2 3 top", "3 4 top"])
    assert re.search(r"^4 7 GfsSimulation", he, re.M)
    assert "(2.0 + 0.1*cos(2.*M_PI*1.0*(x + 0.5)))" in he
    assert "maxlevel = 7 minlevel = 5" in he and "Time { end = 4.98978 dtmax = 0.005 }" in he
    # t_end is off the 0.05 grid: its own output event
    assert "OutputSimulation { start = 4.98978 }" in he


def test_input_is_dimensionless():
    """The same Re, ratio and Bo in a box twice as large: the same Gerris problem."""
    def body(text):
        """(the text with its numbers blanked, the numbers): comments left out."""
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("#"))
        num = r"(?<![\w.])\d+\.\d*(?:e[-+]?\d+)?"
        return re.sub(num, "N", text), [float(v) for v in re.findall(num, text)]
    small = case("benchmark", "case.bond=50")
    big = case("benchmark", "case.bond=50", "case.width=2.0", "case.height=4.0",
               "case.interface.mean=2.0", "case.interface.amplitude=0.3")
    (ts, vs), (tb, vb) = body(peer.gfs_text(small, 6)), body(peer.gfs_text(big, 6))
    assert ts == tb and "SourceTension T N K" in ts
    assert vs == pytest.approx(vb, rel=1e-12)
    wide = case("benchmark", "case.width=2.0", "case.height=1.0", "case.interface.mean=0.5",
                "case.interface.amplitude=0.1", "case.interface.mode=2")
    text = peer.gfs_text(wide, 6)
    assert re.search(r"^2 1 GfsSimulation", text, re.M) and text.strip().endswith("1 2 right")
    assert "(0.5 - 0.1*sin(2.*M_PI*1.0*(x + 0.5)))" in text   # 2 modes over 2 boxes


def test_layout_is_an_sph_detail_and_droplet_translates():
    assert peer.gfs_text(case("benchmark", "case.layout=columns"), 6) \
        == peer.gfs_text(case(), 6)
    drop = peer.gfs_text(case("benchmark", "case.kind=droplet"), 6)
    assert "SourceTension T 1.0 K" in drop and "Source V" not in drop
    assert "Time { end = 1.0 }" in drop          # g = 0: Gerris' own limits only
    assert "0.25 - sqrt(((x + 0.5) - 0.5)" in drop


def test_default_levels():
    assert peer.default_level(case()) == 6                  # 60 across -> 64 cells
    assert peer.default_level(case("he1999")) == 7          # 128 -> 128
    assert peer.default_min_level(6) == 5 and peer.default_min_level(7) == 5
    assert peer.default_min_level(4) == 3


def test_refusals_one_line(capsys):
    for argv in (["--set", "case.height=2.5", "--set", "resolution.nx=10"],
                 ["--level", "2"], ["--level", "6", "--min-level", "7"]):
        assert cli.main(["peer", "gerris", "benchmark", "--dry-run", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("rti-taichi: error:"), err
    assert cli.main(["peer", "gerris", "benchmark", "--dry-run"]) == 0
    assert capsys.readouterr().out.startswith("# Gerris 2D input")


def test_missing_gerris_is_one_line(tmp_path, capsys):
    out = tmp_path / "g"
    code = cli.main(["peer", "gerris", "benchmark", "-o", str(out),
                     "--executable", str(tmp_path / "no-gerris2D")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "apt-get install -y gerris openmpi-bin" in err[0]
    assert not out.exists()


# ============================================================ reading Gerris
def synthetic_field(y0, level=5, coarse=3, band=0.2):
    """A Gerris text output of the 1 x 2 box (centres in box coordinates, %g as Gerris
    prints them): level-``level`` cells in the rows of coarse cells within ``band`` of
    the flat interface y = y0, level ``coarse`` elsewhere; T the exact heavy fraction
    (heavy above)."""
    m, n = 2 ** coarse, 2 ** level
    b = n // m
    cells = []                                   # (x, y, h, level) of every leaf
    for jc in range(2 * m):                      # (coarse rows: a short loop)
        ylo, yhi = jc / m, (jc + 1) / m
        if yhi < y0 - band or ylo > y0 + band:
            xs, ys, h, lev = (np.arange(m) + 0.5) / m, np.array([(jc + 0.5) / m]), 1 / m, coarse
        else:
            xs, ys, h, lev = (np.arange(n) + 0.5) / n, (jc * b + np.arange(b) + 0.5) / n, \
                1 / n, level
        X, Y = np.meshgrid(xs, ys)
        cells.append(np.c_[X.ravel(), Y.ravel(), np.full(X.size, h), np.full(X.size, lev)])
    c = np.concatenate(cells)
    T = np.clip((c[:, 1] + c[:, 2] / 2 - y0) / c[:, 2], 0.0, 1.0)
    import io
    buf = io.StringIO()
    np.savetxt(buf, np.c_[c[:, 0] - 0.5, c[:, 1] - 0.5, np.zeros(len(c)), T], fmt="%.6g")
    rows = buf.getvalue().rstrip("\n").split("\n")
    return "# 1:x 2:y 3:z 4:T 0.25\n" + "\n".join(rows) + "\n"


def test_fraction_grid_and_interpolated_level():
    cfg = case()
    boxes = peer.box_layout(cfg)
    h = 1 / 32
    for s in (0.5, 0.0, 0.3, 1 - 2 ** -0.5, 0.77):
        y0 = 1.0 + s * h                 # in the cell row [1, 1 + h), s of the way up
        t, cols = peer.parse_field(synthetic_field(y0))
        assert t == 0.25
        frac = peer.fraction_grid(cols, 5, boxes)
        assert frac.shape == (64, 32)
        yc = (np.arange(64) + 0.5) * h
        expect = np.clip((yc + h / 2 - y0) / h, 0, 1)
        assert np.allclose(frac, expect[:, None], atol=1e-5)
        lines = peer.interface_from_fraction(frac, 1.0, 2.0, periodic=False)
        pts = np.concatenate(lines)
        assert pts[:, 0].min() == 0.0 and pts[:, 0].max() == 1.0     # reaches the walls
        # the 0.5 level between the centres around it, linearly interpolated: exact at a
        # centre or a face, (3/2 - sqrt 2) h = 0.086 h off at worst (s = 1 - 1/sqrt 2)
        f = 1 - s                                    # the fraction of the cut cell
        below = s < 0.5
        pred = (1.0 - h / 2 + h * 0.5 / f) if below else (1.0 + h / 2 + h * (0.5 - f) / (1 - f))
        assert np.allclose(pts[:, 1], pred, atol=2e-5 * h), (s, pts[:, 1].min() / h)
        assert abs(pred - y0) <= (1.5 - 2 ** 0.5) * h + 1e-12


def test_periodic_contour_meets_itself_and_truncated_field_is_refused():
    frac = np.zeros((64, 32))
    x = (np.arange(32) + 0.5) / 32
    y = (np.arange(64) + 0.5) / 32
    eta = 1.0 + 0.1 * np.cos(2 * np.pi * x) + 0.05 * np.sin(2 * np.pi * x)
    frac = np.clip((y[:, None] - eta[None, :]) * 32 + 0.5, 0, 1)
    lines = peer.interface_from_fraction(frac, 1.0, 2.0, periodic=True)
    pts = np.concatenate(lines)
    left = pts[np.isclose(pts[:, 0], 0.0)][:, 1]
    right = pts[np.isclose(pts[:, 0], 1.0)][:, 1]
    assert left.size == 1 and right.size == 1 and left[0] == pytest.approx(right[0], abs=1e-12)
    assert left[0] == pytest.approx(1.1, abs=1 / 32 / 8)      # (eta(0) = 1.1)
    text = synthetic_field(1.01)
    with pytest.raises(output.DataError, match="truncated"):
        peer.parse_field(text[:-7])
    _, cols = peer.parse_field(text)
    cut = {k: v[:-5] for k, v in cols.items()}
    with pytest.raises(output.DataError, match="do not tile"):
        peer.fraction_grid(cut, 5, peer.box_layout(case()))


# ================================================================== compare
def make_folder(path, t, spike, bubble, interfaces, cfg=None, solver=None):
    path.mkdir(parents=True)
    write_marker(path)
    output.write_text(path / "config.yaml", (cfg or case()).to_yaml())
    if solver is not None:
        output.write_json(path / "summary.json", {"solver": solver})
    output.write_csv(path / "diagnostics.csv", ["t_star", "y_spike", "y_bubble"],
                     [{"t_star": a, "y_spike": b, "y_bubble": c}
                      for a, b, c in zip(t, spike, bubble)])
    for tt, lines in interfaces.items():
        write_interface_csv(path / f"interface_t{tt:g}.csv", lines)


def test_compare_synthetic_folders(tmp_path, capsys):
    flat = lambda y: [np.array([[0.0, y], [0.4, y], [1.0, y]])]
    ta = np.round(np.arange(0, 2.0001, 0.1), 10)       # the run: every 0.1
    tb = np.round(np.arange(0, 2.5001, 0.05), 10)      # the peer: every 0.05, longer
    make_folder(tmp_path / "run", ta, 1 - 0.10 * ta, 1 + 0.1 * ta,
                {1.0: flat(1.0), 2.0: flat(0.9)})
    make_folder(tmp_path / "peer", tb, 1 - 0.12 * tb, 1 + 0.1 * tb - 0.03,
                {1.0: flat(1.1), 2.0: flat(0.9), 2.5: flat(0.5)})
    out = tmp_path / "cmp"
    assert cli.main(["compare", str(tmp_path / "run"), str(tmp_path / "peer"),
                     "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    res = json.loads((out / "compare.json").read_text())
    assert (out / "compare.png").stat().st_size > 10000
    assert res["t_star_range"] == [0.0, 2.0]            # the overlap only
    assert res["max_d_spike"] == pytest.approx(0.04, abs=1e-12)
    assert res["max_d_spike_at"] == pytest.approx(2.0)
    assert res["max_d_bubble"] == pytest.approx(0.03, abs=1e-12)
    snaps = {s["t_star"]: s for s in res["snapshots"]}
    assert sorted(snaps) == [1.0, 2.0]
    assert snaps[1.0]["area"] == pytest.approx(0.1, abs=1e-12)
    assert snaps[2.0]["area"] == pytest.approx(0.0, abs=1e-12)
    assert snaps[1.0]["max_d_spike_upto"] == pytest.approx(0.02, abs=1e-12)
    assert snaps[1.0]["d_spike_contour"] == pytest.approx(-0.1, abs=1e-12)
    assert "largest |d spike| 0.0400" in printed
    # a second compare into the same folder replaces its own files
    assert cli.main(["compare", str(tmp_path / "run"), str(tmp_path / "peer"),
                     "-o", str(out)]) == 0


def test_compare_of_a_drop_with_a_grid_solver_compares_the_contours_only(tmp_path, capsys):
    """For a drop the two solvers' diagnostics tips are different points (the highest
    light particle is by the lid; the grid solver's highest 0.5 level is the drop's
    top): the particle-tip maxima are null, a note says why, the contours are compared."""
    drop = load_config(overrides=["case.kind=droplet"])
    circle = lambda r: [np.array([[0.5 + r * np.cos(a), 0.5 + r * np.sin(a)]
                                  for a in np.linspace(0, 2 * np.pi, 65)])]
    t = np.round(np.arange(0, 0.50001, 0.1), 10)
    make_folder(tmp_path / "run", t, 0.25 + 0 * t, 0.97 + 0 * t, {0.5: circle(0.25)}, drop)
    make_folder(tmp_path / "peer", t, 0.25 + 0 * t, 0.75 + 0 * t, {0.5: circle(0.25)}, drop,
                solver="gerris")
    out = tmp_path / "cmp"
    assert cli.main(["compare", str(tmp_path / "run"), str(tmp_path / "peer"),
                     "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    res = json.loads((out / "compare.json").read_text())
    assert res["max_d_bubble"] is None and "different points" in res["note"]
    assert "different points" in printed and "largest |d bubble|" not in printed
    assert res["snapshots"][0]["d_bubble_contour"] == pytest.approx(0.0, abs=1e-12)


def test_compare_refuses_a_3d_run(tmp_path, capsys):
    t = np.round(np.arange(0, 0.50001, 0.1), 10)
    make_folder(tmp_path / "run", t, 0.9 + 0 * t, 1.1 + 0 * t, {},
                load_config(overrides=["case.dim=3", "resolution.nx=8"]))
    make_folder(tmp_path / "peer", t, 0.9 + 0 * t, 1.1 + 0 * t, {})
    assert cli.main(["compare", str(tmp_path / "run"), str(tmp_path / "peer")]) == 2
    assert "is a 3-D run; compare reads 2-D runs only" in capsys.readouterr().err


def test_area_of_shapes():
    x = np.linspace(0, 1, 2001)
    sine = [np.c_[x, 1 + 0.1 * np.sin(2 * np.pi * x)]]
    flat = [np.array([[0.0, 1.0], [1.0, 1.0]])]
    assert compare.area_between(sine, flat, 1.0) == pytest.approx(0.2 / np.pi, rel=1e-5)
    th = np.linspace(0, 2 * np.pi, 4001)
    ring = lambda r: [np.c_[0.5 + r * np.cos(th), 1 + r * np.sin(th)]]
    assert compare.area_between(ring(0.2), ring(0.25), 1.0) == \
        pytest.approx(np.pi * (0.25 ** 2 - 0.2 ** 2), rel=1e-4)
    # an overturned interface (an S over the flat line) against the flat line
    s_curve = [np.array([[0.0, 1.0], [0.6, 1.0], [0.6, 1.2], [0.4, 1.2], [0.4, 1.4],
                         [1.0, 1.4]])]
    area = compare.area_between(s_curve, flat, 1.0)
    assert area == pytest.approx(0.4 * 0.4 + 0.2 * 0.2, abs=1e-3)


# ============================================================== real Gerris
def peer_env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [PACKAGE_PARENT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


@needs_gerris
def test_real_gerris_run_short(tmp_path):
    """The benchmark at level 5 to t* = 0.3 (a few seconds): the folder our runs have."""
    out = tmp_path / "g"
    code = cli.main(["peer", "gerris", "benchmark", "--level", "5", "--quiet",
                     "--set", "time.t_end=0.3", "--set", "output.snapshot_times=[0.1, 0.3]",
                     "-o", str(out)])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["level"] == 5 and s["min_level"] == 4
    assert "1.3.2" in s["gerris_version"] or s["gerris_version"]
    assert s["cells_at_outputs"]["max"] > 512
    rows = output.read_csv(out / "diagnostics.csv", required=("t_star", "y_spike", "y_bubble"))
    assert [r["t_star"] for r in rows] == pytest.approx([0, .05, .1, .15, .2, .25, .3])
    # t = 0: the initial interface y = 1 - 0.15 sin(2 pi x) (tips 0.85 and 1.15)
    assert rows[0]["y_spike"] == pytest.approx(0.85, abs=0.004)
    assert rows[0]["y_bubble"] == pytest.approx(1.15, abs=0.004)
    assert rows[-1]["y_spike"] < rows[0]["y_spike"] and rows[-1]["y_bubble"] > rows[0]["y_bubble"]
    for t in (0.1, 0.3):
        lines = read_interface_csv(out / f"interface_t{t:g}.csv")
        pts = np.concatenate(lines)
        assert pts[:, 0].min() == 0.0 and pts[:, 0].max() == 1.0
    names = {p.name for p in out.iterdir()}
    assert {"config.yaml", "rti_benchmark_L5.gfs", "gerris.log"} <= names
    assert not [n for n in names if n.startswith(output.TMP_PREFIX)]
    from rti_taichi.io.runfolder import foreign_files
    assert foreign_files(out) == []          # every file is recorded as ours


@needs_gerris
def test_ctrl_c_stops_gerris_and_leaves_the_folder_consistent(tmp_path):
    out = tmp_path / "g"
    proc = subprocess.Popen([sys.executable, "-m", "rti_taichi", "peer", "gerris", "benchmark",
                             "--level", "5", "-o", str(out)], env=peer_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and not (out / "diagnostics.csv").exists():
        time.sleep(0.1)
    time.sleep(0.5)
    children = [pid for pid in subprocess.run(["pgrep", "-P", str(proc.pid)],
                                              capture_output=True, text=True).stdout.split()
                if "gerris2D" in Path(f"/proc/{pid}/cmdline").read_text(errors="replace")]
    assert children, "no gerris2D child found"
    proc.send_signal(signal.SIGINT)            # (to this command only, by its pid)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and "SIGINT" in s["reason"]
    for pid in children:                      # Gerris is gone (stopped and reaped)
        assert not Path(f"/proc/{pid}").exists()
    rows = output.read_csv(out / "diagnostics.csv", required=("t_star", "y_spike"))
    assert rows and rows[-1]["t_star"] < 5
    names = [p.name for p in out.iterdir()]
    assert not [n for n in names if n.startswith(output.TMP_PREFIX)]
    from rti_taichi.io.runfolder import foreign_files
    assert foreign_files(out) == []
    # an interrupted folder is ours: --overwrite replaces it (a tiny run)
    assert cli.main(["peer", "gerris", "benchmark", "--level", "3", "--quiet", "--overwrite",
                     "--set", "time.t_end=0.05", "-o", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


# ============================================ what a reviewer tried (each failed before)
# A periodic box two Gerris boxes wide, a Gerris that exits 0 without output, a case name
# that reads as an option, --overwrite across an SPH run and a peer folder, and compare
# given a file for -o, a row at t* = inf, a peer cut short, an empty interface.
TINY = ["--set", "resolution.nx=16", "--set", "time.t_end=0.2", "--set", "output.every=0.1",
        "--set", "output.snapshot_times=[0.2]"]


def fake_gerris(tmp_path):
    """An executable that records its arguments in its working folder (the peer folder)
    and exits 0; asked for its version (-V, from wherever the tests run), it says none."""
    exe = tmp_path / "fake-gerris2D"
    exe.write_text("#!/bin/sh\n[ \"$1\" = -V ] && exit 0\n"
                   "printf '%s\\n' \"$@\" > argv.txt\n")
    exe.chmod(0o755)
    return str(exe)


@needs_gerris
def test_periodic_box_two_gerris_boxes_wide(tmp_path):
    """Gerris places the second box of a periodic row a period to the left; the reader
    wraps x into the row (before: 'cell centres ... not on the quadtree', or 0 rows)."""
    out = tmp_path / "wide"
    code = cli.main(["peer", "gerris", "benchmark", *TINY, "--set", "case.width=2",
                     "--set", "case.height=1", "--set", "case.interface.mean=0.5",
                     "--set", "case.interface.amplitude=0.05", "--set", "case.sides=periodic",
                     "--level", "3", "--quiet", "-o", str(out)])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["boxes"] == [2, 1]
    rows = output.read_csv(out / "diagnostics.csv", required=("t_star", "y_spike"))
    assert [r["t_star"] for r in rows] == pytest.approx([0.0, 0.1, 0.2])
    # the initial interface 0.5 - 0.05 cos(2 pi x / 2) (m): the spike near 0.45
    assert rows[0]["y_spike"] == pytest.approx(0.45, abs=0.5 / 8)
    pts = np.concatenate(read_interface_csv(out / "interface_t0.2.csv"))
    assert pts[:, 0].min() == 0.0 and pts[:, 0].max() == 2.0


def test_gerris_exiting_0_without_output_is_a_failure(tmp_path, capsys):
    out = tmp_path / "g"
    code = cli.main(["peer", "gerris", "benchmark", *TINY, "--level", "3", "--quiet",
                     "-o", str(out), "--executable", fake_gerris(tmp_path)])
    s = json.loads((out / "summary.json").read_text())
    assert code == 1 and s["status"] == "failed"
    assert "exited with 0 but no output of it could be read" in s["reason"]
    assert "gerris failed" in capsys.readouterr().err


def test_a_case_name_that_reads_as_an_option(tmp_path):
    out = tmp_path / "g"
    cli.main(["peer", "gerris", "benchmark", *TINY, "--set", "name=-V", "--level", "3",
              "--quiet", "-o", str(out), "--executable", fake_gerris(tmp_path)])
    assert (out / "argv.txt").read_text().split() == ["./-V_L3.gfs"]


def test_executable_that_is_not_one(tmp_path, capsys):
    plain = tmp_path / "gerris.txt"
    plain.write_text("not a program\n")
    assert cli.main(["peer", "gerris", "benchmark", "-o", str(tmp_path / "g"),
                     "--executable", str(plain)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not an executable file" in err[0]
    assert not (tmp_path / "g").exists()


def test_overwrite_never_crosses_an_sph_run_and_a_peer_folder(tmp_path, capsys):
    run = tmp_path / "run"
    assert cli.main(["run", "benchmark", *TINY, "--set", "output.progress=false",
                     "--no-render", "-o", str(run)]) == 0
    before = sorted(p.name for p in run.rglob("*"))
    code = cli.main(["peer", "gerris", str(run), "--level", "3", "--quiet", "-o", str(run),
                     "--overwrite", "--executable", fake_gerris(tmp_path)])
    assert code == 2
    assert "is a run folder of rti-taichi, not a grid solver's (peer) folder" in \
        capsys.readouterr().err
    assert sorted(p.name for p in run.rglob("*")) == before     # nothing deleted
    peer = tmp_path / "peer"
    cli.main(["peer", "gerris", "benchmark", *TINY, "--level", "3", "--quiet", "-o",
              str(peer), "--executable", fake_gerris(tmp_path)])
    assert read_marker(peer, "peer") is not None
    capsys.readouterr()
    assert cli.main(["run", "benchmark", *TINY, "--no-render", "-o", str(peer),
                     "--overwrite"]) == 2
    assert "is a grid solver's (peer) folder of rti-taichi, not a run folder" in \
        capsys.readouterr().err
    # a peer folder again is replaced, as before (argv.txt, the fake's, is not ours)
    (peer / "argv.txt").unlink()
    assert cli.main(["peer", "gerris", "benchmark", *TINY, "--level", "3", "--quiet", "-o",
                     str(peer), "--overwrite", "--executable", fake_gerris(tmp_path)]) == 1


def test_an_earlier_release_peer_folder_may_still_be_replaced(tmp_path):
    """Marked as a run folder, with Gerris' summary.json: --overwrite replaces it."""
    old = tmp_path / "old"
    old.mkdir()
    write_marker(old)                                    # kind "run", as before
    output.write_json(old / "summary.json", {"solver": "gerris", "status": "completed"})
    assert cli.main(["peer", "gerris", "benchmark", *TINY, "--level", "3", "--quiet", "-o",
                     str(old), "--overwrite", "--executable", fake_gerris(tmp_path)]) == 1
    assert read_marker(old, "peer") is not None and (old / "argv.txt").exists()


def flat(y):
    return [np.array([[0.0, y], [1.0, y]])]


def pair(tmp_path, peer_rows=None, peer_interfaces=None, status="completed"):
    t = np.round(np.arange(0, 1.0001, 0.1), 10)
    make_folder(tmp_path / "run", t, 1 - 0.1 * t, 1 + 0.1 * t, {1.0: flat(1.0)})
    output.write_json(tmp_path / "run" / "summary.json",
                      {"solver": "rti-taichi", "status": "completed"})
    make_folder(tmp_path / "peer", t, 1 - 0.1 * t, 1 + 0.1 * t,
                peer_interfaces if peer_interfaces is not None else {1.0: flat(1.1)})
    if status is not None:
        output.write_json(tmp_path / "peer" / "summary.json",
                          {"solver": "gerris", "status": status})
    if peer_rows is not None:
        output.write_csv(tmp_path / "peer" / "diagnostics.csv",
                         ["t_star", "y_spike", "y_bubble"], peer_rows)
    return str(tmp_path / "run"), str(tmp_path / "peer")


def test_compare_output_onto_a_file_or_a_broken_link(tmp_path, capsys):
    run, peer = pair(tmp_path)
    plain = tmp_path / "afile"
    plain.write_text("x\n")
    link = tmp_path / "dangling"
    os.symlink(tmp_path / "nowhere", link)
    for target, words in ((plain, "exists and is not a folder"),
                          (link, "exists and is a broken symlink")):
        assert cli.main(["compare", run, peer, "-o", str(target)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    assert plain.read_text() == "x\n" and not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("bad", ["inf", "nan", "-inf"])
def test_compare_refuses_a_row_without_a_finite_time(tmp_path, bad):
    rows = [{"t_star": 0.0, "y_spike": 0.87, "y_bubble": 1.13},
            {"t_star": bad, "y_spike": 0.8, "y_bubble": 1.1}]
    run, peer = pair(tmp_path, peer_rows=rows)
    with pytest.raises(output.DataError, match=f"line 3: t_star = {float(bad)!r} is not "
                                              f"finite"):
        compare.compare(run, peer)


@pytest.mark.parametrize("column,bad", [("t_star", "nan"), ("t", "inf")])
def test_analyze_refuses_a_row_without_a_finite_time(tmp_path, column, bad):
    """As compare does (analyze fitted such a table with exit 0: a review's find)."""
    from rti_taichi.analysis.growth import analyze

    run = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--quiet", "--no-render",
                          "-o", str(run), "--set", "resolution.nx=8",
                          "--set", "time.t_end=0.3"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    lines = (run / "diagnostics.csv").read_text().splitlines()
    head = lines[0].split(",")
    cells = lines[3].split(",")
    cells[head.index(column)] = bad
    lines[3] = ",".join(cells)
    (run / "diagnostics.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(output.DataError, match=f"line 4: {column} = {float(bad)!r} is not "
                                              f"finite"):
        analyze(run, plot=False)


@pytest.mark.parametrize("status, words", [
    ("interrupted", "its summary.json says 'interrupted', not 'completed'"),
    (None, "no summary.json")])
def test_compare_says_when_a_side_is_cut_short(tmp_path, capsys, status, words):
    run, peer = pair(tmp_path, status=status)
    assert cli.main(["compare", run, peer, "-o", str(tmp_path / "cmp")]) == 0
    err = capsys.readouterr().err
    assert words in err and "it ends at t* = 1" in err
    assert json.loads((tmp_path / "cmp" / "compare.json").read_text())["warnings"]


def test_compare_of_an_empty_interface_has_no_area(tmp_path):
    run, peer = pair(tmp_path, peer_interfaces={1.0: []})
    snap = compare.compare(run, peer)["snapshots"][0]
    assert math.isnan(snap["area"]) and math.isnan(snap["d_spike_contour"])
    full = compare.compare(*pair(tmp_path / "b"))["snapshots"][0]
    assert full["area"] == pytest.approx(0.1, abs=1e-12)         # the control
