"""mce_irl_ros.ros.resend.ResendBuffer (ROS-free): sessions, trimming, pending requests, what a
request gets, the cap. The node around it: tests/nodes/test_resend.py."""
from __future__ import annotations

from mce_irl_ros.ros.conversions import RecorderAckData
from mce_irl_ros.ros.resend import ResendBuffer


def ack(session, stamps, resend=None, closing=False, bag="host:/bags/run", publishers=None):
    return RecorderAckData(bag, session, closing, dict(stamps), resend, publishers or {}, 0)


def filled(buf, topic="/transition", stamps=range(1, 6)):
    for st in stamps:
        buf.add(topic, st, f"{topic}@{st}".encode())
    return buf


def test_keeps_only_while_a_session_is_known_and_trims_what_is_acknowledged():
    b = ResendBuffer(100)
    assert not b.active
    b.on_ack(ack("s1", {"/transition": -1, "/action": -1}), 0.0)
    assert b.active
    filled(b)
    filled(b, "/action", [2, 4])
    assert b.stamps() == [1, 2, 3, 4, 5, 2, 4]
    assert b.on_ack(ack("s1", {"/transition": 3, "/action": -1}), 1.0) == "update"
    assert b.stamps() == [4, 5, 2, 4]               # trimmed from the front only
    b.on_ack(ack("s1", {"/transition": 5, "/action": 4}), 2.0)
    assert b.stamps() == []
    assert b.on_ack(ack("s1", {}, closing=True), 3.0) == "closed"
    assert not b.active and not len(b)


def test_a_topic_no_session_records_is_not_held():
    b = ResendBuffer(100)
    b.on_ack(ack("s1", {"/transition": -1}), 0.0)
    filled(b, "/joint_states", [1, 2])
    filled(b, "/transition", [3])
    b.trim()
    assert b.stamps() == [3]


def test_a_restarted_session_replaces_the_dead_one_and_gets_the_gap_once():
    b = ResendBuffer(100)
    b.on_ack(ack("s1", {"/transition": -1}), 0.0)
    filled(b, stamps=range(1, 11))
    b.on_ack(ack("s1", {"/transition": 3}), 1.0)     # then s1 is killed
    assert b.lost(ack_publishers=0) and not b.lost(ack_publishers=1)
    # s2 continues the bag: it has up to 4 (flushed by s1 after its last ack) and records
    # live from 9 on; asks for (4, -1) first, the gap not known yet
    assert b.on_ack(ack("s2", {"/transition": 4}, resend={"/transition": (4, -1)}), 2.0) \
        == "request"
    assert list(b.sessions) == ["s2"] and b.requests == 1
    ready, _ = b.due(2.1, ["/transition"], wait_s=3.0)
    assert ready == []                               # waits for the first live stamp
    # its next ack: live from 9; it acknowledges 9 -- but the pending request holds 5..8
    b.on_ack(ack("s2", {"/transition": 9}, resend={"/transition": (4, 9)}), 2.2)
    assert b.stamps() == [5, 6, 7, 8, 9, 10]
    ready, expired = b.due(2.3, ["/transition"], wait_s=3.0)
    assert [a.session for a in ready] == ["s2"] and expired == []
    assert [d for _, d in b.items_for(ready[0])] == [f"/transition@{k}".encode()
                                                     for k in (5, 6, 7, 8)]
    b.answered("s2", 4)
    assert b.resent == 4 and not b.pending
    assert b.stamps() == [10]                        # now trimmed to s2's acknowledgement
    b.on_ack(ack("s2", {"/transition": 9}, resend={"/transition": (4, 9)}), 3.0)
    assert b.requests == 1 and not b.pending         # answered once


def test_a_request_is_due_after_the_wait_and_given_up_later():
    b = ResendBuffer(100)
    b.on_ack(ack("s1", {"/transition": -1}, resend={"/transition": (-1, -1)}), 0.0)
    assert b.due(1.0, ["/transition"], wait_s=3.0) == ([], [])
    ready, expired = b.due(3.5, ["/transition"], wait_s=3.0)
    assert len(ready) == 1 and expired == []
    ready, expired = b.due(9.0, ["/transition"], wait_s=3.0)
    assert expired == ["s1"]
    # a request about topics that are not ours is due at once (nothing to wait for)
    b2 = ResendBuffer(100)
    b2.on_ack(ack("s1", {"/other": -1}, resend={"/other": (-1, -1)}), 0.0)
    assert len(b2.due(0.0, ["/transition"], wait_s=3.0)[0]) == 1


def test_bounded_by_capacity():
    b = ResendBuffer(5)
    b.on_ack(ack("s1", {"/transition": -1}), 0.0)
    first = [b.add("/transition", k, b"x") for k in range(8)]
    assert first == [False] * 5 + [True, False, False]   # warn once
    assert len(b) == 5 and b.overflow == 3 and b.peak == 5
    assert b.stamps() == [3, 4, 5, 6, 7]


def test_off_keeps_nothing_but_still_knows_sessions():
    b = ResendBuffer(0)
    assert b.on_ack(ack("s1", {"/action": -1}, resend={"/action": (-1, -1)},
                        publishers={"/action": 0}), 0.0) == "new"
    assert not b.active and not b.pending and b.requests == 0
    assert "hears no publisher on /action" in b.unheard("/action")
    b.on_ack(ack("s1", {"/action": -1}, publishers={"/action": 1}), 1.0)
    assert b.unheard("/action") == ""
    assert "no recorder session" in ResendBuffer(10).unheard("/action")
