"""Thin rclpy node shells (one process each; console scripts in setup.py).

simulator     MuJoCo physics of the point-mass task (lockstep or realtime)
demonstrator  the expert: soft-optimal policy of the true reward on the estimated grid MDP
recorder      topics -> MCAP bag (mce_irl_ros.io.bag), validating data messages
replay        bag -> topics with the original timing
learner, executor  (see their modules)

Shared helpers (QoS from docs/ros_interfaces.md, parameters, the run loop) are in
:mod:`mce_irl_ros.ros.runtime`. Importing this package does not import rclpy.
"""
