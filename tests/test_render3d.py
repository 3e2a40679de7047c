"""The 3-D interface surface (analysis.interface.interface_surface) and the 3-D frames
(render.frame3d.Renderer3D), on the synthetic state of the 3-D benchmark: a cubic lattice
in the box 1 x 1 x 2, heavy where z > 1 - a cos(2 pi x) cos(2 pi y)."""
import numpy as np
import pytest
from scipy.integrate import dblquad

from rti_taichi.analysis.interface import interface_surface, surface_area
from rti_taichi.render.colours import BACKGROUND, PHASE_COLOURS
from rti_taichi.render.frame3d import Renderer3D, mid_plane, synthetic_state

BOX = (1.0, 1.0, 2.0)


def cosine_area(a: float) -> float:
    """Area of z = 1 - a cos(2 pi x) cos(2 pi y) over the unit square (quadrature)."""
    k = 2 * np.pi

    def integrand(y, x):
        gx = k * a * np.sin(k * x) * np.cos(k * y)
        gy = k * a * np.cos(k * x) * np.sin(k * y)
        return np.sqrt(1.0 + gx * gx + gy * gy)

    return dblquad(integrand, 0.0, 1.0, 0.0, 1.0, epsabs=1e-11, epsrel=1e-11)[0]


def test_quadrature_reference():
    # small a: sqrt(1 + u) = 1 + u/2 - u^2/8 + O(u^3), u = |grad z|^2 with mean k^2 a^2 / 2
    # and mean square 5 k^4 a^4 / 16 (k = 2 pi): 1 + pi^2 a^2 - 5 k^4 a^4 / 128 + O(a^6)
    a, k = 0.01, 2 * np.pi
    series = 1 + np.pi ** 2 * a ** 2 - 5 * k ** 4 * a ** 4 / 128
    assert cosine_area(a) == pytest.approx(series, rel=1e-9)
    assert cosine_area(0.0) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("refine", [1, 2])
def test_cosine_surface_area_and_tips(refine):
    """The lattice decides each particle's side at its centre, so the surface it defines
    is known only to within half a spacing: the amplitude a to +-dx/2, hence the area to
    |dA/da| dx/2.  Add the chords of marching cubes on cells s: linear interpolation
    misses a height by up to s^2 max|z''| / 8 = a (k s)^2 / 8 (k = 2 pi sqrt 2), another
    |dA/da| a (k s)^2 / 8.  The area is insensitive to a uniform offset (the mean
    curvature of the mode integrates to zero over the box), so the bound needs no term
    for the smoothing's shift of the level.  At n = 24, a = 0.2: a bound of 6-7 % of the
    area; measured 0.6 % (cells dx/2) and 0.9 % (cells dx), also asserted (2 %)."""
    n, a = 24, 0.2
    x, y, z, phase, _, dx = synthetic_state(n, amp=a)
    v, f = interface_surface(x, y, z, phase, BOX, dx, dx, refine=refine)
    area = surface_area(v, f)
    exact = cosine_area(a)
    dA_da = (cosine_area(a + 1e-3) - cosine_area(a - 1e-3)) / 2e-3
    s = dx / refine
    bound = dA_da * (dx / 2 + a * (2 * np.pi * np.sqrt(2) * s) ** 2 / 8)
    assert abs(area - exact) < bound, (area, exact, bound)
    assert abs(area - exact) < 0.02 * exact             # as measured: 0.6 % / 1.0 %
    # the spike at the centre and the bubbles at the side walls' mid-points, within dx/2
    # (the lattice's resolution) plus a tenth for the smoothing
    r_centre = np.hypot(v[:, 0] - 0.5, v[:, 1] - 0.5)
    z_spike = v[r_centre < 0.1, 2].min()
    assert abs(z_spike - (1 - a)) < 0.6 * dx, (z_spike - (1 - a)) / dx
    r_side = np.hypot(v[:, 0] - 0.5, v[:, 1])
    z_bubble = v[r_side < 0.1, 2].max()
    assert abs(z_bubble - (1 + a)) < 0.6 * dx, (z_bubble - (1 + a)) / dx
    assert v[:, 2].min() >= 1 - a - 0.6 * dx and v[:, 2].max() <= 1 + a + 0.6 * dx


def test_flat_interface_between_layers_is_exact():
    """Heavy above z = 1, between the lattice layers at 1 -+ dx/2: by symmetry the 0.5
    level is the plane z = 1, area 1, its faces' normals up (into the heavy fluid)."""
    x, y, z, phase, _, dx = synthetic_state(10, amp=0.0)
    v, f = interface_surface(x, y, z, phase, BOX, dx, dx)
    np.testing.assert_allclose(v[:, 2], 1.0, atol=1e-12)
    assert surface_area(v, f) == pytest.approx(1.0, abs=1e-12)
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(normal[:, 2] > 0)
    for k in (0, 1):                                        # wall to wall
        assert v[:, k].min() == 0 and v[:, k].max() == 1


