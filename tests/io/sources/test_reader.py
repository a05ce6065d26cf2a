"""read_source on bags written by rosbags' own writer: JointState 100 Hz + Twist 20 Hz on
separate topics (joints in another order than the spec, no markers: pauses), MCAP, SQLite3 and
ROS 1; pairing, clocks, episodes and the counted skips."""
import math
import sqlite3

import numpy as np
import pytest

from mce_irl_ros.io.bag import BagError
from mce_irl_ros.io.sources import SourceError, foreign_bag_info, format_report, read_source
from tests.io.sources._bags import S, msb, spec, tree_digest, write_robot_bag


@pytest.fixture(scope="module", params=["mcap", "sqlite3", "ros1"])
def robot_bag(request, tmp_path_factory):
    name = "robot.bag" if request.param == "ros1" else "robot"
    return write_robot_bag(tmp_path_factory.mktemp(request.param) / name, request.param)


def _expected_episode(e):
    k = np.arange(11)
    st = np.stack([0.1 * k, 0.2 * k, np.ones(11), 2 * np.ones(11)], axis=1)
    return st[:-1], np.stack([np.full(10, float(e)), 0.1 * k[:-1]], axis=1), st[1:]


def test_100hz_joint_state_and_20hz_twist_resampled(robot_bag):
    before = tree_digest(robot_bag)
    res = read_source(spec(), robot_bag)
    c, rep = res.columns, res.report
    assert len(c) == 30 and rep.n_episodes == 3 and rep.lengths() == [10, 10, 10]
    for e in range(3):
        m = c.episode_id == e
        s, a, ns = _expected_episode(e)
        np.testing.assert_allclose(c.state[m], s, atol=1e-12)
        np.testing.assert_allclose(c.action[m], a, atol=1e-12)
        np.testing.assert_allclose(c.next_state[m], ns, atol=1e-12)
        assert c.step[m].tolist() == list(range(10))
        assert c.truncated[m].tolist() == [False] * 9 + [True] and not c.done[m].any()
    assert np.isnan(c.reward).all() and (c.bag == 0).all() and set(c.topic) == {"arm"}
    assert c.stamp_ns[0] == S and c.stamp_ns[10] == 3 * S
    b = rep.bags[0]
    js, _, tw = b.topics
    assert js.messages == 303 and js.samples == 303 and js.unpaired_ticks == 0
    assert tw.messages == 63 and tw.stamp_fallback == 63     # Twist has no header: log time
    assert b.gaps["count"] == 2 and b.gaps["largest_s"] == pytest.approx(1.0)
    assert [d["label"] for d in rep.state][0] == "/joint_states:position[a]"
    assert rep.state[1]["max"] == pytest.approx(1.8) and rep.action[0]["max"] == 2.0
    assert "3 episodes, 30 transitions" in format_report(rep)
    assert tree_digest(robot_bag) == before          # opened read-only


def test_driver_ticks_and_nearest_pairing(robot_bag):
    c = read_source(spec(timing={"rate_hz": 0.0}), robot_bag).columns
    assert len(c) == 300                                  # 101 JointStates per episode
    np.testing.assert_allclose(c.action[:6, 1], [0, 0, 0, 0, 0, 0.05])   # held 20 Hz command
    r = read_source(spec(timing={"pairing": "nearest", "tolerance_s": 0.004, "rate_hz": 40.0}),
                    robot_bag)
    tw = r.report.bags[0].topics[2]
    # ticks every 25 ms: the 20 Hz command is within 4 ms of every other tick only (20 of 41
    # per episode), so no two consecutive ticks pair: no transition, nothing guessed
    assert tw.unpaired_ticks == 60 and len(r.columns) == 0 and r.report.n_episodes == 0


