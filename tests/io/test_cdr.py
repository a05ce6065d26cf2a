"""The bag package's rclpy-free CDR codec gives the bytes rclpy gives (cut to the exact CDR
length, as the writer always stored them) except that alignment padding is zero (rclpy leaves
whatever was in its buffer there), and decodes them back to equal messages."""
from __future__ import annotations

import math
import os
import sys

import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from geometry_msgs.msg import Pose, PoseArray  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from mce_irl_ros.io.bag import cdr_trimmer, deserializer_for, serializer_for  # noqa: E402
from mce_irl_ros.io.bag.cdr import plain_deserializer  # noqa: E402

ifaces = pytest.importorskip("mce_irl_interfaces.msg")


def _stamp(m, sec=17, nsec=123_456_789, frame="map"):
    m.header.stamp.sec = sec
    m.header.stamp.nanosec = nsec
    m.header.frame_id = frame
    return m


def _messages():
    out = []
    for n_state, act in ((4, [3.0]), (6, [0.25, -1.0]), (0, [])):
        t = _stamp(ifaces.Transition())
        t.episode_id, t.step = 2**40 + 3, 77
        t.state = [0.1 * i for i in range(n_state)]
        t.action = act
        t.next_state = [0.2 * i - 1 for i in range(n_state)]
        t.reward = math.nan if n_state == 4 else -1.5
        t.done, t.truncated = n_state == 6, n_state == 0
        out.append(t)
    e = _stamp(ifaces.EpisodeEvent())
    e.event, e.episode_id, e.steps, e.episode_return, e.seed = 1, 9, 200, 12.5, 2**63 + 1
    out.append(e)
    rm = _stamp(ifaces.RewardModel(), frame="")
    rm.reward_model_id, rm.algorithm, rm.task = "mce_irl-20260101T000000Z-abcdef12", "mce_irl", "pm"
    rm.num_states, rm.num_actions, rm.num_action_bins = 6, 9, 0
    rm.reward = [0.5, -0.25, 1.0, 0.0, 2.0, -3.0]
    rm.shape, rm.grid_low, rm.grid_high, rm.grid_bins = [6], [-1.0, -1.0], [1.0, 1.0], [3, 2]
    rm.discount, rm.horizon, rm.metadata_json = 0.99, 50, '{"a": "\u00e9"}'
    out.append(rm)
    o = _stamp(ifaces.Observation())
    o.episode_id, o.step, o.observation = 1, 2, [1.0, 2.0, 3.0]
    a = _stamp(ifaces.Action())
    a.episode_id, a.step, a.action = 1, 2, [0.5, 0.5]
    est = _stamp(ifaces.RewardEstimate())
    est.episode_id, est.step, est.reward, est.reward_model_id = 4, 5, 0.125, "x"
    rec = ifaces.RecordedMessage(topic="/transition", data=bytes(range(7)))
    ack = _stamp(ifaces.RecorderAck())
    ack.bag, ack.session, ack.closing, ack.topics = "b", "s", True, ["/a", "/bb"]
    ack.stamps_ns, ack.publishers = [-5, 2**62], [1, 2]
    ack.resend_after_ns, ack.resend_before_ns = [1], [2]
    rb = _stamp(ifaces.ResendBatch())
    rb.session, rb.messages = "s", [rec, ifaces.RecordedMessage(topic="/x", data=b"")]
    out += [o, a, est, rec, ack, rb, ifaces.ResendBatch()]
    js = JointState()
    js.name, js.position, js.velocity = ["j0", "j1"], [0.5, 1.5], [0.0, -2.0]
    imu = Imu()
    imu.orientation.w = 1.0
    imu.orientation_covariance[0] = 0.5  # fixed-size float64[9]
    pa = PoseArray()
    pa.poses = [Pose(), Pose()]
    pa.poses[1].position.x = 3.0
    out += [js, imu, pa, String(data="abc"), String()]
    return out


@pytest.mark.parametrize("msg", _messages(), ids=lambda m: type(m).__name__)
def test_bytes_equal_rclpy_exact_length(msg):
    cls = type(msg)
    ref = serialize_message(msg)
    trim = cdr_trimmer(cls)
    if trim is not None:
        ref = trim(ref)
    data = serializer_for(cls)(msg)
    assert len(data) == len(ref)
    assert all(a == b or a == 0 for a, b in zip(data, ref))  # only padding differs
    canon = serializer_for(cls)   # NaN != NaN: compare messages by their canonical bytes
    assert canon(deserialize_message(data, cls)) == canon(deserialize_message(ref, cls)) == data
    back = deserializer_for(cls)(data)
    assert type(back) is cls
    assert canon(back) == data
    r = getattr(msg, "reward", 0.0)
    if not (isinstance(r, float) and math.isnan(r)):
        assert back == msg


def test_plain_deserializer_has_the_message_fields():
    t = _messages()[1]
    p = plain_deserializer("mce_irl_interfaces/msg/Transition")(serializer_for(type(t))(t))
    assert p.header.stamp.sec == 17 and p.header.stamp.nanosec == 123_456_789
    assert p.episode_id == 2**40 + 3 and p.step == 77 and p.done and not p.truncated
    assert list(p.state) == list(t.state) and list(p.action) == [0.25, -1.0]
    assert p.state.dtype.kind == "f" and p.reward == -1.5


def test_rclpy_bytes_with_an_empty_trailing_sequence_decode() -> None:
    """rclpy pads an empty trailing float64 sequence (a JointState without efforts) to 8 bytes,
    one more word than rosbags' own size check allows; such bytes (what the recorder writes as
    it hears them) decode, and a message with real garbage after it still does not."""
    from rosbags.serde import SerdeError

    m = JointState(name=["x", "y"], position=[0.1, 0.2], velocity=[0.0, 0.0], effort=[])
    m.header.stamp.nanosec = 50
    data = serialize_message(m)
    got = deserializer_for(type(m))(data)
    assert list(got.name) == ["x", "y"] and list(got.position) == [0.1, 0.2]
    assert len(got.effort) == 0 and got.header.stamp.nanosec == 50
    with pytest.raises(SerdeError, match="size mismatch"):
        deserializer_for(type(m))(data + bytes(16))
