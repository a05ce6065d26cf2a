"""learner node: live transitions -> one RewardEstimate each; learning from a recorded bag.

The live test's ROS side (publisher of Transitions, subscriber of learned_reward and
reward_model) is written with nothing but rclpy and mce_irl_interfaces.
"""
import math

import pytest

from mce_irl_ros.cli.launcher import NodeProcess
from tests.nodes._irl_util import client_node, ros_env, spin_until, write_expert_bag  # noqa: F401
from tests.nodes._ros_helpers import probe_round_trip

H = 5  # live test horizon: one "episode" is 5 transitions


def _transition(Transition, episode, step, x, stamp_s, *, bad=False):
    m = Transition()
    m.header.stamp.sec = stamp_s
    m.header.stamp.nanosec = 1000 * step + 7
    m.episode_id = episode
    m.step = step
    m.state = [x, -0.08, 0.0, 0.0] if not bad else [math.nan, 0.0, 0.0, 0.0]
    m.action = [1.0]  # "E"
    m.next_state = [x + 1.0 / 6.0, -0.08, 1.6, 0.0]
    m.reward = float("nan")
    m.truncated = step == H - 1
    return m


def test_live_transitions_get_one_estimate_each(ros_env):
    from mce_irl_interfaces.msg import RewardEstimate, RewardModel, Transition
    from nav_msgs.msg import OccupancyGrid
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    learner = NodeProcess("learner", {"live": True, "relearn_every_episodes": 1, "horizon": H,
                                      "samples_per_pair": 4, "executor": "single"}, env=ros_env)
    try:
        with client_node("learner_test_client") as (node, ex):
            data = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            estimates, probed, models, grids = [], [], [], []
            pub = node.create_publisher(Transition, "transition", data)
            sub = node.create_subscription(
                RewardEstimate, "learned_reward",
                lambda e: (probed if e.episode_id >= 1000 else estimates).append(e), data)
            node.create_subscription(RewardModel, "reward_model", models.append, latched)
            node.create_subscription(OccupancyGrid, "visualization/reward_grid", grids.append,
                                     latched)
            assert spin_until(ex, lambda: pub.get_subscription_count() >= 1
                              and sub.get_publisher_count() >= 1, 20, [learner]), learner.output
            # probe the round trip with single-step episodes 1000, 1001, ... (ignored below)
            probes = probe_round_trip(ex, pub, lambda k: _transition(Transition, 1000 + k, 0, 0.0, 50),
                                      lambda: probed, [learner])

            # episode 0 (+ one malformed transition): no model yet -> NaN, empty model id
            for k in range(H):
                pub.publish(_transition(Transition, 0, k, -0.75 + k / 6.0, 100 + k))
            pub.publish(_transition(Transition, 0, 99, 0.0, 1, bad=True))
            assert spin_until(ex, lambda: len(estimates) >= H, 10, [learner]), learner.output
            # the complete episode triggers a learn; the model is published (latched)
            assert spin_until(ex, lambda: models, 20, [learner]), learner.output
            model_id = models[-1].reward_model_id
            assert model_id.startswith("mce_irl-") and models[-1].algorithm == "mce_irl"
            assert list(models[-1].grid_bins) == [12, 12] and models[-1].horizon == H
            # issue #31: the same reward as a latched OccupancyGrid, its best cell the model's
            assert spin_until(ex, lambda: grids, 10, [learner]), learner.output
            cells = list(grids[-1].data)
            assert len(cells) == 144 and all(0 <= c <= 100 for c in cells), cells
            best = max(range(144), key=lambda i: models[-1].reward[i])
            assert cells[best] == max(cells) == 100 and (grids[-1].info.width, grids[-1].info.height) == (12, 12)

            for k in range(H):
                pub.publish(_transition(Transition, 1, k, -0.75 + k / 6.0, 200 + k))
            assert spin_until(ex, lambda: len(estimates) >= 2 * H, 10, [learner]), learner.output
            spin_until(ex, lambda: False, 0.3)  # nothing more may arrive (the malformed one)
            # the learner never listens to the evaluation-only topics
            subscribed = node.get_subscriber_names_and_types_by_node("learner", "/")
    finally:
        learner.stop()
    assert len(estimates) == 2 * H
    first, second = estimates[:H], estimates[H:]
    for k, e in enumerate(first):
        assert (e.episode_id, e.step, e.header.stamp.sec, e.header.stamp.nanosec) == (0, k, 100 + k, 1000 * k + 7)
        assert math.isnan(e.reward) and e.reward_model_id == ""
    reward = list(models[-1].reward)
    for k, e in enumerate(second):
        assert (e.episode_id, e.step, e.header.stamp.sec) == (1, k, 200 + k)
        assert e.reward_model_id == model_id and math.isfinite(e.reward)
        cell = 5 * 12 + 1 + k  # y = -0.08 is row 5; x = -0.75 + k/6 is in column 1 + k
        assert e.reward == pytest.approx(reward[cell])
    out = learner.output
    assert "dropped transition" in out and "non_finite" in out
    assert f'"estimates_published": {10 + probes}' in out and f'"transitions_heard": {11 + probes}' in out
    assert [t for t, _ in subscribed] == ["/transition"], subscribed


