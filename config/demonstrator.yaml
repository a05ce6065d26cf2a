# demonstrator node parameters (mce_irl_ros/nodes/demonstrator.py;
# `demonstrator --ros-args --params-file config/demonstrator.yaml`). Defaults shown.
demonstrator:
  ros__parameters:
    task: point_mass            # the simulator's task: a registry task (point_mass) | a gymnasium env id (policy sb3 or random)
    policy: expert              # expert (soft-optimal policy of the TRUE reward) | random (uniform baseline) | sb3
    greedy: false               # expert: argmax_a pi_t(a|s) instead of sampling
    seed: 0                     # action sampler seed; -1 = OS entropy
    model_path: ""              # MJCF of the task; "" = packaged (must be the simulator's)
    episode_length: 50          # planning horizon H = the simulator's episode_length
    # grid_bins / grid_low / grid_high: the position grid (bins per axis, lower and upper corner);
    # unset (default []) = the task's default grid, for point_mass: [12, 12] over [-1, 1]^2, e.g.
    # grid_bins: [12, 12]
    # grid_low: [-1.0, -1.0]
    # grid_high: [1.0, 1.0]
    samples_per_pair: 32        # simulated control steps per (cell, action) for T(s'|s,a)
    model_seed: 0               # seed of the transition estimate
    match_timeout_s: 1.0        # at episode start wait until every discovered 'action' subscriber is matched
    reward_scale: 1.0           # inverse temperature: plan with reward_scale * r
    executor: events            # events | single
