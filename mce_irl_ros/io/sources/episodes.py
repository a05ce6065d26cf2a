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

__all__ = ["EPISODE_EVENT", "marker_kind", "marker_opens", "GapCutter", "MarkerCutter",
           "intervals_by_gap", "intervals_by_markers", "runs"]

EPISODE_EVENT = "mce_irl_interfaces/msg/EpisodeEvent"
_EVENT_KIND = {0: "start", 1: "end", 2: "truncated"}


def marker_opens(msgtype: str) -> bool:
    """Whether markers of ``msgtype`` open episodes (else they are boundaries)."""
    return msgtype in (EPISODE_EVENT, "std_msgs/msg/Bool")


def marker_kind(msgtype: str, msg: Any) -> str:
    """``start`` / ``end`` / ``truncated`` / ``boundary`` for a marker message."""
    if msgtype == EPISODE_EVENT:
        return _EVENT_KIND.get(int(msg.event), "boundary")
    if msgtype == "std_msgs/msg/Bool":
        return "start" if bool(msg.data) else "end"
    return "boundary"


class GapCutter:
    """Episodes of the driver's samples, cut at gaps longer than ``gap_ns``, as they come."""

    def __init__(self, gap_ns: int | None):
        self.gap_ns = gap_ns          # None: never cut (one bag = one episode)
        self.first: int | None = None
        self.last: int | None = None

    def feed(self, t: int) -> list[tuple[int, int, str]]:
        out = []
        if self.first is None:
            self.first = t
        elif self.gap_ns is not None and t - self.last > self.gap_ns:
            out.append((self.first, self.last, "truncated"))
            self.first = t
        self.last = t
        return out

    def finish(self) -> list[tuple[int, int, str]]:
        return [] if self.first is None else [(self.first, self.last, "truncated")]


class MarkerCutter:
    """Episodes from ``(time, kind)`` markers (see the module doc), as they come. ``opens``:
    whether the marker type opens episodes (EpisodeEvent, Bool); otherwise the time line
    before the first marker is an episode too."""

    def __init__(self, opens: bool):
        self.opens = opens
        self.opened: int | None = None
        self.seen = False             # a marker or the first sample seen

    def first_sample(self, t: int) -> None:
        """The driver's first sample: boundary markers open the first episode there."""
        if not self.seen and not self.opens:
            self.opened = t
        self.seen = True

    def feed(self, t: int, kind: str) -> list[tuple[int, int, str]]:
        out = []
        if kind in ("end", "truncated"):
            if self.opened is not None:
                out.append((self.opened, t, "done" if kind == "end" else "truncated"))
            self.opened = None
        else:   # start or boundary
            if self.opened is not None:
                out.append((self.opened, t - 1, "truncated"))
            self.opened = t
        self.seen = True
        return [iv for iv in out if iv[1] >= iv[0]]

    def finish(self, last: int | None) -> list[tuple[int, int, str]]:
        if self.opened is None or last is None or last < self.opened:
            return []
        return [(self.opened, last, "truncated")]


def intervals_by_gap(times: np.ndarray, gap_ns: int) -> list[tuple[int, int, str]]:
    """``(first, last, ending)`` per run of ``times`` without a gap longer than ``gap_ns``."""
    cut = GapCutter(gap_ns)
    out = [iv for t in times.tolist() for iv in cut.feed(int(t))]
    return out + cut.finish()


def intervals_by_markers(marks: list[tuple[int, str]], first: int, last: int, *,
                         opens: bool | None = None) -> list[tuple[int, int, str]]:
    """Episode intervals from ``(time, kind)`` markers; ``first`` / ``last``: the data span."""
    cut = MarkerCutter(any(k == "start" for _, k in marks) if opens is None else opens)
    cut.first_sample(first)
    out = [iv for t, k in sorted(marks, key=lambda m: m[0]) for iv in cut.feed(t, k)]
    return out + cut.finish(last)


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
