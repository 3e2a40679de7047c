"""The live view (rti_taichi/app/live.py): its HTTP endpoints without a browser (fast),
the CLI's option errors, and ``rti-taichi demo --live`` driven in a real headless browser
(Debian's chromium and chromium-driver with selenium; skipped, saying what is missing,
where they are not installed)."""
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import imageio.v3 as iio
import numpy as np
import pytest

from rti_taichi.analysis.growth import theory_rates
from rti_taichi.app.demo import demo_config
from rti_taichi.app.live import LiveView
from rti_taichi.config import ConfigError
from rti_taichi.io.video import png_bytes

CHROMIUM = os.environ.get("RTI_TAICHI_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("RTI_TAICHI_CHROMEDRIVER", "/usr/bin/chromedriver")


def _get(url, headers=None):
    """(status, headers, body) of a GET; an HTTP error status is returned, not raised."""
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers, exc.read()


def _row(a):
    return {"t_star": 0.0, "mode_amplitude": a}


def test_endpoints_with_a_fake_frame(tmp_path):
    cfg = demo_config()
    view = LiveView(cfg, tmp_path, port=0, announce=False)
    try:
        base = view.url
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/", base)
        assert view._server.server_address[0] == "127.0.0.1"   # this machine only

        code, hdr, page = _get(base)
        assert code == 200 and hdr["Content-Type"].startswith("text/html")
        html = page.decode()
        # self-contained: no address of any host at all, no external script or style
        assert not re.search(r"https?://|//[a-z0-9.-]+\.[a-z]{2,}/", html, re.I)
        assert "<video" in html and "video.mp4" in html and "<svg" in html

        # DNS rebinding: a page of evil.example pointed at 127.0.0.1 gets nothing; the
        # names a browser uses for this machine do
        for host, want in (("evil.example", 403), ("evil.example:80", 403),
                           (f"localhost:{view.port}", 200), (f"127.0.0.1:{view.port}", 200),
                           (f"[::1]:{view.port}", 200)):
            assert _get(base + "state.json", {"Host": host})[0] == want, host
        from rti_taichi.app.live import _host_allowed
        assert not _host_allowed("[::1", "127.0.0.1") and not _host_allowed(None, "::1")
        assert _host_allowed("evil.example", "0.0.0.0")       # opened to the network

        code, _, body = _get(base + "state.json")
        s = json.loads(body)
        assert code == 200 and s["status"] == "starting" and s["frame"] == 0
        assert not s["ended"] and s["t"] == [] and s["t_end"] == cfg.time.t_end
        n = theory_rates(cfg)["viscous"] * cfg.derived().time_unit
        assert s["theory"]["n"] == pytest.approx(n) and s["theory"]["why"] is None
        assert _get(base + "frame.png")[0] == 404
        assert _get(base + "video.mp4")[0] == 404

        rng = np.random.default_rng(0)
        img1 = rng.integers(0, 256, (48, 32, 3), dtype=np.uint8)
        img2 = rng.integers(0, 256, (48, 32, 3), dtype=np.uint8)
        # the run's thread passes the image, its output thread the encoded PNG: the
        # counter moves, and the bytes served are the output thread's, not re-encoded
        view.frame(0.0, img1, _row(0.08), 0.0, None)
        assert json.loads(_get(base + "state.json")[2])["frame"] == 0
        assert _get(base + "frame.png")[0] == 404
        enc1 = png_bytes(img1)
        view.frame_encoded(enc1, 0.0)
        code, hdr, png1 = _get(base + "frame.png")
        assert code == 200 and hdr["Content-Type"] == "image/png" and hdr["X-Frame"] == "1"
        assert png1 == enc1
        np.testing.assert_array_equal(iio.imread(png1), img1)
        view.frame(0.5, img2, _row(float("nan")), 0.1, 12.5)
        view.frame_encoded(png_bytes(img2), 0.5)
        code, hdr, png2 = _get(base + "frame.png")
        assert hdr["X-Frame"] == "2" and float(hdr["X-Frame-T"]) == 0.5
        np.testing.assert_array_equal(iio.imread(png2), img2)

        s = json.loads(_get(base + "state.json")[2])      # strict JSON: NaN is null
        assert s["status"] == "running" and s["frame"] == 2
        assert s["t"] == [0.0, 0.5] and s["a"] == [0.08, None]
        assert s["fraction"] == 0.1 and s["eta_s"] == 12.5
        # only the new points when the page says what it has
        view.frame(1.0, img2, _row(0.1), 0.2, 10.0)
        s = json.loads(_get(base + f"state.json?since=2&gen={s['gen']}")[2])
        assert s["since"] == 2 and s["t"] == [1.0] and s["a"] == [0.1] and s["n_points"] == 3

        video = bytes(range(256)) * 40
        (tmp_path / "video.mp4").write_bytes(video)
        assert _get(base + "video.mp4")[0] == 404            # not before the end
        view.finished("completed", {"wall_s": 12.25, "reason": "", "t_star_end": 1.0})
        s = json.loads(_get(base + "state.json")[2])
        assert s["ended"] and s["status"] == "completed" and s["wall_s"] == 12.25
        assert s["video"] and s["fraction"] == 1.0
        code, hdr, body = _get(base + "video.mp4")
        assert code == 200 and body == video and hdr["Content-Type"] == "video/mp4"
        code, hdr, body = _get(base + "video.mp4", {"Range": "bytes=100-199"})
        assert code == 206 and body == video[100:200]
        assert hdr["Content-Range"] == f"bytes 100-199/{len(video)}"
        assert _get(base + "video.mp4", {"Range": "bytes=-10"})[2] == video[-10:]
        assert _get(base + "video.mp4", {"Range": f"bytes={len(video)}-"})[0] == 416
        for path in ("nothing", "../config.yaml", "frames/frame_00000.png"):
            assert _get(base + path)[0] == 404
    finally:
        view.close()
    with pytest.raises(OSError):
        urllib.request.urlopen(base + "state.json", timeout=2)


def test_the_view_counts_what_serving_cost(tmp_path, capsys):
    """Every request is counted with its CPU time on its own thread -- also on a kept-alive
    connection that is still open when the view closes -- and the closing line says it."""
    import http.client

    view = LiveView(demo_config(), tmp_path, port=0, announce=True)
    conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=10)
    try:
        for _ in range(3):
            assert _get(view.url + "state.json")[0] == 200
        for _ in range(2):                                  # one kept-alive connection
            conn.request("GET", "/state.json")
            assert conn.getresponse().read()
        c = view.cost()
        assert c["requests"] == 5
        # a JSON answer is tens of microseconds of CPU; a second would be a busy loop
        assert 0.0 < c["cpu_s"] < 1.0
    finally:
        view.close()
        conn.close()
    err = capsys.readouterr().err
    assert re.search(r"live view closed: 5 requests served in \d+\.\d{3} s of CPU", err)


