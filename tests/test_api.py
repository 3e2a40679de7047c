"""The Python API (rti_taichi/app/api.py): the README's example, many runs in one process
with flat memory, results read back, the per-frame callback, errors and data safety."""
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import rti_taichi
from rti_taichi import ConfigError, RunFolderError

README = Path(__file__).resolve().parents[1] / "README.md"

# The example of the README's "Python API" section, exactly as printed there (the test
# below checks that the README holds it, then runs it).
README_EXAMPLE = '''\
import rti_taichi

# a packaged case (rti-taichi cases lists them), a YAML file or a dict, and overrides
cfg = rti_taichi.load_case("demo", nx=24, t_end=1.0, density_ratio=5)

def progress(t_star, frame, row):   # each frame: t*, RGB array (H, W, 3), diagnostics row
    print(f"t* = {t_star:.2f}  spike tip at y = {row['y_spike']:.3f} m")

result = rti_taichi.run(cfg, "runs/api-demo", overwrite=True, on_frame=progress)
print(result)                       # name, status, t* reached, steps, wall time, folder
d = result.diagnostics              # NumPy arrays by column of diagnostics.csv
print(d["t_star"][-1], d["mode_amplitude"][-1] / d["mode_amplitude"][0])
print(result.video, len(result.frames), result.summary["steps"])

again = rti_taichi.load_run("runs/api-demo")   # the same result, later, from the folder
'''

TINY = {"resolution.nx": 16, "time.t_end": 0.2}


def _same_diagnostics(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(np.array_equal(a[k], b[k]) for k in a)


def test_readme_example_is_in_the_readme_and_runs(tmp_path, monkeypatch, capsys):
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert README_EXAMPLE in blocks, "README.md's Python API example differs from the test's"
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(README_EXAMPLE, "README.md", "exec"), ns)
    out = capsys.readouterr().out
    result, again = ns["result"], ns["again"]
    assert result.status in ("completed", "stopped_at_wall")
    assert result.config.case.density_ratio == 5 and result.config.resolution.nx == 24
    assert result.folder == (tmp_path / "runs" / "api-demo").resolve()
    frames_seen = len(re.findall(r"^t\* = ", out, flags=re.M))
    assert frames_seen == len(result.diagnostics["t_star"]) == len(result.frames)
    assert result.video is not None and result.video.stat().st_size > 0
    assert _same_diagnostics(result.diagnostics, again.diagnostics)
    html = result._repr_html_()   # Jupyter: the video inline, and one line
    assert "<video" in html and "data:video/mp4;base64," in html and "completed" in html
    # run again into the same folder: overwrite=True replaces the program's own files
    ns2: dict = {}
    exec(compile(README_EXAMPLE, "README.md", "exec"), ns2)
    assert _same_diagnostics(result.diagnostics, ns2["result"].diagnostics)


# One fresh Python for the memory check: other tests' runs, compiled kernels and imports
# would blur what ten runs cost.
MEMORY_SCRIPT = textwrap.dedent('''
    import json, sys
    import numpy as np
    import rti_taichi

    def rss_mb():
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0

    rss, first = [], None
    for k in range(10):
        r = rti_taichi.run(None, f"runs/r{k}", overrides=json.loads(sys.argv[1]),
                           render=False)
        assert r.status == "completed", r.summary
        first = first or r
        same = all(np.array_equal(first.diagnostics[c], r.diagnostics[c])
                   for c in first.diagnostics)
        rss.append(rss_mb())
        print(json.dumps({"run": k, "rss_mb": rss[-1], "same": same,
                          "startup_s": r.summary["startup_s"]}), flush=True)
''')