def test_windows_min_steps_and_bag_rule(tmp_path):
    bag = write_robot_bag(tmp_path / "b")
    r = read_source(spec(episodes={"window_steps": 4}), bag)
    assert r.report.lengths() == [4] * 6 and r.report.bags[0].window_remainder == 6
    r = read_source(spec(episodes={"min_steps": 11}), bag)
    assert r.report.n_episodes == 0 and r.report.bags[0].short == 3
    r = read_source(spec(episodes={"by": "bag"}), bag)
    # one episode over the pauses: the held values are older than nothing -> still paired
    assert r.report.n_episodes == 1
    r = read_source(spec(episodes={"by": "bag"}, timing={"tolerance_s": 0.2}), bag)
    assert r.report.n_episodes == 3 and r.report.bags[0].splits == 2   # split in the pauses


def test_missing_topic_and_field_errors_list_what_the_bag_has(tmp_path):
    bag = write_robot_bag(tmp_path / "b")
    with pytest.raises(SourceError, match=r"no topic '/odom' \(topics: /cmd_vel "
                                          r"\(geometry_msgs/msg/Twist\), /joint_states"):
        read_source(spec(action=[{"topic": "/odom", "fields": ["x"]}]), bag)
    with pytest.raises(SourceError, match="Vector3 has no field 'q'.*fields of "
                                          "geometry_msgs/msg/Vector3: x, y, z"):
        read_source(spec(action=[{"topic": "/cmd_vel", "fields": ["linear.q"]}]), bag)
    with pytest.raises(SourceError, match="fields of geometry_msgs/msg/Twist: linear, angular; "
                                          "aliases: vx"):
        read_source(spec(action=[{"topic": "/cmd_vel", "fields": ["speed"]}]), bag)
    with pytest.raises(SourceError, match="expects type nav_msgs/msg/Odometry"):
        read_source(spec(action=[{"topic": "/cmd_vel", "type": "nav_msgs/msg/Odometry",
                                  "fields": ["x"]}]), bag)
    with pytest.raises(SourceError, match="JointState-like"):
        read_source(spec(action=[{"topic": "/cmd_vel", "field": "effort", "joints": ["a"]}]), bag)
    with pytest.raises(BagError, match="does not exist"):
        read_source(spec(), tmp_path / "nope")


def test_missing_joints_backwards_stamps_and_nan_are_counted(tmp_path):
    ts = msb.typestore()
    msgs = []
    for i in range(21):                       # 20 Hz JointState and Twist, one episode of 1 s
        t = S + i * 50_000_000
        names, pos = (["a", "b"], [i * 0.05, 0.0])
        if i == 5:
            names, pos = ["b"], [0.0]             # joint a missing
        if i == 9:
            pos = [math.nan, 0.0]
        stamp = t - 200_000_000 if i == 14 else t   # goes backwards
        msgs.append(("/joint_states", t, msb.joint_state(ts, stamp, names, pos, [0.0] * len(pos))))
        msgs.append(("/cmd_vel", t, msb.twist(ts, 1.0, 0.0)))
    msb.write_bag(tmp_path / "b", "mcap", {"/joint_states": "sensor_msgs/msg/JointState",
                                          "/cmd_vel": "geometry_msgs/msg/Twist"}, msgs, ts)
    r = read_source(spec(timing={"rate_hz": 0.0}), tmp_path / "b")
    js = r.report.bags[0].topics[0]
    assert js.missing == 1 and js.backwards == 1 and js.nonfinite == 1
    assert js.samples == 19
    # ticks at the JointState samples; the NaN one is dropped: runs 0-4,6-8 | 10-13,15-20
    assert r.report.bags[0].splits == 1 and np.isfinite(r.columns.state).all()
    assert r.report.lengths() == [7, 9]
    from mce_irl_ros.cli.bag_check import problems
    found = "\n".join(problems(r.report))
    assert "1 NaN/inf samples" in found and "1 samples going backwards" in found


