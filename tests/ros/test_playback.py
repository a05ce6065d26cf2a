"""ros/playback.py: the replay node's start condition and clock, without rclpy."""
from __future__ import annotations

import pytest

from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.playback import Schedule, parse_wait, wait_status

TOPICS = ["/transition", "/observation"]


def test_parse_wait():
    assert parse_wait(0, TOPICS) == 0 and parse_wait(3, TOPICS) == 3
    assert parse_wait(["transition", "/observation:2"], TOPICS) == [("/transition", 1),
                                                                     ("/observation", 2)]
    assert parse_wait("transition, observation:3", TOPICS) == [("/transition", 1),
                                                               ("/observation", 3)]
    for bad, words in [(True, "must be an int"), (None, "must be an int"), (-1, ">= 0"),
                       (["/action"], "not replayed"), (["transition:x"], "bad count")]:
        with pytest.raises(ConfigError, match="wait_for_subscribers") as ei:
            parse_wait(bad, TOPICS)
        assert words in str(ei.value)


def test_wait_status():
    assert wait_status(0, {}, {}) == (True, "")
    known, matched = {"/transition": 1, "/observation": 1}, {"/transition": 1, "/observation": 0}
    ok, why = wait_status(2, known, matched)
    assert not ok and "2/2 subscriptions known" in why and "/observation" in why
    assert wait_status(2, known, known) == (True, "")
    assert wait_status(3, known, known)[0] is False
    ok, why = wait_status([("/transition", 2)], known, matched)
    assert not ok and why == "/transition: 1/2"
    assert wait_status([("/transition", 1)], known, matched) == (True, "")


def test_schedule_rate_and_loops():
    s = Schedule(2.0)
    s.start(1_000_000_000, 100.0)
    assert s.due(1_000_000_000) == 100.0
    assert s.due(3_000_000_000) == pytest.approx(101.0)    # 2 s of bag at rate 2
    for t in (1, 2, 3):
        s.sent(t * 1_000_000_000, 0.01 * t)
    assert s.max_late_s == pytest.approx(0.03)
    s.next_loop(3)                       # span 2 s + mean interval 1 s
    assert s.loops_done == 1 and s.offset_ns == 3_000_000_000
    assert s.due(1_000_000_000) == pytest.approx(101.5)
