"""io.sources.cdr_fields: the spec's values taken straight from the raw CDR bytes are the ones
rosbags' deserialisation + fields.compile_entry give, for the common standard types (joints in
any order, missing velocities, yaw, indices past a sequence's end, float32 axes), also when a
remembered layout is reused; damaged bytes are refused, never read as other values; and the
reader gives the same transitions and report whichever way a topic is decoded."""
import random
import struct

import numpy as np
import pytest

from mce_irl_ros.io.sources.cdr_fields import CdrError, Unsupported, compile_topic
from mce_irl_ros.io.sources.fields import compile_entry, stamp_ns
from mce_irl_ros.io.sources.spec import FieldEntry
from tests.io.sources._bags import msb, spec, write_robot_bag

TS = msb.typestore()
T = TS.types
_RNG = random.Random(0)
_NP = np.random.default_rng(0)


def _hdr(sec, ns, frame=""):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns),
                                    frame_id=frame)


def _vec(x=1.0, y=2.0, z=3.0):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _twist(a, b):
    return T["geometry_msgs/msg/Twist"](linear=_vec(a, 2.0, 3.0), angular=_vec(4.0, 5.0, b))


def _cases():
    js = []
    for k in range(40):
        names = _RNG.sample(["a", "bb", "ccc", "x", "y"], _RNG.randint(0, 5))
        n = len(names)
        vel = _NP.random(n) if _RNG.random() < 0.8 else np.zeros(0)
        for _ in range(2):          # twice: the second message reuses the remembered layout
            js.append(T["sensor_msgs/msg/JointState"](
                header=_hdr(k, 7 * k, "f" * _RNG.randint(0, 7)), name=names,
                position=_NP.random(n), velocity=vel, effort=_NP.random(_RNG.randint(0, 3))))
    odom = []
    for k in range(20):
        q = _NP.normal(size=4)
        q /= np.linalg.norm(q)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(k), y=2.0, z=3.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        odom.append(T["nav_msgs/msg/Odometry"](
            header=_hdr(k, 5, "odom" * _RNG.randint(0, 2)), child_frame_id="b" * (k % 3),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                            covariance=_NP.random(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=_twist(1.0, 6.0),
                                                              covariance=_NP.random(36))))
    dim = T["std_msgs/msg/MultiArrayDimension"]
    arrays = [T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](
            dim=[dim(label="l" * _RNG.randint(0, 4), size=3, stride=3)
                 for _ in range(_RNG.randint(0, 2))], data_offset=1),
        data=_NP.random(_RNG.randint(0, 5))) for _ in range(30)]
    joy = [T["sensor_msgs/msg/Joy"](header=_hdr(k, 1),
                                    axes=_NP.random(_RNG.randint(0, 4)).astype(np.float32),
                                    buttons=np.arange(_RNG.randint(0, 3), dtype=np.int32))
           for k in range(20)]
    stamped = [T["geometry_msgs/msg/TwistStamped"](header=_hdr(k, 3, "x" * k),
                                                   twist=_twist(float(k), 6.0))
               for k in range(8)]
    return [
        ("sensor_msgs/msg/JointState", js, True,
         [FieldEntry("/j", joint_field="position", joints=("x", "a")),
          FieldEntry("/j", joint_field="velocity", joints=("a",), scale=(2.0,), offset=(1.0,))]),
        ("geometry_msgs/msg/Twist", [_twist(_RNG.random(), _RNG.random()) for _ in range(10)],
         False, [FieldEntry("/c", fields=("linear.x", "linear.y", "wz"),
                            scale=(0.6, 0.6, 1.0))]),
        ("nav_msgs/msg/Odometry", odom, True,
         [FieldEntry("/o", fields=("x", "y", "yaw")),
          FieldEntry("/o", fields=("vx", "wz", "pose.covariance[3]"))]),
        ("std_msgs/msg/Float64MultiArray", arrays, False,
         [FieldEntry("/a", fields=("data[0]", "data[2]")), FieldEntry("/a", fields=("data[1]",))]),
        ("sensor_msgs/msg/Joy", joy, True, [FieldEntry("/joy", fields=("axes[1]", "axes[0]"))]),
        ("geometry_msgs/msg/TwistStamped", stamped, True, [FieldEntry("/t", fields=("vx", "vy"))]),
    ]


