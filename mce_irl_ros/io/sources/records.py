"""A source as :class:`~mce_irl_ros.io.bag.TransitionRecord` s: what the learner's bag
reading (``learning.bag_dataset.read_bags``) iterates, so a spec changes nothing downstream.

``iter_source("builtin:transition" | "", bags, topic=..., reports=...)`` *is*
:func:`mce_irl_ros.io.bag.iter_transitions`. Any other spec is read episode by episode by
:class:`~mce_irl_ros.io.sources.reader.SourceStream` (memory: about one episode, whatever the
bags' length); each row becomes a record through :func:`mce_irl_ros.io.bag.column_records`
(the one place such records are made; dataset directories use it too), whose ``msg`` has the
Transition's attribute names (``header.stamp.sec`` / ``nanosec``, ``episode_id``, ``step``,
``state`` / ``action`` / ``next_state`` float64 arrays, ``reward`` NaN, ``done``,
``truncated``), so ``ros.conversions.transition_from_msg`` validates it unchanged.
"""
from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence

from mce_irl_ros.io.bag import BagReadReport, TransitionRecord, iter_transitions
from mce_irl_ros.io.bag.transitions import column_records
from mce_irl_ros.io.sources.reader import SourceStream
from mce_irl_ros.io.sources.report import SourceReport
from mce_irl_ros.io.sources.spec import SourceSpec, load_spec

__all__ = ["iter_source", "is_builtin"]


def is_builtin(source: str | os.PathLike | Mapping | SourceSpec | None) -> bool:
    """Whether ``source`` means the project's own Transition bags."""
    return not source or load_spec(source).kind == "transition"


def iter_source(source: str | os.PathLike | Mapping | SourceSpec | None,
                bags: str | os.PathLike | Sequence[str | os.PathLike], *,
                topic: str | None = None, reports: list[BagReadReport] | None = None,
                check: list[SourceReport] | None = None, horizon: int = 0
                ) -> Iterator[TransitionRecord]:
    """The transitions of ``bags`` as ``source`` (a spec YAML path, ``"builtin:transition"``
    or ``""`` for the project's own bags, a mapping or a SourceSpec) makes them, streamed.

    ``reports`` gets one BagReadReport per bag when the bag is done (as iter_transitions);
    ``check`` (a list) gets the :class:`SourceReport` once every bag has been read, before the
    records of the last episode (the last episode is held back for that: the report's ranges
    and counts cover the whole source); not for the built-in spec, whose reading stays
    iter_transitions'. ``topic`` only applies to the built-in spec (a spec names its topics).
    Raises SpecError / SourceError / BagError before yielding a bag's first record."""
    spec = load_spec(source or "builtin:transition")
    if spec.kind == "transition":
        yield from iter_transitions(bags, topic=topic or spec.topic or None, reports=reports)
        return
    stream = SourceStream(spec, bags, horizon=horizon)
    counts: dict[str, int] = {}
    passed = [0]                        # bag reports handed on (bag i's report is the i-th)

    def emit(part) -> Iterator[TransitionRecord]:
        if reports is not None:         # the bags before this part's are done
            b = int(part.bag[0]) if len(part) else 0
            while passed[0] < min(b, len(stream.bag_reports)):
                reports.append(stream.bag_reports[passed[0]])
                passed[0] += 1
        yield from column_records(part, counts=counts)

    held = None
    for part in stream:
        if held is not None:
            yield from emit(held)
        held = part
    if check is not None:
        check.append(stream.report)
    if held is not None:
        yield from emit(held)
    if reports is not None:
        reports.extend(stream.bag_reports[passed[0]:])
