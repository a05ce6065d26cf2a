"""Real node processes fed hypothesis-drawn batches of malformed messages (a few examples
each): every node counts each message under its reason and drops it (summary line), logs a
rate-limited line, never records / learns / answers it, and is still alive and answering
afterwards. The strategies are the in-process ones (_fuzz_strategies.py); which batches
are drawn is hypothesis' choice, the expected counts follow from them.
"""
from __future__ import annotations

import signal
from collections import Counter

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mce_irl_ros.io import bag
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED
from tests.nodes._fuzz_strategies import (
    bad_action,
    bad_estimate,
    bad_event,
    bad_joint_state,
    bad_observation,
    bad_transition,
    valid_action,
    valid_estimate,
    valid_event,
    valid_joint_state,
    valid_observation,
    valid_reward_model,
    valid_transition,
)
from tests.nodes._ros_helpers import (  # noqa: F401 - procs, ros_domain: fixtures
    probe_round_trip,
    procs,
    ros_client,
    ros_domain,
    spin_until,
    wait_exit,
)

BATCH = settings(max_examples=3, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck))


def _acked(*pubs, timeout=10.0):
    from rclpy.duration import Duration

    return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in pubs)


def _check_drop_log(proc, what):
    lines = [ln for ln in proc.output.splitlines() if f"dropped {what}" in ln]
    assert lines, proc.output[-3000:]
    return lines


def test_simulator_process_drops_bad_actions(procs):
    from mce_irl_interfaces.msg import Action, Observation

    sim = procs.start("simulator", {"num_episodes": 0, "episode_length": 200,
                                    "action_timeout_s": 0.0})
    with ros_client() as (node, ex):
        obs = []
        node.create_subscription(Observation, "observation", obs.append, QOS_DATA)
        pub = node.create_publisher(Action, "action", QOS_DATA)
        assert spin_until(ex, lambda: obs, 30, [sim]), procs.outputs()
        want = Counter()
        stamp = [100]

        @BATCH
        @given(st.lists(bad_action(), min_size=5, max_size=25))
        def batch(msgs):
            t = obs[-1].step
            for m, reason in msgs:
                m.episode_id, m.step = 0, t
                if m.header.stamp.nanosec < 10 ** 9:
                    conv.ns_to_time(stamp[0], m.header.stamp)
                pub.publish(m)
                want[reason] += 1
            pub.publish(valid_action(0, t + 3, stamp[0]))          # stale step
            pub.publish(valid_action(7, t, stamp[0]))              # not the running episode
            want.update({"stale_step": 1, "stale_episode": 1})
            stamp[0] += 10
            pub.publish(valid_action(0, t, stamp[0]))              # still answering
            assert spin_until(ex, lambda: obs[-1].step == t + 1, 20, [sim]), procs.outputs()

        batch()
        sim.send(signal.SIGINT)
        assert wait_exit(sim, 20) == 0, procs.outputs()
    s = sim.summary()
    assert Counter(s["dropped"]) == want, (s["dropped"], want)
    assert s["steps"] == s["actions_used"] == 3
    _check_drop_log(sim, "action")


def _observer_batches(pub, actions, probed, ex, proc, want, first_episode):
    """Drawn bad observations between valid ones, episode ``first_episode`` on; answers to
    episodes below it go to ``probed`` (the round-trip probes, episodes 3000, 3001, ...)."""
    probe_round_trip(ex, pub, lambda k: valid_observation(3000 + k, 0, 1 + k), lambda: probed, [proc])
    ep = [first_episode]
    stamp = [100]

    @BATCH
    @given(st.lists(bad_observation(), min_size=5, max_size=25))
    def batch(msgs):
        e, s = ep[0], stamp[0]
        ep[0] += 1
        stamp[0] += 100
        n0 = len(actions)
        pub.publish(valid_observation(e, 0, s))
        for m, reason in msgs:
            m.episode_id, m.step = e, 1
            if m.header.stamp.nanosec < 10 ** 9:
                conv.ns_to_time(s + 1, m.header.stamp)
            pub.publish(m)
            want[reason] += 1
        pub.publish(valid_observation(e, 2, s - 1))                 # older stamp
        pub.publish(valid_observation(e - 1000, 3, s + 2))          # forgotten older episode
        want.update({"out_of_order": 1, "unknown_episode": 1})
        pub.publish(valid_observation(e, 1, s + 3))
        pub.publish(valid_observation(e, 1, s + 4))                 # re-sent: answered again
        assert spin_until(ex, lambda: len(actions) >= n0 + 3, 20, [proc]), proc.output[-3000:]
        assert [(a.episode_id, a.step) for a in actions[n0:]] == [(e, 0), (e, 1), (e, 1)]
        assert actions[-1].action == actions[-2].action             # the same action again

    batch()


