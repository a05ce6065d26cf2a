"""THE way to read demonstrations out of bags: Transition (and EpisodeEvent) messages of one or
more bags, as records (:func:`iter_transitions`) or numpy columns (:func:`read_transitions`,
:func:`read_episode_events`).

Messages are decoded without rclpy and without building the generated classes: a record's
``msg`` has the Transition's fields as attributes (``header.stamp.sec`` / ``nanosec``,
``episode_id``, ``step``, ``state`` / ``action`` / ``next_state`` as float64 numpy arrays,
``reward``, ``done``, ``truncated``), so validators written for the ROS message (e.g.
``ros.conversions.transition_from_msg``) take it as it is.

Each bag is read in log-time order, bags one after the other in the order given; the reader's
notes (a truncated file salvaged, a file missing) are not warned but collected in one
:class:`BagReadReport` per bag.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from mce_irl_ros.io.bag.cdr import plain_deserializer
from mce_irl_ros.io.bag.errors import BagCorruptError, BagError, MessageDefinitionError
from mce_irl_ros.io.bag.info import EPISODE_EVENT_TYPE
from mce_irl_ros.io.bag.reader import BagReader

__all__ = ["TRANSITION_TYPE", "EPISODE_EVENT_TYPE", "NoTransitionTopicError", "NoTransitionsError",
           "TransitionRecord", "BagReadReport", "TransitionColumns", "EpisodeEventColumns", "select_topics",
           "iter_messages", "iter_transitions", "read_transitions", "read_episode_events",
           "column_records", "topic_column"]

#: The message type demonstrations are recorded as.
TRANSITION_TYPE = "mce_irl_interfaces/msg/Transition"

BagPaths = str | os.PathLike | Sequence[str | os.PathLike]


class NoTransitionTopicError(BagError):
    """A bag has no topic of the wanted type (or not the one named); the message lists its topics."""


class NoTransitionsError(NoTransitionTopicError):
    """A bag's Transition topics hold no message at all: "no transitions in bag X"."""


@dataclass(frozen=True)
class TransitionRecord:
    """One message read from a bag (a Transition for :func:`iter_transitions`)."""

    bag: str          # the path as given
    topic: str
    index: int        # 1-based count of this message on (bag, topic)
    log_time_ns: int
    msg: Any          # the decoded message (fields as attributes)


@dataclass
class BagReadReport:
    """What was read from one bag: the topics, messages read, kept and dropped, reader notes."""

    bag: str
    topics: list[str]
    messages: int = 0
    kept: int = 0
    dropped: int = 0
    notes: list[str] = field(default_factory=list)


def _paths(bags: BagPaths) -> list[str]:
    if isinstance(bags, (str, os.PathLike)):
        return [os.fspath(bags)]
    return [os.fspath(b) for b in bags]


def select_topics(reader: BagReader, msgtype: str, topic: str | None = None) -> list[str]:
    """Sorted names of ``reader``'s topics of type ``msgtype`` (only ``topic`` if given);
    NoTransitionTopicError naming the bag and listing its topics when there is none."""
    names = sorted(n for n, t in reader.topics.items()
                   if t.type == msgtype and (topic is None or n == topic))
    if not names:
        listing = ", ".join(f"{n} ({t.type})" for n, t in sorted(reader.topics.items())) or "none"
        raise NoTransitionTopicError(
            f"bag {reader.path}: no {msgtype} topic" + (f" named {topic!r}" if topic else "")
            + f" (topics: {listing})", file=reader.path)
    return names


def iter_messages(bags: BagPaths, msgtype: str, *, topic: str | None = None,
                  reports: list[BagReadReport] | None = None, require: bool = False,
                  **reader_kwargs: Any) -> Iterator[TransitionRecord]:
    """Every ``msgtype`` message of ``bags`` (every topic of that type, or only ``topic``) as a
    :class:`TransitionRecord`, decoded without rclpy. ``reports``: a list that gets one
    :class:`BagReadReport` per bag when the bag is done. ``reader_kwargs`` go to
    :class:`BagReader` (``strict``, ``skip_corrupt``, ...). Raises NoTransitionTopicError for a
    bag without such a topic and BagError (naming the bag) for one that cannot be read;
    ``require=True``: :class:`NoTransitionsError` for a bag whose topics hold no message."""
    reader_kwargs.setdefault("warn", False)
    for path in _paths(bags):
        with BagReader(path, **reader_kwargs) as reader:
            topics = select_topics(reader, msgtype, topic)
            try:
                decode = plain_deserializer(msgtype)
            except MessageDefinitionError as exc:
                raise BagError(f"bag {path}: cannot decode {msgtype}: {exc}", file=path) from None
            report = BagReadReport(path, topics)
            counts: dict[str, int] = {}
            for m in reader.raw_messages(topics):
                try:
                    msg = decode(m.data)
                except Exception as exc:  # damaged CDR: a BagError naming where, as messages()
                    raise BagCorruptError(f"{path}: cannot deserialise {m.msgtype} message on "
                                          f"{m.topic} at log time {m.log_time_ns}: {exc}",
                                          file=path) from None
                i = counts[m.topic] = counts.get(m.topic, 0) + 1
                report.messages += 1
                yield TransitionRecord(path, m.topic, i, m.log_time_ns, msg)
            report.notes = list(reader.notes)
            if require and not report.messages:
                raise NoTransitionsError(
                    f"no transitions in bag {path} (topics {', '.join(topics)} hold no "
                    f"{msgtype} message)", file=path)
        if reports is not None:
            reports.append(report)


