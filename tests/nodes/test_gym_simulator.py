"""simulator / demonstrator / recorder on a gymnasium task (``task: seals/Swimmer-v1``): the
expert's demonstrations recorded through ROS are the transitions of the same policy rolled out
directly (bit for bit), with the env's joints on joint_states and its reward on
evaluation/true_reward; actions of the wrong length are counted and dropped."""
from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("seals")
pytest.importorskip("stable_baselines3")

from tests.nodes._ros_helpers import procs, ros_domain, wait_exit  # noqa: F401

ENV = "seals/Swimmer-v1"
EXPERT = Path(__file__).resolve().parents[2] / "bench" / "experts" / "seals_Swimmer-v1_ppo_mc_b32.safetensors"
EPISODES, H, SEED0 = 2, 40, 10_000


def _direct_rollouts():
    import gymnasium as gym

    from mce_irl_ros.learning.sb3.generator import load_policy

    expert = load_policy(EXPERT, seed=1)
    env = gym.make(ENV)
    rows = []
    for e in range(EPISODES):
        o, _ = env.reset(seed=SEED0 + e)
        for t in range(H):
            a = np.clip(expert.act(o)[0], -1.0, 1.0)
            o2, r, *_ = env.step(a.astype(np.float32))
            rows.append((e, t, o, a, o2, r))
            o = o2
    return rows


def test_swimmer_demonstrations_through_ros_equal_direct_rollouts(procs, tmp_path):
    from mce_irl_ros.io.bag import BagReader

    bag = tmp_path / "swimmer"
    rec = procs.start("recorder", {"output": str(bag), "stop_after_episodes": EPISODES,
                                   "state_dim": 10, "action_dim": 2,
                                   "topics": ["transition", "action", "observation", "episode_event",
                                              "evaluation/true_reward", "joint_states"]})
    demo = procs.start("demonstrator", {"task": ENV, "policy": "sb3", "sb3_policy": str(EXPERT),
                                        "seed": 1, "executor": "single"})
    sim = procs.start("simulator", {"task": ENV, "episode_length": H, "num_episodes": EPISODES,
                                    "seed": SEED0, "wait_for_recorder": True, "executor": "single"})
    try:
        assert wait_exit(sim, 120) == 0, procs.outputs()
        assert wait_exit(rec, 30) == 0, procs.outputs()
        demo.stop(signal.SIGINT)
    except BaseException:
        print(procs.outputs())
        raise
    s_sim, s_rec = sim.summary(), rec.summary()
    assert s_sim["transitions_published"] == EPISODES * H and s_sim["actions_dropped"] == 0, s_sim
    # the recorder validated every message against the task's dims (10-d states, 2-d actions)
    assert s_rec["dropped_total"] == 0 and s_rec["recorded"]["/transition"] == EPISODES * H, s_rec

    want = _direct_rollouts()
    with BagReader(bag) as r:
        tr = [m.msg for m in r.messages(["/transition"])]
        true_r = [m.msg for m in r.messages(["/evaluation/true_reward"])]
        joints = [m.msg for m in r.messages(["/joint_states"])]
    assert len(tr) == len(want) == EPISODES * H
    for m, (e, t, o, a, o2, _rew) in zip(tr, want):
        assert (m.episode_id, m.step) == (e, t)
        np.testing.assert_array_equal(np.asarray(m.state), o)
        np.testing.assert_array_equal(np.asarray(m.action), a)
        np.testing.assert_array_equal(np.asarray(m.next_state), o2)
        assert m.truncated == (t == H - 1)
    assert [x.reward for x in true_r] == [w[5] for w in want]
    assert joints and list(joints[0].name) == ["slider1", "slider2", "free_body_rot", "motor1_rot",
                                               "motor2_rot"]


def test_gym_simulator_drops_actions_of_the_wrong_length(procs):
    """A point-mass controller (2-element actions) against Hopper (3): every action is dropped
    by reason, and the simulator, still waiting for a valid one, re-publishes its observation."""
    from mce_irl_interfaces.msg import Action, Observation

    from tests.nodes._ros_helpers import ros_client, spin_until

    sim = procs.start("simulator", {"task": "seals/Hopper-v1", "num_episodes": 1,
                                    "wait_for_subscribers": 1, "action_timeout_s": 0.5,
                                    "executor": "single"})
    seen = []
    with ros_client() as (node, ex):
        pub = node.create_publisher(Action, "action", 10)
        node.create_subscription(Observation, "observation", lambda m: seen.append(m), 10)
        assert spin_until(ex, lambda: seen and pub.get_subscription_count() > 0, 60), procs.outputs()
        assert len(seen[0].observation) == 12   # Hopper's observation
        for _k in range(3):
            a = Action()
            a.episode_id, a.step = seen[0].episode_id, 0
            a.action = [0.0, 0.0]
            pub.publish(a)
            ex.spin_once(timeout_sec=0.2)
        # no valid action within action_timeout_s: the observation of step 0 comes again
        assert spin_until(ex, lambda: len(seen) >= 2, 30), procs.outputs()
        assert (seen[-1].episode_id, seen[-1].step) == (seen[0].episode_id, 0)
    sim.stop(signal.SIGINT)
    s = sim.summary()
    assert s["steps"] == 0 and s["observations_republished"] >= 1, s
    assert s["actions_received"] >= 1 and s["actions_dropped"] == s["actions_received"], s
    assert "wrong_length" in s["dropped"], s
