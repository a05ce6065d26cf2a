# recorder node parameters (mce_irl_ros/nodes/recorder.py;
# `recorder --ros-args --params-file config/recorder.yaml -p output:=bags/run1`). Defaults shown.
recorder:
  ros__parameters:
    output: ""                  # bag directory to create; "" = bags/rec_<YYYYmmdd_HHMMSS>
    topics: [joint_states, observation, action, transition, episode_event, evaluation/true_reward]
                                # contract topics, or 'name:pkg/msg/Type' for others
    validate: true              # drop malformed Transition / Action / Observation (never recorded)
    state_dim: 0                # expected observation / state length (0 = the task's: point mass 4, seals/Hopper-v1 12)
    num_actions: 9              # valid discrete action indices 0..8
    action_dim: 0               # length of a continuous action in [-1, 1] (0 = the task's: point mass 2, seals/Hopper-v1 3)
    stop_after_episodes: 0      # exit after N EpisodeEvent END (once that episode is complete); 0 = never
    drain_timeout_s: 2.0        # longest wait for the last episode's remaining messages
    stop_grace_s: 0.05          # keep recording this long after that (joint_states stragglers)
    qos_history: keep_last      # keep_last (with qos_depth: bounded memory) | keep_all; RELIABLE either way
    qos_depth: 1000
    flush_interval_s: 1.0       # chunk close + metadata.yaml rewrite period (bounds SIGKILL loss)
    append: false               # continue an existing bag in a new .mcap file
    repair_on_append: true      # with append: first repair a bag left by a killed recorder
    max_message_bytes: 1048576  # larger serialised messages are counted and dropped before decoding
    max_file_bytes: 0           # start the next .mcap file at this size (bounds index memory); 0 = never
    task: point_mass_risky      # stored in metadata.yaml custom_data (the learner refuses other tasks)
    acknowledge: true           # publish recorder/ack (what is safely in the bag); with append on a
                                # bag that has files, ask the simulator to re-send what it lacks
    executor: events            # events | single
