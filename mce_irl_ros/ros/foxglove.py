"""The live view for machines without the C++ foxglove_bridge: ROS topics served on a Foxglove
WebSocket with foxglove-sdk (PyPI ``foxglove-sdk``, optional; the node is
:mod:`mce_irl_ros.nodes.foxglove_bridge`).

:class:`FoxgloveServer` wraps ``foxglove.start_server``: one channel per ROS topic (its
absolute name), message encoding ``cdr`` and a ``ros2msg`` schema (the full message
definition, :func:`mce_irl_ros.io.bag.msgtypes.message_definition`: what rosbag2 writes into
MCAP and the C++ bridge advertises), so the Foxglove app decodes the serialized ROS messages as
it does from a bag. A latched topic's last message is kept and sent to each client that
subscribes to it later (as TRANSIENT_LOCAL does in ROS); other topics are live only. The server
binds ``127.0.0.1`` unless told otherwise (the data is not authenticated).

Clients speak the SDK's WebSocket subprotocol :data:`SUBPROTOCOL` (``foxglove.sdk.v1``;
foxglove-sdk 0.30 refuses the older ``foxglove.websocket.v1`` with HTTP 400).
The node hands over serialized bytes (no deserialisation in between).
"""
from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from mce_irl_ros.io.bag.msgtypes import message_definition, normalize_type
from mce_irl_ros.ros import visualization as viz
from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.qos import LATCHED_TOPICS, TOPIC_TYPES

__all__ = ["SUBPROTOCOL", "DEFAULT_TOPICS", "TopicSpec", "parse_topics", "FoxgloveServer",
           "import_foxglove", "layout", "layout_text", "write_layout"]

SUBPROTOCOL = "foxglove.sdk.v1"
#: What the bridge serves by default: the visualization grids and markers and the learner's
#: per-transition reward estimates.
DEFAULT_TOPICS = (viz.REWARD_GRID_TOPIC, viz.EXPERT_VISITATION_TOPIC, viz.POLICY_VISITATION_TOPIC,
                  viz.TRAJECTORY_TOPIC, viz.POLICY_ACTIONS_TOPIC, "learned_reward")


@dataclass(frozen=True)
class TopicSpec:
    name: str       # as configured (relative or absolute)
    msgtype: str    # pkg/msg/Type
    latched: bool


def _known_types() -> tuple[dict[str, str], frozenset[str]]:
    return {**TOPIC_TYPES, **viz.VIZ_TOPIC_TYPES}, LATCHED_TOPICS | frozenset(viz.VIZ_TOPIC_TYPES)


def parse_topics(entries: Iterable[str]) -> list[TopicSpec]:
    """``name`` (a topic of the contract, docs/ros_interfaces.md: its type and QoS are known) or
    ``name=pkg/msg/Type`` (any other topic; volatile, or latched with a trailing ``!latched``)."""
    types, latched = _known_types()
    out, seen = [], set()
    for raw in entries:
        e = str(raw).strip()
        name, _, typ = e.partition("=")
        name = name.strip()
        base = name.lstrip("/")
        if not base:
            raise ConfigError(f"parameter 'topics': empty topic name in {raw!r}")
        if typ:
            typ, _, flag = typ.partition("!")
            if flag not in ("", "latched"):
                raise ConfigError(f"parameter 'topics': unknown flag {flag!r} in {raw!r}")
            try:
                spec = TopicSpec(name, normalize_type(typ.strip()), flag == "latched")
            except ValueError as exc:
                raise ConfigError(f"parameter 'topics': {exc}") from None
        else:
            key = next((t for t in types if base == t or base.endswith("/" + t)), None)
            if key is None:
                raise ConfigError(f"parameter 'topics': {name!r} is not a topic of the contract; "
                                  "name its type: 'topic=pkg/msg/Type'")
            spec = TopicSpec(name, types[key], key in latched)
        if base in seen:
            raise ConfigError(f"parameter 'topics': {name!r} given twice")
        seen.add(base)
        out.append(spec)
    return out


def import_foxglove() -> Any:
    try:
        import foxglove
    except ImportError as exc:
        raise ConfigError(f"foxglove-sdk is not installed ({exc}); pip install foxglove-sdk") \
            from None
    return foxglove


