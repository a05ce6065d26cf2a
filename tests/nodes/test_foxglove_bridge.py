"""foxglove_bridge: ROS topics on a Foxglove WebSocket (foxglove-sdk). A WebSocket client
(``websockets``, the SDK's subprotocol) sees the advertised channels and receives a message,
which decodes (CDR) to the OccupancyGrid published: from the server helper alone and through
the node process, with a latched grid published before the client connects."""
from __future__ import annotations

import asyncio
import json
import signal
import socket
import struct

import numpy as np
import pytest

from mce_irl_ros.ros.params import ConfigError

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from mce_irl_ros.io.reward_model_types import RewardModel  # noqa: E402
from mce_irl_ros.ros import foxglove as fx  # noqa: E402
from mce_irl_ros.ros import visualization as viz  # noqa: E402
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until  # noqa: E402,F401

GRID = "/" + viz.REWARD_GRID_TOPIC


def _model() -> RewardModel:
    r = np.linspace(-1.0, 2.0, 16)[np.random.default_rng(0).permutation(16)]
    return RewardModel(reward=r, grid_low=(-1.0, -1.0), grid_high=(1.0, 1.0), grid_bins=(4, 4),
                       num_actions=9, discount=0.99, horizon=5, task="point_mass_risky",
                       algorithm="MCE IRL")


async def _receive_one(port: int, topic: str, timeout: float = 10.0) -> tuple[dict, bytes]:
    """Connect, wait for ``topic`` to be advertised, subscribe, return (channel, payload)."""
    url = f"ws://127.0.0.1:{port}"
    async with websockets.connect(url, subprotocols=[fx.SUBPROTOCOL], open_timeout=timeout) as ws:
        assert ws.subprotocol == fx.SUBPROTOCOL
        channels: dict[str, dict] = {}
        while topic not in channels:
            m = json.loads(await asyncio.wait_for(ws.recv(), timeout))
            if m["op"] == "advertise":
                channels.update({c["topic"]: c for c in m["channels"]})
        ch = channels[topic]
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": 3, "channelId": ch["id"]}]}))
        while True:
            m = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(m, bytes) and m[0] == 0x01:     # MessageData
                sub_id, _log_time = struct.unpack_from("<IQ", m, 1)
                assert sub_id == 3
                return ch, m[13:]


def _check_grid(ch: dict, payload: bytes, model: RewardModel) -> None:
    from nav_msgs.msg import OccupancyGrid
    from rclpy.serialization import deserialize_message

    assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == (
        "cdr", "nav_msgs/msg/OccupancyGrid", "ros2msg")
    assert "MSG: nav_msgs/MapMetaData" in ch["schema"]     # the full ros2msg definition
    g = deserialize_message(payload, OccupancyGrid)
    assert (g.info.width, g.info.height) == (4, 4)
    assert int(np.argmax(g.data)) == int(np.argmax(model.reward))


def test_parse_topics():
    specs = fx.parse_topics(["visualization/reward_grid", "/ns/learned_reward",
                             "odom=nav_msgs/Odometry", "m=visualization_msgs/msg/MarkerArray!latched"])
    assert [(s.msgtype, s.latched) for s in specs] == [
        ("nav_msgs/msg/OccupancyGrid", True), ("mce_irl_interfaces/msg/RewardEstimate", False),
        ("nav_msgs/msg/Odometry", False), ("visualization_msgs/msg/MarkerArray", True)]
    for bad, why in [(["nope"], "not a topic of the contract"), (["a=b"], "invalid message type"),
                     (["learned_reward", "/learned_reward"], "twice"), (["a=x/y!z"], "flag")]:
        with pytest.raises(ConfigError, match=why):
            fx.parse_topics(bad)


def test_server_replays_a_latched_message_to_a_late_client():
    from rclpy.serialization import serialize_message

    model = _model()
    server = fx.FoxgloveServer(port=0)
    try:
        server.add_channel(GRID, "nav_msgs/msg/OccupancyGrid", latched=True)
        server.publish(GRID, serialize_message(viz.reward_grid_msg(model)), 1)
        ch, payload = asyncio.run(_receive_one(server.port, GRID))
        _check_grid(ch, payload, model)
        assert server.subscriptions == 1 and server.messages == 1
    finally:
        server.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_node_serves_the_reward_grid(procs):  # noqa: F811
    from nav_msgs.msg import OccupancyGrid

    from mce_irl_ros.ros.qos import QOS_LATCHED

    model, port = _model(), _free_port()
    bridge = procs.start("foxglove_bridge", {"port": port})
    with ros_client() as (node, ex):
        pub = node.create_publisher(OccupancyGrid, viz.REWARD_GRID_TOPIC, QOS_LATCHED)
        pub.publish(viz.reward_grid_msg(model, stamp_ns=7))
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 20.0, [bridge]), \
            procs.outputs()
        assert bridge.wait_output(r"serving 6 topics on ws://127\.0\.0\.1:\d+", 10.0), \
            procs.outputs()
        ch, payload = asyncio.run(_receive_one(port, GRID))
    _check_grid(ch, payload, model)
    assert bridge.stop(signal.SIGINT, 10.0) == 0, procs.outputs()
    s = bridge.summary()
    assert s["received"][GRID] == 1 and s["client_subscriptions"] >= 1, s
