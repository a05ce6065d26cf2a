"""ROS message <-> numpy conversions: the only module that does them.

Every ``*_msg`` function builds a message from python / numpy values; every ``*_from_msg``
function validates a received message and returns plain numpy data.  Validation failures
raise :class:`ConversionError` (a ``ValueError``) whose message names the field and what was
wrong, and whose ``reason`` is one of :data:`REASONS` (so nodes can count drops by reason)::

    observation: wrong length 3, expected 4
    action[0]: nan is not finite
    transition.state: too large (100000 elements, at most 4096)
    action[1]: 3.5 is out of range [-1, 1]

Float arrays are handed to the messages as ``array.array('d')`` (what the generated
classes store; no per-element checks) and read back with ``np.frombuffer`` (no copy; the
``*_from_msg`` functions return copies so the message can be reused).

Only ``numpy``, ``array`` and the message packages are imported here; the message packages
are imported lazily so that this module can be imported (and its validators used) without
a ROS environment.
"""
from __future__ import annotations

import array
import json
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ConversionError", "REASONS", "MAX_ARRAY_LEN", "MAX_ABS_VALUE",
    "OBSERVATION_DIM", "STATE_DIM", "CONTINUOUS_ACTION_DIM", "NUM_DISCRETE_ACTIONS",
    "EVENT_START", "EVENT_END", "EVENT_TRUNCATED", "EVENT_NAMES",
    "as_vector", "to_float_array", "ns_to_time", "time_to_ns", "set_stamp",
    "ObservationData", "ActionData", "TransitionData", "EpisodeEventData",
    "RewardEstimateData", "RewardModelData", "JointStateData",
    "observation_msg", "observation_from_msg",
    "action_msg", "action_from_msg", "action_values",
    "transition_msg", "transition_from_msg",
    "episode_event_msg", "episode_event_from_msg",
    "reward_estimate_msg", "reward_estimate_from_msg",
    "joint_state_msg", "joint_state_from_msg",
    "reward_model_msg", "reward_model_from_msg",
    "validate_message", "VALIDATED_TYPES", "MAX_STRING_LEN", "MAX_METADATA_LEN",
    "SequenceGuard", "NEW", "NEXT", "REPEAT", "RESTART",
    "RecorderAckData", "recorder_ack_msg", "recorder_ack_from_msg", "resend_batch_msg",
    "resend_items_from_msg", "MAX_ACK_TOPICS", "MAX_RESEND_MESSAGES",
]

#: Reasons a ConversionError can give (used as counter keys by the nodes).
REASONS = ("wrong_length", "non_finite", "too_large", "out_of_range", "not_integer",
           "wrong_type", "inconsistent", "duplicate", "out_of_order", "unknown_episode")

#: Longest float array accepted from the wire unless a caller says otherwise.
MAX_ARRAY_LEN = 4096
#: Largest magnitude accepted in observations / states (the arena is [-1, 1]^2 and speeds
#: are a few m/s; anything this big is garbage, not physics).
MAX_ABS_VALUE = 1.0e6
#: Longest string accepted in a header.frame_id, a reward_model_id, an algorithm / task name or
#: a joint name (a frame id is copied into every reply: no unbounded amplification).
MAX_STRING_LEN = 256
#: Longest RewardModel.metadata_json accepted (as reward_model_io.MAX_METADATA_BYTES).
MAX_METADATA_LEN = 256 * 1024

OBSERVATION_DIM = 4          # [x, y, vx, vy]
STATE_DIM = 4                # Transition.state / next_state are observations
CONTINUOUS_ACTION_DIM = 2    # [vx_cmd, vy_cmd] in [-1, 1]^2
NUM_DISCRETE_ACTIONS = 9     # tasks.point_mass.ACTION_NAMES (sent as [float(index)])

EVENT_START, EVENT_END, EVENT_TRUNCATED = 0, 1, 2
EVENT_NAMES = {EVENT_START: "START", EVENT_END: "END", EVENT_TRUNCATED: "TRUNCATED"}

_U32 = 2 ** 32 - 1
_U64 = 2 ** 64 - 1


