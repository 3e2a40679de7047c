"""Triangulated surfaces as binary PLY (``.ply``): the 3-D runs' ``interface_t<T>.ply``.

The format is Greg Turk's "PLY polygon file format" (Stanford, 1994), as read by
ParaView, VisIt, MeshLab, Blender, trimesh and meshio::

    ply
    format binary_little_endian 1.0
    comment <free text, one line each>
    element vertex N
    property float x            (float32, m)
    property float y
    property float z
    element face F
    property list uchar int vertex_indices
    end_header
    N x 12 bytes of vertices, then F x 13 bytes of faces (uint8 count 3 + 3 int32)

float32 vertices: the surfaces live in boxes of a few metres, so float32 keeps them to
about 1e-7 m, far below the grid spacing they were extracted at; it is also the type every
PLY reader takes.  Written atomically through
:func:`rti_taichi.io.output.atomic_write_bytes` (so a user's file is never overwritten).  :func:`read_ply` reads what
:func:`write_ply` writes, and the common binary-little-endian variants of other writers
(float or double vertices with extra scalar properties, triangle faces with
uchar/ushort/int/uint counts and int/uint indices); anything else -- ASCII or
big-endian files, polygons other than triangles, other elements -- is refused with a
one-line :class:`~rti_taichi.io.output.DataError` rather than misread.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from . import output

MAGIC = b"ply\n"
END_HEADER = b"end_header\n"
# the longest header a PLY of ours or of the usual writers has is a few hundred bytes;
# a file with no end_header within this many is not a PLY (or a hostile one)
MAX_HEADER_BYTES = 1 << 16

_SCALAR = {  # PLY type names (both spellings) -> little-endian NumPy types
    "char": "<i1", "int8": "<i1", "uchar": "<u1", "uint8": "<u1",
    "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2",
    "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}
_FACE_DTYPE = np.dtype([("n", "<u1"), ("v", "<i4", (3,))])   # packed: 13 bytes


def ply_bytes(vertices, faces, comments: tuple[str, ...] = ()) -> bytes:
    """The bytes of a binary little-endian PLY of a triangle mesh.

    ``vertices``: (N, 3) coordinates [m]; ``faces``: (F, 3) vertex indices (0-based);
    ``comments``: header comment lines (no newlines)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.size == 0:
        v = v.reshape(0, 3)
    if f.size == 0:
        f = f.reshape(0, 3).astype(np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an (N, 3) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be an (F, 3) array of triangles, got shape {f.shape}")
    if f.dtype.kind not in "iu":
        raise ValueError(f"faces must be integer vertex indices, got {f.dtype}")
    if not np.isfinite(v).all():
        raise ValueError(f"{int((~np.isfinite(v)).any(axis=1).sum())} vertices are not "
                         f"finite")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces index vertices 0..{len(v) - 1}, got {f.min()}..{f.max()}")
    head = ["ply", "format binary_little_endian 1.0"]
    for c in comments:
        if "\n" in c or "\r" in c:
            raise ValueError("a PLY comment is one line")
        head.append(f"comment {c}")
    head += [f"element vertex {len(v)}", "property float x", "property float y",
             "property float z", f"element face {len(f)}",
             "property list uchar int vertex_indices", "end_header", ""]
    face_rec = np.empty(len(f), _FACE_DTYPE)
    face_rec["n"] = 3
    face_rec["v"] = f
    return ("\n".join(head).encode("ascii") + v.astype("<f4").tobytes()
            + face_rec.tobytes())


def write_ply(path, vertices, faces, comments: tuple[str, ...] = ()) -> Path:
    """Write the mesh to ``path`` atomically (see :func:`ply_bytes`)."""
    return output.atomic_write_bytes(Path(path), ply_bytes(vertices, faces, comments))


# ---------------------------------------------------------------------- reading
def _read_bytes(path: Path) -> bytes:
    """The bytes of a regular file (DataError naming it otherwise, or if larger than
    any table this program reads back, :data:`rti_taichi.io.output.MAX_READ_BYTES`)."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise output.DataError(f"{path}: not a regular file, expected a PLY surface")
        if st.st_size > output.MAX_READ_BYTES:
            raise output.DataError(f"{path}: {st.st_size / 1e6:.0f} MB, more than any "
                                   f"surface this program writes")
        return path.read_bytes()
    except FileNotFoundError:
        raise output.DataError(f"{path}: PLY surface not found") from None
    except OSError as exc:
        raise output.DataError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _parse_header(path: Path, data: bytes):
    """(body offset, comments, [(element, count, properties)]) with properties a list of
    (name, dtype) for scalars or (name, (count dtype, index dtype)) for lists."""
    if data.startswith(b"ply\r\n"):
        raise output.DataError(f"{path}: a PLY header with CRLF line ends; only LF is read")
    if not data.startswith(MAGIC):
        raise output.DataError(f"{path}: not a PLY file (no 'ply' first line)")
    end = data.find(END_HEADER, 0, MAX_HEADER_BYTES)
    if end < 0:
        raise output.DataError(f"{path}: damaged PLY (no end_header)")
    try:
        lines = data[:end].decode("ascii").split("\n")[1:]
    except UnicodeDecodeError:
        raise output.DataError(f"{path}: damaged PLY (non-ASCII header)") from None
    comments, elements, fmt = [], [], None
    try:
        for line in lines:
            words = line.split()
            if not words or words[0] == "obj_info":
                continue
            if words[0] == "comment":
                comments.append(line[len("comment "):])
            elif words[0] == "format":
                fmt = words[1]
                if words[2] != "1.0":         # the only version of the format there is
                    raise ValueError(line)
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and words[1] == "list":
                elements[-1][2].append((words[4], (np.dtype(_SCALAR[words[2]]),
                                                   np.dtype(_SCALAR[words[3]]))))
            elif words[0] == "property":
                elements[-1][2].append((words[2], np.dtype(_SCALAR[words[1]])))
            else:
                raise ValueError(line)
    except (IndexError, KeyError, ValueError):
        raise output.DataError(f"{path}: damaged or unsupported PLY header line "
                               f"{line[:60]!r}") from None
    if fmt != "binary_little_endian":
        raise output.DataError(f"{path}: PLY format {fmt!r}; only binary_little_endian "
                               f"is read")
    return end + len(END_HEADER), comments, elements


def read_ply(path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(vertices (N, 3) float64 [m], faces (F, 3) int64, header comments) of a binary
    little-endian triangle-mesh PLY; DataError (one line naming the file) for anything
    else, a truncated file or an index out of range."""
    path = Path(path)
    data = _read_bytes(path)
    offset, comments, elements = _parse_header(path, data)
    vertices = np.zeros((0, 3))
    faces = np.zeros((0, 3), np.int64)
    for name, count, props in elements:
        if name == "vertex":
            if any(isinstance(t, tuple) for _, t in props) or \
                    not {"x", "y", "z"} <= {p for p, _ in props}:
                raise output.DataError(f"{path}: PLY vertices without scalar x, y, z")
            names = [p for p, _ in props]
            if len(set(names)) != len(names):
                raise output.DataError(f"{path}: PLY vertex property named twice")
            dt = np.dtype([(p, t) for p, t in props])
            rec = _records(path, data, offset, dt, count)
            vertices = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
        elif name == "face":
            if len(props) != 1 or not isinstance(props[0][1], tuple):
                raise output.DataError(f"{path}: PLY faces are not one list property")
            tn, ti = props[0][1]
            dt = np.dtype([("n", tn), ("v", ti, (3,))])
            rec = _records(path, data, offset, dt, count)
            if count and np.any(rec["n"] != 3):
                raise output.DataError(f"{path}: PLY faces other than triangles (not read)")
            faces = rec["v"].astype(np.int64)
        else:
            raise output.DataError(f"{path}: PLY element {name!r} (only vertex, face)")
        offset += dt.itemsize * count
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise output.DataError(f"{path}: damaged PLY (a face indexes a missing vertex)")
    return vertices, faces, comments


def _records(path: Path, data: bytes, offset: int, dt: np.dtype, count: int) -> np.ndarray:
    if count < 0 or offset + dt.itemsize * count > len(data):
        raise output.DataError(f"{path}: truncated PLY ({len(data)} bytes, the header "
                               f"declares more)")
    return np.frombuffer(data, dt, count, offset)
