"""Shaded perspective view of the 3-D interface: a camera, and a Taichi z-buffer rasteriser.

The mesh is the one :func:`rti_taichi.analysis.interface.interface_surface` extracts (the
0.5 level of the smoothed colour, marching cubes); this module only draws it:

* :class:`Camera` -- a pinhole camera looking at the box's centre from above and to the
  side (elevation :data:`ELEVATION_DEG` below the horizontal, turned :data:`AZIMUTH_DEG`
  about z from the front face y = 0), at :data:`DISTANCE_DIAGONALS` box diagonals: a mild
  perspective that keeps the box's edges nearly parallel, so heights can be compared
  across the view.  The whole box is fitted into the view, so the interface's place in the
  box (the spike's way down to the floor) is seen too.
* :func:`rasterise` -- one Taichi kernel, parallel over triangles then over pixels:
  (1) clear; (2) each triangle's covered pixels take the nearest depth (atomic min of a
  30-bit integer depth, so the kernel needs no 64-bit atomics on any backend); (3) of the
  triangles at that depth the lowest index owns the pixel (again an atomic min: the image
  does not depend on the threads' order); (4) per pixel: the owner's barycentric blend of
  its vertices' normals and heights, Lambert shading (ambient + diffuse, two-sided: the
  normal is turned to face the camera) of a colour by height, then the box's edges as
  anti-aliased lines, brighter in front of the surface than behind it; (5) the
  supersampled image averaged down to the panel (:data:`SUPERSAMPLE` x
  :data:`SUPERSAMPLE`: smooth silhouettes without per-edge anti-aliasing).

Colour by height: sky blue (the light phase's colour) at the top of the frame's range,
through a pale neutral, to orange (the heavy phase's) at the bottom -- where the surface
is low the heavy fluid has come down (spikes), where it is high the light fluid has risen
(bubbles); the shading, not the colour, carries the shape.

Kernels are compiled once per process and take only ndarrays and scalars (no CPU-only
constructs), as :mod:`.raster`; Taichi is started by the caller through
:func:`rti_taichi.sph.runtime.init_taichi`.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti
# (no "from __future__ import annotations": Taichi reads the ti.template() annotations)

from .colours import PHASE_COLOURS

ELEVATION_DEG = 30.0       # camera below the horizontal: the surface's relief and the walls
AZIMUTH_DEG = 35.0         # about z, from the front face: two side walls seen, none edge-on
DISTANCE_DIAGONALS = 3.0   # camera distance in box diagonals: ~20 deg field of view
FIT_MARGIN = 0.04          # of the panel, around the projected box
SUPERSAMPLE = 2            # sub-pixels per pixel and axis
DEPTH_LEVELS = 1 << 30     # integer depth range (i32, atomic min on every backend)
NO_OWNER = 2 ** 31 - 1     # owner of a pixel no triangle covers
# barycentric slack, in units of the triangle: a pixel centre on an edge shared by two
# triangles must not fall between them by the round-off of two edge functions
EDGE_SLACK = 1e-9
DEGENERATE_PX2 = 1e-12     # twice the triangle's area in (sub)pixels^2: skipped below it
# shading = AMBIENT + DIFFUSE * max(n . l, 0): a dark-ish ambient, so that a slope turned
# from the light reads as relief on a projector (0.32 / 0.68 looked flat)
AMBIENT = 0.22
DIFFUSE = 0.78
HEIGHT_MID = np.array([228.0, 225.0, 215.0])   # pale neutral at mid-range
BOX_EDGE = np.array([215.0, 215.0, 215.0])     # the box's edges
EDGE_ALPHA_FRONT = 0.55    # edge opacity where it is in front of the surface (or alone)
EDGE_ALPHA_BEHIND = 0.22   # where the surface hides it: still there, faintly
EDGE_WIDTH_PX = 1.2        # output pixels

_f64_1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_f64_2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
_i32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
_u8_3 = ti.types.ndarray(dtype=ti.u8, ndim=3)


def height_lut(n: int = 256) -> np.ndarray:
    """(n, 3) float 0-255: orange (low) -> pale neutral -> sky blue (high)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    lo = PHASE_COLOURS[1].astype(np.float64)
    hi = PHASE_COLOURS[0].astype(np.float64)
    below = lo + (HEIGHT_MID - lo) * np.clip(2.0 * t, 0.0, 1.0)
    above = HEIGHT_MID + (hi - HEIGHT_MID) * np.clip(2.0 * t - 1.0, 0.0, 1.0)
    return np.ascontiguousarray(np.where(t < 0.5, below, above))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (V, 3), oriented as the faces' windings."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])   # |fn| = 2 area
    n = np.stack([np.bincount(f.ravel(), weights=np.repeat(fn[:, k], 3),
                              minlength=len(v)) for k in range(3)], axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


@dataclass
class Camera:
    """Pinhole camera at ``eye`` looking at ``target``; :meth:`project` gives sub-pixel
    coordinates in a panel of ``shape`` (rows, cols), the box fitted into it."""
    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    scale: float            # (sub)pixels per unit of x/z on the image plane
    centre: np.ndarray      # image-plane point at the panel's centre
    shape: tuple[int, int]
    near: float             # camera distances mapped to depth 0 and 1 [m]
    far: float

    @classmethod
    def looking_at_box(cls, box, shape, elevation_deg: float = ELEVATION_DEG,
                       azimuth_deg: float = AZIMUTH_DEG,
                       distance_diagonals: float = DISTANCE_DIAGONALS) -> "Camera":
        W, D, H = (float(b) for b in box)
        target = np.array([0.5 * W, 0.5 * D, 0.5 * H])
        el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
        towards_eye = np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el),
                                math.sin(el)])
        diag = math.sqrt(W * W + D * D + H * H)
        eye = target + distance_diagonals * diag * towards_eye
        forward = -towards_eye
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        cam = cls(eye, right, up, forward, 1.0, np.zeros(2), tuple(shape), 0.0, 1.0)
        corners = box_corners(box)
        u, v, d = cam._plane(corners)
        rows, cols = shape
        span_u, span_v = u.max() - u.min(), v.max() - v.min()
        cam.scale = (1.0 - 2.0 * FIT_MARGIN) * min(cols / span_u, rows / span_v)
        cam.centre = np.array([0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())])
        # the box's corners are the nearest and farthest points anything is drawn at
        cam.near, cam.far = 0.98 * d.min(), 1.02 * d.max()
        return cam

    @staticmethod
    def aspect(box, elevation_deg: float = ELEVATION_DEG, azimuth_deg: float = AZIMUTH_DEG,
               distance_diagonals: float = DISTANCE_DIAGONALS) -> float:
        """Width / height of the projected box (to size a panel that fits it)."""
        cam = Camera.looking_at_box(box, (1, 1), elevation_deg, azimuth_deg,
                                    distance_diagonals)
        u, v, _ = cam._plane(box_corners(box))
        return float((u.max() - u.min()) / (v.max() - v.min()))

    def _plane(self, points):
        p = np.asarray(points, np.float64) - self.eye
        d = p @ self.forward
        return (p @ self.right) / d, (p @ self.up) / d, d

    def project(self, points):
        """(col, row, depth) per point: sub-pixel coordinates (pixel centres at
        +0.5) and the depth in [0, 1] from near to far."""
        u, v, d = self._plane(points)
        rows, cols = self.shape
        col = (u - self.centre[0]) * self.scale + 0.5 * cols
        row = 0.5 * rows - (v - self.centre[1]) * self.scale
        return col, row, np.clip((d - self.near) / (self.far - self.near), 0.0, 1.0)


