"""Issue 14: never delete what is not ours, never run what we load, never crash on what
we read.  One test (or more) per finding of the issue, numbered as there; each runs the
real command line on tiny runs (16 x 32 particles, t* <= 0.3).

The planted-files test (acceptance 2) plants user files in and around run folders and
checks every one after every refusal and every ``--overwrite``.
"""
import errno
import hashlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rti_taichi.io import checkpoint

from rti_taichi.io import output

TINY = ["--quiet", "--set", "resolution.nx=16", "--set", "time.t_end=0.2",
        "--set", "output.every=0.05", "--set", "output.checkpoint_every=0.1",
        "--set", "output.frame_height=64", "--set", "output.snapshot_times=[0.1,0.2]"]


def rti(*args, cwd=None, env=None, timeout=300):
    e = dict(os.environ, RTI_TAICHI_THREADS="1", PYTHONUNBUFFERED="1")
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "rti_taichi", *map(str, args)], cwd=cwd,
                          env=e, capture_output=True, text=True, timeout=timeout)


def one_line_error(res, code=2, *parts):
    """Exit ``code`` and exactly one stderr line (Taichi's banner aside) naming ``parts``."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]
    assert res.returncode == code, res.stderr
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    assert len(lines) == 1 and lines[0].startswith("rti-taichi: error: "), res.stderr
    for p in parts:
        assert p in lines[0], (p, lines[0])
    return lines[0]


def fingerprint(root: Path) -> dict:
    """Every file below ``root`` (symlinks as links): content hash and mtime; the lock
    file of a run folder aside (whoever takes the lock writes their pid in it)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.name == output.LOCK_NAME:
            continue
        if p.is_symlink():
            out[str(p.relative_to(root))] = ("link", os.readlink(p))
        elif p.is_file():
            out[str(p.relative_to(root))] = (hashlib.sha256(p.read_bytes()).hexdigest(),
                                             p.stat().st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("safety") / "run"
    res = rti("run", *TINY, "-o", out)
    assert res.returncode == 0, res.stderr
    return out


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)   # copy2: sizes and mtimes kept, so the manifest still holds
    return dst


# ----------------------------------------------------- 1. --overwrite and user folders
def test_1_overwrite_never_empties_a_project_folder(tmp_path):
    """`cd P; rti-taichi run config.yaml -o . --overwrite` in a folder with config.yaml
    and data/: refused, nothing touched (the old release emptied it)."""
    proj = tmp_path / "P"
    (proj / "data").mkdir(parents=True)
    (proj / "config.yaml").write_text("resolution: {nx: 16}\ntime: {t_end: 0.1}\n")
    (proj / "data" / "measurements.csv").write_text("1,2,3\n")
    before = fingerprint(proj)
    res = rti("run", "config.yaml", "-o", ".", "--overwrite", "--quiet", cwd=proj)
    one_line_error(res, 2, "working folder")
    assert fingerprint(proj) == before


def test_1_overwrite_refuses_a_folder_not_created_by_us(tmp_path):
    """-o M --overwrite where M holds checkpoints/model.pt and src/train.py: refused
    (the old release deleted both and exited 0)."""
    m = tmp_path / "M"
    (m / "checkpoints").mkdir(parents=True)
    (m / "src").mkdir()
    (m / "checkpoints" / "model.pt").write_bytes(b"\x00weights")
    (m / "src" / "train.py").write_text("print('train')\n")
    before = fingerprint(m)
    res = rti("run", *TINY, "-o", m, "--overwrite")
    one_line_error(res, 2, "not created by rti-taichi", "refusing")
    assert fingerprint(m) == before


def test_1_overwrite_keeps_user_files_in_a_run_folder(tmp_path, tiny_run):
    """A run folder of ours with a user's file in it, or one of our files edited since:
    the overwrite deletes nothing and names the file; without it the overwrite works
    and leaves none of the old run's files."""
    run = copy_run(tiny_run, tmp_path / "run")
    (run / "frames" / "my_sketch.png").write_bytes(b"not ours")
    before = fingerprint(run)
    one_line_error(rti("run", *TINY, "-o", run, "--overwrite"), 2, "frames/my_sketch.png",
                   "nothing was deleted")
    assert fingerprint(run) == before
    (run / "frames" / "my_sketch.png").unlink()
    with open(run / "diagnostics.csv", "a") as f:     # a user's edit of one of ours
        f.write("# checked by hand\n")
    before = fingerprint(run)
    one_line_error(rti("run", *TINY, "-o", run, "--overwrite"), 2, "diagnostics.csv")
    assert fingerprint(run) == before
    shutil.copy2(tiny_run / "diagnostics.csv", run / "diagnostics.csv")
    old = json.loads((run / output.MARKER).read_text())["run_id"]
    res = rti("run", *TINY, "-o", run, "--overwrite")
    assert res.returncode == 0, res.stderr
    assert json.loads((run / output.MARKER).read_text())["run_id"] != old
    # nothing of the old run is left: every file there now is this run's
    manifest = output.read_manifest(run)
    for p in run.rglob("*"):
        if p.is_file():
            rel = p.relative_to(run).as_posix()
            assert rel in output.OWN_FILES or output.is_own(p), rel
    assert len(manifest) > 10


# ------------------------------------------------------------------ 2. names as paths
@pytest.mark.parametrize("name", ["../../escaped", "ABSOLUTE", "..", "a/b"])
def test_2_name_is_a_plain_name(tmp_path, name):
    absolute = tmp_path / "elsewhere"
    name = name.replace("ABSOLUTE", str(absolute))
    work = tmp_path / "w" / "x"
    work.mkdir(parents=True)
    (work / "config.yaml").write_text("user file\n")
    before = fingerprint(tmp_path)
    res = rti("run", *TINY, "--set", f"name={name}", "--overwrite", cwd=work)
    one_line_error(res, 2, "name")
    assert fingerprint(tmp_path) == before
    assert not absolute.exists()
    (work / "case.yaml").write_text(f"name: '{name}'\nresolution: {{nx: 16}}\n")
    res = rti("run", "case.yaml", "--quiet", "--overwrite", cwd=work)
    one_line_error(res, 2, "name")
    assert not (work / "renders").exists()


