"""The topic contract of docs/ros_interfaces.md: QoS profiles, topic -> message type, and the
import of a message class named ``pkg/msg/Type``."""
from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mce_irl_ros.ros.params import ConfigError

__all__ = ["QOS_DATA", "QOS_LATCHED", "QOS_RECORD", "TOPIC_TYPES", "LATCHED_TOPICS",
           "VIZ_TOPIC_TYPES", "DATA_TOPICS", "LEARNER_RECORD_TOPICS", "TASK_KEY", "qos_for_topic",
           "record_qos", "import_message_type", "RECORD_DEPTH", "MAX_MESSAGE_BYTES", "transition_limit",
           "SizeGuard", "bound_malloc", "release_memory"]

#: docs/ros_interfaces.md: RELIABLE, KEEP_LAST 1000 for data topics unless noted.
QOS_DATA = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: reward_model: TRANSIENT_LOCAL, depth 1 (latched).
QOS_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The recorder's default subscription depth (KEEP_LAST): the publishers' own bound (QOS_DATA),
#: so a reader that keeps up loses nothing, and depth x max_message_bytes bounds what waits. On
#: the contract's data topics (``dds.LIMITED_TOPICS``) the (default) bounded Fast DDS profile holds
#: at most ``dds.READER_MAX_SAMPLES`` samples first (the rest are sent again by a reliable writer).
RECORD_DEPTH = 1000
#: The recorder's default max_message_bytes: the largest contract message of the tasks is far
#: below (a point-mass Transition < 1 KB, a gymnasium one with a few hundred floats < 10 KB,
#: a RewardModel / visualization grid of the point mass < 100 KB).
MAX_MESSAGE_BYTES = 1024 * 1024
#: Recorder subscriptions with qos_history 'keep_all': RELIABLE + KEEP_ALL (history is not a request/offered policy, so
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


def record_qos(name: str, history: str = "keep_last", depth: int = RECORD_DEPTH) -> QoSProfile:
    """The recorder's subscription QoS for a topic: latched topics as published, others
    RELIABLE with ``history`` 'keep_all' (:data:`QOS_RECORD`) or 'keep_last' of ``depth``."""
    if qos_for_topic(name) is QOS_LATCHED or name.lstrip("/") in LATCHED_TOPICS:
        return QOS_LATCHED
    if history == "keep_all":
        return QOS_RECORD
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=QOS_RECORD.reliability, durability=QOS_RECORD.durability)


def import_message_type(msgtype: str) -> type:
    """Import the class of ``pkg/msg/Type`` (:func:`mce_irl_ros.io.bag.msgtypes.import_message`:
    a validated name, only interface packages); a refusal is a :class:`ConfigError`."""
    from mce_irl_ros.io.bag.msgtypes import UnknownMessageTypeError, import_message

    try:
        return import_message(msgtype)
    except UnknownMessageTypeError as exc:
        raise ConfigError(str(exc)) from None


# ---------------------------------------------------------------- bounded memory under floods
def transition_limit(state_dim: int, action_dim: int) -> int:
    """Largest serialised Transition a subscriber of a task takes (before decoding): 16 KiB
    plus four times the task's floats (state, next state, action), as float64 CDR."""
    floats = 2 * max(int(state_dim), 1) + max(int(action_dim), 1)
    return 16 * 1024 + 4 * 8 * floats


def _libc() -> Any:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:  # not glibc: nothing to tune
        return None


_LIBC = _libc()
_M_MMAP_THRESHOLD = -3


def bound_malloc(mmap_threshold: int = 256 * 1024) -> bool:
    """Fix glibc's mmap threshold (it otherwise grows to the largest buffer freed, up to 32 MiB,
    so a flood of 8 MB messages comes from the heap and stays resident): buffers above it are
    mmapped and go back to the system when freed. True if applied (glibc only)."""
    fn = getattr(_LIBC, "mallopt", None)
    return bool(fn and fn(_M_MMAP_THRESHOLD, int(mmap_threshold)))


def release_memory() -> bool:
    """``malloc_trim(0)``: return the heap's free pages to the system (glibc only)."""
    fn = getattr(_LIBC, "malloc_trim", None)
    return bool(fn and fn(0))


class SizeGuard:
    """A raw (CDR bytes) subscription callback that refuses a message over ``limit`` bytes
    before it is decoded (``drops.drop('too_large', ...)``), decodes the rest with
    ``deser(data, cls)`` (undecodable ones: ``drops.drop('undecodable', ...)``) and hands them
    to ``callback``. After refused messages the heap is trimmed (:func:`release_memory`) at
    most every ``trim_interval_s``; call :meth:`idle` from a timer for the trailing trim."""

    def __init__(self, callback: Callable[[Any], None], cls: type, limit: int,
                 deser: Callable[[bytes, type], Any], drops: Any, *,
                 trim_interval_s: float = 0.5, clock: Callable[[], float] = time.monotonic):
        self.callback, self.cls, self.limit, self.deser = callback, cls, int(limit), deser
        self.drops, self.trim_interval_s, self._clock = drops, float(trim_interval_s), clock
        self.refused = 0
        self.pending = False       # refused messages since the last trim
        self.trims = 0
        self._last_trim = -float("inf")
        bound_malloc()   # large buffers mmapped: a refused flood goes back to the system

    def __call__(self, data: bytes) -> None:
        n = len(data)
        if n > self.limit:
            self.refused += 1
            self.drops.drop("too_large", f"{n} bytes, over the limit of {self.limit} bytes")
            del data
            self.pending = True
            self.idle()
            return
        try:
            msg = self.deser(data, self.cls)
        except Exception as exc:  # noqa: BLE001 - not decodable as this type
            self.drops.drop("undecodable", f"cannot deserialise: {exc}")
            return
        self.callback(msg)

    def idle(self, force: bool = False) -> None:
        """Trim the heap if messages were refused since the last trim (throttled)."""
        now = self._clock()
        if self.pending and (force or now - self._last_trim >= self.trim_interval_s):
            self.pending = False
            self._last_trim = now
            self.trims += 1
            release_memory()