class ConversionError(ValueError):
    """A message (or a value for one) is malformed.

    ``field`` names the offending field (``"transition.state"``, ``"action[1]"``),
    ``reason`` is one of :data:`REASONS`, ``str(exc)`` is ``"<field>: <what was wrong>"``.
    """

    def __init__(self, field: str, reason: str, detail: str):
        super().__init__(f"{field}: {detail}")
        self.field = field
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- arrays


def _buffer_view(values: Any) -> np.ndarray:
    """A float64 numpy view of an array.array('d') / ndarray / sequence (copy if needed)."""
    if isinstance(values, array.array):
        if values.typecode == "d":
            return np.frombuffer(values, dtype=np.float64) if len(values) else np.empty(0)
        return np.asarray(values, dtype=np.float64)
    if isinstance(values, np.ndarray):
        return values
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(str(exc)) from None


def as_vector(values: Any, field: str, *, length: int | None = None,
              lengths: Sequence[int] | None = None, max_len: int = MAX_ARRAY_LEN,
              max_abs: float | None = MAX_ABS_VALUE, low: float | None = None,
              high: float | None = None, allow_nan: bool = False,
              copy: bool = True) -> np.ndarray:
    """Validate ``values`` as a 1-D float vector and return it as float64 ndarray.

    Checks, in order: a 1-D numeric array (``wrong_type``), at most ``max_len`` elements
    (``too_large``), length ``length`` / one of ``lengths`` (``wrong_length``), every
    element finite (``non_finite``; NaN tolerated with ``allow_nan``), ``|x| <= max_abs``
    (``too_large``) and ``low <= x <= high`` (``out_of_range``).
    """
    if type(values) is array.array and values.typecode == "d" and len(values) <= _SMALL:
        return _as_small_vector(values, field, length, lengths, max_len, max_abs, low, high,
                                allow_nan)
    try:
        v = _buffer_view(values)
    except TypeError as exc:
        raise ConversionError(field, "wrong_type", f"not a float array ({exc})") from None
    if v.dtype.kind not in "fiub":
        raise ConversionError(field, "wrong_type", f"not a float array (dtype {v.dtype})")
    if v.ndim != 1:
        raise ConversionError(field, "wrong_type", f"expected a 1-D array, got shape {v.shape}")
    n = v.shape[0]
    if max_len is not None and n > max_len:
        raise ConversionError(field, "too_large", f"too large ({n} elements, at most {max_len})")
    if length is not None and n != length:
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {length}")
    if lengths is not None and n not in lengths:
        exp = " or ".join(str(k) for k in lengths)
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {exp}")
    if v.dtype != np.float64:
        v = v.astype(np.float64)
        copy = False
    if n:
        finite = np.isfinite(v)
        if not finite.all():
            bad = ~finite
            if allow_nan:
                bad &= ~np.isnan(v)
            if bad.any():
                i = int(np.argmax(bad))
                raise ConversionError(f"{field}[{i}]", "non_finite",
                                      f"{float(v[i])!r} is not finite")
            vv = np.where(finite, v, 0.0)
        else:
            vv = v
        if max_abs is not None:
            big = np.abs(vv) > max_abs
            if big.any():
                i = int(np.argmax(big))
                raise ConversionError(f"{field}[{i}]", "too_large",
                                      f"{float(v[i])!r} is too large (|x| > {max_abs:g})")
        if low is not None or high is not None:
            lo = -np.inf if low is None else low
            hi = np.inf if high is None else high
            out = (vv < lo) | (vv > hi)
            if out.any():
                i = int(np.argmax(out))
                raise ConversionError(f"{field}[{i}]", "out_of_range",
                                      f"{float(v[i])!r} is out of range [{lo:g}, {hi:g}]")
    return v.copy() if copy else v


_SMALL = 32
_INF = math.inf