def test_2_sweep_name_is_a_plain_name(tmp_path):
    (tmp_path / "config.yaml").write_text("user file\n")
    (tmp_path / "s.yaml").write_text("name: '..'\nbase: {resolution: {nx: 16}}\n"
                                     "grid: {case.bond: [50]}\n")
    before = fingerprint(tmp_path)
    res = rti("sweep", "s.yaml", cwd=tmp_path / "." )
    one_line_error(res, 2, "name")
    assert fingerprint(tmp_path) == before


# -------------------------------------------------------- 3. checkpoints run no code
def _plant_pickle(folder: Path, marker: Path) -> None:
    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))
    (folder / "checkpoints" / "ckpt_99999999.pkl").write_bytes(pickle.dumps(Exploit()))


def test_3_a_pickle_in_checkpoints_is_never_opened(tmp_path, tiny_run):
    run = copy_run(tiny_run, tmp_path / "run")
    side_effect = tmp_path / "PWNED"
    _plant_pickle(run, side_effect)
    assert not side_effect.exists()
    one_line_error(rti("run", "--resume", run, "--set", "time.t_end=0.3"), 2, "pickle",
                   "ckpt_99999999.pkl")
    assert not side_effect.exists()
    # a pickle disguised under the checkpoint's own name is not unpickled either
    (run / "checkpoints" / "ckpt_99999999.pkl").unlink()
    newest = checkpoint.listing(run / "checkpoints")[-1][1]
    npz = newest.with_suffix(".npz")

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {side_effect}",))
    npz.write_bytes(pickle.dumps(Exploit()))
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr          # fell back to the older checkpoint
    assert "damaged checkpoint" in res.stdout + res.stderr
    assert not side_effect.exists()


def test_3_a_sweep_never_resumes_a_member_holding_a_pickle(tmp_path):
    sweep = tmp_path / "s.yaml"
    sweep.write_text("name: pk\nbase:\n  resolution: {nx: 16}\n  time: {t_end: 0.1}\n"
                     "  output: {every: 0.05, snapshot_times: [], checkpoint_every: 0.05}\n"
                     "grid: {case.bond: [50]}\n")
    res = rti("sweep", sweep, "-o", tmp_path / "out", cwd=tmp_path)
    assert res.returncode == 0, res.stderr + res.stdout
    member = tmp_path / "out" / "bond=50"
    summary = json.loads((member / "summary.json").read_text())
    summary["status"] = "interrupted"                 # so that a re-run would resume it
    (member / "summary.json").write_text(json.dumps(summary))
    side_effect = tmp_path / "PWNED"
    _plant_pickle(member, side_effect)
    res = rti("sweep", sweep, "-o", tmp_path / "out", cwd=tmp_path)
    assert "pickle" in res.stdout + res.stderr
    assert not side_effect.exists()


# -------------------------------------------------- 4. resume checks what it resumes
@pytest.mark.parametrize("old,new,key", [
    ("density_ratio: 1.8", "density_ratio: 5.0", "case.density_ratio"),
    ("h_over_dx: 1.0", "h_over_dx: 1.2", "solver.h_over_dx"),
    ("width: 1.0", "width: 2.0", "case.width"),
])
def test_4_resume_refuses_an_edited_case(tmp_path, tiny_run, old, new, key):
    run = copy_run(tiny_run, tmp_path / "run")
    text = (run / "config.yaml").read_text()
    assert old in text
    (run / "config.yaml").write_text(text.replace(old, new))
    diag = (run / "diagnostics.csv").read_text()
    one_line_error(rti("run", "--resume", run, "--set", "time.t_end=0.3"), 2, key,
                   "start a new run")
    assert (run / "diagnostics.csv").read_text() == diag


def test_4_resume_may_change_time_and_output(tmp_path, tiny_run):
    run = copy_run(tiny_run, tmp_path / "run")
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3", "--set", "output.every=0.1",
              "--set", "solver.cfl=0.3")
    assert res.returncode == 0, res.stderr
    assert json.loads((run / "summary.json").read_text())["t_star_end"] == pytest.approx(0.3)


# ----------------------------------------------------------------- 5. YAML alias bomb
BOMB = ("a: &a [x,x,x,x,x,x,x,x,x]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
        "c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\n"
        "e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\nf: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\n"
        "g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\nh: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\n"
        "case: {kind: [*h,*h,*h,*h,*h,*h,*h,*h,*h]}\n")


