"""io.sources.live: the messages of a bag written by rosbags' own writer, fed one by one to a
LiveAssembler (as the learner's live subscriptions do), give exactly read_source's transitions
of that bag -- values, episode ids, steps, stamps -- and the same counts (unpaired ticks,
splits, dropped runs, skips), for every timing, pairing and episode rule; and they come out
while the messages come, not at the end."""
import math

import numpy as np
import pytest

from mce_irl_ros.io.sources import read_source
from mce_irl_ros.io.sources.foreign import ForeignBag
from mce_irl_ros.io.sources.live import LiveAssembler
from mce_irl_ros.io.sources.spec import SourceError, load_spec
from tests.io.sources._bags import S, msb, robot_messages, spec, write_robot_bag

JS, TW = "sensor_msgs/msg/JointState", "geometry_msgs/msg/Twist"


def feed(spec_, path, *, advance_ns=0, **kw):
    """(transitions, report, transitions out before finish()) of the bag's messages;
    ``advance_ns``: the receive clock is moved that far past the last message first."""
    sp = load_spec(spec_)
    out, t_log = [], 0
    with ForeignBag(path) as fb:
        types = {t: fb.msgtype(t, t) for t in sp.topics()}
        asm = LiveAssembler(sp, types, fb.typestore, **kw)
        for topic, _type, t_log, msg in fb.messages(sp.topics()):
            out += asm.add(topic, msg, t_log)
        if advance_ns:
            out += asm.advance(t_log + advance_ns)
        early = len(out)
        out += asm.finish()
    return out, asm.report, early


def assert_same(spec_, path, **kw):
    res = read_source(spec_, path)
    c, b = res.columns, res.report.bags[0]
    got, rep, early = feed(spec_, path, **kw)
    assert len(got) == len(c), (len(got), len(c))
    if got:
        for name in ("state", "action", "next_state"):
            arr = np.stack([getattr(t, name) for t in got])
            np.testing.assert_array_equal(arr, getattr(c, name), err_msg=name)   # bit-exact
        assert [t.episode_id for t in got] == c.episode_id.tolist()
        assert [t.step for t in got] == c.step.tolist()
        assert [t.stamp_ns for t in got] == c.stamp_ns.tolist()
    for x, y in zip(rep.topics, b.topics):
        assert (x.topic, x.entry, x.messages, x.samples, x.missing, x.backwards,
                x.stamp_fallback, x.nonfinite, x.unpaired_ticks) == (
                y.topic, y.entry, y.messages, y.samples, y.missing, y.backwards,
                y.stamp_fallback, y.nonfinite, y.unpaired_ticks), (x, y)
    for key in ("ticks", "transitions", "splits", "short", "window_remainder", "gaps",
                "outside_episodes"):
        assert getattr(rep, key) == getattr(b, key), key
    assert _episodes(rep) == _episodes(b)
    return got, early


def _episodes(report):     # dicts or the report's episode records: their fields
    return [{k: e[k] for k in ("id", "steps", "start_s", "duration_s", "ending")}
            for e in report.episodes]


@pytest.fixture(scope="module")
def robot_bag(tmp_path_factory):
    return write_robot_bag(tmp_path_factory.mktemp("live") / "robot", "mcap", episodes=4)


@pytest.mark.parametrize("changes", [
    {},                                                            # header clock, 10 Hz, hold
    {"timing": {"clock": "log", "rate_hz": 10.0, "pairing": "hold", "tolerance_s": 0.06}},
    {"timing": {"rate_hz": 0.0}},                                  # ticks at the JointStates
    {"timing": {"pairing": "nearest", "tolerance_s": 0.03, "rate_hz": 40.0}},
    {"episodes": {"window_steps": 4}},
    {"episodes": {"min_steps": 11}},
    {"episodes": {"by": "bag"}, "timing": {"tolerance_s": 0.2}},   # split in the pauses
], ids=["header", "log", "driver", "nearest", "windows", "min-steps", "bag-split"])
def test_live_equals_read_source(robot_bag, changes):
    got, early = assert_same(spec(**changes), robot_bag)
    if len(got) > 20 and "by" not in changes.get("episodes", {}):
        assert early >= len(got) - 10, (early, len(got))   # all but the last episode's end


def test_log_clock_transitions_come_as_the_clock_advances(robot_bag):
    sp = spec(timing={"clock": "log", "rate_hz": 10.0, "pairing": "hold", "tolerance_s": 0.06})
    got, early = assert_same(sp, robot_bag, advance_ns=S)   # a second after the last one
    assert early == len(got) == 40                           # nothing waited for finish()


