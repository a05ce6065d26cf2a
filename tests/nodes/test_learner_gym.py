"""learner node on a gymnasium task (``task: seals/Swimmer-v1``, algorithm airl): learns from
a bag recorded by the simulator (the same task) + demonstrator + recorder, writes the net
(no grid model) and the generator's policy, checkpoint / resume (with reward_input_norm: the
statistics go on from the checkpoint), reward snapshots kept across the restart and their
standardised mean published, the mean of several seeds' runs (``seeds``) published and equal to
reward_mean's of their nets, RewardEstimates = the published net at the full observation,
live transitions of the wrong size counted and dropped, and a point-mass bag refused.

Budgets are tiny (2-3 generator iterations of 2 short episodes): this checks the plumbing. What
the same core learns on seals envs is measured by bench/bench_airl.py (docs/benchmarks.md).
"""
from __future__ import annotations

import math
import signal

import numpy as np
import pytest

pytest.importorskip("seals")
pytest.importorskip("stable_baselines3")

from tests.nodes._ros_helpers import (  # noqa: F401 (procs, ros_domain: fixtures)
    learner_endpoints,
    procs,
    ros_client,
    ros_domain,
    spin_until,
    wait_exit,
)

ENV, H, EPISODES, OBS, ACT = "seals/Swimmer-v1", 20, 3, 10, 2
SMALL = {"task": ENV, "algorithm": "airl", "horizon": H, "gen_episodes": 2, "n_envs": 2,
         "disc_batch_size": 32, "executor": "single", "reward_input_norm": True, "reward_obs_exclude": [0]}


def _record(procs, out, task=ENV):
    dims = {} if task == ENV else {"state_dim": OBS, "action_dim": ACT}   # else: the task's (0)
    rec = procs.start("recorder", {"output": str(out), "stop_after_episodes": EPISODES, "task": task,
                                   "topics": ["transition", "action", "episode_event"], **dims})
    demo = procs.start("demonstrator", {"task": ENV, "policy": "random", "seed": 1, "executor": "single"})
    sim = procs.start("simulator", {"task": ENV, "episode_length": H, "num_episodes": EPISODES,
                                    "seed": 3, "wait_for_recorder": True, "executor": "single"})
    try:
        assert wait_exit(sim, 120) == 0, procs.outputs()
        assert wait_exit(rec, 30) == 0, procs.outputs()
        demo.stop(signal.SIGINT)
    except BaseException:
        print(procs.outputs())
        raise
    assert sim.summary()["transitions_published"] == EPISODES * H
    if task == ENV:   # the recorder took the task's sizes: every transition validated and kept
        assert f"task {ENV}: states {OBS}, actions {ACT}" in rec.output, rec.output
        assert rec.summary()["dropped"] == {}, rec.summary()


def _bag_states(bag):
    """The states of every Transition in ``bag`` (what the learner's demonstrations start from)."""
    from mce_irl_ros.io.bag import BagReader
    from mce_irl_ros.ros.conversions import transition_from_msg

    with BagReader(bag) as reader:
        return np.array([transition_from_msg(m.msg, state_dim=OBS, action_dim=ACT).state
                         for m in reader.messages(["/transition"])])


