"""The layers' import contract (rti_taichi/layers.py): it holds, and it fails on a wrong
import (a copy of the package with three planted violations)."""
import shutil
import subprocess
import sys
from pathlib import Path

import rti_taichi
from rti_taichi import layers

ROOT = Path(rti_taichi.__file__).resolve().parent


def test_the_package_keeps_its_layers():
    assert layers.check() == []


def test_every_module_is_in_a_layer():
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if len(rel.parts) == 1:
            assert rel.stem in layers.OUTSIDE, rel
        else:
            assert rel.parts[0] in layers.LAYERS, rel


def _plant(root: Path, module: str, line: str) -> None:
    path = root / module
    path.write_text(path.read_text() + f"\n\ndef _planted():\n    {line}\n")


def test_a_wrong_import_is_caught(tmp_path):
    copy = tmp_path / "rti_taichi"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert layers.check(copy) == []
    _plant(copy, "sph/kernel.py", "from ..app import cli")          # upwards
    _plant(copy, "analysis/theory.py", "import taichi")              # Taichi outside
    _plant(copy, "io/vtk.py", "from ..isph.solver import Simulation")  # upwards, Taichi
    _plant(copy, "sph/twins.py", "import taichi as ti")              # the twins' promise
    found = layers.check(copy)
    assert any("sph/kernel.py" in p and "higher layer (app)" in p for p in found), found
    assert any("analysis/theory.py" in p and "imports taichi" in p for p in found), found
    assert any("io/vtk.py" in p and "higher layer (isph)" in p for p in found), found
    assert any("sph/twins.py" in p and "imports taichi" in p for p in found), found
    res = subprocess.run([sys.executable, "-m", "rti_taichi.layers", str(copy)],
                         capture_output=True, text=True)
    assert res.returncode == 1 and "violation" in res.stdout


def test_the_check_is_one_plain_command():
    res = subprocess.run([sys.executable, "-m", "rti_taichi.layers"], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stdout
    assert "0 violations" in res.stdout