def _as_small_vector(values: array.array, field: str, length: int | None,
                     lengths: Sequence[int] | None, max_len: int | None,
                     max_abs: float | None, low: float | None, high: float | None,
                     allow_nan: bool) -> np.ndarray:
    """as_vector for a short array.array('d') (a message field): the same checks in the same
    order with python floats, ~5x faster than the numpy path for a handful of values."""
    n = len(values)
    if max_len is not None and n > max_len:
        raise ConversionError(field, "too_large", f"too large ({n} elements, at most {max_len})")
    if length is not None and n != length:
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {length}")
    if lengths is not None and n not in lengths:
        exp = " or ".join(str(k) for k in lengths)
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {exp}")
    if not n:
        return np.empty(0)
    for i, x in enumerate(values):
        if x - x != 0.0 and not (allow_nan and x != x):  # inf - inf and nan - nan are nan
            raise ConversionError(f"{field}[{i}]", "non_finite", f"{x!r} is not finite")
    if max_abs is not None:
        for i, x in enumerate(values):
            if x > max_abs or x < -max_abs:
                raise ConversionError(f"{field}[{i}]", "too_large",
                                      f"{x!r} is too large (|x| > {max_abs:g})")
    if low is not None or high is not None:
        lo = -_INF if low is None else low
        hi = _INF if high is None else high
        for i, x in enumerate(values):
            if x < lo or x > hi:
                raise ConversionError(f"{field}[{i}]", "out_of_range",
                                      f"{x!r} is out of range [{lo:g}, {hi:g}]")
    return np.frombuffer(values, dtype=np.float64).copy()


def to_float_array(values: Any) -> array.array:
    """``array.array('d')`` of ``values`` (the storage type of float64[] message fields)."""
    if isinstance(values, array.array) and values.typecode == "d":
        return values
    v = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    return array.array("d", v.tobytes())


def _u32_array(values: Any, field: str = "uint32[]") -> array.array:
    v = np.ascontiguousarray(values).reshape(-1)
    if v.size and (v.dtype.kind not in "iu" and not np.all(v == np.round(v))):
        raise ConversionError(field, "not_integer", f"non-integer values {v.tolist()}")
    if v.size and (v.min() < 0 or v.max() > _U32):
        raise ConversionError(field, "out_of_range", f"values {v.tolist()} not in uint32")
    return array.array("I", v.astype(np.uint32).tobytes())


def _check_uint(value: Any, field: str, maximum: int) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ConversionError(field, "wrong_type", f"expected an integer, got {value!r}")
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value) or not float(value).is_integer():
            raise ConversionError(field, "not_integer", f"expected an integer, got {value!r}")
    try:
        iv = int(value)
    except (TypeError, ValueError):
        raise ConversionError(field, "wrong_type", f"expected an integer, got {value!r}") from None
    if not 0 <= iv <= maximum:
        raise ConversionError(field, "out_of_range", f"{iv} is out of range [0, {maximum}]")
    return iv


# --------------------------------------------------------------------------- time


def ns_to_time(ns: int, out: Any = None) -> Any:
    """builtin_interfaces/Time from integer nanoseconds (``out`` is filled if given)."""
    if out is None:
        from builtin_interfaces.msg import Time

        out = Time()
    ns = int(ns)
    out.sec = ns // 1_000_000_000
    out.nanosec = ns % 1_000_000_000
    return out


def time_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _check_str(value: Any, field: str, max_len: int = MAX_STRING_LEN) -> str:
    v = str(value)
    if len(v) > max_len:
        raise ConversionError(field, "too_large",
                              f"too large ({len(v)} characters, at most {max_len})")
    return v


def header_ns(msg: Any, what: str) -> int:
    """Validate ``msg.header`` (frame_id at most :data:`MAX_STRING_LEN` characters, nanosec
    below 1e9) and return its stamp in integer nanoseconds."""
    h = msg.header
    if len(h.frame_id) > MAX_STRING_LEN:
        raise ConversionError(f"{what}.header.frame_id", "too_large",
                              f"too large ({len(h.frame_id)} characters, at most "
                              f"{MAX_STRING_LEN})")
    st = h.stamp
    if st.nanosec >= 1_000_000_000:
        raise ConversionError(f"{what}.header.stamp.nanosec", "out_of_range",
                              f"{st.nanosec} is not below 1e9")
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def set_stamp(msg: Any, stamp_ns: int | None, frame_id: str | None = None) -> None:
    """Fill ``msg.header`` (stamp from ns, optional frame_id)."""
    if stamp_ns is not None:
        ns_to_time(stamp_ns, msg.header.stamp)
    if frame_id:
        msg.header.frame_id = frame_id


# --------------------------------------------------------------------------- data records


class ObservationData(NamedTuple):
    episode_id: int
    step: int
    observation: np.ndarray
    stamp_ns: int


