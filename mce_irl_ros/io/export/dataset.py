"""Dataset directories as a demonstration source: recognise one (:func:`dataset_format`), read
it into :class:`~mce_irl_ros.io.bag.TransitionColumns` (:func:`read_dataset`), write one
(:func:`write_dataset`), and read a mix of bags and dataset directories
(:func:`read_demonstrations`, what the learner and ``export_demos`` use).
"""
from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from mce_irl_ros.io.bag import BagReadReport, TransitionColumns, TransitionRecord, read_transitions
from mce_irl_ros.io.bag.transitions import column_records
from mce_irl_ros.io.export.common import DatasetError, ExportReport
from mce_irl_ros.io.export.imitation import is_imitation_dir, read_imitation, write_imitation
from mce_irl_ros.io.export.lerobot import is_lerobot_dir, read_lerobot, write_lerobot

__all__ = ["FORMATS", "dataset_format", "is_dataset_dir", "read_dataset", "write_dataset",
           "read_demonstrations", "concat_columns", "iter_dataset_records"]

#: The dataset formats written and read here.
FORMATS = ("imitation", "lerobot")


def dataset_format(path: str | os.PathLike) -> str | None:
    """"imitation" / "lerobot" for a dataset directory of that layout, None for anything else
    (a bag, a missing path)."""
    if is_lerobot_dir(path):
        return "lerobot"
    if is_imitation_dir(path):
        return "imitation"
    return None


def is_dataset_dir(path: str | os.PathLike) -> bool:
    return dataset_format(path) is not None


def read_dataset(path: str | os.PathLike, *, format: str | None = None,
                 **options: Any) -> TransitionColumns:
    """The transitions of a dataset directory (``format`` None: recognised from its layout);
    ``options`` go to the format's reader (LeRobot: ``state_key``, ``action_key``)."""
    fmt = format or dataset_format(path)
    if fmt == "lerobot":
        return read_lerobot(path, **options)
    if fmt == "imitation":
        return read_imitation(path, **options)
    raise DatasetError(f"{os.fspath(path)}: not a dataset directory of a known format "
                       f"({', '.join(FORMATS)})" if fmt is None else f"unknown format {fmt!r}")


def write_dataset(cols: TransitionColumns, out: str | os.PathLike, format: str,
                  **options: Any) -> ExportReport:
    """Write ``cols`` as a ``format`` dataset directory (options: see write_imitation /
    write_lerobot)."""
    if format == "imitation":
        return write_imitation(cols, out, **options)
    if format == "lerobot":
        return write_lerobot(cols, out, **options)
    raise DatasetError(f"unknown format {format!r} (one of {', '.join(FORMATS)})")


def concat_columns(parts: Sequence[TransitionColumns]) -> TransitionColumns:
    """Several TransitionColumns as one (bag indices renumbered, reports kept in order);
    BagError-like DatasetError when state or action widths differ."""
    if len(parts) == 1:
        return parts[0]
    widths = {(c.state.shape[1], c.action.shape[1]) for c in parts if len(c)}
    if len(widths) > 1:
        raise DatasetError(f"sources of different state/action widths {sorted(widths)}")
    offset, bags = 0, []
    bag_cols = []
    for c in parts:
        bag_cols.append(c.bag + offset)
        bags.extend(c.bags)
        offset += len(c.bags)
    cat = {k: np.concatenate([getattr(c, k) for c in parts])
           for k in ("state", "action", "next_state", "episode_id", "step", "reward", "done",
                     "truncated", "stamp_ns", "log_time_ns", "topic")}
    return TransitionColumns(**cat, bag=np.concatenate(bag_cols), bags=bags,
                             reports=[r for c in parts for r in c.reports])


def read_demonstrations(paths: str | os.PathLike | Sequence[str | os.PathLike], *,
                        topic: str | None = None, finite: bool = False) -> TransitionColumns:
    """Transitions of ``paths`` in order: each a dataset directory (read_dataset) or a bag
    (io.bag.read_transitions with ``topic`` / ``finite``), concatenated."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    parts: list[TransitionColumns] = []
    bags: list[str | os.PathLike] = []

    def flush() -> None:
        if bags:
            parts.append(read_transitions(list(bags), topic=topic, finite=finite))
            bags.clear()

    for p in paths:
        if is_dataset_dir(p):
            flush()
            cols = read_dataset(p)
            if finite and len(cols):
                ok = (np.isfinite(cols.state).all(1) & np.isfinite(cols.action).all(1)
                      & np.isfinite(cols.next_state).all(1))
                cols = _take(cols, ok)
            parts.append(cols)
        else:
            bags.append(p)
    flush()
    if not parts:
        raise DatasetError("no demonstration sources given")
    return concat_columns(parts)


def _take(cols: TransitionColumns, keep: np.ndarray) -> TransitionColumns:
    if keep.all():
        return cols
    for r in cols.reports:
        r.dropped += int((~keep).sum())
        r.kept -= int((~keep).sum())
    cat = {k: getattr(cols, k)[keep] for k in ("state", "action", "next_state", "episode_id",
                                                "step", "reward", "done", "truncated",
                                                "stamp_ns", "log_time_ns", "bag", "topic")}
    return TransitionColumns(**cat, bags=cols.bags, reports=cols.reports)


def iter_dataset_records(path: str | os.PathLike, *, reports: list[BagReadReport] | None = None,
                         **options: Any) -> Iterator[TransitionRecord]:
    """A dataset directory's transitions as the records :func:`mce_irl_ros.io.bag.iter_transitions`
    yields for a bag (:func:`mce_irl_ros.io.bag.column_records`, the one place such records
    are made), so code that decodes bag records (the learner's ``read_bags``) takes a dataset
    unchanged; ``reports`` gets the dataset's BagReadReport once every record is out."""
    cols = read_dataset(path, **options)
    yield from column_records(cols, bag=os.fspath(path))
    if reports is not None:
        reports.extend(cols.reports)
