"""Recorded Transitions -> the learner's dataset (no rclpy).

:func:`check_bag` is the learner's start-up check of a bag (readable, recorded for this
task, the selected topics are Transitions of the installed definition); :func:`read_bags`
reads the Transitions of every bag into a
:class:`~mce_irl_ros.learning.learner.live_store.TransitionStore` and returns its arrays.  Messages are
decoded by the ``decode`` callable the caller gives (the ROS layer's ``transition_from_msg``
for this task); a decode error is a ``ValueError`` with ``reason`` / ``field`` attributes
(``ros.conversions.ConversionError``).  Both raise :class:`BagRefused` with a message naming the
bag (and topic, message) when a bag cannot be used.

A path may also be a dataset directory (imitation / LeRobot v3.0, :mod:`mce_irl_ros.io.export`,
what ``export_demos`` writes): its transitions are read by ``io.export.iter_dataset_records``,
which yields the same records as a bag's, so decoding and the store are the same.  With a
``source`` spec (:mod:`mce_irl_ros.io.sources`: bags of standard message types recorded by any
tool, e.g. JointState + Twist) the bags are read through ``io.sources.iter_source``, whose
records are Transitions too; ``''`` / ``'builtin:transition'`` = the project's own bags.  Every
refusal is one line (a bag with no transitions: "no transitions in bag X").
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from mce_irl_ros.io.bag import (
    TRANSITION_TYPE,
    BagError,
    BagReader,
    NoTransitionsError,
    iter_transitions,
    type_description_hash,
)
from mce_irl_ros.io.export import DatasetError, is_dataset_dir, iter_dataset_records
from mce_irl_ros.learning.learner.live_store import TransitionStore

__all__ = ["TRANSITION_TYPE", "BagRefused", "check_bag", "read_bags", "one_line",
           "is_spec_source", "check_source"]

_BUILTIN = ("", "builtin:transition")


def is_spec_source(source: str) -> bool:
    """Whether the learner's ``source`` parameter names a spec (not the project's bags)."""
    return str(source).strip() not in _BUILTIN


def check_source(source: str) -> None:
    """Start-up check of the ``source`` parameter (a spec YAML path or an inline mapping):
    BagRefused naming the spec's key when it cannot be used."""
    if not is_spec_source(source):
        return
    from mce_irl_ros.io.sources import SpecError, load_spec

    try:
        load_spec(source)
    except (SpecError, OSError) as exc:
        raise BagRefused(f"parameter 'source': {exc}") from None


def one_line(text: object) -> str:
    """A message on one line (a refusal is one line on stderr)."""
    return " ".join(str(text).split())


class BagRefused(ValueError):
    """An input bag cannot be used (another task, unreadable): the learner exits 2."""

    def __init__(self, message: object):
        super().__init__(one_line(message))


def check_bag(path: str, *, task: str, task_key: str, bag_topic: str = "",
              source: str = "") -> None:
    """Start-up checks of a bag (:class:`BagRefused` naming the bag): readable, recorded for
    ``task`` (the metadata's custom_data ``task_key``, where it has one), the selected topics
    (``bag_topic``, '' = every Transition topic) are Transitions of the installed definition.
    A dataset directory, and a bag read through a ``source`` spec, are checked when they are
    read (:func:`read_bags`; the spec's reader names a missing topic or field)."""
    if is_dataset_dir(path) or is_spec_source(source):
        return
    try:
        with BagReader(path, warn=False) as reader:
            custom = (reader.metadata or {}).get("custom_data") or {}
            topics = dict(reader.topics.items())
    except BagError as exc:
        raise BagRefused(f"parameter 'bags': cannot read bag {path!r}: {exc}") from None
    recorded = custom.get(task_key) if isinstance(custom, dict) else None
    if recorded and str(recorded) != task:
        raise BagRefused(f"bag {path!r} was recorded for task {str(recorded)!r} (metadata.yaml "
                         f"custom_data {task_key}), not this learner's task {task!r}")
    listing = ", ".join(f"{n} ({t.type})" for n, t in sorted(topics.items())) or "none"
    if bag_topic:
        t = topics.get(bag_topic)
        if t is None:
            raise BagRefused(f"bag {path!r} has no topic {bag_topic!r} (bag_topic; "
                             f"topics: {listing})")
        if t.type != TRANSITION_TYPE:
            raise BagRefused(f"bag {path!r} topic {bag_topic!r} has type {t.type!r}, "
                             f"not {TRANSITION_TYPE} (bag_topic)")
        selected = [bag_topic]
    else:
        selected = [n for n, t in topics.items() if t.type == TRANSITION_TYPE]
        if not selected:
            raise BagRefused(f"bag {path!r} has no {TRANSITION_TYPE} topic (topics: {listing})")
    want = type_description_hash(TRANSITION_TYPE)
    for name in selected:
        have = topics[name].type_description_hash
        if have and want and have != want:
            raise BagRefused(f"bag {path!r} topic {name!r} was recorded with another "
                             f"definition of {TRANSITION_TYPE} (type hash {have}, the "
                             f"installed one is {want})")


