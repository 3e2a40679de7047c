"""notebooks/classroom.ipynb executes from top to bottom (at a tiny resolution, through
its RTI_NOTEBOOK_* variables), and is kept in the repository without outputs."""
import json
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "classroom.ipynb"

# tiny: 16 particles across, to t* = 0.6 (13 diagnostics rows: enough for the growth fit's
# five), small frames
TINY = {"RTI_NOTEBOOK_NX": "16", "RTI_NOTEBOOK_T_END": "0.6",
        "RTI_NOTEBOOK_FRAME_HEIGHT": "96"}


def test_notebook_is_stored_without_outputs():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] and c["execution_count"] is None for c in code)
    # the parameter cell is the first code cell and reads the variables the test sets
    first = "".join(code[0]["source"])
    assert "parameters" in code[0]["metadata"].get("tags", [])
    assert all(name in first for name in TINY) and "NX = " in first


def test_notebook_executes_at_a_tiny_resolution(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed "
                                   "(pip install nbclient nbformat ipykernel)")
    nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed "
                                   "(pip install nbclient nbformat ipykernel)")
    pytest.importorskip("ipykernel", reason="ipykernel is not installed "
                        "(pip install nbclient nbformat ipykernel)")
    for key, value in TINY.items():   # the kernel inherits this process's environment
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("RTI_NOTEBOOK_OUT", str(tmp_path / "runs"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()   # CellExecutionError (with the cell's traceback) on any error
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    assert html.count("<video") == 5   # three Atwood numbers, two Bond numbers
    assert sum("image/png" in o.get("data", {}) for o in outputs) == 2   # the two figures
    runs = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert runs == ["atwood-0.20", "atwood-0.50", "atwood-0.80", "bond-100", "bond-20"]
    for name in runs:
        summary = json.loads((tmp_path / "runs" / name / "summary.json").read_text())
        assert summary["status"] in ("completed", "stopped_at_wall"), (name, summary)