def test_demonstrator_process_drops_bad_observations(procs):
    from mce_irl_interfaces.msg import Action, Observation

    d = procs.start("demonstrator", {"policy": "random"})
    with ros_client() as (node, ex):
        actions, probed = [], []
        node.create_subscription(Action, "action", lambda a: (probed if a.episode_id < 5000 else actions)
                                 .append(a), QOS_DATA)
        pub = node.create_publisher(Observation, "observation", QOS_DATA)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1
                          and node.count_publishers("action") >= 1, 30, [d]), procs.outputs()
        want = Counter()
        _observer_batches(pub, actions, probed, ex, d, want, 5000)
        d.send(signal.SIGINT)
        assert wait_exit(d, 20) == 0, procs.outputs()
    s = d.summary()
    assert Counter(s["dropped"]) == want, (s["dropped"], want)
    assert s["observations_repeated"] == 3
    _check_drop_log(d, "observation")


def test_executor_process_drops_bad_input(procs):
    from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, RewardModel

    exe = procs.start("executor", {"num_episodes": 0, "samples_per_pair": 2})
    with ros_client() as (node, ex):
        actions, probed = [], []
        node.create_subscription(Action, "action", lambda a: (probed if a.episode_id < 5000 else actions)
                                 .append(a), QOS_DATA)
        pub = node.create_publisher(Observation, "observation", QOS_DATA)
        pub_ev = node.create_publisher(EpisodeEvent, "episode_event", QOS_DATA)
        pub_m = node.create_publisher(RewardModel, "reward_model", QOS_LATCHED)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1
                          and pub_m.get_subscription_count() >= 1
                          and pub_ev.get_subscription_count() >= 1, 30, [exe]), procs.outputs()
        pub_m.publish(valid_reward_model(4))
        assert exe.wait_output(r"policy for reward model m1 .* ready", 30), procs.outputs()
        want = Counter()
        _observer_batches(pub, actions, probed, ex, exe, want, 5000)
        # reward_model (latched, depth 1: only the latest counts): a malformed one is refused
        m = valid_reward_model(4, "m2")
        m.reward = [float("nan")] * 16
        pub_m.publish(m)
        assert _acked(pub_m), procs.outputs()
        assert exe.wait_output(r"dropped message: unusable reward model", 20), procs.outputs()
        # episode_event: malformed, then a duplicate and an END of an episode it never acted in
        other = Counter()

        @BATCH
        @given(st.lists(bad_event(), min_size=3, max_size=15))
        def events(msgs):
            for m, reason in msgs:
                pub_ev.publish(m)
                other[reason] += 1

        events()
        for m in (valid_event(conv.EVENT_END, 5000, 3, 10 ** 12),     # acted in: counted
                  valid_event(conv.EVENT_END, 5000, 3, 10 ** 12),     # duplicate
                  valid_event(conv.EVENT_END, 10 ** 15, 3, 10 ** 12)):  # never acted in
            pub_ev.publish(m)
        other.update({"duplicate": 1, "unknown_episode": 1})
        assert _acked(pub_ev), procs.outputs()
        n0 = len(actions)
        pub.publish(valid_observation(9999, 0, 10 ** 13))             # still answering
        assert spin_until(ex, lambda: len(actions) > n0, 20, [exe]), procs.outputs()
        exe.send(signal.SIGINT)
        assert wait_exit(exe, 20) == 0, procs.outputs()
    s = exe.summary()
    other["reward_model"] = 1
    assert Counter(s["dropped"]) == want, (s["dropped"], want)
    assert Counter(s["other_dropped"]) == other, (s["other_dropped"], other)
    assert s["models_received"] == 1 and s["episodes"] == 1 and s["reward_model_id"] == "m1"


