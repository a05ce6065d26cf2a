"""Tests for mce_irl_ros.io.bag: rosbag2-layout MCAP bags (write, read, info, repair)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from mce_irl_ros.cli import bag_tools
from mce_irl_ros.io import bag
from mce_irl_ros.io.bag import (  # noqa: E402
    BagError,
    BagExistsError,
    BagFileMissingError,
    BagFormatError,
    BagMetadataError,
    BagNotFoundError,
    BagReader,
    BagWarning,
    BagWriter,
    MessageTooLargeError,
    UnknownMessageTypeError,
)
from tests.io._bag_helpers import (  # noqa: E402
    HAVE_IFACES,
    REPO,
    T0,
    EpisodeEvent,
    Transition,
    js,
    load_meta,
    mcap_file,
    needs_ifaces,
    positions,
    write_js_bag,
)

# --------------------------------------------------------------------------- round trip


def test_round_trip_equal_and_log_time_order(tmp_path):
    p = tmp_path / "rt"
    n = 300
    with BagWriter(p) as w:
        w.add_topic("/joint_states", JointState)
        w.add_topic("/chatter", "std_msgs/msg/String")
        # written out of log-time order on purpose: the reader sorts
        order = list(range(n))[::2] + list(range(n))[1::2]
        for i in order:
            w.write("/joint_states", js(i), T0 + i * 1000)
        for i in range(10):
            w.write("/chatter", String(data=f"s{i}"), T0 + i * 30_000 + 1)
    with BagReader(p) as r:
        got = list(r.messages())
        assert r.complete
        assert r.message_count == n + 10
    times = [m.log_time_ns for m in got]
    assert times == sorted(times)
    jsm = [m for m in got if m.topic == "/joint_states"]
    assert [m.msg for m in jsm] == [js(i) for i in range(n)]
    assert all(m.msgtype == "sensor_msgs/msg/JointState" for m in jsm)
    assert [m.msg.data for m in got if m.topic == "/chatter"] == [f"s{i}" for i in range(10)]


def test_raw_bytes_topic_and_time_filters(tmp_path):
    from rclpy.serialization import serialize_message

    p = tmp_path / "raw"
    payloads = [serialize_message(String(data="x" * i)) for i in range(50)]
    with BagWriter(p) as w:
        w.add_topic("/a", String)
        w.add_topic("/b", String)
        for i, d in enumerate(payloads):
            w.write("/a" if i % 2 == 0 else "/b", d, T0 + i)
    with BagReader(p) as r:
        raw = list(r)
        assert [x.data for x in raw] == payloads
        assert all(isinstance(x.data, bytes) for x in raw)
        topic, msgtype, t, data = raw[0]
        assert (topic, msgtype, t) == ("/a", "std_msgs/msg/String", T0)
        assert [x.log_time_ns - T0 for x in r.raw_messages(["/b"])] == list(range(1, 50, 2))
        assert [x.log_time_ns - T0 for x in r.raw_messages(start_ns=T0 + 10, end_ns=T0 + 13)] \
            == [10, 11, 12]
        assert [x.log_time_ns for x in r.raw_messages("/a")][:2] == [T0, T0 + 2]


def test_zstd_and_lz4_chunks_round_trip(tmp_path):
    for comp in ("zstd", "lz4"):
        p = write_js_bag(tmp_path / comp, 400, compression=comp, chunk_size=8 * 1024)
        with BagReader(p) as r:
            assert positions(r) == list(range(400))


# --------------------------------------------------------------------------- metadata / schema


def test_metadata_fields_and_counts(tmp_path):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    p = tmp_path / "meta"
    qos = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    w = BagWriter(p, custom_data={"task": "grid"})
    w.add_topic("/joint_states", JointState, qos=qos)
    w.add_topic("/chatter", String)
    # metadata exists from the start, marked incomplete
    m0 = load_meta(p)
    assert m0["message_count"] == 0
    assert m0["custom_data"][bag.STATUS_KEY] == "incomplete"
    assert m0["relative_file_paths"] == ["meta_0.mcap"]
    for i in range(25):
        w.write("/joint_states", js(i), T0 + i * 10)
    for i in range(5):
        w.write("/chatter", String(data="hi"), T0 + 1000 + i)
    w.close()

    m = load_meta(p)
    assert m["version"] == 9
    assert m["storage_identifier"] == "mcap"
    assert m["relative_file_paths"] == ["meta_0.mcap"]
    assert m["message_count"] == 30
    assert m["starting_time"]["nanoseconds_since_epoch"] == T0
    assert m["duration"]["nanoseconds"] == 1004
    assert m["compression_format"] == "" and m["compression_mode"] == ""
    assert m["ros_distro"] == "jazzy"
    assert m["custom_data"] == {bag.STATUS_KEY: "complete", bag.WRITER_KEY: "mce_irl_ros.io.bag",
                                "task": "grid"}
    topics = {t["topic_metadata"]["name"]: t for t in m["topics_with_message_count"]}
    assert topics["/joint_states"]["message_count"] == 25
    assert topics["/chatter"]["message_count"] == 5
    tm = topics["/joint_states"]["topic_metadata"]
    assert tm["type"] == "sensor_msgs/msg/JointState"
    assert tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"].startswith("RIHS01_")
    assert tm["type_description_hash"] == bag.type_description_hash(JointState)
    (q,) = tm["offered_qos_profiles"]
    assert q["reliability"] == "best_effort" and q["durability"] == "transient_local"
    assert q["history"] == "keep_last" and q["depth"] == 7
    assert set(q) == {"history", "depth", "reliability", "durability", "deadline", "lifespan",
                      "liveliness", "liveliness_lease_duration",
                      "avoid_ros_namespace_conventions"}
    (f,) = m["files"]
    assert f == {"path": "meta_0.mcap", "starting_time": {"nanoseconds_since_epoch": T0},
                 "duration": {"nanoseconds": 1004}, "message_count": 30}


def test_periodic_metadata_while_recording(tmp_path):
    p = tmp_path / "periodic"
    w = BagWriter(p, flush_interval_s=0.01)
    w.add_topic("/joint_states", JointState)
    for i in range(20):
        w.write("/joint_states", js(i), T0 + i)
        time.sleep(0.002)
    m = load_meta(p)
    assert m["custom_data"][bag.STATUS_KEY] == "incomplete"
    assert 0 < m["message_count"] <= 20
    # explicit flush: everything written so far is on disk and counted
    w.flush()
    assert load_meta(p)["message_count"] == 20
    w.close()
    assert load_meta(p)["custom_data"][bag.STATUS_KEY] == "complete"


def test_mcap_schema_channel_profile(tmp_path):
    from mcap.reader import make_reader

    p = write_js_bag(tmp_path / "schema", 3)
    with open(mcap_file(p), "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    (schema,) = summary.schemas.values()
    assert schema.name == "sensor_msgs/msg/JointState"
    assert schema.encoding == "ros2msg"
    text = schema.data.decode()
    sep = "=" * 80
    assert f"\n{sep}\nMSG: std_msgs/Header\n" in text
    assert f"\n{sep}\nMSG: builtin_interfaces/Time\n" in text
    assert text.startswith((Path(sys.prefix) / "share/sensor_msgs/msg/JointState.msg")
                           .read_text().rstrip("\n"))
    (ch,) = summary.channels.values()
    assert ch.message_encoding == "cdr" and ch.topic == "/joint_states"
    qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
    assert qos[0]["reliability"] == "reliable"
    assert ch.metadata["topic_type_hash"] == bag.type_description_hash(JointState)
    assert summary.statistics.message_count == 3


def test_message_definition_errors():
    with pytest.raises(bag.MessageDefinitionError, match="no_such_pkg/msg/Foo.msg"):
        bag.message_definition("no_such_pkg/msg/Foo")
    with pytest.raises(ValueError):
        bag.normalize_type("not a type")
    assert bag.normalize_type("std_msgs/String") == "std_msgs/msg/String"
    assert bag.normalize_type(JointState) == "sensor_msgs/msg/JointState"


# --------------------------------------------------------------------------- exact CDR length

_floats = st.lists(st.floats(allow_nan=False, width=64), max_size=5)
_names = st.lists(st.text(alphabet="abcxyz_", max_size=9), max_size=4)


@settings(max_examples=150, deadline=None)
@given(names=_names, pos=_floats, vel=_floats, eff=_floats,
       frame=st.text(alphabet="abc/", max_size=11), sec=st.integers(0, 2**31 - 1))
def test_trimmed_cdr_matches_rosbags_for_joint_state(names, pos, vel, eff, frame, sec):
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    m = JointState(name=names, position=pos, velocity=vel, effort=eff)
    m.header.frame_id = frame
    m.header.stamp.sec = sec
    raw = serialize_message(m)
    trimmed = bag.cdr_trimmer(JointState)(raw)
    assert raw.startswith(trimmed) and len(raw) - len(trimmed) <= 16
    assert deserialize_message(trimmed, JointState) == m
    dec = ts.deserialize_cdr(trimmed, "sensor_msgs/msg/JointState")  # strict about the length
    assert list(dec.name) == names and list(dec.effort) == eff and dec.header.frame_id == frame
    ref = ts.serialize_cdr(dec, "sensor_msgs/msg/JointState")
    assert len(ref) - 3 <= len(trimmed) <= len(ref)


def test_trimmed_cdr_other_shapes():
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Bool, Empty, Float64MultiArray, MultiArrayDimension

    ts = get_typestore(Stores.ROS2_JAZZY)
    fma = Float64MultiArray(data=[1.0, 2.0])
    fma.layout.dim = [MultiArrayDimension(label="x", size=2, stride=2)]
    samples = [Imu(), Bool(data=True), Empty(), fma,
               PoseArray(poses=[Pose(), Pose()]), String(data="abc")]
    if HAVE_IFACES:
        samples += [Transition(state=[], action=[1.0], next_state=[], done=True),
                    EpisodeEvent(event=1, episode_id=3)]
    for m in samples:
        cls = type(m)
        trim = bag.cdr_trimmer(cls)
        assert trim is not None, cls
        data = trim(serialize_message(m))
        assert deserialize_message(data, cls) == m
        typ = bag.normalize_type(cls)
        if typ.startswith("mce_irl_interfaces/"):
            ts.register(get_types_from_msg(bag.message_definition(cls), typ))
        ts.deserialize_cdr(data, typ)  # raises on a length mismatch


# --------------------------------------------------------------------------- independent readers


def test_rosbags_anyreader_decodes_from_embedded_schema(tmp_path):
    from rosbags.highlevel import AnyReader

    p = write_js_bag(tmp_path / "rosbags", 120, chunk_size=4096)
    with AnyReader([p]) as r:
        assert {c.topic: c.msgtype for c in r.connections} == \
            {"/joint_states": "sensor_msgs/msg/JointState"}
        got = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages()]
        assert r.message_count == 120
    assert [float(m.position[0]) for m in got] == [float(i) for i in range(120)]
    assert got[5].name == ["j5", "k"] and got[5].header.stamp.sec == 5


def test_mcap_ros2_decoder_reads_it(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    p = write_js_bag(tmp_path / "mcapros2", 50)
    with open(mcap_file(p), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = [(ch.topic, m.log_time, d) for _, ch, m, d in reader.iter_decoded_messages()]
    assert [t for _, t, _ in got] == [T0 + i * 1000 for i in range(50)]
    assert [list(d.position) for _, _, d in got] == [[float(i), -1.5] for i in range(50)]
    assert got[3][2].header.frame_id == "base"


@needs_ifaces
def test_custom_interfaces_round_trip_and_independent_readers(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    p = tmp_path / "custom"
    with BagWriter(p) as w:
        for ep in range(3):
            w.write("/episode_events", EpisodeEvent(event=EpisodeEvent.START, episode_id=ep),
                    T0 + ep * 100)
            for s in range(4):
                tr = Transition(episode_id=ep, step=s, state=[float(s)], action=[1.0],
                                next_state=[float(s + 1)], reward=0.5, done=(s == 3))
                w.write("/transitions", tr, T0 + ep * 100 + s + 1)
            end = EpisodeEvent.END if ep < 2 else EpisodeEvent.TRUNCATED
            w.write("/episode_events", EpisodeEvent(event=end, episode_id=ep, steps=4),
                    T0 + ep * 100 + 50)
    with BagReader(p) as r:
        trs = [m.msg for m in r.messages("/transitions")]
    assert len(trs) == 12 and trs[7] == Transition(episode_id=1, step=3, state=[3.0],
                                                   action=[1.0], next_state=[4.0], reward=0.5,
                                                   done=True)
    bi = bag.info(p)
    assert bi.episodes == 3 and bi.complete
    topics = {t.name: t for t in bi.topics}
    assert topics["/transitions"].type == "mce_irl_interfaces/msg/Transition"
    assert topics["/transitions"].type_description_hash.startswith("RIHS01_")

    # rosbags: custom types decoded only from the embedded schemas (and hashes checked)
    with AnyReader([p]) as ar:
        conns = [c for c in ar.connections if c.topic == "/transitions"]
        dec = [ar.deserialize(raw, c.msgtype) for c, _, raw in ar.messages(connections=conns)]
    assert [int(d.step) for d in dec] == [0, 1, 2, 3] * 3
    assert bool(dec[3].done) and list(dec[3].next_state) == [4.0]

    with open(mcap_file(p), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        ev = [d.event for _, ch, _, d in reader.iter_decoded_messages(topics=["/episode_events"])]
    assert ev == [0, 1, 0, 1, 0, 2]


# --------------------------------------------------------------------------- append / split


def test_append_mode_creates_next_file_and_reads_all(tmp_path):
    p = write_js_bag(tmp_path / "app", 100)
    with BagWriter(p, mode="a") as w:
        assert w.current_file == p / "app_1.mcap"
        w.add_topic("/chatter", String)
        for i in range(100, 150):
            w.write("/joint_states", js(i), T0 + i * 1000)
        w.write("/chatter", String(data="second"), T0 + 5)
    assert (p / "app_1.mcap").is_file()
    m = load_meta(p)
    assert m["relative_file_paths"] == ["app_0.mcap", "app_1.mcap"]
    assert [f["message_count"] for f in m["files"]] == [100, 51]
    assert m["message_count"] == 151
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in m["topics_with_message_count"]}
    assert counts == {"/joint_states": 150, "/chatter": 1}
    with BagReader(p, strict=True) as r:
        allm = list(r.messages())
        assert positions(r) == list(range(150))
    # log-time order across files: the /chatter message sorts near the start
    assert allm[1].topic == "/chatter"
    assert bag.info(p).complete


def test_new_file_split(tmp_path):
    p = tmp_path / "split"
    with BagWriter(p) as w:
        w.add_topic("/joint_states", JointState)
        for i in range(30):
            w.write("/joint_states", js(i), T0 + i)
            if i in (9, 19):
                assert w.new_file().name == f"split_{(i + 1) // 10}.mcap"
    m = load_meta(p)
    assert m["relative_file_paths"] == [f"split_{i}.mcap" for i in range(3)]
    assert [f["message_count"] for f in m["files"]] == [10, 10, 10]
    with BagReader(p) as r:
        assert positions(r) == list(range(30))


def test_max_file_size_auto_split(tmp_path):
    p = tmp_path / "auto"
    with BagWriter(p, chunk_size=1024, flush_interval_s=None, max_file_size=8 * 1024) as w:
        w.add_topic("/joint_states", JointState)
        for i in range(400):
            w.write("/joint_states", js(i), T0 + i)
            if i % 50 == 49:
                w.flush()
    m = load_meta(p)
    assert len(m["relative_file_paths"]) > 1
    with BagReader(p, strict=True) as r:
        assert positions(r) == list(range(400))


# --------------------------------------------------------------------------- errors


def test_missing_bag_and_bad_paths(tmp_path):
    with pytest.raises(BagNotFoundError, match="nope"):
        BagReader(tmp_path / "nope")
    with pytest.raises(BagNotFoundError):
        bag.info(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagMetadataError, match="no .mcap files"):
        BagReader(empty)
    notmcap = tmp_path / "x.mcap"
    notmcap.write_bytes(b"hello world, not an mcap")
    with pytest.raises(BagFormatError, match="x.mcap.*bad magic"):
        BagReader(notmcap)


def test_writer_refuses_existing_bag(tmp_path):
    p = write_js_bag(tmp_path / "exists", 2)
    with pytest.raises(BagExistsError, match="mode='a'"):
        BagWriter(p)


def test_invalid_or_missing_metadata_falls_back_to_scan(tmp_path):
    p = write_js_bag(tmp_path / "nometa", 40)
    (p / "metadata.yaml").write_text("rosbag2_bagfile_information: [this is: not valid")
    with pytest.warns(BagWarning, match="not valid YAML.*falling back"):
        r = BagReader(p)
    with r:
        assert positions(r) == list(range(40))
    (p / "metadata.yaml").unlink()
    with pytest.warns(BagWarning, match="metadata.yaml: missing"):
        r = BagReader(p)
    with r:
        assert r.topics["/joint_states"].type == "sensor_msgs/msg/JointState"
        assert r.topics["/joint_states"].qos[0]["history"] == "keep_last"
    bi = bag.info(p)
    assert not bi.complete and bi.message_count == 40
    rep = bag.repair(p)
    assert rep.metadata_rewritten and bag.info(p).complete
    assert load_meta(p)["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"][0]["reliability"] == "reliable"


def test_metadata_never_unsafe_loaded(tmp_path):
    p = write_js_bag(tmp_path / "evil", 5)
    (p / "metadata.yaml").write_text("rosbag2_bagfile_information: !!python/object/apply:os.system"
                                     " ['echo pwned']\n")
    with pytest.warns(BagWarning, match="not valid YAML"):
        r = BagReader(p)
    r.close()


def test_metadata_missing_field_and_missing_file(tmp_path):
    p = write_js_bag(tmp_path / "mf", 5)
    doc = yaml.safe_load((p / "metadata.yaml").read_text())
    bad = dict(doc["rosbag2_bagfile_information"])
    del bad["storage_identifier"]
    (p / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": bad}))
    with pytest.warns(BagWarning, match="missing field 'storage_identifier'"):
        BagReader(p).close()
    doc["rosbag2_bagfile_information"]["relative_file_paths"].append("mf_7.mcap")
    (p / "metadata.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(BagFileMissingError, match="mf_7.mcap"):
        BagReader(p)


def test_unknown_message_type(tmp_path):
    from rclpy.serialization import serialize_message

    p = tmp_path / "unknown"
    with BagWriter(p) as w:
        w.add_topic("/weird", "no_such_pkg/msg/Thing", msgdef="string data\n")
        w.write("/weird", serialize_message(String(data="abc")), T0)
    with BagReader(p) as r:
        (raw,) = list(r.raw_messages())
        assert raw.msgtype == "no_such_pkg/msg/Thing"
        with pytest.raises(UnknownMessageTypeError, match="no_such_pkg/msg/Thing.*/weird|/weird.*"
                                                          "no_such_pkg/msg/Thing"):
            next(r.messages())
    with pytest.raises(BagError, match="not added"):
        with BagWriter(tmp_path / "u2") as w:
            w.write("/x", b"\x00\x01\x00\x00", T0)


def test_message_size_limits(tmp_path):
    p = tmp_path / "big"
    with BagWriter(p) as w:
        w.write("/chatter", String(data="x" * 5000), T0)
        with pytest.raises(MessageTooLargeError):
            w.max_message_size = 100
            w.write("/chatter", String(data="y" * 5000), T0 + 1)
    with BagReader(p, max_message_size=1000) as r:
        with pytest.raises(MessageTooLargeError, match="big_0.mcap.*5.*bytes"):
            list(r.raw_messages())
    with BagReader(p) as r:
        assert len(list(r.messages())[0].msg.data) == 5000


def test_wrong_message_type_and_closed_writer(tmp_path):
    w = BagWriter(tmp_path / "wt")
    w.add_topic("/joint_states", JointState)
    with pytest.raises(TypeError):
        w.write("/joint_states", String(data="no"), T0)
    with pytest.raises(BagError, match="already recorded"):
        w.add_topic("/joint_states", String)
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/joint_states", js(0), T0)


# --------------------------------------------------------------------------- lone mcap / CLI


def test_lone_mcap_file(tmp_path):
    p = write_js_bag(tmp_path / "lone", 20)
    with BagReader(mcap_file(p)) as r:
        assert r.complete and positions(r) == list(range(20))
    bi = bag.info(mcap_file(p))
    assert bi.complete and bi.message_count == 20


def test_info_main_and_repair_main(tmp_path, capsys):
    p = write_js_bag(tmp_path / "cli", 10)
    assert bag_tools.info_main([str(p)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/joint_states" in out and "sensor_msgs/msg/JointState" in out
    assert bag_tools.info_main([str(p), "--json"]) == 0
    assert '"message_count": 10' in capsys.readouterr().out
    assert bag_tools.info_main([str(tmp_path / "nothing")]) == 1
    assert "bag not found" in capsys.readouterr().err
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"garbage!" * 10)
    assert bag_tools.info_main([str(bad)]) == 1
    assert "bad magic" in capsys.readouterr().err

    with open(mcap_file(p), "r+b") as fh:
        fh.truncate(mcap_file(p).stat().st_size - 100)
    assert bag_tools.info_main([str(p), "--strict"]) == 2
    assert "INCOMPLETE" in capsys.readouterr().out
    assert bag_tools.repair_main([str(p), "--dry-run"]) == 0
    assert "rewritten" in capsys.readouterr().out
    assert bag_tools.repair_main([str(p)]) == 0
    assert "10 messages salvaged" in capsys.readouterr().out
    assert bag_tools.info_main([str(p), "--strict", "--verify"]) == 0
    assert bag_tools.repair_main([str(tmp_path / "nothing")]) == 1


def test_console_entry_runs_as_module(tmp_path):
    p = write_js_bag(tmp_path / "mod", 3)
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    res = subprocess.run([sys.executable, "-m", "mce_irl_ros.cli.bag_tools", "info", str(p)], cwd=REPO,
                         env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "Messages:   3" in res.stdout


def test_message_count_is_stable_across_close_and_split(tmp_path):
    from std_msgs.msg import String
    w = BagWriter(tmp_path / "b")
    for i in range(5):
        w.write("/s", String(data=str(i)), i + 1)
    w.new_file()
    w.write("/s", String(data="x"), 10)
    assert w.message_count == 6
    w.close()
    assert w.message_count == 6
    assert bag.info(tmp_path / "b").message_count == 6
