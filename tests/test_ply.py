"""Binary PLY surfaces (rti_taichi.io.ply) and the 3-D runs' interface_t<T>.ply.

The reader is checked on files made here byte by byte from the PLY specification (not
only on the writer's own output), so the two cannot share a misreading."""
import struct

import numpy as np
import pytest

from rti_taichi.analysis.interface import (interface_surface, read_interface_ply,
                                           write_interface_ply)
from rti_taichi.io.output import DataError
from rti_taichi.io.ply import ply_bytes, read_ply, write_ply


def _mesh(seed=0, nv=40, nf=70):
    rng = np.random.default_rng(seed)
    return rng.random((nv, 3)) * [1.0, 1.0, 2.0], rng.integers(0, nv, (nf, 3))


def test_round_trip_and_layout(tmp_path):
    v, f = _mesh()
    path = write_ply(tmp_path / "s.ply", v, f, comments=("made by a test", "t* = 1.5"))
    data = path.read_bytes()
    head, body = data.split(b"end_header\n", 1)
    assert head.startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert len(body) == 12 * len(v) + 13 * len(f)          # float32 xyz; uint8 3 + 3 int32
    first = struct.unpack("<3f", body[:12])
    np.testing.assert_array_equal(first, v[0].astype(np.float32))
    face0 = body[12 * len(v):12 * len(v) + 13]
    assert face0[0] == 3 and struct.unpack("<3i", face0[1:]) == tuple(f[0])
    rv, rf, comments = read_ply(path)
    np.testing.assert_array_equal(rv, v.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(rf, f)
    assert comments == ["made by a test", "t* = 1.5"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.ply"]   # no temporary left


def test_empty_mesh_round_trips(tmp_path):
    path = write_ply(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3), int))
    v, f, _ = read_ply(path)
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_reads_another_writers_variant(tmp_path):
    """double vertices with an extra property, uint8/int32 spellings, an obj_info line."""
    v, f = _mesh(1, nv=5, nf=3)
    head = ("ply\nformat binary_little_endian 1.0\nobj_info from elsewhere\n"
            f"element vertex {len(v)}\nproperty double x\nproperty double y\n"
            "property double z\nproperty float quality\n"
            f"element face {len(f)}\nproperty list uint8 uint32 vertex_indices\n"
            "end_header\n").encode()
    rec = np.zeros(len(v), [("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("q", "<f4")])
    rec["x"], rec["y"], rec["z"], rec["q"] = v[:, 0], v[:, 1], v[:, 2], 7.0
    frec = np.zeros(len(f), [("n", "u1"), ("v", "<u4", (3,))])
    frec["n"], frec["v"] = 3, f
    path = tmp_path / "other.ply"
    path.write_bytes(head + rec.tobytes() + frec.tobytes())
    rv, rf, _ = read_ply(path)
    np.testing.assert_array_equal(rv, v)                    # doubles kept exactly
    np.testing.assert_array_equal(rf, f)


@pytest.mark.parametrize("damage, message", [
    (lambda d: d[:-5], "truncated"),
    (lambda d: d.replace(b"binary_little_endian", b"ascii", 1), "format"),
    (lambda d: d.replace(b"end_header", b"end_hexder", 1), "end_header"),
    (lambda d: b"PK" + d, "not a PLY"),
    (lambda d: d.replace(b"element face", b"element edge", 1), "element"),
    (lambda d: d.replace(b"property float z", b"property float z\nproperty float z", 1),
     "named twice"),
])
def test_damaged_files_are_refused_in_one_line(tmp_path, damage, message):
    v, f = _mesh(2, nv=6, nf=4)
    path = tmp_path / "d.ply"
    path.write_bytes(damage(ply_bytes(v, f)))
    with pytest.raises(DataError, match=message) as err:
        read_ply(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_quads_and_bad_indices_are_refused(tmp_path):
    v, f = _mesh(3, nv=6, nf=4)
    data = bytearray(ply_bytes(v, f))
    body = data.index(b"end_header\n") + len(b"end_header\n") + 12 * len(v)
    quad = bytes(data)
    quad = quad[:body] + b"\x04" + quad[body + 1:]
    (tmp_path / "q.ply").write_bytes(quad)
    with pytest.raises(DataError, match="triangles"):
        read_ply(tmp_path / "q.ply")
    data[body + 1:body + 5] = struct.pack("<i", 99)         # vertex 99 of 6
    (tmp_path / "i.ply").write_bytes(bytes(data))
    with pytest.raises(DataError, match="missing vertex"):
        read_ply(tmp_path / "i.ply")
    with pytest.raises(DataError, match="not found"):
        read_ply(tmp_path / "none.ply")
    with pytest.raises(ValueError):
        ply_bytes(v, [[0, 1, 6]])                           # the writer checks too


def test_a_users_file_is_never_replaced(tmp_path):
    path = tmp_path / "mine.ply"
    path.write_bytes(b"user data")
    # outside a run folder there is no manifest: the message says so, not "not ours"
    with pytest.raises(DataError, match="outside a run folder rti-taichi never replaces"):
        write_ply(path, *_mesh())
    assert path.read_bytes() == b"user data"


@pytest.mark.parametrize("vertices, faces, message", [
    (np.random.default_rng(0).random((6, 3)), [[0, 1, 2, 3], [1, 2, 3, 4], [2, 3, 4, 5]],
     r"faces must be an \(F, 3\) array"),            # quads were cut into wrong triangles
    (np.random.default_rng(0).random((6, 2)), [[0, 1, 2]], r"vertices must be an \(N, 3\)"),
    (np.random.default_rng(0).random((6, 3)), [[0, 1, 1.7]], "integer vertex indices"),
    (np.array([[np.nan, 0, 0], [0, 0, 0], [1, 1, 1]]), [[0, 1, 2]], "not finite"),
])
def test_the_writer_refuses_what_it_would_reshape(vertices, faces, message):
    with pytest.raises(ValueError, match=message):
        ply_bytes(vertices, faces)


@pytest.mark.parametrize("damage, message", [
    (lambda d: d.replace(b"binary_little_endian 1.0", b"binary_little_endian 9.9", 1),
     "header line 'format binary_little_endian 9.9'"),
    (lambda d: d.replace(b"\n", b"\r\n", d.index(b"end_header") // 4), "CRLF"),
])
def test_header_version_and_line_ends(tmp_path, damage, message):
    path = tmp_path / "h.ply"
    path.write_bytes(damage(ply_bytes(*_mesh())))
    with pytest.raises(DataError, match=message):
        read_ply(path)


def test_interface_ply_is_the_surface(tmp_path):
    n, a = 12, 0.15
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    X, Y, Z = np.meshgrid(g, g, (np.arange(2 * n) + 0.5) * dx, indexing="ij")
    x, y, z = X.ravel(), Y.ravel(), Z.ravel()
    phase = (z > 1 - a * np.cos(2 * np.pi * x) * np.cos(2 * np.pi * y)).astype(np.int32)
    box = (1.0, 1.0, 2.0)
    path = write_interface_ply(tmp_path / "interface_t1.ply", x, y, z, phase, box, dx, dx,
                               t_star=1.0)
    v, f = read_interface_ply(path)
    ev, ef = interface_surface(x, y, z, phase, box, dx, dx, refine=2)
    assert len(f) > 100
    np.testing.assert_array_equal(f, ef)
    np.testing.assert_allclose(v, ev, atol=1e-6)            # float32 in the file
    _, _, comments = read_ply(path)
    assert any("box W D H = 1 1 2 m" in c for c in comments)
    assert any(c == "t* = 1" for c in comments)
