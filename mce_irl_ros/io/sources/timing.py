"""Timing of a source: per-topic sample streams, the ticks transitions are made at, and the
pairing of every topic's samples with those ticks.

Clock (per topic): ``header`` = the message's header stamp, falling back to the bag's log time
for a type without a header or a message whose stamp is 0 (counted); ``log`` = the log time.
A sample whose time goes backwards on its topic (older than the previous one) is skipped and
counted, never reordered.

Ticks: ``rate_hz > 0`` = every ``1 / rate_hz`` from the episode's first sample of the first
state topic (the *driver*) to its last; ``rate_hz == 0`` = the driver's own sample times.

Pairing at a tick ``t`` (per topic): ``hold`` = the latest sample at or before ``t`` (zero-order
hold), at most ``tolerance_s`` old when that is > 0; ``nearest`` = the nearest sample within
``tolerance_s``. Only samples of the episode itself are used (from ``tolerance_s`` before its
first tick to its end), never one left over from the episode before. A tick some topic cannot
be paired with is *unpaired*: counted per topic and never filled in (an episode is split
there).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["Stream", "pair", "make_ticks"]


class Stream:
    """The samples of one topic: times (ns) and value rows in growable buffers that are trimmed
    once an episode is done (:meth:`trim`), plus what was skipped."""

    def __init__(self, topic: str, width: int):
        self.topic, self.width = topic, int(width)
        self._t = np.empty(64, dtype=np.int64)
        self._v = np.empty((64, self.width), dtype=np.float64)
        self.n = 0              # samples buffered now
        self.peak = 0           # most samples ever buffered (memory high-water mark)
        self.used = 0           # samples taken (all time)
        self.messages = 0
        self.backwards = 0
        self.missing = 0        # the values were not in the message (joint missing, ...)
        self.stamp_fallback = 0  # header stamp 0 or no header: log time used
        self.nonfinite = 0      # samples with a NaN / inf value (kept; their ticks are dropped)
        self.last = -(2 ** 62)  # time of the newest sample

    def add(self, t_ns: int, row: np.ndarray | None) -> None:
        self.messages += 1
        if row is None:
            self.missing += 1
            return
        if t_ns < self.last:
            self.backwards += 1
            return
        self.last = t_ns
        if not math.isfinite(float(row.sum())) and not np.all(np.isfinite(row)):
            self.nonfinite += 1
        if self.n == self._t.shape[0]:
            self._t = np.concatenate([self._t, np.empty_like(self._t)])
            self._v = np.concatenate([self._v, np.empty_like(self._v)])
        self._t[self.n] = t_ns
        self._v[self.n] = row
        self.n += 1
        self.used += 1
        self.peak = max(self.peak, self.n)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffered ``(times, values)`` (views)."""
        return self._t[:self.n], self._v[:self.n]

    def trim(self, before_ns: int) -> None:
        """Forget the samples older than the newest one at or before ``before_ns`` (that one
        is kept: a zero-order hold may still need it)."""
        i = int(np.searchsorted(self._t[:self.n], before_ns, side="right")) - 1
        if i > 0:
            k = self.n - i
            self._t[:k] = self._t[i:self.n]
            self._v[:k] = self._v[i:self.n]
            self.n = k


def make_ticks(a_ns: int, b_ns: int, rate_hz: float, driver_times: np.ndarray) -> np.ndarray:
    """Tick times in ``[a_ns, b_ns]``: the driver's samples there, or every ``1 / rate_hz``."""
    if rate_hz <= 0:
        return driver_times[(driver_times >= a_ns) & (driver_times <= b_ns)]
    period = 1e9 / rate_hz
    n = int(np.floor((b_ns - a_ns) / period + 1e-6)) + 1
    return a_ns + np.round(np.arange(max(n, 0)) * period).astype(np.int64)


def pair(ticks: np.ndarray, times: np.ndarray, values: np.ndarray, rule: str,
         tolerance_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Each tick's value of one topic and whether it could be paired (see the module doc)."""
    n = ticks.shape[0]
    out = np.full((n, values.shape[1]), np.nan)
    if times.shape[0] == 0 or n == 0:
        return out, np.zeros(n, dtype=bool)
    if rule == "hold":
        idx = np.searchsorted(times, ticks, side="right") - 1
        ok = idx >= 0
        idx = np.maximum(idx, 0)
        if tolerance_ns > 0:
            ok &= (ticks - times[idx]) <= tolerance_ns
    else:  # nearest
        right = np.clip(np.searchsorted(times, ticks, side="left"), 0, times.shape[0] - 1)
        left = np.maximum(right - 1, 0)
        dl = np.abs(ticks - times[left])
        dr = np.abs(times[right] - ticks)
        idx = np.where(dr < dl, right, left)
        ok = np.minimum(dl, dr) <= tolerance_ns
    out[ok] = values[idx[ok]]
    return out, ok
