"""Reading a demonstration source: bags + spec -> :class:`~mce_irl_ros.io.bag.TransitionColumns`
and a :class:`~mce_irl_ros.io.sources.report.SourceReport`.

:class:`SourceStream` is the reading itself: iterating it gives the transitions episode by
episode (each a small TransitionColumns) while it holds about one episode's samples, whatever
the bag's length; its ``report`` is complete once it is exhausted. On it:
``read_source(spec, bags)`` (all transitions as columns, grown by blocks, joined once),
:func:`source_report` (the report alone: memory flat in the bag's length; ``bag_check``) and
``records.iter_source`` (the learner's records). A ``kind: transition`` spec (the project's
own bags, :data:`~mce_irl_ros.io.sources.spec.TRANSITION_SPEC`) is read by
:func:`mce_irl_ros.io.bag.read_transitions` (one part), every other spec through rosbags
(:mod:`~mce_irl_ros.io.sources.foreign`), with the fields the spec needs taken from the raw
CDR bytes (:mod:`~mce_irl_ros.io.sources.cdr_fields`; rosbags' deserialisation where that
does not apply: ROS 1 bags, big-endian CDR, layouts it does not cover). Rows come bag by bag,
episode by episode; episode ids count from 0 over all bags; ``reward`` is NaN (unknown),
``done`` marks the last transition of an episode closed by an END / false marker,
``truncated`` that of every other episode; ``stamp_ns`` and ``log_time_ns`` are the tick
times; ``topic`` is the spec's name.
"""
from __future__ import annotations

import os
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mce_irl_ros.io.bag import BagReadReport, TransitionColumns, read_transitions
from mce_irl_ros.io.bag.transitions import topic_column
from mce_irl_ros.io.sources.cdr_fields import CdrError, Unsupported, compile_topic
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
    EpisodeInfo,
    GridTally,
    RangeTally,
    SourceReport,
    TopicStats,
)
from mce_irl_ros.io.sources.spec import SourceSpec, load_spec
from mce_irl_ros.io.sources.timing import Stream, make_ticks, pair

__all__ = ["SourceResult", "SourceStream", "read_source", "source_report"]

#: The columns an episode part carries (besides reward / topic / log time, made from them).
_COLS = (("state", 2, np.float64), ("action", 2, np.float64), ("next_state", 2, np.float64),
         ("episode_id", 1, np.int64), ("step", 1, np.int64), ("done", 1, bool),
         ("truncated", 1, bool), ("stamp_ns", 1, np.int64), ("bag", 1, np.int64))
_BAD_CDR = (CdrError, struct.error, IndexError, ValueError, TypeError, UnicodeDecodeError)


@dataclass
class SourceResult:
    columns: TransitionColumns
    report: SourceReport


def _paths(bags) -> list[str]:
    if isinstance(bags, (str, os.PathLike)):
        return [os.fspath(bags)]
    return [os.fspath(b) for b in bags]


class SourceStream:
    """The transitions of ``bags`` as ``spec`` makes them, episode by episode.

    Iterate it (once) for one :class:`TransitionColumns` per episode (``bags`` = all the
    paths, ``reports`` empty); ``bag_reports`` gets each bag's BagReadReport when the bag is
    done, and ``report`` (the :class:`SourceReport`) is complete -- value ranges, grid,
    episodes shorter than ``horizon`` -- once the iteration has ended. Raises SpecError,
    SourceError or BagError as read_source does (before the first episode of the bag)."""

    def __init__(self, spec: str | os.PathLike | Mapping | SourceSpec,
                 bags: str | os.PathLike | Sequence[str | os.PathLike], *, horizon: int = 0):
        self.spec = load_spec(spec)
        self.paths = _paths(bags)
        self.horizon = int(horizon)
        self.report = SourceReport(spec=self.spec.name, kind=self.spec.kind)
        self.bag_reports: list[BagReadReport] = []
        self.done = False

    def __iter__(self) -> Iterator[TransitionColumns]:
        spec, report = self.spec, self.report
        if spec.kind == "transition":
            cols = read_transitions(self.paths, topic=spec.topic or None)
            _transition_bag_reports(cols, report)
            labels = ([f"state[{j}]" for j in range(cols.state.shape[1])],
                      [f"action[{j}]" for j in range(cols.action.shape[1])])
            tally = _Tally(spec, *labels)
            tally.add(cols)
            self.bag_reports.extend(cols.reports)
            yield cols
        else:
            tally = _Tally(spec, spec.state_labels(), spec.action_labels())
            next_id = [0]
            for i, path in enumerate(self.paths):
                for part in _bag_parts(spec, path, i, next_id, self.paths, report):
                    tally.add(part)
                    yield part
                self.bag_reports.append(_bag_read_report(report.bags[-1]))
        tally.finish(report, self.horizon)
        self.done = True


