"""Live view of a run in the browser: ``rti-taichi run --live`` and ``rti-taichi demo --live``.

A standard-library HTTP server (:class:`http.server.ThreadingHTTPServer`, in a daemon
thread) bound to 127.0.0.1 unless ``--host`` says otherwise.  It serves one
self-contained page (inline CSS and JavaScript, nothing loaded from anywhere else) that
polls the run's state and shows the newest frame, t*, the progress with its ETA, the
interface's first-mode amplitude against the linear theory's a0 cosh(n t*), and, when
the run has ended, how it ended and its video.

Routes (GET; nothing else is served, no file is looked up from a request's path):

* ``/``            the page;
* ``/state.json``  t_star, fraction, eta_s (s), status, frame (counter), wall_s, the
  amplitude series (``?since=N&gen=G``: only the points from index N on), theory;
* ``/frame.png``   the newest frame (headers ``X-Frame``: its counter, ``X-Frame-T``: its t*);
  404 before the first;
* ``/video.mp4``   the run's video once the run has ended (byte ranges, for seeking).

The run must not pay for being watched: :meth:`LiveView.frame` runs on the run's thread
and only stores two floats of the row, and the frames served are the PNG bytes that the
run's output thread has encoded for frames/ anyway (:meth:`LiveView.frame_encoded`).
Encoding each frame again on a server thread took the second core from the run's
parallel kernels: +6.1 % wall time (mean of ten rounds at 60x120; up to +19.2 %) against
+1.2 % once the run's own PNG was served (README, "Live view in the browser").
What watching costs is counted (:meth:`LiveView.cost`: the server threads' CPU time and
the requests served) and said in one line when the view closes.
"""
from __future__ import annotations

import csv
import io
import ipaddress
import json
import math
import re
import socket
import sys
import threading
import time
from contextlib import contextmanager
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from ..config import ConfigError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_LINGER_S = 10.0
CHUNK = 1 << 16                  # bytes per write of the video
ENDED_BY_SIGNAL = ("interrupted",)   # a run stopped by Ctrl-C: no linger, the user wants out


# ----------------------------------------------------------------------------- CLI options
def add_arguments(parser) -> None:
    """``--live``, ``--port``, ``--host``, ``--live-linger`` (run and demo share them)."""
    g = parser.add_argument_group("live view")
    g.add_argument("--live", action="store_true",
                   help="serve a page that shows the run as it goes (frame, progress, "
                        "growth against theory, the video at the end)")
    g.add_argument("--port", type=int, default=None, metavar="N",
                   help=f"port of the live view (default {DEFAULT_PORT}; 0: any free port)")
    g.add_argument("--host", default=None, metavar="H",
                   help=f"address the live view listens on (default {DEFAULT_HOST}: this "
                        f"machine only; 0.0.0.0 opens it to the network)")
    g.add_argument("--live-linger", type=float, default=None, metavar="S",
                   help=f"seconds the live view stays up after the run (default "
                        f"{DEFAULT_LINGER_S:g}; 0: exit at once)")


class _Off:
    """What :func:`session` gives without --live: no observer, nothing to wait for."""
    observers = ()

    def linger(self, code: int) -> int:
        return code


@contextmanager
def session(args, cfg, run_dir, resume: bool = False):
    """``with live.session(args, cfg, run_dir, resume) as live:`` ... ``Run(...,
    observers=live.observers)`` ... ``return live.linger(code)``.  The server is bound on
    entry (a taken port is an error before anything is written to disk) and always shut
    down on exit; without ``--live`` it does nothing (and refuses the other options)."""
    from ..config import ConfigError

    given = [o for o, v in (("--port", args.port), ("--host", args.host),
                            ("--live-linger", args.live_linger)) if v is not None]
    if not args.live:
        if given:
            raise ConfigError(given[0], "needs --live")
        yield _Off()
        return
    linger = DEFAULT_LINGER_S if args.live_linger is None else args.live_linger
    if not (math.isfinite(linger) and linger >= 0):
        raise ConfigError("--live-linger", f"{linger:g} is not a number of seconds >= 0")
    host = DEFAULT_HOST if args.host is None else args.host
    try:
        view = LiveView(cfg, run_dir, host=host,
                        port=DEFAULT_PORT if args.port is None else args.port,
                        resume=resume, linger_s=linger)
    except PortInUse:
        if args.port is not None:    # the user's own choice: say which port is free
            raise
        # the default port is taken (a second live run, most likely): any free port
        # instead, announced as always on stderr
        view = LiveView(cfg, run_dir, host=host, port=0, resume=resume, linger_s=linger)
    try:
        yield view
    finally:
        view.close()


