"""Snapshot export for ParaView / VisIt: VTK XML PolyData (``.vtp``) + a ``.pvd`` index.

With ``output.vtk: true`` every snapshot is also written as ::

    RUN_DIR/vtk/snapshot_t<T>.vtp   the fluid particles as vertices (z = 0 in 2-D), with
                                    point data phase (Int32: 0 light, 1 heavy), velocity
                                    (3 components, m/s, vz = 0 in 2-D) and pressure (Pa);
                                    field data TimeValue = t*
    RUN_DIR/vtk/snapshots.pvd       a time-series index of every .vtp in the folder
                                    (rewritten after each snapshot; open this one in ParaView)

The files are written here with numpy and the standard library rather than with meshio:
meshio (5.3.x) reads and writes VTK XML *UnstructuredGrid* (``.vtu``) and legacy ``.vtk``
but has no PolyData (``.vtp``) support at all.  The format is the one documented in
"VTK File Formats" (XML, ``format="binary"``: each DataArray is base64 of a UInt64 byte
count followed by the raw little-endian values), readable by VTK's
vtkXMLPolyDataReader, ParaView and VisIt.  Both files are written atomically (temporary
file + os.replace, through :func:`rti_taichi.io.output.write_text`).
"""
from __future__ import annotations

import base64
import math
import re
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..config.names import time_label
from . import output

_VTK_TYPES = {np.dtype("<f8"): "Float64", np.dtype("<f4"): "Float32",
              np.dtype("<i4"): "Int32", np.dtype("<i8"): "Int64", np.dtype("<u1"): "UInt8"}
_SNAP_RE = re.compile(r"^snapshot_t(.+)\.vtp$")


def snapshot_name(t_star: float) -> str:
    """File name of the snapshot at ``t_star`` (config.names.time_label, as snapshots/*.npz)."""
    return f"snapshot_t{time_label(t_star)}.vtp"


def _data_array(name: str, values: np.ndarray, components: int = 1, tuples: bool = False) -> str:
    values = np.ascontiguousarray(values)
    if values.dtype.byteorder == ">" or values.dtype not in _VTK_TYPES:
        # canonical little-endian of the same kind
        kind = {"f": "<f8", "i": "<i8", "u": "<i8", "b": "<u1"}[values.dtype.kind]
        values = values.astype(kind)
    raw = values.tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    comp = f' NumberOfComponents="{components}"' if components > 1 else ""
    if tuples:  # FieldData arrays must state their length
        comp += f' NumberOfTuples="{len(values) // components}"'
    return (f'<DataArray type="{_VTK_TYPES[values.dtype]}" Name={quoteattr(name)}{comp} '
            f'format="binary">{payload}</DataArray>')


def polydata_xml(arrays: dict, t_star: float) -> str:
    """The ``.vtp`` document for one particle state: arrays x, y, vx, vy, p, phase, and in
    3-D z and vz (the third coordinate and velocity component; without them both are 0,
    the plane z = 0 of a 2-D run)."""
    three_d = arrays.get("z") is not None
    names = ("x", "y", "vx", "vy", "p", "phase") + (("z", "vz") if three_d else ())
    for name in names:
        if arrays.get(name) is None:
            raise ValueError(f"write_snapshot_vtp: no array {name!r} (a 3-D state has z "
                             f"and vz)")
    x = np.asarray(arrays["x"], dtype="<f8")
    n = x.shape[0] if x.ndim == 1 else -1
    for name in names:
        a = np.asarray(arrays[name])
        if a.ndim != 1 or a.shape[0] != n:
            raise ValueError(f"write_snapshot_vtp: array {name!r} has shape {a.shape}; "
                             f"every array is one value per particle, as x "
                             f"{np.shape(arrays['x'])}")
    phase_in = np.asarray(arrays["phase"])
    if phase_in.dtype.kind not in "iub" and not np.array_equal(phase_in, np.rint(phase_in)):
        raise ValueError("write_snapshot_vtp: phase must be whole numbers (0 light, 1 "
                         "heavy)")
    points = np.zeros((n, 3), dtype="<f8")
    points[:, 0] = x
    points[:, 1] = np.asarray(arrays["y"], dtype="<f8")
    velocity = np.zeros((n, 3), dtype="<f8")
    velocity[:, 0] = np.asarray(arrays["vx"], dtype="<f8")
    velocity[:, 1] = np.asarray(arrays["vy"], dtype="<f8")
    if three_d:
        points[:, 2] = np.asarray(arrays["z"], dtype="<f8")
        velocity[:, 2] = np.asarray(arrays["vz"], dtype="<f8")
    pressure = np.asarray(arrays["p"], dtype="<f8")
    phase = np.asarray(arrays["phase"]).astype("<i4")
    ids = np.arange(n, dtype="<i8")
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        "<PolyData>",
        "<FieldData>",
        _data_array("TimeValue", np.array([t_star], dtype="<f8"), tuples=True),
        "</FieldData>",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" NumberOfLines="0" '
        f'NumberOfStrips="0" NumberOfPolys="0">',
        '<PointData Scalars="phase" Vectors="velocity">',
        _data_array("phase", phase),
        _data_array("velocity", velocity, 3),
        _data_array("pressure", pressure),
        "</PointData>",
        "<Points>",
        _data_array("Points", points, 3),
        "</Points>",
        "<Verts>",
        _data_array("connectivity", ids),
        _data_array("offsets", ids + 1),
        "</Verts>",
        "</Piece>",
        "</PolyData>",
        "</VTKFile>",
        "",
    ]
    return "\n".join(lines)


def pvd_xml(entries: list[tuple[float, str]]) -> str:
    """A ParaView collection of (time, relative file name) entries, sorted by time."""
    rows = [f'<DataSet timestep="{t!r}" group="" part="0" file={quoteattr(f)}/>'
            for t, f in sorted(entries)]
    return "\n".join(['<?xml version="1.0"?>',
                      '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                      "<Collection>", *rows, "</Collection>", "</VTKFile>", ""])


def _time_of(name: str) -> float | None:
    m = _SNAP_RE.match(name)
    if not m:
        return None
    try:
        t = float(m.group(1))
    except ValueError:
        return None
    return t if math.isfinite(t) else None


def write_pvd(vtk_dir: Path) -> Path:
    """(Re)write ``snapshots.pvd`` listing every snapshot_t*.vtp in ``vtk_dir``.

    Built from the folder's contents, so a resumed run's index also lists the snapshots
    written before the interruption."""
    vtk_dir = Path(vtk_dir)
    entries = []
    for f in vtk_dir.glob("snapshot_t*.vtp"):
        t = _time_of(f.name)
        if t is not None:
            entries.append((t, f.name))
    path = vtk_dir / "snapshots.pvd"
    output.write_text(path, pvd_xml(entries))
    return path


def write_snapshot_vtp(run_dir, t_star: float, arrays: dict) -> Path:
    """Write ``RUN_DIR/vtk/snapshot_t<T>.vtp`` and rewrite ``RUN_DIR/vtk/snapshots.pvd``.

    ``t_star`` is the scheduled snapshot time (it names the file and is the time in the
    index); ``arrays`` has numpy arrays x, y, vx, vy, p, phase of the fluid particles,
    and z, vz in 3-D (z vertical there; the file's points are then (x, y, z))."""
    vtk_dir = Path(run_dir) / "vtk"
    path = vtk_dir / snapshot_name(t_star)
    text = polydata_xml(arrays, float(t_star))
    output.refuse_foreign(vtk_dir / "snapshots.pvd")   # all or nothing: before the .vtp
    output.write_text(path, text)
    write_pvd(vtk_dir)
    return path
