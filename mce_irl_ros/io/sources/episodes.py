"""Cutting a bag's time line into episodes, and episodes into runs of paired ticks.

Rules (``episodes.by``):

* ``gap``: a new episode wherever the first state topic (the driver) is silent for longer
  than ``gap_s``;
* ``bag``: the whole bag is one episode;
* ``marker``: a marker topic: ``mce_irl_interfaces/msg/EpisodeEvent`` (START opens an
  episode, END closes it as done, TRUNCATED as truncated), ``std_msgs/msg/Bool`` (true opens,
  false closes as done), any other type (``std_msgs/msg/Empty``, ...) is a boundary: each
  message ends the running episode and starts the next. Time outside an open episode is not
  used (its samples are counted as outside).

Then every episode is split at unpaired ticks (a tick some topic could not be paired with,
or with a NaN / inf value): each run of consecutive good transitions is a separate episode
(counted as a split). ``window_steps > 0`` cuts each run into windows of that many steps
(the remainder is dropped, counted); runs shorter than ``min_steps`` are dropped (counted).
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["EPISODE_EVENT", "marker_kind", "intervals_by_gap", "intervals_by_markers", "runs"]

EPISODE_EVENT = "mce_irl_interfaces/msg/EpisodeEvent"
_EVENT_KIND = {0: "start", 1: "end", 2: "truncated"}


def marker_kind(msgtype: str, msg: Any) -> str:
    """``start`` / ``end`` / ``truncated`` / ``boundary`` for a marker message."""
    if msgtype == EPISODE_EVENT:
        return _EVENT_KIND.get(int(msg.event), "boundary")
    if msgtype == "std_msgs/msg/Bool":
        return "start" if bool(msg.data) else "end"
    return "boundary"


def intervals_by_gap(times: np.ndarray, gap_ns: int) -> list[tuple[int, int, str]]:
    """``(first, last, ending)`` per run of ``times`` without a gap longer than ``gap_ns``."""
    if times.shape[0] == 0:
        return []
    cuts = np.flatnonzero(np.diff(times) > gap_ns)
    starts = np.concatenate([[0], cuts + 1])
    ends = np.concatenate([cuts, [times.shape[0] - 1]])
    return [(int(times[a]), int(times[b]), "truncated") for a, b in zip(starts, ends)]


def intervals_by_markers(marks: list[tuple[int, str]], first: int, last: int
                         ) -> list[tuple[int, int, str]]:
    """Episode intervals from ``(time, kind)`` markers (see the module doc); ``first`` /
    ``last``: the bag's data span (before the first marker when no marker opens episodes)."""
    out: list[tuple[int, int, str]] = []
    opened: int | None = None if any(k == "start" for _, k in marks) else first
    for t, kind in sorted(marks, key=lambda m: m[0]):
        if kind == "start":
            if opened is not None:
                out.append((opened, t - 1, "truncated"))
            opened = t
        elif kind in ("end", "truncated"):
            if opened is not None:
                out.append((opened, t, "done" if kind == "end" else "truncated"))
            opened = None
        else:
            if opened is not None:
                out.append((opened, t - 1, "truncated"))
            opened = t
    if opened is not None and opened <= last:
        out.append((opened, last, "truncated"))
    return [iv for iv in out if iv[1] >= iv[0]]


def runs(valid: np.ndarray, window: int, min_steps: int) -> tuple[list[tuple[int, int]], dict]:
    """``(first transition, transitions)`` per usable run of consecutive valid transitions
    (transition i = tick i -> i+1), and the counts of what was cut: ``splits`` (extra runs
    made by unpaired ticks), ``short`` (runs dropped for being shorter than ``min_steps``, or
    than one window), ``window_remainder`` (steps dropped at the end of the windows)."""
    counts = {"splits": 0, "short": 0, "window_remainder": 0}
    good = np.concatenate([[False], valid.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(good.astype(np.int8)))
    pieces = [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2])]
    counts["splits"] = max(len(pieces) - 1, 0)
    out: list[tuple[int, int]] = []
    for a, n in pieces:
        if window > 0:
            k = n // window
            counts["window_remainder"] += n - k * window
            if k == 0:
                counts["short"] += 1
            out.extend((a + i * window, window) for i in range(k))
        elif n < min_steps:
            counts["short"] += 1
        else:
            out.append((a, n))
    return out, counts
