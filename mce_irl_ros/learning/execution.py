"""Acting in a task, without ROS: what the executor and demonstrator nodes do per message.

* :class:`ModelPolicy` (executor): the soft-optimal policy of a learned grid reward model on
  the task's estimated tabular MDP; a new model on the same grid reuses the T estimate.
* :class:`ExpertPolicy` (demonstrator): the soft-optimal policy of the task's TRUE reward on
  its grid (time-indexed), sampled through its CDF or taken greedily.
* :class:`AnswerCache`: the action given to each recent ``(episode_id, step)``, so that a
  re-sent observation gets the same answer (the lockstep contract).
* :class:`ReturnTally` (executor): which episodes it acted in, their END returns, the result.
* :func:`random_action`, :func:`stop_action` (what a deactivated executor sends),
  :func:`write_json`.
"""
from __future__ import annotations

import math
import time
from collections.abc import Hashable
from pathlib import Path
from typing import Any

import numpy as np

from mce_irl_ros.io.files import atomic_write_text, json_dumps
from mce_irl_ros.learning import pipeline as pl

__all__ = ["ModelPolicy", "ExpertPolicy", "AnswerCache", "ReturnTally", "random_action",
           "stop_action",
           "write_json", "EPISODES_KEPT", "START", "RESTART", "UNKNOWN_EPISODE", "DUPLICATE",
           "TRUNCATED", "COUNTED", "FINISHED", "IGNORED"]

#: Episodes remembered for the per-episode bookkeeping (bounded memory in long runs).
EPISODES_KEPT = 1024

# ReturnTally.on_event outcomes
START, RESTART, UNKNOWN_EPISODE, DUPLICATE = "start", "restart", "unknown_episode", "duplicate"
TRUNCATED, COUNTED, FINISHED, IGNORED = "truncated", "counted", "finished", "ignored"


def _trim(d: dict, kept: int) -> None:
    while len(d) > kept:
        del d[next(iter(d))]     # dicts keep insertion order: the oldest first


class ModelPolicy:
    """The executor's policy: :class:`~mce_irl_ros.learning.pipeline.GridPolicy` of the current
    reward model on ``task`` (T estimated with ``samples_per_pair`` / ``model_seed``)."""

    def __init__(self, task: Any, *, samples_per_pair: int, model_seed: int, greedy: bool,
                 rng: np.random.Generator):
        self.task = task
        self.samples_per_pair = int(samples_per_pair)
        self.model_seed = int(model_seed)
        self.greedy = bool(greedy)
        self.rng = rng
        self.problem: pl.Problem | None = None
        self.policy: pl.GridPolicy | None = None

    @property
    def model(self) -> Any:
        return self.policy.model if self.policy is not None else None

    def set_model(self, model: Any) -> str:
        """Plan for ``model`` (a ValueError if it does not fit the task); returns a log line."""
        t0 = time.perf_counter()
        prob = self.problem
        if prob is None or not prob.fits(model):  # else reuse the T estimate of the same grid
            prob = pl.problem_for_model(model, self.task, samples_per_pair=self.samples_per_pair,
                                        seed=self.model_seed)
        t1 = time.perf_counter()
        policy = pl.GridPolicy(model, prob, deterministic=self.greedy, seed=self.rng)
        self.problem, self.policy = prob, policy
        H = policy.policy.shape[0] if policy.policy.ndim == 3 else "inf"
        return (f"{model.n_states} cells, H={H}; T estimated in {t1 - t0:.2f} s, soft VI in "
                f"{time.perf_counter() - t1:.3f} s")

    def action(self, observation: np.ndarray, step: int) -> int:
        return self.policy.action(observation, step)


class ExpertPolicy:
    """The soft-optimal policy of ``reward_scale`` x the task's true reward on ``disc``
    (finite horizon ``horizon``; steps ``>= H`` use the last slice)."""

    def __init__(self, task: Any, disc: Any, *, horizon: int, samples_per_pair: int,
                 model_seed: int, reward_scale: float = 1.0):
        from mce_irl_ros.core import soft_value_iteration
        from mce_irl_ros.tasks.grid import estimate_transitions, true_reward_on_grid

        t0 = time.perf_counter()
        mdp = estimate_transitions(task, disc, samples_per_pair=samples_per_pair,
                                   seed=model_seed, horizon=horizon)
        t1 = time.perf_counter()
        reward = reward_scale * true_reward_on_grid(task, disc)
        res = soft_value_iteration(mdp, reward, store_q=False)
        t2 = time.perf_counter()
        pol = np.asarray(res.policy, dtype=np.float64)  # (H, S, A)
        self.disc = disc
        self.H = pol.shape[0]
        self.cdf = np.cumsum(pol, axis=2)
        self.cdf[..., -1] = 1.0  # guard against round-off: the last bin always catches u < 1
        self.argmax = np.argmax(pol, axis=2)
        self.start_value = float(np.dot(mdp.initial, res.V[0]))
        self.seconds = (t1 - t0, t2 - t1)

    def action(self, observation: np.ndarray, step: int, rng: np.random.Generator,
               greedy: bool) -> int:
        s = int(self.disc.index(observation[:self.disc.low.shape[0]]))
        t = step if step < self.H else self.H - 1
        if greedy:
            return int(self.argmax[t, s])
        return int(np.searchsorted(self.cdf[t, s], rng.random(), side="right"))


