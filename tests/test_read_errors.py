"""Damaged inputs end in one line, never a traceback (fast).

One tiny real run is made once for the module (16 x 32 particles, 5 saved frames); every
test copies it, damages the copy and runs a command on it through the CLI.  The error
must be exit code 2 and exactly one line on stderr, ``rti-taichi: error: ...`` naming the
damaged file.
"""
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

FRAMEDATA = "frames/framedata_00003.npz"


def rti(*args, timeout=300):
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def assert_one_line_error(res, name):
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("rti-taichi: error: "), res.stderr
    assert name in lines[0], res.stderr


@pytest.fixture(scope="module")
def made_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("read_errors") / "run"
    res = rti("run", "--quiet", "--set", "resolution.nx=16", "--set", "time.t_end=0.2",
              "--set", "output.every=0.05", "--set", "output.frame_height=64",
              "--set", "output.snapshot_times=[0.1,0.2]", "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert (out / FRAMEDATA).is_file()
    with open(out / "diagnostics.csv") as f:
        assert len(f.read().splitlines()) >= 6      # header + at least 5 rows (the fit's)
    return out


@pytest.fixture
def run(made_run, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(made_run, dst, symlinks=True)
    return dst


# ------------------------------------------------------------------------- analyze
def _truncated(text):
    """Cut in the middle of the last row (about half of its fields gone)."""
    lines = text.splitlines(keepends=True)
    return "".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2]


def _not_a_number(text):
    """The fitted amplitude of the third data row replaced by a word."""
    lines = text.splitlines(keepends=True)
    col = lines[0].rstrip("\n").split(",").index("colour_mode_amplitude")
    fields = lines[3].split(",")
    fields[col] = "oops"
    lines[3] = ",".join(fields)
    return "".join(lines)


DIAGNOSTICS_DAMAGE = {
    "amplitude_not_a_number": _not_a_number,
    "truncated": _truncated,
    "header_only": lambda text: text.splitlines(keepends=True)[0],
    "empty": lambda text: "",
    # both amplitudes (colour_mode_amplitude and the particle sum the fit falls back on)
    "no_column": lambda text: text.replace("mode_amplitude", "mode_amp"),
}


@pytest.mark.parametrize("damage", sorted(DIAGNOSTICS_DAMAGE))
def test_analyze_damaged_diagnostics(run, damage):
    path = run / "diagnostics.csv"
    text = path.read_text()
    damaged = DIAGNOSTICS_DAMAGE[damage](text)
    assert damaged != text
    path.write_text(damaged)
    res = rti("analyze", str(run))
    assert_one_line_error(res, "diagnostics.csv")
    assert not (run / "analysis.json").exists()


def test_analyze_garbled_config(run):
    (run / "config.yaml").write_text("case: {kind: rti\n  width: [1, 2\n")
    res = rti("analyze", str(run))
    assert_one_line_error(res, "config.yaml")


def test_analyze_intact_run_still_works(run):
    res = rti("analyze", str(run))
    assert res.returncode == 0, res.stderr
    assert (run / "analysis.json").is_file() and (run / "growth.png").is_file()


# -------------------------------------------------------------------- render, figure
def _damage_framedata(path, how):
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[:100])           # a zip without its central directory
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "random":
        junk = np.random.default_rng(3).bytes(len(data))
        assert not junk.startswith((b"PK", b"\x93NUMPY"))
        path.write_bytes(junk)
    # np.load really chokes on it (else the test would prove nothing)
    with pytest.raises(Exception):
        with np.load(path) as z:
            z["t_star"]


@pytest.mark.parametrize("how", ["truncated", "empty", "random"])
def test_render_damaged_framedata(run, how):
    _damage_framedata(run / FRAMEDATA, how)
    res = rti("render", str(run))
    assert_one_line_error(res, "framedata_00003.npz")
    # refused before anything was written
    assert not list((run / "rerender").glob("frames/*.png"))


def test_figure_truncated_framedata(run, tmp_path):
    _damage_framedata(run / FRAMEDATA, "truncated")
    out = tmp_path / "fig" / "stages.png"
    res = rti("figure", "stages", str(run), "--times", "0.1,0.2", "--height", "64",
              "--out", str(out))
    assert_one_line_error(res, "framedata_00003.npz")
    assert not out.exists()


def test_render_height_out_of_range_is_refused_fast(run):
    t0 = time.perf_counter()
    res = rti("render", str(run), "--height", "200000", timeout=60)
    elapsed = time.perf_counter() - t0
    assert_one_line_error(res, "--height")
    assert "4320" in res.stderr
    assert elapsed < 10, elapsed
    assert not (run / "rerender").exists()
    res = rti("render", str(run), "--height", "32", timeout=60)
    assert_one_line_error(res, "--height")


def test_figure_height_out_of_range_is_refused(run, tmp_path):
    res = rti("figure", "stages", str(run), "--height", "200000", "--out",
              str(tmp_path / "s.png"), timeout=60)
    assert_one_line_error(res, "--height")


# --------------------------------------------------------------- re-render in place
def test_rerender_keeps_user_files_in_its_folder(run):
    res = rti("render", str(run))
    assert res.returncode == 0, res.stderr
    out = run / "rerender"
    (out / "notes.txt").write_text("my notes\n")
    res = rti("render", str(run), "--field", "speed")
    assert res.returncode == 0, res.stderr
    assert (out / "notes.txt").read_text() == "my notes\n"
    info = json.loads((out / "rerender.json").read_text())
    assert info["field"] == "speed" and info["frames"] == 5 and info["status"] == "complete"
    assert len(list((out / "frames").glob("frame_*.png"))) == 5
    assert (out / "video.mp4").is_file()
    assert not [p for p in out.rglob("*") if "tmp" in p.name]   # no temporary left over


def test_rerender_removes_only_its_own_stale_frames(run):
    assert rti("render", str(run)).returncode == 0
    frames = run / "rerender" / "frames"
    user_frame = frames / "frame_00009.png"       # looks stale, but is not this program's
    shutil.copyfile(frames / "frame_00000.png", user_frame)
    (run / "frames" / "framedata_00004.npz").unlink()     # the run now has 4 frames
    res = rti("render", str(run))
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in frames.glob("frame_*.png")) == \
        [f"frame_{k:05d}.png" for k in range(4)] + ["frame_00009.png"]
    assert "frame_00009.png" in res.stdout + res.stderr           # said it kept it


def test_rerender_still_refuses_a_folder_that_is_not_a_rerender(run, tmp_path):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    res = rti("render", str(run), "--out", str(other))
    assert_one_line_error(res, str(other))
    assert sorted(p.name for p in other.iterdir()) == ["thesis.tex"]
