"""Reading a demonstration source: bags + spec -> :class:`~mce_irl_ros.io.bag.TransitionColumns`
and a :class:`~mce_irl_ros.io.sources.report.SourceReport`.

``read_source(spec, bags)`` is the one entry point; a ``kind: transition`` spec (the project's
own bags, :data:`~mce_irl_ros.io.sources.spec.TRANSITION_SPEC`) is read by
:func:`mce_irl_ros.io.bag.read_transitions`, every other spec through rosbags
(:mod:`~mce_irl_ros.io.sources.foreign`). Rows come bag by bag, episode by episode; episode ids
count from 0 over all bags; ``reward`` is NaN (unknown), ``done`` marks the last transition of
an episode closed by an END / false marker, ``truncated`` that of every other episode;
``stamp_ns`` and ``log_time_ns`` are the tick times; ``topic`` is the spec's name.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mce_irl_ros.io.bag import BagReadReport, TransitionColumns, read_transitions
from mce_irl_ros.io.sources.episodes import (
    GapCutter,
    MarkerCutter,
    marker_kind,
    marker_opens,
    runs,
)
from mce_irl_ros.io.sources.fields import compile_entry, has_header, stamp_ns
from mce_irl_ros.io.sources.foreign import ForeignBag
from mce_irl_ros.io.sources.report import (
    BagSourceReport,
    SourceReport,
    TopicStats,
    dimension_ranges,
    grid_bounds,
)
from mce_irl_ros.io.sources.spec import SourceSpec, load_spec
from mce_irl_ros.io.sources.timing import Stream, make_ticks, pair

__all__ = ["SourceResult", "read_source"]

_COLS = ("state", "action", "next_state", "episode_id", "step", "done", "truncated", "stamp_ns")


@dataclass
class SourceResult:
    columns: TransitionColumns
    report: SourceReport


def _paths(bags) -> list[str]:
    if isinstance(bags, (str, os.PathLike)):
        return [os.fspath(bags)]
    return [os.fspath(b) for b in bags]


def read_source(spec: str | os.PathLike | Mapping | SourceSpec,
                bags: str | os.PathLike | Sequence[str | os.PathLike], *,
                horizon: int = 0) -> SourceResult:
    """Transitions of ``bags`` made as ``spec`` says (a YAML path, ``"builtin:transition"``, a
    mapping or a SourceSpec), with the report. ``horizon`` > 0: the report counts episodes
    shorter than it. Raises SpecError (bad spec), SourceError (a topic / field / definition
    the bag lacks) or BagError (a bag that cannot be opened)."""
    spec = load_spec(spec)
    paths = _paths(bags)
    if spec.kind == "transition":
        cols = read_transitions(paths, topic=spec.topic or None)
        report = SourceReport(spec=spec.name, kind=spec.kind)
        _transition_bag_reports(cols, report)
    else:
        report = SourceReport(spec=spec.name, kind=spec.kind)
        acc: dict[str, list] = {k: [] for k in _COLS + ("bag",)}
        next_id = 0
        for i, path in enumerate(paths):
            next_id = _read_bag(spec, path, i, next_id, acc, report)
        cols = _columns(spec, acc, paths, report)
    _summarise(spec, cols, report, horizon)
    return SourceResult(cols, report)


# ----------------------------------------------------------------------------- one foreign bag
class _BagCut:
    """Turns one bag's streams into episodes as the messages come: an episode is cut once
    every topic has a sample past its end (or the bag ends), then the buffers are trimmed, so
    what is buffered is about one episode's samples, whatever the bag's length."""

    def __init__(self, spec: SourceSpec, streams: list[Stream], stats: list[TopicStats],
                 rep: BagSourceReport, bag_index: int, next_id: int, acc: dict):
        self.spec, self.streams, self.stats, self.rep = spec, streams, stats, rep
        self.bag_index, self.next_id, self.acc = bag_index, next_id, acc
        ep = spec.episodes
        self.gap_ns = int(ep.gap_s * 1e9)
        self.tol = int(spec.timing.tolerance_s * 1e9)
        self.margin = self.tol if spec.timing.pairing == "nearest" else 0
        self.pending: list[tuple[int, int, str]] = []
        self.driver_samples = 0
        self.inside = 0
        self.gaps, self.largest = 0, 0
        self.prev: int | None = None

    def driver_sample(self, t: int) -> None:
        self.driver_samples += 1
        if self.prev is not None:
            d = t - self.prev
            self.gaps += int(d > self.gap_ns)
            self.largest = max(self.largest, d)
        self.prev = t

    def ready(self, final: bool = False) -> None:
        """Cut every pending episode all topics have passed (all of them when ``final``)."""
        while self.pending:
            a, b, ending = self.pending[0]
            if not final and any(s.last <= b + self.margin for s in self.streams):
                return
            self.pending.pop(0)
            self._cut(a, b, ending)
            for s in self.streams:
                s.trim(b)

    def finish(self) -> int:
        self.ready(final=True)
        r = self.rep
        r.gaps = {"gap_s": self.spec.episodes.gap_s, "count": self.gaps,
                  "largest_s": self.largest / 1e9 if self.driver_samples > 1 else None}
        r.outside_episodes = self.driver_samples - self.inside
        return self.next_id

    def _cut(self, a: int, b: int, ending: str) -> None:
        spec, acc, rep = self.spec, self.acc, self.rep
        arrays = [s.arrays() for s in self.streams]
        driver_t = arrays[0][0]
        dt = driver_t[(driver_t >= a) & (driver_t <= b)]
        self.inside += int(dt.shape[0])
        if dt.shape[0] == 0:
            return
        rate = spec.timing.rate_hz
        n_state = len(spec.state)
        ticks = make_ticks(int(dt[0]), int(dt[-1]), rate, driver_t)
        rep.ticks += int(ticks.shape[0])
        vals, oks = [], []
        for k, (times, values) in enumerate(arrays):
            # only this episode's samples (and those within the tolerance around it)
            lo = np.searchsorted(times, a - self.tol, side="left")
            hi = np.searchsorted(times, b + self.margin, side="right")
            times, values = times[lo:hi], values[lo:hi]
            exact = rate <= 0 and self.streams[k].topic == self.streams[0].topic
            v, ok = pair(ticks, times, values, "nearest" if exact else spec.timing.pairing,
                         0 if exact else self.tol)
            ok &= np.all(np.isfinite(v), axis=1)
            # an action is not needed at the episode's last tick (its final state)
            self.stats[k].unpaired_ticks += int((~(ok if k < n_state else ok[:-1])).sum())
            vals.append(v)
            oks.append(ok)
        S = np.concatenate(vals[:n_state], axis=1)
        A = np.concatenate(vals[n_state:], axis=1)
        s_ok = np.all(oks[:n_state], axis=0)
        a_ok = np.all(oks[n_state:], axis=0)
        valid = s_ok[:-1] & a_ok[:-1] & s_ok[1:]
        pieces, counts = runs(valid, spec.episodes.window_steps, spec.episodes.min_steps)
        rep.splits += counts["splits"]
        rep.short += counts["short"]
        rep.window_remainder += counts["window_remainder"]
        for j, (first, n) in enumerate(pieces):
            idx = np.arange(first, first + n)
            done = np.zeros(n, dtype=bool)
            done[-1] = (ending == "done" and first + n == ticks.shape[0] - 1
                        and j == len(pieces) - 1)
            truncated = np.zeros(n, dtype=bool)
            truncated[-1] = not done[-1]
            for key, v in (("state", S[idx]), ("action", A[idx]), ("next_state", S[idx + 1]),
                           ("episode_id", np.full(n, self.next_id, dtype=np.int64)),
                           ("step", np.arange(n, dtype=np.int64)), ("done", done),
                           ("truncated", truncated), ("stamp_ns", ticks[idx]),
                           ("bag", np.full(n, self.bag_index, dtype=np.int64))):
                acc[key].append(v)
            rep.episodes.append({"id": self.next_id, "steps": n,
                                 "start_s": float(ticks[first] / 1e9),
                                 "duration_s": float((ticks[first + n] - ticks[first]) / 1e9),
                                 "ending": "done" if done[-1] else "truncated"})
            rep.transitions += n
            self.next_id += 1


def _read_bag(spec: SourceSpec, path: str, bag_index: int, next_id: int, acc: dict,
              report: SourceReport) -> int:
    entries = list(spec.state) + list(spec.action)
    ep = spec.episodes
    marker = ep.marker_topic if ep.by == "marker" else ""
    with ForeignBag(path) as fb:
        rep = BagSourceReport(bag=path, storage=fb.storage)
        report.bags.append(rep)
        streams, stats, on_topic = [], [], {}
        for k, e in enumerate(entries):
            msgtype = fb.msgtype(e.topic, e.key)
            get = compile_entry(fb.typestore, msgtype, e, path)
            clock = e.clock or spec.timing.clock
            use_header = clock == "header" and has_header(fb.typestore, msgtype)
            streams.append(Stream(e.topic, e.width))
            stats.append(TopicStats(e.topic, msgtype, e.key))
            on_topic.setdefault(e.topic, []).append((k, get, use_header, clock == "header"))
        marker_stats, m_header, markers = None, False, None
        if marker:
            mtype = fb.msgtype(marker, "episodes.marker_topic")
            m_header = spec.timing.clock == "header" and has_header(fb.typestore, mtype)
            marker_stats = TopicStats(marker, mtype, "marker")
            markers = MarkerCutter(marker_opens(mtype))
        cut = _BagCut(spec, streams, stats, rep, bag_index, next_id, acc)
        gaps = None if marker else GapCutter(cut.gap_ns if ep.by == "gap" else None)
        driver = streams[0]
        topics = list(dict.fromkeys([e.topic for e in entries] + ([marker] if marker else [])))
        for topic, msgtype, t_log, msg in fb.messages(topics):
            if topic == marker:
                t = (stamp_ns(msg) if m_header else 0) or t_log
                cut.pending += markers.feed(t, marker_kind(msgtype, msg))
                marker_stats.messages += 1
                marker_stats.samples += 1
            for k, get, use_header, wants_header in on_topic.get(topic, ()):
                t = stamp_ns(msg) if use_header else 0
                if t == 0:
                    t = t_log
                    streams[k].stamp_fallback += int(wants_header)
                before = driver.used
                streams[k].add(t, get(msg))
                if k == 0 and driver.used > before:
                    cut.driver_sample(t)
                    if markers is not None:
                        markers.first_sample(t)
                    else:
                        cut.pending += gaps.feed(t)
            if cut.pending:
                cut.ready()
        if markers is not None:
            cut.pending += markers.finish(cut.prev)
        else:
            cut.pending += gaps.finish()
        next_id = cut.finish()
        rep.damage = fb.damage
        rep.notes.extend(fb.notes)
        if fb.undecodable:
            rep.notes.append(f"{fb.undecodable} messages could not be deserialised (skipped)")
    for st, s in zip(stats, streams):
        st.messages, st.samples, st.missing = s.messages, s.used, s.missing
        st.backwards, st.stamp_fallback, st.nonfinite = s.backwards, s.stamp_fallback, s.nonfinite
    rep.topics = stats + ([marker_stats] if marker_stats else [])
    rep.peak_buffered = max(s.peak for s in streams)
    for s, e in zip(streams, entries):
        if s.messages and not s.used:
            rep.notes.append(f"{e.key} ({e.topic}): none of its {s.messages} messages has the "
                             f"values the spec asks for (joint names / fields)")
    if not driver.used:
        rep.notes.append(f"no usable sample on {spec.state[0].topic}: no episode")
    return next_id


def _columns(spec: SourceSpec, acc: dict, paths: list[str], report: SourceReport
             ) -> TransitionColumns:
    def cat(k, width, dtype):
        if not acc[k]:
            return np.zeros((0, width) if width else (0,), dtype=dtype)
        return np.concatenate(acc[k]).astype(dtype)
    ds, da = spec.state_dim, spec.action_dim
    state = cat("state", ds, np.float64)
    n = state.shape[0]
    stamp = cat("stamp_ns", 0, np.int64)
    bag_reports = [BagReadReport(b.bag, [t.topic for t in b.topics],
                                 messages=sum(t.messages for t in b.topics), kept=b.transitions,
                                 dropped=b.splits + b.short, notes=list(b.notes)
                                 + ([b.damage] if b.damage else [])) for b in report.bags]
    return TransitionColumns(
        state=state, action=cat("action", da, np.float64),
        next_state=cat("next_state", ds, np.float64),
        episode_id=cat("episode_id", 0, np.int64), step=cat("step", 0, np.int64),
        reward=np.full(n, np.nan), done=cat("done", 0, bool), truncated=cat("truncated", 0, bool),
        stamp_ns=stamp, log_time_ns=stamp.copy(), bag=cat("bag", 0, np.int64),
        topic=np.full(n, spec.name, dtype=object), bags=paths, reports=bag_reports)


# ----------------------------------------------------------------------------- the report
def _transition_bag_reports(cols: TransitionColumns, report: SourceReport) -> None:
    for i, r in enumerate(cols.reports):
        rep = BagSourceReport(bag=r.bag, storage="mcap (project)", transitions=r.kept,
                              notes=list(r.notes))
        rep.topics = [TopicStats(t, "mce_irl_interfaces/msg/Transition", "transition",
                                 messages=r.messages, samples=r.kept) for t in r.topics]
        sel = cols.bag == i
        for e in np.unique(cols.episode_id[sel]):
            m = sel & (cols.episode_id == e)
            t = cols.stamp_ns[m]
            rep.episodes.append({"id": int(e), "steps": int(m.sum()),
                                 "start_s": float(t.min() / 1e9),
                                 "duration_s": float((t.max() - t.min()) / 1e9),
                                 "ending": "done" if cols.done[m].any() else "truncated"})
        report.bags.append(rep)


def _summarise(spec: SourceSpec, cols: TransitionColumns, report: SourceReport,
               horizon: int) -> None:
    ds = cols.state.shape[1]
    s_labels = spec.state_labels() if spec.kind != "transition" else [f"state[{j}]"
                                                                      for j in range(ds)]
    a_labels = spec.action_labels() if spec.kind != "transition" else [
        f"action[{j}]" for j in range(cols.action.shape[1])]
    report.state = dimension_ranges(cols.state, s_labels)
    report.action = dimension_ranges(cols.action, a_labels)
    report.horizon = int(horizon)
    if horizon:
        report.shorter_than_horizon = sum(1 for n in report.lengths() if n < horizon)
    tab = spec.tabular
    if tab is not None and ds and max(tab.dims) < ds:
        low, high, given = grid_bounds(tab, cols)
        pts = np.concatenate([cols.state[:, list(tab.dims)], cols.next_state[:, list(tab.dims)]])
        out = int(np.any((pts < low) | (pts > high), axis=1).sum()) if pts.size else 0
        report.grid = {"dims": list(tab.dims), "bins": list(tab.bins), "low": low.tolist(),
                       "high": high.tolist(), "bounds": "given" if given else "from the data",
                       "outside": out}
