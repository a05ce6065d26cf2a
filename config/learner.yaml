# learner node parameters (mce_irl_ros/nodes/learner.py; `learner --ros-args --params-file config/learner.yaml`).
# Defaults shown. Override on the command line, e.g. -p bags:="['bags/expert']" -p exit_after_learning:=true
learner:
  ros__parameters:
    bags: []                      # bag directories to learn from at start-up (may be empty with live)
    bag_topic: ""                 # Transition topic in the bags; "" = every mce_irl_interfaces/msg/Transition topic
    source: ""                    # "" = the project's Transition bags; or a source spec (config/sources/*.yaml) for bags of standard types
    live: false                   # also learn from the live 'transition' topic
    relearn_every_episodes: 10    # live: learn again after this many new complete episodes
    max_live_transitions: 1000000   # live: keep at most this many (oldest whole episodes forgotten); 0 = no limit
    algorithm: mce                # mce (maximum causal entropy IRL) | me (maximum entropy IRL, for comparison)
    features: state               # state: r(s) | state_action: r(s, a) (one-hot)
    method: ""                    # "" = newton for mce, lbfgs for me; or newton | lbfgs | gradient | adam
    max_iter: 100
    gap_tol: 0.001                # stop when the feature-expectation gap (regularised gradient) is below this
    l2: 0.01                      # ridge penalty (MAP); 0 = maximum likelihood
    horizon: 0                    # demonstration horizon; 0 = the task's episode length (50)
    grid_bins: [12, 12]           # position grid over the arena [-1, 1]^2
    samples_per_pair: 32          # simulated control steps per (cell, action) to estimate T(s'|s,a)
    max_problem_bytes: 0          # refuse a grid problem whose memory estimate exceeds this; 0 = half the available memory
    transition_seed: 0
    model_path: ""                # MJCF of the task; "" = packaged (must be the simulator's)
    output: ""                    # reward model file; "" = <first bag>/reward_model.safetensors
    exit_after_learning: false    # exit once the first model is learned, published and saved
    checkpoint: ""                # learner state file (model + live transitions, safetensors); "" = none
    resume: false                 # reload 'checkpoint' at start-up if it exists (missing = start fresh)
    checkpoint_interval_s: 5.0    # also save it this often while live transitions come in
    executor: events              # events (rclpy.experimental.EventsExecutor) | single