def box_corners(box) -> np.ndarray:
    W, D, H = (float(b) for b in box)
    return np.array([[x, y, z] for x in (0.0, W) for y in (0.0, D) for z in (0.0, H)])


def box_edges(box) -> np.ndarray:
    """(12, 2, 3): the box's edges as pairs of corners [m]."""
    c = box_corners(box)
    pairs = [(i, j) for i in range(8) for j in range(i + 1, 8)
             if bin(i ^ j).count("1") == 1]      # corners differing in one coordinate
    return np.array([[c[i], c[j]] for i, j in pairs])


@ti.func
def _edge(ax, ay, bx, by, px, py):
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@ti.func
def _barycentric(sx: ti.template(), sy: ti.template(), i0, i1, i2, px, py):
    """Barycentric weights of (px, py) in the screen triangle (i0, i1, i2), and twice its
    signed area (sub-pixels^2)."""
    area = _edge(sx[i0], sy[i0], sx[i1], sy[i1], sx[i2], sy[i2])
    w0 = 0.0
    w1 = 0.0
    if ti.abs(area) > DEGENERATE_PX2:
        w0 = _edge(sx[i1], sy[i1], sx[i2], sy[i2], px, py) / area
        w1 = _edge(sx[i2], sy[i2], sx[i0], sy[i0], px, py) / area
    return w0, w1, 1.0 - w0 - w1, area


