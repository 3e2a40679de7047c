"""The progress line of a run on stderr: one self-rewriting line on a terminal, never
wider than it, ending at 100 % (or saying how the run ended); a line every 10 % in a log."""
from __future__ import annotations

import math
import os
import shutil
import sys
import time


class Progress:
    """The run's progress on stderr: one self-rewriting line on a terminal, cut to the
    terminal's width (read at every redraw, so a resized window is followed), and a line
    every 10 % otherwise (a log file, a pipe).  :meth:`close` draws the last state
    whatever the throttle skipped, so a completed run's line ends at 100 %, and says how
    the run ended when it ended otherwise (at the wall, interrupted, diverged).

    Hand-written rather than tqdm or rich.  10 000 updates to a terminal of 80 columns
    (best of 5, one core, three runs): this class 2.2 ms (the throttle is tested before
    anything is formatted; a redraw costs 10 us; the old bar formatted every update:
    29 ms), tqdm 4.70 3.3 ms (8-10 ms with the dt*/PPE fields as a postfix), rich 15
    20 ms.  None of them would cost a run anything (a step takes milliseconds), so speed
    does not decide; the fields are the run's own (dt* and its limit, the PPE
    iterations), the width rule is a few lines, and neither tqdm (not installed) nor
    rich (only a dependency of Taichi's) becomes one of ours.
    """

    REDRAW_S = 0.2  # at most five redraws a second on a terminal
    BAR_MAX = 30
    BAR_MIN = 8

    def __init__(self, t_end: float, enabled: bool, stream=None):
        self.t_end = t_end
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.tty = _isatty(self.stream)
        self.created = self.start = time.perf_counter()
        self.t_start = None
        self.last_print = -math.inf
        self.last_decile = -1
        self.shown = 0          # length of the line on the terminal now
        self.state = None       # (t_star, dt_star, limit, iters) of the last update
        self.last_line = None
        self.bar_n = None       # the bar's length on the running line
        self.closed = False

    def update(self, t_star: float, dt_star: float, limit: str, iters: int, force=False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.t_start is None:
            self.t_start = t_star
            self.start = now
        self.state = (t_star, dt_star, limit, iters)
        if self.tty:
            if force or now - self.last_print >= self.REDRAW_S:
                self._draw(self._line(now, *self.state))
                self.last_print = now
        else:
            decile = int(10 * min(t_star / self.t_end, 1.0))
            if decile > self.last_decile or force:
                self._draw(self._line(now, *self.state))
                self.last_decile = decile

    def close(self, status: str = "completed"):
        """The last line: the final state (100 % for a completed run) and, for a run
        that did not complete, how it ended."""
        if not self.enabled or self.closed:
            return
        self.closed = True
        if self.state is not None:
            note = {"completed": "done", "stopped_at_wall": "stopped at the wall"}.get(
                status, status.replace("_", " "))
            elapsed = _clock(time.perf_counter() - self.created)
            line = self._line(None, *self.state, note=f"{note} in {elapsed}")
            if self.tty or line != self.last_line:
                self._draw(line)
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()

    # -------------------------------------------------------------- drawing
    def _draw(self, line: str):
        if self.tty:
            # pad over the rest of a longer line drawn before (no escape codes)
            self.stream.write("\r" + line + " " * max(0, self.shown - len(line)))
            self.shown = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.last_line = line

    def _line(self, now, t_star, dt_star, limit, iters, note=None) -> str:
        """The line for this state, no longer than the terminal's width less one (a
        character in the last column would wrap on some terminals): the bar shrinks
        first, then the time step and the PPE iterations are left out, then the bar, the
        ETA (or the note), the time; the percentage goes last."""
        width = _columns(self.stream) - 1
        frac = min(max(t_star / self.t_end, 0.0), 1.0)
        head = f"t* {t_star:6.3f}/{self.t_end:g}"
        pct = f"{100 * frac:5.1f}%"
        if note is None:
            done = t_star - self.t_start
            eta = (now - self.start) * (self.t_end - t_star) / done if done > 0 else None
            tail = [f"dt* {dt_star:.2e} {limit:<9s}", f"PPE {iters:3d}",
                    f"ETA {'--:--' if eta is None else _clock(eta)}"]
            optional = 2  # the first two give way to a bar of BAR_MIN
        else:
            tail, optional = [note], 0

        def text(bar=""):
            return " ".join(x for x in [head, bar, pct, *tail] if x)

        while optional and width - len(text()) - 3 < self.BAR_MIN:  # "[", "]", " "
            tail.pop(0)
            optional -= 1
        n = min(self.BAR_MAX, width - len(text()) - 3)
        if note is not None and self.bar_n is not None:
            n = min(n, self.bar_n)  # the bar keeps its length on the last line
        elif note is None:
            self.bar_n = n if n >= self.BAR_MIN else 0
        bar = ""
        if n >= self.BAR_MIN:
            filled = int(n * frac)
            bar = "[" + "#" * filled + "-" * (n - filled) + "]"
        line = text(bar)
        while len(line) > width and tail:
            tail.pop()
            line = text(bar)
        if len(line) > width:
            head = ""
            line = text(bar)
        return line[:max(width, 0)]


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def _columns(stream) -> int:
    """The width of the terminal ``stream`` writes to: ``COLUMNS`` if set, else the
    stream's own terminal (stdout may be redirected while stderr is not), else
    :func:`shutil.get_terminal_size` (80 when nothing tells)."""
    if not os.environ.get("COLUMNS"):
        try:
            cols = os.get_terminal_size(stream.fileno()).columns
            if cols > 0:
                return cols
        except (AttributeError, OSError, ValueError):
            pass
    return shutil.get_terminal_size().columns


def _clock(seconds: float) -> str:
    s = max(int(seconds), 0)
    if s >= 3600:
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60:02d}:{s % 60:02d}"