def test_joint_missing_from_every_message_is_reported(tmp_path):
    bag = write_robot_bag(tmp_path / "b")
    r = read_source(spec(state=[{"topic": "/joint_states", "field": "position",
                                 "joints": ["a", "c"]}]), bag)
    assert r.report.n_episodes == 0 and r.report.bags[0].topics[0].missing == 303
    assert "none of its 303 messages has the values" in format_report(r.report)


@pytest.mark.parametrize("marker_type", ["std_msgs/msg/Bool", "std_msgs/msg/Empty"])
def test_marker_episodes(tmp_path, marker_type):
    ts = msb.typestore()
    from tests.io.sources._bags import robot_messages
    msgs = robot_messages(ts, episodes=2, gap_s=0.05)      # no usable pause
    T = ts.types[marker_type]
    for t0 in (S, S + 1_050_000_000):
        if marker_type.endswith("Bool"):
            msgs += [("/episode", t0, T(data=True)), ("/episode", t0 + S, T(data=False))]
        else:
            msgs.append(("/episode", t0, T(structure_needs_at_least_one_member=0)))
    msgs.sort(key=lambda m: m[1])
    msb.write_bag(tmp_path / "b", "sqlite3", {"/joint_states": "sensor_msgs/msg/JointState",
                                             "/cmd_vel": "geometry_msgs/msg/Twist",
                                             "/episode": marker_type}, msgs, ts)
    r = read_source(spec(episodes={"by": "marker", "marker_topic": "/episode"}), tmp_path / "b")
    assert r.report.lengths() == [10, 10]
    c = r.columns
    if marker_type.endswith("Bool"):
        assert c.done.sum() == 2 and not c.truncated.any()     # closed by false: done
    else:
        assert not c.done.any() and c.truncated.sum() == 2
    assert r.report.bags[0].topics[-1].entry == "marker"


def test_odometry_and_cmd_vel(tmp_path):
    ts = msb.typestore()
    msgs = []
    for i in range(31):
        t = S + i * 100_000_000
        yaw = -3.0 + 0.2 * i
        msgs.append(("/odom", t + 1000, msb.odometry(ts, t, 0.1 * i, -0.1 * i, yaw, vx=0.5)))
        msgs.append(("/cmd_vel", t, msb.twist(ts, 0.5, 0.0, wz=0.2 * i)))
    msb.write_bag(tmp_path / "o", "mcap", {"/odom": "nav_msgs/msg/Odometry",
                                          "/cmd_vel": "geometry_msgs/msg/Twist"}, msgs, ts)
    s = spec(state=[{"topic": "/odom", "fields": ["x", "y", "yaw", "twist.twist.linear.x"]}],
             action=[{"topic": "/cmd_vel", "fields": ["vx", "angular.z"]}],
             timing={"clock": "header", "rate_hz": 0.0}, episodes={"by": "bag"})
    c = read_source(s, tmp_path / "o").columns
    assert len(c) == 30
    i = np.arange(30)
    np.testing.assert_allclose(c.state[:, 0], 0.1 * i, atol=1e-12)
    np.testing.assert_allclose(c.state[:, 2], -3.0 + 0.2 * i, atol=1e-9)    # yaw from quaternion
    np.testing.assert_allclose(c.action, np.stack([np.full(30, 0.5), 0.2 * i], 1), atol=1e-12)
    assert c.stamp_ns[1] - c.stamp_ns[0] == 100_000_000 and c.stamp_ns[0] == S   # header stamps


