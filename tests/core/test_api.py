import subprocess
import sys


def test_public_api_names_and_no_ros_import():
    code = ("import sys\n"
            "from mce_irl_ros.core import (TabularMDP, soft_value_iteration, occupancy_measures,\n"
            "                              mce_irl, me_irl, epic_distance, is_decomposable)\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'torch')]\n"
            "assert not bad, bad\n")
    # torch is imported lazily (non-linear rewards only), rclpy never.
    subprocess.run([sys.executable, "-c", code], check=True)