class FoxgloveServer:
    """A foxglove-sdk WebSocket server with one ``cdr`` / ``ros2msg`` channel per topic."""

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8765, name: str = "mce_irl_ros"):
        fg = import_foxglove()
        self._fg, self.host = fg, host
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}       # topic -> Channel
        self._latched: dict[int, Any] = {}        # channel id -> Channel of a latched topic
        self._last: dict[int, tuple[bytes, int]] = {}   # channel id -> (data, log time)
        self.subscriptions = 0
        self.messages = 0
        server = self

        class _Listener(fg.websocket.ServerListener):
            def on_subscribe(self, client, channel) -> None:
                server._replay(client.id, channel.id)

        try:
            self.server = fg.start_server(name=name, host=host, port=int(port),
                                          server_listener=_Listener(), supported_encodings=["cdr"])
        except Exception as exc:  # the SDK raises its own error types (port in use, bad host)
            raise ConfigError(f"cannot serve on {host}:{port}: {exc}") from None

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_channel(self, topic: str, msgtype: str, *, latched: bool = False) -> int:
        """Advertise ``topic`` (an absolute ROS name) carrying serialized ``msgtype``."""
        fg = self._fg
        t = normalize_type(msgtype)
        schema = fg.Schema(name=t, encoding="ros2msg", data=message_definition(t).encode())
        ch = fg.Channel(topic, message_encoding="cdr", schema=schema)
        with self._lock:
            self._channels[topic] = ch
            if latched:
                self._latched[ch.id()] = ch
        return ch.id()

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one serialized message (CDR with its encapsulation header) to the subscribers."""
        ch = self._channels[topic]
        with self._lock:
            cid = ch.id()
            if cid in self._latched:
                self._last[cid] = (bytes(data), int(log_time_ns))
            self.messages += 1
            ch.log(bytes(data), log_time=int(log_time_ns))

    def _replay(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self.subscriptions += 1
            ch, last = self._latched.get(channel_id), self._last.get(channel_id)
            if ch is not None and last is not None:
                ch.log(last[0], log_time=last[1], sink_id=client_id)

    def stop(self) -> None:
        for ch in list(self._channels.values()):
            ch.close()
        self.server.stop()


def layout() -> Any:
    """The shipped Foxglove layout (``config/foxglove/mce_irl_ros_layout.json``, written by
    :func:`write_layout`): a top-down 3D panel in frame ``map`` with the reward grid, the executed
    trajectory and the policy's actions; a 3D panel of the expert's (shown) and the policy's
    (hidden; toggle it) visitation; a Plot of ``/learned_reward.reward``."""
    import foxglove.layouts as fl

    def grid(visible: bool, lo: str, hi: str) -> Any:
        return fl.BaseRendererRosOccupancyGridTopicSettings(
            visible=visible, color_mode="custom", min_color=lo, max_color=hi,
            unknown_color="#80808080", invalid_color="#ff00ff", alpha=1.0, frame_locked=False)

    def markers(visible: bool) -> Any:
        return fl.BaseRendererRosMarkerTopicSettings(visible=visible)

    def top_down(title: str, topics: dict) -> Any:
        return fl.ThreeDeePanel(title=title, config=fl.ThreeDeeConfig(
            fixed_frame=viz.FRAME_ID, follow_tf=viz.FRAME_ID, follow_mode="follow-none",
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=3.5, phi=0.0,
                                                target=(0.0, 0.0, 0.0)),
            topics=topics))

    t = {k: "/" + k for k in viz.VIZ_TOPIC_TYPES}
    reward = top_down("learned reward r(s), trajectory, policy", {
        t[viz.REWARD_GRID_TOPIC]: grid(True, "#2c7bb6ff", "#d7191cff"),
        t[viz.TRAJECTORY_TOPIC]: markers(True), t[viz.POLICY_ACTIONS_TOPIC]: markers(True)})
    visits = top_down("state visitation (expert; policy hidden)", {
        t[viz.EXPERT_VISITATION_TOPIC]: grid(True, "#ffffffff", "#1a9641ff"),
        t[viz.POLICY_VISITATION_TOPIC]: grid(False, "#ffffffff", "#7b3294ff")})
    plot = fl.PlotPanel(title="learned_reward.reward", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/learned_reward.reward", timestamp_method="receiveTime")],
        show_legend=True))
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=visits),
                                                           fl.SplitItem(content=plot)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=reward), fl.SplitItem(proportion=1, content=right)]))


def layout_text() -> str:
    """:func:`layout` as the shipped file's text (indented JSON, keys in the SDK's order)."""
    import json

    from mce_irl_ros.io.files import json_dumps

    import_foxglove()
    return json_dumps(json.loads(layout().to_json()), indent=2) + "\n"


def write_layout(path: str) -> str:
    """Write :func:`layout_text` to ``path`` (atomically); ``python -m mce_irl_ros.ros.foxglove
    PATH`` does it."""
    from mce_irl_ros.io.files import atomic_write_text

    return str(atomic_write_text(path, layout_text()))


if __name__ == "__main__":
    import sys

    print(write_layout(sys.argv[1] if len(sys.argv) > 1 else "config/foxglove/mce_irl_ros_layout.json"))
