"""Packaging and command-line basics: one version number, the licence, ``rti-taichi
cases``, ``rti-taichi run NAME``, the usage line on an argument error, and a progress
line that fits the terminal and ends at 100 %."""
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
import uuid
from importlib import metadata
from pathlib import Path

import pytest

import rti_taichi
from rti_taichi.app import cli
from rti_taichi.app.progress import Progress
from rti_taichi.config import packaged

ROOT = Path(__file__).resolve().parents[1]
# the package these tests import (the checkout, or an installed copy): subprocesses and
# the tmux run use the same one
PACKAGE_PARENT = str(Path(rti_taichi.__file__).resolve().parents[1])


def rti(*args, cwd=None, timeout=300):
    env = dict(os.environ, RTI_TAICHI_THREADS="1",
               PYTHONPATH=os.pathsep.join([PACKAGE_PARENT] + [
                   p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    return subprocess.run([sys.executable, "-m", "rti_taichi", *map(str, args)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=timeout)


def error_lines(res):
    return [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]


# ------------------------------------------------------------------ packaging
def test_version_prints_the_one_version_number():
    res = rti("--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"rti-taichi {rti_taichi.__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+", rti_taichi.__version__)


def test_pyproject_has_no_second_copy_of_the_version():
    text = (ROOT / "pyproject.toml").read_text()
    if not (ROOT / "rti_taichi" / "__init__.py").samefile(rti_taichi.__file__):
        pytest.skip("testing an installed copy, not this checkout")
    project = text.split("[project]", 1)[1].split("\n[", 1)[0]
    assert re.search(r'^dynamic\s*=\s*\[[^]]*"version"', project, re.M)
    assert not re.search(r"^version\s*=", project, re.M)
    assert 'version = { attr = "rti_taichi.__version__" }' in text
    assert rti_taichi.__version__ not in text


def _distribution():
    """The installed distribution: not the rti_taichi.egg-info that a build leaves in
    the checkout (found first when the checkout is on sys.path, as under pytest)."""
    found = [d for d in metadata.distributions()
             if (d.metadata["Name"] or "").lower().replace("_", "-") == "rti-taichi"
             and Path(d.locate_file("")).resolve() != ROOT]
    if not found:
        pytest.skip("rti-taichi is not installed (tests of the checkout only)")
    dist = found[0]
    direct = dist.read_text("direct_url.json")
    if direct and json.loads(direct).get("dir_info", {}).get("editable"):
        pytest.skip("an editable install: its metadata is that of the day it was made")
    return dist


def test_installed_metadata_matches_the_version():
    assert _distribution().version == rti_taichi.__version__


def test_installed_package_ships_the_case_files_and_the_licence():
    """The wheel once left out config/cases/ (package-data named cases/*.yaml): the
    tests of a checkout read the files beside them and could not see it."""
    dist = _distribution()
    files = {str(f).replace("\\", "/") for f in dist.files or ()}
    for name in packaged.names():
        assert f"rti_taichi/config/cases/{packaged.path(name).name}" in files, name
    assert "rti_taichi/analysis/data/he1999.csv" in files
    assert any(f.endswith("licenses/LICENSE") for f in files), sorted(files)[:20]
    assert dist.metadata["License-Expression"] == "MIT"


def test_licence_file_is_mit():
    license_file = ROOT / "LICENSE"
    if not license_file.is_file():
        pytest.skip("no checkout beside the tests")
    text = license_file.read_text()
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the rti-taichi developers" in text
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text()


# ------------------------------------------------------------ cases and run NAME
def test_cases_lists_every_packaged_case(capsys):
    assert cli.main(["cases"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = packaged.names()
    assert {"benchmark", "he1999", "demo"} <= set(names)
    assert len(lines) == len(names)
    for line, name in zip(lines, names):
        assert line.split()[0] == name
        assert line.endswith(packaged.description(name)) and packaged.description(name)


def test_run_takes_a_packaged_case_name(tmp_path):
    for arg in ("benchmark", "rti_benchmark.yaml"):
        res = rti("run", arg, "--dry-run", cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        assert "name: rti_benchmark" in res.stdout
        assert "particles      7200 (60 x 120)" in res.stdout
    res = rti("run", "he1999", "--dry-run", "--set", "resolution.nx=16", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "name: rti_he1999" in res.stdout and "(16 x 64)" in res.stdout
    assert not any(tmp_path.iterdir())


def test_a_file_of_that_name_comes_first(tmp_path):
    (tmp_path / "benchmark").write_text("name: mine\nresolution:\n  nx: 20\n")
    res = rti("run", "benchmark", "--dry-run", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "name: mine" in res.stdout and "particles      800 (20 x 40)" in res.stdout


@pytest.mark.parametrize("arg,parts", [
    ("benchmrk", ["benchmrk", "config file not found", "no packaged case",
                  "did you mean 'benchmark'?", "rti-taichi cases"]),
    ("rti_he199.yaml", ["rti_he199.yaml", "did you mean 'he1999'?"]),
    ("nothing-like-it", ["config file not found", "packaged cases: benchmark,", "he1999"]),
])
def test_neither_a_file_nor_a_case_is_one_line(tmp_path, arg, parts):
    res = rti("run", arg, "--dry-run", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = error_lines(res)
    assert len(lines) == 1 and lines[0].startswith("rti-taichi: error: "), res.stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert "Traceback" not in res.stderr + res.stdout
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------ argument errors
@pytest.mark.parametrize("argv,usage,error", [
    (["run", "--bogus"], "usage: rti-taichi run ", "unrecognized arguments: --bogus"),
    (["run", "--set"], "usage: rti-taichi run ", "argument --set: expected one argument"),
    (["sweep"], "usage: rti-taichi sweep ", "the following arguments are required"),
    (["study", "he1999", "--bogus"], "usage: rti-taichi study he1999 ",
     "unrecognized arguments: --bogus"),
    (["study", "nope"], "usage: rti-taichi study ", "invalid choice: 'nope'"),
    (["cases", "extra"], "usage: rti-taichi cases", "unrecognized arguments: extra"),
    (["bogus"], "usage: rti-taichi ", "invalid choice: 'bogus'"),
    ([], "usage: rti-taichi ", "the following arguments are required: command"),
])
def test_an_argument_error_shows_the_usage_of_its_command(capsys, argv, usage, error):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert lines[0].startswith(usage), captured.err
    assert lines[-1].startswith("rti-taichi: error: ") and error in lines[-1], captured.err
    # the usage (argparse wraps it to the terminal), then exactly one error line
    assert sum(ln.startswith("rti-taichi: error") for ln in lines) == 1
    assert all(ln.startswith(" ") for ln in lines[1:-1]), captured.err
    assert captured.out == ""


# ------------------------------------------------------------------- progress
class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def drawn(text: str) -> list[str]:
    """What a terminal shows, redraw by redraw: every piece between \\r and \\n."""
    return [seg for seg in re.split(r"[\r\n]", text) if seg]


def drive(progress, t_end, steps, limits=("force", "capillary", "viscous", "cfl", "dt_max")):
    for k in range(1, steps + 1):
        progress.update(t_end * k / steps, 1.234e-3 * k, limits[k % len(limits)], k % 1000)


@pytest.mark.parametrize("columns", [80, 120, 60, 40, 20])
def test_progress_fits_the_terminal_and_ends_at_100(monkeypatch, columns):
    monkeypatch.setenv("COLUMNS", str(columns))
    for t_end in (5.0, 0.3, 12.5, 1000.0):
        out = FakeTTY()
        p = Progress(t_end, True, stream=out)
        p.REDRAW_S = 0.0  # draw every update
        drive(p, t_end, 400)
        p.close("completed")
        lines = drawn(out.getvalue())
        assert len(lines) == 401
        assert max(map(len, lines)) <= columns - 1, max(lines, key=len)
        assert "100.0%" in lines[-1] and ("done" in lines[-1] or columns < 40)
        assert out.getvalue().endswith("\n") and out.getvalue().count("\n") == 1


def test_progress_ends_at_100_whatever_the_throttle_skipped(monkeypatch):
    """The old bar stopped at the last redraw before the end (92.5 % in a real run)."""
    monkeypatch.setenv("COLUMNS", "80")
    out = FakeTTY()
    p = Progress(5.0, True, stream=out)
    drive(p, 5.0, 10_000)  # far faster than the redraw rate: one or two redraws
    p.close("completed")
    lines = drawn(out.getvalue())
    assert len(lines) <= 4
    assert lines[-1].startswith("t*  5.000/5 [") and "100.0% done in" in lines[-1]
    assert all(len(ln) <= 79 for ln in lines)


def test_progress_is_cheap():
    out = FakeTTY()
    p = Progress(5.0, True, stream=out)
    t0 = time.perf_counter()
    drive(p, 5.0, 10_000)
    assert time.perf_counter() - t0 < 0.5  # measured: a few ms


def test_progress_says_how_a_run_ended(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    for status, note in (("stopped_at_wall", "stopped at the wall"),
                         ("interrupted", "interrupted"), ("diverged", "diverged")):
        out = FakeTTY()
        p = Progress(5.0, True, stream=out)
        drive(p, 3.9, 50)
        p.close(status)
        last = drawn(out.getvalue())[-1]
        assert " 78.0% " in last and note in last and len(last) <= 79, last


def test_progress_in_a_log_is_a_line_every_10_percent(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    out = io.StringIO()  # not a terminal
    p = Progress(5.0, True, stream=out)
    drive(p, 5.0, 1000)
    p.close("completed")
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert [ln.split("%")[0].split()[-1] for ln in lines[:-1]] == \
        ["0.1", "10.0", "20.0", "30.0", "40.0", "50.0", "60.0", "70.0", "80.0", "90.0",
         "100.0"]
    assert "100.0% done in" in lines[-1] and all(len(ln) <= 79 for ln in lines)


def test_progress_disabled_writes_nothing():
    out = FakeTTY()
    p = Progress(5.0, False, stream=out)
    drive(p, 5.0, 100)
    p.close("completed")
    assert out.getvalue() == ""


def test_progress_shrinks_without_leftovers(monkeypatch):
    """A shorter line is padded over the longer one before it (no escape codes)."""
    monkeypatch.setenv("COLUMNS", "80")
    out = FakeTTY()
    p = Progress(5.0, True, stream=out)
    p.REDRAW_S = 0.0
    p.update(1.0, 1e-3, "capillary", 100)
    p.close("completed")
    first, last = out.getvalue().split("\r")[1:]
    assert len(last.rstrip("\n")) >= len(first)


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
def test_progress_in_a_real_80_column_terminal(tmp_path):
    """A real run in tmux at 80 x 24: one progress line, no wrapped or repeated ones,
    ending at 100 %."""
    socket = f"rti-test-{os.getpid()}-{uuid.uuid4().hex[:6]}"  # a tmux server of our own
    run_dir = tmp_path / "x"
    env = " ".join([f"PYTHONPATH={PACKAGE_PARENT}", "RTI_TAICHI_THREADS=1"])
    command = (f"env {env} {sys.executable} -m rti_taichi run --set resolution.nx=16 "
               f"--set time.t_end=0.3 --no-render -o {run_dir}; sleep 60")
    tmux = ["tmux", "-L", socket, "-f", "/dev/null"]
    subprocess.run(tmux + ["new-session", "-d", "-x", "80", "-y", "24", "-c", str(tmp_path),
                           command], check=True, timeout=30)
    try:
        deadline = time.time() + 240
        while not (run_dir / "summary.json").exists() and time.time() < deadline:
            time.sleep(0.5)
        assert (run_dir / "summary.json").exists(), "the run did not end"
        time.sleep(1.0)  # the last lines of the run after summary.json
        screen = subprocess.run(tmux + ["capture-pane", "-p"], capture_output=True,
                                text=True, timeout=30, check=True).stdout
    finally:
        subprocess.run(tmux + ["kill-server"], capture_output=True, timeout=30)
    bars = [ln for ln in screen.splitlines() if ln.startswith("t* ")]
    assert len(bars) == 1, screen
    assert "100.0% done in" in bars[0] and len(bars[0]) <= 80, screen
    assert "completed" in screen.splitlines()


@pytest.mark.parametrize("argv", [["--help", "run"], ["-h", "cases"], ["--help"]])
def test_top_level_help_lists_every_command(argv, capsys):
    """The command line builds only the named command's parser (start-up), but a help
    asked for before the command is the top level's, with the whole list."""
    from rti_taichi.app.cli import COMMANDS, main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "{" + ",".join(COMMANDS) + "}" in out


def test_a_named_command_parses_as_with_every_parser():
    from rti_taichi.app.cli import build_parser

    argv = ["run", "benchmark", "--set", "resolution.nx=20", "--no-render", "--quiet"]
    assert vars(build_parser(argv).parse_args(argv)) == \
        vars(build_parser(None).parse_args(argv))


# ----------------------------------------- what a review found (session 17)
@pytest.mark.parametrize("study,size", [("convergence", ["--resolutions", "8,10"]),
                                        ("density-ratio", ["--nx", "8"]),
                                        ("he1999", ["--nx", "8"]),
                                        ("bond", ["--nx", "8"])])
def test_the_studies_refuse_3d_before_anything_runs(tmp_path, study, size):
    """Their reports read contours and centre lines (a 3-D run's y is the depth): the
    convergence study used to report a 3-D run's numbers from the depth axis, and the
    density-ratio study ran every member before its montage refused."""
    res = rti("study", study, *size, "--set", "case.dim=3", "-o", str(tmp_path / "s"),
              "--dry-run", cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "the studies are 2-D" in error_lines(res)[0]
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("study", ["convergence", "density-ratio", "he1999", "bond"])
def test_a_3d_study_at_its_own_resolutions_is_refused_as_3d(tmp_path, study):
    """At the studies' own resolutions a 3-D member would need tens of GB: the refusal
    used to be that (a user lowered the resolution, then was refused again, as 3-D);
    the 3-D one comes first now, named by the study."""
    res = rti("study", study, "--set", "case.dim=3", "-o", str(tmp_path / "s"), "--dry-run",
              cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    line = error_lines(res)[0]
    assert "the studies are 2-D" in line and f"study {study}:" in line, line
    assert "GB" not in line, line
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("upper", ["nan", "-1", "1", "inf"])
def test_analyze_refuses_a_window_that_is_not_a_number_above_1(tmp_path, upper):
    res = rti("analyze", str(tmp_path), "--upper", upper, cwd=tmp_path)
    assert res.returncode == 2 and "--upper" in error_lines(res)[0]


def test_load_run_names_the_kind_of_a_marked_folder(tmp_path):
    from rti_taichi.io.runfolder import RunFolderError, write_marker
    (tmp_path / "sw").mkdir()
    write_marker(tmp_path / "sw", "sweep")
    with pytest.raises(RunFolderError, match="is a sweep folder of rti-taichi, not a run"):
        rti_taichi.load_run(tmp_path / "sw")
