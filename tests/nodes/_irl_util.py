"""Helpers for the learner / executor node tests: an isolated ROS domain, a test-side rclpy
node spun by hand, and a small bag of expert Transitions recorded from the MuJoCo task.

The test-side ROS code uses nothing but rclpy and mce_irl_interfaces (the issue asks for a
subscriber written with only those); the node processes are started through
mce_irl_ros.cli.launcher (plain subprocess, what `ros2 run` would execute).
"""
from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    """Environment of an isolated local ROS graph, also applied to this test process."""
    from mce_irl_ros.cli.launcher import ros_env as make_env

    env = make_env(log_dir=str(tmp_path / "ros_log"), extra={"HOME": str(tmp_path)})
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR", "AMENT_PREFIX_PATH"):
        monkeypatch.setenv(k, env[k])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    return env


# The test-side rclpy node and the spin loop are the node tests' shared helpers.
from tests.nodes._ros_helpers import ros_client as client_node  # noqa: E402,F401
from tests.nodes._ros_helpers import spin_until  # noqa: E402,F401


def write_expert_bag(path: Path, n_episodes: int, *, seed: int = 3, topic: str = "/transition"):
    """Record ``n_episodes`` of the soft-optimal expert on the physics as Transitions in a bag.

    Returns the transition arrays (see ``pipeline.rollout_policy``).
    """
    from mce_irl_ros.core import soft_value_iteration
    from mce_irl_ros.io.bag import BagWriter
    from mce_irl_ros.learning import pipeline as pl
    from mce_irl_ros.ros.conversions import transition_msg
    from mce_irl_ros.tasks import default_task, true_reward_on_grid

    prob = pl.make_problem(default_task(seed=0), samples_per_pair=8, seed=0)
    policy = soft_value_iteration(prob.mdp, true_reward_on_grid(prob.task, prob.discretiser)).policy
    tr = pl.rollout_policy(default_task(), prob.discretiser, policy, n_episodes, seed=seed)
    H = prob.task.episode_length
    with BagWriter(path) as w:
        for i in range(len(tr["step"])):
            t_ns = 1_000_000_000 + i * 100_000_000
            m = transition_msg(int(tr["episode_id"][i]), int(tr["step"][i]), tr["state"][i],
                               tr["action"][i], tr["next_state"][i], truncated=bool(tr["step"][i] == H - 1),
                               stamp_ns=t_ns)
            w.write(topic, m, t_ns)
    return tr