def test_resume_continues_the_plot(tmp_path):
    """A resumed run's page starts with the amplitudes so far (diagnostics.csv); the rows
    after the checkpoint, which the run computes again, replace the preloaded ones."""
    (tmp_path / "diagnostics.csv").write_text(
        "t_star,t,mode_amplitude\n0,0,0.08\n0.5,0.5,0.09\n1.0,1.0,0.11\n")
    with LiveView(demo_config(), tmp_path, port=0, resume=True, announce=False) as view:
        s = view.state()
        assert s["t"] == [0.0, 0.5, 1.0] and s["a"] == [0.08, 0.09, 0.11]
        view.frame(0.5, None, _row(0.095), 0.1, None)      # (a run without frames)
        s2 = view.state(since=3, gen=s["gen"])              # the page's old series is void
        assert s2["gen"] != s["gen"] and s2["since"] == 0
        assert s2["t"] == [0.0, 0.5] and s2["a"] == [0.08, 0.095] and s2["frame"] == 0
        assert s2["render"] is False                        # the page says so


def test_port_errors(tmp_path):
    cfg = demo_config()
    with LiveView(cfg, tmp_path, port=0, announce=False) as first:
        with pytest.raises(ConfigError, match=rf"--port: port {first.port} on 127.0.0.1 is "
                                              rf"in use.*--port \d+ is free now.*--port 0"):
            LiveView(cfg, tmp_path, port=first.port, announce=False)
        for bad in (-1, 65536):
            with pytest.raises(ConfigError, match="not a port number"):
                LiveView(cfg, tmp_path, port=bad, announce=False)

        # the CLI: one line, exit 2, and the run folder is not created
        def cli(*args):
            res = subprocess.run([sys.executable, "-m", "rti_taichi", *args], cwd=tmp_path,
                                 capture_output=True, text=True, timeout=120)
            return res.returncode, res.stderr.strip().splitlines()

        code, err = cli("run", "--live", "--port", str(first.port), "-o", "r1")
        assert code == 2 and len(err) == 1 and "in use" in err[0], err
        assert err[0].startswith("rti-taichi: error: --port:")
        assert not (tmp_path / "r1").exists()
        code, err = cli("demo", "--live", "--port", "70000", "--out", "d1")
        assert code == 2 and err == ["rti-taichi: error: --port: 70000 is not a port number "
                                     "(0..65535; 0: any free port)"]
        code, err = cli("run", "--port", "9000", "-o", "r2")
        assert code == 2 and err == ["rti-taichi: error: --port: needs --live"]
        assert not (tmp_path / "r1").exists() and not (tmp_path / "r2").exists()
        assert not (tmp_path / "d1").exists()


