"""Property-based fuzzing (hypothesis) of the node callbacks themselves, on node objects built in
this process (simulator ``action`` and ``recorder/ack``; demonstrator and executor ``observation``;
executor ``episode_event`` and ``reward_model``; recorder every recorded topic and
``recorder/resend``; learner ``transition``): every malformed message is counted once under its
reason and dropped (nothing published / recorded / learned), the node keeps working."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mce_irl_ros.ros import conversions as conv
from tests.nodes._fuzz_strategies import (  # noqa: E402
    NODE,
    bad_action,
    bad_estimate,
    bad_event,
    bad_observation,
    bad_reward_model,
    bad_transition,
    long_text,
    valid_action,
    valid_estimate,
    valid_event,
    valid_joint_state,
    valid_observation,
    valid_transition,
)
from tests.nodes._ros_helpers import node_in_process as _node  # noqa: F401
from tests.nodes._ros_helpers import ros_ctx, ros_domain  # noqa: F401

msgs = pytest.importorskip("mce_irl_interfaces.msg")



# --------------------------------------------------------------------------- node callbacks



def test_simulator_action_callback(ros_ctx):
    from mce_irl_ros.nodes.simulator import Simulator

    sim = _node(Simulator, ros_ctx, episode_length=1000, action_timeout_s=0.0)
    try:
        sim._begin()
        stamp = [10]

        @NODE
        @given(st.lists(bad_action(), min_size=1, max_size=8), st.data())
        def prop(batch, data):
            before, t0 = Counter(sim.drops.counts), sim.ep.t
            ep = sim.ep.id
            want = Counter()
            for m, reason in batch:
                m.episode_id, m.step = ep, sim.ep.t
                if m.header.stamp.nanosec < 10 ** 9:
                    conv.ns_to_time(stamp[0], m.header.stamp)
                sim._on_action(m)
                want[reason] += 1
            sim._on_action(valid_action(ep, sim.ep.t + data.draw(st.integers(1, 5)), stamp[0]))
            sim._on_action(valid_action(ep + data.draw(st.integers(1, 10 ** 6)), sim.ep.t,
                                        stamp[0]))
            want.update({"stale_step": 1, "stale_episode": 1})
            assert sim.ep.t == t0                      # nothing above stepped
            stamp[0] += 10
            sim._on_action(valid_action(ep, sim.ep.t, stamp[0]))
            assert sim.ep.t == t0 + 1 and sim.stats.steps == t0 + 1
            sim._on_action(valid_action(ep, sim.ep.t, stamp[0] - 5))   # older than the last
            want["out_of_order"] += 1
            assert sim.ep.t == t0 + 1
            got = Counter(sim.drops.counts)
            got.subtract(before)
            assert +got == want, (got, want)

        prop()
        assert sim.stats.actions_used == sim.ep.t
    finally:
        sim.destroy_node()


def _observer_property(node, on_obs, published):
    """Drive an observation consumer (demonstrator / executor): malformed observations are
    dropped by reason (nothing published); valid ones, repeats too, are answered."""
    ep = [1000]
    stamp = [1]

    @NODE
    @given(st.lists(bad_observation(), min_size=1, max_size=8), st.data())
    def prop(batch, data):
        drops = node.drops if hasattr(node, "drops") else node.obs_drops
        before, pub0 = Counter(drops.counts), published()
        e = ep[0]
        ep[0] += 1
        on_obs(valid_observation(e, 0, stamp[0]))           # a new episode
        want = Counter()
        for m, reason in batch:
            m.episode_id, m.step = e, 1
            if m.header.stamp.nanosec < 10 ** 9:
                conv.ns_to_time(stamp[0] + 1, m.header.stamp)
            on_obs(m)
            want[reason] += 1
        on_obs(valid_observation(e, 1, stamp[0] + 1))
        on_obs(valid_observation(e, 1, stamp[0] + 2))       # re-sent: answered again
        on_obs(valid_observation(e, 2, stamp[0]))           # stamp older than the last
        want["out_of_order"] += 1
        on_obs(valid_observation(e - 20, 3, stamp[0] + 3))  # a forgotten older episode
        want["unknown_episode"] += 1
        stamp[0] += 10
        got = Counter(drops.counts)
        got.subtract(before)
        assert +got == want, (got, want)
        assert published() - pub0 == 3

    prop()


def test_demonstrator_observation_callback(ros_ctx):
    from mce_irl_ros.nodes.demonstrator import Demonstrator

    d = _node(Demonstrator, ros_ctx, policy="random", match_timeout_s=0.0)
    try:
        _observer_property(d, d._on_observation, lambda: d.actions_published)
        assert d.observations_repeated >= 1
    finally:
        d.destroy_node()


@pytest.fixture(scope="module")
def small_model_file(tmp_path_factory):
    from mce_irl_ros.io.reward_model import save_reward_model
    from mce_irl_ros.learning import pipeline as pl

    bins = (4, 4)
    m = pl.RewardModel(np.linspace(-1, 1, 16), (-1.0, -1.0), (1.0, 1.0), bins, 9, 1.0, 10,
                       "point_mass_risky", "test", "fuzz-model")
    return save_reward_model(m, tmp_path_factory.mktemp("fz") / "m.safetensors")


def test_executor_callbacks(ros_ctx, small_model_file):
    from mce_irl_ros.nodes.executor import Executor

    ex = _node(Executor, ros_ctx, reward_model_file=str(small_model_file), samples_per_pair=2,
               num_episodes=0)
    try:
        _observer_property(ex, ex._on_observation, lambda: ex.actions_published)
        assert ex.observations_repeated >= 1

        # episode_event: malformed, duplicate and unknown-episode ENDs are dropped
        @NODE
        @given(st.lists(bad_event(), min_size=1, max_size=6))
        def events(batch):
            before = Counter(ex.other_drops.counts)
            want = Counter(r for _, r in batch)
            for m, _ in batch:
                ex._on_event(m)
            got = Counter(ex.other_drops.counts)
            got.subtract(before)
            assert +got == want, (got, want)

        events()
        acted = max(ex._acted)
        n = len(ex.returns)
        ex._on_event(valid_event(conv.EVENT_END, acted, 3, 10 ** 12))
        ex._on_event(valid_event(conv.EVENT_END, acted, 3, 10 ** 12))       # duplicate
        ex._on_event(valid_event(conv.EVENT_END, 10 ** 15, 3, 10 ** 12))    # never acted in
        assert len(ex.returns) == n + 1
        assert ex.other_drops.counts["duplicate"] == 1
        assert ex.other_drops.counts["unknown_episode"] == 1

        # a restarted simulator reusing an id (first_episode_id 0 again): the executor forgets
        # that episode's cached actions and counts its END again
        r = 7 * 10 ** 15
        for t in range(3):
            ex._on_observation(valid_observation(r, t, r + t))
        ex._on_event(valid_event(conv.EVENT_START, r, 0, r))
        ex._on_event(valid_event(conv.EVENT_END, r, 3, r + 3))
        assert {k for k in ex._last_action if k[0] == r} == {(r, 0), (r, 1), (r, 2)}
        ex._on_observation(valid_observation(r, 0, r + 10))         # RESTART of episode r
        assert {k for k in ex._last_action if k[0] == r} == {(r, 0)}
        ex._on_event(valid_event(conv.EVENT_START, r, 0, r + 10))
        ex._on_event(valid_event(conv.EVENT_END, r, 3, r + 13))
        assert len(ex.returns) == n + 3

        # reward_model on the topic: malformed ones are counted, the policy is kept
        policy = ex.policy

        @NODE
        @given(bad_reward_model(max_elements=1 << 12))
        def models(case):
            m, reason = case
            before = ex.other_drops.counts.get("reward_model", 0)
            ex._on_reward_model(m)
            assert ex.other_drops.counts["reward_model"] == before + 1
            assert ex.policy is policy

        ex.max_reward_elements = 1 << 12
        models()
    finally:
        ex.destroy_node()


def test_recorder_callbacks_record_only_the_valid(ros_ctx, tmp_path):
    from rclpy.serialization import serialize_message

    from mce_irl_ros.io import bag
    from mce_irl_ros.nodes.recorder import Recorder

    out = tmp_path / "bag"
    rec = _node(Recorder, ros_ctx, output=str(out), max_message_bytes=100_000)
    cbs = {s.topic_name: s.callback for s in rec.subs}
    strategies = {"/observation": (bad_observation, valid_observation),
                  "/action": (bad_action, valid_action),
                  "/transition": (bad_transition, valid_transition),
                  "/evaluation/true_reward": (bad_estimate, valid_estimate)}
    counter = {"ep": 10_000, "stamp": 10}
    valid_sent = Counter()
    try:
        @NODE
        @given(st.sampled_from(sorted(strategies)), st.data())
        def prop(topic, data):
            bad, good = strategies[topic]
            drops = rec.drops[topic]
            before = Counter(drops.counts)
            counter["ep"] += 1
            e, s = counter["ep"], counter["stamp"]
            counter["stamp"] += 100
            want = Counter()
            cbs[topic](serialize_message(good(e, 0, s)))
            valid_sent[topic] += 1
            for m, reason in data.draw(st.lists(bad(episode=e, step=1, stamp_ns=s + 1),
                                                max_size=6)):
                raw = serialize_message(m)
                if len(raw) > 100_000:
                    reason = "too_large"  # refused before decoding
                cbs[topic](raw)
                want[reason] += 1
            cbs[topic](serialize_message(good(e, 1, s + 1)))
            cbs[topic](serialize_message(good(e, 1, s + 2)))       # duplicate
            cbs[topic](serialize_message(good(e, 2, s)))           # stamp older
            cbs[topic](serialize_message(good(e - 5000, 2, s + 3)))  # never seen, older
            valid_sent[topic] += 1
            want.update({"duplicate": 1, "out_of_order": 1, "unknown_episode": 1})
            got = Counter(drops.counts)
            got.subtract(before)
            assert +got == +want, (topic, got, want)

        prop()
        # episode_event and joint_states too
        ev = cbs["/episode_event"]
        ev(serialize_message(valid_event(conv.EVENT_START, 7, 0, 5)))
        ev(serialize_message(valid_event(conv.EVENT_START, 7, 0, 6)))       # duplicate
        js = cbs["/joint_states"]
        js(serialize_message(valid_joint_state(50)))
        js(serialize_message(valid_joint_state(40)))                         # older stamp
        m = valid_joint_state(60)
        m.position = [0.0, 1.0, 2.0]                                         # wrong length
        js(serialize_message(m))
        assert rec.drops["/episode_event"].counts == {"duplicate": 1}
        assert rec.drops["/joint_states"].total == 2
        assert rec.recorded == {**{t: valid_sent[t] for t in strategies}, "/episode_event": 1,
                                "/joint_states": 1}
    finally:
        rec.close()
        rec.destroy_node()
    # nothing malformed, duplicated or out of order made it into the bag
    with bag.BagReader(out) as reader:
        keys = Counter()
        for m in reader.messages():
            conv.validate_message(m.msgtype, m.msg)
            if hasattr(m.msg, "step"):
                keys[(m.topic, m.msg.episode_id, m.msg.step)] += 1
    assert max(keys.values()) == 1
    assert sum(keys.values()) == sum(valid_sent.values())


def test_learner_transition_callback(ros_ctx):
    from mce_irl_ros.nodes.learner import Learner

    ln = _node(Learner, ros_ctx, live=True, samples_per_pair=2, horizon=3,
               relearn_every_episodes=1000)
    counter = {"ep": 0, "stamp": 10}
    try:
        @NODE
        @given(st.lists(bad_transition(), max_size=8))
        def prop(batch):
            before, est0, live0 = Counter(ln.drops.counts), ln._estimates, len(ln._live)
            counter["ep"] += 1
            e, s = counter["ep"], counter["stamp"]
            counter["stamp"] += 100
            want = Counter()
            for m, reason in batch:
                m.episode_id = e
                if m.header.stamp.nanosec < 10 ** 9:
                    conv.ns_to_time(s, m.header.stamp)
                ln.on_transition(m)
                want[reason] += 1
            ln.on_transition(valid_transition(e, 0, s))
            ln.on_transition(valid_transition(e, 0, s + 1))    # duplicate
            ln.on_transition(valid_transition(e, 1, s - 1))    # older stamp
            want.update({"duplicate": 1, "out_of_order": 1})
            got = Counter(ln.drops.counts)
            got.subtract(before)
            assert +got == want, (got, want)
            assert ln._estimates == est0 + 1 and len(ln._live) == live0 + 1

        prop()
    finally:
        ln.on_shutdown("test")
        ln._worker.join(30)
        ln.destroy_node()


# --------------------------------------------------------------------------- recorder/ack, recorder/resend

@st.composite
def bad_ack(draw):
    """A RecorderAck with one drawn fault, and the reason it must be dropped with."""
    from mce_irl_interfaces.msg import RecorderAck

    m = RecorderAck()
    m.session, m.bag = "host:1:2", "host:/bags/run"
    n = draw(st.integers(1, 4))
    m.topics = [f"/t{k}" for k in range(n)]
    m.stamps_ns = [draw(st.integers(-1, 2 ** 62)) for _ in range(n)]
    fault = draw(st.sampled_from(["lengths", "relative", "below", "no_session", "many",
                                  "long_session", "resend_lengths", "resend_below", "nanosec",
                                  "frame_id", "publisher_lengths"]))
    if fault == "lengths":
        m.stamps_ns = list(m.stamps_ns) + [1]
        return m, "inconsistent"
    if fault == "relative":
        m.topics = [t.lstrip("/") for t in m.topics]
        return m, "out_of_range"
    if fault == "below":
        m.stamps_ns = [draw(st.integers(-2 ** 63, -2))] + list(m.stamps_ns)[1:]
        return m, "out_of_range"
    if fault == "no_session":
        m.session = ""
        return m, "wrong_length"
    if fault == "many":
        k = conv.MAX_ACK_TOPICS + draw(st.integers(1, 50))
        m.topics, m.stamps_ns = [f"/t{i}" for i in range(k)], [1] * k
        return m, "too_large"
    if fault == "long_session":
        m.session = draw(long_text)
        return m, "too_large"
    if fault == "resend_lengths":
        m.resend_after_ns = [1] * n
        m.resend_before_ns = [1] * (n + 1)
        return m, "inconsistent"
    if fault == "resend_below":
        m.resend_after_ns = [-5] * n
        m.resend_before_ns = [-1] * n
        return m, "out_of_range"
    if fault == "publisher_lengths":
        m.publishers = [1] * (n + draw(st.integers(1, 3)))
        return m, "inconsistent"
    if fault == "nanosec":
        m.header.stamp.nanosec = 10 ** 9 + draw(st.integers(0, 10 ** 6))
        return m, "out_of_range"
    m.header.frame_id = draw(long_text)
    return m, "too_large"


def test_simulator_ack_callback(ros_ctx):
    from mce_irl_ros.nodes.simulator import Simulator

    sim = _node(Simulator, ros_ctx, action_timeout_s=0.0)
    try:
        @NODE
        @given(st.lists(bad_ack(), max_size=6))
        def prop(batch):
            before = Counter(sim.io.ack_drops.counts)
            want = Counter()
            for m, reason in batch:
                sim.io.on_ack(m)
                want[reason] += 1
            got = Counter(sim.io.ack_drops.counts)
            got.subtract(before)
            assert +got == want, (got, want)
            assert not sim.resend.sessions and not sim.resend.active

        prop()
        good = conv.recorder_ack_msg("host:/b", "s1", {"/transition": 5})
        sim.io.on_ack(good)
        assert list(sim.resend.sessions) == ["s1"] and sim.resend.active
    finally:
        sim.destroy_node()


@st.composite
def bad_resend_item(draw, topics):
    """(topic, bytes, reason) of one re-sent item that must be dropped."""
    from rclpy.serialization import serialize_message

    fault = draw(st.sampled_from(["unknown_topic", "junk", "truncated", "wrong_type",
                                  "malformed", "too_large"]))
    good = serialize_message(valid_transition(1, 1, 100))
    if fault == "unknown_topic":
        t = draw(st.text("abcxyz/", min_size=1, max_size=20))
        if ("/" + t.lstrip("/")) in topics:
            t = "not_recorded"
        return "/" + t.lstrip("/"), good, "unknown_topic"
    if fault == "junk":
        return "/transition", draw(st.binary(min_size=0, max_size=64)), "undecodable"
    if fault == "truncated":
        return "/transition", good[:draw(st.integers(0, len(good) - 8))], "undecodable"
    if fault == "wrong_type":     # a valid Observation sent as a Transition
        return "/transition", serialize_message(valid_observation(1, 1, 100)), "undecodable"
    if fault == "malformed":
        m, reason = draw(bad_transition(episode=1, step=1, stamp_ns=100))
        raw = serialize_message(m)
        return "/transition", raw, ("too_large" if len(raw) > 100_000 else reason)
    return "/transition", b"\x00\x01\x00\x00" + b"\x00" * 100_001, "too_large"


def test_recorder_resend_callback_records_only_the_valid(ros_ctx, tmp_path):
    from rclpy.serialization import serialize_message

    from mce_irl_ros.io import bag
    from mce_irl_ros.nodes.recorder import Recorder

    out = tmp_path / "bag"
    rec = _node(Recorder, ros_ctx, output=str(out), max_message_bytes=100_000)
    topics = set(rec.recording.classes)
    counter = {"stamp": 1000, "written": 0}
    try:
        @NODE
        @given(st.data())
        def prop(data):
            items = data.draw(st.lists(bad_resend_item(topics), max_size=6))
            before = Counter(rec.resend_drops.counts)
            want = Counter(r for _, _, r in items)
            counter["stamp"] += 10
            valid = ("/transition", serialize_message(valid_transition(2, 0, counter["stamp"])))
            batch = [(t, d) for t, d, _ in items] + [valid]
            rec._on_resend(conv.resend_batch_msg(rec.session, batch, stamp_ns=1))
            counter["written"] += 1
            got = Counter(rec.resend_drops.counts)
            got.subtract(before)
            assert +got == want, (got, want)
            assert rec.ledger.resent_recorded == counter["written"]

        prop()
        from mce_irl_interfaces.msg import RecordedMessage, ResendBatch

        big = ResendBatch()
        big.session = rec.session
        big.messages = [RecordedMessage(topic="/transition")] * (conv.MAX_RESEND_MESSAGES + 1)
        n0 = rec.resend_drops.total
        rec._on_resend(big)
        assert rec.resend_drops.total == n0 + 1 and rec.resend_drops.counts["too_large"] >= 1
    finally:
        rec.close()
        rec.destroy_node()
    with bag.BagReader(out) as reader:
        msgs = list(reader.messages(["/transition"]))
    assert len(msgs) == counter["written"]
    for m in msgs:
        conv.validate_message(m.msgtype, m.msg)

