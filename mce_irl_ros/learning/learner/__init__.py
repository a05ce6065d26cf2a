"""The learner node's work without ROS: the session (worker thread, estimates, summary), its
settings and start-up checks, the live store, bags read into its dataset, checkpoints.
"""
