"""RiskyPath on real physics: a MuJoCo point mass with a sure long path and a risky shortcut.

The MCE IRL primer (section 3.3, Figure 1) contrasts a *long but sure* path to the
goal with a *shortcut that risks a low reward*.  Under the true stochastic
dynamics the soft-optimal (MCE) agent takes the sure path; ME IRL's trajectory
model lets the agent "pay a log cost to choose outcomes" (``log E exp V``) and so
prefers the shortcut.  This module is that example on a simulated rigid body:

* ``assets/point_mass.xml``: a 1 kg sphere on slide joints x, y, driven by two
  velocity servos, in the arena [-1, 1]^2 with a divider wall.  The regions
  ``start``, ``goal``, ``pit`` and ``noisy`` are visual-only box sites that this
  module reads (the MJCF is the single source of truth for the layout).
* Actions are velocity commands.  Discrete: the 9 "king moves"
  ``{-1, 0, 1}^2 * max_speed`` (diagonals move one cell in x AND y), continuous:
  ``Box([-1, 1]^2) * max_speed`` per axis.  ``max_speed`` defaults to one default
  grid cell (1/6) per control step (0.1 s).
* The *noisy region* (the ledge between the pit and the divider) adds actuator
  noise: with probability ``push_prob`` per control step the y servo gets an
  extra ``+-push_speed`` (random sign) for that step.  ``push_speed`` is 2.5x the
  top speed, so a downward push drops the mass into the pit whatever it
  commanded; an upward push only presses it against the divider.  Outside the
  region the dynamics are deterministic.
* The *pit* is a trap: as soon as the mass centre enters it (checked after every
  physics step) the mass is frozen (velocity zeroed, position held) until the
  episode ends.  Episodes have a fixed length (no early termination).
* True reward (state based, collected for the state a decision is taken in, i.e.
  ``sum_{t<H} r(s_t)`` like :class:`~mce_irl_ros.core.mdp.TabularMDP`):
  ``goal_reward`` in the goal, ``pit_reward`` in the pit, ``step_reward``
  elsewhere.

Pure python + mujoco; no rclpy.
"""
from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mce_irl_ros.tasks.definition import (
    GridDefaults,
    JointStateData,
    ModelFileError,
    TaskDefinition,
)

if importlib.util.find_spec("mujoco") is None:  # pragma: no cover - only without mujoco
    raise ImportError("mce_irl_ros.tasks needs the 'mujoco' python package")
if TYPE_CHECKING:
    import mujoco
# mujoco itself is imported where the physics runs: the task's definition (its dimensions,
# used by the message conversions and the registry) is readable without loading MuJoCo.

__all__ = [
    "ASSET_DIR", "DEFAULT_MODEL_PATH", "ACTION_NAMES", "ACTION_DIRECTIONS",
    "Box2D", "JointStateData", "PointMassRiskyTask", "ModelFileError", "default_task",
    "NAME", "BAG_NAME", "OBS_DIM", "ACTION_DIM", "N_ACTIONS", "ACTION_BINS_PER_AXIS",
    "JOINT_NAMES", "DEFAULT_EPISODE_LENGTH", "DEFAULT_GRID", "DEFINITION", "action_index",
]

ASSET_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")
DEFAULT_MODEL_PATH = os.path.join(ASSET_DIR, "point_mass.xml")