@pytest.mark.parametrize("msgtype,msgs,want_stamp,entries", _cases(),
                         ids=lambda x: x if isinstance(x, str) else None)
def test_raw_values_are_rosbags_values(msgtype, msgs, want_stamp, entries):
    decode = compile_topic(TS, msgtype, entries, want_stamp)
    getters = [compile_entry(TS, msgtype, e, "bag") for e in entries]
    seen_missing = False
    for m in msgs:
        raw = bytes(TS.serialize_cdr(m, msgtype))
        t, rows = decode(raw)
        if want_stamp:
            assert t == stamp_ns(m)
        for get, row in zip(getters, rows):
            ref = get(m)
            if ref is None:
                seen_missing = True
                assert row is None
            else:
                np.testing.assert_array_equal(np.asarray(row), ref)     # bit for bit
        for bad in (raw[:-9], raw + b"\0" * 8, raw[:3]):   # cut, too long, no header
            with pytest.raises((CdrError, struct.error, IndexError)):
                decode(bad)
    assert seen_missing or msgtype not in ("sensor_msgs/msg/JointState",
                                           "std_msgs/msg/Float64MultiArray")
    big_endian = b"\x00\x00" + bytes(TS.serialize_cdr(msgs[0], msgtype))[2:]
    assert decode(big_endian) is None                  # rosbags decodes those


def test_a_damaged_string_length_is_refused():
    m = T["sensor_msgs/msg/JointState"](header=_hdr(1, 2), name=["x", "y"],
                                       position=np.ones(2), velocity=np.ones(2),
                                       effort=np.zeros(0))
    raw = bytearray(TS.serialize_cdr(m, "sensor_msgs/msg/JointState"))
    decode = compile_topic(TS, "sensor_msgs/msg/JointState",
                           [FieldEntry("/j", joint_field="position", joints=("x", "y"))], False)
    assert decode(bytes(raw))[1] == [(1.0, 1.0)]
    raw[12:16] = struct.pack("<I", 5000)               # frame_id length past the message
    with pytest.raises(CdrError):
        decode(bytes(raw))


def test_index_into_a_sequence_of_messages_is_left_to_rosbags():
    with pytest.raises(Unsupported):
        compile_topic(TS, "std_msgs/msg/Float64MultiArray",
                      [FieldEntry("/a", fields=("layout.dim[0].size",))], False)


def test_reader_gives_the_same_either_way(tmp_path, monkeypatch):
    """The raw-CDR path and rosbags' deserialisation give the same columns and report; the
    streamed report (source_report, SourceStream's parts) is read_source's."""
    from mce_irl_ros.io.sources import SourceStream, read_source, source_report
    from mce_irl_ros.io.sources import reader as reader_mod

    bag = write_robot_bag(tmp_path / "b", "mcap", episodes=3)
    fast = read_source(spec(), bag)
    parts = list(SourceStream(spec(), bag))
    assert [len(p) for p in parts] == fast.report.lengths()
    np.testing.assert_array_equal(np.concatenate([p.state for p in parts]), fast.columns.state)
    assert source_report(spec(), bag).to_dict() == fast.report.to_dict()

    def unsupported(*a, **k):
        raise Unsupported("test")
    monkeypatch.setattr(reader_mod, "compile_topic", unsupported)
    slow = read_source(spec(), bag)
    for k in ("state", "action", "next_state", "episode_id", "step", "done", "stamp_ns"):
        np.testing.assert_array_equal(getattr(slow.columns, k), getattr(fast.columns, k))
    assert slow.report.to_dict() == fast.report.to_dict()
