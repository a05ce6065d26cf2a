"""learner node with a neural reward (algorithm airl): from a bag recorded by the real
simulator + demonstrator (an SB3 expert, ``policy: sb3``) + recorder, checkpoint, resume that
continues training, RewardEstimates = the net's g(s), and the start-up refusals.

Budgets are tiny (a few generator iterations): this checks the plumbing; learning itself is
checked in tests/learning/test_generators_sb3.py.
"""
from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from tests.nodes._ros_helpers import (  # noqa: F401 (procs, ros_domain: fixtures)
    learner_endpoints,
    procs,
    ros_client,
    ros_domain,
    spin_until,
    wait_exit,
)

EXPERT = Path(__file__).resolve().parents[1] / "data" / "point_mass_expert_ppo.safetensors"
EPISODES = 4
SMALL = {"gen_episodes": 4, "n_envs": 4, "disc_batch_size": 128, "executor": "single"}


def _record(procs, out: Path):
    rec = procs.start("recorder", {"output": str(out), "stop_after_episodes": EPISODES,
                                   "topics": ["transition", "action", "episode_event"]})
    demo = procs.start("demonstrator", {"policy": "sb3", "sb3_policy": str(EXPERT), "seed": 1,
                                        "executor": "single"})
    sim = procs.start("simulator", {"num_episodes": EPISODES, "seed": 5, "wait_for_recorder": True,
                                    "executor": "single"})
    try:
        assert wait_exit(sim, 90) == 0, procs.outputs()
        assert wait_exit(rec, 30) == 0, procs.outputs()
        demo.stop(signal.SIGINT)
    except BaseException:
        print(procs.outputs())
        raise
    s_demo = demo.summary()
    assert s_demo and s_demo["actions_published"] == EPISODES * 50, procs.outputs()
    return sim.summary()


def test_airl_learner_from_recorded_bag_checkpoint_resume_estimates(procs, tmp_path):
    import torch

    from mce_irl_ros.io.reward_model import load_reward_model
    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning.adversarial_pipeline import AdversarialRun
    from mce_irl_ros.ros.conversions import transition_msg

    bag = tmp_path / "expert"
    s_sim = _record(procs, bag)
    # the SB3 expert takes the safe path: every episode ends at the goal
    assert s_sim["transitions_published"] == EPISODES * 50
    ck = tmp_path / "airl.ckpt.safetensors"
    out = tmp_path / "model" / "airl.safetensors"

    lr1 = procs.start("learner", {"bags": [str(bag)], "algorithm": "airl", "iterations": 2,
                                  "checkpoint": str(ck), "checkpoint_every": 1, "output": str(out),
                                  "exit_after_learning": True, **SMALL}, name="learner1")
    assert wait_exit(lr1, 120) == 0, lr1.output
    o1 = lr1.output
    assert f"{EPISODES} demonstration episodes of 50 steps" in o1
    assert "airl iteration 1/2: loss" in o1 and "airl iteration 2/2" in o1
    m1 = load_reward_model(out)
    assert m1.algorithm == "airl" and m1.reward.shape == (144,) and m1.horizon == 50
    assert m1.metadata["iterations"] == 2 and m1.metadata["env_steps"] == 2 * 4 * 50
    assert len(m1.metadata["history"]["disc_loss"]) == 2
    net_file = tmp_path / "model" / "airl.net.safetensors"
    png = tmp_path / "model" / "airl.curves.png"
    assert net_file.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    st = AdversarialRun.read_checkpoint_state(ck)
    assert st["iteration"] == 2 and st["algorithm"] == "airl"
    assert ck.read_bytes()[8:9] == b"{"                # safetensors, not a pickle

    # resume: continues at iteration 3 up to 3, stays up and answers live transitions
    lr2 = procs.start("learner", {"bags": [str(bag)], "algorithm": "airl", "iterations": 3,
                                  "checkpoint": str(ck), "resume": True, "output": str(out),
                                  **SMALL}, name="learner2")
    try:
        with ros_client("airl_test_client") as (node, ex):
            models, estimates, pub = learner_endpoints(node)
            assert spin_until(ex, lambda: models and pub.get_subscription_count() >= 1, 120, [lr2]), \
                lr2.output
            states = np.array([[-0.75, -0.08, 0.0, 0.0], [0.75, -0.08, 0.0, 0.0], [0.0, 0.8, 1.6, 0.0]])
            for k, s in enumerate(states):
                pub.publish(transition_msg(7, k, s, [1.0, 0.0], s + [0.1, 0, 0, 0], stamp_ns=10 ** 9 + k))
            assert spin_until(ex, lambda: len(estimates) >= 3, 20, [lr2]), lr2.output
    finally:
        lr2.stop()
    o2 = lr2.output
    assert "resumed from checkpoint" in o2 and "at iteration 2" in o2, o2
    assert "airl iteration 3/3" in o2 and "airl iteration 1/" not in o2, o2
    m2 = load_reward_model(out)
    assert m2.metadata["iterations"] == 3 and m2.metadata["resumed_from_iteration"] == 2
    assert m2.metadata["env_steps"] == 3 * 4 * 50
    assert len(m2.metadata["history"]["disc_loss"]) == 3
    # the published model is the file's; the estimates are the net's g at the full state
    assert models[-1].reward_model_id == m2.reward_model_id and models[-1].algorithm == "airl"
    np.testing.assert_allclose(list(models[-1].reward), m2.reward)
    net = load_reward_net(net_file)
    with torch.no_grad():
        g = net.reward_test(torch.as_tensor(states)).numpy()
    got = sorted(estimates, key=lambda e: e.step)
    assert [e.step for e in got] == [0, 1, 2] and all(e.reward_model_id == m2.reward_model_id for e in got)
    np.testing.assert_allclose([e.reward for e in got], g, rtol=1e-9, atol=1e-12)
    assert all(math.isfinite(e.reward) for e in got)


