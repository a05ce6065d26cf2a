"""The learner's live store is bounded (max_live_transitions): past the cap the oldest whole
episodes are forgotten, on a node object built in this process (callbacks called directly)."""
from __future__ import annotations

import numpy as np
import pytest

from mce_irl_ros.ros import conversions as conv
from tests.nodes._ros_helpers import node_in_process, ros_ctx, ros_domain  # noqa: F401

pytest.importorskip("mce_irl_interfaces.msg")



def _learner(ctx, **params):
    from mce_irl_ros.nodes.learner import Learner

    return node_in_process(Learner, ctx, **params)


def test_live_store_keeps_a_window_of_whole_recent_episodes(ros_ctx):
    H = 3
    ln = _learner(ros_ctx, live=True, samples_per_pair=2, horizon=H,
                  relearn_every_episodes=1000, max_live_transitions=10)
    try:
        sizes = []
        for e in range(1, 9):
            for t in range(H):
                ln.on_transition(conv.transition_msg(
                    e, t, np.array([0.1 * t, 0.0, 0.0, 0.0]), np.array([1.0]),
                    np.array([0.1 * t + 0.1, 0.0, 0.0, 0.0]), stamp_ns=1000 * e + t))
                sizes.append(len(ln._live))
        assert max(sizes) <= 10 + 1 and len(ln._live) <= 10
        cols = ln._live.columns()
        kept = sorted(set(cols["episode_id"].tolist()))
        assert kept == list(range(9 - len(kept), 9))             # the newest episodes
        assert all((cols["episode_id"] == e).sum() == H for e in kept), cols["episode_id"]
        s = ln.summary()
        assert s["live_dropped_transitions"] + len(ln._live) == 8 * H
        assert s["live_dropped_episodes"] == 8 - len(kept)
        assert s["complete_live_episodes"] == 8                   # counted, not forgotten
        assert set(ln._live.steps) == set(ln._live.store.keys.values())
    finally:
        ln.on_shutdown("test")
        ln._worker.join(30)
        ln.destroy_node()