def test_periodic_sides_and_one_phase():
    # cos(2 pi x) cos(2 pi y) is both mirror-symmetric at the walls and periodic: the two
    # treatments of the sides must give the same surface
    x, y, z, phase, _, dx = synthetic_state(12, amp=0.1)
    v1, f1 = interface_surface(x, y, z, phase, BOX, dx, dx)
    v2, f2 = interface_surface(x, y, z, phase, BOX, dx, dx, periodic=True)
    assert surface_area(v2, f2) == pytest.approx(surface_area(v1, f1), rel=1e-9)
    v, f = interface_surface(x, y, z, np.zeros_like(phase), BOX, dx, dx)
    assert v.shape == (0, 3) and f.shape == (0, 3)


# ------------------------------------------------------------------------ the frame
@pytest.fixture(scope="module")
def frame():
    a = 0.1
    x, y, z, phase, p, dx = synthetic_state(12, amp=a)
    meta = dict(density_ratio=1.8, reynolds=420, rho_heavy=1.8, gravity=1.0)
    rd = Renderer3D(*BOX, dx, dx, image_height=300, meta=meta)
    img = rd.render(x, y, z, phase, p, 1.25)
    return rd, img, (x, y, z, phase, p, dx, a)


def test_frame_shape_and_panels(frame):
    rd, img, (x, y, z, phase, p, dx, a) = frame
    assert img.dtype == np.uint8 and img.shape == rd.image_shape
    assert img.shape[0] % 2 == 0 and img.shape[1] % 2 == 0 and img.shape[0] == 300
    panels = rd.panel_views(img)
    for k, pan in enumerate(panels):
        colours = np.unique(pan.reshape(-1, 3), axis=0)
        assert len(colours) > 10, k                         # not blank
        assert (pan != BACKGROUND).any(axis=2).mean() > 0.05, k
    small = [pan[:, :min(q.shape[1] for q in panels)] for pan in panels]
    for i in range(3):
        for j in range(i + 1, 3):
            assert (small[i] != small[j]).any(axis=2).mean() > 0.3, (i, j)


def test_phase_panel_is_the_mid_plane_slab(frame):
    rd, img, (x, y, z, phase, p, dx, a) = frame
    assert abs(rd.y_mid - 0.5) <= dx / 2 and rd.y_mid == mid_plane(1.0, dx)
    slab = np.abs(y - rd.y_mid) < dx / 2
    assert slab.sum() == 12 * 24                            # one lattice layer
    for i in np.flatnonzero(slab)[::17]:
        r, c = rd.slab_pixel(x[i], z[i], panel=0)
        assert tuple(img[r, c]) == tuple(PHASE_COLOURS[phase[i]]), (x[i], z[i])
    # the field panel is pressure: viridis bands, darkest (lowest p) at the top
    r_top, c = rd.slab_pixel(0.5, 1.95, panel=1)
    r_bot, _ = rd.slab_pixel(0.5, 0.05, panel=1)
    assert int(img[r_top, c].sum()) < int(img[r_bot, c].sum())


def test_view_shows_the_spike_low_and_the_bubbles_high(frame):
    """Height colours: orange (heavy phase's) at the spike, blue (light's) at bubbles."""
    rd, img, (x, y, z, phase, p, dx, a) = frame
    view = rd.panel_views(img)[2]
    pts = np.array([[0.5, 0.5, 1 - a],        # the centre spike
                    [0.5, 0.02, 1 + a],       # the front wall's bubble
                    [0.98, 0.5, 1 + a]])      # the right wall's bubble
    rows, cols = rd._view.to_pixel(pts)
    rgb = [view[int(r), int(c)].astype(int) for r, c in zip(rows, cols)]
    assert all(tuple(q) != tuple(BACKGROUND) for q in rgb)
    assert rgb[0][0] > rgb[0][2] + 40                       # red over blue: low
    for q in rgb[1:]:
        assert q[2] > q[0] + 40                             # blue over red: high
    lo, hi = rd.last_z_range
    assert lo == pytest.approx(1 - a, abs=0.6 * dx)
    assert hi == pytest.approx(1 + a, abs=0.6 * dx)


def test_frame_of_an_empty_or_one_phase_state_still_renders():
    x, y, z, phase, p, dx = synthetic_state(8, amp=0.1)
    rd = Renderer3D(*BOX, dx, dx, image_height=200)
    img = rd.render(x, y, z, np.ones_like(phase), p, 0.0)
    assert img.shape == rd.image_shape
    img = rd.render(x[:0], y[:0], z[:0], phase[:0], p[:0], 0.0)
    assert img.shape == rd.image_shape
