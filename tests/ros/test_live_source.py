"""ros.live_source / io.sources.live with rclpy's message classes (no node): the extractors a
spec compiles read rclpy messages as they read rosbags' (the same attribute names), so the
messages of a bag, re-decoded by rclpy from their CDR bytes as the learner's raw subscriptions
decode them, give read_source's transitions exactly; installed custom definitions
(EpisodeEvent) join the typestore."""
import math

import numpy as np

from mce_irl_ros.io.sources import read_source
from mce_irl_ros.io.sources.fields import compile_entry
from mce_irl_ros.io.sources.foreign import ForeignBag
from mce_irl_ros.io.sources.live import LiveAssembler, standard_typestore
from mce_irl_ros.io.sources.spec import FieldEntry, load_spec
from tests.io.sources._bags import S, msb, spec, write_robot_bag

JS_TYPE, TW_TYPE = "sensor_msgs/msg/JointState", "geometry_msgs/msg/Twist"


def _rclpy(ts, msg, msgtype):
    from rclpy.serialization import deserialize_message

    from mce_irl_ros.ros.qos import import_message_type
    return deserialize_message(bytes(ts.serialize_cdr(msg, msgtype)),
                               import_message_type(msgtype))


def test_rclpy_messages_give_read_sources_transitions(tmp_path):
    bag = write_robot_bag(tmp_path / "b", "mcap", episodes=2)
    sp = load_spec(spec(timing={"clock": "header", "rate_hz": 10.0, "pairing": "hold",
                                "tolerance_s": 0.06}))
    c = read_source(sp, bag).columns
    out = []
    with ForeignBag(bag) as fb:
        types = {t: fb.msgtype(t, t) for t in sp.topics()}
        asm = LiveAssembler(sp, types)          # the standard definitions, as live
        for topic, msgtype, t_log, msg in fb.messages(sp.topics()):
            m = _rclpy(fb.typestore, msg, msgtype)
            assert type(m).__module__.startswith(("sensor_msgs", "geometry_msgs"))
            out += asm.add(topic, m, t_log)
        out += asm.finish()
    assert len(out) == len(c) == 20
    np.testing.assert_array_equal(np.stack([t.state for t in out]), c.state)
    np.testing.assert_array_equal(np.stack([t.action for t in out]), c.action)
    np.testing.assert_array_equal(np.stack([t.next_state for t in out]), c.next_state)
    assert [(t.episode_id, t.step, t.stamp_ns) for t in out] == list(
        zip(c.episode_id.tolist(), c.step.tolist(), c.stamp_ns.tolist()))
    # a LiveTransition passes the learner's Transition check unchanged
    from mce_irl_ros.ros.conversions import transition_from_msg
    td = transition_from_msg(out[3], state_dim=4, action_dim=2)
    assert td.stamp_ns == out[3].stamp_ns and td.step == 3 and math.isnan(td.reward)


def test_paths_aliases_and_joints_on_rclpy_messages():
    ts = standard_typestore()
    cases = [
        ("nav_msgs/msg/Odometry", msb.odometry(ts, 5 * S, 0.3, -0.2, 0.7, vx=0.5, wz=-0.1),
         FieldEntry("/odom", fields=("x", "y", "yaw", "vx", "wz", "pose.pose.orientation.yaw"))),
        ("sensor_msgs/msg/JointState", msb.joint_state(ts, S, ["q", "p"], [1.0, 2.0], [3.0, 4.0],
                                                       [5.0, 6.0]),
         FieldEntry("/js", joint_field="effort", joints=("p", "q"), scale=(2.0, 2.0))),
        ("std_msgs/msg/Float64MultiArray",
         ts.types["std_msgs/msg/Float64MultiArray"](
             layout=ts.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
             data=np.array([0.5, 1.5, 2.5])),
         FieldEntry("/a", fields=("data[0]", "data[2]", "data[7]"))),       # too short: None
        ("sensor_msgs/msg/Joy", ts.types["sensor_msgs/msg/Joy"](
            header=msb.header(ts, S), axes=np.array([0.25, -0.5], dtype=np.float32),
            buttons=np.array([1], dtype=np.int32)),
         FieldEntry("/joy", fields=("axes[1]", "buttons[0]"), offset=(1.0, 0.0))),
    ]
    for msgtype, msg, entry in cases:
        get = compile_entry(ts, msgtype, entry, "live")
        a, b = get(msg), get(_rclpy(ts, msg, msgtype))
        if a is None:
            assert b is None, msgtype
        else:
            np.testing.assert_array_equal(a, b, err_msg=msgtype)
    yaw = compile_entry(ts, cases[0][0], cases[0][2], "live")(_rclpy(ts, cases[0][1], cases[0][0]))
    assert yaw[2] == yaw[5] and abs(yaw[2] - 0.7) < 1e-12


