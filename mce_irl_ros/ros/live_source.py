"""The learner's live path through a demonstration source spec (issue #32): the spec's topics
subscribed with their standard message types (``sensor_msgs/msg/JointState``,
``nav_msgs/msg/Odometry``, ``geometry_msgs/msg/Twist``, ...), their messages fed as they come to
:class:`~mce_irl_ros.io.sources.live.LiveAssembler` (the offline reader's rules, no rclpy), and
each transition it makes handed to the node (``on_transition``), which serves its reward on
``learned_reward`` and keeps it in the live store, as for a ``transition`` message.

Types: an entry's ``type`` in the spec, else the type the ROS graph shows for the topic (the
subscriptions are made once every topic's type is known: a topic without ``type`` waits for
its first publisher; the marker topic always does). Field paths are checked against the types'
definitions (rosbags' Jazzy store; a type it lacks, e.g. ``mce_irl_interfaces/msg/EpisodeEvent``,
is read from its installed ``.msg`` file): a bad one is an error naming the field.

Subscriptions: raw, through the node's :class:`~mce_irl_ros.ros.qos.SizeGuard` (a message over
:data:`~mce_irl_ros.ros.qos.MAX_MESSAGE_BYTES` is refused before decoding, counted), with
:data:`QOS_SOURCE` (KEEP_LAST 1000, BEST_EFFORT: it matches reliable and sensor-data publishers
alike). The ``log`` clock is the learner's clock when the message is taken; a timer tells the
assembler that time passes, so log-clock ticks are paired without waiting for the next message.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mce_irl_ros.io.sources.live import LiveAssembler, standard_typestore
from mce_irl_ros.io.sources.spec import SourceError, SourceSpec, SpecError
from mce_irl_ros.ros.qos import MAX_MESSAGE_BYTES, SizeGuard, import_message_type
from mce_irl_ros.ros.runtime import ConfigError

__all__ = ["QOS_SOURCE", "LiveSourceTopics", "spec_types", "typestore_for"]

#: The spec's topics: bounded (KEEP_LAST 1000), BEST_EFFORT (matches any publisher).
QOS_SOURCE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)


def spec_types(spec: SourceSpec) -> dict[str, str]:
    """``{topic: type}`` the spec gives (an entry's ``type``; the first one per topic)."""
    out: dict[str, str] = {}
    for e in spec.state + spec.action:
        if e.type:
            out.setdefault(e.topic, e.type)
    return out


def _msg_file(msgtype: str) -> str | None:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    pkg, _, name = msgtype.split("/")
    try:
        path = os.path.join(get_package_share_directory(pkg), "msg", name + ".msg")
    except PackageNotFoundError:
        return None
    return path if os.path.isfile(path) else None


def _names(desc: Any) -> list[str]:
    """The message types a rosbags field description refers to."""
    node, d = desc
    if node == 2:                       # a message type
        return [d]
    if node in (3, 4):                  # array / sequence of ...
        return _names(d[0])
    return []


def _register(ts: Any, msgtype: str, depth: int = 0) -> None:
    from rosbags.typesys import get_types_from_msg

    if msgtype in ts.fielddefs or depth > 16:
        return
    path = _msg_file(msgtype)
    if path is None:
        return          # compile_entry then names the type whose definition is missing
    with open(path, encoding="utf-8") as f:
        found = get_types_from_msg(f.read(), msgtype)
    for _name, (_consts, fields) in found.items():
        for _field, desc in fields:
            for dep in _names(desc):
                _register(ts, dep, depth + 1)
    ts.register(found)


def typestore_for(types: Mapping[str, str]) -> Any:
    """rosbags' Jazzy typestore plus the installed definitions (``share/<pkg>/msg/*.msg``) of
    the types it lacks and of the types their fields use."""
    ts = standard_typestore()
    for t in dict.fromkeys(types.values()):
        _register(ts, t)
    return ts


class LiveSourceTopics:
    """Subscribes ``spec``'s topics on ``node`` and hands each transition made of their
    messages to ``on_transition(transition)`` (a :class:`~mce_irl_ros.io.sources.live.
    LiveTransition`, with a Transition's attributes). ``drops``: the node's DropCounter for
    refused messages. ConfigError (exit 2) when a type is not installed or a field is wrong."""

    def __init__(self, node: Any, spec: SourceSpec, on_transition: Callable[[Any], None],
                 drops: Any, *, first_episode_id: int = 0, period_s: float = 0.1):
        self.node, self.spec, self.on_transition, self.drops = node, spec, on_transition, drops
        self.first_episode_id = int(first_episode_id)
        self.types = spec_types(spec)
        self.waiting = [t for t in spec.topics() if t not in self.types]
        self.assembler: LiveAssembler | None = None
        self.guards: list[SizeGuard] = []
        self.transitions = 0
        if self.waiting:
            node.get_logger().info(
                f"source {spec.name!r}: waiting for a publisher of {', '.join(self.waiting)} "
                "to learn its type (give 'type' in the spec to subscribe at once)")
        else:
            self._start()
        node.create_timer(period_s, self._tick)

    def _tick(self) -> None:
        if self.assembler is None:
            graph = dict(self.node.get_topic_names_and_types())
            for t in list(self.waiting):
                found = graph.get(t) or []
                if len(found) == 1:
                    self.types[t] = found[0]
                    self.waiting.remove(t)
            if self.waiting:
                return
            try:
                self._start()
            except ConfigError as exc:
                self.node.get_logger().error(str(exc))
                self.node.request_exit(2, str(exc))
                return
        else:
            self._deliver(self.assembler.advance(self.node.now_ns()))
        for g in self.guards:
            g.idle()

    def _start(self) -> None:
        from rclpy.serialization import deserialize_message  # raw: the size check comes first

        try:
            self.assembler = LiveAssembler(self.spec, self.types, typestore_for(self.types),
                                           first_episode_id=self.first_episode_id, name="live")
        except (SourceError, SpecError) as exc:
            raise ConfigError(f"parameter 'source' (live): {exc}") from None
        for topic in self.spec.topics():
            cls = import_message_type(self.types[topic])
            guard = SizeGuard(lambda msg, topic=topic: self._on(topic, msg), cls,
                              MAX_MESSAGE_BYTES, deserialize_message, self.drops)
            self.guards.append(guard)
            self.node.create_subscription(cls, topic, guard, QOS_SOURCE, raw=True)
        self.node.get_logger().info(
            f"source {self.spec.name!r} live: subscribed "
            + ", ".join(f"{t} ({self.types[t]})" for t in self.spec.topics()))

    def _on(self, topic: str, msg: Any) -> None:
        self._deliver(self.assembler.add(topic, msg, self.node.now_ns()))

    def _deliver(self, transitions: list) -> None:
        for tr in transitions:
            self.transitions += 1
            self.on_transition(tr)

    def summary(self) -> dict:
        out = {"spec": self.spec.name, "types": dict(self.types), "waiting_for": self.waiting}
        if self.assembler is not None:
            out.update(self.assembler.summary())
        return out