#: Discrete action set: index -> unit velocity direction per axis ("king moves").
ACTION_NAMES: tuple[str, ...] = ("stay", "E", "NE", "N", "NW", "W", "SW", "S", "SE")
ACTION_DIRECTIONS = np.array(
    [[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=np.float64)
ACTION_DIRECTIONS.setflags(write=False)
#: Discrete actions, continuous command dimensions ([vx_cmd, vy_cmd] in [-1, 1]^2), and the
#: action bins per axis of the discrete set ({-1, 0, 1} x {-1, 0, 1}).
N_ACTIONS = len(ACTION_NAMES)
ACTION_DIM = 2
ACTION_BINS_PER_AXIS = 3
#: Observation (= Transition state): [x, y, vx, vy].
OBS_DIM = 4
#: The slide joints of the MJCF, in observation order.
JOINT_NAMES = ("x", "y")
#: The ``task`` parameter's name, and the name its bags and reward models carry.
NAME = "point_mass"
BAG_NAME = "point_mass_risky"
DEFAULT_EPISODE_LENGTH = 50
#: The position grid the learner / demonstrator / executor discretise on by default.
DEFAULT_GRID = GridDefaults(bins=(12, 12), low=(-1.0, -1.0), high=(1.0, 1.0))

REQUIRED_SITES = ("start", "goal", "pit", "noisy")


@dataclass(frozen=True)
class Box2D:
    """Axis-aligned rectangle ``[low, high]`` in the xy plane."""

    low: tuple[float, float]
    high: tuple[float, float]

    @classmethod
    def from_centre(cls, centre, half) -> Box2D:
        c, h = np.asarray(centre, float)[:2], np.asarray(half, float)[:2]
        return cls(tuple((c - h).tolist()), tuple((c + h).tolist()))

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.low) + np.asarray(self.high))

    @property
    def size(self) -> np.ndarray:
        return np.asarray(self.high) - np.asarray(self.low)

    def contains(self, points) -> np.ndarray:
        """Boolean mask for points ``(..., 2)`` inside the closed rectangle."""
        p = np.asarray(points, dtype=np.float64)
        lo, hi = np.asarray(self.low), np.asarray(self.high)
        return np.all((p >= lo) & (p <= hi), axis=-1)

    def distance(self, points) -> np.ndarray:
        """Euclidean distance from points ``(..., 2)`` to the rectangle (0 inside)."""
        p = np.asarray(points, dtype=np.float64)
        lo, hi = np.asarray(self.low), np.asarray(self.high)
        d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        return np.sqrt((d * d).sum(axis=-1))


def load_model(path: str) -> mujoco.MjModel:
    """Load an MJCF file with clear errors for a missing or non-MJCF file."""
    import mujoco

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ModelFileError(f"MJCF model file not found: {path!r}")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace")
    except OSError as exc:
        raise ModelFileError(f"cannot read MJCF model file {path!r}: {exc}") from exc
    if "<mujoco" not in head:
        raise ModelFileError(f"{path!r} is not an MJCF file (no <mujoco> root element)")
    try:
        return mujoco.MjModel.from_xml_path(path)
    except Exception as exc:  # mujoco raises ValueError with the XML error
        raise ModelFileError(f"{path!r} is not a valid MJCF model: {exc}") from exc