def test_arrays_joy_and_effort(tmp_path):
    ts = msb.typestore()
    T = ts.types
    msgs = []
    for i in range(11):
        t = S + i * 100_000_000
        msgs.append(("/arr", t, T["std_msgs/msg/Float64MultiArray"](
            layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
            data=np.array([i, 2.0 * i, 3.0 * i]))))
        msgs.append(("/joy", t, T["sensor_msgs/msg/Joy"](header=msb.header(ts, t),
                                                         axes=np.array([0.5, -0.5], np.float32),
                                                         buttons=np.array([], np.int32))))
        msgs.append(("/js", t, msb.joint_state(ts, t, ["a"], [0.0], [0.0], [7.0])))
    msb.write_bag(tmp_path / "a", "mcap", {"/arr": "std_msgs/msg/Float64MultiArray",
                                          "/joy": "sensor_msgs/msg/Joy",
                                          "/js": "sensor_msgs/msg/JointState"}, msgs, ts)
    s = spec(state=[{"topic": "/arr", "fields": ["data[1:3]"]}],
             action=[{"topic": "/joy", "fields": ["axes[1]"], "scale": 2.0},
                     {"topic": "/js", "field": "effort", "joints": ["a"]}],
             timing={"clock": "log", "rate_hz": 0.0}, episodes={"by": "bag"})
    c = read_source(s, tmp_path / "a").columns
    np.testing.assert_allclose(c.state[3], [6.0, 9.0])
    np.testing.assert_allclose(c.action[0], [-1.0, 7.0])
    with pytest.raises(SourceError, match="is an array: index it"):
        read_source(spec(state=[{"topic": "/arr", "fields": ["data"]}]), tmp_path / "a")


