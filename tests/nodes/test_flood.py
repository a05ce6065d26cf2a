"""A flood of oversized Transitions (docs/reliability.md "Bounded memory"): the recorder and
the live learner refuse every one on its raw size before decoding (``too_large``), record /
answer the valid ones around it, and exit cleanly (a reader holds 8 samples at most: the writer
sends the rest as it takes them). Memory is measured by bench/bench_flood.py, not here."""
from __future__ import annotations

import signal

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.dds import wait_acked
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import (  # noqa: F401 - procs, ros_domain: fixtures
    probe_round_trip,
    procs,
    ros_client,
    ros_domain,
    spin_until,
    wait_exit,
)

N_FLOOD = 30
FLOATS = 200_000   # 1.6 MB each: over the recorder's default 1 MiB and the learner's limit


def _transition(ep, step, stamp):
    return conv.transition_msg(ep, step, [0.1] * conv.STATE_DIM, 1, [0.2] * conv.STATE_DIM,
                               reward=0.0, stamp_ns=stamp)


def _big(ep, step, stamp, n):
    m = _transition(ep, step, stamp)
    m.state = m.next_state = [0.0] * n
    return m


def test_flood_of_oversized_transitions_is_refused(procs, tmp_path):
    from mce_irl_interfaces.msg import RewardEstimate, Transition

    out = tmp_path / "bag"
    rec = procs.start("recorder", {"output": str(out), "topics": ["transition"],
                                   "flush_interval_s": 0.2})
    ln = procs.start("learner", {"live": True, "samples_per_pair": 2, "horizon": 3,
                                 "relearn_every_episodes": 1000})
    with ros_client() as (node, ex):
        est = []
        node.create_subscription(RewardEstimate, "learned_reward", est.append, QOS_DATA)
        pub = node.create_publisher(Transition, "transition", QOS_DATA)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 2, 30, [rec, ln]), \
            procs.outputs()
        probes = probe_round_trip(ex, pub, lambda k: _transition(k, 0, 1 + k), lambda: est,
                                  [rec, ln])
        for k in range(N_FLOOD):
            pub.publish(_big(100, 1 + k, 1000 + k, FLOATS))
        pub.publish(_transition(200, 0, 5000))
        assert spin_until(ex, lambda: any(e.episode_id == 200 for e in est), 30, [rec, ln]), \
            procs.outputs()
        # readers hold 8 samples at most (the package's Fast DDS profile): a slower reader gets
        # the rest of the flood as it takes them; every sample acknowledged = every one stored
        assert not wait_acked(node, {"transition": pub}, 120), procs.outputs()
        spin_until(ex, lambda: False, 0.5)
        for p in (rec, ln):
            p.send(signal.SIGINT)
            assert wait_exit(p, 20) == 0, procs.outputs()
    s = rec.summary()
    assert s["dropped"] == {"/transition": {"too_large": N_FLOOD}}, s
    assert 1 <= s["recorded"]["/transition"] <= probes + 1, s
    s = ln.summary()
    assert s["dropped"] == {"too_large": N_FLOOD}, s
    assert s["estimates_published"] == len(est) and len(est) >= 2, (s, len(est))