def test_ten_runs_in_one_process_keep_the_memory_flat(tmp_path):
    res = subprocess.run([sys.executable, "-c", MEMORY_SCRIPT, json.dumps(TINY)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    runs = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    assert len(runs) == 10
    rss = [r["rss_mb"] for r in runs]
    growth = rss[-1] - rss[0]
    print(f"RSS after each run (MB): {', '.join(f'{v:.1f}' for v in rss)}; growth after "
          f"the first {growth:.2f} MB ({growth / 9:.2f} MB per run); start-up of the "
          f"later runs {max(r['startup_s'] for r in runs[1:]):.2f} s at most")
    assert growth < 20.0, f"ten runs grew the resident memory by {growth:.1f} MB: {rss}"
    # a run on fields taken back from the pool computes what the first one did
    assert all(r["same"] for r in runs)


def test_load_run_gives_what_run_gave(tmp_path):
    over = dict(TINY, **{"output.snapshot_times": [0.1, 0.2]})
    rows = []
    r = rti_taichi.run("benchmark", tmp_path / "a", overrides=over, render=False,
                       on_frame=lambda t, img, row: rows.append(row))
    back = rti_taichi.load_run(tmp_path / "a")
    assert r.status == back.status == "completed"
    assert _same_diagnostics(r.diagnostics, back.diagnostics)
    # the numbers read back are the ones the run computed (diagnostics.csv keeps them all)
    assert list(back.diagnostics) == list(rows[0])
    for k in rows[0]:
        assert np.array_equal(back.diagnostics[k], [row[k] for row in rows]), k
    assert r.summary == back.summary and r.config == back.config
    assert back.summary == json.loads((tmp_path / "a" / "summary.json").read_text())
    assert list(back.snapshots) == [0.1, 0.2] and back.video is None and back.frames == []
    assert all(isinstance(v, np.ndarray) and len(v) == 5 for v in back.diagnostics.values())
    assert "completed" in repr(back) and "<video" not in back._repr_html_()


def test_on_frame_gets_the_frames_and_rows(tmp_path):
    import imageio.v3 as iio

    seen = []
    r = rti_taichi.run("benchmark", tmp_path / "f",
                       overrides=dict(TINY, **{"output.frame_height": 96}),
                       on_frame=lambda t, img, row: seen.append((t, img.copy(), dict(row))))
    assert len(seen) == len(r.frames) == len(r.diagnostics["t_star"]) == 5
    png = iio.imread(r.frames[-1])
    for t, img, row in seen:
        assert img.dtype == np.uint8 and img.shape == png.shape and img.shape[2] == 3
        assert img.shape[0] == 96 and row["t_star"] == t
    assert np.array_equal(seen[-1][1], png)   # the very frame that was saved
    assert [t for t, _, _ in seen] == pytest.approx(list(r.diagnostics["t_star"]))
    none = []
    rti_taichi.run("benchmark", tmp_path / "n", overrides=TINY, render=False,
                   on_frame=lambda t, img, row: none.append(img))
    assert len(none) == 5 and all(img is None for img in none)


def test_a_bad_key_is_a_config_error_with_a_suggestion(tmp_path):
    with pytest.raises(ConfigError, match=r"did you mean 'case.density_ratio'"):
        rti_taichi.load_case("benchmark", overrides={"case.densty_ratio": 3})
    with pytest.raises(ConfigError, match=r"did you mean 'case.density_ratio'"):
        rti_taichi.load_case("benchmark", densty_ratio=3)
    with pytest.raises(ConfigError, match=r"did you mean 'benchmark'"):
        rti_taichi.load_case("benchmak")
    with pytest.raises(ConfigError, match="resolution.nx"):
        rti_taichi.run("benchmark", tmp_path / "x", overrides={"resolution.nx": "many"})
    assert not (tmp_path / "x").exists()   # refused before any folder was made
    # the other spellings of a case and of overrides
    cfg = rti_taichi.load_case({"case": {"density_ratio": np.float64(4)}}, nx=np.int64(20),
                               overrides=["case.bond=null"])
    assert (cfg.case.density_ratio, cfg.resolution.nx, cfg.case.bond) == (4.0, 20, None)
    again = rti_taichi.load_case(cfg, t_end=2)
    assert again.time.t_end == 2.0 and again.case.density_ratio == 4.0 and cfg.time.t_end == 5


def test_run_never_writes_into_a_users_folder(tmp_path):
    folder = tmp_path / "my-notes"
    folder.mkdir()
    note = folder / "notes.txt"
    note.write_text("the user's own file\n")
    for overwrite in (False, True):
        with pytest.raises(RunFolderError, match="my-notes"):
            rti_taichi.run("benchmark", folder, overrides=TINY, render=False,
                           overwrite=overwrite)
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]
    assert note.read_text() == "the user's own file\n"
    with pytest.raises(RunFolderError, match="not a run folder"):
        rti_taichi.load_run(folder)


def test_to_pandas_says_what_is_missing(tmp_path, monkeypatch):
    r = rti_taichi.run("benchmark", tmp_path / "p", overrides=TINY, render=False)
    monkeypatch.setitem(sys.modules, "pandas", None)   # as if it were not installed
    with pytest.raises(ImportError, match="pip install pandas"):
        r.to_pandas()
    monkeypatch.undo()
    pd = pytest.importorskip("pandas")
    df = r.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == list(r.diagnostics)


# NumPy imported before rti_taichi, as a script or a notebook does: OpenBLAS has loaded
# with a thread per core (only the command line sets OPENBLAS_NUM_THREADS).
BLAS_SCRIPT = textwrap.dedent('''
    import json, sys
    import numpy as np
    from threadpoolctl import threadpool_info

    def blas_threads():   # library file -> threads
        return {p["filepath"]: p["num_threads"] for p in threadpool_info()
                if p["user_api"] == "blas"}

    before = blas_threads()
    import rti_taichi
    seen = []
    r = rti_taichi.run(None, "runs/blas", overrides=json.loads(sys.argv[1]), render=False,
                       on_frame=lambda t, frame, row: seen.append(blas_threads()))
    print(json.dumps({"before": before, "during": seen, "after": blas_threads(),
                      "status": r.status}))
''')


def test_a_run_uses_one_blas_thread_when_numpy_came_first(tmp_path):
    """linalg/blas.py: spinning OpenBLAS workers took Taichi's core (100x200 through the
    API with NumPy imported first: 42-43 s instead of 34 s); the run caps BLAS at one
    thread and gives the caller its setting back."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    res = subprocess.run([sys.executable, "-c", BLAS_SCRIPT, json.dumps(TINY)], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["status"] == "completed"
    if max(out["before"].values()) < 2:
        pytest.skip(f"BLAS started with {out['before']} thread(s) on this machine: "
                    "nothing to cap")
    assert out["during"] and all(set(t.values()) == {1} for t in out["during"]), out["during"]
    # NumPy's library has its threads back
    assert {k: out["after"][k] for k in out["before"]} == out["before"]


def test_import_leaves_the_importers_blas_alone(tmp_path):
    """``import rti_taichi`` and ``load_case`` set no BLAS thread variable (they used to,
    so that SciPy's OpenBLAS, loaded later by a notebook, kept one thread for good); the
    command line does, before NumPy loads."""
    keys = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in keys}
    code = ("import os, rti_taichi, rti_taichi.config; rti_taichi.load_case('demo'); "
            f"print([os.environ.get(k) for k in {keys!r}]); "
            "import rti_taichi.app.cli; "
            f"print([os.environ.get(k) for k in {keys!r}])")
    res = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["[None, None, None]", "['1', '1', '1']"]


def test_a_folder_of_the_wrong_type_is_named_in_the_error():
    import rti_taichi
    for call in (lambda: rti_taichi.run("demo", 5), lambda: rti_taichi.load_run(5)):
        with pytest.raises(TypeError, match="folder \\(str or os.PathLike\\), got int 5"):
            call()


def test_a_callback_that_is_not_callable_is_refused_before_any_folder(tmp_path):
    with pytest.raises(TypeError, match="on_frame must be callable"):
        rti_taichi.run("demo", tmp_path / "r", on_frame=5)
    assert not (tmp_path / "r").exists()


THREAD_SCRIPT = textwrap.dedent("""
    import json, sys, threading
    import rti_taichi
    ov = json.loads(sys.argv[1])
    out = {}
    def first():
        out["first"] = rti_taichi.run(None, "runs/a", overrides=ov, render=False).status
    t = threading.Thread(target=first)
    t.start(); t.join()
    try:
        rti_taichi.run(None, "runs/b", overrides=dict(ov, **{"resolution.nx": 20}), render=False)
    except RuntimeError as exc:
        out["second"] = str(exc)
    print(json.dumps(out))
""")


def test_a_run_on_another_thread_than_taichis_is_refused_clearly(tmp_path):
    """Taichi's runtime builds fields only on the thread that started it: a second run
    of another size on another thread died in an LLVM assertion (status failed); it is
    refused before any folder, naming the rule."""
    res = subprocess.run([sys.executable, "-c", THREAD_SCRIPT, json.dumps(TINY)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["first"] == "completed"
    assert "started on another thread" in out["second"]
    assert not (tmp_path / "runs" / "b").exists()
