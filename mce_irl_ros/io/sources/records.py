"""A source as :class:`~mce_irl_ros.io.bag.TransitionRecord` s: what the learner's bag
reading (``learning.bag_dataset.read_bags``) iterates, so a spec changes nothing downstream.

``iter_source("builtin:transition" | "", bags, topic=..., reports=...)`` *is*
:func:`mce_irl_ros.io.bag.iter_transitions`. Any other spec is read by
:func:`~mce_irl_ros.io.sources.reader.read_source`; each row becomes a record whose ``msg``
has the Transition's attribute names (``header.stamp.sec`` / ``nanosec``, ``episode_id``,
``step``, ``state`` / ``action`` / ``next_state`` float64 arrays, ``reward`` NaN, ``done``,
``truncated``), so ``ros.conversions.transition_from_msg`` validates it unchanged.
"""
from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from types import SimpleNamespace

from mce_irl_ros.io.bag import BagReadReport, TransitionRecord, iter_transitions
from mce_irl_ros.io.sources.reader import read_source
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
    or ``""`` for the project's own bags, a mapping or a SourceSpec) makes them.

    ``reports`` gets one BagReadReport per bag (as iter_transitions); ``check`` (a list) gets
    the :class:`SourceReport` before the first record (not for the built-in spec, whose
    reading stays iter_transitions' streaming); ``topic`` only applies to the built-in spec
    (a spec names its topics). Raises SpecError / SourceError / BagError before yielding."""
    spec = load_spec(source or "builtin:transition")
    if spec.kind == "transition":
        yield from iter_transitions(bags, topic=topic or spec.topic or None, reports=reports)
        return
    res = read_source(spec, bags, horizon=horizon)
    cols = res.columns
    if check is not None:
        check.append(res.report)
    counts: dict[int, int] = {}
    pending = list(cols.reports)
    last_bag = -1
    for i in range(len(cols)):
        b = int(cols.bag[i])
        if b != last_bag and reports is not None:
            while pending and pending[0].bag != cols.bags[b]:
                reports.append(pending.pop(0))      # bags before this one are done
        last_bag = b
        t = int(cols.stamp_ns[i])
        msg = SimpleNamespace(
            header=SimpleNamespace(stamp=SimpleNamespace(sec=t // 1_000_000_000,
                                                         nanosec=t % 1_000_000_000),
                                   frame_id=""),
            episode_id=int(cols.episode_id[i]), step=int(cols.step[i]),
            state=cols.state[i], action=cols.action[i], next_state=cols.next_state[i],
            reward=float(cols.reward[i]), done=bool(cols.done[i]),
            truncated=bool(cols.truncated[i]))
        k = counts[b] = counts.get(b, 0) + 1
        yield TransitionRecord(cols.bags[b], spec.name, k, t, msg)
    if reports is not None:
        reports.extend(pending)
