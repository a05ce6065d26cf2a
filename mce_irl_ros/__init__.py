"""mce_irl_ros: Maximum Causal Entropy inverse reinforcement learning on ROS 2 Jazzy."""

__version__ = "0.1.0"
