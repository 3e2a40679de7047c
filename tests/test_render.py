"""Fast tests of the offscreen renderer and the atomic frame/video writers."""
import numpy as np
import pytest

from rti_taichi.render.renderer import BACKGROUND, PHASE_COLOURS, Renderer, hydrostatic_range
from rti_taichi.io.video import VideoWriter, save_png, write_gif

W, HBOX = 1.0, 2.0


def _lattice(dx, width=W, height=HBOX):
    nx, ny = int(round(width / dx)), int(round(height / dx))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dx)
    return X.ravel(), Y.ravel()


def test_discs_have_phase_colours_and_background_elsewhere():
    dx = 0.1
    rd = Renderer(W, HBOX, dx=dx, h=1.3 * dx, image_height=240)
    # a 3x4 lattice in the left half, alternating phases, plus two right-half particles
    gx, gy = np.meshgrid([0.15, 0.25, 0.35], [0.55, 0.65, 0.75, 0.85])
    x = np.append(gx.ravel(), [0.7, 0.8])
    y = np.append(gy.ravel(), [1.5, 1.5])
    phase = np.append((np.arange(12) % 2), [1, 0]).astype(np.int32)
    img = rd.render(x, y, phase, np.linspace(0.0, 1.0, x.size), t_star=0.0)
    assert img.dtype == np.uint8 and img.shape == rd.image_shape

    for xi, yi, pi in zip(x[:12], y[:12], phase[:12]):
        r, c = rd.world_to_pixel(xi, yi)
        assert tuple(img[r, c]) == tuple(PHASE_COLOURS[pi]), (xi, yi, pi)
    # far from every particle: exactly background, in both halves
    for xf, yf in [(0.1, 1.8), (0.45, 0.2), (0.25, 1.2), (0.9, 0.3), (0.6, 1.0)]:
        r, c = rd.world_to_pixel(xf, yf)
        assert tuple(img[r, c]) == tuple(BACKGROUND), (xf, yf)
    # right-half particles are not drawn as discs: the left half shows only 2 colours
    # plus background and their blends, and no disc appears left of x = 0.45
    box = rd.box_view(img)
    left = box[:, : box.shape[1] // 2]
    r0, c0 = rd.box_origin
    _, c_045 = rd.world_to_pixel(0.45, 1.0)
    assert (left[:, c_045 - c0:] == BACKGROUND).all()
    # exact phase colours appear only where a disc is
    for k in (0, 1):
        assert (left == PHASE_COLOURS[k]).all(axis=2).sum() > 12


def test_hydrostatic_column_is_monotone():
    dx = 0.02
    rho, g = 1000.0, 9.81
    x, y = _lattice(dx)
    p = rho * g * (HBOX - y)
    phase = (y > 1.0).astype(np.int32)
    meta = dict(density_ratio=1.0, reynolds=420, bond=None, rho_heavy=rho, gravity=g)
    rd = Renderer(W, HBOX, dx=dx, h=1.3 * dx, image_height=300, meta=meta)
    assert rd.value_range == pytest.approx(hydrostatic_range(rho, g, HBOX))
    img = rd.render(x, y, phase, p, t_star=1.0)

    box = rd.box_view(img)
    bh, bw = rd.box_shape
    _, c_col = rd.world_to_pixel(0.8, 1.0)
    c_col -= rd.box_origin[1]
    # the interpolated scalar: defined everywhere, non-increasing going up
    col_f = rd.field[:, c_col]
    assert (rd.mask[:, c_col] == 1).all()
    assert np.all(np.diff(col_f) >= -1e-9 * rho * g * HBOX)  # row 0 is the top
    assert col_f[-1] > 0.9 * rho * g * HBOX and col_f[0] < 0.1 * rho * g * HBOX
    # the colour index: pixels that are exactly a band colour (not on an iso-line or the
    # interface line) give band indices that never increase going up
    lut = rd.lut_u8
    colours = box[:, c_col].astype(int)
    match = (colours[:, None, :] == lut[None, :, :].astype(int)).all(axis=2)
    has = match.any(axis=1)
    idx = match.argmax(axis=1)[has]
    assert has.sum() > 0.8 * bh
    assert np.all(np.diff(idx) >= 0)
    assert idx[0] <= 1 and idx[-1] >= rd.n_levels - 2      # spans the whole colour range
    assert len(np.unique(idx)) >= rd.n_levels - 2


@pytest.mark.parametrize("height", [120, 97])
def test_field_equals_its_numpy_twin(height):
    """The rasteriser's Shepard field, phase field and mask are raster.shepard_field_twin's
    (the sums in another order: to rounding), on a jittered two-phase lattice whose
    right half ends short of the top (empty pixels) and at odd and even box sizes."""
    from rti_taichi.render.raster import shepard_field_twin

    dx = 0.08
    x, y = _lattice(dx)
    rng = np.random.default_rng(5)
    x = np.clip(x + 0.2 * dx * rng.standard_normal(x.size), 0.0, W)
    y = np.clip(y + 0.2 * dx * rng.standard_normal(y.size), 0.0, HBOX)
    keep = ~((x > 0.5) & (y > 1.6))
    x, y = x[keep], y[keep]
    phase = (y > 1.0 + 0.1 * np.cos(2 * np.pi * x)).astype(np.int32)
    values = np.sin(3 * x) + y ** 2
    rd = Renderer(W, HBOX, dx=dx, h=1.3 * dx, image_height=height, value_range=(0.0, 5.0))
    rd.render_box(x, y, phase, values)
    field, pfield, mask = shepard_field_twin(x, y, phase, values, rd)
    np.testing.assert_array_equal(rd.mask, mask)
    assert 0.05 < (mask == 0).mean() < 0.6          # empty pixels and the left half
    np.testing.assert_allclose(rd.field, field, rtol=0, atol=1e-12 * np.abs(values).max())
    np.testing.assert_allclose(rd.phase_field, pfield, rtol=0, atol=1e-12)


@pytest.mark.parametrize("height", [720, 481, 200])
def test_image_dims_even_and_configured_height(height):
    dx = 0.05
    x, y = _lattice(dx)
    for field in ("pressure", "speed", "vorticity"):
        rd = Renderer(W, HBOX, dx=dx, h=1.3 * dx, image_height=height, right_field=field,
                      meta=dict(density_ratio=2, reynolds=420, bond=250))
        img = rd.render(x, y, (y > 1).astype(int), np.sin(3 * x) * y, t_star=0.05)
        H, Wimg, ch = img.shape
        assert ch == 3 and H % 2 == 0 and Wimg % 2 == 0
        assert H == height + (height % 2)
        assert Wimg > rd.box_shape[1]          # margin for the colour bar / captions
    lo, hi = rd.last_range                      # vorticity: symmetric per-frame range
    assert lo == pytest.approx(-hi)


def test_video_writer_is_atomic_and_readable(tmp_path):
    import imageio.v3 as iio

    dx = 0.05
    x, y = _lattice(dx)
    rd = Renderer(W, HBOX, dx=dx, h=1.3 * dx, image_height=160)
    final = tmp_path / "video.mp4"
    n = 5
    vw = VideoWriter(final, fps=10)
    frames = []
    for k in range(n):
        img = rd.render(x, y + 0.01 * k, (y > 1).astype(int), y, t_star=0.05 * k)
        frames.append(img)
        vw.write(img)
        assert not final.exists()
    assert not final.exists()
    vw.close()
    assert final.exists() and not vw.tmp_path.exists()
    import imageio.v2 as iio2

    reader = iio2.get_reader(str(final), format="FFMPEG")
    back = np.stack([f for f in reader])
    reader.close()
    assert back.shape == (n,) + frames[0].shape
    # lossy, but the picture survives: mean abs error of a few grey levels
    assert np.abs(back[0].astype(int) - frames[0].astype(int)).mean() < 8

    # PNG and GIF are written atomically too (no temporary files left behind)
    png = save_png(frames[0], tmp_path / "frames" / "frame_00000.png")
    assert (iio.imread(png)[..., :3] == frames[0]).all()
    gif = write_gif(frames, tmp_path / "anim.gif", fps=10)
    assert iio.imread(gif, index=None).shape[0] == n
    leftovers = [p.name for p in tmp_path.rglob("*") if "tmp" in p.name or "partial" in p.name]
    assert leftovers == []


def test_video_writer_crash_leaves_no_final_file(tmp_path):
    final = tmp_path / "video.mp4"
    frame = np.zeros((64, 48, 3), np.uint8)
    with pytest.raises(RuntimeError):
        with VideoWriter(final, fps=5) as vw:
            vw.write(frame)
            raise RuntimeError("simulation blew up")
    assert not final.exists()
    assert vw.partial_path.exists()             # the partial file is kept for inspection
    assert vw.partial_path.name == "video.partial.mp4"
    assert not vw.tmp_path.exists()


def test_encode_frames_from_pngs(tmp_path):
    import imageio.v2 as iio2

    from rti_taichi.render.renderer import value_range_for
    from rti_taichi.io.video import encode_frames

    assert value_range_for("pressure", dict(rho_heavy=2.0, gravity=10.0), 2.0) == (0.0, 40.0)
    assert value_range_for("speed", dict(rho_heavy=2.0, gravity=10.0), 2.0) is None
    paths = []
    for k in range(3):
        frame = np.full((40, 30, 3), 60 * k, np.uint8)
        paths.append(save_png(frame, tmp_path / "frames" / f"frame_{k:05d}.png"))
    out = encode_frames(paths, tmp_path / "video.mp4", fps=5)
    reader = iio2.get_reader(str(out), format="FFMPEG")
    back = [f for f in reader]
    reader.close()
    assert len(back) == 3 and back[0].shape == (40, 30, 3)
    assert encode_frames([], tmp_path / "empty.mp4") is None
    assert not (tmp_path / "empty.mp4").exists()


def test_a_missing_ffmpeg_is_one_line_with_the_way_round_it(tmp_path, monkeypatch):
    """Without imageio-ffmpeg the first frame raised imageio's ImportError (a traceback);
    it is an OSError (the command line's environment failure, exit 1) naming the file,
    the fix and output.video: false."""
    def no_plugin(self, iio2):
        raise ImportError("The FFMPEG plugin is not installed")

    monkeypatch.setattr(VideoWriter, "_get_writer", no_plugin)
    w = VideoWriter(tmp_path / "video.mp4", fps=10)
    with pytest.raises(OSError) as info:
        w.write(np.zeros((8, 8, 3), np.uint8))
    assert info.value.filename == str(tmp_path / "video.mp4")
    assert "imageio-ffmpeg" in info.value.strerror and "output.video: false" in info.value.strerror


def test_bucket_slots_follow_particle_order():
    """The counting sort gives each particle of a cell its rank among that cell's
    particles in index order, the same bits at every call (a parallel atomic_add handed
    out slots in thread order: 1 M particles in 4 cells came out in a different order at
    every call with 2 threads)."""
    from rti_taichi.render import raster
    from rti_taichi.sph.runtime import init_taichi

    init_taichi()
    n, ncx, ncy = 1_000_000, 2, 2        # (the race showed in every call at this size)
    rng = np.random.default_rng(11)
    x, y = rng.random(n), rng.random(n)
    phase, val = np.zeros(n, np.int32), rng.random(n)
    cell = np.minimum((y * ncy).astype(int), ncy - 1) * ncx + np.minimum((x * ncx).astype(int), ncx - 1)
    expect = np.zeros(n, np.int64)
    for c in range(ncx * ncy):
        members = np.flatnonzero(cell == c)
        expect[members] = np.arange(members.size)
    for _ in range(3):
        count, start, slot = (np.zeros(ncx * ncy, np.int32), np.zeros(ncx * ncy, np.int32),
                              np.zeros(n, np.int32))
        sorted_ = [np.zeros(n) for _ in range(4)]
        raster.build_grid(x, y, phase, val, n, 1.0 / ncx, 1.0 / ncy, ncx, ncy, count, start,
                          slot, *sorted_)
        np.testing.assert_array_equal(slot, expect)