class PointMassRiskyTask:
    """The point-mass RiskyPath task (see the module docstring).

    Parameters
    ----------
    model_path: MJCF file (default: the packaged ``assets/point_mass.xml``).
    episode_length: fixed number of control steps ``H`` per episode.
    n_substeps: physics steps per control step (``control_dt = n_substeps * timestep``).
    max_speed: speed (m/s) per axis for a unit command; default one default-grid
        cell (1/6 m) per control step.
    push_prob: probability of a push per control step started in the noisy region.
    push_speed: extra y velocity command (m/s) of a push (random sign); default
        ``2.5 * max_speed``.
    goal_reward, pit_reward, step_reward: the true per-step reward.
    seed: seed of the numpy Generator used for pushes and start states.
    """

    name = BAG_NAME
    obs_dim = OBS_DIM
    action_dim = ACTION_DIM

    def __init__(
        self,
        model_path: str | None = None,
        *,
        episode_length: int = DEFAULT_EPISODE_LENGTH,
        n_substeps: int = 20,
        max_speed: float | None = None,
        push_prob: float = 0.5,
        push_speed: float | None = None,
        push_axis: Sequence[float] = (0.0, 1.0),
        goal_reward: float = 2.0,
        pit_reward: float = -10.0,
        step_reward: float = -0.5,
        arena_low: Sequence[float] = (-1.0, -1.0),
        arena_high: Sequence[float] = (1.0, 1.0),
        seed: int | None = None,
    ):
        import mujoco

        self.model_path = os.path.abspath(model_path or DEFAULT_MODEL_PATH)
        self.model = load_model(self.model_path)
        self.data = mujoco.MjData(self.model)
        m = self.model
        if int(episode_length) != episode_length or episode_length < 1:
            raise ValueError(f"episode_length must be a positive int, got {episode_length!r}")
        if int(n_substeps) != n_substeps or n_substeps < 1:
            raise ValueError(f"n_substeps must be a positive int, got {n_substeps!r}")
        if not 0.0 <= push_prob <= 1.0:
            raise ValueError(f"push_prob must be in [0, 1], got {push_prob}")
        self.episode_length = int(episode_length)
        self.n_substeps = int(n_substeps)
        self.control_dt = float(m.opt.timestep * self.n_substeps)

        # --- joints / actuators -------------------------------------------------
        try:
            jx, jy = m.joint("x"), m.joint("y")
        except KeyError as exc:
            raise ModelFileError(f"{self.model_path!r}: needs slide joints named 'x' and 'y'") from exc
        if m.nq != 2 or m.nv != 2 or m.nu != 2:
            raise ModelFileError(
                f"{self.model_path!r}: expected exactly 2 dofs and 2 actuators, got nq={m.nq} nu={m.nu}")
        if not (m.jnt_type[jx.id] == m.jnt_type[jy.id] == mujoco.mjtJoint.mjJNT_SLIDE):
            raise ModelFileError(f"{self.model_path!r}: joints 'x' and 'y' must be slide joints")
        self._qadr = np.array([m.jnt_qposadr[jx.id], m.jnt_qposadr[jy.id]])
        self._vadr = np.array([m.jnt_dofadr[jx.id], m.jnt_dofadr[jy.id]])
        act_dof = [int(m.actuator_trnid[i, 0]) for i in range(2)]
        self._act_of_axis = np.array([act_dof.index(int(jx.id)), act_dof.index(int(jy.id))])
        kv = m.actuator_gainprm[self._act_of_axis, 0]
        if np.any(kv <= 0) or np.any(m.actuator_biasprm[self._act_of_axis, 2] != -kv):
            raise ModelFileError(f"{self.model_path!r}: actuators must be velocity servos (<velocity kv=...>)")
        damping = m.dof_damping[self._vadr]
        #: ctrl = velocity * gain_comp makes the steady velocity equal to the command.
        self.gain_compensation = (kv + damping) / kv
        self.joint_names = (jx.name, jy.name)
        self._ctrl_low = m.actuator_ctrlrange[self._act_of_axis, 0].copy()
        self._ctrl_high = m.actuator_ctrlrange[self._act_of_axis, 1].copy()
        if not np.all(m.actuator_ctrllimited[self._act_of_axis]):
            self._ctrl_low[:] = -np.inf
            self._ctrl_high[:] = np.inf

        # --- layout from the MJCF -----------------------------------------------
        self.regions: dict[str, Box2D] = {}
        for name in REQUIRED_SITES:
            try:
                site = m.site(name)
            except KeyError as exc:
                raise ModelFileError(f"{self.model_path!r}: missing required site {name!r}") from exc
            if m.site_type[site.id] != mujoco.mjtGeom.mjGEOM_BOX:
                raise ModelFileError(f"site {name!r} must be a box (pos = centre, size = half extents)")
            self.regions[name] = Box2D.from_centre(m.site_pos[site.id], m.site_size[site.id])
        self.walls: dict[str, Box2D] = {}
        for g in range(m.ngeom):
            gname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if gname.startswith("wall_"):
                if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or not np.allclose(m.geom_quat[g], [1, 0, 0, 0]):
                    raise ModelFileError(f"wall geom {gname!r} must be an axis-aligned box")
                self.walls[gname] = Box2D.from_centre(m.geom_pos[g], m.geom_size[g])
        try:
            self.radius = float(m.geom_size[m.geom("mass").id, 0])
        except KeyError as exc:
            raise ModelFileError(f"{self.model_path!r}: missing the sphere geom 'mass'") from exc
        self.arena = Box2D(tuple(map(float, arena_low)), tuple(map(float, arena_high)))

        # --- action / noise / reward parameters -----------------------------------
        self.max_speed = float(max_speed) if max_speed is not None else (1.0 / 6.0) / self.control_dt
        self.push_prob = float(push_prob)
        self.push_speed = float(push_speed) if push_speed is not None else 2.5 * self.max_speed
        axis = np.asarray(push_axis, dtype=np.float64)
        self.push_axis = axis / np.linalg.norm(axis)
        self.goal_reward = float(goal_reward)
        self.pit_reward = float(pit_reward)
        self.step_reward = float(step_reward)

        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(m, self._spec)
        self._state_qpos = 1 + self._qadr  # FULLPHYSICS = [time, qpos, qvel, act, ...]
        self._state_qvel = 1 + m.nq + self._vadr
        self._rollout_datas = None
        self.rng = np.random.default_rng(seed)
        self.t = 0
        self.in_pit = False
        self._last_ctrl = np.zeros(2)
        self.reset(seed)

    # ---------------------------------------------------------------- actions
    n_actions = N_ACTIONS
    action_names = ACTION_NAMES
    action_bins_per_axis = ACTION_BINS_PER_AXIS
    action_low = (-1.0, -1.0)
    action_high = (1.0, 1.0)

    @property
    def discrete_velocities(self) -> np.ndarray:
        """``(A, 2)`` velocity commands (m/s) of the discrete actions."""
        return ACTION_DIRECTIONS * self.max_speed

    def command_velocity(self, action) -> np.ndarray:
        """Velocity command (m/s) for a discrete action index or a continuous action in [-1, 1]^2."""
        if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
            if not 0 <= int(action) < self.n_actions:
                raise ValueError(f"discrete action must be in [0, {self.n_actions}), got {action}")
            return ACTION_DIRECTIONS[int(action)] * self.max_speed
        a = np.asarray(action, dtype=np.float64)
        if a.shape == () and float(a).is_integer():
            return self.command_velocity(int(a))
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"continuous action must be a finite array of shape (2,), got {action!r}")
        return np.clip(a, -1.0, 1.0) * self.max_speed

    def controls(self, positions, velocity_commands, rng: np.random.Generator):
        """Actuator controls for a batch: commands plus the noisy-region pushes.

        ``positions`` ``(N, 2)`` are the positions at the start of the control
        step (the noise is decided there), ``velocity_commands`` ``(N, 2)``.
        Returns ``(ctrl (N, 2) in actuator order, pushed (N,) in {-1, 0, +1})``.
        Always draws 2 uniforms per row, so the random stream does not depend on
        where the mass is.
        """
        pos = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        vel = np.atleast_2d(np.asarray(velocity_commands, dtype=np.float64))
        n = pos.shape[0]
        u = rng.random((n, 2))
        noisy = self.regions["noisy"].contains(pos)
        pushed = np.where(noisy & (u[:, 0] < self.push_prob), np.where(u[:, 1] < 0.5, -1, 1), 0)
        v = vel + pushed[:, None] * self.push_speed * self.push_axis[None, :]
        axis_ctrl = np.clip(v * self.gain_compensation, self._ctrl_low, self._ctrl_high)
        ctrl = np.empty_like(axis_ctrl)
        ctrl[:, self._act_of_axis] = axis_ctrl
        return ctrl, pushed

    # ---------------------------------------------------------------- rewards
    def reward_at(self, positions) -> np.ndarray:
        """True reward for positions ``(..., 2)``: goal / pit / step reward."""
        p = np.asarray(positions, dtype=np.float64)
        r = np.full(p.shape[:-1], self.step_reward)
        r = np.where(self.regions["goal"].contains(p), self.goal_reward, r)
        return np.where(self.regions["pit"].contains(p), self.pit_reward, r)

    def in_region(self, name: str, positions) -> np.ndarray:
        return self.regions[name].contains(positions)

    def free_space(self, positions) -> np.ndarray:
        """Mask of centre positions where the sphere overlaps no wall and stays in the arena."""
        p = np.asarray(positions, dtype=np.float64)
        lo = np.asarray(self.arena.low) + self.radius
        hi = np.asarray(self.arena.high) - self.radius
        ok = np.all((p >= lo) & (p <= hi), axis=-1)
        for box in self.walls.values():
            ok &= box.distance(p) >= self.radius
        return ok

    # ---------------------------------------------------------------- episode
    def sample_start(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """``n`` start positions, uniform in the ``start`` site."""
        rng = self.rng if rng is None else rng
        box = self.regions["start"]
        return rng.uniform(box.low, box.high, size=(n, 2))

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode; ``seed`` re-seeds the task's Generator."""
        import mujoco

        if seed is not None:
            self.rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self.set_state(self.sample_start(1)[0], np.zeros(2))
        self.t = 0
        self.in_pit = False
        return self.observation

    def set_state(self, position, velocity=(0.0, 0.0)) -> None:
        """Place the mass (does not touch the episode clock or the pit flag)."""
        import mujoco

        self.data.qpos[self._qadr] = np.asarray(position, dtype=np.float64)
        self.data.qvel[self._vadr] = np.asarray(velocity, dtype=np.float64)
        mujoco.mj_forward(self.model, self.data)

    @property
    def position(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.data.qvel[self._vadr].copy()

    @property
    def observation(self) -> np.ndarray:
        """``(x, y, vx, vy)``."""
        return np.concatenate([self.position, self.velocity])

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the observation: the arena, and velocities bounded by the servo
        commands (``|ctrl| <= ctrlrange``) with a 2x margin."""
        vmax = 2.0 * float(np.max(np.abs(self.model.actuator_ctrlrange)))
        return (np.array([*self.arena.low, -vmax, -vmax]),
                np.array([*self.arena.high, vmax, vmax]))

    @property
    def done(self) -> bool:
        return self.t >= self.episode_length

    def joint_state(self) -> JointStateData:
        """Names, positions, velocities and actuator efforts for sensor_msgs/JointState."""
        effort = self.data.actuator_force[self._act_of_axis].copy()
        return JointStateData(self.joint_names, self.position, self.velocity, effort)

    def step(self, action):
        """Apply one control step; returns ``(obs, reward, info)``.

        ``reward`` is ``r(s_t)`` of the state the action was taken in.  Raises
        ``RuntimeError`` after ``episode_length`` steps (fixed-length episodes).
        """
        import mujoco

        if self.done:
            raise RuntimeError(f"episode is over after {self.episode_length} steps; call reset()")
        pos0 = self.position
        reward = float(self.reward_at(pos0))
        in_noisy = bool(self.regions["noisy"].contains(pos0))
        vel_cmd = self.command_velocity(action)
        fell = False
        pushed = 0
        m, d = self.model, self.data
        if self.in_pit:
            d.qvel[:] = 0.0
            d.ctrl[:] = 0.0
            d.time += self.control_dt
        else:
            ctrl, push = self.controls(pos0[None], vel_cmd[None], self.rng)
            pushed = int(push[0])
            d.ctrl[:] = ctrl[0]
            pit = self.regions["pit"]
            for k in range(self.n_substeps):
                mujoco.mj_step(m, d)
                if pit.contains(d.qpos[self._qadr]):
                    fell = True
                    self.in_pit = True
                    d.qvel[:] = 0.0
                    d.ctrl[:] = 0.0
                    d.time += (self.n_substeps - k - 1) * m.opt.timestep
                    mujoco.mj_forward(m, d)
                    break
        self.t += 1
        info = {
            "t": self.t, "in_pit": self.in_pit, "fell": fell, "pushed": pushed,
            "in_noisy": in_noisy, "at_goal": bool(self.regions["goal"].contains(self.position)),
            "velocity_command": vel_cmd,
        }
        return self.observation, reward, info

    # ------------------------------------------------------------- batch physics
    def simulate_batch(self, positions, velocities, velocity_commands, rng: np.random.Generator,
                       *, chunk: int = 8192):
        """One control step for many independent start states, with ``mujoco.rollout``.

        Same physics, noise and pit rule as :meth:`step` (the pit check runs on
        every physics step of the rollout).  Returns ``(final_positions (N, 2),
        fell (N,) bool, pushed (N,))``; a sample that fell ends where it entered
        the pit.  Samples starting inside the pit stay put.
        """
        import mujoco
        from mujoco import rollout

        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
        cmd = np.asarray(velocity_commands, dtype=np.float64).reshape(-1, 2)
        n = pos.shape[0]
        ctrl, pushed = self.controls(pos, cmd, rng)
        if self._rollout_datas is None:
            nthread = max(1, min(os.cpu_count() or 1, 8))
            self._rollout_datas = [mujoco.MjData(self.model) for _ in range(nthread)]
        d0 = mujoco.MjData(self.model)
        base = np.empty(self._nstate)
        mujoco.mj_getState(self.model, d0, base, self._spec)
        final = pos.copy()
        fell = np.zeros(n, dtype=bool)
        started_in = self.regions["pit"].contains(pos)
        pit = self.regions["pit"]
        for lo in range(0, n, chunk):
            hi = min(n, lo + chunk)
            init = np.tile(base, (hi - lo, 1))
            init[:, self._state_qpos] = pos[lo:hi]
            init[:, self._state_qvel] = vel[lo:hi]
            u = np.repeat(ctrl[lo:hi, None, :], self.n_substeps, axis=1)
            states, _ = rollout.rollout(self.model, self._rollout_datas, init, u)
            traj = states[:, :, self._state_qpos]  # (n, nsub, 2)
            inside = pit.contains(traj)
            any_in = inside.any(axis=1)
            first = np.argmax(inside, axis=1)
            idx = np.arange(hi - lo)
            end = np.where(any_in, first, self.n_substeps - 1)
            final[lo:hi] = traj[idx, end]
            fell[lo:hi] = any_in
        final[started_in] = pos[started_in]
        fell &= ~started_in
        return final, fell, pushed

    # --------------------------------------------------------------- rendering
    def render(self, width: int = 480, height: int = 480, camera: str = "top") -> np.ndarray:
        """RGB top-down image (needs an OpenGL backend, e.g. ``MUJOCO_GL=egl``)."""
        import mujoco

        renderer = mujoco.Renderer(self.model, height, width)
        try:
            renderer.update_scene(self.data, camera=camera)
            return renderer.render()
        finally:
            renderer.close()

    def spec(self, discretiser) -> dict:
        """JSON-serialisable tag for bags and reward models (task name, grid, actions)."""
        return {
            "name": self.name,
            "version": 1,
            "model": self.model_path.rsplit("/", 1)[-1],
            **discretiser.spec(),
            "actions": list(ACTION_NAMES),
            "action_velocities": self.discrete_velocities.tolist(),
            "episode_length": self.episode_length,
            "control_dt": self.control_dt,
            "rewards": {"goal": self.goal_reward, "pit": self.pit_reward,
                        "step": self.step_reward},
            "push_prob": self.push_prob,
        }

    def __repr__(self) -> str:
        return (f"PointMassRiskyTask(H={self.episode_length}, control_dt={self.control_dt:g}, "
                f"push_prob={self.push_prob:g}, rewards=(goal {self.goal_reward:g}, "
                f"pit {self.pit_reward:g}, step {self.step_reward:g}))")


def default_task(seed: int | None = None, **overrides) -> PointMassRiskyTask:
    """The project's built-in task with its chosen numbers (see docs/task_point_mass.md)."""
    return PointMassRiskyTask(seed=seed, **overrides)


# ----------------------------------------------------------------------------- the definition
# Nearest king move of a continuous command: each axis rounded to {-1, 0, 1};
# _DIRECTION_INDEX[dx + 1, dy + 1] is the action index of direction (dx, dy).
_DIRECTION_INDEX = np.empty((3, 3), dtype=np.int64)
_DIRECTION_INDEX[ACTION_DIRECTIONS[:, 0].astype(int) + 1,
                 ACTION_DIRECTIONS[:, 1].astype(int) + 1] = np.arange(N_ACTIONS)


def action_index(commands) -> np.ndarray:
    """Discrete action index of each continuous command ``(N, 2)`` (finite; clipped to
    ``[-1, 1]``, then each axis rounded to ``{-1, 0, 1}``: the nearest king move)."""
    c = np.asarray(commands, dtype=np.float64).reshape(-1, ACTION_DIM)
    r = np.round(np.clip(c, -1.0, 1.0)).astype(np.int64)
    return _DIRECTION_INDEX[r[:, 0] + 1, r[:, 1] + 1]


def _build(model_path: str | None, episode_length: int) -> PointMassRiskyTask:
    return PointMassRiskyTask(model_path, episode_length=episode_length or DEFAULT_EPISODE_LENGTH)


def _build_discretiser(low, high, bins):
    from mce_irl_ros.tasks.grid import GridDiscretiser

    return GridDiscretiser(low, high, bins)


#: The point mass as the registry (mce_irl_ros.tasks.registry) knows it.
DEFINITION = TaskDefinition(
    name=NAME, bag_name=BAG_NAME, kind="builtin", build=_build,
    description="MuJoCo point mass, RiskyPath layout (sure long path vs risky shortcut)",
    obs_dim=OBS_DIM, state_dim=OBS_DIM, action_dim=ACTION_DIM, n_actions=N_ACTIONS,
    action_names=ACTION_NAMES, action_bins_per_axis=ACTION_BINS_PER_AXIS,
    joint_names=JOINT_NAMES, episode_length=DEFAULT_EPISODE_LENGTH, grid=DEFAULT_GRID,
    uses_model_file=True, build_discretiser=_build_discretiser, discretise_actions=action_index)