def test_recorder_process_records_only_valid(procs, tmp_path):
    from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, RewardEstimate, Transition
    from sensor_msgs.msg import JointState

    out = tmp_path / "bag"
    rec = procs.start("recorder", {"output": str(out), "flush_interval_s": 0.2,
                                   "max_message_bytes": 100_000})
    topics = {"observation": (Observation, bad_observation, valid_observation),
              "action": (Action, bad_action, valid_action),
              "transition": (Transition, bad_transition, valid_transition),
              "evaluation/true_reward": (RewardEstimate, bad_estimate, valid_estimate)}
    with ros_client() as (node, ex):
        pubs = {t: node.create_publisher(c, t, QOS_DATA) for t, (c, _, _) in topics.items()}
        pubs["episode_event"] = node.create_publisher(EpisodeEvent, "episode_event", QOS_DATA)
        pubs["joint_states"] = node.create_publisher(JointState, "joint_states", QOS_DATA)
        assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1
                                          for p in pubs.values()), 30, [rec]), procs.outputs()
        want = {t: Counter() for t in pubs}
        valid = Counter()
        ep = [100]

        @BATCH
        @given(st.data())
        def batch(data):
            e = ep[0]
            ep[0] += 1
            s = 1000 * e
            for t, (_, bad, good) in topics.items():
                pubs[t].publish(good(e, 0, s))
                for m, reason in data.draw(st.lists(bad(episode=e, step=1, stamp_ns=s + 1),
                                                    min_size=2, max_size=10), label=t):
                    pubs[t].publish(m)
                    want[t][reason] += 1
                pubs[t].publish(good(e, 0, s + 2))                 # duplicate
                pubs[t].publish(good(e, 1, s - 1))                 # older stamp
                pubs[t].publish(good(e - 50, 1, s + 2))            # forgotten older episode
                pubs[t].publish(good(e, 1, s + 3))
                want[t].update({"duplicate": 1, "out_of_order": 1, "unknown_episode": 1})
                valid[t] += 2
            for m, reason in data.draw(st.lists(bad_event(episode=e), max_size=5)):
                pubs["episode_event"].publish(m)
                want["episode_event"][reason] += 1
            pubs["episode_event"].publish(valid_event(conv.EVENT_START, e, 0, s))
            pubs["episode_event"].publish(valid_event(conv.EVENT_START, e, 0, s + 1))
            want["episode_event"]["duplicate"] += 1
            valid["episode_event"] += 1
            for m, reason in data.draw(st.lists(bad_joint_state(stamp_ns=s + 5), max_size=5)):
                pubs["joint_states"].publish(m)
                want["joint_states"][reason] += 1
            pubs["joint_states"].publish(valid_joint_state(s + 5))
            pubs["joint_states"].publish(valid_joint_state(s))     # older stamp
            want["joint_states"]["out_of_order"] += 1
            valid["joint_states"] += 1

        batch()
        assert _acked(*pubs.values()), procs.outputs()

        def counts():  # what the recorder wrote (metadata.yaml, rewritten every 0.2 s)
            try:
                bi = bag.info(out, count_episodes=False)
            except bag.BagError:
                return {}
            return {t.name.lstrip("/"): t.message_count for t in bi.topics}

        assert spin_until(ex, lambda: counts() == dict(valid), 30, [rec]), \
            (counts(), valid, rec.output[-3000:])
        rec.send(signal.SIGINT)
        assert wait_exit(rec, 20) == 0, procs.outputs()
    s = rec.summary()
    for t in pubs:
        assert Counter(s["dropped"].get("/" + t, {})) == want[t], (t, s["dropped"], want[t])
    assert s["recorded"] == {"/" + t: n for t, n in valid.items()}, s
    _check_drop_log(rec, "message on /transition")
    with bag.BagReader(out) as reader:
        for m in reader.messages():
            conv.validate_message(m.msgtype, m.msg)


def test_learner_process_drops_bad_transitions(procs):
    from mce_irl_interfaces.msg import RewardEstimate, Transition

    ln = procs.start("learner", {"live": True, "samples_per_pair": 2, "horizon": 3,
                                 "relearn_every_episodes": 1000})
    with ros_client() as (node, ex):
        est, probed = [], []
        sub = node.create_subscription(   # probes: single-step episodes 500, 501, ...
            RewardEstimate, "learned_reward",
            lambda m: (probed if m.episode_id < 1000 else est).append(m), QOS_DATA)
        pub = node.create_publisher(Transition, "transition", QOS_DATA)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1
                          and sub.get_publisher_count() >= 1, 30, [ln]), procs.outputs()
        probes = probe_round_trip(ex, pub, lambda k: valid_transition(500 + k, 0, 1 + k),
                                  lambda: probed, [ln])
        want = Counter()
        ep = [1000]

        @BATCH
        @given(st.lists(bad_transition(), min_size=5, max_size=25))
        def batch(msgs):
            e = ep[0]
            ep[0] += 1
            s = 1000 * e
            n0 = len(est)
            pub.publish(valid_transition(e, 0, s))
            for m, reason in msgs:
                m.episode_id, m.step = e, 1
                if m.header.stamp.nanosec < 10 ** 9:
                    conv.ns_to_time(s + 1, m.header.stamp)
                pub.publish(m)
                want[reason] += 1
            pub.publish(valid_transition(e, 0, s + 2))                # duplicate
            pub.publish(valid_transition(e, 1, s - 1))                # older stamp
            pub.publish(valid_transition(e - 100, 1, s + 2))          # forgotten older episode
            want.update({"duplicate": 1, "out_of_order": 1, "unknown_episode": 1})
            pub.publish(valid_transition(e, 1, s + 3))
            assert spin_until(ex, lambda: len(est) >= n0 + 2, 20, [ln]), procs.outputs()
            assert [(x.episode_id, x.step) for x in est[n0:]] == [(e, 0), (e, 1)]

        batch()
        ln.send(signal.SIGINT)
        assert wait_exit(ln, 20) == 0, procs.outputs()
    s = ln.summary()
    assert Counter(s["dropped"]) == want, (s["dropped"], want)
    # every probe got an estimate; the ones sent before the match never arrived
    assert s["live_transitions"] == s["estimates_published"] == len(est) + probes
    _check_drop_log(ln, "transition")
    assert np.isfinite(len(est))
