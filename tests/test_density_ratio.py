"""The seed paper's density-ratio and Bond-number studies at 60x120 (slow).

Runs configs/rti_bo100_r{2,5,10,100}.yaml (Re 300, Bo 100) to t* = 5 or until the spike
reaches the bottom wall, and ratio 2 at Bo = 20 (below the critical (2 pi)^2 = 39.5).
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rti_taichi.io import checkpoint

from rti_taichi.io import output
from rti_taichi.analysis.growth import AMPLITUDE_COLUMN, fit_rows
from rti_taichi.isph.cases import initial_state
from rti_taichi.config import load_config
from rti_taichi.isph.diagnostics import isolated_particles

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
RATIOS = (2, 5, 10, 100)


def _run(out: Path, config: Path, *overrides) -> Path:
    cmd = [sys.executable, "-m", "rti_taichi", "run", str(config), "--quiet", "--no-render",
           "-o", str(out)]
    for o in overrides:
        cmd += ["--set", o]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    assert res.returncode == 0, res.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def ratio_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("ratios")
    return {r: _run(base / f"r{r}", CONFIGS / f"rti_bo100_r{r}.yaml") for r in RATIOS}


def _growth(run: Path) -> float:
    cfg = load_config(run / "config.yaml")
    rows = output.read_csv(run / "diagnostics.csv")
    return fit_rows(cfg, rows)["n"] * cfg.derived().time_unit


@pytest.mark.slow
@pytest.mark.parametrize("ratio", RATIOS)
def test_density_ratio_runs_stay_sane(ratio_runs, ratio):
    run = ratio_runs[ratio]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] in ("completed", "stopped_at_wall"), summary
    cfg = load_config(run / "config.yaml")
    ckpt = checkpoint.listing(run / "checkpoints")[-1][1]
    state = checkpoint.load(ckpt)
    x, v = state["x"], state["v"]
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(state["p"]))
    assert np.all((x[:, 0] >= 0) & (x[:, 0] <= cfg.case.width))
    assert np.all((x[:, 1] >= 0) & (x[:, 1] <= cfg.case.height))
    _, _, colour, _, _, _ = initial_state(cfg)
    assert len(x) == len(colour)  # phase volumes: particles never change phase or number
    colour = colour[state["ids"]]  # checkpoints hold the particles in their current slots
    isolated, interface = isolated_particles(x[:, 0], x[:, 1], colour, cfg.derived().h)
    print(f"\nratio {ratio}: {summary['status']} at t* = {summary['t_star_end']:.3f}, "
          f"{summary['steps']} steps, {summary['wall_s']:.0f} s; isolated {isolated} of "
          f"{interface} interface particles; n* = {_growth(run):.4f}")
    assert isolated < 0.01 * interface


@pytest.mark.slow
def test_growth_increases_with_density_ratio(ratio_runs):
    rates = [_growth(ratio_runs[r]) for r in RATIOS]
    print("\nmeasured n* by ratio:", dict(zip(RATIOS, np.round(rates, 4))))
    assert all(np.isfinite(rates))
    assert rates == sorted(rates) and len(set(rates)) == len(rates)


@pytest.mark.slow
def test_surface_tension_stabilises_short_waves(tmp_path):
    """Bo = 20 < (2 pi)^2: the mode oscillates and decays; Bo = 100: it grows."""
    cfg = CONFIGS / "rti_bo100_r2.yaml"
    amp = {}
    for bond in (20, 100):
        run = _run(tmp_path / f"bo{bond}", cfg, f"case.bond={bond}")
        rows = output.read_csv(run / "diagnostics.csv")
        a = np.array([r[AMPLITUDE_COLUMN] for r in rows])
        amp[bond] = a
        print(f"\nBo = {bond}: a0 = {a[0]:.4f}, max a/a0 = {a.max() / a[0]:.3f}, "
              f"final a/a0 = {a[-1] / a[0]:.3f} at t* = {rows[-1]['t_star']:.2f}")
    assert amp[20].max() < 1.2 * amp[20][0]      # measured 1.00
    assert amp[100].max() > 9.5 / 1.5 * amp[100][0]   # measured 9.5 (the README's)
