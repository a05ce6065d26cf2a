"""What the dataset writers and readers share: the error type, the one pyarrow import, cutting
:class:`~mce_irl_ros.io.bag.TransitionColumns` into trajectories, building columns from a
dataset, and writing a dataset directory atomically (through :mod:`mce_irl_ros.io.files`).
"""
from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mce_irl_ros.io.bag import BagReadReport, TransitionColumns
from mce_irl_ros.io.bag.transitions import topic_column
from mce_irl_ros.io.files import atomic_path, fsync_dir

__all__ = ["DatasetError", "ExportReport", "arrow", "trajectories", "make_columns",
           "atomic_dir", "PYARROW_PIN"]

#: The requirements line the dataset formats need (parquet / Arrow IPC).
PYARROW_PIN = "pyarrow==26.0.1"


class DatasetError(ValueError):
    """A dataset cannot be written (bad input, target exists) or read (not a known layout)."""


@dataclass
class ExportReport:
    """What an export wrote: the directory, the format, episodes and frames, and notes."""

    path: str
    format: str
    episodes: int
    frames: int
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        text = f"{self.format}: {self.episodes} episodes, {self.frames} transitions -> {self.path}"
        return "\n".join([text, *(f"  note: {n}" for n in self.notes)])


def arrow() -> tuple[Any, Any, Any]:
    """``(pyarrow, pyarrow.parquet, pyarrow.ipc)``; DatasetError saying what to install if absent."""
    try:
        import pyarrow as pa
        import pyarrow.ipc as ipc
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover - pyarrow is a requirement
        raise DatasetError(f"dataset export / reading needs pyarrow ({PYARROW_PIN}): {exc}") from None
    return pa, pq, ipc


def trajectories(cols: TransitionColumns, *, split_gaps: bool = True) -> tuple[list[np.ndarray], int]:
    """Row indices of ``cols`` cut into trajectories, each in step order: one per (bag, episode_id),
    in order of first appearance, cut again after a done / truncated row that has rows after it
    and, with ``split_gaps``, wherever a step is missing or a row's next_state is not the next
    row's state (a dropped message). Returns ``(trajectories, cuts)``, cuts counting the
    extra cuts made inside an episode."""
    n = len(cols)
    if n == 0:
        return [], 0
    keys = np.stack([cols.bag.astype(np.int64), cols.episode_id.astype(np.int64)], axis=1)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    group = rank[inverse.reshape(-1)]
    order = np.lexsort((np.arange(n), cols.step, group))
    g, st = group[order], cols.step[order]
    new_group = g[1:] != g[:-1]
    cut = (cols.done[order][:-1] | cols.truncated[order][:-1]) & ~new_group
    if split_gaps:
        jump = st[1:] != st[:-1] + 1
        ns, s = cols.next_state[order][:-1], cols.state[order][1:]
        mismatch = ~np.all((ns == s) | (np.isnan(ns) & np.isnan(s)), axis=1)
        cut |= (jump | mismatch) & ~new_group
    bounds = np.flatnonzero(new_group | cut) + 1
    return np.split(order, bounds), int(cut.sum())


def make_columns(source: str, kind: str, *, state: np.ndarray, action: np.ndarray,
                 next_state: np.ndarray, episode_id: np.ndarray, step: np.ndarray,
                 reward: np.ndarray | None = None, done: np.ndarray | None = None,
                 truncated: np.ndarray | None = None, stamp_ns: np.ndarray | None = None,
                 messages: int | None = None, notes: list[str] | None = None) -> TransitionColumns:
    """:class:`TransitionColumns` for transitions read from a dataset directory ``source`` (one
    "bag" index 0, topic ``kind``); reward NaN, done / truncated False and stamps 0 when absent."""
    n = int(np.asarray(step).shape[0])

    def col(v: np.ndarray | None, dtype: Any, fill: Any) -> np.ndarray:
        return np.full(n, fill, dtype=dtype) if v is None else np.asarray(v, dtype=dtype).reshape(n)

    stamp = col(stamp_ns, np.int64, 0)
    report = BagReadReport(source, [kind], messages=n if messages is None else messages, kept=n,
                           dropped=(0 if messages is None else messages - n),
                           notes=list(notes or []))
    return TransitionColumns(
        state=np.asarray(state, dtype=np.float64).reshape(n, -1),
        action=np.asarray(action, dtype=np.float64).reshape(n, -1),
        next_state=np.asarray(next_state, dtype=np.float64).reshape(n, -1),
        episode_id=col(episode_id, np.int64, 0), step=col(step, np.int64, 0),
        reward=col(reward, np.float64, np.nan), done=col(done, bool, False),
        truncated=col(truncated, bool, False), stamp_ns=stamp, log_time_ns=stamp.copy(),
        bag=np.zeros(n, dtype=np.int64), topic=topic_column(n, kind),
        bags=[source], reports=[report])


def _fsync_tree(root: Path) -> None:
    for d, _, files in os.walk(root):
        for f in files:
            fd = os.open(os.path.join(d, f), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(d)


@contextmanager
def atomic_dir(out: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Yields a fresh temporary directory beside ``out``; when the block succeeds its files are
    fsynced and it is renamed to ``out`` (through :func:`mce_irl_ros.io.files.atomic_path`), on
    error it is removed. An existing ``out`` is refused unless ``overwrite``, then it is moved
    aside just before the rename and deleted after it."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise DatasetError(f"{out} exists (overwrite it with overwrite=True / --overwrite)")
    old: Path | None = None
    with atomic_path(out) as tmp:
        tmp.mkdir()
        try:
            yield tmp
            _fsync_tree(tmp)
            if out.exists():
                old = out.parent / f".{out.name}.{secrets.token_hex(8)}.old"
                os.replace(out, old)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
