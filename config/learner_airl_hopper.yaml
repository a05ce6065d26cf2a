# learner node, AIRL on seals/Hopper-v1 (docs/ros_interfaces.md "Gymnasium tasks", docs/benchmarks.md).
# `learner --ros-args --params-file config/learner_airl_hopper.yaml -p bags:="['bags/hopper']"`
# The seals benchmark's tested Hopper settings: the node's gymnasium defaults except 4
# discriminator steps and reward_input_norm (g and h standardise their inputs); with the
# buffer of 500 past generator episodes a PPO retrained from scratch on the reward reached
# 0.99 +- 0.19 of the expert, median 1.03 (twenty seeds fixed in advance; imitation
# 0.93 +- 0.21: level, p = 0.21). iterations 125 = 500k environment steps.
learner:
  ros__parameters:
    task: seals/Hopper-v1         # the simulator's task the bags were recorded in
    algorithm: airl               # airl | gcl | gan_gcl (mce / me need the point-mass grid)
    bags: []                      # bag directories of expert Transitions (recorder task:=<the same env>)
    horizon: 0                    # episode length H (0 = the task's: 1000 for seals)
    iterations: 125               # training iterations in total (resume continues up to this)
    generator: ppo                # the generator's stable-baselines3 learner: ppo | sac
    gen_episodes: 4               # generator episodes sampled (and learned from) per iteration
    n_envs: 8                     # environment copies stepped in lockstep
    gen_lr: 0.0003                # generator learning rate
    normalize_obs: true           # running normalisation of the generator's observations
    disc_steps: 4                 # discriminator Adam steps per iteration (node default 8)
    replay_episodes: 500          # past generator episodes in the negative class (0 = on-policy AIRL)
    replay_fraction: 0.5          # the buffer's share of the negative class
    disc_batch_size: 512          # transitions per class per step (0 = all)
    disc_lr: 0.001                # reward net learning rate
    discount: 0.99                # gamma of the generator and of AIRL's shaping gamma h(s') - h(s)
    hidden: [32, 32]              # reward net layers (g, h)
    reward_inputs: state          # g sees the whole observation
    reward_input_norm: true       # airl: g and h standardise their inputs (running statistics, saved with the net; node default false)
    # reward_obs_exclude: [0]     # observation columns g does not see (seals/Swimmer-v1: its x position; default none)
    # snapshot_at: [250, 375]     # iterations whose reward net is also saved (<net_output stem>.it<N>.safetensors; default none)
    reward_mean_of_snapshots: false   # publish the standardised mean of the snapshots and the final net (needs snapshot_at)
    seed: 0
    torch_threads: 1              # 1 = the same net on every machine; 0 = one thread per core (results depend on the core count)
    # seeds: [0, 1, 2]           # one run per seed, publishing their standardised mean (replaces seed; on Hopper no better than one run: 0.60 +- 0.56 over three groups, docs/benchmarks.md)
    output: ""                    # only names the stem of the files below ("" = <first bag>/reward_model.safetensors)
    net_output: ""                # the reward net (safetensors); "" = <output stem>.net.safetensors
    plot: ""                      # loss curves PNG; "" = <output stem>.curves.png
    policy_output: ""             # the generator's policy (demonstrator policy:=sb3); "" = <output stem>.policy.safetensors
    checkpoint: ""                # training state (safetensors); "" = none
    checkpoint_every: 10          # iterations between checkpoints (and loss-curve updates)
    resume: false                 # continue from 'checkpoint' if it exists
    log_every: 10                 # a progress line every this many iterations
    exit_after_learning: false    # exit once the reward is learned and saved
