"""The topic contract of docs/ros_interfaces.md: QoS profiles, topic -> message type, and the
import of a message class named ``pkg/msg/Type``."""
from __future__ import annotations

import importlib
import re

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mce_irl_ros.ros.params import ConfigError

__all__ = ["QOS_DATA", "QOS_LATCHED", "QOS_RECORD", "TOPIC_TYPES", "LATCHED_TOPICS",
           "VIZ_TOPIC_TYPES", "DATA_TOPICS", "LEARNER_RECORD_TOPICS", "TASK_KEY", "qos_for_topic",
           "record_qos", "import_message_type"]

#: docs/ros_interfaces.md: RELIABLE, KEEP_LAST 1000 for data topics unless noted.
QOS_DATA = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: reward_model: TRANSIENT_LOCAL, depth 1 (latched).
QOS_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Recorder subscriptions: RELIABLE + KEEP_ALL (history is not a request/offered policy, so
#: this matches the KEEP_LAST 1000 publishers and never overwrites unread samples).
QOS_RECORD = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

#: The visualization topics (docs/ros_interfaces.md "Visualization"; all latched): the
#: learner's reward / visitation grids and the executor's markers (ros/visualization.py).
VIZ_TOPIC_TYPES: dict[str, str] = {
    "visualization/reward_grid": "nav_msgs/msg/OccupancyGrid",
    "visualization/expert_visitation": "nav_msgs/msg/OccupancyGrid",
    "visualization/policy_visitation": "nav_msgs/msg/OccupancyGrid",
    "visualization/trajectory": "visualization_msgs/msg/MarkerArray",
    "visualization/policy_actions": "visualization_msgs/msg/MarkerArray",
}
#: Topic (relative name) -> message type, from docs/ros_interfaces.md.
TOPIC_TYPES: dict[str, str] = {
    "joint_states": "sensor_msgs/msg/JointState",
    "observation": "mce_irl_interfaces/msg/Observation",
    "action": "mce_irl_interfaces/msg/Action",
    "transition": "mce_irl_interfaces/msg/Transition",
    "episode_event": "mce_irl_interfaces/msg/EpisodeEvent",
    "evaluation/true_reward": "mce_irl_interfaces/msg/RewardEstimate",
    "learned_reward": "mce_irl_interfaces/msg/RewardEstimate",
    "reward_model": "mce_irl_interfaces/msg/RewardModel",
    **VIZ_TOPIC_TYPES,
}
LATCHED_TOPICS = frozenset({"reward_model", *VIZ_TOPIC_TYPES})
#: metadata.yaml custom_data key naming the task a bag was recorded for (recorder writes it,
#: the learner refuses a bag of another task).
TASK_KEY = "mce_irl_ros.task"
#: What the recorder records by default: the simulator's data topics + the action.
DATA_TOPICS = ("joint_states", "observation", "action", "transition", "episode_event",
               "evaluation/true_reward")
#: What the main job records of a learner's run: its latched model and reward / visitation grids.
LEARNER_RECORD_TOPICS = ("reward_model", "visualization/reward_grid",
                         "visualization/expert_visitation", "visualization/policy_visitation")


def qos_for_topic(name: str) -> QoSProfile:
    """Contract QoS for a relative or absolute topic name (matched on its last segments)."""
    base = name.lstrip("/")
    for t in LATCHED_TOPICS:
        if base == t or base.endswith("/" + t):
            return QOS_LATCHED
    return QOS_DATA


def record_qos(name: str, history: str = "keep_all", depth: int = 1000) -> QoSProfile:
    """The recorder's subscription QoS for a topic: latched topics as published, others
    RELIABLE with ``history`` 'keep_all' (:data:`QOS_RECORD`) or 'keep_last' of ``depth``."""
    if qos_for_topic(name) is QOS_LATCHED or name.lstrip("/") in LATCHED_TOPICS:
        return QOS_LATCHED
    if history == "keep_all":
        return QOS_RECORD
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=QOS_RECORD.reliability, durability=QOS_RECORD.durability)


_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$")


def import_message_type(msgtype: str) -> type:
    """Import the class of ``pkg/msg/Type`` (validated name, only ``<pkg>.msg`` modules)."""
    m = _TYPE_RE.match(str(msgtype).strip())
    if not m:
        raise ConfigError(f"invalid message type {msgtype!r} (expected pkg/msg/Type)")
    try:
        cls = getattr(importlib.import_module(f"{m.group(1)}.msg"), m.group(2))
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"message type {msgtype!r} is not installed ({exc})") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise ConfigError(f"{msgtype!r} is not a ROS message type")
    return cls