@ti.func
def _to_u8(v):
    return ti.cast(ti.cast(ti.min(ti.max(v, 0.0), 255.0) + 0.5, ti.i32), ti.u8)


@ti.func
def _covers(sx: ti.template(), sy: ti.template(), sd: ti.template(), faces: ti.template(),
            t, r, c):
    """(covered, depth in DEPTH_LEVELS units) of sub-pixel (r, c) by triangle t."""
    i0 = faces[t, 0]
    i1 = faces[t, 1]
    i2 = faces[t, 2]
    w0, w1, w2, area = _barycentric(sx, sy, i0, i1, i2, c + 0.5, r + 0.5)
    inside = ti.abs(area) > DEGENERATE_PX2 and w0 >= -EDGE_SLACK and w1 >= -EDGE_SLACK \
        and w2 >= -EDGE_SLACK
    d = w0 * sd[i0] + w1 * sd[i1] + w2 * sd[i2]
    q = ti.cast(ti.min(ti.max(d, 0.0), 1.0) * (DEPTH_LEVELS - 1), ti.i32)
    return inside, q


@ti.func
def _triangle_box(sx: ti.template(), sy: ti.template(), faces: ti.template(), t, rows,
                  cols):
    i0 = faces[t, 0]
    i1 = faces[t, 1]
    i2 = faces[t, 2]
    c0 = ti.max(ti.cast(ti.floor(ti.min(sx[i0], sx[i1], sx[i2]) - 0.5), ti.i32), 0)
    c1 = ti.min(ti.cast(ti.ceil(ti.max(sx[i0], sx[i1], sx[i2]) - 0.5), ti.i32), cols - 1)
    r0 = ti.max(ti.cast(ti.floor(ti.min(sy[i0], sy[i1], sy[i2]) - 0.5), ti.i32), 0)
    r1 = ti.min(ti.cast(ti.ceil(ti.max(sy[i0], sy[i1], sy[i2]) - 0.5), ti.i32), rows - 1)
    return r0, r1, c0, c1


@ti.func
def _shade(sx: ti.template(), sy: ti.template(), nrm: ti.template(), hz: ti.template(),
           faces: ti.template(), t, px, py, light, fwd, lut: ti.template(), zlo, zhi):
    """Colour of the surface at sub-pixel centre (px, py) of triangle t."""
    i0 = faces[t, 0]
    i1 = faces[t, 1]
    i2 = faces[t, 2]
    w0, w1, w2, _ = _barycentric(sx, sy, i0, i1, i2, px, py)
    w0 = ti.min(ti.max(w0, 0.0), 1.0)         # (an edge pixel's slack: stay inside)
    w1 = ti.min(ti.max(w1, 0.0), 1.0)
    w2 = ti.min(ti.max(w2, 0.0), 1.0)
    ws = ti.max(w0 + w1 + w2, 1e-30)
    n = ti.Vector([0.0, 0.0, 0.0])
    for k in ti.static(range(3)):
        n[k] = (w0 * nrm[i0, k] + w1 * nrm[i1, k] + w2 * nrm[i2, k]) / ws
    n = n / ti.max(n.norm(), 1e-30)
    if n.dot(fwd) > 0.0:                       # two-sided: the face the camera sees
        n = -n
    z = (w0 * hz[i0] + w1 * hz[i1] + w2 * hz[i2]) / ws
    nl = lut.shape[0]
    s = ti.min(ti.max((z - zlo) / (zhi - zlo), 0.0), 1.0) * (nl - 1)
    k0 = ti.min(ti.cast(s, ti.i32), nl - 2)
    f = s - k0
    shade = AMBIENT + DIFFUSE * ti.max(n.dot(light), 0.0)
    col = ti.Vector([0.0, 0.0, 0.0])
    for k in ti.static(range(3)):
        col[k] = shade * (lut[k0, k] + f * (lut[k0 + 1, k] - lut[k0, k]))
    return col


