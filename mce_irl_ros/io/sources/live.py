"""Live transitions from a source spec: per-topic messages as they arrive -> the same
``(state, action, next_state, episode_id, step)`` transitions :func:`~mce_irl_ros.io.sources.
reader.read_source` makes of a bag holding those messages (no rclpy; the learner node feeds it).

:class:`LiveAssembler` applies the spec's rules with the offline reader's own pieces: the
extractors (:func:`~mce_irl_ros.io.sources.fields.compile_entry`), the sample streams
(:class:`~mce_irl_ros.io.sources.timing.Stream`: missing values, backwards times, NaN counted),
the ticks and the pairing (:func:`~mce_irl_ros.io.sources.timing.make_ticks`,
:func:`~mce_irl_ros.io.sources.timing.pair`, called on windows of the buffered samples), the
episode cutters (``GapCutter`` / ``MarkerCutter``) and the runs between unpaired ticks
(:func:`~mce_irl_ros.io.sources.episodes.runs`). What differs is *when* a transition comes out:
offline an episode is cut at its end; live a tick is paired as soon as no message still to come
can change its pairing, and a transition is handed out as soon as the run it belongs to is
known to be kept (at once, or once it has ``min_steps`` steps, or a whole window).

When a tick is final. Messages of one topic never go back in time (older samples are skipped,
as offline), so a topic's samples to come are no older than its newest one; for a topic on the
``log`` clock (the receive time: the time given to :meth:`~LiveAssembler.add`, which must not
decrease), no older than the latest time given to :meth:`~LiveAssembler.add` or
:meth:`~LiveAssembler.advance` on any topic. A tick ``t`` is final once every topic is past
``t`` (``t + tolerance_s`` for ``nearest``) and, for ``episodes.by: marker``, the marker topic
too. A header-stamped topic that stops therefore holds the ticks back; its buffer (and every
other) is capped at ``max_buffered`` samples, past which the oldest are dropped (counted:
``overflow``) -- only then can a live transition differ from the offline one.

Fed the messages of a bag in log-time order (and :meth:`~LiveAssembler.finish` at its end), it
gives the transitions ``read_source`` gives for that bag, value for value, with the same counts
of unpaired ticks, splits and dropped runs (tests/io/sources/test_live.py). Live transitions do
not carry ``done`` / ``truncated``: whether a transition is an episode's last is only known
later (the report's episodes say it).
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from mce_irl_ros.io.sources.episodes import GapCutter, MarkerCutter, marker_kind, marker_opens, runs
from mce_irl_ros.io.sources.fields import compile_entry, has_header, stamp_ns
from mce_irl_ros.io.sources.report import BagSourceReport, EpisodeInfo, TopicStats
from mce_irl_ros.io.sources.spec import SourceError, SourceSpec, SpecError, load_spec
from mce_irl_ros.io.sources.timing import Stream, make_ticks, pair

__all__ = ["LiveAssembler", "LiveTransition", "standard_typestore", "MAX_BUFFERED"]

#: Samples one topic may hold while its ticks wait (a stopped header-stamped topic).
MAX_BUFFERED = 20_000
_INF = float("inf")
_NO_TIMES = np.zeros(0, dtype=np.int64)


def standard_typestore() -> Any:
    """rosbags' ROS 2 Jazzy typestore (the standard message definitions)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class LiveTransition:
    """One transition: ``stamp_ns`` is its tick's time (as offline). It also has a
    Transition message's attributes (``header.stamp``, ``reward`` NaN, ``done`` /
    ``truncated`` False), as the offline records do, so ``ros.conversions.transition_from_msg``
    checks it unchanged."""

    stamp_ns: int
    episode_id: int
    step: int
    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    reward = math.nan
    done = truncated = False

    @property
    def header(self) -> SimpleNamespace:
        t = int(self.stamp_ns)
        return SimpleNamespace(stamp=SimpleNamespace(sec=t // 1_000_000_000,
                                                     nanosec=t % 1_000_000_000), frame_id="")


