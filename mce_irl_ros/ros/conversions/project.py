"""The project's lockstep messages: Observation, Action, Transition, EpisodeEvent and
RewardEstimate (mce_irl_interfaces).

The default dimensions are the default task's (:func:`mce_irl_ros.tasks.registry.default`);
a node for another task passes its task's ``dim`` / ``state_dim`` / ``n_actions`` /
``action_dim``.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from mce_irl_ros.ros.conversions.validation import (
    _U32,
    _U64,
    MAX_ABS_VALUE,
    ConversionError,
    _check_str,
    _check_uint,
    as_vector,
    header_ns,
    set_stamp,
    to_float_array,
)
from mce_irl_ros.tasks import registry

__all__ = [
    "OBSERVATION_DIM", "STATE_DIM", "CONTINUOUS_ACTION_DIM", "NUM_DISCRETE_ACTIONS",
    "EVENT_START", "EVENT_END", "EVENT_TRUNCATED", "EVENT_NAMES",
    "ObservationData", "ActionData", "TransitionData", "EpisodeEventData", "RewardEstimateData",
    "observation_msg", "observation_from_msg", "action_msg", "action_from_msg", "action_values",
    "transition_msg", "transition_from_msg", "episode_event_msg", "episode_event_from_msg",
    "reward_estimate_msg", "reward_estimate_from_msg",
]

_DEFAULT_TASK = registry.default()
#: The default task's observation length (= Transition.state / next_state length).
OBSERVATION_DIM: int = _DEFAULT_TASK.obs_dim
STATE_DIM: int = _DEFAULT_TASK.state_dim
#: The default task's continuous command length (values in [-1, 1]).
CONTINUOUS_ACTION_DIM: int = _DEFAULT_TASK.action_dim
#: The default task's discrete actions (an index is sent as ``[float(index)]``).
NUM_DISCRETE_ACTIONS: int = _DEFAULT_TASK.n_actions

EVENT_START, EVENT_END, EVENT_TRUNCATED = 0, 1, 2
EVENT_NAMES = {EVENT_START: "START", EVENT_END: "END", EVENT_TRUNCATED: "TRUNCATED"}


# --------------------------------------------------------------------------- data records

class ObservationData(NamedTuple):
    episode_id: int
    step: int
    observation: np.ndarray
    stamp_ns: int


class ActionData(NamedTuple):
    """``action`` is an ``int`` (discrete index) or an ``(action_dim,)`` float array
    (continuous)."""

    episode_id: int
    step: int
    action: int | np.ndarray
    values: np.ndarray
    stamp_ns: int

    @property
    def discrete(self) -> bool:
        return not isinstance(self.action, np.ndarray)


class TransitionData(NamedTuple):
    episode_id: int
    step: int
    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    reward: float
    done: bool
    truncated: bool
    stamp_ns: int


class EpisodeEventData(NamedTuple):
    event: int
    episode_id: int
    steps: int
    episode_return: float
    seed: int
    stamp_ns: int

    @property
    def name(self) -> str:
        return EVENT_NAMES.get(self.event, str(self.event))


class RewardEstimateData(NamedTuple):
    episode_id: int
    step: int
    reward: float
    reward_model_id: str
    stamp_ns: int


# --------------------------------------------------------------------------- Observation


def observation_msg(observation: Any, episode_id: int, step: int, *,
                    stamp_ns: int | None = None, frame_id: str = "", msg: Any = None,
                    validate: bool = True, dim: int | None = OBSERVATION_DIM) -> Any:
    """mce_irl_interfaces/Observation; ``msg`` is reused when given."""
    if msg is None:
        from mce_irl_interfaces.msg import Observation

        msg = Observation()
    if validate:
        observation = as_vector(observation, "observation", length=dim, copy=False)
        episode_id = _check_uint(episode_id, "observation.episode_id", _U64)
        step = _check_uint(step, "observation.step", _U32)
    set_stamp(msg, stamp_ns, frame_id)
    msg.episode_id = int(episode_id)
    msg.step = int(step)
    msg.observation = to_float_array(observation)
    return msg


def observation_from_msg(msg: Any, *, dim: int | None = OBSERVATION_DIM,
                         max_abs: float | None = MAX_ABS_VALUE) -> ObservationData:
    obs = as_vector(msg.observation, "observation", length=dim, max_abs=max_abs)
    return ObservationData(int(msg.episode_id), int(msg.step), obs,
                           header_ns(msg, "observation"))


# --------------------------------------------------------------------------- Action


def _check_action_dim(action_dim: int) -> int:
    if int(action_dim) != action_dim or action_dim < 2 or action_dim > 16:
        raise ValueError(f"action_dim must be an int in [2, 16] (a length-1 action is a discrete "
                         f"index), got {action_dim!r}")
    return int(action_dim)


def action_values(action: Any, *, n_actions: int = NUM_DISCRETE_ACTIONS,
                  action_dim: int = CONTINUOUS_ACTION_DIM) -> np.ndarray:
    """The float vector of an action: ``[float(a)]`` for an index, else an ``(action_dim,)``
    vector in ``[-1, 1]`` (the task's continuous command; a gymnasium task: its action space,
    normalised)."""
    if isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_)):
        a = int(action)
        if not 0 <= a < n_actions:
            raise ConversionError("action", "out_of_range",
                                  f"discrete action {a} is out of range [0, {n_actions})")
        return np.array([float(a)])
    return as_vector(action, "action", length=_check_action_dim(action_dim), low=-1.0, high=1.0)


def action_msg(action: Any, episode_id: int, step: int, *, stamp_ns: int | None = None,
               frame_id: str = "", msg: Any = None,
               n_actions: int = NUM_DISCRETE_ACTIONS,
               action_dim: int = CONTINUOUS_ACTION_DIM) -> Any:
    """mce_irl_interfaces/Action for a discrete index (sent as ``[float(a)]``) or a
    continuous command in ``[-1, 1]^action_dim``."""
    if msg is None:
        from mce_irl_interfaces.msg import Action

        msg = Action()
    values = action_values(action, n_actions=n_actions, action_dim=action_dim)
    set_stamp(msg, stamp_ns, frame_id)
    msg.episode_id = _check_uint(episode_id, "action.episode_id", _U64)
    msg.step = _check_uint(step, "action.step", _U32)
    msg.action = to_float_array(values)
    return msg


def _decode_action(values: np.ndarray, n_actions: int, allow_continuous: bool,
                   field: str = "action",
                   action_dim: int = CONTINUOUS_ACTION_DIM) -> int | np.ndarray:
    n = values.shape[0]
    lengths = (1, _check_action_dim(action_dim)) if allow_continuous else (1,)
    if n not in lengths:
        exp = " or ".join(str(k) for k in lengths)
        raise ConversionError(field, "wrong_length",
                              f"wrong length {n}, expected {exp} (1 = discrete index, "
                              f"{action_dim} = continuous command)")
    if n == 1:
        a = float(values[0])
        if not a.is_integer():
            raise ConversionError(f"{field}[0]", "not_integer",
                                  f"discrete action {a!r} is not an integer index")
        if not 0 <= a < n_actions:
            raise ConversionError(f"{field}[0]", "out_of_range",
                                  f"discrete action {a:g} is out of range [0, {n_actions})")
        return int(a)
    return values


def action_from_msg(msg: Any, *, n_actions: int = NUM_DISCRETE_ACTIONS,
                    allow_continuous: bool = True,
                    action_dim: int = CONTINUOUS_ACTION_DIM) -> ActionData:
    """Validate an Action: length 1 (an integral index in ``[0, n_actions)``) or length
    ``action_dim`` (finite, in ``[-1, 1]``)."""
    values = as_vector(msg.action, "action", max_len=16, max_abs=None)
    if values.shape[0] == action_dim and allow_continuous:
        as_vector(values, "action", low=-1.0, high=1.0, max_abs=None, copy=False)
    action = _decode_action(values, n_actions, allow_continuous, action_dim=action_dim)
    return ActionData(int(msg.episode_id), int(msg.step), action, values,
                      header_ns(msg, "action"))


# --------------------------------------------------------------------------- Transition


def transition_msg(episode_id: int, step: int, state: Any, action: Any, next_state: Any, *,
                   reward: float = math.nan, done: bool = False, truncated: bool = False,
                   stamp_ns: int | None = None, frame_id: str = "", msg: Any = None,
                   validate: bool = True, state_dim: int | None = STATE_DIM) -> Any:
    """mce_irl_interfaces/Transition. ``action`` may be an index or a float vector."""
    if msg is None:
        from mce_irl_interfaces.msg import Transition

        msg = Transition()
    if isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_)):
        action = action_values(action)
    if validate:
        state = as_vector(state, "transition.state", length=state_dim, copy=False)
        next_state = as_vector(next_state, "transition.next_state", length=state_dim,
                               copy=False)
        action = as_vector(action, "transition.action", max_len=16, max_abs=None, copy=False)
        if not (math.isnan(reward) or math.isfinite(reward)):
            raise ConversionError("transition.reward", "non_finite", f"{reward!r} is not finite")
    set_stamp(msg, stamp_ns, frame_id)
    msg.episode_id = int(episode_id)
    msg.step = int(step)
    msg.state = to_float_array(state)
    msg.action = to_float_array(action)
    msg.next_state = to_float_array(next_state)
    msg.reward = float(reward)
    msg.done = bool(done)
    msg.truncated = bool(truncated)
    return msg


def transition_from_msg(msg: Any, *, state_dim: int | None = STATE_DIM,
                        n_actions: int = NUM_DISCRETE_ACTIONS, allow_continuous: bool = True,
                        max_abs: float | None = MAX_ABS_VALUE,
                        action_dim: int = CONTINUOUS_ACTION_DIM) -> TransitionData:
    """Validate a Transition (state / next_state length and finiteness, a valid action:
    an index or ``action_dim`` values in ``[-1, 1]``, reward finite or NaN)."""
    state = as_vector(msg.state, "transition.state", length=state_dim, max_abs=max_abs)
    next_state = as_vector(msg.next_state, "transition.next_state", length=state_dim,
                           max_abs=max_abs)
    action = as_vector(msg.action, "transition.action", max_len=16, max_abs=None)
    if action.shape[0] == action_dim and allow_continuous:
        as_vector(action, "transition.action", low=-1.0, high=1.0, max_abs=None, copy=False)
    _decode_action(action, n_actions, allow_continuous, "transition.action", action_dim=action_dim)
    reward = float(msg.reward)
    if math.isinf(reward):
        raise ConversionError("transition.reward", "non_finite", f"{reward!r} is not finite")
    return TransitionData(int(msg.episode_id), int(msg.step), state, action, next_state, reward,
                          bool(msg.done), bool(msg.truncated), header_ns(msg, "transition"))


# --------------------------------------------------------------------------- EpisodeEvent


def episode_event_msg(event: int, episode_id: int, steps: int, *,
                      episode_return: float = math.nan, seed: int = 0,
                      stamp_ns: int | None = None, frame_id: str = "", msg: Any = None) -> Any:
    if msg is None:
        from mce_irl_interfaces.msg import EpisodeEvent

        msg = EpisodeEvent()
    if int(event) not in EVENT_NAMES:
        raise ConversionError("episode_event.event", "out_of_range",
                              f"{event!r} is not START(0), END(1) or TRUNCATED(2)")
    set_stamp(msg, stamp_ns, frame_id)
    msg.event = int(event)
    msg.episode_id = _check_uint(episode_id, "episode_event.episode_id", _U64)
    msg.steps = _check_uint(steps, "episode_event.steps", _U32)
    msg.episode_return = float(episode_return)
    msg.seed = _check_uint(seed, "episode_event.seed", _U64)
    return msg


def episode_event_from_msg(msg: Any) -> EpisodeEventData:
    event = int(msg.event)
    if event not in EVENT_NAMES:
        raise ConversionError("episode_event.event", "out_of_range",
                              f"{event} is not START(0), END(1) or TRUNCATED(2)")
    ret = float(msg.episode_return)
    if math.isinf(ret):
        raise ConversionError("episode_event.episode_return", "non_finite",
                              f"{ret!r} is not finite")
    return EpisodeEventData(event, int(msg.episode_id), int(msg.steps), ret, int(msg.seed),
                            header_ns(msg, "episode_event"))


# --------------------------------------------------------------------------- RewardEstimate


def reward_estimate_msg(episode_id: int, step: int, reward: float, reward_model_id: str, *,
                        stamp_ns: int | None = None, frame_id: str = "",
                        msg: Any = None) -> Any:
    if msg is None:
        from mce_irl_interfaces.msg import RewardEstimate

        msg = RewardEstimate()
    set_stamp(msg, stamp_ns, frame_id)
    msg.episode_id = int(episode_id)
    msg.step = int(step)
    msg.reward = float(reward)
    msg.reward_model_id = str(reward_model_id)
    return msg


def reward_estimate_from_msg(msg: Any, *, allow_nan: bool = False) -> RewardEstimateData:
    """Validate a RewardEstimate (reward finite; NaN too with ``allow_nan``: the learner sends
    NaN before it has a model)."""
    r = float(msg.reward)
    if not (math.isfinite(r) or (allow_nan and r != r)):
        raise ConversionError("reward_estimate.reward", "non_finite", f"{r!r} is not finite")
    return RewardEstimateData(int(msg.episode_id), int(msg.step), r,
                              _check_str(msg.reward_model_id, "reward_estimate.reward_model_id"),
                              header_ns(msg, "reward_estimate"))