@ti.kernel
def rasterise(sx: _f64_1, sy: _f64_1, sd: _f64_1, nrm: _f64_2, hz: _f64_1,
              faces: _i32_2, n_faces: ti.i32,
              seg: _f64_2, n_seg: ti.i32, seg_col: _f64_2,
              light_x: ti.f64, light_y: ti.f64, light_z: ti.f64,
              fwd_x: ti.f64, fwd_y: ti.f64, fwd_z: ti.f64,
              lut: _f64_2, zlo: ti.f64, zhi: ti.f64, line_half_px: ti.f64,
              bg_r: ti.f64, bg_g: ti.f64, bg_b: ti.f64,
              depth: _i32_2, owner: _i32_2, img: _u8_3):
    """The surface view into ``img`` (rows, cols, 3); ``depth``, ``owner`` are scratch at
    SUPERSAMPLE times the resolution; vertex coordinates (sx, sy) and the
    segments' (col, row) are in sub-pixels.

    ``seg`` rows: col0, row0, depth0, col1, row1, depth1 of a line (the box's edges),
    then the box its pixels lie in (col_min, col_max, row_min, row_max);
    ``seg_col`` rows: r, g, b, opacity in front, opacity behind."""
    # top-level loops in order, one launch: Taichi puts a barrier between them
    rows = depth.shape[0]
    cols = depth.shape[1]
    light = ti.Vector([light_x, light_y, light_z])
    fwd = ti.Vector([fwd_x, fwd_y, fwd_z])
    for r, c in ti.ndrange(rows, cols):
        depth[r, c] = DEPTH_LEVELS
        owner[r, c] = NO_OWNER
    for t in range(n_faces):                   # (2) nearest depth
        r0, r1, c0, c1 = _triangle_box(sx, sy, faces, t, rows, cols)
        for r, c in ti.ndrange((r0, r1 + 1), (c0, c1 + 1)):
            inside, q = _covers(sx, sy, sd, faces, t, r, c)
            if inside:
                ti.atomic_min(depth[r, c], q)
    for t in range(n_faces):                   # (3) lowest index at that depth
        r0, r1, c0, c1 = _triangle_box(sx, sy, faces, t, rows, cols)
        for r, c in ti.ndrange((r0, r1 + 1), (c0, c1 + 1)):
            inside, q = _covers(sx, sy, sd, faces, t, r, c)
            if inside and q == depth[r, c]:
                ti.atomic_min(owner[r, c], t)
    ss = rows // img.shape[0]
    for r_out, c_out in ti.ndrange(img.shape[0], img.shape[1]):  # (4) shade, average down
        acc = ti.Vector([0.0, 0.0, 0.0])
        for a, b in ti.ndrange(ss, ss):
            acc += _sub_pixel(sx, sy, nrm, hz, faces, seg, n_seg, seg_col, light, fwd, lut,
                              zlo, zhi, line_half_px, bg_r, bg_g, bg_b, depth, owner,
                              r_out * ss + a, c_out * ss + b)
        for q3 in ti.static(range(3)):
            img[r_out, c_out, q3] = _to_u8(acc[q3] / (ss * ss))


@ti.func
def _sub_pixel(sx: ti.template(), sy: ti.template(), nrm: ti.template(), hz: ti.template(),
               faces: ti.template(), seg: ti.template(), n_seg, seg_col: ti.template(),
               light, fwd, lut: ti.template(), zlo, zhi, line_half_px, bg_r, bg_g, bg_b,
               depth: ti.template(), owner: ti.template(), r, c):
    """Colour of sub-pixel (r, c): the owning triangle's shade (or the background), then
    the lines over it, opaquer where they are in front of the surface."""
    px = c + 0.5
    py = r + 0.5
    col = ti.Vector([bg_r, bg_g, bg_b])
    d_surf = 2.0                               # (beyond the far plane: no surface here)
    if owner[r, c] != NO_OWNER:
        col = _shade(sx, sy, nrm, hz, faces, owner[r, c], px, py, light, fwd, lut, zlo,
                     zhi)
        d_surf = depth[r, c] / (DEPTH_LEVELS - 1.0)
    reach = line_half_px + 0.5
    for k in range(n_seg):
        # (the segment's box first: most sub-pixels are far from most lines)
        if seg[k, 6] < px and px < seg[k, 7] and seg[k, 8] < py and py < seg[k, 9]:
            ax = seg[k, 0]
            ay = seg[k, 1]
            bx = seg[k, 3]
            by = seg[k, 4]
            ex = bx - ax
            ey = by - ay
            s = ti.min(ti.max(((px - ax) * ex + (py - ay) * ey)
                              / ti.max(ex * ex + ey * ey, 1e-30), 0.0), 1.0)
            dist = ti.sqrt((ax + s * ex - px) ** 2 + (ay + s * ey - py) ** 2)
            cover = ti.min(ti.max(reach - dist, 0.0), 1.0)
            if cover > 0.0:
                d_line = seg[k, 2] + s * (seg[k, 5] - seg[k, 2])
                alpha = seg_col[k, 3] if d_line <= d_surf else seg_col[k, 4]
                lc = ti.Vector([seg_col[k, 0], seg_col[k, 1], seg_col[k, 2]])
                col = col + cover * alpha * (lc - col)
    return col


