"""foxglove_bridge: serves ROS topics on a Foxglove WebSocket (optional; needs foxglove-sdk).

Graph (docs/ros_interfaces.md, "Visualization")::

    visualization/reward_grid, visualization/expert_visitation,
    visualization/policy_visitation (OccupancyGrid, TRANSIENT_LOCAL)      -->  foxglove_bridge
    visualization/trajectory, visualization/policy_actions (MarkerArray)  -->  foxglove_bridge
    learned_reward (RewardEstimate)                                       -->  foxglove_bridge
                                                    foxglove_bridge  -->  ws://127.0.0.1:8765

For machines without the C++ ``foxglove_bridge`` (not installable from the Python index):
each topic of ``topics`` is subscribed with its contract type and QoS (latched topics
TRANSIENT_LOCAL) as serialized bytes and served, undecoded, on a channel of the same absolute
name (encoding ``cdr``, schema ``ros2msg``) by :class:`mce_irl_ros.ros.foxglove.FoxgloveServer`.
In the Foxglove app: *Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:8765``, then
the layout ``config/foxglove/mce_irl_ros_layout.json``. A client that subscribes later still gets
a latched topic's last message. ``host`` is loopback by default: the stream is not
authenticated, so only bind another address on a trusted network.

    foxglove_bridge --ros-args -p port:=8765
    foxglove_bridge --ros-args -p topics:="[visualization/reward_grid, odom=nav_msgs/msg/Odometry]"
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mce_irl_ros.ros import foxglove as fx
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED, import_message_type
from mce_irl_ros.ros.runtime import ConfigError, NodeBase, run

PARAMS = ParamSpec("foxglove_bridge", [
    Param("host", "127.0.0.1", "Address the WebSocket server binds (loopback by default; the "
          "stream is not authenticated)."),
    Param("port", 8765, "TCP port of the WebSocket server (0 = any free port, logged).",
          minimum=0, maximum=65535),
    Param("topics", list(fx.DEFAULT_TOPICS), "Topics to serve: a topic of the contract "
          "(docs/ros_interfaces.md; type and QoS known) or 'name=pkg/msg/Type' (volatile; "
          "'name=pkg/msg/Type!latched' for a TRANSIENT_LOCAL one)."),
])


class FoxgloveBridge(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("foxglove_bridge", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.declare_params(PARAMS)
        if not p.topics:
            raise ConfigError("parameter 'topics': nothing to serve")
        specs = fx.parse_topics(p.topics)
        self.log = self.get_logger()
        self.received: dict[str, int] = {}
        self.server = fx.FoxgloveServer(host=p.host, port=p.port)
        try:
            for spec in specs:
                cls = import_message_type(spec.msgtype)
                topic = self.resolve_topic_name(spec.name)   # absolute, with the namespace
                self.server.add_channel(topic, spec.msgtype, latched=spec.latched)
                self.received[topic] = 0
                self.create_subscription(cls, topic, self._forward(topic),
                                         QOS_LATCHED if spec.latched else QOS_DATA, raw=True)
        except BaseException:
            self.server.stop()
            raise
        self.log.info(f"serving {len(specs)} topics on {self.server.url} (Foxglove WebSocket, "
                      f"subprotocol {fx.SUBPROTOCOL}): {sorted(self.received)}")

    def _forward(self, topic: str) -> Any:
        def on_message(data: bytes) -> None:
            self.received[topic] += 1
            self.server.publish(topic, data, self.now_ns())
        return on_message

    def summary(self) -> dict:
        return {"node": "foxglove_bridge", "url": self.server.url, "received": self.received,
                "messages_sent": self.server.messages,
                "client_subscriptions": self.server.subscriptions}

    def on_shutdown(self, reason: str) -> None:
        super().on_shutdown(reason)
        self.server.stop()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``foxglove_bridge [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: FoxgloveBridge(context=ctx), args, prog="foxglove_bridge")


if __name__ == "__main__":
    raise SystemExit(main())