def test_gym_task_learner_net_checkpoint_resume_estimates(procs, tmp_path):
    import torch

    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning.adversarial_pipeline import AdversarialRun
    from mce_irl_ros.ros.conversions import transition_msg

    bag = tmp_path / "swimmer"
    _record(procs, bag)
    ck = tmp_path / "airl.ckpt.safetensors"
    out = tmp_path / "model" / "airl.safetensors"
    lr1 = procs.start("learner", {"bags": [str(bag)], "iterations": 2, "checkpoint": str(ck),
                                  "checkpoint_every": 1, "output": str(out), "exit_after_learning": True,
                                  "snapshot_at": [1], **SMALL}, name="learner1")
    assert wait_exit(lr1, 180) == 0, lr1.output
    o1 = lr1.output
    assert f"{EPISODES} demonstration episodes of {H} steps" in o1, o1
    assert "airl iteration 2/2" in o1 and f"no grid RewardModel for task {ENV}" in o1, o1
    net_file = tmp_path / "model" / "airl.net.safetensors"
    assert not out.exists()                      # no grid model for a gymnasium task
    assert (tmp_path / "model" / "airl.curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s1 = lr1.summary()
    assert s1["iterations"] == 2 and s1["env_steps"] == 2 * 2 * H and s1["output"] == "", s1
    assert s1["net_output"] == str(net_file) and s1["reward_model_id"].startswith("airl-"), s1
    snap = [str(tmp_path / "model" / f"airl.net.it{i}.safetensors") for i in (1, 2, 3)]
    assert s1["snapshots"] == snap[:2] and not s1["reward_mean_of_snapshots"], s1
    x = torch.as_tensor(np.random.default_rng(5).normal(size=(4, OBS)))
    with torch.no_grad():   # without the mean the published net is the final one, its last snapshot
        assert torch.equal(load_reward_net(net_file).reward_test(x), load_reward_net(snap[1]).reward_test(x))
        assert not torch.equal(load_reward_net(snap[0]).reward_test(x), load_reward_net(snap[1]).reward_test(x))
    st = AdversarialRun.read_checkpoint_state(ck)
    assert st["iteration"] == 2 and st["algorithm"] == "airl"
    from mce_irl_ros.learning.sb3.generator import (
        load_policy,  # what demonstrator policy:=sb3 loads
    )
    actor = load_policy(tmp_path / "model" / "airl.policy.safetensors", seed=0)
    a = actor.act(np.zeros((5, OBS)))
    assert a.shape == (5, ACT) and np.all(np.abs(a) <= 1.0)
    assert actor.cfg["metadata"]["reward_model_id"] == s1["reward_model_id"]
    # ... and the demonstrator drives the simulator with it
    demo = procs.start("demonstrator", {"task": ENV, "policy": "sb3", "seed": 2, "executor": "single",
                                        "sb3_policy": str(tmp_path / "model" / "airl.policy.safetensors")},
                       name="learned_policy")
    sim = procs.start("simulator", {"task": ENV, "episode_length": H, "num_episodes": 1, "seed": 9,
                                    "executor": "single"}, name="sim_learned_policy")
    assert wait_exit(sim, 120) == 0, procs.outputs()
    demo.stop(signal.SIGINT)
    assert sim.summary()["transitions_published"] == H and demo.summary()["actions_published"] == H
    from safetensors import safe_open
    with safe_open(str(net_file), framework="pt") as fh:
        meta = fh.metadata()
    assert meta["task"] == ENV and meta["horizon"] == str(H) and meta["reward_model_id"] == s1["reward_model_id"]
    counts2 = [float(m.norm.count) for m in (load_reward_net(net_file).g, load_reward_net(net_file).h)]
    assert counts2[0] > 0 and counts2[0] == counts2[1], counts2     # reward_input_norm: g and h saw the states
    saved = load_reward_net(net_file)            # reward_obs_exclude [0]: g without the x position, h with it
    assert saved.g.obs_indices == tuple(range(1, OBS)) and saved.h.obs_indices is None

    # resume to 3 iterations, stay up: live transitions get the net's g(s); wrong sizes dropped
    # ... publishing the standardised mean of the snapshots at 1 and 2 (saved by learner1) and 3
    lr2 = procs.start("learner", {"bags": [str(bag)], "iterations": 3, "checkpoint": str(ck),
                                  "resume": True, "output": str(out), "snapshot_at": [1, 2],
                                  "reward_mean_of_snapshots": True, **SMALL}, name="learner2")
    rng = np.random.default_rng(0)
    states = rng.normal(size=(3, OBS))
    try:
        with ros_client("gym_learner_client") as (node, ex):
            models, estimates, pub = learner_endpoints(node)
            assert spin_until(ex, lambda: "in use: estimates" in lr2.output
                              and pub.get_subscription_count() >= 1, 180, [lr2]), lr2.output
            for k, s in enumerate(states):
                pub.publish(transition_msg(7, k, s, [0.5, -0.5], s + 0.1, stamp_ns=10 ** 9 + k, state_dim=OBS))
            bad = [(np.zeros(4), [0.5, -0.5]),          # a point-mass state
                   (states[0], [0.5, -0.5, 0.0]),       # a 3-d action
                   (states[0], [2.0])]                  # a discrete index: the task has none
            for k, (s, a) in enumerate(bad, start=3):
                pub.publish(transition_msg(7, k, s, a, s, stamp_ns=10 ** 9 + k, validate=False))
            assert spin_until(ex, lambda: len(estimates) >= 3 and "dropped" in lr2.output, 30, [lr2]), \
                lr2.output
            spin_until(ex, lambda: False, 0.5)
    finally:
        lr2.stop()
    o2 = lr2.output
    assert "resumed from checkpoint" in o2 and "airl iteration 3/3" in o2 and "airl iteration 1/" not in o2, o2
    s2 = lr2.summary()
    assert s2["iterations"] == 3 and s2["dropped"].get("wrong_length", 0) == 2, s2
    assert sum(s2["dropped"].values()) == 3, s2          # + the length-1 (discrete) action
    assert not models                                    # nothing on reward_model: no grid
    assert s2["snapshots"] == snap and s2["reward_mean_of_snapshots"], s2
    assert "the published reward is the standardised mean of the 3 snapshots (iterations [1, 2, 3]" in o2, o2
    net = load_reward_net(snap[2])               # the final net
    # the statistics went on from the checkpoint: iteration 3 added as many states as 1 or 2 did
    assert float(net.g.norm.count) == float(net.h.norm.count) == 1.5 * counts2[0]
    from mce_irl_ros.core.reward_nets import MeanRewardNet
    demo_states = _bag_states(bag)
    mean = MeanRewardNet.standardised([load_reward_net(p) for p in snap], demo_states)
    published = load_reward_net(net_file)
    assert isinstance(published, MeanRewardNet)
    with torch.no_grad():
        g = published.reward_test(torch.as_tensor(states)).numpy()
        np.testing.assert_allclose(g, mean.reward_test(torch.as_tensor(states)).numpy(), rtol=1e-9)
    got = sorted(estimates, key=lambda e: e.step)
    assert [e.step for e in got] == [0, 1, 2], [e.step for e in got]
    assert all(e.reward_model_id == s2["reward_model_id"] for e in got)
    np.testing.assert_allclose([e.reward for e in got], g, rtol=1e-9, atol=1e-12)
    assert all(math.isfinite(e.reward) for e in got)


def test_gym_task_learner_refuses_a_point_mass_bag(procs, tmp_path):
    bag = tmp_path / "pm"
    _record(procs, bag, task="point_mass_risky")   # labelled as the point mass's
    lr = procs.start("learner", {"bags": [str(bag)], "iterations": 1, **SMALL})
    assert wait_exit(lr, 60) == 2, lr.output
    assert "recorded for task 'point_mass_risky'" in lr.output and ENV in lr.output, lr.output


def test_gym_task_learner_publishes_the_mean_of_several_seeds_runs(procs, tmp_path):
    import torch

    from mce_irl_ros.core.reward_nets import MeanRewardNet
    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.ros.conversions import transition_msg

    bag = tmp_path / "swimmer"
    _record(procs, bag)
    out = tmp_path / "model" / "airl.safetensors"
    lr = procs.start("learner", {"bags": [str(bag)], "iterations": 1, "output": str(out), "seeds": [4, 2],
                                 **SMALL}, name="learner_seeds")
    states = np.random.default_rng(3).normal(size=(2, OBS))
    try:
        with ros_client("gym_learner_seeds_client") as (node, ex):
            _, estimates, pub = learner_endpoints(node)
            assert spin_until(ex, lambda: "in use: estimates" in lr.output
                              and pub.get_subscription_count() >= 1, 240, [lr]), lr.output
            for k, s in enumerate(states):
                pub.publish(transition_msg(3, k, s, [0.5, -0.5], s + 0.1, stamp_ns=10 ** 9 + k, state_dim=OBS))
            assert spin_until(ex, lambda: len(estimates) >= 2, 30, [lr]), lr.output
    finally:
        lr.stop()
    o = lr.output
    assert "the mean of 2 runs, seeds [4, 2]" in o and "airl (seed 4) iteration 1/1" in o \
        and "airl (seed 2) iteration 1/1" in o, o
    assert "the published reward is the standardised mean of 2 runs' rewards (seeds [4, 2]" in o, o
    files = [str(tmp_path / "model" / f"airl.net.seed{s}.safetensors") for s in (4, 2)]
    s = lr.summary()
    assert s["seeds"] == [4, 2] and s["member_nets"] == files and s["env_steps"] == 2 * H * 2, s
    assert s["torch_threads"] == 1, s   # the default: the same net on every machine
    for seed in (4, 2):   # each run's own policy and curves
        assert (tmp_path / "model" / f"airl.policy.seed{seed}.safetensors").exists()
        assert (tmp_path / "model" / f"airl.curves.seed{seed}.png").exists()
    mean = MeanRewardNet.standardised([load_reward_net(f) for f in files], _bag_states(bag))
    published = load_reward_net(tmp_path / "model" / "airl.net.safetensors")
    assert isinstance(published, MeanRewardNet)
    with torch.no_grad():
        want = mean.reward_test(torch.as_tensor(states)).numpy()
        np.testing.assert_allclose(published.reward_test(torch.as_tensor(states)).numpy(), want, rtol=1e-9)
    # ... the same reward as the K-command way: reward_mean of the runs' nets on the bag
    from mce_irl_ros.cli.reward_mean import write_mean
    write_mean(files, [str(bag)], str(tmp_path / "mean2.net.safetensors"), log=lambda *_: None)
    with torch.no_grad():
        np.testing.assert_allclose(load_reward_net(tmp_path / "mean2.net.safetensors").reward_test(
            torch.as_tensor(states)).numpy(), want, rtol=1e-9)
    got = sorted(estimates, key=lambda e: e.step)
    np.testing.assert_allclose([e.reward for e in got], want, rtol=1e-9, atol=1e-12)
    assert all(e.reward_model_id == s["reward_model_id"] for e in got)

    # bad seeds are refused at start-up, naming the parameter
    for params, msg in (({"seeds": [2]}, "parameter 'seeds': seeds: [2] has 1 seed"),
                        ({"seeds": [1, 1]}, "repeated seeds"),
                        ({"seeds": [1, 2], "snapshot_at": [1]}, "not combined with snapshot_at"),
                        ({"torch_threads": -1}, "torch_threads")):
        bad = procs.start("learner", {"bags": [str(bag)], "iterations": 2, **SMALL, **params}, name="learner_bad")
        assert wait_exit(bad, 60) == 2, bad.output
        assert msg in bad.output, bad.output