def test_learns_from_a_bag_and_saves_the_model(ros_env, tmp_path):
    from mce_irl_ros.io.reward_model import load_reward_model

    bag = tmp_path / "expert"
    write_expert_bag(bag, 10)
    p = NodeProcess("learner", {"bags": [str(bag)], "exit_after_learning": True,
                                "executor": "single"}, env=ros_env)
    rc = p.wait(timeout=60)
    out = p.output
    assert rc == 0, out
    assert "estimating T(s'|s,a)" in out and "iteration 1: feature gap" in out
    assert "10 episodes of 50 steps from 500 transitions" in out
    m = load_reward_model(bag / "reward_model.safetensors")
    assert m.algorithm == "mce_irl" and m.reward.shape == (144,) and m.horizon == 50
    assert m.metadata["n_demonstrations"] == 10 and m.metadata["bags"] == [str(bag)]
    assert f"published reward model {m.reward_model_id}" in out


def test_bad_parameters_exit_2_with_one_clear_line(ros_env, tmp_path):
    for params, msg in (
            ({"live": True, "algorithm": "foo"}, "unknown IRL algorithm 'foo'"),
            ({}, "nothing to learn from"),
            ({"bags": [str(tmp_path / "missing")]}, "does not exist")):
        p = NodeProcess("learner", params, env=ros_env)
        assert p.wait(timeout=30) == 2, p.output
        assert msg in p.output, p.output


def test_absurd_parameters_and_unusable_bags_exit_2_with_one_line(ros_env, tmp_path):
    """Issue #33 items 6 / 7 through the console script (the checks themselves:
    tests/learning/test_startup_checks.py): refused up front, exit 2, one error line."""
    import mce_irl_interfaces.msg as ifaces

    from mce_irl_ros.io.bag import BagWriter
    from mce_irl_ros.ros.qos import TASK_KEY

    bag, empty, loop = tmp_path / "expert", tmp_path / "empty", tmp_path / "loop"
    write_expert_bag(bag, 2)
    with BagWriter(empty, custom_data={TASK_KEY: "point_mass_risky"}) as w:
        w.add_topic("/transition", ifaces.Transition)   # the topic, no message
    loop.symlink_to(loop)
    (tmp_path / "out_dir").mkdir()
    live = {"live": True}
    cases = {
        "grid": ({**live, "grid_bins": [100000, 100000]}, "the tabular problem needs about"),
        "samples": ({**live, "samples_per_pair": 10**9}, "transition samples"),
        "output_dir": ({"bags": [str(bag)], "output": str(tmp_path / "out_dir")},
                       "is an existing directory"),
        "l2": ({**live, "l2": 1e308}, "parameter 'l2' must be <="),
        "threads": ({"bags": [str(bag)], "algorithm": "airl", "torch_threads": 100000},
                    "parameter 'torch_threads' must be <="),
        "empty_bag": ({"bags": [str(empty)]}, f"no transitions in bag {empty}"),
        "symlink_loop": ({"bags": [str(loop)]}, "symbolic link that does not resolve"),
    }
    started = {k: (NodeProcess("learner", {**params, "executor": "single"}, env=ros_env), msg)
               for k, (params, msg) in cases.items()}   # all at once: start-up is slow
    try:
        for k, (p, msg) in started.items():
            rc = p.wait(timeout=60)
            out = p.output
            lines = [ln for ln in out.splitlines() if "error" in ln.lower() and "RTPS_" not in ln]
            assert rc == 2 and len(lines) == 1 and msg in lines[0], f"{k}: rc={rc}\n{out}"
            assert "Traceback" not in out, out
    finally:
        for p, _ in started.values():
            p.stop()
