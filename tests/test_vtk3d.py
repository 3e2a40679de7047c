"""3-D snapshots as VTK XML PolyData: points (x, y, z) and velocity (vx, vy, vz); the
2-D documents unchanged.  Decoded with tests/test_vtk.py's reader (independent of the
writer)."""
import hashlib

import numpy as np
import pytest

from rti_taichi.io.vtk import polydata_xml, write_snapshot_vtp
from tests.test_vtk import read_pvd, read_vtp


def _state(n=60, three_d=True):
    s = np.linspace(0.0, 1.0, n)
    arrays = dict(x=s, y=s[::-1] * 0.5, vx=np.sin(7 * s), vy=np.cos(5 * s), p=s ** 2,
                  phase=(s > 0.4).astype(np.int8))
    if three_d:
        arrays.update(z=2.0 * s ** 3, vz=-np.sin(3 * s))
    return arrays


def test_3d_snapshot_has_three_real_coordinates(tmp_path):
    arrays = _state()
    path = write_snapshot_vtp(tmp_path, 0.5, arrays)
    d = read_vtp(path)
    n = len(arrays["x"])
    assert d["n_points"] == d["n_verts"] == n
    assert d["points"].shape == (n, 3) and d["velocity"].shape == (n, 3)
    for k, name in enumerate("xyz"):
        np.testing.assert_array_equal(d["points"][:, k], arrays[name])
        np.testing.assert_array_equal(d["velocity"][:, k], arrays["v" + name])
    assert np.ptp(d["points"][:, 2]) > 0
    np.testing.assert_array_equal(d["pressure"], arrays["p"])
    np.testing.assert_array_equal(d["phase"], arrays["phase"])
    assert read_pvd(tmp_path / "vtk" / "snapshots.pvd") == [(0.5, "snapshot_t0.5.vtp")]


def test_2d_document_is_unchanged():
    """The document of a 2-D state, byte for byte as before 3-D support (digest taken from
    the writer before the change), and the same as a 3-D state with z = vz = 0."""
    arrays = _state(three_d=False)
    doc = polydata_xml(arrays, 0.25)
    assert hashlib.sha256(doc.encode()).hexdigest() == (
        "11d65e0de5ba181678e3646f86f4feac3c758529286e192818d269a51807e3a9")
    zero = dict(arrays, z=np.zeros(len(arrays["x"])), vz=np.zeros(len(arrays["x"])))
    assert polydata_xml(zero, 0.25) == doc


def test_3d_without_vz_is_refused():
    arrays = _state()
    del arrays["vz"]
    with pytest.raises(ValueError, match="vz"):
        polydata_xml(arrays, 0.0)
    arrays = _state()
    arrays["z"] = arrays["z"][:-1]
    with pytest.raises(ValueError, match="'z'"):
        polydata_xml(arrays, 0.0)


def test_arrays_of_the_wrong_shape_or_kind_are_refused():
    """(p of shape (n, 2) was written as 2n values under NumberOfPoints n; a phase of
    0.6 became 0; a missing x was a KeyError)"""
    for name, value, message in (("p", lambda a: np.zeros((len(a["x"]), 2)), "'p' has shape"),
                                 ("phase", lambda a: np.full(len(a["x"]), 0.6),
                                  "whole numbers"),
                                 ("x", lambda a: None, "no array 'x'")):
        arrays = _state()
        arrays[name] = value(arrays)
        with pytest.raises(ValueError, match=message):
            polydata_xml(arrays, 0.0)
    arrays = _state()
    arrays["phase"] = arrays["phase"].astype(float)         # whole floats are fine
    polydata_xml(arrays, 0.0)


def test_a_users_index_stops_the_snapshot_before_it_is_written(tmp_path):
    from rti_taichi.io.output import DataError
    from rti_taichi.io.runfolder import write_marker

    write_marker(tmp_path)
    (tmp_path / "vtk").mkdir()
    (tmp_path / "vtk" / "snapshots.pvd").write_text("my index\n")
    with pytest.raises(DataError, match="snapshots.pvd"):
        write_snapshot_vtp(tmp_path, 1.0, _state())
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == ["snapshots.pvd"]