def test_definitions_stored_in_the_bag(tmp_path):
    from rosbags.typesys import get_types_from_msg
    ts = msb.typestore()
    ts.register(get_types_from_msg("float64 a\nfloat64[] b\n", "my_pkg/msg/Custom"))
    C = ts.types["my_pkg/msg/Custom"]
    msgs = [("/c", S + i * 10**8, C(a=float(i), b=np.array([i, -i], np.float64)))
            for i in range(5)]
    msb.write_bag(tmp_path / "c", "sqlite3", {"/c": "my_pkg/msg/Custom"}, msgs, ts)
    s = spec(state=[{"topic": "/c", "fields": ["a", "b[1]"]}],
             action=[{"topic": "/c", "fields": ["b[0]"]}],
             timing={"clock": "header", "rate_hz": 0.0}, episodes={"by": "bag"})
    c = read_source(s, tmp_path / "c").columns     # the reader's typestore knows nothing of it
    np.testing.assert_allclose(c.state[:, 1], -np.arange(4.0))
    db = next((tmp_path / "c").glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    with pytest.raises(SourceError, match="my_pkg/msg/Custom, whose definition the bag does "
                                          "not store"):
        read_source(s, tmp_path / "c")
    info = foreign_bag_info(tmp_path / "c")
    assert info["topics"][0]["definition_stored"] is False


def test_standard_type_without_definition_uses_jazzy(tmp_path):
    bag = write_robot_bag(tmp_path / "b", "sqlite3")
    con = sqlite3.connect(next(bag.glob("*.db3")))
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    r = read_source(spec(), bag)
    assert len(r.columns) == 30
    assert any("standard ROS 2 Jazzy definition" in n for n in r.report.bags[0].notes)


def test_damaged_bags_never_traceback(tmp_path):
    ts = msb.typestore()
    msgs = [("/joint_states", S + i * 10**7, msb.joint_state(ts, S + i * 10**7, ["a", "b"],
                                                             [i, i], [0, 0])) for i in range(3000)]
    msgs += [("/cmd_vel", S + i * 10**7, msb.twist(ts)) for i in range(3000)]
    msgs.sort(key=lambda m: m[1])
    conns = {"/joint_states": "sensor_msgs/msg/JointState", "/cmd_vel": "geometry_msgs/msg/Twist"}
    msb.write_bag(tmp_path / "d", "mcap", conns, msgs, ts)
    f = next((tmp_path / "d").glob("*.mcap"))
    data = bytearray(f.read_bytes())
    n = len(data)
    data[n // 2:n // 2 + 2000] = b"\xff" * 2000         # a chunk damaged part-way
    f.write_bytes(bytes(data))
    r = read_source(spec(episodes={"by": "bag"}), tmp_path / "d")
    assert r.report.bags[0].damage.startswith("reading stopped after")
    assert "DAMAGED" in format_report(r.report)
    f.write_bytes(bytes(data[: n // 3]))                  # truncated: rosbags cannot open it
    with pytest.raises(BagError, match="cannot read"):
        read_source(spec(), tmp_path / "d")


def test_foreign_bag_info(robot_bag):
    info = foreign_bag_info(robot_bag)
    t = {x["topic"]: x for x in info["topics"]}
    assert t["/joint_states"]["count"] == 303 and t["/cmd_vel"]["type"] == "geometry_msgs/msg/Twist"
    assert t["/joint_states"]["definition_stored"] and info["messages"] == 366
    assert info["storage"] in ("mcap", "sqlite3", "ros1") and info["duration_s"] == pytest.approx(5.0)


def test_buffers_hold_about_one_episode_whatever_the_bag_length(tmp_path):
    peaks = {}
    for n in (4, 32):
        bag = write_robot_bag(tmp_path / f"b{n}", "mcap", episodes=n, seconds=0.5, gap_s=0.6)
        r = read_source(spec(), bag)
        assert r.report.n_episodes == n and r.report.lengths() == [5] * n
        peaks[n] = r.report.bags[0].peak_buffered
    assert peaks[32] == peaks[4] and peaks[32] < 32 * 51 / 4     # not the bag's 1,632 samples


def test_hold_never_takes_a_sample_from_the_episode_before(tmp_path):
    ts = msb.typestore()
    from tests.io.sources._bags import robot_messages
    msgs = [m for m in robot_messages(ts, episodes=2)
            if not (m[0] == "/cmd_vel" and 2 * S <= m[1] < 3_200_000_000)]   # ep 1 starts late
    msb.write_bag(tmp_path / "b", "mcap", {"/joint_states": "sensor_msgs/msg/JointState",
                                          "/cmd_vel": "geometry_msgs/msg/Twist"}, msgs, ts)
    r = read_source(spec(), tmp_path / "b")
    c = r.columns
    assert r.report.lengths() == [10, 8]            # ticks 0, 0.1 of episode 1: no command yet
    assert (c.action[c.episode_id == 1, 0] == 1.0).all()
    assert r.report.bags[0].topics[2].unpaired_ticks == 2


def test_episode_event_markers_from_the_definition_in_the_bag(tmp_path):
    from pathlib import Path

    from rosbags.typesys import get_types_from_msg
    ts = msb.typestore()
    root = Path(__file__).resolve().parents[3]
    text = (root / "msg_specs/mce_irl_interfaces/msg/EpisodeEvent.msg").read_text()
    ts.register(get_types_from_msg(text, "mce_irl_interfaces/msg/EpisodeEvent"))
    EV = ts.types["mce_irl_interfaces/msg/EpisodeEvent"]
    from tests.io.sources._bags import robot_messages
    msgs = robot_messages(ts, episodes=3, gap_s=0.05)
    events = [(0, S), (1, 2 * S), (0, S + 1_050_000_000), (2, S + 1_550_000_000)]
    for ev, t in events:
        msgs.append(("/episode_event", t, EV(header=msb.header(ts, t), event=ev, episode_id=0,
                                             steps=0, episode_return=math.nan, seed=0)))
    msgs.sort(key=lambda m: m[1])
    msb.write_bag(tmp_path / "e", "mcap", {"/joint_states": "sensor_msgs/msg/JointState",
                                          "/cmd_vel": "geometry_msgs/msg/Twist",
                                          "/episode_event": "mce_irl_interfaces/msg/EpisodeEvent"},
                  msgs, ts)
    r = read_source(spec(episodes={"by": "marker", "marker_topic": "/episode_event"}),
                    tmp_path / "e")
    # START 1.0 .. END 2.0 (done); START 2.05 .. TRUNCATED 2.55; the third episode has no START
    assert r.report.lengths() == [10, 5] and r.columns.done.sum() == 1
    assert r.report.bags[0].outside_episodes > 0
