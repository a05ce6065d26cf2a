"""ros/recording.py, the recorder's core, without rclpy: what is written, once, and when the
recording stops (the node tests drive the same code through real subscriptions)."""
from __future__ import annotations

import numpy as np
import pytest

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.recording import (
    EVENT_TYPE,
    EpisodeStop,
    GapLedger,
    Recording,
    default_output,
    make_validator,
    parse_topics,
)

pytest.importorskip("mce_irl_interfaces.msg")
TR = "mce_irl_interfaces/msg/Transition"


def _tr(step, stamp, episode=1):
    return conv.transition_msg(episode, step, np.zeros(4), 0, np.zeros(4), stamp_ns=stamp)


def test_gap_ledger_writes_each_message_once():
    led = GapLedger(["/t", "/o"], tail={"/t": 50}, continues=True)
    assert led.resend_after == {"/t": 50, "/o": -1} and led.request() == {"/t": (50, -1),
                                                                          "/o": (-1, -1)}
    assert led.live("/t", 90)                      # live data starts at 90
    assert led.request()["/t"] == (50, 90)
    wanted = [s for s in (40, 50, 60, 70, 90, 100) if led.resent_wanted("/t", s)]
    assert wanted == [60, 70] and led.resent_recorded == 2 and led.resent_skipped == 4
    assert not led.resent_wanted("/t", 60)         # the same again
    assert led.live("/t", 80)                      # a late live one below the first: kept
    assert not led.resent_wanted("/t", 80)
    assert not led.live("/t", 70)                  # its re-sent copy came first
    assert led.live_after_resend == 1
    assert led.durable() == {"/t": 90, "/o": -1}
    assert GapLedger(["/t"]).request() is None


def test_episode_stop():
    st = EpisodeStop(2, drain_timeout_s=1.0)
    assert not st.on_end(1, 3, now=0.0) and st.target is None
    for _ in range(3):
        st.count(2, "/t")
    st.count(2, "/episode_event")
    assert st.on_end(2, 3, now=10.0) and st.target == (2, 3)
    assert st.status(10.1) == (True, True)
    st2 = EpisodeStop(1, drain_timeout_s=1.0)
    st2.count(5, "/t")
    assert st2.on_end(5, 3, now=0.0)
    assert st2.status(0.5) == (False, False) and st2.status(1.0) == (True, False)
    assert "episode 5: still incomplete" in st2.incomplete()
    assert EpisodeStop(0, 1.0).on_end(1, 1, 0.0) is False


def test_parse_topics():
    types = {"transition": TR, "evaluation/true_reward": "x/msg/Y"}

    def imp(mt):
        return type("Transition", (), {"__module__": "mce_irl_interfaces.msg._t"})

    got = parse_topics(["transition", "/ns/transition", "transition", "other:pkg/msg/Z"], types,
                       lambda r: "/" + r.lstrip("/"), imp)
    assert [a for _, a, _, _ in got] == ["/transition", "/ns/transition", "/other"]
    assert got[0][2] == TR
    for bad, words in [([""], "bad entry"), (["nope"], "not a contract topic")]:
        with pytest.raises(ConfigError, match=words):
            parse_topics(bad, types, lambda r: r, imp)


def test_default_output(tmp_path):
    a = default_output(str(tmp_path))
    (tmp_path / a.rsplit("/", 1)[-1]).mkdir()
    assert default_output(str(tmp_path)) != a and "rec_" in a


class _Drops:
    def __init__(self):
        self.counts = {}

    def drop(self, reason, detail):
        self.counts[reason] = self.counts.get(reason, 0) + 1


class _Writer:
    def __init__(self):
        self.rows = []

    def write(self, topic, data, t):
        self.rows.append((topic, data))


_REG: dict = {}


def _raw(msg) -> bytes:
    """Stand-in CDR bytes of ``msg`` (``_deser`` maps them back; other bytes do not decode)."""
    b = b"msg%d" % len(_REG)
    _REG[b] = msg
    return b


def _deser(data, cls):
    return _REG[data]


def test_recording_live_and_resent():
    from mce_irl_interfaces.msg import EpisodeEvent, Transition

    writer, events = _Writer(), []
    drops = {"/t": _Drops(), "/e": _Drops()}
    topics = [("/t", TR, Transition), ("/e", EVENT_TYPE, EpisodeEvent)]
    led = GapLedger(["/t", "/e"], tail={"/t": 100}, continues=True)
    rec = Recording(writer, topics, ledger=led, stop=EpisodeStop(0, 1.0), drops=drops,
                    resend_drops=_Drops(), deser=_deser, now_ns=lambda: 7,
                    trim=lambda cls: (lambda b: b), max_message_bytes=10 ** 6,
                    validators=lambda mt: make_validator(mt), on_event=events.append,
                    on_message=lambda: None)
    live = rec.live_callback("/t", TR, Transition)
    live(_raw(_tr(5, 500)))
    live(_raw(_tr(5, 501)))                                   # duplicate (episode, step)
    bad = _tr(6, 600)
    bad.state = [float("nan")] * 4
    live(_raw(bad))
    live(b"junk")
    live(b"x" * (10 ** 6 + 1))
    assert rec.recorded["/t"] == 1 and drops["/t"].counts == {"duplicate": 1, "non_finite": 1,
                                                         "undecodable": 1, "too_large": 1}
    rec.record_resent([("/t", _raw(_tr(k, 100 * k))) for k in (1, 2, 3, 4, 5)]
                      + [("/x", b""), ("/t", b"\x00")])
    # 1 is in the bag, 5 was live
    assert led.resent_recorded == 3 and led.resent_skipped == 2
    assert rec.resend_drops.counts == {"unknown_topic": 1, "undecodable": 1}
    ev = rec.live_callback("/e", EVENT_TYPE, EpisodeEvent)
    ev(_raw(conv.episode_event_msg(conv.EVENT_END, 1, 5, stamp_ns=700)))
    assert [e.event for e in events] == [conv.EVENT_END] and rec.recorded["/e"] == 1
    rec.closed = True
    live(_raw(_tr(9, 900)))
    assert rec.recorded["/t"] == 4 and len(writer.rows) == 5