class _Episode:
    """An episode interval ``[a, b]`` (``b`` None while open) and its ticks from ``base`` on."""

    def __init__(self, a: int, seq: int):
        self.a, self.b, self.ending = a, None, "truncated"
        self.seq = seq                 # driver sample number to look at next
        self.a0: int | None = None     # its first driver sample
        self.d_last: int | None = None
        self.base = 0                  # tick index of ticks[0] / rows[0]
        self.ticks: list[int] = []     # known ticks (final ones from base, then the others)
        self.k = 0                     # final ticks
        self.S: list[np.ndarray] = []  # paired rows of the final ticks from base
        self.A: list[np.ndarray] = []
        self.s_ok: list[bool] = []
        self.a_ok: list[bool] = []
        self.vbase = 0                 # transition index of valid[0]
        self.valid: list[bool] = []
        self.trail = 0                 # trailing valid flags (the run still open)
        self.last_tick: int | None = None   # the newest known tick
        self.pieces: dict[int, list] = {}   # first -> [episode id, emitted, start_ns, end_ns]
        self.last_action_ok: list[bool] | None = None   # latest final tick's (counted later)
        self.raw_pieces = 0
        self.counts = {"splits": 0, "short": 0, "window_remainder": 0}


class LiveAssembler:
    """Transitions of a source spec from live messages (see the module doc).

    ``types``: ``{topic: message type}`` for every topic of the spec (``spec.topics()``);
    ``typestore``: where the types' definitions are (rosbags; default: the standard Jazzy
    ones); ``first_episode_id``: the first id handed out. :meth:`add` takes one message,
    :meth:`advance` tells that the receive clock has reached a time, :meth:`finish` ends the
    input; each returns the transitions that became ready. :attr:`report` counts as the
    offline reader's report of one bag does."""

    def __init__(self, spec: Any, types: Mapping[str, str], typestore: Any = None, *,
                 first_episode_id: int = 0, max_buffered: int = MAX_BUFFERED,
                 name: str = "live"):
        spec = load_spec(spec) if not isinstance(spec, SourceSpec) else spec
        if spec.kind != "topics":
            raise SpecError("kind", "the live path needs state / action topics (kind 'topics')")
        ts = typestore if typestore is not None else standard_typestore()
        self.spec, self.max_buffered = spec, max(int(max_buffered), 2)
        missing = [t for t in spec.topics() if t not in types]
        if missing:
            raise SourceError(f"{name}: no message type for {', '.join(missing)}")
        entries = list(spec.state) + list(spec.action)
        self.n_state = len(spec.state)
        self.streams: list[Stream] = []
        self.stats: list[TopicStats] = []
        self.on_topic: dict[str, list] = {}
        self.log_clock: list[bool] = []
        tm = spec.timing
        for k, e in enumerate(entries):
            msgtype = types[e.topic]
            get = compile_entry(ts, msgtype, e, name)
            clock = e.clock or tm.clock
            use_header = clock == "header" and has_header(ts, msgtype)
            self.streams.append(Stream(e.topic, e.width))
            self.stats.append(TopicStats(e.topic, msgtype, e.key))
            self.log_clock.append(not use_header)
            self.on_topic.setdefault(e.topic, []).append((k, get, use_header, clock == "header"))
        self.exact = [tm.rate_hz <= 0 and s.topic == self.streams[0].topic for s in self.streams]
        self.tol = int(tm.tolerance_s * 1e9)
        self.margin = self.tol if tm.pairing == "nearest" else 0
        ep = spec.episodes
        self.gap_ns = int(ep.gap_s * 1e9)
        self.marker = ep.marker_topic if ep.by == "marker" else ""
        self.marker_stats = None
        self.markers: MarkerCutter | None = None
        self.gaps: GapCutter | None = None
        self.m_header = False
        if self.marker:
            mtype = types[self.marker]
            self.m_header = tm.clock == "header" and has_header(ts, mtype)
            self.marker_type = mtype
            self.marker_stats = TopicStats(self.marker, mtype, "marker")
            self.markers = MarkerCutter(marker_opens(mtype))
        else:
            self.gaps = GapCutter(self.gap_ns if ep.by == "gap" else None)
        self._rep = BagSourceReport(bag=name, storage="live")
        self._rep.topics = self.stats + ([self.marker_stats] if self.marker_stats else [])
        self.next_id = int(first_episode_id)
        self.closed: list[_Episode] = []
        self.open: _Episode | None = None
        self.w_log = -_INF              # latest receive time given
        self.w_marker = -_INF           # latest marker time
        self.final = False
        self._dirty = False              # a driver sample came / an episode opened or closed
        self._trim_at = 0
        self._dtimes: list[int] = []     # driver sample times from number _dseq on
        self._dseq = 0
        self.overflow = 0
        self.driver_samples = self.inside = self.gap_count = self.largest = 0
        self.prev: int | None = None

    # ------------------------------------------------------------------ input
    def add(self, topic: str, msg: Any, t_log_ns: int) -> list[LiveTransition]:
        """One message of ``topic`` received at ``t_log_ns`` (the ``log`` clock)."""
        t_log = int(t_log_ns)
        self.w_log = max(self.w_log, t_log)
        if topic == self.marker:
            self._marker(msg, t_log)
        driver = self.streams[0]
        for k, get, use_header, wants_header in self.on_topic.get(topic, ()):
            s = self.streams[k]
            t = stamp_ns(msg) if use_header else 0
            if t == 0:
                t = t_log
                s.stamp_fallback += int(wants_header)
            before = driver.used
            s.add(t, get(msg))
            if s.n > self.max_buffered:
                self._overflow(s)
            if k == 0 and driver.used > before:
                self._dirty = True
                self._dtimes.append(t)
                self._driver_sample(t)
        return self._process()

    def advance(self, t_log_ns: int) -> list[LiveTransition]:
        """The receive clock is at ``t_log_ns``: no message still to come is older (log-clock
        topics), so ticks before it may become final."""
        self.w_log = max(self.w_log, int(t_log_ns))
        return self._process()

    def finish(self) -> list[LiveTransition]:
        """No more messages: the open episode ends, every tick is final (as at a bag's end)."""
        if self.markers is not None:
            ivs = self.markers.finish(self.prev)
        else:
            ivs = self.gaps.finish()
        if self.open is not None:
            self._close(ivs[0] if ivs else None)
        self.final = True
        out = self._process()
        r = self.report
        r.gaps = {"gap_s": self.spec.episodes.gap_s, "count": self.gap_count,
                  "largest_s": self.largest / 1e9 if self.driver_samples > 1 else None}
        r.outside_episodes = self.driver_samples - self.inside
        return out

    @property
    def report(self) -> BagSourceReport:
        """What was found so far, counted as the offline reader's report of one bag."""
        self._sync_stats()
        return self._rep

    def summary(self) -> dict:
        """Counts so far: messages / samples / skips / unpaired ticks per entry, transitions,
        episodes, splits, dropped runs, overflow."""
        r = self.report
        return {"topics": [{"topic": t.topic, "entry": t.entry, "messages": t.messages,
                            "samples": t.samples, "missing": t.missing, "backwards": t.backwards,
                            "nonfinite": t.nonfinite, "unpaired_ticks": t.unpaired_ticks}
                           for t in r.topics],
                "ticks": r.ticks, "transitions": r.transitions, "episodes": len(r.episodes),
                "splits": r.splits, "short": r.short, "overflow": self.overflow}

    # ------------------------------------------------------------------ episodes
    def _marker(self, msg: Any, t_log: int) -> None:
        t = (stamp_ns(msg) if self.m_header else 0) or t_log
        self.marker_stats.messages += 1
        self.marker_stats.samples += 1
        self.w_marker = max(self.w_marker, t)
        kind = marker_kind(self.marker_type, msg)
        old = self.markers.opened
        ivs = self.markers.feed(t, kind)
        if self.open is not None:
            if ivs:
                self._close(ivs[0])
            elif self.markers.opened != old or kind in ("end", "truncated"):
                self.open = None          # an empty interval (the offline cutter drops it)
        if self.markers.opened is not None and self.open is None:
            self._open(self.markers.opened)

    def _driver_sample(self, t: int) -> None:
        self.driver_samples += 1
        if self.prev is not None:
            d = t - self.prev
            self.gap_count += int(d > self.gap_ns)
            self.largest = max(self.largest, d)
        self.prev = t
        if self.markers is not None:
            self.markers.first_sample(t)
            if self.markers.opened is not None and self.open is None:
                self._open(self.markers.opened)
            return
        ivs = self.gaps.feed(t)
        if ivs and self.open is not None:
            self._close(ivs[0])
        if self.open is None:
            self._open(self.gaps.first)

    def _open(self, a: int) -> None:
        d = self.streams[0]
        self.open = _Episode(int(a), d.used - d.n)
        self._dirty = True

    def _close(self, iv: tuple[int, int, str] | None) -> None:
        ep, self.open = self.open, None
        self._dirty = True
        if iv is None or iv[1] < iv[0]:
            return
        ep.b, ep.ending = int(iv[1]), iv[2]
        self.closed.append(ep)

    # ------------------------------------------------------------------ ticks and pairing
    def _watermarks(self) -> list[float]:
        if self.final:
            return [_INF] * len(self.streams)
        return [max(s.last, self.w_log) if log else s.last
                for s, log in zip(self.streams, self.log_clock)]

    def _process(self) -> list[LiveTransition]:
        out: list[LiveTransition] = []
        w = self._watermarks()
        limit = min(w) - self.margin
        if self.markers is not None and not self.final:
            limit = min(limit, self._marker_watermark())
        eps = self.closed + ([self.open] if self.open is not None else [])
        if not (self._dirty or self.markers is not None or self.final or any(
                (ep.k - ep.base < len(ep.ticks) and ep.ticks[ep.k - ep.base] < limit)
                or (ep.b is not None and w[0] > ep.b) for ep in eps)):
            return out           # no new driver sample, no tick newly final: nothing to do
        self._dirty = False
        done = []
        # an open marker episode ends at a marker still to come: no earlier than w_marker
        upto = _INF if self.markers is None or self.final else self._marker_watermark()
        for ep in eps:
            self._known_ticks(ep, upto if ep is self.open else _INF)
            self._pair(ep, limit, out)
            complete = ep.b is not None and w[0] > ep.b and ep.k == ep.base + len(ep.ticks)
            if complete:
                self._complete(ep)
                done.append(ep)
        for ep in done:
            self.closed.remove(ep)
        seen = min((ep.seq for ep in self.closed + ([self.open] if self.open else [])),
                   default=self._dseq + len(self._dtimes))
        if seen > self._dseq:        # recent driver times every episode has looked at
            del self._dtimes[:seen - self._dseq]
            self._dseq = seen
        buffered = sum(st.n for st in self.streams)
        if buffered >= self._trim_at:     # trimming costs a search per topic: now and then
            self._trim()
            self._trim_at = sum(st.n for st in self.streams) + 64 * len(self.streams)
        return out

    def _marker_watermark(self) -> float:
        return self.w_marker if self.m_header else max(self.w_marker, self.w_log)

    def _known_ticks(self, ep: _Episode, upto: float) -> None:
        """Take the driver samples of ``ep`` not looked at yet (an open episode: those before
        ``upto``, surely its own); extend its known ticks."""
        if ep.seq >= self._dseq:     # the driver's recent samples (no buffer copy)
            first_seq, new = self._dseq, self._dtimes
        else:                        # older ones (an episode opened by a marker in the past)
            d = self.streams[0]
            first_seq, new = d.used - d.n, d.arrays()[0].tolist()
        i = max(ep.seq - first_seq, 0)
        if i >= len(new):
            return
        new = new[i:]
        lo = bisect.bisect_left(new, ep.a)
        if ep.b is not None:
            hi = bisect.bisect_right(new, ep.b)
        elif upto < _INF:
            hi = bisect.bisect_left(new, upto)
        else:
            hi = len(new)
        ep.seq = first_seq + i + max(hi, lo)
        if hi <= lo:
            return
        mine = new[lo:hi]
        self.inside += len(mine)
        if ep.a0 is None:
            ep.a0 = mine[0]
        ep.d_last = mine[-1]
        rate = self.spec.timing.rate_hz
        if rate <= 0:
            ep.ticks.extend(mine)
        else:   # (a new tick is at least a period, less rounding, after the newest one)
            period = 1e9 / rate
            if ep.last_tick is not None and ep.d_last < ep.last_tick + period * (1 - 1e-6) - 1:
                return
            ticks = make_ticks(ep.a0, ep.d_last, rate, _NO_TIMES)
            ep.ticks.extend(int(t) for t in ticks[ep.base + len(ep.ticks):])
        if ep.ticks:
            ep.last_tick = ep.ticks[-1]

    def _pair(self, ep: _Episode, limit: float, out: list) -> None:
        j0 = ep.k - ep.base
        n_final = j0
        while n_final < len(ep.ticks) and ep.ticks[n_final] < limit:
            n_final += 1
        if n_final == j0:
            return
        ticks = np.asarray(ep.ticks[j0:n_final], dtype=np.int64)
        vals, oks = [], []
        tm = self.spec.timing
        for k, s in enumerate(self.streams):
            times, values = s.arrays()
            lo = int(np.searchsorted(times, ep.a - self.tol, side="left"))
            exact = self.exact[k]
            v, ok = pair(ticks, times[lo:], values[lo:], "nearest" if exact else tm.pairing,
                         0 if exact else self.tol)
            ok &= np.all(np.isfinite(v), axis=1)
            vals.append(v)
            oks.append(ok)
        ns = self.n_state
        for k in range(ns):       # state topics: every tick counts
            self.stats[k].unpaired_ticks += int((~oks[k]).sum())
        # action topics: not at the episode's last tick, known only later
        if ep.last_action_ok is not None:
            for k, ok in zip(range(ns, len(self.streams)), ep.last_action_ok):
                self.stats[k].unpaired_ticks += int(not ok)
        for k in range(ns, len(self.streams)):
            self.stats[k].unpaired_ticks += int((~oks[k][:-1]).sum())
        ep.last_action_ok = [bool(oks[k][-1]) for k in range(ns, len(self.streams))]
        S = np.concatenate(vals[:ns], axis=1)
        A = np.concatenate(vals[ns:], axis=1)
        s_ok = np.all(oks[:ns], axis=0)
        a_ok = np.all(oks[ns:], axis=0)
        for j in range(ticks.shape[0]):
            if ep.k > 0:
                i = ep.k - 1 - ep.base
                v = bool(ep.s_ok[i] and ep.a_ok[i] and s_ok[j])
                ep.valid.append(v)
                ep.trail = ep.trail + 1 if v else 0
            ep.S.append(S[j])
            ep.A.append(A[j])
            ep.s_ok.append(bool(s_ok[j]))
            ep.a_ok.append(bool(a_ok[j]))
            ep.k += 1
        self._rep.ticks += int(ticks.shape[0])
        self._emit(ep, out)

    # ------------------------------------------------------------------ runs -> transitions
    def _emit(self, ep: _Episode, out: list) -> None:
        e = self.spec.episodes
        pieces, _ = runs(np.asarray(ep.valid, dtype=bool), e.window_steps, e.min_steps)
        for first, n in pieces:
            first += ep.vbase
            p = ep.pieces.get(first)
            if p is None:
                p = ep.pieces[first] = [self.next_id, 0, ep.ticks[first - ep.base], 0]
                self.next_id += 1
            for i in range(first + p[1], first + n):
                j = i - ep.base
                out.append(LiveTransition(ep.ticks[j], p[0], i - first, ep.S[j], ep.A[j],
                                          ep.S[j + 1]))
            if n > p[1]:
                self._rep.transitions += n - p[1]
                p[1] = n
                p[3] = ep.ticks[first + n - ep.base]
        self._forget(ep)

    def _forget(self, ep: _Episode) -> None:
        """Drop the closed runs' flags and the rows no transition still to come needs."""
        r = len(ep.valid) - ep.trail         # where the open run starts
        if r > 1024 or (r and not ep.trail):  # flags of closed runs: counted, then dropped
            self._count(ep, ep.valid[:r])
            self._record(ep, ep.vbase, ep.vbase + r)
            del ep.valid[:r]
            ep.vbase += r
        r0 = ep.vbase + len(ep.valid) - ep.trail
        emitted = sum(p[1] for f, p in ep.pieces.items() if f >= r0)
        base = min(r0 + emitted, ep.k - 1) if ep.k else 0
        cut = base - ep.base
        if cut > 0:
            del ep.ticks[:cut], ep.S[:cut], ep.A[:cut], ep.s_ok[:cut], ep.a_ok[:cut]
            ep.base = base

    def _count(self, ep: _Episode, valid: list[bool]) -> None:
        e = self.spec.episodes
        v = np.asarray(valid, dtype=bool)
        _, counts = runs(v, e.window_steps, e.min_steps)
        ep.raw_pieces += (counts["splits"] + 1) if v.any() else 0
        for key in ("short", "window_remainder"):
            ep.counts[key] += counts[key]

    def _record(self, ep: _Episode, lo: int, hi: int, *, last: bool = False) -> None:
        """The report's episodes for the pieces starting in transitions [lo, hi)."""
        firsts = sorted(f for f in ep.pieces if lo <= f < hi)
        for m, f in enumerate(firsts):
            eid, n, t0, t1 = ep.pieces.pop(f)
            done = (last and m == len(firsts) - 1 and ep.ending == "done"
                    and f + n == ep.k - 1)
            self._rep.episodes.append(EpisodeInfo(eid, n, float(t0 / 1e9), float((t1 - t0) / 1e9),
                                                  "done" if done else "truncated"))

    def _complete(self, ep: _Episode) -> None:
        self._count(ep, ep.valid)
        self._record(ep, ep.vbase, ep.vbase + len(ep.valid) + 1, last=True)
        r = self._rep
        r.splits += max(ep.raw_pieces - 1, 0)
        r.short += ep.counts["short"]
        r.window_remainder += ep.counts["window_remainder"]

    # ------------------------------------------------------------------ bounded buffers
    def _trim(self) -> None:
        needs = []
        for ep in self.closed + ([self.open] if self.open is not None else []):
            j = ep.k - ep.base
            if j < len(ep.ticks):
                t_next = ep.ticks[j]
            elif ep.d_last is not None:
                t_next = ep.d_last - 1
            else:
                t_next = ep.a
            needs.append(t_next)
        if self.open is None:     # the next episode starts no earlier than what comes next
            w = self._watermarks()[0]
            if self.markers is not None:
                w = self._marker_watermark()
            needs.append(w - self.tol)
        keep = min(needs) - self.margin - 1
        if not np.isfinite(keep):
            return
        keep = int(max(keep, -(2 ** 62)))
        for s in self.streams:
            s.trim(keep)

    def _overflow(self, s: Stream) -> None:
        times, _ = s.arrays()
        n0 = s.n
        s.trim(int(times[n0 - self.max_buffered // 2]))
        if self.overflow == 0:
            self._rep.notes.append(f"{s.topic}: more than {self.max_buffered} samples waited "
                                     "for a topic that stopped: the oldest were dropped")
        self.overflow += n0 - s.n

    def _sync_stats(self) -> None:
        for st, s in zip(self.stats, self.streams):
            st.messages, st.samples, st.missing = s.messages, s.used, s.missing
            st.backwards, st.stamp_fallback, st.nonfinite = (s.backwards, s.stamp_fallback,
                                                             s.nonfinite)