def random_action(rng: np.random.Generator, n_actions: int, action_dim: int) -> Any:
    """A uniform random action: an index in ``[0, n_actions)``, or (``n_actions`` 0: a task
    with continuous actions only) a command uniform in ``[-1, 1]^action_dim``."""
    if not n_actions:
        return rng.uniform(-1.0, 1.0, action_dim)
    return int(rng.integers(n_actions))


def stop_action(task: Any) -> Any:
    """The task's stop command: the index of its zero discrete velocity, or (none) a zero
    continuous command of ``action_dim`` values."""
    vel = getattr(task, "discrete_velocities", None)
    if vel is not None and len(vel):
        zero = np.flatnonzero(np.all(np.asarray(vel) == 0.0, axis=1))
        if zero.size:
            return int(zero[0])
    return np.zeros(int(task.action_dim))


class AnswerCache:
    """Actions of the last ``(episode_id, step)`` keys (cleared when ``max_size`` is passed)."""

    def __init__(self, max_size: int):
        self.max_size = int(max_size)
        self.entries: dict[Hashable, Any] = {}

    def get(self, key: tuple[int, int]) -> Any:
        return self.entries.get(key)

    def put(self, key: tuple[int, int], action: Any) -> None:
        if len(self.entries) >= self.max_size:
            self.entries.clear()
        self.entries[key] = action

    def forget_episode(self, episode_id: int) -> None:
        for k in [k for k in self.entries if k[0] == episode_id]:
            del self.entries[k]

    def clear(self) -> None:
        self.entries.clear()

    def __len__(self) -> int:
        return len(self.entries)


class ReturnTally:
    """The executor's episodes: those it acted in (with the reward model id each started
    with), whose END / TRUNCATED was used, and the END returns of the first ``num_episodes``
    (0 = no limit)."""

    def __init__(self, num_episodes: int, *, kept: int = EPISODES_KEPT):
        self.num_episodes = int(num_episodes)
        self.kept = int(kept)
        self.episodes_acted: dict[int, str] = {}     # episode id -> reward_model_id it started with
        self._counted: dict[int, None] = {}
        self.returns: list[float] = []
        self.episode_models: list[str] = []
        self.truncated = 0
        self.done = False

    def acted(self, episode_id: int, reward_model_id: str) -> None:
        if episode_id not in self.episodes_acted:
            self.episodes_acted[episode_id] = reward_model_id
            _trim(self.episodes_acted, self.kept)

    def on_event(self, event: int, episode_id: int, episode_return: float, *,
                 restarted: bool, start: int, truncated: int) -> str:
        """Account for an (accepted) episode event; returns what it was: :data:`START` /
        :data:`RESTART` (a restarted simulator reusing the id: counted afresh),
        :data:`UNKNOWN_EPISODE` / :data:`DUPLICATE` (to drop), :data:`TRUNCATED`,
        :data:`IGNORED` (after the result), :data:`COUNTED` or :data:`FINISHED` (the last
        one needed)."""
        if event == start:
            if restarted:
                self._counted.pop(episode_id, None)
                return RESTART
            return START
        if episode_id not in self.episodes_acted:
            return UNKNOWN_EPISODE
        if episode_id in self._counted:
            return DUPLICATE
        self._counted[episode_id] = None
        _trim(self._counted, self.kept)
        if event == truncated:
            self.truncated += 1
            return TRUNCATED
        if self.done:
            return IGNORED
        self.returns.append(float(episode_return))
        self.episode_models.append(self.episodes_acted[episode_id])
        if self.num_episodes and len(self.returns) >= self.num_episodes:
            self.done = True
            return FINISHED
        return COUNTED

    def result(self, model: Any, *, greedy: bool, actions_published: int) -> dict:
        r = np.asarray(self.returns, dtype=np.float64)
        finite = r[np.isfinite(r)]
        return {
            "episodes": int(r.size), "episode_returns": r.tolist(),
            "mean_return": float(finite.mean()) if finite.size else math.nan,
            "std_return": float(finite.std()) if finite.size else math.nan,
            "episodes_without_return": int(r.size - finite.size),
            "episodes_truncated": self.truncated,
            "reward_model_id": model.reward_model_id if model else "",
            "algorithm": model.algorithm if model else "",
            "episode_reward_model_ids": sorted(set(self.episode_models)),
            "policy": "greedy" if greedy else "soft",
            "actions_published": actions_published,
        }


def write_json(path: str | Path, obj: Any) -> Path:
    """``obj`` as indented, key-sorted JSON (NaN allowed), written atomically."""
    return atomic_write_text(path, json_dumps(obj, indent=2, sort_keys=True, allow_nan=True)
                             + "\n")
