"""Malformed messages published by a test node to the simulator and the recorder are counted,
logged and dropped (never recorded); nothing crashes. Also drives the lockstep protocol by
hand (this test is the controller) and the simulator/reset service."""
from __future__ import annotations

import math

from mce_irl_ros.io import bag
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

H = 5


def _action(Action, episode, step, values):
    m = Action()
    m.episode_id, m.step = episode, step
    m.action = [float(v) for v in values]
    return m


def test_malformed_messages_counted_and_dropped(procs, tmp_path):
    from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, Transition
    from mce_irl_interfaces.srv import Reset

    out = tmp_path / "bag"
    rec = procs.start("recorder", {"output": str(out), "stop_after_episodes": 1})
    sim = procs.start("simulator", {"num_episodes": 1, "episode_length": H,
                                    "wait_for_recorder": True, "action_timeout_s": 0.0})
    with ros_client() as (node, ex):
        obs, events = [], []
        node.create_subscription(Observation, "observation", obs.append, QOS_DATA)
        node.create_subscription(EpisodeEvent, "episode_event", events.append, QOS_DATA)
        pub_a = node.create_publisher(Action, "action", QOS_DATA)
        pub_t = node.create_publisher(Transition, "transition", QOS_DATA)
        pub_o = node.create_publisher(Observation, "observation", QOS_DATA)
        reset = node.create_client(Reset, "simulator/reset")
        ok = spin_until(ex, lambda: pub_a.get_subscription_count() >= 2  # simulator + recorder
                        and pub_t.get_subscription_count() >= 1
                        and pub_o.get_subscription_count() >= 1
                        and any(o.step == 0 for o in obs), 30, [sim, rec])
        assert ok, procs.outputs()

        def last_obs():
            return obs[-1]

        # --- malformed actions for (episode 0, step 0), then a valid one
        bad_actions = [[1, 2, 3], [math.nan], [math.inf, 0.0], [12.0], [1.5], [0.5, 2.0]]
        for v in bad_actions:
            pub_a.publish(_action(Action, 0, 0, v))
        pub_a.publish(_action(Action, 0, 3, [1.0]))    # stale step
        pub_a.publish(_action(Action, 99, 0, [1.0]))   # wrong episode
        # --- malformed data for the recorder
        t_bad = conv.transition_msg(0, 0, [0.0] * 4, [1.0], [0.0] * 4)
        t_bad.state = [0.0, 0.0, 0.0]
        pub_t.publish(t_bad)
        t_nan = conv.transition_msg(0, 0, [0.0] * 4, [1.0], [0.0] * 4)
        t_nan.next_state = [0.0, math.nan, 0.0, 0.0]
        pub_t.publish(t_nan)
        o_bad = Observation()
        o_bad.observation = [1.0, 2.0]
        pub_o.publish(o_bad)
        o_inf = Observation()
        o_inf.observation = [1.0, math.inf, 0.0, 0.0]
        pub_o.publish(o_inf)

        # the recorder must have all of it before it can stop: wait for its acknowledgements
        from rclpy.duration import Duration

        for pub in (pub_a, pub_t, pub_o):
            assert pub.wait_for_all_acked(Duration(seconds=10)), procs.outputs()

        pub_a.publish(_action(Action, 0, 0, [1.0]))            # valid discrete: E
        assert spin_until(ex, lambda: last_obs().step == 1, 10, [sim]), procs.outputs()
        pub_a.publish(_action(Action, 0, 1, [0.5, -0.5]))      # valid continuous
        assert spin_until(ex, lambda: last_obs().step == 2, 10, [sim]), procs.outputs()

        # --- reset mid-episode: TRUNCATED for episode 0, START of episode 1 with our seed
        assert reset.wait_for_service(10)
        fut = reset.call_async(Reset.Request(seed=123, use_seed=True))
        assert spin_until(ex, fut.done, 10, [sim]), procs.outputs()
        resp = fut.result()
        assert resp.success and resp.episode_id == 1 and len(resp.observation) == 4, resp
        # --- play episode 1 to its END
        for t in range(H):
            assert spin_until(ex, lambda t=t: last_obs().episode_id == 1 and last_obs().step == t,
                              10, [sim]), procs.outputs()
            pub_a.publish(_action(Action, 1, t, [0.0]))
        assert wait_exit(sim, 20) == 0, procs.outputs()
        assert spin_until(ex, lambda: any(e.event == conv.EVENT_END for e in events), 5)
    assert wait_exit(rec, 20) == 0, procs.outputs()

    ev = [(e.event, e.episode_id, e.steps) for e in events]
    assert (conv.EVENT_TRUNCATED, 0, 2) in ev and (conv.EVENT_END, 1, H) in ev, ev
    assert [e.seed for e in events if e.episode_id == 1 and e.event == conv.EVENT_START] == [123]

    s = sim.summary()
    assert s["dropped"] == {"wrong_length": 1, "non_finite": 2, "out_of_range": 2,
                            "not_integer": 1, "stale_step": 1, "stale_episode": 1}, s
    assert s["actions_dropped"] == 8
    assert s["transitions_published"] == 2 + H
    assert s["episodes_truncated"] == 1 and s["episodes_ended"] == 1
    assert "dropped action: action: wrong length 3, expected 1 or 2" in sim.output

    r = rec.summary()
    assert r["dropped"]["/transition"] == {"wrong_length": 1, "non_finite": 1}, r
    assert r["dropped"]["/observation"] == {"wrong_length": 1, "non_finite": 1}, r
    assert sum(r["dropped"]["/action"].values()) == len(bad_actions), r
    assert r["recorded"]["/transition"] == 2 + H
    assert r["recorded"]["/action"] == 2 + 2 + H  # the stale ones are well-formed: recorded

    # nothing malformed made it into the bag
    with bag.BagReader(out) as reader:
        n = 0
        for m in reader.messages():
            conv.validate_message(m.msgtype, m.msg)
            n += m.topic == "/transition"
    assert n == 2 + H
