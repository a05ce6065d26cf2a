"""A gymnasium environment behind the simulator node's task interface.

The simulator node steps a *task*: ``reset(seed) -> obs``, ``step(action) -> (obs, reward,
info)``, ``observation``, ``joint_state()``, ``episode_length``, ``control_dt``, ``n_actions``
and ``action_dim``.  :class:`~mce_irl_ros.tasks.point_mass.PointMassRiskyTask` is one;
:class:`GymTask` makes any gymnasium env with a ``Box`` action space another, so that
``simulator --ros-args -p task:=seals/Hopper-v1`` publishes Hopper's observations, takes its
actions from the ``action`` topic and feeds the recorder exactly as for the point mass.

Contract on the wire: an action is ``action_dim`` floats in ``[-1, 1]`` (the env's box,
normalised: ``low + (a + 1) (high - low) / 2``; the identity for the seals MuJoCo envs, whose
boxes are ``[-1, 1]``), and the Transition carries that normalised action.  Episodes have the
fixed length ``episode_length`` (the primer's advice, section 2.1): use the fixed-horizon
``seals/*`` variants.  An env that terminates early anyway is held in its terminal state
(reward 0, the observation repeated, ``info["absorbing"]``) until the horizon, as seals'
``AbsorbAfterDone`` does, and ``absorbed_steps`` counts those steps.

:class:`GymTaskEnv` is the same task as a gymnasium env again -- the normalised ``[-1, 1]``
actions, the fixed length, the absorbed termination -- for the learner's generator: what it
practises in is exactly what the simulator recorded the demonstrations in.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from mce_irl_ros.tasks import registry
from mce_irl_ros.tasks.definition import JointStateData

__all__ = ["GymTask", "GymTaskEnv", "GymTaskError", "is_gym_task"]

# MuJoCo joint types with one degree of freedom (mjJNT_SLIDE, mjJNT_HINGE).
_ONE_DOF_JOINTS = (2, 3)


class GymTaskError(ValueError):
    """The env cannot be made, or is not one the simulator can step (named in the message)."""


def is_gym_task(name: str) -> bool:
    """True for a gymnasium env id (``seals/Hopper-v1``, ``Pendulum-v1``), False for a
    built-in task (any of its names: the ``task`` parameter's, the one its bags carry) or
    ``''``; :func:`mce_irl_ros.tasks.registry.is_gym_task`."""
    return registry.is_gym_task(name)


class GymTask:
    """``gymnasium.make(env_id)`` stepped one control step at a time by the simulator node."""

    n_actions = 0   # no discrete actions: every action is a continuous vector
    action_names: tuple[str, ...] = ()

    def __init__(self, env_id: str, episode_length: int = 0):
        if env_id.startswith("seals/"):
            try:
                import seals  # noqa: F401  (registers the seals/* ids)
            except ImportError as exc:
                raise GymTaskError(f"task {env_id!r} needs the seals package: {exc}") from None
        try:
            self.env = gym.make(env_id)
        except Exception as exc:  # gymnasium raises several types (NameNotFound, Error, ...)
            raise GymTaskError(f"task {env_id!r}: gymnasium.make failed: "
                               f"{type(exc).__name__}: {exc}") from None
        self.env_id = env_id
        self.name = env_id          # the bag's task (recorder custom_data), as a built-in task's
        act, obs = self.env.action_space, self.env.observation_space
        if not isinstance(act, gym.spaces.Box) or len(act.shape) != 1:
            raise GymTaskError(f"task {env_id!r}: the simulator needs a 1-D Box action space, "
                               f"the env has {act}")
        if not isinstance(obs, gym.spaces.Box) or len(obs.shape) != 1:
            raise GymTaskError(f"task {env_id!r}: the simulator needs a 1-D Box observation "
                               f"space, the env has {obs}")
        if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
            raise GymTaskError(f"task {env_id!r}: the action space {act} is unbounded")
        self.action_dim = int(act.shape[0])
        if not 2 <= self.action_dim <= 16:
            raise GymTaskError(f"task {env_id!r}: {self.action_dim} action dimensions; the "
                               "Action message carries 2 to 16 continuous values (a length-1 "
                               "action is a discrete index)")
        self.obs_dim = int(obs.shape[0])
        self.action_low = np.asarray(act.low, dtype=np.float64)
        self.action_high = np.asarray(act.high, dtype=np.float64)
        self._unit_box = bool(np.all(self.action_low == -1.0) and np.all(self.action_high == 1.0))
        spec_len = getattr(self.env.spec, "max_episode_steps", None)
        if episode_length:
            if int(episode_length) != episode_length or episode_length < 1:
                raise GymTaskError(f"episode_length must be a positive int, got {episode_length!r}")
            self.episode_length = int(episode_length)
        elif spec_len:
            self.episode_length = int(spec_len)
        else:
            raise GymTaskError(f"task {env_id!r} has no max_episode_steps: set episode_length")
        self.control_dt = float(getattr(self.env.unwrapped, "dt", 0.05))
        self.model_path = env_id
        self.t = 0
        self.absorbed_steps = 0
        self._absorbing = False
        self._obs = np.zeros(self.obs_dim)
        self._joints = self._joint_table()

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | None = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=None if seed is None else int(seed))
        self._obs = np.asarray(obs, dtype=np.float64)
        self.t = 0
        self._absorbing = False
        return self._obs.copy()

    @property
    def observation(self) -> np.ndarray:
        return self._obs.copy()

    @property
    def done(self) -> bool:
        return self.t >= self.episode_length

    def env_action(self, action) -> np.ndarray:
        """The env's action for a normalised one in ``[-1, 1]^action_dim`` (clipped there)."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if a.shape[0] != self.action_dim:
            raise ValueError(f"action of length {a.shape[0]}, task {self.env_id!r} takes "
                             f"{self.action_dim}")
        if self._unit_box:   # the seals MuJoCo envs: exactly the action sent, no round-off
            return a
        return self.action_low + (a + 1.0) * 0.5 * (self.action_high - self.action_low)

    def step(self, action):
        """One control step; returns ``(obs, reward, info)`` (reward r(s, a, s') of the env)."""
        if self.done:
            raise RuntimeError(f"episode is over after {self.episode_length} steps; call reset()")
        a = self.env_action(action)
        self.t += 1
        if self._absorbing:
            self.absorbed_steps += 1
            return self._obs.copy(), 0.0, {"t": self.t, "absorbing": True}
        obs, reward, terminated, _truncated, info = self.env.step(a.astype(self.env.action_space.dtype))
        self._obs = np.asarray(obs, dtype=np.float64)
        if terminated:
            self._absorbing = True
        return self._obs.copy(), float(reward), dict(info, t=self.t, absorbing=False,
                                                     terminated=bool(terminated))

    # ------------------------------------------------------------------ joint states
    def _joint_table(self):
        """(names, qpos address, dof address) of the one-dof joints of a MuJoCo env, else ()."""
        model = getattr(self.env.unwrapped, "model", None)
        if model is None or not hasattr(model, "jnt_type"):
            return ()
        import mujoco

        rows = []
        for j in range(model.njnt):
            if int(model.jnt_type[j]) in _ONE_DOF_JOINTS:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
                rows.append((name, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])))
        return tuple(rows)

    def joint_state(self) -> JointStateData:
        """Positions and velocities of the env's one-dof MuJoCo joints (sensor_msgs/JointState;
        efforts: the actuator forces on them). Empty for an env without a MuJoCo model."""
        if not self._joints:
            z = np.zeros(0)
            return JointStateData((), z, z, z)
        d = self.env.unwrapped.data
        qpos = np.array([d.qpos[q] for _, q, _ in self._joints])
        qvel = np.array([d.qvel[v] for _, _, v in self._joints])
        effort = np.array([d.qfrc_actuator[v] for _, _, v in self._joints])
        return JointStateData(tuple(n for n, _, _ in self._joints), qpos, qvel, effort)

    def close(self) -> None:
        self.env.close()

    def __repr__(self) -> str:
        return (f"GymTask({self.env_id!r}, H={self.episode_length}, obs_dim={self.obs_dim}, "
                f"action_dim={self.action_dim}, control_dt={self.control_dt:g})")


class GymTaskEnv(gym.Env):
    """A :class:`GymTask` as a gymnasium env: actions in ``[-1, 1]^action_dim`` (the task's
    normalisation), observations as the task's (float64), ``terminated`` always ``False``
    and ``truncated`` after exactly ``episode_length`` steps (an early termination of the
    underlying env is absorbed, as on the simulator)."""

    metadata = {"render_modes": []}

    def __init__(self, env_id: str, episode_length: int = 0):
        super().__init__()
        self.task = GymTask(env_id, episode_length=episode_length)
        self.episode_length = self.task.episode_length
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.task.action_dim,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        return self.task.reset(seed), {}

    def step(self, action):
        obs, reward, info = self.task.step(action)
        return obs, reward, False, self.task.done, info

    def close(self) -> None:
        self.task.close()

    def __repr__(self) -> str:
        return f"GymTaskEnv({self.task!r})"