def test_missing_joints_backwards_nan_and_markers(tmp_path):
    ts = msb.typestore()
    msgs = []
    for i in range(41):
        t = S + i * 50_000_000
        names, pos = (["a", "b"], [i * 0.05, 0.0])
        if i in (5, 30):
            names, pos = ["b"], [0.0]
        if i == 9:
            pos = [math.nan, 0.0]
        stamp = t - 200_000_000 if i == 14 else t
        msgs.append(("/joint_states", t, msb.joint_state(ts, stamp, names, pos, [0.0] * len(pos))))
        msgs.append(("/cmd_vel", t, msb.twist(ts, 1.0, 0.0)))
    msb.write_bag(tmp_path / "b", "mcap", {"/joint_states": JS, "/cmd_vel": TW}, msgs, ts)
    assert_same(spec(timing={"rate_hz": 0.0}), tmp_path / "b")
    assert_same(spec(timing={"rate_hz": 0.0}, episodes={"min_steps": 5}), tmp_path / "b")

    for marker_type in ("std_msgs/msg/Bool", "std_msgs/msg/Empty"):
        msgs = robot_messages(ts, episodes=3, gap_s=0.05)
        T = ts.types[marker_type]
        for t0 in (S, S + 1_050_000_000, S + 2_100_000_000):
            if marker_type.endswith("Bool"):
                msgs += [("/episode", t0, T(data=True)), ("/episode", t0 + S - 300_000_000,
                                                          T(data=False))]
            else:
                msgs.append(("/episode", t0, T(structure_needs_at_least_one_member=0)))
        msgs.sort(key=lambda m: m[1])
        path = tmp_path / marker_type.rsplit("/", 1)[1]
        msb.write_bag(path, "sqlite3", {"/joint_states": JS, "/cmd_vel": TW,
                                        "/episode": marker_type}, msgs, ts)
        got, _ = assert_same(spec(episodes={"by": "marker", "marker_topic": "/episode"}), path)
        assert len(got) > 0


def test_episode_events_with_header_stamps_and_a_late_command(tmp_path):
    from pathlib import Path

    from rosbags.typesys import get_types_from_msg
    ts = msb.typestore()
    root = Path(__file__).resolve().parents[3]
    text = (root / "msg_specs/mce_irl_interfaces/msg/EpisodeEvent.msg").read_text()
    ts.register(get_types_from_msg(text, "mce_irl_interfaces/msg/EpisodeEvent"))
    EV = ts.types["mce_irl_interfaces/msg/EpisodeEvent"]
    msgs = robot_messages(ts, episodes=3, gap_s=0.05)
    for ev, t in [(0, S), (1, 2 * S), (0, S + 1_050_000_000), (2, S + 1_550_000_000)]:
        msgs.append(("/episode_event", t, EV(header=msb.header(ts, t), event=ev, episode_id=0,
                                             steps=0, episode_return=math.nan, seed=0)))
    msgs.sort(key=lambda m: m[1])
    msb.write_bag(tmp_path / "e", "mcap", {"/joint_states": JS, "/cmd_vel": TW,
                                          "/episode_event": "mce_irl_interfaces/msg/EpisodeEvent"},
                  msgs, ts)
    got, _ = assert_same(spec(episodes={"by": "marker", "marker_topic": "/episode_event"}),
                         tmp_path / "e")
    assert len(got) == 15
    # the second episode's command starts late: hold takes none from the episode before
    msgs = [m for m in robot_messages(ts, episodes=2)
            if not (m[0] == "/cmd_vel" and 2 * S <= m[1] < 3_200_000_000)]
    msb.write_bag(tmp_path / "b", "mcap", {"/joint_states": JS, "/cmd_vel": TW}, msgs, ts)
    assert len(assert_same(spec(), tmp_path / "b")[0]) == 18


