"""The output schedule of a run: integer-indexed events, each a t* with what is due.

Every output time -- a diagnostics row and frame every ``output.every``, a checkpoint
every ``output.checkpoint_every``, each of ``output.snapshot_times``, and t_end -- is an
:class:`Event` of one sorted list, built once.  Times closer than :data:`MERGE` t* are
one event (``every: 0.05`` and ``snapshot_times: [1]`` meet at 1 however 20 x 0.05
rounds).  The run loop steps towards ``events[k]``; the time step lands on it exactly
(:func:`rti_taichi.isph.timestep.choose`: equal steps, the last one reported as
``landed``), and then event k is done and k + 1 is next.  No step compares a float
time with an output time: that comparison happens here, once, when the list is made.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..config.schema import TIME_EPS

# t*: output times closer than this are one event, and an event this close after a
# state's time counts as reached (a resumed state sits on its checkpoint's event)
MERGE = TIME_EPS


@dataclass(frozen=True)
class Event:
    t_star: float
    diagnostics: bool = False    # a diagnostics row and a frame
    checkpoint: bool = False
    snapshot: float | None = None  # the snapshot time as configured (its file name)


def grid(every: float, t_end: float) -> list[float]:
    """0, every, 2 every, ... up to t_end, and t_end itself (t*)."""
    n = int(math.floor(t_end / every + MERGE))
    times = [round(k * every, 12) for k in range(n + 1)]
    if t_end - times[-1] > MERGE:
        times.append(t_end)
    return times


def build(cfg) -> list[Event]:
    """The events of ``cfg`` after t* = 0, sorted (t = 0's outputs are the run's start,
    written before the first step)."""
    o, t_end = cfg.output, cfg.time.t_end
    marks: list[tuple[float, str, float | None]] = []
    marks += [(t, "diagnostics", None) for t in grid(o.every, t_end)]
    marks += [(t, "checkpoint", None) for t in grid(o.checkpoint_every, t_end)[1:]]
    marks += [(t, "snapshot", t) for t in cfg.snapshot_times()]
    marks.sort(key=lambda m: m[0])
    events: list[dict] = []
    for t, kind, snap in marks:
        if t <= MERGE:
            continue
        if not events or t - events[-1]["t_star"] > MERGE:
            events.append({"t_star": t})
        events[-1][kind] = snap if kind == "snapshot" else True
    return [Event(**e) for e in events]


def crowded(events: list[Event], gap: float) -> list[tuple[float, float]]:
    """Consecutive event times (t*) less than ``gap`` t* apart (the run takes a step
    that short between them)."""
    times = [e.t_star for e in events]
    return [(a, b) for a, b in zip(times, times[1:]) if b - a < gap]


def first_after(events: list[Event], t_star: float) -> int:
    """The index of the first event not yet reached at ``t_star`` (len(events) if none:
    the run is over)."""
    for k, e in enumerate(events):
        if e.t_star > t_star + MERGE:
            return k
    return len(events)