def iter_transitions(bags: BagPaths, *, topic: str | None = None,
                     reports: list[BagReadReport] | None = None,
                     **reader_kwargs: Any) -> Iterator[TransitionRecord]:
    """Every Transition of ``bags`` (see :func:`iter_messages`): the iterator the learner's,
    the tools' and the benchmarks' bag reading builds on. A bag without any Transition raises
    :class:`NoTransitionsError` ("no transitions in bag X") once it has been read."""
    return iter_messages(bags, TRANSITION_TYPE, topic=topic, reports=reports, require=True,
                         **reader_kwargs)


def _stack(rows: list, what: str, bags: list[str], bag_of: list[int], width: int) -> np.ndarray:
    if not rows:
        return np.zeros((0, width), dtype=np.float64)
    lengths = {r.shape[0] for r in rows}
    if len(lengths) > 1:
        first = rows[0].shape[0]
        i = next(k for k, r in enumerate(rows) if r.shape[0] != first)
        raise BagError(f"bag {bags[bag_of[i]]}: a {what} of {rows[i].shape[0]} elements, the ones "
                       f"before it have {first} (recorded for another task?)",
                       file=bags[bag_of[i]])
    return np.stack(rows)


@dataclass
class TransitionColumns:
    """Transitions as columns (row i = the i-th kept transition, bag by bag, in log-time order)."""

    state: np.ndarray        # (n, d) float64
    action: np.ndarray       # (n, k) float64: the raw action ([a] index or a command vector)
    next_state: np.ndarray   # (n, d) float64
    episode_id: np.ndarray   # (n,) int64
    step: np.ndarray         # (n,) int64
    reward: np.ndarray       # (n,) float64 -- EVALUATION ONLY, never for learning
    done: np.ndarray         # (n,) bool
    truncated: np.ndarray    # (n,) bool
    stamp_ns: np.ndarray     # (n,) int64 header stamp
    log_time_ns: np.ndarray  # (n,) int64
    bag: np.ndarray          # (n,) int64 index into ``bags``
    topic: np.ndarray        # (n,) object (str)
    bags: list[str]
    reports: list[BagReadReport]

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def arrays(self, *keys: str) -> dict[str, np.ndarray]:
        """``{key: column}`` (default: state, action, next_state, episode_id, step)."""
        keys = keys or ("state", "action", "next_state", "episode_id", "step")
        return {k: getattr(self, k) for k in keys}


def topic_column(n: int, topic: str) -> np.ndarray:
    """An ``(n,)`` object column of one topic name: every row the same str object
    (``np.full(n, topic, dtype=object)`` makes a new str per row: ~70 bytes each)."""
    out = np.empty(n, dtype=object)
    out.fill(topic)
    return out


def column_records(cols: TransitionColumns, *, bag: str | None = None,
                   counts: dict[str, int] | None = None) -> Iterator[TransitionRecord]:
    """The rows of ``cols`` as the records :func:`iter_transitions` yields for a bag: ``msg``
    has the Transition's attributes (``header.stamp.sec`` / ``nanosec`` from ``stamp_ns``,
    ``episode_id``, ``step``, ``state`` / ``action`` / ``next_state`` float64 arrays (copies
    of the rows), ``reward``, ``done``, ``truncated``), so code that decodes bag records
    (``ros.conversions.transition_from_msg``) takes columns from anywhere unchanged. ``bag``:
    the records' bag (default ``cols.bags[cols.bag[i]]``); ``index`` counts per bag from 1,
    continuing from ``counts`` (a dict updated in place, for columns that come in parts)."""
    counts = {} if counts is None else counts
    bags = cols.bags
    for i in range(len(cols)):
        src = bag if bag is not None else bags[int(cols.bag[i])]
        k = counts[src] = counts.get(src, 0) + 1
        stamp = int(cols.stamp_ns[i])
        msg = SimpleNamespace(
            header=SimpleNamespace(stamp=SimpleNamespace(sec=stamp // 1_000_000_000,
                                                         nanosec=stamp % 1_000_000_000),
                                   frame_id=""),
            episode_id=int(cols.episode_id[i]), step=int(cols.step[i]),
            state=cols.state[i].copy(), action=cols.action[i].copy(),
            next_state=cols.next_state[i].copy(), reward=float(cols.reward[i]),
            done=bool(cols.done[i]), truncated=bool(cols.truncated[i]))
        yield TransitionRecord(src, str(cols.topic[i]), k, int(cols.log_time_ns[i]), msg)