def test_neural_learner_refusals(procs, tmp_path):
    from mce_irl_ros.io.bag import BagWriter
    from mce_irl_ros.ros.conversions import transition_msg

    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        for t in range(50):
            s = [-0.75 + t / 100, -0.08, 0.0, 0.0]
            w.write("/transition", transition_msg(0, t, s, [0.5, 0.0], s, stamp_ns=10 ** 9 + t), 10 ** 9 + t)
    ck = tmp_path / "other.safetensors"
    ck.write_bytes(b"\x80\x04not a checkpoint")      # a pickle-looking file
    cases = [
        ({"live": True, "algorithm": "airl"}, "learns from bags only"),
        ({"bags": [str(bag)], "algorithm": "foo"}, "unknown IRL algorithm 'foo'"),
        ({"bags": [str(bag)], "algorithm": "gan_gcl", "checkpoint": str(ck), "resume": True},
         "cannot be resumed"),
        ({"bags": [str(bag)], "algorithm": "airl", "hidden": [0]}, "'hidden' must be positive"),
        ({"bags": [str(bag)], "algorithm": "gcl", "reward_input_norm": True},
         "'reward_input_norm' is an airl option"),
        ({"bags": [str(bag)], "algorithm": "airl", "reward_obs_exclude": [-1]},
         "'reward_obs_exclude' must be column indices >= 0, got [-1]"),
        ({"bags": [str(bag)], "algorithm": "airl", "reward_obs_exclude": [0]},   # the point mass: 'position'
         "'reward_obs_exclude' is for reward_inputs:=state"),
        ({"bags": [str(bag)], "algorithm": "airl", "iterations": 4, "snapshot_at": [2, 4]},
         "snapshot_at: 4 is not an iteration in [1, 4)"),
        ({"bags": [str(bag)], "algorithm": "airl", "reward_mean_of_snapshots": True},
         "the mean of the snapshots needs snapshot_at"),
    ]
    for i, (params, msg) in enumerate(cases):
        p = procs.start("learner", params, name=f"bad{i}")
        assert wait_exit(p, 60) == 2, p.output
        assert msg in p.output, p.output
