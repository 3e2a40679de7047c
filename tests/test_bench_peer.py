"""benchmarks/peer_gerris.py (bench.py --peer gerris, issue 16), without Gerris installed."""
import importlib.util
import math
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location("peer_gerris", BENCH / "peer_gerris.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("peer_gerris", mod)
    spec.loader.exec_module(mod)
    return mod


# OutputScalarStats lines as gerris2D 1.3.2 writes them for V_L6.gfs: no header line, the
# name is the expression cut to "(T...", then "time: %g min: %10.3e avg: %10.3e | %10.3e
# max: %10.3e"
SPIKE = """\
(T... time: 0 min:  8.516e-01 avg:  5.721e+00 |  4.285e+00 max:  1.000e+01
(T... time: 0.99 min:  7.000e-01 avg:  5.100e+00 |  4.800e+00 max:  1.000e+01
(T... time: 1 min:  6.900e-01 avg:  5.100e+00 |  4.800e+00 max:  1.000e+01
(T... time: 2 min:  4.000e-01 avg:  5.100e+00 |  4.800e+00 max:  1.000e+01
(T... time: 3.5 min:  1.000e-01 avg:  5.100e+00 |  4.800e+00 max:  1.000e+01
(T... time: 4.5 min:  1.000e+01 avg:  1.000e+01 |  0.000e+00 max:  1.000e+01
"""


def test_parse_spike(peer, tmp_path):
    f = tmp_path / "spike.dat"
    f.write_text("# a comment line is skipped\n" + SPIKE + "\n")
    rows = peer.parse_spike(f)
    assert [t for t, _ in rows] == [0.0, 0.99, 1.0, 2.0, 3.5, 4.5]
    assert rows[2] == (1.0, 0.69)
    assert math.isnan(rows[-1][1])          # the sentinel 10: no heavy cell
    tips = peer.tips_at(rows)
    assert tips["1"] == 0.69 and tips["2"] == 0.4
    assert tips["3"] == pytest.approx(0.2)  # interpolated between t 2 and 3.5
    assert tips["4"] is None                # next to the NaN


def test_parse_spike_rejects_other_files(peer, tmp_path):
    f = tmp_path / "spike.dat"
    f.write_text("0.0 1.0 2.0\n")
    with pytest.raises(ValueError, match="spike.dat:1"):
        peer.parse_spike(f)


def test_tip_difference(peer):
    a = {"1": 0.7, "2": 0.4, "3": None, "4": 0.1}
    b = {"1": 0.69, "2": 0.5, "3": 0.3, "4": None}
    d, at = peer.max_tip_difference(a, b)
    assert d == pytest.approx(0.1) and at == "2"
    assert peer.max_tip_difference({"1": None}, b) == (None, None)


def test_parse_log(peer):
    log = ("step:       0 t:      0.00000000 dt:  1.000000e-03\n"
           "step:     100 t:      0.31250000 dt:  3.125000e-03 cpu:      1.00000000 "
           "real:      1.00000000\n"
           "Timing summary: 1500 timesteps 1e+05 node.timestep/s\n"
           "  timestep:\n"
           "      min:     0.010 avg:     0.020         |   0.001 max:     0.040\n"
           "  domain size:\n"
           "      min:      2000 avg:      2500         |     100 max:      3000\n")
    out = peer.parse_log(log)
    assert out["steps"] == 1500 and out["timestep_cpu_s"] == 30.0
    assert (out["cells_min"], out["cells_mean"], out["cells_max"]) == (2000, 2500, 3000)
    assert out["last_output_step"] == 100
    assert peer.parse_log("") == {}


def test_set_end_time(peer):
    text = peer.DEFAULT_INPUT.read_text()
    assert "Time { end = 5 }" in text
    assert "Time { end = 2.5 }" in peer.set_end_time(text, 2.5)
    with pytest.raises(ValueError):
        peer.set_end_time("GfsSimulation {}", 1.0)


def test_gerris_not_installed(peer, monkeypatch, capsys):
    monkeypatch.setenv("PATH", "")
    assert peer.find_gerris() is None
    out = capsys.readouterr().out.strip()
    assert out.splitlines() == [out]        # one line
    assert out.startswith("gerris2D not found: apt-get install -y gerris openmpi-bin")
