# executor node parameters (mce_irl_ros/nodes/executor.py; `executor --ros-args --params-file config/executor.yaml`).
executor:
  ros__parameters:
    reward_model_file: ""         # learned model file; "" = take it from the latched 'reward_model' topic
    task: point_mass              # the reward model's task (a registry task with a position grid; the simulator's)
    num_episodes: 10              # episodes to act in and average the true return over (0 = forever)
    exit_when_done: true
    summary_file: ""              # JSON result file ("" = log only)
    greedy: false                 # argmax of the soft-optimal policy instead of sampling it
    seed: 0                       # action sampler seed (-1 = OS entropy)
    samples_per_pair: 32          # T(s'|s,a) estimate on the model's grid (as in the learner)
    model_seed: 0
    model_path: ""                # MJCF of the task; "" = packaged (must be the simulator's)
    max_reward_elements: 1048576  # larger RewardModel arrays on the topic are counted and dropped
    # The simulator waits for DDS acknowledgements of each episode; with rclpy's EventsExecutor
    # the observation subscriber did not acknowledge within its 2 s ack timeout here (measured:
    # 21 steps/s instead of ~550), so the executor runs the SingleThreadedExecutor.
    executor: single