def test_a_taken_default_port_picks_another(tmp_path, monkeypatch):
    """Two live runs at once without --port: the second takes a free port of its own
    (and says which on stderr, as every live view does); with an explicit --port the
    second is refused naming a free one (test_port_errors)."""
    from types import SimpleNamespace

    from rti_taichi.app import live

    cfg = demo_config()
    with LiveView(cfg, tmp_path, port=0, announce=False) as first:
        monkeypatch.setattr(live, "DEFAULT_PORT", first.port)
        args = SimpleNamespace(live=True, port=None, host=None, live_linger=0.0)
        with live.session(args, cfg, tmp_path) as second:
            assert second.port not in (first.port, 0)
            body = _get(f"http://127.0.0.1:{second.port}/state.json")[2]
            assert json.loads(body)["name"] == cfg.name


# --------------------------------------------------------------------------- the browser
# FNV-1a of the pixels the page shows in its <img id="frame"> (drawn to a canvas: what
# the browser decoded, not what the server sent), the page's frame counter, and whether
# the page shows the end of the run.
PAGE_PROBE = """
const img = document.getElementById('frame');
const ended = document.getElementById('ended').style.display === 'block';
if (img.hidden || !img.complete || !img.naturalWidth) return [null, null, ended];
const c = window.__probe || (window.__probe = document.createElement('canvas'));
c.width = img.naturalWidth; c.height = img.naturalHeight;
const g = c.getContext('2d');
g.drawImage(img, 0, 0);
const d = g.getImageData(0, 0, c.width, c.height).data;
let h = 2166136261;
for (let i = 0; i < d.length; i++) { h ^= d[i]; h = Math.imul(h, 16777619) >>> 0; }
return [h, img.dataset.frame, ended];
"""


@pytest.fixture
def browser():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (pip install '.[test]')")
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            pytest.skip(f"{path} not found (Debian: apt-get install {package})")
    options = Options()
    options.binary_location = CHROMIUM        # the system's browser: selenium downloads none
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,900", "--hide-scrollbars", "--mute-audio",
                "--autoplay-policy=no-user-gesture-required"):
        options.add_argument(arg)
    # a driver path given: selenium's own driver manager (which downloads) is not used
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    # the page's own area 1280 x 900 (a window of that size has less: its frame)
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
        "width": 1280, "height": 900, "deviceScaleFactor": 1, "mobile": False})
    try:
        yield driver
    finally:
        driver.quit()


def _read_lines(stream, into: queue.Queue, keep: list):
    for line in stream:
        keep.append(line)
        into.put(line)


