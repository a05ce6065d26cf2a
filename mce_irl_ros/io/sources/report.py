"""What reading a source found: per bag (topics, skips, episodes, gaps, damage) and over all
(value ranges per state / action dimension, states outside the grid, episodes shorter than a
horizon), as a dict (JSON) and a readable table.

Skip policy (every one counted here, none guessed):

* a message lacking the spec's values (a joint missing, a sequence too short): skipped;
* a sample whose time goes backwards on its topic: skipped;
* a header stamp of 0: the log time is used instead;
* a tick a topic cannot be paired with, or with a NaN / inf value: no transition uses it (the
  episode is split there);
* an episode (run) shorter than ``episodes.min_steps`` or one window: dropped;
* a bag damaged part-way: what was read before the damage is used, the reading stops there;
* a topic or field the bag does not have, a type without definition: an error (SourceError).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["TopicStats", "EpisodeInfo", "BagSourceReport", "SourceReport", "dimension_ranges", "format_report",
           "grid_bounds", "RangeTally", "GridTally"]


@dataclass
class TopicStats:
    topic: str
    type: str
    entry: str                 # the spec entry ("state[0]", "action[0]", "marker")
    messages: int = 0
    samples: int = 0           # messages whose values were taken
    missing: int = 0
    backwards: int = 0
    stamp_fallback: int = 0
    nonfinite: int = 0
    unpaired_ticks: int = 0


@dataclass(slots=True)
class EpisodeInfo:
    """One episode of a report (a slotted record: a report of a long bag holds thousands);
    reads like the dict it is in the JSON (``e["steps"]``)."""

    id: int
    steps: int
    start_s: float
    duration_s: float
    ending: str             # done | truncated

    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)


@dataclass
class BagSourceReport:
    bag: str
    storage: str
    topics: list[TopicStats] = field(default_factory=list)
    ticks: int = 0
    transitions: int = 0
    episodes: list = field(default_factory=list)   # EpisodeInfo (or dicts of its fields)
    gaps: dict = field(default_factory=dict)             # driver gaps: count > gap_s, largest_s
    splits: int = 0
    short: int = 0
    window_remainder: int = 0
    outside_episodes: int = 0    # driver samples outside every episode
    peak_buffered: int = 0       # most samples of one topic held at once (memory high-water)
    damage: str = ""
    notes: list[str] = field(default_factory=list)


def grid_bounds(tab: Any, cols: Any) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(low, high, given)``: the spec's bounds, or the data's range over state and next
    state (widened by 1e-9 of the span so the extreme values fall inside)."""
    if tab.low is not None and tab.high is not None:
        return np.asarray(tab.low, dtype=np.float64), np.asarray(tab.high, dtype=np.float64), True
    dims = list(tab.dims)
    pts = np.concatenate([cols.state[:, dims], cols.next_state[:, dims]])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.shape[0] == 0:
        raise ValueError("no finite state to take the grid bounds from")
    low, high = pts.min(axis=0), pts.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    return low - 1e-9 * span, high + 1e-9 * span, False


def dimension_ranges(values: np.ndarray, labels: list[str]) -> list[dict]:
    """min / max / mean / non-finite count per column."""
    out = []
    for j, lab in enumerate(labels):
        col = values[:, j] if values.ndim == 2 and values.shape[1] > j else np.zeros(0)
        fin = col[np.isfinite(col)]
        out.append({"dim": j, "label": lab, "min": float(fin.min()) if fin.size else None,
                    "max": float(fin.max()) if fin.size else None,
                    "mean": float(fin.mean()) if fin.size else None,
                    "nonfinite": int(col.size - fin.size)})
    return out


