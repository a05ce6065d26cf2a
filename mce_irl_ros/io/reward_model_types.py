"""The learned tabular reward on a position grid, :class:`RewardModel`, and the one reward-model id
format (:func:`new_reward_model_id`, :func:`stamped_reward_model_id`).

A plain data type (numpy + the grid of :mod:`mce_irl_ros.tasks.grid`): it lives in io so that
the file formats (:mod:`mce_irl_ros.io.reward_model`) and the learning layer
(:mod:`mce_irl_ros.learning.pipeline`, which re-exports it) share it without io importing
learning.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np

from mce_irl_ros.tasks.grid import GridDiscretiser

__all__ = ["RewardModel", "new_reward_model_id", "stamped_reward_model_id"]


@dataclass
class RewardModel:
    """A learned tabular reward on a uniform position grid.

    ``reward`` is ``(S,)`` (``r(s)``) or ``(S, A)`` (``r(s, a)``) with ``S = prod(grid_bins)``
    in the flat cell order of :class:`~mce_irl_ros.tasks.grid.GridDiscretiser`
    (``s = iy * nx + ix``). ``horizon`` 0 means infinite horizon. ``metadata`` is any
    JSON-serialisable dict (hyperparameters, training statistics).
    """

    reward: np.ndarray
    grid_low: np.ndarray
    grid_high: np.ndarray
    grid_bins: tuple[int, ...]
    num_actions: int
    discount: float
    horizon: int
    task: str
    algorithm: str
    reward_model_id: str = ""
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.reward = np.array(self.reward, dtype=np.float64)
        self.grid_low = np.array(self.grid_low, dtype=np.float64).reshape(-1)
        self.grid_high = np.array(self.grid_high, dtype=np.float64).reshape(-1)
        bins = np.asarray(self.grid_bins).reshape(-1)
        if bins.size == 0 or not np.all(np.isfinite(bins.astype(float))) or np.any(bins < 1) \
                or np.any(bins != np.round(bins)):
            raise ValueError(f"grid_bins must be positive integers, got {self.grid_bins!r}")
        self.grid_bins = tuple(int(b) for b in bins)
        if not (self.grid_low.shape == self.grid_high.shape == (len(self.grid_bins),)):
            raise ValueError(f"grid_low {self.grid_low.shape}, grid_high {self.grid_high.shape} and "
                             f"grid_bins ({len(self.grid_bins)},) must have the same length")
        if not (np.all(np.isfinite(self.grid_low)) and np.all(np.isfinite(self.grid_high))
                and np.all(self.grid_high > self.grid_low)):
            raise ValueError(f"need finite grid_low < grid_high, got {self.grid_low} / {self.grid_high}")
        if isinstance(self.num_actions, bool) or int(self.num_actions) != self.num_actions \
                or self.num_actions < 1:
            raise ValueError(f"num_actions must be a positive int, got {self.num_actions!r}")
        self.num_actions = int(self.num_actions)
        S, A = self.n_states, self.num_actions
        if self.reward.shape not in ((S,), (S, A)):
            raise ValueError(f"reward has shape {self.reward.shape}; expected ({S},) or ({S}, {A}) "
                             f"for grid_bins {list(self.grid_bins)} and {A} actions")
        if not np.all(np.isfinite(self.reward)):
            raise ValueError("reward contains NaN or inf")
        self.discount = float(self.discount)
        if not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"discount must be in [0, 1], got {self.discount}")
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 0:
            raise ValueError(f"horizon must be a non-negative int (0 = infinite), got {self.horizon!r}")
        self.horizon = int(self.horizon)
        if self.horizon == 0 and self.discount >= 1.0:
            raise ValueError("an infinite-horizon (horizon=0) model needs discount < 1")
        self.task, self.algorithm = str(self.task), str(self.algorithm)
        self.reward_model_id = str(self.reward_model_id)
        self.metadata = dict(self.metadata or {})
        if not self.reward_model_id:
            self.reward_model_id = new_reward_model_id(self)

    @property
    def n_states(self) -> int:
        return int(np.prod(self.grid_bins))

    @property
    def state_only(self) -> bool:
        return self.reward.ndim == 1

    def reward_sa(self) -> np.ndarray:
        """``(S, A)`` reward (a state reward broadcast over actions)."""
        if self.state_only:
            return np.broadcast_to(self.reward[:, None], (self.n_states, self.num_actions))
        return self.reward

    def discretiser(self) -> GridDiscretiser:
        if len(self.grid_bins) != 2:
            raise ValueError(f"the point-mass grid is 2-D; this model has a {len(self.grid_bins)}-D grid")
        return GridDiscretiser(self.grid_low, self.grid_high, self.grid_bins)

    def cells(self, states) -> np.ndarray:
        """Cell indices of states ``(..., d >= 2)`` (the position is ``state[..., :2]``)."""
        p = np.asarray(states, dtype=np.float64)
        return self.discretiser().index(p[..., :2])

    def reward_at(self, states, actions=None) -> np.ndarray:
        """Learned reward at states ``(N, d)`` (and action indices ``(N,)`` for r(s, a))."""
        s = self.cells(np.atleast_2d(states))
        if self.state_only:
            return self.reward[s]
        if actions is None:
            raise ValueError("this reward depends on the action: pass action indices")
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        if a.shape != s.shape or a.min(initial=0) < 0 or a.max(initial=0) >= self.num_actions:
            raise ValueError(f"need {s.size} action indices in [0, {self.num_actions})")
        return self.reward[s, a]

    def grid_spec(self) -> dict:
        return {"low": self.grid_low.tolist(), "high": self.grid_high.tolist(),
                "bins": list(self.grid_bins)}

    def same_layout(self, other: RewardModel) -> bool:
        return (self.grid_bins == other.grid_bins and self.num_actions == other.num_actions
                and np.array_equal(self.grid_low, other.grid_low)
                and np.array_equal(self.grid_high, other.grid_high))


def new_reward_model_id(model: RewardModel) -> str:
    """``<algorithm>-<UTC time>-<8 hex of a hash of the reward and grid>``."""
    h = hashlib.sha256()
    for arr in (model.reward, model.grid_low, model.grid_high, np.asarray(model.grid_bins)):
        h.update(np.ascontiguousarray(arr).tobytes())
    return stamped_reward_model_id(model.algorithm, h)


def stamped_reward_model_id(algorithm: str, digest) -> str:
    """``<algorithm>-<UTC time>-<first 8 hex of digest>`` (``digest``: a hashlib object of
    what the model is; the one id format of grid models and reward nets)."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return f"{algorithm or 'reward'}-{stamp}-{digest.hexdigest()[:8]}"