class _Tally:
    """The report's totals over all parts: value ranges per dimension, the grid."""

    def __init__(self, spec: SourceSpec, s_labels: list[str], a_labels: list[str]):
        self.state, self.action = RangeTally(s_labels), RangeTally(a_labels)
        tab = spec.tabular
        self.grid = (GridTally(tab) if tab is not None and s_labels
                     and max(tab.dims) < len(s_labels) else None)

    def add(self, cols: TransitionColumns) -> None:
        self.state.add(cols.state)
        self.action.add(cols.action)
        if self.grid is not None:
            self.grid.add(cols.state, cols.next_state)

    def finish(self, report: SourceReport, horizon: int) -> None:
        report.state = self.state.result()
        report.action = self.action.result()
        report.horizon = int(horizon)
        if horizon:
            report.shorter_than_horizon = sum(1 for n in report.lengths() if n < horizon)
        report.grid = self.grid.result() if self.grid is not None else None


def read_source(spec: str | os.PathLike | Mapping | SourceSpec,
                bags: str | os.PathLike | Sequence[str | os.PathLike], *,
                horizon: int = 0) -> SourceResult:
    """Transitions of ``bags`` made as ``spec`` says (a YAML path, ``"builtin:transition"``, a
    mapping or a SourceSpec), with the report. ``horizon`` > 0: the report counts episodes
    shorter than it. Raises SpecError (bad spec), SourceError (a topic / field / definition
    the bag lacks) or BagError (a bag that cannot be opened).

    The columns grow by blocks as the episodes come and are joined once at the end, one
    column at a time, so what it holds beyond the result is about one episode's samples plus,
    while joining, one column's blocks (the widest: the states)."""
    stream = SourceStream(spec, bags, horizon=horizon)
    if stream.spec.kind == "transition":
        (cols,) = list(stream)
        return SourceResult(cols, stream.report)
    grow = {k: _Grow(dtype, stream.spec.state_dim if k in ("state", "next_state") else
                     stream.spec.action_dim if k == "action" else 0) for k, _, dtype in _COLS}
    for part in stream:
        for k, g in grow.items():
            g.add(getattr(part, k))
        del part
    c = {k: grow.pop(k).done() for k in list(grow)}     # one column at a time: blocks freed
    n = c["step"].shape[0]
    cols = TransitionColumns(
        **c, reward=np.full(n, np.nan), log_time_ns=c["stamp_ns"].copy(),
        topic=topic_column(n, stream.spec.name), bags=stream.paths,
        reports=stream.bag_reports)
    return SourceResult(cols, stream.report)


def source_report(spec: str | os.PathLike | Mapping | SourceSpec,
                  bags: str | os.PathLike | Sequence[str | os.PathLike], *,
                  horizon: int = 0) -> SourceReport:
    """What read_source reports, without keeping the transitions: the episodes are counted
    and dropped as they come, so its memory does not grow with the bags' length."""
    stream = SourceStream(spec, bags, horizon=horizon)
    for _ in stream:
        pass
    return stream.report


