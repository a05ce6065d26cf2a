"""learner (issue #32): demonstrations that are not the project's Transition bags.

* a bag written by rosbags' own writer in standard types (JointState + Twist, no episode
  markers; scripts/make_standard_bag.py) learned through a source spec
  (``source:=config/sources/point_mass_joint_state.yaml``, io.sources);
* the same demonstrations as a LeRobot v3.0 dataset directory in ``bags`` (io.export).

Both learners run at once; each publishes and saves a finite reward model learned from the six
episodes. The spec's learner also runs live (``live:=true``): JointState + Twist messages
published on the spec's topics become transitions by the same spec (ros.live_source,
io.sources.live) and get a finite reward on ``learned_reward``.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from mce_irl_ros.cli.launcher import NodeProcess
from tests.io.sources._bags import msb
from tests.nodes._irl_util import client_node, ros_env, spin_until  # noqa: F401

SPEC = Path(__file__).resolve().parents[2] / "config" / "sources" / "point_mass_joint_state.yaml"


def test_learns_from_a_standard_types_bag_through_a_spec_and_from_a_dataset(ros_env, tmp_path):
    from mce_irl_ros.io.export import write_lerobot
    from mce_irl_ros.io.reward_model import load_reward_model
    from mce_irl_ros.io.sources import read_source

    bag, dataset = tmp_path / "joint_state_bag", tmp_path / "lerobot"
    msb.write_expert_bag(bag, msb.expert_arrays(6), "mcap", state_hz=10, action_hz=10)
    write_lerobot(read_source(str(SPEC), [str(bag)]).columns, dataset)
    common = {"samples_per_pair": 4, "executor": "single"}
    runs = {
        "spec": NodeProcess("learner", {**common, "bags": [str(bag)], "source": str(SPEC),
                                        "live": True,
                                        "output": str(tmp_path / "spec.safetensors")},
                            env=ros_env),
        "dataset": NodeProcess("learner", {**common, "bags": [str(dataset)],
                                           "exit_after_learning": True,
                                           "output": str(tmp_path / "dataset.safetensors")},
                               env=ros_env),
    }
    try:
        estimates = _live_estimates(runs["spec"])
        assert runs["dataset"].wait(timeout=90) == 0, runs["dataset"].output
    finally:
        for p in runs.values():
            p.stop()
    e = estimates[-1]
    assert math.isfinite(e.reward) and e.reward_model_id.startswith("mce_irl-"), estimates
    assert '"source_live"' in runs["spec"].output and "subscribed /joint_states" in runs[
        "spec"].output
    spec_out = runs["spec"].output
    assert "bag " + str(bag) + " [mcap]: 6 episodes, 300 transitions" in spec_out, spec_out
    for name, p in runs.items():
        out = p.output
        assert "6 episodes of 50 steps from 300 transitions" in out, out
        m = load_reward_model(tmp_path / f"{name}.safetensors")
        assert m.reward.shape == (144,) and np.isfinite(m.reward).all() and m.reward.std() > 0
        assert f"published reward model {m.reward_model_id}" in out, out


def _live_estimates(learner, timeout=90.0):
    """Publish the point mass as JointState (joints y, x) + Twist on the spec's topics, 50 Hz,
    until the learner (live, through the spec) answers with a finite learned_reward."""
    from geometry_msgs.msg import Twist
    from mce_irl_interfaces.msg import RewardEstimate
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    with client_node("live_source_client") as (node, ex):
        estimates = []
        js = node.create_publisher(JointState, "/joint_states", qos)
        tw = node.create_publisher(Twist, "/cmd_vel", qos)
        sub = node.create_subscription(RewardEstimate, "learned_reward", estimates.append, qos)
        assert spin_until(ex, lambda: js.get_subscription_count() >= 1
                          and tw.get_subscription_count() >= 1
                          and sub.get_publisher_count() >= 1, timeout, [learner]), learner.output
        deadline, k = time.monotonic() + timeout, 0
        while not any(math.isfinite(e.reward) for e in estimates):
            assert time.monotonic() < deadline and learner.alive(), learner.output
            x = -0.5 + 0.005 * (k % 200)
            m = JointState(name=["y", "x"], position=[0.1, x], velocity=[0.0, 0.5])
            m.header.stamp = node.get_clock().now().to_msg()
            js.publish(m)
            c = Twist()
            c.linear.x = 0.5
            tw.publish(c)
            k += 1
            spin_until(ex, lambda: False, 0.02)
    return estimates
