"""launch_testing test of launch/pipeline.launch.py (run by `launch_test`, from
tests/launch/test_run_launch_tests.py; not collected by the project's pytest: the file name
matches neither test_*.py nor *_test.py).

The pipeline runs with serve:=true (episodes:=2, the fast params file), so that the learner is
still up while the active tests wait for a finite RewardEstimate on learned_reward and for the
reward map (nav_msgs/OccupancyGrid on visualization/reward_grid, latched); launch_testing then
shuts the launch down (SIGINT to every node) and the post-shutdown tests assert that every process
exited 0, that nothing printed a traceback and that the bag and the model file are there. (A
launch that ends by itself before the active tests finish is a launch_testing failure; the
pipeline's run to completion without serve:=true is tested by tests/test_launch_file.py.)
"""
import math
import os
import tempfile
import time
import unittest
from pathlib import Path

import launch_testing
import launch_testing.actions
import launch_testing.asserts
import rclpy
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource

from launch import LaunchDescription
from mce_irl_ros.ros.qos import qos_for_topic

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
EPISODES = 2
TIMEOUT_S = float(os.environ.get("MCE_LAUNCH_TEST_TIMEOUT_S", "60"))
PROBE_EPISODE = 10**9   # the episode id of the Transition the test sends to the serving learner
WORK = Path(os.environ.get("MCE_LAUNCH_TEST_DIR") or tempfile.mkdtemp(prefix="mce_launch_test_"))
BAG = WORK / "bag"


def generate_test_description():
    pipeline = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(ROOT / "launch" / "pipeline.launch.py")),
        launch_arguments={"episodes": str(EPISODES), "output": str(BAG),
                          "params_file": str(HERE / "fast_params.yaml"), "serve": "true"}.items())
    return LaunchDescription([pipeline, launch_testing.actions.ReadyToTest()])


class TestPipelinePublishes(unittest.TestCase):

    @classmethod
    def setUpClass(cls):
        from mce_irl_interfaces.msg import RewardEstimate, Transition
        from nav_msgs.msg import OccupancyGrid
        rclpy.init()
        cls.node = rclpy.create_node("launch_test_listener")
        cls.estimates, cls.grids, cls.Transition = [], [], Transition
        cls.next_probe = 0.0
        cls.transition_pub = cls.node.create_publisher(Transition, "transition",
                                                       qos_for_topic("transition"))
        cls.node.create_subscription(RewardEstimate, "learned_reward", cls.estimates.append,
                                     qos_for_topic("learned_reward"))
        cls.node.create_subscription(OccupancyGrid, "visualization/reward_grid", cls.grids.append,
                                     qos_for_topic("visualization/reward_grid"))

    @classmethod
    def tearDownClass(cls):
        cls.node.destroy_node()
        rclpy.shutdown()

    def _spin_until(self, what, cond):
        deadline = time.monotonic() + TIMEOUT_S
        while not cond():
            self.assertLess(time.monotonic(), deadline, f"no {what} within {TIMEOUT_S} s")
            rclpy.spin_once(self.node, timeout_sec=0.1)

    def test_finite_reward_estimate_on_learned_reward(self):
        """The live estimates of the demonstrations are NaN (no model yet while they arrive);
        once the model is published, the serving learner estimates every new Transition."""
        self._spin_until("reward model (visualization/reward_grid)", lambda: self.grids)
        # a point-mass step (state x, y, vx, vy; a 2-D action in [-1, 1]) of a new episode
        probe = self.Transition(episode_id=PROBE_EPISODE, step=0, state=[0.1, 0.2, 0.0, 0.0],
                                action=[0.0, 0.0], next_state=[0.1, 0.2, 0.0, 0.0],
                                reward=math.nan)

        def estimated():   # re-sent every second: a Transition sent before the learner matched
            if time.monotonic() >= self.next_probe:
                self.transition_pub.publish(probe)
                type(self).next_probe = time.monotonic() + 1.0
            return any(m.episode_id == PROBE_EPISODE and math.isfinite(m.reward)
                       for m in self.estimates)
        self._spin_until("finite RewardEstimate on learned_reward", estimated)
        m = next(m for m in self.estimates
                 if m.episode_id == PROBE_EPISODE and math.isfinite(m.reward))
        self.assertTrue(m.reward_model_id)

    def test_reward_map_on_visualization_reward_grid(self):
        self._spin_until("OccupancyGrid on visualization/reward_grid", lambda: self.grids)
        g = self.grids[-1]
        self.assertGreater(g.info.width * g.info.height, 0)
        self.assertEqual(len(g.data), g.info.width * g.info.height)


@launch_testing.post_shutdown_test()
class TestPipelineExitedCleanly(unittest.TestCase):

    def test_every_process_exited_0(self, proc_info):
        self.assertEqual(len(proc_info.process_names()), 4, proc_info.process_names())
        launch_testing.asserts.assertExitCodes(proc_info)

    def test_bag_closed_model_written_no_traceback(self, proc_output):
        self.assertTrue((BAG / "reward_model.safetensors").is_file())
        self.assertTrue((BAG / "metadata.yaml").is_file())
        for process in proc_output.processes():
            for line in proc_output[process]:
                self.assertNotIn("Traceback", line.text.decode(errors="replace"))
