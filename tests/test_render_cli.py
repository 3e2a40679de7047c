"""Frames, video, re-rendering, the stage figure and the demo configuration (fast)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

FRAME_HEIGHT = 240
N_FRAMES = 11          # t* = 0, 0.1, ..., 1


def rti(*args, timeout=600):
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    return subprocess.run([sys.executable, "-m", "rti_taichi", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def read_video(path):
    import imageio.v2 as iio2

    with iio2.get_reader(str(path), format="FFMPEG") as r:
        frames = [f for f in r]
    return frames


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("render") / "run"
    res = rti("run", "--quiet", "-o", str(out), "--set", "resolution.nx=40",
              "--set", "time.t_end=1", "--set", "output.every=0.1",
              "--set", f"output.frame_height={FRAME_HEIGHT}",
              "--set", "output.snapshot_times=[0.5]")
    assert res.returncode == 0, res.stderr
    return out


def test_run_writes_frames_framedata_and_video(run_dir):
    pngs = sorted((run_dir / "frames").glob("frame_*.png"))
    data = sorted((run_dir / "frames").glob("framedata_*.npz"))
    assert len(pngs) == N_FRAMES and len(data) == N_FRAMES
    with np.load(data[-1]) as z:
        assert {"t_star", "x", "y", "phase", "values", "vx", "vy", "p"} <= set(z.files)
        assert z["vx"].dtype == np.float32 and z["p"].shape == z["x"].shape == (40 * 80,)
        assert abs(float(z["t_star"]) - 1.0) < 1e-9
        np.testing.assert_array_equal(z["values"], z["p"])   # right_field = pressure
    frames = read_video(run_dir / "video.mp4")
    assert len(frames) == N_FRAMES
    assert frames[0].shape[0] == FRAME_HEIGHT and frames[0].shape[1] % 2 == 0


def test_render_reproduces_every_frame(run_dir):
    res = rti("render", str(run_dir), "--field", "speed")
    assert res.returncode == 0, res.stderr
    out = run_dir / "rerender"
    pngs = sorted((out / "frames").glob("frame_*.png"))
    assert len(pngs) == N_FRAMES
    frames = read_video(out / "video.mp4")
    assert len(frames) == N_FRAMES and frames[0].shape[0] == FRAME_HEIGHT
    info = json.loads((out / "rerender.json").read_text())
    assert info["field"] == "speed" and info["frames"] == N_FRAMES
    lo, hi = info["value_range"]
    assert lo == 0 and hi > 0                           # one range for the whole movie
    assert not list(run_dir.glob(".rerender.*"))        # no temporary folder left behind

    # another field, height and folder; a bad range is a one-line user error
    res = rti("render", str(run_dir), "--field", "vorticity", "--height", "160",
              "--range=-2,2", "--out", str(run_dir / "vort"))
    assert res.returncode == 0, res.stderr
    import imageio.v3 as iio

    assert len(list((run_dir / "vort" / "frames").glob("*.png"))) == N_FRAMES
    assert iio.imread(run_dir / "vort" / "frames" / "frame_00000.png").shape[0] == 160
    res = rti("render", str(run_dir), "--range", "3,1")
    assert res.returncode == 2 and "rti-taichi: error:" in res.stderr
    res = rti("render", str(run_dir / "missing"))
    assert res.returncode == 2 and "not found" in res.stderr
    # a re-render folder of one run is not replaced by another run's (it was, silently)
    (run_dir / "vort" / "rerender.json").write_text(json.dumps({"run_dir": "/elsewhere/run"}))
    from rti_taichi.io import output as _output
    _output.record(run_dir / "vort" / "rerender.json")
    res = rti("render", str(run_dir), "--out", str(run_dir / "vort"))
    assert res.returncode == 2 and "holds a re-render of another run" in res.stderr


def test_figure_stages_writes_png_and_pdf(run_dir, tmp_path):
    out = tmp_path / "fig" / "stages.png"
    res = rti("figure", "stages", str(run_dir), str(run_dir), "--times", "0.5,1",
              "--height", "200", "--out", str(out))
    assert res.returncode == 0, res.stderr
    import imageio.v3 as iio

    img = iio.imread(out)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    pdf = out.with_suffix(".pdf")
    assert pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-"

    # its own figure is replaced; a user's file of that name is not, unless --overwrite
    again = ["figure", "stages", str(run_dir), "--times", "1", "--height", "120"]
    assert rti(*again, "--out", str(out)).returncode == 0
    mine = tmp_path / "fig" / "mine.png"
    mine.write_bytes(b"the user's picture")
    res = rti(*again, "--out", str(mine))
    assert res.returncode == 2 and "--overwrite" in res.stderr, res.stderr
    assert mine.read_bytes() == b"the user's picture"
    assert not mine.with_suffix(".pdf").exists()          # refused before anything written
    res = rti(*again, "--out", str(mine), "--overwrite")
    assert res.returncode == 0, res.stderr
    assert iio.imread(mine).ndim == 3
    # a user's PDF of the name: refused before the PNG is written (it was written first)
    (tmp_path / "fig" / "both.pdf").write_bytes(b"the user's document")
    res = rti(*again, "--out", str(tmp_path / "fig" / "both.png"))
    assert res.returncode == 2 and not (tmp_path / "fig" / "both.png").exists()
    # a run's own frame is never a figure's target, --overwrite or not (it replaced it)
    frame = sorted((run_dir / "frames").glob("frame_*.png"))[3]
    before = frame.read_bytes()
    for extra in ((), ("--overwrite",)):
        res = rti(*again, "--out", str(frame), *extra)
        assert res.returncode == 2 and "write figures elsewhere" in res.stderr, res.stderr
        res = rti(*again, "--out", str(run_dir / "figs" / "x.png"), *extra)
        assert res.returncode == 2 and not (run_dir / "figs").exists()
    assert frame.read_bytes() == before


def test_vorticity_estimate_solid_body_rotation():
    from rti_taichi.app.figures import vorticity_estimate

    dx = 1.0 / 20
    X, Y = np.meshgrid((np.arange(20) + 0.5) * dx, (np.arange(40) + 0.5) * dx)
    rng = np.random.default_rng(1)
    x = X.ravel() + 0.1 * dx * rng.standard_normal(X.size)
    y = Y.ravel() + 0.1 * dx * rng.standard_normal(X.size)
    omega = 0.7
    w = vorticity_estimate(x, y, -omega * (y - 1.0), omega * (x - 0.5), 1.0, 2.0, dx)
    h = dx
    bulk = (x > 3 * h) & (x < 1 - 3 * h) & (y > 3 * h) & (y < 2 - 3 * h)
    np.testing.assert_allclose(w[bulk], 2 * omega, rtol=1e-9)
    # inside the box (in 0..1 x 0..2, as the lattice is) every particle has one
    assert np.isfinite(w).all()
    # a particle far outside (1e300 m: a damaged or diverged frame) has none, and the
    # others keep theirs (the k-d tree raised a ValueError: a traceback of render)
    x2, y2 = x.copy(), y.copy()
    x2[0], y2[0] = 1e300, -1e300
    w2 = vorticity_estimate(x2, y2, -omega * (y - 1.0), omega * (x - 0.5), 1.0, 2.0, dx)
    assert np.isnan(w2[0]) and np.allclose(w2[bulk & (np.arange(x.size) > 0)], 2 * omega,
                                           rtol=1e-9)


def test_field_values_from_old_frame_data():
    from rti_taichi.config import load_config
    from rti_taichi.app.figures import RunDataError, field_values

    cfg = load_config(data={"resolution": {"nx": 10}})
    old = {"t_star": 0.0, "x": np.zeros(3), "y": np.zeros(3), "phase": np.zeros(3),
           "values": np.array([1.0, 2.0, 3.0])}
    np.testing.assert_array_equal(field_values(old, "pressure", cfg, "pressure"), [1, 2, 3])
    with pytest.raises(RunDataError, match="no speed"):
        field_values(old, "speed", cfg, "pressure")
    new = dict(old, vx=np.array([3.0, 0, 0]), vy=np.array([4.0, 0, 0]), p=np.ones(3))
    np.testing.assert_array_equal(field_values(new, "speed", cfg, "pressure"), [5, 0, 0])
    np.testing.assert_array_equal(field_values(new, "pressure", cfg, "speed"), [1, 1, 1])


def test_demo_config_matches_the_repository_file():
    from rti_taichi.config import validate
    from rti_taichi.app.demo import DEMO_CONFIG, demo_config

    path = Path(__file__).resolve().parents[1] / "configs" / "demo.yaml"
    assert yaml.safe_load(path.read_text()) == DEMO_CONFIG
    cfg = demo_config()
    assert validate(cfg) == []
    c = cfg.case
    assert (c.density_ratio, c.bond, c.interface.shape) == (3.0, 100.0, "cos")
    assert 0.05 <= c.interface.amplitude / c.width <= 0.1 and 32 <= cfg.resolution.nx <= 40
