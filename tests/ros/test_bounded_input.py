"""Bounded memory under floods (docs/reliability.md "Bounded memory"), without DDS: the size
guard refuses an oversized raw message before decoding it, the recorder's QoS is KEEP_LAST of a
bounded depth, its defaults are sized for the tasks, and a refused flood trims the heap."""
from __future__ import annotations

from rclpy.qos import HistoryPolicy

from mce_irl_ros.ros import qos
from mce_irl_ros.tasks import registry


class _Drops:
    def __init__(self):
        self.counts: dict[str, int] = {}

    def drop(self, reason, detail):
        self.counts[reason] = self.counts.get(reason, 0) + 1


def test_size_guard_refuses_before_decoding_and_trims_throttled():
    decoded, got, t = [], [], [0.0]

    def deser(data, cls):
        decoded.append(len(data))
        if data == b"bad":
            raise ValueError("not CDR")
        return ("msg", data)

    drops = _Drops()
    g = qos.SizeGuard(got.append, object, 10, deser, drops, trim_interval_s=1.0,
                      clock=lambda: t[0])
    for _ in range(50):
        g(b"x" * 11)
    assert drops.counts == {"too_large": 50} and decoded == [] and got == []
    assert g.refused == 50 and g.trims == 1 and g.pending   # one trim, the rest throttled
    g.idle()
    assert g.trims == 1                                     # still inside the interval
    t[0] = 1.5
    g.idle()
    assert g.trims == 2 and not g.pending                   # the trailing trim
    g.idle()
    assert g.trims == 2                                     # nothing refused since
    g(b"y" * 10)
    g(b"bad")
    assert got == [("msg", b"y" * 10)] and drops.counts == {"too_large": 50, "undecodable": 1}


def test_record_qos_is_bounded_by_default():
    p = qos.record_qos("transition")
    assert p.history == HistoryPolicy.KEEP_LAST and p.depth == qos.RECORD_DEPTH == 1000
    assert qos.record_qos("transition", "keep_all").history == HistoryPolicy.KEEP_ALL
    assert qos.record_qos("/ns/reward_model") is qos.QOS_LATCHED
    assert qos.record_qos("a", "keep_last", 7).depth == 7


def test_defaults_sized_for_the_tasks():
    from mce_irl_ros.nodes.recorder import PARAMS

    by_name = {p.name: p for p in PARAMS}
    assert by_name["qos_history"].default == "keep_last"
    assert by_name["qos_depth"].default == qos.RECORD_DEPTH
    assert by_name["max_message_bytes"].default == qos.MAX_MESSAGE_BYTES == 1024 * 1024
    # what waits in a recorder subscription is bounded: depth x limit <= 1 GiB per topic
    assert qos.RECORD_DEPTH * qos.MAX_MESSAGE_BYTES <= 1024 ** 3
    from mce_irl_interfaces.msg import Transition
    from rclpy.serialization import serialize_message

    from mce_irl_ros.ros import conversions as conv
    d = registry.default()
    # a valid transition of the largest dims fits the learner's limit with room to spare
    for state_dim, action_dim in ((d.state_dim, d.action_dim), (376, 17)):
        m = Transition()
        m.state = m.next_state = [0.5] * state_dim
        m.action = [0.1] * action_dim
        m.header.frame_id = "f" * conv.MAX_STRING_LEN
        n = len(serialize_message(m))
        assert 2 * n < qos.transition_limit(state_dim, action_dim) < 64 * 1024 + 40 * n
    # 10^6 floats (the flood) are far over any task's limit and the recorder's default
    assert qos.transition_limit(376, 17) < 8 * 10 ** 6 and qos.MAX_MESSAGE_BYTES < 8 * 10 ** 6


def test_malloc_tuning_does_not_fail():
    assert isinstance(qos.bound_malloc(), bool) and isinstance(qos.release_memory(), bool)


def test_recording_release_after_refused_messages(tmp_path):
    from mce_irl_ros.ros.recording import Recording

    class _W:
        def write(self, *a):
            raise AssertionError("nothing may be written")

    drops = {"/t": _Drops()}
    rec = Recording(_W(), [("/t", "pkg/msg/T", object)], ledger=None, stop=None, drops=drops,
                    resend_drops=_Drops(), deser=None, now_ns=lambda: 0,
                    trim=lambda cls: (lambda b: b), max_message_bytes=4,
                    validators=lambda mt: None, on_event=None, on_message=None)
    assert rec.release() is False
    cb = rec.live_callback("/t", "pkg/msg/T", object)
    cb(b"12345")
    assert drops["/t"].counts == {"too_large": 1} and rec.refused_pending
    rec.release()
    assert not rec.refused_pending and rec.release() is False
