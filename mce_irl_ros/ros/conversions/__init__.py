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

One module per concern; every name is importable from this package
(``from mce_irl_ros.ros import conversions as conv``; ``conv.transition_msg``):

* :mod:`~mce_irl_ros.ros.conversions.validation`: ConversionError, limits, array / integer /
  string checks, header stamps;
* :mod:`~mce_irl_ros.ros.conversions.project`: Observation, Action, Transition, EpisodeEvent,
  RewardEstimate (default dimensions: the task registry's default task);
* :mod:`~mce_irl_ros.ros.conversions.standard`: sensor_msgs/JointState;
* :mod:`~mce_irl_ros.ros.conversions.reward_model`: RewardModel <-> numpy and <-> the io
  layer's RewardModel;
* :mod:`~mce_irl_ros.ros.conversions.recorder`: RecorderAck / ResendBatch;
* :mod:`~mce_irl_ros.ros.conversions.sequence`: SequenceGuard (message order per topic);
* here: :func:`validate_message` (any validated type by its name).

The message packages are imported lazily, so these modules can be imported (and their
validators used) without a ROS environment.
"""
from __future__ import annotations

from typing import Any

from mce_irl_ros.ros.conversions.project import (
    CONTINUOUS_ACTION_DIM,
    EVENT_END,
    EVENT_NAMES,
    EVENT_START,
    EVENT_TRUNCATED,
    NUM_DISCRETE_ACTIONS,
    OBSERVATION_DIM,
    STATE_DIM,
    ActionData,
    EpisodeEventData,
    ObservationData,
    RewardEstimateData,
    TransitionData,
    action_from_msg,
    action_msg,
    action_values,
    episode_event_from_msg,
    episode_event_msg,
    observation_from_msg,
    observation_msg,
    reward_estimate_from_msg,
    reward_estimate_msg,
    transition_from_msg,
    transition_msg,
)
from mce_irl_ros.ros.conversions.recorder import (
    MAX_ACK_TOPICS,
    MAX_RESEND_MESSAGES,
    RecorderAckData,
    recorder_ack_from_msg,
    recorder_ack_msg,
    resend_batch_msg,
    resend_items_from_msg,
)
from mce_irl_ros.ros.conversions.reward_model import (
    RewardModelData,
    msg_to_reward_model,
    reward_model_from_msg,
    reward_model_msg,
    reward_model_to_msg,
)
from mce_irl_ros.ros.conversions.sequence import NEW, NEXT, REPEAT, RESTART, SequenceGuard
from mce_irl_ros.ros.conversions.standard import (
    JointStateData,
    joint_state_from_msg,
    joint_state_msg,
)
from mce_irl_ros.ros.conversions.validation import (
    MAX_ABS_VALUE,
    MAX_ARRAY_LEN,
    MAX_METADATA_LEN,
    MAX_STRING_LEN,
    REASONS,
    ConversionError,
    as_vector,
    header_ns,
    ns_to_time,
    set_stamp,
    time_to_ns,
    to_float_array,
)

__all__ = [
    "ConversionError", "REASONS", "MAX_ARRAY_LEN", "MAX_ABS_VALUE",
    "OBSERVATION_DIM", "STATE_DIM", "CONTINUOUS_ACTION_DIM", "NUM_DISCRETE_ACTIONS",
    "EVENT_START", "EVENT_END", "EVENT_TRUNCATED", "EVENT_NAMES",
    "as_vector", "to_float_array", "ns_to_time", "time_to_ns", "set_stamp", "header_ns",
    "ObservationData", "ActionData", "TransitionData", "EpisodeEventData",
    "RewardEstimateData", "RewardModelData", "JointStateData",
    "observation_msg", "observation_from_msg",
    "action_msg", "action_from_msg", "action_values",
    "transition_msg", "transition_from_msg",
    "episode_event_msg", "episode_event_from_msg",
    "reward_estimate_msg", "reward_estimate_from_msg",
    "joint_state_msg", "joint_state_from_msg",
    "reward_model_msg", "reward_model_from_msg", "reward_model_to_msg", "msg_to_reward_model",
    "validate_message", "VALIDATED_TYPES", "MAX_STRING_LEN", "MAX_METADATA_LEN",
    "SequenceGuard", "NEW", "NEXT", "REPEAT", "RESTART",
    "RecorderAckData", "recorder_ack_msg", "recorder_ack_from_msg", "resend_batch_msg",
    "resend_items_from_msg", "MAX_ACK_TOPICS", "MAX_RESEND_MESSAGES",
]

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