def read_bags(paths: Sequence[str], *, decode: Callable[[Any], Any],
              action_index: Callable[[Any], int], task: str, state_dim: int,
              bag_topic: str = "", log: Any = None, source: str = "",
              horizon: int = 0) -> dict:
    """The Transitions of every bag in ``paths`` (:func:`~mce_irl_ros.io.bag.iter_transitions`)
    as learning arrays (:meth:`TransitionStore.arrays`).  ``action_index(td)`` is the discrete
    action of a decoded transition (< 0: unusable, skipped as malformed).  A state of the wrong
    length refuses the bag (recorded for another task?); other malformed messages are counted
    and skipped.  ``source``: a spec (see the module docstring); its check report is logged
    before the first transition (``horizon``: the episodes shorter than it are counted)."""
    store = TransitionStore(state_dim)
    malformed = 0
    reports: list = []
    t0, n0, logged = time.perf_counter(), 0, [0]

    def bag_done() -> None:   # one line per bag read, once its report is in
        nonlocal t0, n0
        while len(reports) > logged[0]:
            r = reports[logged[0]]
            logged[0] += 1
            if log is not None:
                log.info(f"read {len(store) - n0} transitions on {r.topics} from {r.bag} in "
                         f"{time.perf_counter() - t0:.2f} s")
                for note in r.notes:
                    log.warning(f"bag {r.bag}: {note}")
            t0, n0 = time.perf_counter(), len(store)

    try:
        for rec in _records(paths, bag_topic, reports, source, horizon, log):
            bag_done()
            try:
                td = decode(rec.msg)
            except ValueError as exc:
                if getattr(exc, "reason", "") == "wrong_length" and \
                        "state" in getattr(exc, "field", ""):
                    raise BagRefused(
                        f"bag {rec.bag!r} topic {rec.topic!r} message {rec.index} (log time "
                        f"{rec.log_time_ns} ns): {exc} -- recorded for another task? "
                        f"(task {task!r} has {state_dim}-element states)") from None
                malformed += 1
                continue
            a = action_index(td)
            if a < 0:
                malformed += 1
                continue
            store.add(rec.bag, rec.topic, td, a)
    except NoTransitionsError as exc:   # "no transitions in bag X"
        raise BagRefused(exc) from None
    except BagError as exc:
        raise BagRefused(f"cannot read bag: {exc}") from None
    except DatasetError as exc:
        raise BagRefused(f"cannot read dataset: {exc}") from None
    bag_done()
    if malformed and log is not None:
        log.warning(f"{malformed} malformed transitions in the bags were skipped")
    return store.arrays()


def _records(paths: Sequence[str], bag_topic: str, reports: list, source: str = "",
             horizon: int = 0, log: Any = None):
    """The records of every path in order: a bag's Transitions (through the ``source`` spec
    when one is given) or a dataset directory's."""
    for p in paths:
        if is_dataset_dir(p):
            yield from iter_dataset_records(p, reports=reports)
        elif is_spec_source(source):
            yield from _spec_records(p, source, reports, horizon, log)
        else:
            yield from iter_transitions([p], topic=bag_topic or None, reports=reports)


def _spec_records(path: str, source: str, reports: list, horizon: int, log: Any):
    from mce_irl_ros.io.sources import SpecError, format_report, iter_source

    check: list = []
    try:
        for rec in iter_source(source, [path], reports=reports, check=check, horizon=horizon):
            if check and log is not None:   # once, before the bag's first transition
                rep = check.pop()
                for line in format_report(rep).splitlines():
                    log.info(line)
                for problem in rep.problems():
                    log.warning(f"source check: {problem}")
            yield rec
    except SpecError as exc:
        raise BagRefused(f"parameter 'source': {exc}") from None