class _Grow:
    """A column that grows by blocks of ``BLOCK`` rows (``np.empty``: a page is only touched
    when a row is written to it), joined once at the end."""

    BLOCK = 1 << 16

    def __init__(self, dtype, width: int):
        self.dtype = dtype
        self.tail = (int(width),) if width else ()
        self.blocks: list[np.ndarray] = []
        self.fill = self.BLOCK

    def add(self, x: np.ndarray) -> None:
        i, k = 0, x.shape[0]
        while i < k:
            if self.fill == self.BLOCK:
                self.blocks.append(np.empty((self.BLOCK,) + self.tail, dtype=self.dtype))
                self.fill = 0
            take = min(self.BLOCK - self.fill, k - i)
            self.blocks[-1][self.fill:self.fill + take] = x[i:i + take]
            self.fill += take
            i += take

    def done(self) -> np.ndarray:
        """The column (the blocks are released)."""
        if not self.blocks:
            return np.empty((0,) + self.tail, dtype=self.dtype)
        self.blocks[-1] = self.blocks[-1][:self.fill]
        out = np.concatenate(self.blocks) if len(self.blocks) > 1 else self.blocks[0].copy()
        self.blocks.clear()
        return out


# ----------------------------------------------------------------------------- one foreign bag
class _BagCut:
    """Turns one bag's streams into episodes as the messages come: an episode is cut once
    every topic has a sample past its end (or the bag ends), then the buffers are trimmed, so
    what is buffered is about one episode's samples, whatever the bag's length. The episodes'
    transitions wait in ``out`` (one TransitionColumns each) until the reader hands them on."""

    def __init__(self, spec: SourceSpec, streams: list[Stream], stats: list[TopicStats],
                 rep: BagSourceReport, bag_index: int, next_id: int, paths: list[str]):
        self.spec, self.streams, self.stats, self.rep = spec, streams, stats, rep
        self.bag_index, self.next_id, self.paths = bag_index, next_id, paths
        self.out: list[TransitionColumns] = []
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
            if d > self.gap_ns:
                self.gaps += 1
            if d > self.largest:
                self.largest = d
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
        spec, rep = self.spec, self.rep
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
            stamp = ticks[idx]
            self.out.append(TransitionColumns(
                state=S[idx], action=A[idx], next_state=S[idx + 1],
                episode_id=np.full(n, self.next_id, dtype=np.int64),
                step=np.arange(n, dtype=np.int64), reward=np.full(n, np.nan), done=done,
                truncated=truncated, stamp_ns=stamp, log_time_ns=stamp.copy(),
                bag=np.full(n, self.bag_index, dtype=np.int64),
                topic=topic_column(n, spec.name), bags=self.paths, reports=[]))
            rep.episodes.append(EpisodeInfo(self.next_id, n, float(ticks[first] / 1e9),
                                            float((ticks[first + n] - ticks[first]) / 1e9),
                                            "done" if done[-1] else "truncated"))
            rep.transitions += n
            self.next_id += 1


class _Topic:
    """How one topic's messages become samples: a decoder of the raw CDR bytes for all the
    spec entries on it (``fast``; None: rosbags deserialises, then the entries' extractors),
    and where each entry's sample goes (``sinks``: entry index, header clock?, header clock
    asked for?, its stream)."""

    def __init__(self, fb: ForeignBag, msgtype: str, entries: list, getters: list,
                 sinks: list[tuple]):
        self.msgtype, self.getters, self.sinks = msgtype, getters, sinks
        self.any_header = any(x[1] for x in sinks)
        self.fast = None
        if fb.is_ros2:
            try:
                self.fast = compile_topic(fb.typestore, msgtype, entries, self.any_header)
            except Unsupported:
                self.fast = None

    def slow(self, fb: ForeignBag, raw: bytes) -> tuple[int, list] | None:
        """``(header stamp or 0, values per entry)`` through rosbags' deserialisation; None
        for a message that cannot be decoded (counted by ``fb``)."""
        msg = fb.decode(raw, self.msgtype)
        if msg is None:
            return None
        try:
            t = stamp_ns(msg) if self.any_header else 0
            rows = [g(msg) for g in self.getters]
        except _BAD_CDR:
            fb.undecodable += 1
            return None
        return t, [None if r is None else r.tolist() for r in rows]