def read_transitions(bags: BagPaths, *, topic: str | None = None,
                     accept: Callable[[TransitionRecord], bool] | None = None,
                     finite: bool = False, **reader_kwargs: Any) -> TransitionColumns:
    """Every Transition of ``bags`` as :class:`TransitionColumns`.

    ``accept(record)`` returns False to drop a transition (counted in its bag's report as
    ``dropped``) or raises to abort (the exception propagates); ``finite=True`` also drops
    transitions whose state, action or next_state is not all finite. States (or actions) of
    different lengths raise BagError naming the bag."""
    paths = _paths(bags)
    index = {p: i for i, p in enumerate(paths)}
    reports: list[BagReadReport] = []
    cols: dict[str, list] = {k: [] for k in ("state", "action", "next_state", "episode_id", "step",
                                             "reward", "done", "truncated", "stamp_ns",
                                             "log_time_ns", "bag", "topic")}
    tally: dict[str, list[int]] = {}   # bag -> [kept, dropped]
    for rec in iter_transitions(paths, topic=topic, reports=reports, **reader_kwargs):
        t = tally.setdefault(rec.bag, [0, 0])
        m = rec.msg
        state = np.asarray(m.state, dtype=np.float64)
        action = np.asarray(m.action, dtype=np.float64)
        next_state = np.asarray(m.next_state, dtype=np.float64)
        ok = not finite or bool(np.isfinite(state).all() and np.isfinite(action).all()
                                and np.isfinite(next_state).all())
        if ok and accept is not None:
            ok = bool(accept(rec))
        if not ok:
            t[1] += 1
            continue
        t[0] += 1
        stamp = m.header.stamp
        for k, v in (("state", state), ("action", action), ("next_state", next_state),
                     ("episode_id", int(m.episode_id)), ("step", int(m.step)),
                     ("reward", float(m.reward)), ("done", bool(m.done)),
                     ("truncated", bool(m.truncated)),
                     ("stamp_ns", int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)),
                     ("log_time_ns", rec.log_time_ns), ("bag", index[rec.bag]),
                     ("topic", rec.topic)):
            cols[k].append(v)
    for r in reports:
        r.kept, r.dropped = tally.get(r.bag, (0, 0))
    bag_of = cols["bag"]
    state = _stack(cols["state"], "state", paths, bag_of, 0)
    next_state = _stack(cols["next_state"], "next_state", paths, bag_of, state.shape[1])
    action = _stack(cols["action"], "action", paths, bag_of, 0)
    return TransitionColumns(
        state=state, action=action, next_state=next_state,
        episode_id=np.asarray(cols["episode_id"], dtype=np.int64),
        step=np.asarray(cols["step"], dtype=np.int64),
        reward=np.asarray(cols["reward"], dtype=np.float64),
        done=np.asarray(cols["done"], dtype=bool),
        truncated=np.asarray(cols["truncated"], dtype=bool),
        stamp_ns=np.asarray(cols["stamp_ns"], dtype=np.int64),
        log_time_ns=np.asarray(cols["log_time_ns"], dtype=np.int64),
        bag=np.asarray(bag_of, dtype=np.int64),
        topic=np.asarray(cols["topic"], dtype=object),
        bags=paths, reports=reports)


@dataclass
class EpisodeEventColumns:
    """EpisodeEvents as columns (bag by bag, in log-time order)."""

    event: np.ndarray           # (n,) uint8: START 0, END 1, TRUNCATED 2
    episode_id: np.ndarray      # (n,) int64
    steps: np.ndarray           # (n,) int64
    episode_return: np.ndarray  # (n,) float64 -- EVALUATION ONLY
    seed: np.ndarray            # (n,) uint64
    log_time_ns: np.ndarray     # (n,) int64
    bag: np.ndarray             # (n,) int64 index into ``bags``
    topic: np.ndarray           # (n,) object (str)
    bags: list[str]
    reports: list[BagReadReport]

    def __len__(self) -> int:
        return int(self.event.shape[0])


def read_episode_events(bags: BagPaths, *, topic: str | None = None,
                        **reader_kwargs: Any) -> EpisodeEventColumns:
    """Every EpisodeEvent of ``bags`` (every topic of that type, or only ``topic``)."""
    paths = _paths(bags)
    index = {p: i for i, p in enumerate(paths)}
    reports: list[BagReadReport] = []
    rows = [(int(r.msg.event), int(r.msg.episode_id), int(r.msg.steps),
             float(r.msg.episode_return), int(r.msg.seed), r.log_time_ns, index[r.bag], r.topic)
            for r in iter_messages(paths, EPISODE_EVENT_TYPE, topic=topic, reports=reports,
                                   **reader_kwargs)]
    for r in reports:
        r.kept = r.messages
    cols = list(zip(*rows)) if rows else [()] * 8
    return EpisodeEventColumns(
        event=np.asarray(cols[0], dtype=np.uint8), episode_id=np.asarray(cols[1], dtype=np.int64),
        steps=np.asarray(cols[2], dtype=np.int64),
        episode_return=np.asarray(cols[3], dtype=np.float64),
        seed=np.asarray(cols[4], dtype=np.uint64), log_time_ns=np.asarray(cols[5], dtype=np.int64),
        bag=np.asarray(cols[6], dtype=np.int64), topic=np.asarray(cols[7], dtype=object),
        bags=paths, reports=reports)
