"""gymnasium wrapper of the point-mass RiskyPath task (discrete and continuous actions).

Episodes have the task's fixed length: ``terminated`` is always ``False`` (falling
into the pit traps the mass but does not end the episode) and ``truncated``
becomes ``True`` exactly at the horizon.  Nothing is registered with gymnasium at
import time; call :func:`register_envs` to get the ids

* ``mce_irl_ros/PointMassRisky-v0``            (``Discrete(9)``: stay + 8 compass moves)
* ``mce_irl_ros/PointMassRiskyContinuous-v0``  (``Box([-1, 1]^2)`` velocity command)
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mce_irl_ros.tasks.point_mass import PointMassRiskyTask, default_task

__all__ = ["PointMassRiskyEnv", "register_envs", "ENV_IDS"]

ENV_IDS = {
    "discrete": "mce_irl_ros/PointMassRisky-v0",
    "continuous": "mce_irl_ros/PointMassRiskyContinuous-v0",
}


class PointMassRiskyEnv(gym.Env):
    """``gymnasium.Env`` over :class:`~mce_irl_ros.tasks.point_mass.PointMassRiskyTask`.

    Observation: ``(x, y, vx, vy)`` as float32.  Reward: the task's true reward
    ``r(s_t)``.  ``info`` carries the task's step info (``in_pit``, ``pushed``, ...).
    The task's noise Generator is the env's ``np_random`` (seeded by ``reset(seed=...)``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, continuous: bool = False, task: PointMassRiskyTask | None = None,
                 render_mode: str | None = None, **task_kwargs):
        if task is not None and task_kwargs:
            raise ValueError("pass either a task or task keyword arguments, not both")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.task = task if task is not None else default_task(**task_kwargs)
        self.continuous = bool(continuous)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.task.control_dt)))
        if self.continuous:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(self.task.action_dim,),
                                           dtype=np.float32)
        else:
            self.action_space = spaces.Discrete(self.task.n_actions)
        lo, hi = self.task.observation_bounds()
        self.observation_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32),
                                            dtype=np.float32)

    @property
    def episode_length(self) -> int:
        return self.task.episode_length

    def _obs(self, obs) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.task.rng = self.np_random
        obs = self.task.reset()
        return self._obs(obs), {"t": 0, "in_pit": False}

    def step(self, action):
        if self.continuous:
            a = np.asarray(action, dtype=np.float64).reshape(self.task.action_dim)
        else:
            a = int(np.asarray(action).item())
        obs, reward, info = self.task.step(a)
        truncated = self.task.done
        return self._obs(obs), float(reward), False, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self.task.render()
        return None


def register_envs() -> dict:
    """Register both ids with gymnasium (idempotent); returns ``ENV_IDS``."""
    for kind, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="mce_irl_ros.tasks.gym_env:PointMassRiskyEnv",
                         kwargs={"continuous": kind == "continuous"})
    return dict(ENV_IDS)
