# learner node with a neural reward (algorithm airl | gcl | gan_gcl; docs/adversarial.md, docs/benchmarks.md).
# `learner --ros-args --params-file config/learner_airl.yaml -p bags:="['bags/expert']"`
# Defaults shown (the point-mass budget of docs/benchmarks.md is iterations 60 = 48k environment steps).
learner:
  ros__parameters:
    task: point_mass              # the built-in point mass (a gymnasium task: config/learner_airl_seals.yaml)
    algorithm: airl               # airl | gcl | gan_gcl (mce | me: see config/learner.yaml)
    bags: []                      # bag directories of expert Transitions (continuous [vx, vy] actions)
    horizon: 0                    # episode length H (0 = the task's); episodes need steps 0..H-1
    iterations: 60                # training iterations in total (resume continues up to this)
    generator: ppo                # the generator's stable-baselines3 learner: ppo | sac
    gen_episodes: 16              # generator episodes sampled (and learned from) per iteration
    n_envs: 8                     # environment copies stepped in lockstep
    gen_lr: 0.001                 # generator learning rate
    normalize_obs: false          # running normalisation of the generator's observations
    disc_steps: 16                # discriminator / reward Adam steps per iteration
    replay_episodes: 1000         # airl: past generator episodes in the discriminator's negative class (0 = on-policy)
    replay_fraction: 0.5          # airl: the buffer's share of that class
    disc_batch_size: 512          # transitions per class per step (0 = all)
    disc_lr: 0.001                # reward net learning rate
    discount: 0.99                # gamma of the generator and of AIRL's shaping gamma h(s') - h(s)
    hidden: [32, 32]              # reward net layers (g, h, r_theta)
    reward_inputs: position       # what g / r_theta see: position (x, y) | state (x, y, vx, vy)
    reward_input_norm: false      # airl: g and h standardise their inputs (running statistics, saved with the net)
    seed: 0
    torch_threads: 1              # 1 = the same net on every machine; 0 = one thread per core (results depend on the core count)
    output: ""                    # RewardModel file (g on the grid); "" = <first bag>/reward_model.safetensors
    net_output: ""                # reward net (safetensors); "" = <output stem>.net.safetensors
    plot: ""                      # loss curves PNG; "" = <output stem>.curves.png
    policy_output: ""             # the generator's policy (demonstrator policy:=sb3); "" = <output stem>.policy.safetensors
    checkpoint: ""                # training state (safetensors); "" = none
    checkpoint_every: 10          # iterations between checkpoints (and loss-curve updates)
    resume: false                 # continue from 'checkpoint' if it exists
    log_every: 1                  # a progress line every this many iterations
    exit_after_learning: false    # exit once the model is learned, published and saved