def test_a_stopped_header_topic_is_bounded_and_types_are_checked(robot_bag):
    sp = load_spec(spec())
    with pytest.raises(SourceError, match="no message type for /cmd_vel"):
        LiveAssembler(sp, {"/joint_states": JS})
    with pytest.raises(SourceError, match="Vector3 has no field 'q'"):
        LiveAssembler(spec(action=[{"topic": "/cmd_vel", "fields": ["linear.q"]}]),
                      {"/joint_states": JS, "/cmd_vel": TW})
    # only JointStates (header stamps) arrive: the Twist topic never passes a tick, so the
    # ticks wait; the buffers stay bounded (the oldest samples dropped, counted)
    sp = load_spec(spec(action=[{"topic": "/cmd", "fields": ["twist.linear.x"]}]))
    asm = LiveAssembler(sp, {"/joint_states": JS, "/cmd": "geometry_msgs/msg/TwistStamped"},
                        max_buffered=100)
    ts = msb.typestore()
    for i in range(1000):
        t = S + i * 10_000_000
        assert asm.add("/joint_states", msb.joint_state(ts, t, ["a", "b"], [0.0, 0.0],
                                                        [0.0, 0.0]), t) == []
    assert max(s.n for s in asm.streams) <= 100 and asm.overflow > 0
    assert asm.summary()["overflow"] == asm.overflow and asm.report.notes


def _random_bag(path, seed):
    """A jittered JointState / Twist bag with skips (missing joints, NaN, backwards and zero
    stamps, dropped commands), pauses and maybe markers, and a random spec for it."""
    import random
    rnd = random.Random(seed)
    ts = msb.typestore()
    msgs, t = [], S
    js_hz, tw_hz = rnd.choice([10, 20, 50, 100]), rnd.choice([5, 10, 20, 33])
    jitter = rnd.choice([0, 1_000_000, 10_000_000])
    marker = rnd.choice([None, None, "std_msgs/msg/Bool", "std_msgs/msg/Empty"])
    for e in range(rnd.randint(1, 4)):
        dur = rnd.uniform(0.2, 1.5)
        M = ts.types[marker] if marker else None
        if marker == "std_msgs/msg/Bool":
            msgs += [("/episode", t + rnd.randint(-30, 30) * 1_000_000, M(data=True)),
                     ("/episode", t + int(dur * S * rnd.uniform(0.5, 1.1)), M(data=False))]
        elif marker:
            msgs.append(("/episode", t + rnd.randint(-30, 30) * 1_000_000,
                         M(structure_needs_at_least_one_member=0)))
        for i in range(int(dur * js_hz) + 1):
            tl = t + int(i * S / js_hz) + rnd.randint(0, jitter)
            names, pos, r = ["b", "a"], [2.0 * i, float(i)], rnd.random()
            if r < 0.03:
                names, pos = ["b"], [0.0]
            elif r < 0.05:
                pos = [math.nan, 0.0]
            stamp = tl - (300_000_000 if rnd.random() < 0.02 else 0)
            stamp = 0 if rnd.random() < 0.02 else stamp
            msgs.append(("/joint_states", tl, msb.joint_state(ts, stamp, names, pos,
                                                              [1.0] * len(pos))))
        for i in range(int(dur * tw_hz) + 1):
            if rnd.random() >= 0.05:
                msgs.append(("/cmd_vel", t + int(i * S / tw_hz) + rnd.randint(0, jitter),
                             msb.twist(ts, float(e), float(i))))
        t += int((dur + rnd.choice([0.05, 0.3, 0.8, 1.5])) * S)
    msgs.sort(key=lambda m: m[1])
    conns = {"/joint_states": JS, "/cmd_vel": TW, **({"/episode": marker} if marker else {})}
    msb.write_bag(path, "mcap", conns, msgs, ts)
    pairing = rnd.choice(["hold", "nearest"])
    tol = (rnd.choice([0.0, 0.02, 0.06, 0.2]) if pairing == "hold"
           else rnd.choice([0.01, 0.03, 0.1]))
    timing = {"clock": rnd.choice(["header", "log"]),
              "rate_hz": rnd.choice([0.0, 5.0, 10.0, 33.0]), "pairing": pairing,
              "tolerance_s": tol}
    eps = ({"by": "marker", "marker_topic": "/episode"} if marker else
           {"by": rnd.choice(["gap", "gap", "bag"]), "gap_s": rnd.choice([0.1, 0.5])})
    if rnd.random() < 0.3:
        eps["window_steps"] = rnd.randint(1, 6)
    if rnd.random() < 0.3:
        eps["min_steps"] = rnd.randint(1, 8)
    return spec(timing=timing, episodes=eps)


# (400 seeds agreed when this was written; these four: header clocks, markers, windows with
# min_steps, nearest)
@pytest.mark.parametrize("seed", [3, 5, 17, 19])
def test_random_bags_agree(tmp_path, seed):
    sp = _random_bag(tmp_path / "r", seed)
    assert len(assert_same(sp, tmp_path / "r")[0]) > 0