def test_5_alias_bomb_is_refused_at_once(tmp_path):
    (tmp_path / "bomb.yaml").write_text(BOMB)
    t0 = time.perf_counter()
    res = rti("run", "bomb.yaml", "--dry-run", cwd=tmp_path, timeout=60)
    wall = time.perf_counter() - t0
    one_line_error(res, 2, "bomb.yaml", "alias")
    assert wall < 10, wall       # (interpreter start included; in-process: test_config_safety)
    res = rti("run", "--dry-run", "--set", "case.kind=" + BOMB.replace("\n", " "),
              cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr


# --------------------------------------------------------------------- 6. upper bounds
@pytest.mark.parametrize("override,key", [
    ("time.t_end=1e9", "time.t_end"), ("output.every=1e-9", "output.every"),
    ("output.frame_height=100000", "output.frame_height"),
    ("solver.neighbour_capacity=1000000000", "solver.neighbour_capacity"),
])
def test_6_absurd_values_are_refused_before_allocating(tmp_path, override, key):
    t0 = time.perf_counter()
    res = rti("run", "--dry-run", "--set", override, cwd=tmp_path, timeout=60)
    one_line_error(res, 2, key)
    assert time.perf_counter() - t0 < 10


# --------------------------------------------------------- 7. damaged newest checkpoint
@pytest.mark.parametrize("damage", ["truncate-npz", "empty-npz", "flip-npz", "truncate-json",
                                    "empty-json", "flip-json"])
def test_7_damaged_newest_checkpoint_falls_back(tmp_path, tiny_run, damage):
    """The run is continued from the older checkpoint, and the result is the same as an
    uninterrupted run's (diagnostics.csv text)."""
    ref = copy_run(tiny_run, tmp_path / "ref")
    assert rti("run", "--resume", ref, "--set", "time.t_end=0.3").returncode == 0
    run = copy_run(tiny_run, tmp_path / "run")
    steps = checkpoint.listing(run / "checkpoints")
    assert len(steps) == 2
    target = steps[-1][1].with_suffix("." + damage.split("-")[1])
    data = bytearray(target.read_bytes())
    if damage.startswith("truncate"):
        data = data[: len(data) // 2]
    elif damage.startswith("empty"):
        data = bytearray()
    else:
        data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr
    # a warning, on stderr as every command's (it was on stdout: a review's find)
    assert "rti-taichi: warning:" in res.stderr and "damaged checkpoint" in res.stderr
    assert "damaged checkpoint" not in res.stdout
    assert steps[-2][1].name in res.stdout
    assert (run / "diagnostics.csv").read_text() == (ref / "diagnostics.csv").read_text()


def _resigned(json_path, edit):
    """The checkpoint with ``edit(meta, arrays)`` applied and its checksums made to hold
    again (a hand-edited or crafted checkpoint: only the values are wrong)."""
    import hashlib

    from rti_taichi.io import checkpoint

    meta = json.loads(json_path.read_text())
    z = dict(np.load(json_path.with_suffix(".npz")))
    edit(meta, z)
    data = output.npz_bytes(**z)
    json_path.with_suffix(".npz").write_bytes(data)
    meta["npz_sha256"] = hashlib.sha256(data).hexdigest()
    meta.pop("json_sha256", None)
    meta["json_sha256"] = checkpoint._content_hash(output.json_ready(meta))
    json_path.write_text(json.dumps(meta))


def _ppe_shape(meta, z):
    meta["ppe"]["shape"] = [3, 3]
    z["ppe_data"], z["ppe_indices"] = np.ones(3), np.arange(3, dtype=np.int32)
    z["ppe_indptr"] = np.arange(4, dtype=np.int32)


@pytest.mark.parametrize("edit, what", [
    (_ppe_shape, "PPE matrix shape"),
    (lambda m, z: m["ppe"].update(steps_since_build="abc"), "ppe.steps_since_build"),
    (lambda m, z: m["ppe"].update(sparse={"a": 1}), "ppe.sparse"),
    (lambda m, z: m.update(t=-5.0), "counters"),
    (lambda m, z: m.update(max_acc=1e308), "max_acc"),
    (lambda m, z: m.update(max_speed=-1.0), "max_speed"),
    (lambda m, z: m.update(frame_index=10 ** 15), "frame_index"),
])
def test_7_a_checkpoint_with_impossible_values_is_damaged(tmp_path, tiny_run, edit, what):
    """Checksums that hold do not make a checkpoint's values possible: a PPE of another
    size, a counter of the wrong type, a negative time, a max_acc of 1e308 (a division
    by zero in the step count) were tracebacks or a run from t* = -5; each is a damaged
    checkpoint, passed over for the one before it."""
    from rti_taichi.io import checkpoint

    run = copy_run(tiny_run, tmp_path / "run")
    _, newest = checkpoint.listing(run / "checkpoints")[-1]
    _resigned(newest, edit)
    with pytest.raises(output.DataError, match=what):
        checkpoint.load(newest)
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr
    assert "damaged checkpoint" in res.stdout + res.stderr and "Traceback" not in res.stderr


def test_7_no_usable_checkpoint_is_one_line(tmp_path, tiny_run):
    run = copy_run(tiny_run, tmp_path / "run")
    for _, p in checkpoint.listing(run / "checkpoints"):
        p.write_text("{")
    one_line_error(rti("run", "--resume", run), 2, "no usable checkpoint")


# -------------------------------------------------------- 8. one line, never a traceback
def test_8_read_only_file_system(tmp_path):
    # /sys refuses new folders even to root: a real read-only target on any Linux
    one_line_error(rti("run", *TINY, "-o", "/sys/rti-taichi-test/run"), 1,
                   "/sys/rti-taichi-test")
    one_line_error(rti("run", *TINY, "-o", "/proc/rti-taichi-test/run"), 1, "/proc")


def test_8_full_disk_mid_run_is_one_line_and_resumable(tmp_path, tiny_run):
    """A tmpfs of 400 kB fills up during the run: exit 1 with one line; after the file
    system is given room, --resume finishes the run (skipped where mounting is not
    allowed; the in-process variant below always runs)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        run = mnt / "run"
        res = rti("run", *TINY, "--set", "time.t_end=0.6", "-o", run)
        one_line_error(res, 1, "No space left on device", "--resume")
        assert checkpoint.listing(run / "checkpoints")
        subprocess.run(["mount", "-o", "remount,size=50m", str(mnt)], check=True)
        res = rti("run", "--resume", run)
        assert res.returncode == 0, res.stderr
        assert json.loads((run / "summary.json").read_text())["status"] == "completed"
    finally:
        subprocess.run(["umount", "-l", str(mnt)])


def test_8_environment_errors_in_process(tmp_path, monkeypatch, capsys):
    """ENOSPC at the 12th file write, EROFS at the first: exit 1 and one line."""
    from rti_taichi.app import cli

    real = output.atomic_write_bytes
    for err, at in ((errno.ENOSPC, 12), (errno.EROFS, 1)):
        calls = []

        def failing(path, data, err=err, at=at, calls=calls):
            calls.append(path)
            if len(calls) == at:
                raise OSError(err, os.strerror(err), str(path))
            return real(path, data)
        monkeypatch.setattr(output, "atomic_write_bytes", failing)
        code = cli.main(["run", *TINY, "--set", "output.progress=false", "--no-render",
                         "-o", str(tmp_path / f"run{err}")])
        captured = capsys.readouterr()
        lines = [ln for ln in captured.err.splitlines() if ln.startswith("rti-taichi")]
        assert code == 1, captured.err
        assert len(lines) == 1 and os.strerror(err) in lines[0], captured.err
    monkeypatch.setattr(output, "atomic_write_bytes", real)


def test_8_non_utf8_config(tmp_path):
    (tmp_path / "latin1.yaml").write_bytes("name: caf\xe9\n".encode("latin-1"))
    one_line_error(rti("run", "latin1.yaml", "--dry-run", cwd=tmp_path), 2, "latin1.yaml",
                   "UTF-8")


def test_8_symlink_with_overwrite(tmp_path, tiny_run):
    target = copy_run(tiny_run, tmp_path / "real_run")
    link = tmp_path / "link"
    link.symlink_to(target)
    before = fingerprint(target)
    one_line_error(rti("run", *TINY, "-o", link, "--overwrite"), 2, "symlink")
    assert fingerprint(target) == before and link.is_symlink()


def test_8_bad_thread_count_leaves_no_folder(tmp_path):
    res = rti("run", *TINY, "-o", tmp_path / "run", env={"RTI_TAICHI_THREADS": "abc"})
    one_line_error(res, 2, "RTI_TAICHI_THREADS")
    assert not (tmp_path / "run").exists()


def test_8_demo_into_a_foreign_folder(tmp_path):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "todo.txt").write_text("keep me\n")
    before = fingerprint(other)
    one_line_error(rti("demo", "--out", other, "--overwrite", "--quiet"), 2, "rti-taichi")
    assert fingerprint(other) == before


def test_8_a_demo_that_failed_is_replaced_by_the_next_demo(tmp_path):
    """A demo that stopped before its GIF (here: no ffmpeg) left a folder that the next
    demo refused as "not a demo folder"; it is the demo's run folder, and is replaced."""
    out = tmp_path / "demo"
    args = ("demo", "--out", out, "--quiet", "--set", "resolution.nx=16", "--set",
            "time.t_end=0.2")
    first = rti(*args, env={"IMAGEIO_FFMPEG_EXE": str(tmp_path / "no_ffmpeg")})
    assert first.returncode == 1 and not (out / "demo.gif").exists(), first.stderr
    second = rti(*args)
    assert second.returncode == 0, second.stderr
    assert (out / "demo.gif").is_file() and (out / "still.png").is_file()


def test_8_a_damaged_frame_stops_a_resume_and_keeps_the_video(tmp_path, tiny_run):
    """A resume encodes video.mp4 from the PNG frames; a garbage or foreign-sized frame
    was an OSError (or a traceback) after the old video had been removed.  Every frame
    is read first: one line naming it, exit 2, and the video as it was."""
    from PIL import Image

    for name, damage in (("garbage", lambda f: f.write_bytes(b"garbage\n")),
                         ("size", lambda f: Image.new("RGB", (32, 32)).save(f))):
        run = copy_run(tiny_run, tmp_path / name)
        video = (run / "video.mp4").read_bytes()
        frame = run / "frames" / "frame_00002.png"
        damage(frame)
        res = rti("run", "--resume", run, "--quiet", "--set", "time.t_end=0.3")
        one_line_error(res, 2, "frame_00002.png")
        assert (run / "video.mp4").read_bytes() == video, name


def _edit_row(run):
    lines = (run / "diagnostics.csv").read_text().splitlines(keepends=True)
    lines[3] = lines[3].replace(",", ",hello,", 1)
    (run / "diagnostics.csv").write_text("".join(lines))


@pytest.mark.parametrize("damage,named", [
    (_edit_row, "diagnostics.csv"),
    (lambda run: os.truncate(run / "summary.json", 10), "summary.json"),
    (lambda run: (run / "frames" / "frame_00000.png").unlink(), "frame_00000.png"),
    (lambda run: (run / "frames" / "frame_00003.png").unlink(), "frame_00003.png"),
    (lambda run: os.truncate(run / "frames" / "frame_00002.png", 100), "frame_00002.png"),
])
def test_8_a_resume_refuses_what_it_would_replace_before_it_steps(tmp_path, tiny_run,
                                                                  damage, named):
    """A review found a resume that stepped first and met a changed diagnostics.csv or
    summary.json, or a damaged frame, only when it wrote: exit 2 after summary.json
    said "failed" and config.yaml was rewritten, the steps lost; and a run missing
    frame 0 resumed without frames (its video stale), one missing a later frame
    encoded a video without it.  Now each is one line before anything is written."""
    run = copy_run(tiny_run, tmp_path / "run")
    damage(run)
    before = fingerprint(run)
    res = rti("run", "--resume", run, "--quiet", "--set", "time.t_end=0.3")
    one_line_error(res, 2, named)
    assert fingerprint(run) == before


def test_8_json_records_nested_too_deep_or_not_files(tmp_path, tiny_run):
    """Our JSON records are read by one reader (output.read_json): JSON nested past the
    parser's recursion limit was a RecursionError traceback in four commands, and a FIFO
    under a record's name blocked a resume for good (SIGTERM did not stop it); both read
    as a damaged record, the FIFO never opened."""
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 200000 + "]" * 200000)
    with pytest.raises(output.DataError, match="nested too deep"):
        output.read_json(deep)
    assert output.read_json_record(deep) is None
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    assert output.read_json_record(fifo) is None          # (returns: never opened)
    run = copy_run(tiny_run, tmp_path / "run")
    (run / "summary.json").unlink()
    os.mkfifo(run / "summary.json")
    res = rti("run", "--resume", run, "--quiet", "--no-render", "--set", "time.t_end=0.3",
              timeout=120)
    assert "Traceback" not in res.stderr, res.stderr
    other = copy_run(tiny_run, tmp_path / "other")
    (other / "summary.json").write_text("[" * 200000 + "]" * 200000)
    res = rti("compare", other, tiny_run, "-o", tmp_path / "cmp", timeout=120)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr


def test_8_an_unknown_home_folder_is_one_line(tmp_path, tiny_run):
    """~nosuchuser in a path was pathlib's RuntimeError (a traceback), or a folder named
    "~nosuchuser" in the working folder; it is refused in one line, nothing written."""
    for args in (("run", *TINY, "-o", "~nosuchuser/x", "--dry-run"),
                 ("run", "--resume", "~nosuchuser/x"),
                 ("run", *TINY, "--set", "output.dir=~nosuchuser/x"),
                 ("compare", tiny_run, tiny_run, "-o", "~nosuchuser/c"),
                 ("demo", "--out", "~nosuchuser/d"),
                 ("run", "~nosuchuser/case.yaml", "--dry-run"),
                 ("peer", "gerris", "~nosuchuser/x", "--dry-run"),
                 ("study", "bond", "--out", "~nosuchuser/s", "--dry-run")):
        one_line_error(rti(*args, cwd=tmp_path), 2, "no home folder for ~nosuchuser")
    assert not list(tmp_path.iterdir())


def test_8_two_overwrites_at_the_same_instant(tmp_path, tiny_run):
    """Six --overwrite runs of one folder started together: one runs, the others stop
    with "in use", none with a traceback.  The folder holds 2000 more files of ours, so
    that deleting it takes long enough for the old release's race (a lock check, then
    an rmtree without the lock) to show."""
    run = copy_run(tiny_run, tmp_path / "run")
    for k in range(2000):
        output.write_text(run / "frames" / f"extra_{k:04d}.txt", "ours\n")
    env = dict(os.environ, RTI_TAICHI_THREADS="1")
    cmd = [sys.executable, "-m", "rti_taichi", "run", *TINY, "--no-render", "-o", str(run),
           "--overwrite"]
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(6)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    for c, err in results:
        assert "Traceback" not in err, err
        assert c in (0, 2), (c, err)
        if c == 2:
            assert "in use" in err, err
    assert any(c == 0 for c, _ in results), results
    assert json.loads((run / "summary.json").read_text())["status"] == "completed"
    assert not list((run / "frames").glob("extra_*.txt"))


# ----------------------------------------------------------------------- 9. smaller
def test_9_resume_keeps_user_files_that_look_temporary(tmp_path, tiny_run):
    run = copy_run(tiny_run, tmp_path / "run")
    planted = [run / "results.tmp-final.csv", run / ".notes.tmp", run / "talk.partial.mp4",
               run / "frames" / "frame_00001.tmp-mine.png"]
    for p in planted:
        p.write_text("user data\n")
    ours = run / "frames" / (output.TMP_PREFIX + "123-frame_00009.png")
    ours.write_bytes(b"half a frame")
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr
    assert all(p.read_text() == "user data\n" for p in planted)
    assert not ours.exists()


def test_9_output_dir_expands_home(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    res = rti("run", *TINY, "--no-render", "--set", "output.dir=~/runs/x", cwd=work,
              env={"HOME": str(home)})
    assert res.returncode == 0, res.stderr
    assert (home / "runs" / "x" / "summary.json").is_file()
    assert not (work / "~").exists()


def test_9_merge_keys_and_nan(tmp_path):
    (tmp_path / "m.yaml").write_text(
        "defaults: &d {t_end: 0.2}\ntime:\n  <<: *d\nresolution: {nx: 16}\n")
    # (defaults is not a key of the configuration: the merge itself must parse)
    res = rti("run", "m.yaml", "--dry-run", cwd=tmp_path)
    one_line_error(res, 2, "defaults")
    assert "syntax" not in res.stderr
    (tmp_path / "m3.yaml").write_text(
        "case:\n  <<: {density_ratio: 3.0, reynolds: 100}\n  reynolds: 200\n")
    res = rti("run", "m3.yaml", "--dry-run", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "density_ratio: 3.0" in res.stdout and "reynolds: 200.0" in res.stdout
    one_line_error(rti("run", "--dry-run", "--set", "output.snapshot_times=[.nan]",
                       cwd=tmp_path), 2, "output.snapshot_times")


# ------------------------------------------------------ acceptance 2: planted files
def test_planted_user_files_survive_every_refusal_and_overwrite(tmp_path, tiny_run):
    """User files in the working folder, its parent, beside and inside run folders (in
    their frames/ and checkpoints/ too): after every refusal, every --overwrite and every
    resume of this sequence, each is still there, byte for byte, same mtime."""
    parent = tmp_path / "parent"
    work = parent / "work"
    (work / "data").mkdir(parents=True)
    planted = {
        parent / "thesis.tex": "\\section{RTI}\n",
        work / "config.yaml": "resolution: {nx: 16}\ntime: {t_end: 0.1}\n",
        work / "data" / "measurements.csv": "1,2\n",
        work / "summary.json": "{}\n",
        work / ".run.lock": "",
    }
    for p, text in planted.items():
        p.write_text(text)
    run = copy_run(tiny_run, work / "renders" / "mine")
    (work / "renders" / "beside.txt").write_text("beside\n")
    planted[work / "renders" / "beside.txt"] = "beside\n"

    def check():
        for p, text in planted.items():
            assert p.read_text() == text, p
        return {p: p.stat().st_mtime_ns for p in planted}

    stamps = check()
    steps = [
        (["run", "config.yaml", "-o", ".", "--overwrite"], 2),
        (["run", "config.yaml", "-o", "..", "--overwrite"], 2),
        (["run", "config.yaml", "-o", "data", "--overwrite"], 2),
        (["run", "config.yaml", "--set", "name=..", "--overwrite"], 2),
        (["run", "config.yaml", "--set", "name=.", "--overwrite"], 2),
        (["run", "config.yaml", "--set", "output.dir=.", "--overwrite"], 2),
        (["run", "config.yaml", "--set", "output.dir='~'", "--overwrite"], 2),
        (["run", "config.yaml", "-o", "/", "--overwrite"], 2),
        (["run", "--resume", "."], 2),
        (["run", "--resume", "data"], 2),
        (["run", *TINY, "-o", "renders/mine", "--overwrite"], 0),
        (["run", "--resume", "renders/mine", "--set", "time.t_end=0.3"], 0),
        (["run", *TINY, "-o", "renders/mine", "--overwrite"], 0),
        (["run", *TINY, "-o", "renders", "--overwrite"], 2),
        (["demo", "--out", ".", "--overwrite", "--quiet"], 2),
        (["demo", "--out", "data", "--overwrite", "--quiet"], 2),
    ]
    for args, code in steps:
        res = rti(*args, cwd=work, env={"HOME": str(work)})
        assert res.returncode == code, (args, res.stderr)
        assert "Traceback" not in res.stderr, (args, res.stderr)
        assert check() == stamps, args
    # the user files planted inside the run folder between the steps
    (run / "frames" / "annotated.png").write_bytes(b"user")
    (run / "checkpoints" / "model.pt").write_bytes(b"user")
    res = rti("run", *TINY, "-o", run, "--overwrite", cwd=work)
    one_line_error(res, 2, "annotated.png", "model.pt")
    assert (run / "frames" / "annotated.png").read_bytes() == b"user"
    assert (run / "checkpoints" / "model.pt").read_bytes() == b"user"
    assert check() == stamps


# ------------------------------------------- a second reading: links and bombs in folders
def test_a_symlinked_lock_file_is_never_written_through(tmp_path, tiny_run):
    victim = tmp_path / "thesis.txt"
    victim.write_text("PRECIOUS\n")
    run = copy_run(tiny_run, tmp_path / "run")
    (run / output.LOCK_NAME).unlink()
    (run / output.LOCK_NAME).symlink_to(victim)
    for args in (["run", *TINY, "-o", run, "--overwrite"], ["run", "--resume", run]):
        res = rti(*args)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        assert victim.read_text() == "PRECIOUS\n", args


@pytest.mark.parametrize("link", ["manifest", "frames"])
def test_resume_never_writes_through_a_link_in_the_folder(tmp_path, tiny_run, link):
    victim_dir = tmp_path / "photos"
    victim_dir.mkdir()
    (victim_dir / "frame_00001.png").write_bytes(b"holiday")
    victim = tmp_path / "notes.txt"
    victim.write_text("mine\n")
    run = copy_run(tiny_run, tmp_path / "run")
    if link == "manifest":
        (run / output.MANIFEST).unlink()
        (run / output.MANIFEST).symlink_to(victim)
    else:
        shutil.rmtree(run / "frames")
        (run / "frames").symlink_to(victim_dir)
    before = fingerprint(tmp_path / "photos"), victim.read_text()
    one_line_error(rti("run", "--resume", run, "--set", "time.t_end=0.3"), 2, "symlink")
    assert (fingerprint(tmp_path / "photos"), victim.read_text()) == before


def test_an_npz_that_declares_gigabytes_is_refused_unread(tmp_path):
    """A deflated .npz of a few kB whose header declares 2^40 float64: refused from the
    header, before any allocation."""
    import io
    import zipfile
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (1 << 40,)})
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("x.npy", header.getvalue() + b"\0" * 4096)
    t0 = time.perf_counter()
    with pytest.raises(output.DataError, match="GB"):
        output.load_npz(path, ("x",))
    assert time.perf_counter() - t0 < 1


def test_a_fifo_or_a_huge_sparse_file_is_refused_unread(tmp_path):
    fifo = tmp_path / "diagnostics.csv"
    os.mkfifo(fifo)
    with pytest.raises(output.DataError, match="not a regular file"):
        output.read_csv(fifo)
    sparse = tmp_path / "big.csv"
    with open(sparse, "wb") as f:
        f.truncate(output.MAX_READ_BYTES + 1)
    with pytest.raises(output.DataError, match="MiB"):
        output.read_csv(sparse)


def test_a_user_file_is_never_replaced_by_a_write(tmp_path, tiny_run):
    """The writers themselves refuse to replace a file this program did not write, in
    a run folder (a user's file under one of our names) and outside one."""
    run = copy_run(tiny_run, tmp_path / "run")
    (run / "summary.json").write_text("{\"mine\": true}\n")     # a user's edit
    with pytest.raises(output.DataError, match="not written by rti-taichi"):
        output.write_json(run / "summary.json", {})
    assert json.loads((run / "summary.json").read_text()) == {"mine": True}
    elsewhere = tmp_path / "paper.png"
    elsewhere.write_bytes(b"figure 3")
    with pytest.raises(output.DataError):
        output.atomic_write_bytes(elsewhere, b"ours")
    assert elsewhere.read_bytes() == b"figure 3"
    output.atomic_write_bytes(elsewhere, b"ours", replace_foreign=True)   # --overwrite
    assert elsewhere.read_bytes() == b"ours"


def test_resume_does_not_touch_a_nested_run_folder(tmp_path, tiny_run):
    run = copy_run(tiny_run, tmp_path / "run")
    inner = copy_run(tiny_run, run / "frames" / "inner")
    tmp_of_inner = inner / (output.TMP_PREFIX + "busy-diagnostics.csv")
    tmp_of_inner.write_text("being written\n")
    from rti_taichi.io import runfolder
    runfolder.remove_temporaries(run)
    assert tmp_of_inner.exists()


def test_a_sweep_member_key_cannot_lead_out_of_the_sweep_folder(tmp_path):
    from rti_taichi.app.sweep import load_sweep
    victim = tmp_path / "victim"
    victim.mkdir()
    f = tmp_path / "trav.yaml"
    f.write_text(f"base: {{resolution: {{nx: 16}}}}\nmembers:\n"
                 f"  - {{\"x.{victim}/n\": 1}}\n  - {{\"y.../../n\": 2}}\n")
    sw = load_sweep(f, output_dir=str(tmp_path / "out"))
    for m in sw.members:
        assert m.run_dir.parent == tmp_path / "out", m.run_dir
        assert "/" not in m.name and ".." not in m.name.split("=")[0], m.name


def test_a_sweep_of_billions_of_members_is_refused_at_once(tmp_path):
    f = tmp_path / "big.yaml"
    values = list(range(40))
    f.write_text("base: {resolution: {nx: 16}}\ngrid:\n" + "".join(
        f"  {k}: {values}\n" for k in ("case.bond", "case.reynolds", "case.density_ratio",
                                       "case.gravity", "case.rho_light", "case.width")))
    t0 = time.perf_counter()
    one_line_error(rti("sweep", f, "--dry-run", cwd=tmp_path), 2, "members")
    assert time.perf_counter() - t0 < 20


def test_demo_with_a_bad_thread_count_leaves_no_folder(tmp_path):
    res = rti("demo", "--out", tmp_path / "d", "--quiet", env={"RTI_TAICHI_THREADS": "0"})
    one_line_error(res, 2, "RTI_TAICHI_THREADS")
    assert not (tmp_path / "d").exists()


def test_render_refuses_an_absurd_frame_rate(tmp_path, tiny_run):
    for fps in ("inf", "1e-300", "nan"):
        one_line_error(rti("render", tiny_run, "--fps", fps, "--out", tmp_path / "r"), 2,
                       "--fps")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("value", ["16,inf", "nan", "16,-inf"])
def test_study_refuses_non_finite_resolutions(tmp_path, value):
    one_line_error(rti("study", "convergence", "--resolutions", value, "--dry-run",
                       cwd=tmp_path), 2, "--resolutions")


def test_resume_after_editing_a_time_key_in_config_yaml(tmp_path, tiny_run):
    """config.yaml is the run's input: a time key edited there (not with --set) is
    taken, and the file is rewritten as the resolved configuration."""
    run = copy_run(tiny_run, tmp_path / "run")
    text = (run / "config.yaml").read_text()
    assert "t_end: 0.2" in text
    (run / "config.yaml").write_text(text.replace("t_end: 0.2", "t_end: 0.3"))
    res = rti("run", "--resume", run)
    assert res.returncode == 0, res.stderr
    assert json.loads((run / "summary.json").read_text())["t_star_end"] == pytest.approx(0.3)
    assert output.is_own(run / "config.yaml")


def _nan_row_checkpoint(folder):
    """A checkpoint of a small state whose second diagnostics row holds a NaN (a value
    that could not be computed: a colour mode with an empty grid node, the tip of a phase
    with no particle left), as the run loop keeps its rows."""
    from tests.helpers import make_sim

    sim = make_sim("resolution.nx=8")
    state = sim.get_state()
    state["rows"] = [{"t_star": 0.0, "y_spike": 0.5, "dt_limit": ""},
                     {"t_star": 0.05, "y_spike": float("nan"), "dt_limit": "cfl"}]
    state["frame_index"] = 2
    return checkpoint.save(folder, state, sim.cfg.to_dict())


def test_7_a_checkpoint_whose_rows_hold_nan_loads_back(tmp_path):
    """The JSON holds the NaN as null (strict JSON); the checkpoint still checks, and its
    rows come back with NaN, as the run had them, so that a resumed run's
    diagnostics.csv is an uninterrupted one's.  (Until this release the checksum was
    taken over the NaN and checked over the null: every checkpoint of such a run was
    refused as damaged, and the run could not be resumed.)"""
    import math

    path = _nan_row_checkpoint(tmp_path)
    assert json.loads(path.read_text())["rows"][1]["y_spike"] is None
    rows = checkpoint.load(path)["rows"]
    assert math.isnan(rows[1]["y_spike"]) and rows[0]["y_spike"] == 0.5
    assert [r["dt_limit"] for r in rows] == ["", "cfl"]


def test_7_an_earlier_releases_checkpoint_with_nan_rows_loads(tmp_path):
    """A checkpoint written before this release (its checksum over the rows' NaN) loads."""
    path = _nan_row_checkpoint(tmp_path)
    meta = json.loads(path.read_text())
    body = {k: v for k, v in meta.items() if k != "json_sha256"}
    body["rows"] = [{k: (float("nan") if v is None else v) for k, v in r.items()}
                    for r in body["rows"]]
    meta["json_sha256"] = hashlib.sha256(
        json.dumps(body, sort_keys=True, allow_nan=True).encode()).hexdigest()
    path.write_text(json.dumps(meta, indent=2))
    assert np.isnan(checkpoint.load(path)["rows"][1]["y_spike"])
    meta["rows"][0]["y_spike"] = 0.25                       # and a real change is caught
    path.write_text(json.dumps(meta, indent=2))
    with pytest.raises(output.DataError, match="checksum mismatch"):
        checkpoint.load(path)


# ------------------------------------------- resume: what a review found (session 17)
def test_a_run_killed_after_its_wall_checkpoint_takes_no_further_step(tmp_path):
    """The run stops at the wall, its checkpoint is on disk, then the process dies before
    summary.json (here: removed).  The resume knows from the checkpoint that the run is
    over: no step more, no row more (it used to step past the wall)."""
    run = tmp_path / "run"
    wall = ["--quiet", "--no-render", "--set", "resolution.nx=16",
            "--set", "case.interface.mean=0.2", "--set", "time.t_end=0.5"]
    assert rti("run", *wall, "-o", run).returncode == 0
    first = json.loads((run / "summary.json").read_text())
    assert first["status"] == "stopped_at_wall"
    table = (run / "diagnostics.csv").read_text()
    (run / "summary.json").unlink()
    res = rti("run", "--resume", run, "--no-render")
    assert res.returncode == 0, res.stderr
    again = json.loads((run / "summary.json").read_text())
    assert again["status"] == "stopped_at_wall"
    assert again["steps"] == first["steps"] and again["steps_this_session"] == 0
    assert (run / "diagnostics.csv").read_text() == table


def test_a_refused_resume_leaves_damaged_checkpoints_where_they_are(tmp_path, tiny_run):
    """A damaged newest checkpoint and an edited case key: the resume is refused (exit 2)
    and the folder is as it was (the damaged checkpoint was renamed before the check)."""
    run = copy_run(tiny_run, tmp_path / "run")
    newest = checkpoint.listing(run / "checkpoints")[-1][1].with_suffix(".npz")
    newest.write_bytes(newest.read_bytes()[:100])
    cfg = run / "config.yaml"
    cfg.write_text(cfg.read_text().replace("density_ratio: 1.8", "density_ratio: 5.0"))
    before = fingerprint(run)
    res = rti("run", "--resume", run)
    one_line_error(res, 2, "case.density_ratio")
    assert fingerprint(run) == before


@pytest.mark.parametrize("text", ["[]", "7", '"done"', "{"])
def test_resume_reads_a_damaged_summary_as_none(tmp_path, tiny_run, text):
    """summary.json changed by someone (valid JSON that is not a mapping, or none): read
    as no summary (it was a traceback), and, not being ours as it is, never replaced."""
    run = copy_run(tiny_run, tmp_path / "run")
    (run / "summary.json").write_text(text)
    res = rti("run", "--resume", run, "--set", "time.t_end=0.3")
    one_line_error(res, 2, "summary.json", "not written by rti-taichi")
    assert (run / "summary.json").read_text() == text


def test_resume_renders_as_the_run_did(tmp_path, tiny_run):
    """A rendered run resumed with --no-render would leave a video of one session only:
    refused in one line, nothing written.  A run begun with --no-render resumes without
    frames, flag or not (it used to start frames at the resume, and a video of the
    second session alone)."""
    run = copy_run(tiny_run, tmp_path / "run")
    before = fingerprint(run)
    one_line_error(rti("run", "--resume", run, "--no-render", "--set", "time.t_end=0.3"),
                   2, "without --no-render")
    assert fingerprint(run) == before
    plain = tmp_path / "plain"
    assert rti("run", *TINY, "--no-render", "-o", plain).returncode == 0
    res = rti("run", "--resume", plain, "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr
    assert "resumes without them" in res.stdout
    assert not (plain / "frames").exists() and not (plain / "video.mp4").exists()


def test_8_a_run_that_lost_its_frames_goes_on_with_no_render(tmp_path, tiny_run):
    """A second reading found the resume check above left a run whose frames were
    deleted (to save disk) with no way on: refused without --no-render (a frame is
    missing) and with it (it rendered).  --no-render goes ahead when the frames can no
    longer make the video, says so on stderr, and leaves video.mp4 as it was; a run
    with its frames still refuses --no-render."""
    run = copy_run(tiny_run, tmp_path / "run")
    video = (run / "video.mp4").read_bytes()
    shutil.rmtree(run / "frames")
    res = rti("run", "--resume", run, "--quiet", "--set", "time.t_end=0.3")
    assert "--no-render" in one_line_error(res, 2, "frame_00000.png is missing")
    res = rti("run", "--resume", run, "--quiet", "--no-render", "--set", "time.t_end=0.3")
    assert res.returncode == 0, res.stderr
    assert "rti-taichi: warning:" in res.stderr and "video.mp4 stays as it was" in res.stderr
    assert (run / "video.mp4").read_bytes() == video
    assert json.loads((run / "summary.json").read_text())["t_star_end"] == pytest.approx(0.3)
    whole = copy_run(tiny_run, tmp_path / "whole")
    res = rti("run", "--resume", whole, "--quiet", "--no-render", "--set", "time.t_end=0.3")
    one_line_error(res, 2, "rendered frames")


def test_8_a_sweep_resumes_a_member_that_lost_its_frames_without_them(tmp_path, tiny_run):
    """The sweep's choice for a resumed member is the run's: frames as the checkpoint
    says, off when they can no longer make the video (it passed --no-render by frame 0
    alone, which the run then refused)."""
    from rti_taichi.app.sweep.run import _resume_renders

    assert _resume_renders(tiny_run) == (True, "")
    run = copy_run(tiny_run, tmp_path / "run")
    (run / "frames" / "frame_00001.png").unlink()
    on, why = _resume_renders(run)
    assert not on and "frame_00001.png is missing" in why
    quiet = tmp_path / "quiet"
    assert rti("run", *TINY, "--no-render", "-o", quiet).returncode == 0
    assert _resume_renders(quiet) == (False, "")


def test_8_a_resume_blames_the_file_or_the_set_that_is_wrong(tmp_path, tiny_run):
    """An error in the run folder's config.yaml names the file (it named only the key);
    one that only the --set makes (t_end below a snapshot time of the file) names the
    key, not the file."""
    run = copy_run(tiny_run, tmp_path / "run")
    res = rti("run", "--resume", run, "--quiet", "--set", "time.t_end=0.15")
    line = one_line_error(res, 2, "output.snapshot_times")
    assert "config.yaml" not in line
    with open(run / "config.yaml", "a") as f:
        f.write("bogus_key: 1\n")
    res = rti("run", "--resume", run, "--quiet")
    one_line_error(res, 2, str(run / "config.yaml"), "bogus_key")


def test_read_csv_names_a_missing_finite_column(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(output.DataError, match="no column t_star"):
        output.read_csv(path, required=("a",), finite=("t_star",))
