"""The one bag-reading API: iter_transitions / read_transitions / read_episode_events."""
from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from std_msgs.msg import String  # noqa: E402

from mce_irl_ros.io.bag import (  # noqa: E402
    BagError,
    BagWriter,
    NoTransitionTopicError,
    iter_transitions,
    read_episode_events,
    read_transitions,
)

ifaces = pytest.importorskip("mce_irl_interfaces.msg")


def _tr(ep, step, dim=4, action=(0.5, -0.5), reward=1.0):
    m = ifaces.Transition()
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + step, 7
    m.episode_id, m.step = ep, step
    m.state = [float(ep * 100 + step + i / 10) for i in range(dim)]
    m.action = list(action)
    m.next_state = [float(ep * 100 + step + 1 + i / 10) for i in range(dim)]
    m.reward, m.done, m.truncated = reward, step == 2, False
    return m


def _ev(event, ep, steps, ret):
    m = ifaces.EpisodeEvent()
    m.event, m.episode_id, m.steps, m.episode_return, m.seed = event, ep, steps, ret, 10 + ep
    return m


def _bag(path, episodes=(0, 1), steps=3, extra_topic=False, dim=4, nan_at=None):
    t = 1_000
    with BagWriter(path) as w:
        w.add_topic("/transition", ifaces.Transition)
        w.add_topic("/episode_event", ifaces.EpisodeEvent)
        w.add_topic("/chatter", String)
        if extra_topic:
            w.add_topic("/other/transition", ifaces.Transition)
        for ep in episodes:
            w.write("/episode_event", _ev(0, ep, 0, math.nan), t)
            for s in range(steps):
                t += 10
                m = _tr(ep, s, dim=dim)
                if nan_at == (ep, s):
                    m.state = [math.nan] * dim
                w.write("/transition", m, t)
                w.write("/chatter", String(data="x"), t + 1)
            if extra_topic:
                w.write("/other/transition", _tr(ep + 50, 0, dim=dim), t + 2)
            t += 10
            w.write("/episode_event", _ev(1, ep, steps, 2.5 + ep), t)
    return path


def test_iter_transitions_records_and_reports(tmp_path):
    a = _bag(tmp_path / "a", extra_topic=True)
    b = _bag(tmp_path / "b", episodes=(7,), steps=2)
    reports = []
    recs = list(iter_transitions([a, str(b)], reports=reports))
    assert len(recs) == 2 * 3 + 2 + 2
    assert [r.bag for r in recs[:8]] == [str(a)] * 8 and recs[-1].bag == str(b)
    assert [r.topic for r in recs[:4]] == ["/transition"] * 3 + ["/other/transition"]
    assert [r.index for r in recs if r.topic == "/transition" and r.bag == str(a)] == [1, 2, 3, 4, 5, 6]
    assert all(x.log_time_ns < y.log_time_ns for x, y in zip(recs[:8], recs[1:8]))
    m = recs[0].msg
    assert m.episode_id == 0 and m.step == 0 and m.header.stamp.sec == 100
    assert m.header.stamp.nanosec == 7 and list(m.action) == [0.5, -0.5]
    np.testing.assert_array_equal(m.state, [0.0, 0.1, 0.2, 0.3])
    assert [(r.bag, r.topics, r.messages) for r in reports] == [
        (str(a), ["/other/transition", "/transition"], 8), (str(b), ["/transition"], 2)]
    only = list(iter_transitions(a, topic="/other/transition"))
    assert [r.msg.episode_id for r in only] == [50, 51]


def test_read_transitions_columns(tmp_path):
    a = _bag(tmp_path / "a")
    b = _bag(tmp_path / "b", episodes=(7,), steps=2, nan_at=(7, 1))
    cols = read_transitions([a, b], finite=True)
    assert len(cols) == 7 and cols.state.shape == (7, 4) and cols.action.shape == (7, 2)
    assert cols.state.dtype == np.float64 and cols.episode_id.dtype == np.int64
    assert cols.episode_id.tolist() == [0, 0, 0, 1, 1, 1, 7]
    assert cols.step.tolist() == [0, 1, 2, 0, 1, 2, 0]
    assert cols.bag.tolist() == [0] * 6 + [1] and cols.bags == [str(a), str(b)]
    np.testing.assert_array_equal(cols.next_state[4], [102.0, 102.1, 102.2, 102.3])
    assert cols.done.tolist() == [False, False, True] * 2 + [False]
    assert cols.stamp_ns[1] == 101 * 1_000_000_000 + 7 and (cols.reward == 1.0).all()
    assert [(r.kept, r.dropped) for r in cols.reports] == [(6, 0), (1, 1)]
    assert set(cols.arrays()) == {"state", "action", "next_state", "episode_id", "step"}
    # without finite=True the NaN state is kept; accept() decides per record
    assert len(read_transitions([b])) == 2
    odd = read_transitions([a], accept=lambda r: r.msg.step != 1)
    assert odd.step.tolist() == [0, 2, 0, 2] and odd.reports[0].dropped == 2

    def refuse(rec):
        raise ValueError(f"refused {rec.index}")

    with pytest.raises(ValueError, match="refused 1"):
        read_transitions([a], accept=refuse)


def test_errors_name_the_bag(tmp_path):
    a = _bag(tmp_path / "a")
    with pytest.raises(NoTransitionTopicError, match=r"no .*Transition topic named '/nope'.*/chatter"):
        read_transitions([a], topic="/nope")
    ragged = _bag(tmp_path / "r", episodes=(3,), dim=6)
    with pytest.raises(BagError, match=r"bag .*r: a state of 6 elements, the ones before it have 4"):
        read_transitions([a, ragged])
    with pytest.raises(BagError, match="bag not found"):
        read_transitions([tmp_path / "missing"])
    empty = read_transitions([a], accept=lambda r: False)
    assert len(empty) == 0 and empty.state.shape[0] == 0 and empty.reports[0].dropped == 6


def test_truncated_bag_is_read_to_its_last_intact_chunk_with_a_note(tmp_path):
    p = tmp_path / "t"
    with BagWriter(p, chunk_size=512) as w:
        w.add_topic("/transition", ifaces.Transition)
        for s in range(200):
            w.write("/transition", _tr(0, s), 1000 + s)
    f = next(p.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    cols = read_transitions(p)
    assert 0 < len(cols) < 200 and cols.step.tolist() == list(range(len(cols)))
    assert any("truncated" in n for n in cols.reports[0].notes)


def test_read_episode_events(tmp_path):
    a = _bag(tmp_path / "a")
    ev = read_episode_events(a)
    assert ev.event.tolist() == [0, 1, 0, 1] and ev.episode_id.tolist() == [0, 0, 1, 1]
    assert ev.steps.tolist() == [0, 3, 0, 3] and ev.seed.tolist() == [10, 10, 11, 11]
    assert math.isnan(ev.episode_return[0]) and ev.episode_return[3] == 3.5
    assert len(ev) == 4 and ev.reports[0].messages == 4