class SurfaceView:
    """The perspective panel of a 3-D frame: buffers and the camera allocated once.

    ``box`` = (W, D, H) [m]; ``shape`` = (rows, cols) of the panel in pixels;
    ``background``: RGB of the empty panel."""

    def __init__(self, box, shape, background, extra_segments=()):
        self.box = tuple(float(b) for b in box)
        self.shape = (int(shape[0]), int(shape[1]))
        ss = SUPERSAMPLE
        sub_shape = (self.shape[0] * ss, self.shape[1] * ss)
        self.camera = Camera.looking_at_box(self.box, sub_shape)
        self.background = np.asarray(background, np.float64)
        self.lut = height_lut()
        self._depth = np.zeros(sub_shape, np.int32)
        self._owner = np.zeros(sub_shape, np.int32)
        self.img = np.zeros(self.shape + (3,), np.uint8)
        # light from above, from the camera's left and a little from its side: the two
        # flanks of a spike or a bubble differ, so the relief reads without a colour
        cam = self.camera
        light = 0.8 * np.array([0.0, 0.0, 1.0]) - 0.3 * cam.forward - 0.55 * cam.right
        self.light = light / np.linalg.norm(light)
        # the box's edges (and any extra lines, e.g. the mid-plane) as projected segments
        segs, cols = [], []
        for (a, b) in box_edges(self.box):
            segs.append((a, b))
            cols.append((*BOX_EDGE, EDGE_ALPHA_FRONT, EDGE_ALPHA_BEHIND))
        for (a, b), rgb, front, behind in extra_segments:
            segs.append((a, b))
            cols.append((*rgb, front, behind))
        ends = np.array(segs, np.float64)                  # (n, 2, 3)
        c0, r0, d0 = cam.project(ends[:, 0])
        c1, r1, d1 = cam.project(ends[:, 1])
        reach = 0.5 * EDGE_WIDTH_PX * SUPERSAMPLE + 1.0
        self._seg = np.ascontiguousarray(np.stack(
            [c0, r0, d0, c1, r1, d1, np.minimum(c0, c1) - reach, np.maximum(c0, c1) + reach,
             np.minimum(r0, r1) - reach, np.maximum(r0, r1) + reach], axis=1))
        self._seg_col = np.ascontiguousarray(np.array(cols, np.float64))

    def render(self, vertices, faces, z_range) -> np.ndarray:
        """The panel (internal buffer, reused next call) of the mesh, coloured by height
        over ``z_range`` = (lo, hi) [m]."""
        v = np.asarray(vertices, np.float64).reshape(-1, 3)
        f = np.ascontiguousarray(np.asarray(faces, np.int32).reshape(-1, 3))
        n_faces = len(f)
        if n_faces == 0 or len(v) == 0:       # kernels want non-empty arrays
            v = np.zeros((3, 3))
            f = np.zeros((1, 3), np.int32)
            n_faces = 0
        col, row, dep = self.camera.project(v)
        nrm = np.ascontiguousarray(vertex_normals(v, f) if n_faces else np.zeros_like(v))
        lo, hi = float(z_range[0]), float(z_range[1])
        fw, li, bg = self.camera.forward, self.light, self.background
        rasterise(np.ascontiguousarray(col), np.ascontiguousarray(row),
                  np.ascontiguousarray(dep), nrm, np.ascontiguousarray(v[:, 2]),
                  f, n_faces, self._seg, len(self._seg), self._seg_col,
                  li[0], li[1], li[2], fw[0], fw[1], fw[2], self.lut, lo, hi,
                  0.5 * EDGE_WIDTH_PX * SUPERSAMPLE, bg[0], bg[1], bg[2],
                  self._depth, self._owner, self.img)
        return self.img

    def to_pixel(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) in the panel's pixels of world points [m] (for tests and labels)."""
        c, r, _ = self.camera.project(points)
        return r / SUPERSAMPLE, c / SUPERSAMPLE