# ------------------------------------------------------------------------------ the view
SIGNAL_POLL_S = 0.2   # s: the longest a Ctrl-C in the linger waits for its handler


def _wait_or_interrupt(seconds: float, announce: str = "") -> None:
    """Print ``announce`` (stderr), then wait ``seconds`` or until SIGINT / SIGTERM.  The
    handlers are this wait's own, as the run loop's are the run's (app/runner.py): a
    process started with SIGINT ignored (a background job of a script) would otherwise
    sleep through Ctrl-C.  They are in place before the announcement, so that a Ctrl-C
    sent by someone who has read it is never lost."""
    import signal

    # The handler only appends to a list: no lock.  CPython runs a handler between two
    # bytecodes of the main thread, wherever that thread is -- also inside a lock that
    # the handler would need.  An Event's set() from the handler, with the main thread in
    # that Event's wait(), deadlocked on the Event's own lock (the browser test hung once
    # after Ctrl-C: the handler's set() stuck in Condition.__enter__ called from wait()).
    stopped: list[int] = []
    on_main = threading.current_thread() is threading.main_thread()
    # (signals reach only the main thread)
    old = ({s: signal.signal(s, lambda signum, _: stopped.append(signum))
            for s in (signal.SIGINT, signal.SIGTERM)} if on_main else {})
    try:
        if announce:
            print(announce, file=sys.stderr, flush=True)
        # in slices: CPython runs a signal's handler on the main thread only when that
        # thread runs Python code, and a signal the kernel hands to another thread (the
        # server's) does not interrupt the main thread's sleep -- one wait of `seconds`
        # then slept through Ctrl-C (seen once in the browser test)
        deadline = time.monotonic() + seconds
        while not stopped and (left := deadline - time.monotonic()) > 0:
            time.sleep(min(left, SIGNAL_POLL_S))
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class PortInUse(ConfigError):
    """The port asked for is taken (a one-line user error, exit 2)."""


def theory_curve(cfg) -> dict:
    """The linear theory's rate for the page: {'n': rate in 1/t* or None, 'kind':
    'viscous' | 'inviscid', 'why': None or why there is no curve}."""
    try:
        from ..analysis.growth import theory_rates
        rates = theory_rates(cfg)
        unit = cfg.derived().time_unit          # s per unit of t*
        for kind in ("viscous", "inviscid"):
            n = rates.get(kind)
            if n is not None and math.isfinite(n):
                return {"n": float(n) * unit, "kind": kind, "why": None}
        return {"n": None, "kind": None, "why": rates.get("why", "no finite theory rate")}
    except Exception as exc:  # a display aid: never the reason a run does not start
        return {"n": None, "kind": None,
                "why": f"the theory rate could not be computed ({type(exc).__name__}: "
                       f"{' '.join(str(exc).split())})"}