def test_installed_custom_definitions_join_the_typestore():
    from mce_irl_ros.ros.live_source import QOS_SOURCE, spec_types, typestore_for

    ts = typestore_for({"/e": "mce_irl_interfaces/msg/EpisodeEvent"})
    assert [n for n, _ in ts.fielddefs["mce_irl_interfaces/msg/EpisodeEvent"][1]][:2] == [
        "header", "event"]
    sp = load_spec("config/sources/point_mass_joint_state.yaml")
    assert spec_types(sp) == {"/joint_states": "sensor_msgs/msg/JointState",
                              "/cmd_vel": "geometry_msgs/msg/Twist"}
    assert spec_types(load_spec(spec())) == {}      # no type given: taken from the graph
    assert QOS_SOURCE.depth == 1000


class _StubNode:
    """What LiveSourceTopics uses of a node: the graph, timers, raw subscriptions, a clock."""

    def __init__(self, graph):
        import logging
        self.graph, self.subs, self.timers, self.exits, self.t = graph, {}, [], [], 0
        self._log = logging.getLogger("stub")

    def get_logger(self):
        return self._log

    def get_topic_names_and_types(self):
        return list(self.graph.items())

    def create_timer(self, period, cb):
        self.timers.append(cb)

    def create_subscription(self, cls, topic, cb, qos, raw=False):
        assert raw
        self.subs[topic] = (cls, cb)

    def now_ns(self):
        return self.t

    def request_exit(self, code, reason):
        self.exits.append((code, reason))


class _Drops:
    def __init__(self):
        self.counts = {}

    def drop(self, reason, detail):
        self.counts[reason] = self.counts.get(reason, 0) + 1


def test_types_from_the_graph_raw_messages_and_the_size_guard(tmp_path):
    from mce_irl_ros.ros.live_source import LiveSourceTopics

    sp = load_spec(spec(timing={"clock": "log", "rate_hz": 10.0, "pairing": "hold",
                                "tolerance_s": 0.06}))
    node, got, drops = _StubNode({}), [], _Drops()
    live = LiveSourceTopics(node, sp, got.append, drops, first_episode_id=7)
    assert live.waiting == ["/joint_states", "/cmd_vel"] and not node.subs
    node.graph = {"/joint_states": ["sensor_msgs/msg/JointState"]}
    node.timers[0]()
    assert live.waiting == ["/cmd_vel"] and not node.subs       # all types first
    node.graph["/cmd_vel"] = ["geometry_msgs/msg/Twist"]
    node.timers[0]()
    assert set(node.subs) == {"/joint_states", "/cmd_vel"} and live.waiting == []
    ts = standard_typestore()
    for i in range(40):                     # 20 Hz both, one clock (log = the node's)
        node.t = S + i * 50_000_000
        js = msb.joint_state(ts, 0, ["b", "a"], [0.0, 0.01 * i], [0.0, 0.0])
        node.subs["/joint_states"][1](bytes(ts.serialize_cdr(js, JS_TYPE)))
        node.subs["/cmd_vel"][1](bytes(ts.serialize_cdr(msb.twist(ts, 0.5), TW_TYPE)))
    node.t += S
    node.timers[0]()                        # the clock moves on: the last ticks pair
    assert len(got) == 19 and got[0].episode_id == 7 and [t.step for t in got] == list(range(19))
    assert got[-1].next_state[0] == 0.01 * 38 and got[0].action[0] == 0.5
    node.subs["/cmd_vel"][1](b"\0" * (2 * 1024 * 1024))   # refused before decoding
    node.subs["/cmd_vel"][1](b"\1\2")                       # not a Twist
    assert drops.counts == {"too_large": 1, "undecodable": 1}
    assert live.summary()["transitions"] == 19 and live.summary()["types"]["/cmd_vel"] == TW_TYPE
    # a field the graph's type lacks: exit 2 naming it
    bad = LiveSourceTopics(node2 := _StubNode({"/joint_states": [JS_TYPE], "/cmd_vel": [JS_TYPE]}),
                           sp, got.append, drops)
    node2.timers[0]()
    assert bad.assembler is None and node2.exits and node2.exits[0][0] == 2
    assert "JointState has no field 'linear'" in node2.exits[0][1]