class RangeTally:
    """:func:`dimension_ranges` of rows that come in parts (min / max / mean / non-finite count
    per column), holding only the running sums."""

    def __init__(self, labels: list[str]):
        self.labels = list(labels)
        w = len(self.labels)
        self.n = np.zeros(w, dtype=np.int64)
        self.nonfinite = np.zeros(w, dtype=np.int64)
        self.sum = np.zeros(w)
        self.min = np.full(w, np.inf)
        self.max = np.full(w, -np.inf)

    def add(self, values: np.ndarray) -> None:
        w = len(self.labels)
        if values.ndim != 2 or values.shape[0] == 0 or w == 0:
            return
        v = values[:, :w]
        fin = np.isfinite(v)
        self.n[:v.shape[1]] += fin.sum(axis=0)
        self.nonfinite[:v.shape[1]] += (~fin).sum(axis=0)
        z = np.where(fin, v, 0.0)
        self.sum[:v.shape[1]] += z.sum(axis=0)
        self.min[:v.shape[1]] = np.minimum(self.min[:v.shape[1]],
                                           np.where(fin, v, np.inf).min(axis=0))
        self.max[:v.shape[1]] = np.maximum(self.max[:v.shape[1]],
                                           np.where(fin, v, -np.inf).max(axis=0))

    def result(self) -> list[dict]:
        out = []
        for j, lab in enumerate(self.labels):
            has = bool(self.n[j])
            out.append({"dim": j, "label": lab, "min": float(self.min[j]) if has else None,
                        "max": float(self.max[j]) if has else None,
                        "mean": float(self.sum[j] / self.n[j]) if has else None,
                        "nonfinite": int(self.nonfinite[j])})
        return out


class GridTally:
    """States outside the spec's grid, for transitions that come in parts: with bounds given
    each part is counted as it comes; with bounds from the data the data's range is kept
    (:func:`grid_bounds`' rule) and the rows that can fall outside it (only rows with a
    non-finite value in the grid's dimensions; every other row is inside its own range) are
    kept to be counted at the end."""

    def __init__(self, tab: Any):
        self.tab, self.dims = tab, list(tab.dims)
        self.given = tab.low is not None and tab.high is not None
        if self.given:
            self.low = np.asarray(tab.low, dtype=np.float64)
            self.high = np.asarray(tab.high, dtype=np.float64)
        else:
            self.low = np.full(len(self.dims), np.inf)
            self.high = np.full(len(self.dims), -np.inf)
        self.outside = 0
        self.odd: list[np.ndarray] = []
        self.finite_rows = 0

    def add(self, state: np.ndarray, next_state: np.ndarray) -> None:
        if state.shape[0] == 0:
            return
        pts = np.concatenate([state[:, self.dims], next_state[:, self.dims]])
        if self.given:
            self.outside += int(np.any((pts < self.low) | (pts > self.high), axis=1).sum())
            return
        fin = np.all(np.isfinite(pts), axis=1)
        good = pts[fin]
        if good.shape[0]:
            self.finite_rows += good.shape[0]
            self.low = np.minimum(self.low, good.min(axis=0))
            self.high = np.maximum(self.high, good.max(axis=0))
        if not fin.all():
            self.odd.append(pts[~fin])

    def result(self) -> dict | None:
        """The report's ``grid`` (None when the bounds come from data that has no finite
        state)."""
        tab = self.tab
        if self.given:
            low, high = self.low, self.high
        else:
            if not self.finite_rows:
                return None
            span = np.where(self.high > self.low, self.high - self.low, 1.0)
            low, high = self.low - 1e-9 * span, self.high + 1e-9 * span
            self.outside = sum(int(np.any((p < low) | (p > high), axis=1).sum())
                               for p in self.odd)
        return {"dims": list(tab.dims), "bins": list(tab.bins), "low": low.tolist(),
                "high": high.tolist(), "bounds": "given" if self.given else "from the data",
                "outside": self.outside}