def _finite(v):
    """JSON has no NaN or infinity (JavaScript's JSON.parse refuses them): None."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _amplitude(row: dict):
    """The row's interface mode (m): the column the growth fit reads, else (rows of a
    run begun before it) the heavy-particle sum; None if neither is a number."""
    from ..analysis.growth import AMPLITUDE_COLUMN, LEGACY_AMPLITUDE_COLUMN

    a = _finite(row.get(AMPLITUDE_COLUMN))
    return a if a is not None else _finite(row.get(LEGACY_AMPLITUDE_COLUMN))


class LiveView:
    """A run observer that serves the live page (see the module docstring).

    ``port`` 0 picks a free port (:attr:`port` is the one bound).  Raises ConfigError
    for a port outside 0..65535, a port in use or an address that cannot be bound."""

    def __init__(self, cfg, run_dir, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 resume: bool = False, linger_s: float = DEFAULT_LINGER_S,
                 announce=True):
        from ..config import ConfigError
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ConfigError("--port", f"{port} is not a port number (0..65535; 0: any "
                                        f"free port)")
        self.run_dir = Path(run_dir).expanduser()
        self.linger_s = linger_s
        self._lock = threading.Lock()         # the run thread's state, below
        self._frame_no = 0
        self._t_star = None
        self._fraction = 0.0
        self._eta = None
        self._status = "starting"
        self._summary: dict = {}
        self._series_t: list[float] = []
        self._series_a: list[float] = []
        self._gen = 0                         # bumped when the series is cut (resume)
        self._png = (0, None, None)           # (counter, PNG bytes, t*) of the newest frame
        self._requests = 0                    # served, and the server threads' CPU (s)
        self._cpu_s = 0.0
        self._announce = announce
        c = cfg.case
        self._static = {
            "name": cfg.name, "t_end": cfg.time.t_end, "theory": theory_curve(cfg),
            "case": {"kind": c.kind, "density_ratio": c.density_ratio,
                     "reynolds": c.reynolds, "bond": c.bond, "nx": cfg.resolution.nx},
        }
        self._render = bool(cfg.output.video)   # (False too at the first frame without image)
        if resume:
            self._preload(self.run_dir / "diagnostics.csv")
        self._server = _bind(host, port, self)
        self.host = host
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._serve, args=(self._server,),
                                        name="rti-taichi-live", daemon=True)
        self._thread.start()
        if announce:
            note = "" if _loopback(host) else f" (listening on {host}: open to the network)"
            print(f"rti-taichi: live view on {self.url}{note}", file=sys.stderr, flush=True)

    @property
    def url(self) -> str:
        shown = self.host
        if shown in ("", "0.0.0.0"):
            shown = "127.0.0.1"
        elif shown == "::":
            shown = "::1"
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}/"

    @property
    def observers(self) -> list:
        return [self]

    @property
    def status(self) -> str:
        return self._status

    # -------------------------------------------------------- observer (the run's thread)
    def frame(self, t_star, image, row, fraction, eta_s):
        """A diagnostics row: t_star (dimensionless), the RGB frame (uint8 (H, W, 3)) or
        None, the row (the interface mode in m: :func:`_amplitude`), fraction of t_end
        (0..1), eta_s (s) or None.  Only stores numbers: this is the run's thread (see
        the module docstring); the frame itself arrives encoded, :meth:`frame_encoded`."""
        a = _amplitude(row)
        with self._lock:
            if image is None:                     # --no-render
                self._render = False
            self._t_star, self._fraction, self._eta = t_star, fraction, eta_s
            self._status = "running"
            # a resumed run repeats the rows after its checkpoint: drop the preloaded ones
            if self._series_t and self._series_t[-1] >= t_star - 1e-12:
                while self._series_t and self._series_t[-1] >= t_star - 1e-12:
                    self._series_t.pop()
                    self._series_a.pop()
                self._gen += 1
            self._series_t.append(float(t_star))
            self._series_a.append(a)

    def finished(self, status: str, summary: dict):
        with self._lock:
            self._status = status
            self._summary = dict(summary)
            if status == "completed":
                self._fraction, self._eta = 1.0, 0.0

    # ------------------------------------------------- observer (the run's output thread)
    def frame_encoded(self, png: bytes, t_star: float):
        """The PNG bytes of the newest frame and its t* (dimensionless), as the run's
        output thread wrote them to frames/ (called on that thread, which lags the run's
        by the jobs queued before it: the frame carries its own t*); served as they are.
        An exception here is the output thread's, and ends the run as failed."""
        with self._lock:
            self._frame_no += 1
            self._png = (self._frame_no, png, float(t_star))

    # ---------------------------------------------------------------------- lifetime
    def linger(self, code: int) -> int:
        """After the run: keep serving ``linger_s`` seconds so that the page shows the
        final state (not after a Ctrl-C, nor when nothing ended the run normally);
        Ctrl-C ends the wait quietly.  Returns ``code`` (the run's exit code)."""
        # (no finished(): a --resume of a run that had already ended, nothing to show)
        ended = self._status not in ("starting", "running")
        try:
            if self.linger_s > 0 and ended and self._status not in ENDED_BY_SIGNAL:
                _wait_or_interrupt(self.linger_s,
                                   f"rti-taichi: live view stays up for {self.linger_s:g} s "
                                   f"(Ctrl-C to quit)")
        finally:
            self.close()
        return code

    def close(self):
        """Stop serving (idempotent), and say what serving cost (:meth:`cost`)."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            # shutdown() waits for the serving loop; bounded, so that a stuck loop can
            # never keep the program from exiting after its run
            stopper = threading.Thread(target=server.shutdown, daemon=True)
            stopper.start()
            stopper.join(timeout=5)
            server.server_close()
            self._thread.join(timeout=5)
            if self._announce:
                c = self.cost()
                print(f"rti-taichi: live view closed: {c['requests']} requests served in "
                      f"{c['cpu_s']:.3f} s of CPU", file=sys.stderr, flush=True)

    def cost(self) -> dict:
        """What serving has cost so far: ``requests`` (count) and ``cpu_s``, the CPU time
        (s) of the server's threads -- its loop and every connection's handler, each
        counted by its own thread's clock (time.thread_time), so waiting for a request
        costs nothing here.  It bounds what watching can take from the run's cores."""
        with self._lock:
            return {"requests": self._requests, "cpu_s": self._cpu_s}

    def _spent(self, cpu_s: float, requests: int = 0) -> None:
        with self._lock:
            self._cpu_s += cpu_s
            self._requests += requests

    def _serve(self, server):
        t0 = time.thread_time()
        try:
            server.serve_forever(poll_interval=0.2)
        finally:
            self._spent(time.thread_time() - t0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------ server threads' side
    def _preload(self, path: Path):
        """The amplitude series so far of a resumed run (diagnostics.csv); unreadable:
        the plot starts at the resume."""
        from ..io import output

        try:
            # read_text: a regular file only (a FIFO there would block the view for good)
            text = output.read_text(path, "table")
            for r in csv.DictReader(io.StringIO(text, newline="")):
                t = _finite(r.get("t_star"))
                if t is not None:
                    self._series_t.append(t)
                    self._series_a.append(_amplitude(r))
        except (OSError, ValueError, csv.Error):     # (output.DataError is a ValueError)
            self._series_t, self._series_a = [], []

    def state(self, since: int = 0, gen: int | None = None) -> dict:
        """The page's state (units: t* for times on the plot, seconds for eta_s and
        wall_s, metres for the amplitudes)."""
        with self._lock:
            if gen != self._gen:
                since = 0
            since = max(0, min(int(since), len(self._series_t)))
            t, a = self._series_t[since:], self._series_a[since:]
            s = {"frame": self._frame_no, "t_star": self._t_star, "fraction": self._fraction,
                 "eta_s": self._eta, "status": self._status,
                 "ended": self._status not in ("starting", "running"),
                 "gen": self._gen, "since": since, "n_points": len(self._series_t),
                 "render": self._render}
            summary = self._summary
        s["t"], s["a"] = t, a
        s["wall_s"] = summary.get("wall_s")
        s["reason"] = summary.get("reason", "")
        s["t_star_end"] = summary.get("t_star_end")
        s["video"] = self.video_ready()
        s.update(self._static)
        for key in ("t_star", "fraction", "eta_s", "wall_s", "t_star_end"):
            s[key] = _finite(s[key])
        return s

    def video_ready(self) -> bool:
        """The run has ended and its video.mp4 is there (closed: finished() comes after)."""
        return self._status not in ("starting", "running") and \
            (self.run_dir / "video.mp4").is_file()

    def png(self) -> tuple[int, bytes | None, float | None]:
        """(counter, PNG bytes, t*) of the newest frame; (0, None, None) before the first."""
        with self._lock:
            return self._png


# ------------------------------------------------------------------------------ server
def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_allowed(header: str | None, bound: str) -> bool:
    """A request's Host header, for a view bound to a loopback address: localhost or an
    IP literal.  A web page elsewhere could otherwise point a name it controls at
    127.0.0.1 (DNS rebinding) and read the run's state, frames and video from the
    teacher's browser.  A view opened to the network (--host) answers to any name."""
    if not _loopback(bound):
        return True
    if not header:
        return False
    try:
        name = urlsplit("//" + header.strip()).hostname or ""
    except ValueError:          # ("[::1" and the like: not a host name at all)
        return False
    if name == "localhost" or name.endswith(".localhost"):
        return True
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


class _Server(ThreadingHTTPServer):
    daemon_threads = True           # a page's open request never holds the program up
    allow_reuse_port = False        # two live views must never share a port
    live: LiveView

    def handle_error(self, request, client_address):
        # a browser that goes away mid-response is routine, not worth a traceback
        if not isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            super().handle_error(request, client_address)


def _free_port(host: str) -> int | None:
    """A port free on ``host`` now (the kernel's choice), or None if none can be had."""
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            return int(s.getsockname()[1])
    except OSError:
        return None


def _bind(host: str, port: int, view: LiveView) -> _Server:
    from ..config import ConfigError

    cls = _Server
    if ":" in host:                 # an IPv6 address
        cls = type("_Server6", (_Server,), {"address_family": socket.AF_INET6})
    try:
        server = cls((host, port), _Handler)
    except OSError as exc:
        import errno
        if exc.errno == errno.EADDRINUSE:
            free = _free_port(host)
            hint = f"--port {free} is free now" if free else "choose another with --port N"
            raise PortInUse("--port", f"port {port} on {host} is in use (another live "
                                      f"view?); {hint}, or --port 0 for any free port") \
                from None
        if exc.errno == errno.EACCES:
            raise ConfigError("--port", f"port {port} needs privileges; use a port above "
                                        f"1023, or --port 0") from None
        raise ConfigError("--host", f"cannot listen on {host}:{port} "
                                    f"({exc.strerror or exc})") from None
    server.live = view
    return server


class _Handler(BaseHTTPRequestHandler):
    server_version = "rti-taichi-live"
    protocol_version = "HTTP/1.1"     # keep-alive: the page polls several times a second
    timeout = 60                      # s: an idle kept-alive connection's thread then ends

    def log_message(self, format, *args):
        pass                          # the run's terminal is not a web server log

    def handle_one_request(self):
        """One request (reading it, answering it), its CPU time counted as it ends
        (LiveView.cost): per request, since a kept-alive connection may outlive the view."""
        t0 = time.thread_time()
        try:
            super().handle_one_request()
        finally:
            self.server.live._spent(time.thread_time() - t0)

    def do_GET(self):
        url = urlsplit(self.path)
        live: LiveView = self.server.live
        live._spent(0.0, requests=1)
        try:
            if not _host_allowed(self.headers.get("Host"), live.host):
                self._send(b"this live view answers to localhost only\n", "text/plain",
                           HTTPStatus.FORBIDDEN)
            elif url.path in ("/", "/index.html"):
                self._send(page(), "text/html; charset=utf-8")
            elif url.path == "/state.json":
                q = parse_qs(url.query)
                since = _int(q.get("since", ["0"])[0], 0)
                gen = _int(q.get("gen", [""])[0], None)
                body = json.dumps(live.state(since, gen), allow_nan=False).encode()
                self._send(body, "application/json")
            elif url.path == "/frame.png":
                n, png, t_star = live.png()
                if png is None:
                    self._send(b"no frame yet\n", "text/plain", HTTPStatus.NOT_FOUND)
                else:
                    self._send(png, "image/png",
                               extra={"X-Frame": str(n), "X-Frame-T": repr(t_star)})
            elif url.path == "/video.mp4":
                if live.video_ready():
                    self._send_file(live.run_dir / "video.mp4", "video/mp4")
                else:
                    self._send(b"the video is there when the run has ended\n", "text/plain",
                               HTTPStatus.NOT_FOUND)
            elif url.path == "/favicon.ico":
                self._send(b"", "image/x-icon", HTTPStatus.NO_CONTENT)
            else:
                self._send(b"not found\n", "text/plain", HTTPStatus.NOT_FOUND)
        except (ConnectionError, TimeoutError):
            self.close_connection = True

    def _send(self, body: bytes, ctype: str, code=HTTPStatus.OK, extra=None):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _send_file(self, path: Path, ctype: str):
        """The file, or the one byte range asked for (a <video> element seeks with them)."""
        size = path.stat().st_size
        start, end, code = 0, size - 1, HTTPStatus.OK
        m = re.fullmatch(r"\s*bytes=(\d*)-(\d*)\s*", self.headers.get("Range", ""))
        if m and (m[1] or m[2]):
            if m[1]:
                start, end = int(m[1]), min(int(m[2]) if m[2] else size - 1, size - 1)
            else:                                   # bytes=-N: the last N bytes
                start = max(0, size - int(m[2]))
            if start > end:
                self.send_response(HTTPStatus.REQUESTED_RANGE_NOT_SATISFIABLE)
                self.send_header("Content-Range", f"bytes */{size}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            code = HTTPStatus.PARTIAL_CONTENT
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Length", str(end - start + 1))
        self.send_header("Cache-Control", "no-store")
        if code == HTTPStatus.PARTIAL_CONTENT:
            self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.end_headers()
        with open(path, "rb") as f:
            f.seek(start)
            left = end - start + 1
            while left > 0:
                chunk = f.read(min(CHUNK, left))
                if not chunk:
                    break
                self.wfile.write(chunk)
                left -= len(chunk)


def _int(text: str, default):
    try:
        return int(text)
    except ValueError:
        return default


# -------------------------------------------------------------------------------- page
# One self-contained page (live_page.html): no external address, no build step.  The JavaScript polls
# state.json (only the new plot points each time), fetches frame.png when the frame
# counter moves on (one request at a time: a slow browser skips frames, it never queues
# them), and draws the plot as inline SVG.
def page() -> bytes:
    """The page (live_page.html next to this module, shipped as package data), read once."""
    global _PAGE
    if _PAGE is None:
        from importlib import resources
        _PAGE = resources.files(__package__).joinpath("live_page.html").read_bytes()
    return _PAGE


_PAGE: bytes | None = None

