"""Snapshot export as VTK XML PolyData (.vtp) with a .pvd time-series index.

meshio (5.3) has no PolyData reader, so the file is decoded here independently of the
writer, straight from the VTK XML format (base64 of a UInt64 byte count + raw values);
if the ``vtk`` package is installed, VTK's own vtkXMLPolyDataReader reads it too.
"""
import base64
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from rti_taichi.io.vtk import write_snapshot_vtp

DTYPES = {"Float64": "<f8", "Float32": "<f4", "Int32": "<i4", "Int64": "<i8", "UInt8": "<u1"}


def read_vtp(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData" and root.get("header_type") == "UInt64"
    assert root.get("byte_order") == "LittleEndian"
    piece = root.find("PolyData/Piece")

    def decode(da):
        raw = base64.b64decode(da.text.strip())
        nbytes = int(np.frombuffer(raw[:8], "<u8")[0])
        values = np.frombuffer(raw[8:8 + nbytes], DTYPES[da.get("type")])
        nc = int(da.get("NumberOfComponents", "1"))
        return values.reshape(-1, nc) if nc > 1 else values

    out = {"n_points": int(piece.get("NumberOfPoints")), "n_verts": int(piece.get("NumberOfVerts")),
           "points": decode(piece.find("Points/DataArray"))}
    for da in piece.findall("PointData/DataArray"):
        out[da.get("Name")] = decode(da)
    for da in piece.findall("Verts/DataArray"):
        out["verts_" + da.get("Name")] = decode(da)
    for da in root.findall("PolyData/FieldData/DataArray"):
        out[da.get("Name")] = decode(da)
    return out


def read_pvd(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


@pytest.fixture(scope="module")
def vtk_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("vtk") / "run"
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--no-render", "--quiet",
                          "-o", str(out), "--set", "resolution.nx=16", "--set", "time.t_end=0.2",
                          "--set", "output.every=0.1", "--set", "output.snapshot_times=[0.1, 0.2]",
                          "--set", "output.vtk=true"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return out


def test_run_writes_vtp_snapshots_and_pvd_index(vtk_run):
    vtk_dir = vtk_run / "vtk"
    assert sorted(p.name for p in vtk_dir.iterdir()) == [
        "snapshot_t0.1.vtp", "snapshot_t0.2.vtp", "snapshots.pvd"]   # no temporary left
    assert read_pvd(vtk_dir / "snapshots.pvd") == [(0.1, "snapshot_t0.1.vtp"),
                                                    (0.2, "snapshot_t0.2.vtp")]
    snap = np.load(vtk_run / "snapshots" / "snapshot_t0.2.npz")
    d = read_vtp(vtk_dir / "snapshot_t0.2.vtp")
    n = 16 * 32
    assert d["n_points"] == d["n_verts"] == n == len(snap["x"])
    assert d["points"].shape == (n, 3) and d["velocity"].shape == (n, 3)
    np.testing.assert_array_equal(d["points"][:, 0], snap["x"])
    np.testing.assert_array_equal(d["points"][:, 1], snap["y"])
    assert np.all(d["points"][:, 2] == 0) and np.all(d["velocity"][:, 2] == 0)
    np.testing.assert_array_equal(d["velocity"][:, 0], snap["vx"])
    np.testing.assert_array_equal(d["velocity"][:, 1], snap["vy"])
    np.testing.assert_array_equal(d["pressure"], snap["p"])
    np.testing.assert_array_equal(d["phase"], snap["phase"])
    assert set(np.unique(d["phase"])) == {0, 1}
    np.testing.assert_array_equal(d["verts_connectivity"], np.arange(n))
    np.testing.assert_array_equal(d["verts_offsets"], np.arange(1, n + 1))
    assert d["TimeValue"][0] == pytest.approx(0.2)


def test_vtk_library_reads_the_file(vtk_run):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(vtk_run / "vtk" / "snapshot_t0.1.vtp"))
    reader.Update()
    poly = reader.GetOutput()
    snap = np.load(vtk_run / "snapshots" / "snapshot_t0.1.npz")
    assert poly.GetNumberOfPoints() == len(snap["x"]) and poly.GetNumberOfVerts() == len(snap["x"])
    pd = poly.GetPointData()
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("pressure")), snap["p"])
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("phase")), snap["phase"])
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("velocity"))[:, 1], snap["vy"])


def test_pvd_is_rebuilt_from_the_folder(tmp_path):
    from rti_taichi.io.runfolder import write_marker
    write_marker(tmp_path)   # a run folder: its own files may be rewritten (io/output.py)
    n = 5
    arrays = {"x": np.linspace(0, 1, n), "y": np.ones(n), "vx": np.zeros(n), "vy": np.zeros(n),
              "p": np.arange(n, dtype=float), "phase": np.array([0, 1, 0, 1, 1], np.int32)}
    write_snapshot_vtp(tmp_path, 2.0, arrays)
    write_snapshot_vtp(tmp_path, 0.5, arrays)
    write_snapshot_vtp(tmp_path, 2.0, arrays)   # rewritten, not duplicated
    assert read_pvd(tmp_path / "vtk" / "snapshots.pvd") == [(0.5, "snapshot_t0.5.vtp"),
                                                             (2.0, "snapshot_t2.vtp")]
    assert read_vtp(tmp_path / "vtk" / "snapshot_t2.vtp")["pressure"].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match=r"'p' has shape \(4,\)"):
        write_snapshot_vtp(tmp_path, 1.0, dict(arrays, p=np.zeros(4)))
