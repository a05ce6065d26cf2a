"""Thin rclpy node shells (one process each; console scripts in setup.py).

simulator     MuJoCo physics of a task (lockstep or realtime)
demonstrator  the expert: soft-optimal policy of the true reward on the estimated grid MDP
recorder      topics -> MCAP bag (mce_irl_ros.io.bag), validating data messages
replay        bag -> topics with the original timing
learner, executor  (see their modules)

Each module declares its parameters in one table, ``PARAMS`` (:mod:`mce_irl_ros.ros.params`),
and delegates to :mod:`mce_irl_ros.ros`: the topic contract (``ros.qos``), the run loop and
node base (``ros.runtime``), and the nodes' own logic (``ros.sim_session`` / ``ros.sim_io``,
``ros.recording``, ``ros.playback``). Importing this package does not import rclpy.
"""
