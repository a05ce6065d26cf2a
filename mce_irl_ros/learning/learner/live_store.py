"""Transitions held by the learner: a column store keyed by episode, and the bounded live
store with its episode bookkeeping and checkpoint columns (no rclpy).

:class:`TransitionStore` keeps well-formed transitions as columns; an episode is keyed by
``(source, topic, episode_id)`` and numbered in order of arrival, so the bags' episodes and the
live ones never collide.  :class:`LiveStore` is the live ``transition`` topic's store: it counts
an episode complete once it has every step ``0 .. H-1``, forgets the oldest whole episodes past
``max_live_transitions`` (a sliding window), and converts to / from the checkpoint columns
(:data:`~mce_irl_ros.io.reward_model.CHECKPOINT_COLUMNS`).  :func:`concat_arrays` joins the
bags' arrays and the live ones for a learn.

A transition is anything with the attributes of ``ros.conversions.TransitionData``
(``episode_id``, ``step``, ``state``, ``action``, ``next_state``, ``stamp_ns``).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from mce_irl_ros.io.reward_model import empty_live_columns

__all__ = ["TransitionStore", "LiveStore", "StoredTransition", "concat_arrays"]


class StoredTransition(NamedTuple):
    """A transition read back from a checkpoint (the fields of ``TransitionData``)."""

    episode_id: int
    step: int
    state: np.ndarray
    action: Any
    next_state: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    stamp_ns: int


class TransitionStore:
    """Columns of well-formed transitions; episodes are keyed by (source, topic, episode_id)."""

    def __init__(self, state_dim: int = 4):
        self.state_dim = int(state_dim)
        self.keys: dict[tuple[str, str, int], int] = {}
        self._next_key = 0
        self.cols: dict[str, list] = {k: [] for k in ("state", "action", "next_state", "key",
                                                      "step", "episode_id", "stamp_ns",
                                                      "raw_action")}

    def add(self, source: str, topic: str, td, action_index: int) -> int:
        ek = (source, topic, td.episode_id)
        key = self.keys.get(ek)
        if key is None:   # numbered in order of arrival, never reused (drop_oldest)
            key = self.keys[ek] = self._next_key
            self._next_key += 1
        for k, v in (("state", td.state), ("action", action_index), ("next_state", td.next_state),
                     ("key", key), ("step", td.step), ("episode_id", td.episode_id),
                     ("stamp_ns", td.stamp_ns), ("raw_action", td.action)):
            self.cols[k].append(v)
        return key

    def drop_oldest(self, keep: int) -> tuple[list, int]:
        """Forget whole episodes, oldest first, until at most ``keep`` transitions remain;
        returns (the dropped episode keys, transitions dropped)."""
        n = len(self)
        if n <= keep:
            return [], 0
        counts: dict[int, int] = {}
        for k in self.cols["key"]:
            counts[k] = counts.get(k, 0) + 1
        dropped, left = set(), n
        for k in sorted(counts):                 # keys are numbered in order of arrival
            if left <= keep:
                break
            dropped.add(k)
            left -= counts[k]
        mask = [k not in dropped for k in self.cols["key"]]
        for name, col in self.cols.items():
            self.cols[name] = [v for v, m in zip(col, mask) if m]
        self.keys = {ek: k for ek, k in self.keys.items() if k not in dropped}
        return sorted(dropped), n - left

    def columns(self) -> dict:
        """The checkpoint columns (io.reward_model.CHECKPOINT_COLUMNS)."""
        n = len(self)
        if not n:
            return empty_live_columns(self.state_dim)
        return {
            "state": np.asarray(self.cols["state"], dtype=np.float64).reshape(n, -1),
            "next_state": np.asarray(self.cols["next_state"], dtype=np.float64).reshape(n, -1),
            "action": np.asarray(self.cols["action"], dtype=np.int64),
            "episode_id": np.asarray(self.cols["episode_id"], dtype=np.uint64),
            "step": np.asarray(self.cols["step"], dtype=np.int64),
            "stamp_ns": np.asarray(self.cols["stamp_ns"], dtype=np.int64),
        }

    def __len__(self) -> int:
        return len(self.cols["step"])

    def arrays(self) -> dict:
        """The learning arrays: ``episode_id`` is the store's episode key."""
        n = len(self)
        return {
            "state": np.asarray(self.cols["state"], dtype=np.float64).reshape(n, -1),
            "action": np.asarray(self.cols["action"], dtype=np.int64),
            "next_state": np.asarray(self.cols["next_state"], dtype=np.float64).reshape(n, -1),
            "episode_id": np.asarray(self.cols["key"], dtype=np.int64),
            "step": np.asarray(self.cols["step"], dtype=np.int64),
            "raw_action": list(self.cols["raw_action"]),   # as recorded (continuous commands)
        }


