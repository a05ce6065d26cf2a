"""The recorder's acknowledgements and the simulator's resend buffer, on node objects built in
this process (callbacks called directly; no DDS round trip): what a restarted recorder asks
for, what the simulator keeps and re-sends, and that the recorder writes each message once
whichever copy (re-sent or live) comes first. The end-to-end check with real processes and a
SIGKILL is tests/faults/test_restart_record.py."""
from __future__ import annotations

import numpy as np
import pytest

from mce_irl_ros.io import bag
from mce_irl_ros.ros import conversions as conv
from tests.nodes._ros_helpers import node_in_process as _node  # noqa: F401
from tests.nodes._ros_helpers import ros_ctx, ros_domain  # noqa: F401

msgs = pytest.importorskip("mce_irl_interfaces.msg")

EP = 7



def _transition(step: int, stamp: int):
    return conv.transition_msg(EP, step, np.zeros(4), np.array([1.0]), np.ones(4),
                               stamp_ns=stamp, frame_id="world")


def _cdr(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def _bag_stamps(path, topic="/transition"):
    with bag.BagReader(path) as r:
        return sorted(conv.time_to_ns(m.msg.header.stamp) for m in r.messages([topic]))


def _existing_bag(path, stamps):
    with bag.BagWriter(path) as w:
        w.add_topic("/transition", "mce_irl_interfaces/msg/Transition")
        for k, st in enumerate(stamps):
            w.write("/transition", _transition(k, st), st)


def _live(rec, topic: str):
    return {s.topic_name: s.callback for s in rec.subs}[topic]


def test_bag_last_messages_reads_the_newest_per_topic(tmp_path):
    from mce_irl_interfaces.msg import Observation

    path = tmp_path / "b"
    with bag.BagWriter(path, chunk_size=512) as w:
        w.add_topic("/transition", "mce_irl_interfaces/msg/Transition")
        w.add_topic("/observation", Observation)
        for k in range(300):
            w.write("/transition", _transition(k, 1000 + k), 1000 + k)
            if k == 150:
                w.new_file()
            if k % 7 == 0:
                w.write("/observation", conv.observation_msg(np.zeros(4), EP, k,
                                                             stamp_ns=5000 + k), 1000 + k)
    with bag.BagReader(path) as r:
        assert len(r.files) > 1
        last = r.last_messages()
        brute = {}
        for m in r.raw_messages():
            brute[m.topic] = m
        only = r.last_messages(["/observation"])
    assert set(last) == {"/transition", "/observation"}
    for t in last:
        assert last[t].log_time_ns == brute[t].log_time_ns and last[t].data == brute[t].data
    assert set(only) == {"/observation"} and only["/observation"].log_time_ns == 1000 + 294


def test_recorder_asks_for_the_gap_and_writes_each_message_once(ros_ctx, tmp_path):
    from mce_irl_ros.nodes.recorder import Recorder

    out = tmp_path / "run"
    _existing_bag(out, [1000, 2000, 3000, 4000, 5000])   # steps 0..4 are in the bag
    rec = _node(Recorder, ros_ctx, output=str(out), append=True)
    try:
        assert rec.ledger.tail == {"/transition": 5000}
        ack = conv.recorder_ack_from_msg(conv.recorder_ack_msg(
            rec.bag_id, rec.session, rec.ledger.durable(),
            resend={t: (a, rec.ledger.first_live.get(t, -1)) for t, a in rec.ledger.resend_after.items()}))
        assert ack.resend["/transition"] == (5000, -1)       # newer than the bag, no upper end
        assert ack.resend["/observation"] == (-1, -1) and ack.stamps["/transition"] == 5000

        live = _live(rec, "/transition")
        live(_cdr(_transition(8, 9000)))                      # live data starts at step 8
        ack = conv.recorder_ack_from_msg(conv.recorder_ack_msg(
            rec.bag_id, rec.session, rec.ledger.durable(),
            resend={t: (a, rec.ledger.first_live.get(t, -1)) for t, a in rec.ledger.resend_after.items()}))
        assert ack.resend["/transition"] == (5000, 9000) and ack.stamps["/transition"] == 9000

        items = [("/transition", _cdr(_transition(k, 1000 * (k + 1)))) for k in range(2, 10)]
        items.append(("/unknown", b"\x00\x01\x00\x00"))
        batch = conv.resend_batch_msg(rec.session, items, stamp_ns=1)
        other = conv.resend_batch_msg("someone-else", items[:3], stamp_ns=1)
        rec._on_resend(other)                                  # another session's: ignored
        assert rec.ledger.resent_recorded == 0 and rec.recording.resend_batches == 0
        rec._on_resend(batch)
        # steps 5, 6, 7 fill the gap; 2-4 are in the bag, 8 was live, 9 is newer than live
        assert rec.ledger.resent_recorded == 3 and rec.ledger.resent_skipped == 5, rec.summary()
        assert rec.resend_drops.counts == {"unknown_topic": 1}
        rec._on_resend(batch)                                  # the same batch again
        assert rec.ledger.resent_recorded == 3 and rec.ledger.resent_skipped == 13
        live(_cdr(_transition(9, 10000)))
    finally:
        rec.close()
    assert _bag_stamps(out) == [1000 * k for k in range(1, 11)]   # each step exactly once


def test_recorder_resend_before_live_copy(ros_ctx, tmp_path):
    """DDS orders nothing across the two subscriptions: a re-sent copy processed before the
    live copy of the same message must not give two copies in the bag."""
    from mce_irl_ros.nodes.recorder import Recorder

    out = tmp_path / "run"
    _existing_bag(out, [1000])
    rec = _node(Recorder, ros_ctx, output=str(out), append=True)
    try:
        rec._on_resend(conv.resend_batch_msg(
            rec.session, [("/transition", _cdr(_transition(k, 1000 * (k + 1))))
                          for k in range(1, 4)], stamp_ns=1))
        assert rec.ledger.resent_recorded == 3
        live = _live(rec, "/transition")
        live(_cdr(_transition(3, 4000)))      # the live copy of the last re-sent one
        live(_cdr(_transition(4, 5000)))
        assert rec.ledger.live_after_resend == 1 and rec.recorded["/transition"] == 4
    finally:
        rec.close()
    assert _bag_stamps(out) == [1000, 2000, 3000, 4000, 5000]


def test_fresh_bag_asks_for_nothing(ros_ctx, tmp_path):
    from mce_irl_ros.nodes.recorder import Recorder

    rec = _node(Recorder, ros_ctx, output=str(tmp_path / "new"), append=True)
    try:
        assert rec.ledger.resend_after is None and rec.ledger.tail == {}
        assert set(rec.ledger.durable()) >= {"/transition", "/observation", "/action"}
    finally:
        rec.close()


def _ack(session, stamps, resend=None, closing=False, bag_id="host:/bags/run"):
    return conv.recorder_ack_msg(bag_id, session, stamps, resend=resend, closing=closing,
                                 stamp_ns=1)


def test_simulator_buffers_what_it_publishes_and_resends(ros_ctx):
    """The node's side: what it publishes goes into the buffer as the exact bytes, only while a
    recorder session is known; a due request is answered on recorder/resend. (The buffer's
    own rules: tests/test_resend.py.)"""
    from rclpy.serialization import deserialize_message

    from mce_irl_ros.nodes.simulator import Simulator

    sim = _node(Simulator, ros_ctx, resend_buffer=10, action_timeout_s=0.0)
    try:
        tr = sim.io.m_tr
        sim.io.publish("transition", _transition(0, 1), 1)
        assert not sim.resend.active and not len(sim.resend)   # no session: nothing kept
        sim.io.on_ack(_ack("s1", {"/transition": -1}))
        assert sim.resend.active
        for k in range(1, 6):
            conv.transition_msg(EP, k, np.zeros(4), np.array([1.0]), np.ones(4), stamp_ns=k,
                                msg=tr)
            sim.io.publish("transition", tr, k)
        sim.io.observation(np.zeros(4), 0, 0, 6, again=True)    # a re-publish is not kept
        assert sim.resend.stamps() == [1, 2, 3, 4, 5]
        got = conv.transition_from_msg(deserialize_message(sim.resend._buf[-1][2], type(tr)))
        assert got.step == 5 and got.stamp_ns == 5
        sim.io.on_ack(_ack("s2", {"/transition": 2}, resend={"/transition": (2, 5)}))
        assert sim.resend.pending and sim.io.resend_timer is not None
        ready, _ = sim.resend.due(0.0, sim.io.topics.values(), sim.io.resend_wait_s)
        sim.io.resend_to(ready[0])
        s = sim.summary()
        assert s["messages_resent"] == 2 and s["resend_requests"] == 1      # stamps 3, 4
        for k in range(10, 40):
            sim.io.publish("transition", tr, k)
        assert len(sim.resend) == 10 and sim.summary()["resend_buffer_overflow"] > 0
    finally:
        sim.destroy_node()


def test_malformed_acks_are_counted_and_dropped(ros_ctx):
    from mce_irl_interfaces.msg import RecorderAck

    from mce_irl_ros.nodes.simulator import Simulator

    sim = _node(Simulator, ros_ctx, action_timeout_s=0.0)
    try:
        bad = RecorderAck()
        bad.session = "s"
        bad.topics = ["/transition", "/observation"]
        bad.stamps_ns = [1]                                     # one stamp for two topics
        sim.io.on_ack(bad)
        rel = RecorderAck()
        rel.session = "s"
        rel.topics = ["transition"]                             # not an absolute name
        rel.stamps_ns = [1]
        sim.io.on_ack(rel)
        empty = RecorderAck()                                   # no session id
        sim.io.on_ack(empty)
        assert sim.io.ack_drops.counts == {"inconsistent": 1, "out_of_range": 1,
                                        "wrong_length": 1}
        assert not sim.resend.sessions and not sim.resend.active
    finally:
        sim.destroy_node()


def test_simulator_waits_until_the_recorder_hears_the_controller(ros_ctx):
    """wait_for_recorder: the simulator sees its own matches; that the recorder hears the
    controller's 'action' only the recorder knows (RecorderAck.publishers)."""
    from mce_irl_ros.nodes.simulator import Simulator

    sim = _node(Simulator, ros_ctx, wait_for_recorder=True, action_timeout_s=0.0)
    try:
        assert "no recorder session" in sim.io.unheard()
        assert any("recorder/ack" in m for m in sim.io.missing(sim._wait_targets, True)[1])
        stamps = {"/transition": -1, "/action": -1}
        sim.io.on_ack(conv.recorder_ack_msg(
            "host:/b", "s1", stamps, publishers={"/transition": 1, "/action": 0}))
        assert "hears no publisher on /action" in sim.io.unheard()
        sim.io.on_ack(conv.recorder_ack_msg("host:/b", "s1", stamps,
                                          publishers={"/transition": 1, "/action": 1}))
        assert sim.io.unheard() == ""
        assert not any("recorder/ack" in m for m in sim.io.missing(sim._wait_targets, True)[1])
    finally:
        sim.destroy_node()