@dataclass
class SourceReport:
    spec: str
    kind: str
    bags: list[BagSourceReport] = field(default_factory=list)
    state: list[dict] = field(default_factory=list)      # dimension_ranges of the states
    action: list[dict] = field(default_factory=list)
    grid: dict | None = None     # bins, low, high, dims, outside (states outside the bounds)
    horizon: int = 0
    shorter_than_horizon: int = 0
    policy: str = "counted skips; errors for topics / fields / definitions the bag lacks"

    @property
    def n_episodes(self) -> int:
        return sum(len(b.episodes) for b in self.bags)

    @property
    def n_transitions(self) -> int:
        return sum(b.transitions for b in self.bags)

    def lengths(self) -> list[int]:
        return [e["steps"] for b in self.bags for e in b.episodes]

    def problems(self) -> list[str]:
        """What a check flags, one line each (empty: nothing found): no episode, unpaired
        ticks, NaN / inf, skipped messages, damage, states outside the grid, episodes shorter
        than the horizon."""
        out = []
        if self.n_episodes == 0:
            out.append("no episode")
        for b in self.bags:
            for t in b.topics:
                for what, n in (("unpaired ticks", t.unpaired_ticks),
                                ("NaN/inf samples", t.nonfinite),
                                ("messages without the values", t.missing),
                                ("samples going backwards", t.backwards)):
                    if n:
                        out.append(f"{b.bag}: {t.topic} ({t.entry}): {n} {what}")
            if b.damage:
                out.append(f"{b.bag}: damaged: {b.damage}")
        for part in (self.state, self.action):
            out.extend(f"{d['label']}: {d['nonfinite']} NaN/inf" for d in part if d["nonfinite"])
        if self.grid and self.grid["outside"]:
            out.append(f"{self.grid['outside']} states outside the grid")
        if self.shorter_than_horizon:
            out.append(f"{self.shorter_than_horizon} episodes shorter than the horizon "
                       f"{self.horizon}")
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["n_episodes"] = self.n_episodes
        d["n_transitions"] = self.n_transitions
        lengths = self.lengths()
        d["episode_lengths"] = ({"min": min(lengths), "max": max(lengths),
                                 "mean": float(np.mean(lengths))} if lengths else None)
        return d


def _f(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def format_report(rep: SourceReport) -> str:
    """The report as a readable table."""
    lines = [f"source {rep.spec!r} ({rep.kind}): {rep.n_episodes} episodes, "
             f"{rep.n_transitions} transitions from {len(rep.bags)} bag(s)"]
    lengths = rep.lengths()
    if lengths:
        lines.append(f"  episode lengths: min {min(lengths)}, max {max(lengths)}, "
                     f"mean {np.mean(lengths):.1f}")
    if rep.horizon:
        lines.append(f"  episodes shorter than the horizon {rep.horizon}: "
                     f"{rep.shorter_than_horizon}")
    for b in rep.bags:
        lines.append(f"bag {b.bag} [{b.storage}]: {len(b.episodes)} episodes, "
                     f"{b.transitions} transitions, {b.ticks} ticks")
        if b.topics:
            lines.append(f"  {'topic':<24} {'entry':<10} {'type':<32} {'msgs':>7} {'used':>7} "
                         f"{'missing':>7} {'backw':>6} {'nostamp':>7} {'nan/inf':>7} "
                         f"{'unpaired':>8}")
            for t in b.topics:
                lines.append(f"  {t.topic:<24} {t.entry:<10} {t.type:<32} {t.messages:>7} "
                             f"{t.samples:>7} {t.missing:>7} {t.backwards:>6} "
                             f"{t.stamp_fallback:>7} {t.nonfinite:>7} {t.unpaired_ticks:>8}")
        if b.gaps:
            lines.append(f"  gaps > {b.gaps.get('gap_s', 0):g} s on the first state topic: "
                         f"{b.gaps.get('count', 0)} (largest {_f(b.gaps.get('largest_s'))} s)")
        cut = (f"  split at unpaired ticks: {b.splits}, dropped short: {b.short}, "
               f"window remainder steps: {b.window_remainder}, "
               f"samples outside episodes: {b.outside_episodes}")
        lines.append(cut)
        if b.damage:
            lines.append(f"  DAMAGED: {b.damage}")
        lines.extend(f"  note: {n}" for n in b.notes)
    for name, dims in (("state", rep.state), ("action", rep.action)):
        if dims:
            lines.append(f"{name} dimensions:")
            lines.append(f"  {'#':>3} {'label':<40} {'min':>10} {'max':>10} {'mean':>10} "
                         f"{'nan/inf':>7}")
            for d in dims:
                lines.append(f"  {d['dim']:>3} {d['label']:<40} {_f(d['min']):>10} "
                             f"{_f(d['max']):>10} {_f(d['mean']):>10} {d['nonfinite']:>7}")
    if rep.grid:
        g = rep.grid
        lines.append(f"grid: bins {g['bins']} over dims {g['dims']}, low {g['low']}, "
                     f"high {g['high']} ({g['bounds']}); states outside: {g['outside']}")
    return "\n".join(lines)
