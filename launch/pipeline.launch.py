"""Record expert demonstrations and learn a reward live (for full ROS 2 installs).

    ros2 launch mce_irl_ros pipeline.launch.py episodes:=40 output:=bags/run1

Starts simulator + demonstrator + recorder (-> bag) and a learner that learns from the live
`transition` topic and publishes `learned_reward` / `reward_model` and the reward / visitation
grids (`visualization/*`, latched), which the recorder keeps in the bag beside the data topics.
On a wheels-only machine
(no `launch` package) `mce_demo` runs the same nodes as processes instead.
"""
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription
from mce_irl_ros.ros.qos import DATA_TOPICS, LEARNER_RECORD_TOPICS

PKG = "mce_irl_ros"
NODES = ("simulator", "demonstrator", "recorder", "learner")
#: the demonstrations and what the live learner publishes (its model, reward and visitation grids)
RECORDED = [*DATA_TOPICS, *LEARNER_RECORD_TOPICS]


def generate_launch_description():
    episodes = LaunchConfiguration("episodes")
    output = LaunchConfiguration("output")

    def config(name):
        return PathJoinSubstitution([FindPackageShare(PKG), "config", f"{name}.yaml"])

    return LaunchDescription([
        DeclareLaunchArgument("episodes", default_value="40", description="expert episodes to record"),
        DeclareLaunchArgument("output", default_value="", description="bag directory ('' = bags/rec_<time>)"),
        Node(package=PKG, executable="simulator", name="simulator", output="screen",
             parameters=[config("simulator"), {"num_episodes": episodes, "wait_for_recorder": True}]),
        Node(package=PKG, executable="demonstrator", name="demonstrator", output="screen",
             parameters=[config("demonstrator")]),
        Node(package=PKG, executable="recorder", name="recorder", output="screen",
             parameters=[config("recorder"), {"output": output, "stop_after_episodes": episodes,
                                                 "topics": RECORDED}]),
        Node(package=PKG, executable="learner", name="learner", output="screen",
             parameters=[config("learner"), {"live": True}]),
    ])
