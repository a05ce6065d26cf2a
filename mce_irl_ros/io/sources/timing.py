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
    """The samples of one topic: times (ns) and value rows, trimmed once an episode is done
    (:meth:`trim`), plus what was skipped. :meth:`add` appends to Python lists (a sample
    costs two appends); :meth:`arrays` moves what was added since into growable numpy buffers
    (amortised), so adding stays cheap and the arrays are the buffers' views."""

    def __init__(self, topic: str, width: int):
        self.topic, self.width = topic, int(width)
        self._t = np.empty(64, dtype=np.int64)
        self._v = np.empty((64, self.width), dtype=np.float64)
        self._n = 0             # samples in the numpy buffers
        self._pt: list[int] = []     # samples added since the last arrays() / trim()
        self._pv: list[float] = []   # their values, row after row
        self._peak = 0
        self.used = 0           # samples taken (all time)
        self.messages = 0
        self.backwards = 0
        self.missing = 0        # the values were not in the message (joint missing, ...)
        self.stamp_fallback = 0  # header stamp 0 or no header: log time used
        self.nonfinite = 0      # samples with a NaN / inf value (kept; their ticks are dropped)
        self.last = -(2 ** 62)  # time of the newest sample

    @property
    def n(self) -> int:
        """Samples buffered now."""
        return self._n + len(self._pt)

    @property
    def peak(self) -> int:
        """Most samples buffered at once (memory high-water mark, as of the last arrays())."""
        return max(self._peak, self.n)

    def add(self, t_ns: int, row) -> None:
        """One message's sample: ``row`` = its values (a sequence of floats), None when the
        message lacks them (counted as missing)."""
        self.messages += 1
        if row is None:
            self.missing += 1
            return
        if t_ns < self.last:
            self.backwards += 1
            return
        self.last = t_ns
        if not math.isfinite(sum(row)) and not all(map(math.isfinite, row)):
            self.nonfinite += 1
        self._pt.append(t_ns)
        self._pv.extend(row)
        self.used += 1

    def _flush(self) -> None:
        k = len(self._pt)
        if not k:
            return
        need = self._n + k
        if need > self._t.shape[0]:
            cap = max(need, 2 * self._t.shape[0])
            t, v = np.empty(cap, dtype=np.int64), np.empty((cap, self.width), dtype=np.float64)
            t[:self._n], v[:self._n] = self._t[:self._n], self._v[:self._n]
            self._t, self._v = t, v
        self._t[self._n:need] = self._pt
        if self.width:
            self._v[self._n:need] = np.asarray(self._pv, dtype=np.float64).reshape(k, self.width)
        self._pt.clear()
        self._pv.clear()
        self._n = need
        self._peak = max(self._peak, need)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffered ``(times, values)`` (views, valid until the next add / trim)."""
        self._flush()
        return self._t[:self._n], self._v[:self._n]

    def trim(self, before_ns: int) -> None:
        """Forget the samples older than the newest one at or before ``before_ns`` (that one
        is kept: a zero-order hold may still need it)."""
        self._flush()
        i = int(np.searchsorted(self._t[:self._n], before_ns, side="right")) - 1
        if i > 0:
            k = self._n - i
            self._t[:k] = self._t[i:self._n]
            self._v[:k] = self._v[i:self._n]
            self._n = k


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