def _bag_parts(spec: SourceSpec, path: str, bag_index: int, next_id: list[int],
               paths: list[str], report: SourceReport) -> Iterator[TransitionColumns]:
    """One bag's episodes as they are cut (``next_id[0]``: the next episode id, updated);
    the bag's BagSourceReport is appended to ``report`` first and complete at the end."""
    entries = list(spec.state) + list(spec.action)
    ep = spec.episodes
    marker = ep.marker_topic if ep.by == "marker" else ""
    with ForeignBag(path) as fb:
        rep = BagSourceReport(bag=path, storage=fb.storage)
        report.bags.append(rep)
        streams, stats, by_topic = [], [], {}
        for k, e in enumerate(entries):
            msgtype = fb.msgtype(e.topic, e.key)
            get = compile_entry(fb.typestore, msgtype, e, path)
            clock = e.clock or spec.timing.clock
            use_header = clock == "header" and has_header(fb.typestore, msgtype)
            streams.append(Stream(e.topic, e.width))
            stats.append(TopicStats(e.topic, msgtype, e.key))
            by_topic.setdefault(e.topic, (msgtype, []))[1].append(
                (k, e, get, use_header, clock == "header"))
        topics_of = {t: _Topic(fb, mt, [x[1] for x in xs], [x[2] for x in xs],
                               [(x[0], x[3], x[4], streams[x[0]]) for x in xs])
                     for t, (mt, xs) in by_topic.items()}
        marker_stats, m_header, markers = None, False, None
        if marker:
            mtype = fb.msgtype(marker, "episodes.marker_topic")
            m_header = spec.timing.clock == "header" and has_header(fb.typestore, mtype)
            marker_stats = TopicStats(marker, mtype, "marker")
            markers = MarkerCutter(marker_opens(mtype))
        cut = _BagCut(spec, streams, stats, rep, bag_index, next_id[0], paths)
        gaps = None if marker else GapCutter(cut.gap_ns if ep.by == "gap" else None)
        driver = streams[0]
        topics = list(dict.fromkeys([e.topic for e in entries] + ([marker] if marker else [])))
        for topic, msgtype, t_log, raw in fb.raw_messages(topics):
            t_log = int(t_log)
            if topic == marker:
                msg = fb.decode(raw, msgtype)
                if msg is not None:
                    t = (stamp_ns(msg) if m_header else 0) or t_log
                    cut.pending += markers.feed(t, marker_kind(msgtype, msg))
                    marker_stats.messages += 1
                    marker_stats.samples += 1
            h = topics_of.get(topic)
            if h is not None:
                got = None
                if h.fast is not None:
                    try:
                        got = h.fast(raw)
                    except _BAD_CDR:
                        got = None      # rosbags decides (and counts it if it cannot either)
                if got is None:
                    got = h.slow(fb, raw)
                    if got is None:
                        continue
                stamp, rows = got
                for (k, use_header, wants, s), row in zip(h.sinks, rows):
                    t = stamp if use_header else 0
                    if t == 0:
                        t = t_log
                        if wants:
                            s.stamp_fallback += 1
                    if k:
                        s.add(t, row)
                        continue
                    before = s.used
                    s.add(t, row)
                    if s.used > before:
                        cut.driver_sample(t)
                        if markers is not None:
                            markers.first_sample(t)
                        else:
                            cut.pending += gaps.feed(t)
            if cut.pending:
                cut.ready()
                if cut.out:
                    yield from cut.out
                    cut.out.clear()
        if markers is not None:
            cut.pending += markers.finish(cut.prev)
        else:
            cut.pending += gaps.finish()
        next_id[0] = cut.finish()
        yield from cut.out
        cut.out.clear()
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


def _bag_read_report(b: BagSourceReport) -> BagReadReport:
    return BagReadReport(b.bag, [t.topic for t in b.topics],
                         messages=sum(t.messages for t in b.topics), kept=b.transitions,
                         dropped=b.splits + b.short,
                         notes=list(b.notes) + ([b.damage] if b.damage else []))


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
