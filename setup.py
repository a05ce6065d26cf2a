"""ament_python package definition for mce_irl_ros (see package.xml)."""
from glob import glob

from setuptools import find_packages, setup

package_name = "mce_irl_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["tests", "tests.*", "bench", "bench.*"]),
    package_data={"mce_irl_ros.tasks": ["assets/*.xml"],
                  "mce_irl_ros.ros": ["fastdds_profile.xml", "fastdds_profile_bounded.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + package_name + "/config/sources", sorted(glob("config/sources/*.yaml"))),
        ("share/" + package_name + "/config/rviz", sorted(glob("config/rviz/*.rviz"))),
        ("share/" + package_name + "/config/foxglove", sorted(glob("config/foxglove/*.json"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.py") + glob("launch/*.xml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="mce_irl_ros maintainers",
    maintainer_email="mce-irl-ros@example.com",
    description="Maximum Causal Entropy inverse reinforcement learning on ROS 2 Jazzy",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "simulator = mce_irl_ros.nodes._entry:simulator",
            "demonstrator = mce_irl_ros.nodes._entry:demonstrator",
            "recorder = mce_irl_ros.nodes._entry:recorder",
            "learner = mce_irl_ros.nodes._entry:learner",
            "executor = mce_irl_ros.nodes._entry:executor",
            "replay = mce_irl_ros.nodes._entry:replay",
            "foxglove_bridge = mce_irl_ros.nodes._entry:foxglove_bridge",
            "bag_info = mce_irl_ros.cli.bag_tools:info_main",
            "bag_repair = mce_irl_ros.cli.bag_tools:repair_main",
            "bag_check = mce_irl_ros.cli.bag_check:main",
            "export_demos = mce_irl_ros.cli.export_demos:main",
            "reward_mean = mce_irl_ros.cli.reward_mean:main",
            "dds_profile = mce_irl_ros.cli.dds_profile:main",
            "mce_demo = mce_irl_ros.cli.demo:main",
        ],
    },
)