def test_demo_live_in_browser(tmp_path, browser):
    """`rti-taichi demo --live`: the page shows >= 10 distinct frames while the run goes,
    then says that the run has ended and offers its video; Ctrl-C in the linger: exit 0."""
    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-X", "faulthandler", "-c",
         "import faulthandler, signal, sys; faulthandler.register(signal.SIGUSR1); "
         "from rti_taichi.app.cli import main; sys.exit(main())",
         "demo", "--live", "--port", "0", "--quiet",
         "--live-linger", "120", "--out", str(out), "--set", "resolution.nx=24"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    err, outl = [], []
    threading.Thread(target=_read_lines, args=(proc.stderr, lines, err), daemon=True).start()
    threading.Thread(target=_read_lines, args=(proc.stdout, queue.Queue(), outl),
                     daemon=True).start()

    def wait_line(pattern, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                m = re.search(pattern, lines.get(timeout=0.5))
            except queue.Empty:
                if proc.poll() is not None:
                    break
                continue
            if m:
                return m
        pytest.fail(f"no line matching {pattern!r} (exit {proc.poll()}): {''.join(err)}")

    try:
        url = wait_line(r"rti-taichi: live view on (http://127\.0\.0\.1:\d+/)$", 60)[1]
        browser.get(url)
        running, counters, deadline = set(), set(), time.monotonic() + 150
        while time.monotonic() < deadline:
            h, n, ended = browser.execute_script(PAGE_PROBE)
            if ended:
                break
            if h is not None:
                running.add(h)
                counters.add(n)
            time.sleep(0.05)
        else:
            pytest.fail(f"the page never showed the end of the run: {''.join(err)}")
        print(f"{len(running)} distinct frames seen on the page during the run")
        assert len(running) >= 10, f"{len(running)} distinct frames seen during the run"
        assert len(counters) >= 10                     # ... and as many frame numbers shown

        box = browser.find_element("id", "ended")
        assert box.is_displayed() and box.get_attribute("data-status") == "stopped_at_wall"
        assert "The run has ended" in box.text and "Wall time" in box.text
        assert "ended: stopped_at_wall" in browser.find_element("id", "pill").text
        video = browser.find_element("id", "video")
        assert video.is_displayed() and video.get_attribute("src").endswith("/video.mp4")
        link = browser.find_element("id", "videolink")
        assert link.is_displayed() and link.get_attribute("href") == url + "video.mp4"
        # the video is served and the browser reads it (its metadata at least)
        end = time.monotonic() + 20
        while browser.execute_script("return document.getElementById('video').readyState") < 1:
            assert time.monotonic() < end, browser.execute_script(
                "const e = document.getElementById('video').error; return e && e.code")
            time.sleep(0.1)
        # the last frame of the run is the one on the page
        n_frames = len(list((out / "frames").glob("frame_*.png")))
        end = time.monotonic() + 10
        while browser.execute_script(PAGE_PROBE)[1] != str(n_frames):
            assert time.monotonic() < end, "the page does not show the last frame"
            time.sleep(0.1)
        browser.save_screenshot(str(tmp_path / "live_view.png"))

        wait_line(r"live view stays up for 120 s \(Ctrl-C to quit\)", 60)
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:   # say where it hangs (faulthandler, below)
            proc.send_signal(signal.SIGUSR1)
            time.sleep(2)
            raise AssertionError("no exit 60 s after Ctrl-C in the linger:\n"
                                 + "".join(err)[-4000:]) from None
        assert code == 0, "".join(err)[-2000:]
        assert "Traceback" not in "".join(err) and "interrupted" not in "".join(err)
        assert json.loads((out / "summary.json").read_text())["status"] == "stopped_at_wall"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_ctrl_c_stops_the_server_and_the_run_resumes(tmp_path):
    """Ctrl-C during a --live run: exit 130, the server is gone (the port refuses), and
    the folder resumes to completion."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rti_taichi", "run", "--live", "--port", "0", "--quiet",
         "-o", str(out), "--no-render", "--set", "resolution.nx=20",
         "--set", "time.t_end=3", "--set", "output.checkpoint_every=0.1"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    err: list = []
    threading.Thread(target=_read_lines, args=(proc.stderr, lines, err), daemon=True).start()
    threading.Thread(target=_read_lines, args=(proc.stdout, queue.Queue(), []),
                     daemon=True).start()
    try:
        deadline, url = time.monotonic() + 120, None
        while url is None and time.monotonic() < deadline:
            m = re.search(r"live view on (http://127\.0\.0\.1:\d+/)", lines.get(timeout=120))
            url = m and m.group(1)
        assert url, "".join(err)
        while json.loads(_get(url + "state.json")[2]).get("t_star") in (None, 0.0):
            assert time.monotonic() < deadline, "".join(err)
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130, "".join(err)
    finally:
        if proc.poll() is None:
            proc.kill()
    with pytest.raises(OSError):
        urllib.request.urlopen(url + "state.json", timeout=5)
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "run", "--resume", str(out),
                          "--quiet"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def test_the_linger_s_ctrl_c_handler_needs_no_lock(monkeypatch):
    """A signal handler runs between two bytecodes of the main thread, also while that
    thread holds a lock: one that sets an Event deadlocked when the main thread was inside
    that Event's wait (the browser test hung once after Ctrl-C).  The wait makes no
    threading primitive, and a handler run in the middle of it (here: from within its
    sleep, as a signal arriving then would) ends it, and the old handlers come back."""
    import threading

    from rti_taichi.app import live

    def no_primitive(*_a, **_k):
        raise AssertionError("the Ctrl-C path of the linger made a lock")

    for name in ("Event", "Lock", "RLock", "Condition", "Semaphore"):
        monkeypatch.setattr(threading, name, no_primitive)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    sleeps = []

    def sleep(seconds):
        sleeps.append(seconds)
        if len(sleeps) == 3:
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        if len(sleeps) > 10:    # the handler did not end the wait: fail, do not spin
            raise AssertionError("the wait went on after its Ctrl-C handler ran")

    monkeypatch.setattr(live.time, "sleep", sleep)
    live._wait_or_interrupt(600)
    assert len(sleeps) == 3
    assert {s: signal.getsignal(s) for s in before} == before


def test_ctrl_c_right_after_the_linger_notice_is_never_lost():
    """In a process that starts with SIGINT ignored (a background job, as CI runs us), a
    Ctrl-C sent the moment the linger's notice appears ends the wait: the handlers are in
    place before the notice is printed (CI once lost that race and hung 60 s)."""
    code = ("import sys, time; from rti_taichi.app.live import _wait_or_interrupt; "
            "t = time.monotonic(); _wait_or_interrupt(60, 'waiting'); "
            "sys.exit(0 if time.monotonic() - t < 30 else 1)")
    for _ in range(5):      # the old order lost the race now and then, not always
        proc = subprocess.Popen(
            [sys.executable, "-c", code], stderr=subprocess.PIPE, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        try:
            assert proc.stderr.readline().strip() == "waiting"
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=30) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