class ActionData(NamedTuple):
    """``action`` is an ``int`` (discrete index) or a ``(2,)`` float array (continuous)."""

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


class JointStateData(NamedTuple):
    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    stamp_ns: int


class RewardModelData(NamedTuple):
    """A decoded RewardModel; ``reward`` is reshaped to ``shape``."""

    reward: np.ndarray
    reward_model_id: str
    algorithm: str
    task: str
    num_states: int
    num_actions: int
    grid_low: np.ndarray
    grid_high: np.ndarray
    grid_bins: tuple[int, ...]
    num_action_bins: int
    discount: float
    horizon: int
    metadata: dict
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
    vector in ``[-1, 1]`` (the point mass: 2; a gymnasium task: its action space, normalised)."""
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
    continuous ``[vx_cmd, vy_cmd]`` in ``[-1, 1]^2``."""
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
    ``action_dim`` (finite, in ``[-1, 1]``; the point mass: 2)."""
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


# --------------------------------------------------------------------------- JointState


def joint_state_msg(name: Any, position: Any = (), velocity: Any = (), effort: Any = (), *,
                    stamp_ns: int | None = None, frame_id: str = "", msg: Any = None) -> Any:
    """sensor_msgs/JointState. Also accepts a ``tasks.point_mass.JointStateData`` as ``name``
    (``joint_state_msg(task.joint_state(), stamp_ns=...)``)."""
    if msg is None:
        from sensor_msgs.msg import JointState

        msg = JointState()
    if hasattr(name, "_fields") and hasattr(name, "position"):
        name, position, velocity, effort = name.name, name.position, name.velocity, name.effort
    names = [str(n) for n in name]
    k = len(names)
    for fld, vals in (("position", position), ("velocity", velocity), ("effort", effort)):
        n = len(vals)
        if n not in (0, k):
            raise ConversionError(f"joint_state.{fld}", "wrong_length",
                                  f"wrong length {n}, expected {k} (one per joint) or 0")
    set_stamp(msg, stamp_ns, frame_id)
    msg.name = names
    msg.position = to_float_array(position)
    msg.velocity = to_float_array(velocity)
    msg.effort = to_float_array(effort)
    return msg


def joint_state_from_msg(msg: Any) -> JointStateData:
    if len(msg.name) > MAX_ARRAY_LEN:
        raise ConversionError("joint_state.name", "too_large",
                              f"too large ({len(msg.name)} names, at most {MAX_ARRAY_LEN})")
    names = tuple(_check_str(n, f"joint_state.name[{i}]") for i, n in enumerate(msg.name))
    k = len(names)
    stamp = header_ns(msg, "joint_state")
    out = []
    for fld in ("position", "velocity", "effort"):
        v = as_vector(getattr(msg, fld), f"joint_state.{fld}", max_abs=None)
        if v.shape[0] not in (0, k):
            raise ConversionError(f"joint_state.{fld}", "wrong_length",
                                  f"wrong length {v.shape[0]}, expected {k} (one per joint) or 0")
        out.append(v)
    return JointStateData(names, out[0], out[1], out[2], stamp)


# --------------------------------------------------------------------------- RewardModel


def reward_model_msg(reward: Any, *, reward_model_id: str, algorithm: str = "", task: str = "",
                     num_states: int | None = None, num_actions: int | None = None,
                     grid_low: Sequence[float] = (), grid_high: Sequence[float] = (),
                     grid_bins: Sequence[int] = (), num_action_bins: int = 0,
                     discount: float = 1.0, horizon: int = 0,
                     metadata: None | str | dict = None, stamp_ns: int | None = None,
                     frame_id: str = "", msg: Any = None) -> Any:
    """mce_irl_interfaces/RewardModel from a reward array of shape (S,), (S, A) or (S, A, S).

    ``num_states`` / ``num_actions`` default to the array's shape (``num_actions`` 0 for a
    state-only reward). ``metadata`` may be a dict (dumped as JSON) or a JSON string.
    """
    if msg is None:
        from mce_irl_interfaces.msg import RewardModel

        msg = RewardModel()
    r = np.asarray(reward, dtype=np.float64)
    if r.ndim not in (1, 2, 3) or r.size == 0:
        raise ConversionError("reward_model.reward", "wrong_type",
                              f"expected a non-empty (S,), (S, A) or (S, A, S) array, "
                              f"got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        i = int(np.argmax(~np.isfinite(r.reshape(-1))))
        raise ConversionError(f"reward_model.reward[{i}]", "non_finite",
                              f"{float(r.reshape(-1)[i])!r} is not finite")
    S = int(r.shape[0]) if num_states is None else int(num_states)
    A = (int(r.shape[1]) if r.ndim >= 2 else 0) if num_actions is None else int(num_actions)
    _check_reward_shape(r.shape, S, A)
    if isinstance(metadata, dict):
        metadata = json.dumps(metadata, sort_keys=True, default=_json_default)
    set_stamp(msg, stamp_ns, frame_id)
    msg.reward_model_id = str(reward_model_id)
    msg.algorithm = str(algorithm)
    msg.task = str(task)
    msg.num_states = _check_uint(S, "reward_model.num_states", _U32)
    msg.num_actions = _check_uint(A, "reward_model.num_actions", _U32)
    msg.reward = to_float_array(r)
    msg.shape = _u32_array(r.shape, "reward_model.shape")
    msg.grid_low = to_float_array(as_vector(grid_low, "reward_model.grid_low"))
    msg.grid_high = to_float_array(as_vector(grid_high, "reward_model.grid_high"))
    msg.grid_bins = _u32_array(np.asarray(grid_bins), "reward_model.grid_bins")
    msg.num_action_bins = _check_uint(num_action_bins, "reward_model.num_action_bins", _U32)
    msg.discount = float(discount)
    msg.horizon = _check_uint(horizon, "reward_model.horizon", _U32)
    msg.metadata_json = metadata or ""
    return msg


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _check_reward_shape(shape: tuple[int, ...], S: int, A: int) -> None:
    expected = {1: (S,), 2: (S, A), 3: (S, A, S)}.get(len(shape))
    if expected is None or tuple(shape) != expected:
        raise ConversionError("reward_model.shape", "inconsistent",
                              f"shape {list(shape)} does not match num_states={S}, "
                              f"num_actions={A} (expected [S], [S, A] or [S, A, S])")


def reward_model_from_msg(msg: Any, *, max_elements: int = 64 * 1024 * 1024) -> RewardModelData:
    """Validate and decode a RewardModel (reward reshaped to ``shape``; at most
    ``max_elements`` reward values, strings and metadata size-limited)."""
    if len(msg.shape) > 3:
        raise ConversionError("reward_model.shape", "wrong_length",
                              f"wrong length {len(msg.shape)}, expected 1, 2 or 3")
    shape = tuple(int(x) for x in msg.shape)
    S, A = int(msg.num_states), int(msg.num_actions)
    if not shape:
        raise ConversionError("reward_model.shape", "wrong_length", "empty shape")
    model_id = _check_str(msg.reward_model_id, "reward_model.reward_model_id")
    algorithm = _check_str(msg.algorithm, "reward_model.algorithm")
    task = _check_str(msg.task, "reward_model.task")
    _check_str(msg.metadata_json, "reward_model.metadata_json", MAX_METADATA_LEN)
    stamp = header_ns(msg, "reward_model")
    if len(msg.grid_bins) > 64:
        raise ConversionError("reward_model.grid_bins", "too_large",
                              f"too large ({len(msg.grid_bins)} elements, at most 64)")
    r = as_vector(msg.reward, "reward_model.reward", max_len=max_elements, max_abs=None)
    if int(np.prod(shape)) != r.shape[0]:
        raise ConversionError("reward_model.reward", "wrong_length",
                              f"wrong length {r.shape[0]}, expected {int(np.prod(shape))} "
                              f"(product of shape {list(shape)})")
    _check_reward_shape(shape, S, A)
    low = as_vector(msg.grid_low, "reward_model.grid_low", max_len=64)
    high = as_vector(msg.grid_high, "reward_model.grid_high", max_len=64)
    bins = tuple(int(b) for b in msg.grid_bins)
    if not (len(low) == len(high) == len(bins)):
        raise ConversionError("reward_model.grid_bins", "inconsistent",
                              f"grid_low/grid_high/grid_bins lengths {len(low)}/{len(high)}/"
                              f"{len(bins)} differ")
    if bins and int(np.prod(bins)) != S:
        raise ConversionError("reward_model.grid_bins", "inconsistent",
                              f"grid of {list(bins)} = {int(np.prod(bins))} cells but "
                              f"num_states={S}")
    if np.any(high <= low):
        raise ConversionError("reward_model.grid_high", "out_of_range",
                              "every grid_high must be > grid_low")
    meta: dict = {}
    if msg.metadata_json:
        try:
            meta = json.loads(msg.metadata_json)
        except ValueError as exc:
            raise ConversionError("reward_model.metadata_json", "wrong_type",
                                  f"not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ConversionError("reward_model.metadata_json", "wrong_type",
                                  "must be a JSON object")
    return RewardModelData(r.reshape(shape), model_id, algorithm, task, S, A, low, high, bins,
                           int(msg.num_action_bins), float(msg.discount), int(msg.horizon), meta,
                           stamp)


# --------------------------------------------------------------------------- recorder ack


#: Most topics one RecorderAck may list, and most messages one ResendBatch may carry.
MAX_ACK_TOPICS = 256
MAX_RESEND_MESSAGES = 65536


class RecorderAckData(NamedTuple):
    bag: str
    session: str
    closing: bool
    stamps: dict[str, int]     # absolute topic -> newest header stamp safely in the bag (-1)
    resend: dict[str, tuple[int, int]] | None   # a resend request: topic -> (after, before)
    publishers: dict[str, int]  # topic -> publishers the recorder has matched (may be empty)
    stamp_ns: int


def recorder_ack_msg(bag: str, session: str, stamps: dict[str, int], *, closing: bool = False,
                     resend: dict[str, tuple[int, int]] | None = None,
                     publishers: dict[str, int] | None = None,
                     stamp_ns: int | None = None, msg: Any = None) -> Any:
    """A RecorderAck: ``stamps`` maps absolute topic names to the header stamp of the newest
    message of that topic safely in the bag (-1 = none yet); ``resend`` (same topics) is a
    resend request: per topic ``(after, before)``, what is newer than ``after`` and older than
    ``before`` (-1 = no bound)."""
    if msg is None:
        from mce_irl_interfaces.msg import RecorderAck

        msg = RecorderAck()
    set_stamp(msg, stamp_ns)
    msg.bag = str(bag)
    msg.session = _check_str(session, "recorder_ack.session")
    msg.closing = bool(closing)
    msg.topics = [str(t) for t in stamps]
    msg.stamps_ns = [int(v) for v in stamps.values()]
    req = [] if resend is None else [resend.get(t, (-1, -1)) for t in stamps]
    msg.resend_after_ns = [int(a) for a, _ in req]
    msg.resend_before_ns = [int(b) for _, b in req]
    msg.publishers = [] if publishers is None else \
        [max(0, min(int(publishers.get(t, 0)), 2 ** 32 - 1)) for t in stamps]
    return msg


def recorder_ack_from_msg(msg: Any) -> RecorderAckData:
    stamp = header_ns(msg, "recorder_ack")
    session = _check_str(msg.session, "recorder_ack.session")
    if not session:
        raise ConversionError("recorder_ack.session", "wrong_length", "empty session id")
    bag = _check_str(msg.bag, "recorder_ack.bag", 4096)
    topics, stamps = list(msg.topics), list(msg.stamps_ns)
    after, before = list(msg.resend_after_ns), list(msg.resend_before_ns)
    if len(topics) != len(stamps):
        raise ConversionError("recorder_ack.stamps_ns", "inconsistent",
                              f"{len(stamps)} stamps for {len(topics)} topics")
    pubs = list(msg.publishers)
    if pubs and len(pubs) != len(topics):
        raise ConversionError("recorder_ack.publishers", "inconsistent",
                              f"{len(pubs)} publisher counts for {len(topics)} topics")
    if (after or before) and not (len(after) == len(before) == len(topics)):
        raise ConversionError("recorder_ack.resend_after_ns", "inconsistent",
                              f"{len(after)} / {len(before)} resend stamps for {len(topics)} "
                              "topics")
    if len(topics) > MAX_ACK_TOPICS:
        raise ConversionError("recorder_ack.topics", "too_large",
                              f"{len(topics)} topics, at most {MAX_ACK_TOPICS}")
    out: dict[str, int] = {}
    req: dict[str, tuple[int, int]] | None = {} if after else None
    for i, (t, v) in enumerate(zip(topics, stamps)):
        t = _check_str(t, "recorder_ack.topics")
        if not t.startswith("/"):
            raise ConversionError("recorder_ack.topics", "out_of_range",
                                  f"{t!r} is not an absolute topic name")
        if int(v) < -1:
            raise ConversionError("recorder_ack.stamps_ns", "out_of_range",
                                  f"{t}: stamp {int(v)} is below -1")
        out[t] = int(v)
        if req is not None:
            if min(int(after[i]), int(before[i])) < -1:
                raise ConversionError("recorder_ack.resend_after_ns", "out_of_range",
                                      f"{t}: resend stamps ({int(after[i])}, "
                                      f"{int(before[i])}) below -1")
            req[t] = (int(after[i]), int(before[i]))
    return RecorderAckData(bag, session, bool(msg.closing), out, req,
                           {t: int(p) for t, p in zip(out, pubs)}, stamp)


def resend_batch_msg(session: str, items: Sequence[tuple[str, bytes]], *,
                     stamp_ns: int | None = None) -> Any:
    """A ResendBatch for ``session`` carrying ``(absolute topic, CDR bytes)`` items."""
    from mce_irl_interfaces.msg import RecordedMessage, ResendBatch

    if len(items) > MAX_RESEND_MESSAGES:
        raise ConversionError("resend_batch.messages", "too_large",
                              f"{len(items)} messages, at most {MAX_RESEND_MESSAGES}")
    msg = ResendBatch()
    set_stamp(msg, stamp_ns)
    msg.session = _check_str(session, "resend_batch.session")
    out = []
    for topic, data in items:
        m = RecordedMessage()
        m.topic = topic
        m.data = bytes(data)
        out.append(m)
    msg.messages = out
    return msg


def resend_items_from_msg(msg: Any) -> tuple[str, list[tuple[str, bytes]]]:
    """``(session, [(topic, bytes)])`` of a ResendBatch (sizes checked; contents are decoded by
    the receiver as the topic's own type, never executed)."""
    header_ns(msg, "resend_batch")
    session = _check_str(msg.session, "resend_batch.session")
    if len(msg.messages) > MAX_RESEND_MESSAGES:
        raise ConversionError("resend_batch.messages", "too_large",
                              f"{len(msg.messages)} messages, at most {MAX_RESEND_MESSAGES}")
    return session, [(_check_str(m.topic, "resend_batch.messages.topic"), bytes(m.data))
                     for m in msg.messages]


# --------------------------------------------------------------------------- generic


#: Message types :func:`validate_message` checks (others pass unchecked).
VALIDATED_TYPES = {
    "mce_irl_interfaces/msg/Observation": observation_from_msg,
    "mce_irl_interfaces/msg/Action": action_from_msg,
    "mce_irl_interfaces/msg/Transition": transition_from_msg,
    "mce_irl_interfaces/msg/EpisodeEvent": episode_event_from_msg,
    "mce_irl_interfaces/msg/RewardModel": reward_model_from_msg,
    "sensor_msgs/msg/JointState": joint_state_from_msg,
}


def validate_message(msgtype: str, msg: Any) -> Any:
    """Decode ``msg`` of type ``pkg/msg/Type`` with its ``*_from_msg`` validator (raises
    ConversionError); returns the decoded record, or ``None`` for unvalidated types."""
    fn = VALIDATED_TYPES.get(msgtype)
    return fn(msg) if fn is not None else None


# --------------------------------------------------------------------------- sequencing

#: :meth:`SequenceGuard.check` results.
NEW, NEXT, REPEAT, RESTART = "new", "next", "repeat", "restart"


class _EpisodeSeen:
    __slots__ = ("steps", "max_step", "last_stamp", "capped")

    def __init__(self) -> None:
        self.steps: set = set()
        self.max_step = -1
        self.last_stamp = -_INF
        self.capped = False


class SequenceGuard:
    """Checks the order of the ``(episode_id, step, stamp)`` messages of one topic.

    One simulator publishes each episode's steps once, in order, with non-decreasing stamps,
    and episode ids that grow. :meth:`check` classifies a message against what was accepted
    before (the last ``window`` episodes are remembered, at most ``max_steps`` steps each):

    * ``NEW``: an episode id above every id seen (also the first message of all: a receiver
      that starts mid-episode accepts it), or step 0 of an older, forgotten id (a restarted
      publisher that counts ids from 0 again: the window is reset);
    * ``NEXT``: a step of a known episode not seen before, stamp not older than the last one;
    * ``REPEAT``: a step already accepted (the caller drops it as a duplicate, or -- for the
      lockstep observation consumers -- answers the re-sent request again);
    * ``RESTART`` (only with ``restart_on_step0``): step 0 of a known episode that had got
      further: a restarted simulator reusing ids; the episode is tracked afresh.

    Raises :class:`ConversionError` with reason ``out_of_order`` (a stamp older than the last
    accepted one of that episode) or ``unknown_episode`` (a step > 0 of an id older than the
    current episode and not remembered). A step below the highest one seen but never seen
    itself is accepted (a gap filled: which of two messages is the wrong one is not for a
    receiver to guess). Stamps of 0 (unset) take part like any other value.
    """

    def __init__(self, what: str, *, window: int = 8, max_steps: int = 65536,
                 restart_on_step0: bool = False):
        self.what = what
        self.window = max(1, int(window))
        self.max_steps = int(max_steps)
        self.restart_on_step0 = restart_on_step0
        self._eps: dict[int, _EpisodeSeen] = {}
        self.latest: int | None = None

    def _new(self, episode_id: int) -> _EpisodeSeen:
        e = self._eps[episode_id] = _EpisodeSeen()
        while len(self._eps) > self.window:
            del self._eps[next(iter(self._eps))]      # dicts keep insertion order
        return e

    @staticmethod
    def _accept(e: _EpisodeSeen, step: int, stamp_ns: int, max_steps: int) -> None:
        if not e.capped:
            e.steps.add(step)
            if len(e.steps) > max_steps:  # bounded memory: from now on only the maximum
                e.capped = True
                e.steps = set()
        if step > e.max_step:
            e.max_step = step
        if stamp_ns > e.last_stamp:
            e.last_stamp = stamp_ns

    def check(self, episode_id: int, step: int, stamp_ns: int) -> str:
        e = self._eps.get(episode_id)
        where = f"{self.what} episode {episode_id} step {step}"
        if e is None:
            if self.latest is not None and episode_id < self.latest:
                if step != 0:
                    raise ConversionError(
                        f"{self.what}.episode_id", "unknown_episode",
                        f"{where}: unknown episode (older than the current episode "
                        f"{self.latest} and not among the last {self.window})")
                self._eps.clear()                      # a restarted publisher
            self.latest = episode_id
            self._accept(self._new(episode_id), step, stamp_ns, self.max_steps)
            return NEW
        if self.restart_on_step0 and step == 0 and e.max_step > 0:
            e = self._eps[episode_id] = _EpisodeSeen()
            self._accept(e, step, stamp_ns, self.max_steps)
            return RESTART
        if stamp_ns < e.last_stamp:
            raise ConversionError(f"{self.what}.header.stamp", "out_of_order",
                                  f"{where}: stamp {stamp_ns} ns is older than the last "
                                  f"accepted stamp {e.last_stamp} ns of that episode")
        if (step in e.steps) if not e.capped else (step <= e.max_step):
            if stamp_ns > e.last_stamp:
                e.last_stamp = stamp_ns
            return REPEAT
        self._accept(e, step, stamp_ns, self.max_steps)
        return NEXT

    def duplicate_error(self, episode_id: int, step: int) -> ConversionError:
        """The ConversionError a caller raises for a ``REPEAT`` it drops."""
        return ConversionError(f"{self.what}.step", "duplicate",
                               f"{self.what} episode {episode_id} step {step} was already "
                               "received (duplicate)")

    def accept(self, episode_id: int, step: int, stamp_ns: int) -> str:
        """:meth:`check`, with a ``REPEAT`` raised as a ``duplicate`` ConversionError."""
        r = self.check(episode_id, step, stamp_ns)
        if r == REPEAT:
            raise self.duplicate_error(episode_id, step)
        return r

    def __len__(self) -> int:
        return len(self._eps)