def concat_arrays(a: dict, b: dict) -> dict:
    """Transition arrays ``a`` then ``b`` (``b``'s episode keys shifted past ``a``'s)."""
    if not a or not len(a["step"]):
        return b
    if not b or not len(b["step"]):
        return a
    off = int(a["episode_id"].max()) + 1
    out = {k: (a[k] + b[k]) if isinstance(a[k], list) else np.concatenate([a[k], b[k]])
           for k in a if k in b}
    out["episode_id"] = np.concatenate([a["episode_id"], b["episode_id"] + off])
    return out


class LiveStore:
    """The live transitions: a :class:`TransitionStore` plus which steps each episode has,
    the complete-episode count and the sliding window of ``max_live`` transitions (0 = no
    limit)."""

    def __init__(self, horizon: int, max_live: int = 0, state_dim: int = 4):
        self.horizon = int(horizon)
        self.max_live = int(max_live)
        self.store = TransitionStore(state_dim)
        self.steps: dict[int, set] = {}
        self.complete = 0                 # complete live episodes seen (not forgotten ones)
        self.dropped = 0                  # live transitions forgotten (max_live)
        self.dropped_episodes = 0
        self.complete_at_last_learn = 0

    def __len__(self) -> int:
        return len(self.store)

    def add(self, td, action_index: int) -> int:
        """Store one live transition and count its episode complete once it has every step."""
        key = self.store.add("live", "transition", td, action_index)
        steps = self.steps.setdefault(key, set())
        if td.step < self.horizon and td.step not in steps:
            steps.add(td.step)
            if len(steps) == self.horizon:
                self.complete += 1
        return key

    def next_episode_id(self) -> int:
        """An episode id above every live one held (0 when none): where a source spec's live
        episodes start counting, so resumed episodes and new ones never share an id."""
        ids = self.store.cols["episode_id"]
        return int(max(ids)) + 1 if ids else 0

    def over_cap(self) -> bool:
        return bool(self.max_live) and len(self.store) > self.max_live

    def slide(self) -> bool:
        """Bound the store: forget the oldest episodes down to 90 % of the cap (so the O(n)
        rebuild runs once per 10 % of the cap, not per transition).  True the first time
        anything is forgotten."""
        keys, n = self.store.drop_oldest(int(self.max_live * 0.9))
        for k in keys:
            self.steps.pop(k, None)
        first = self.dropped == 0
        self.dropped += n
        self.dropped_episodes += len(keys)
        return first

    def due(self, every: int) -> bool:
        """Whether ``every`` more episodes are complete since the last learn."""
        return self.complete - self.complete_at_last_learn >= every

    def mark_learned(self) -> None:
        self.complete_at_last_learn = self.complete

    def arrays(self) -> dict:
        return self.store.arrays() if len(self.store) else {}

    def columns(self) -> dict:
        return self.store.columns()

    def counters(self) -> dict:
        return {"complete_live": self.complete,
                "complete_at_last_learn": self.complete_at_last_learn}

    def restore(self, cols: dict, counters: dict,
                accept: Callable[[int, int, int], Any] | None = None) -> int:
        """Refill from checkpoint columns (``accept(episode_id, step, stamp_ns)`` sees each
        transition first, e.g. the order guard; its ValueError is ignored); then the window
        and the counters.  Returns the transitions read."""
        n = int(cols["step"].shape[0])
        for i in range(n):
            td = StoredTransition(int(cols["episode_id"][i]), int(cols["step"][i]),
                                  cols["state"][i], None, cols["next_state"][i], math.nan,
                                  False, False, int(cols["stamp_ns"][i]))
            if accept is not None:
                try:
                    accept(td.episode_id, td.step, td.stamp_ns)
                except ValueError:
                    pass
            self.add(td, int(cols["action"][i]))
        if self.over_cap():
            self.slide()
        self.complete_at_last_learn = min(int(counters.get("complete_at_last_learn", 0) or 0),
                                          self.complete)
        return n
