# learner node, AIRL on a gymnasium task (docs/ros_interfaces.md "Gymnasium tasks", docs/benchmarks.md).
# `learner --ros-args --params-file config/learner_airl_seals.yaml -p bags:="['bags/swimmer']"`
# The values are the node's defaults for a gymnasium task: the seals benchmark's best tested
# Swimmer settings (8 discriminator steps, a buffer of 500 past generator episodes; a PPO
# retrained from scratch on the reward reached 0.95 +- 0.02 of the expert, six seeds fixed in
# advance). iterations 125 = 125 x 4 x 1000 = 500k generator environment steps, the budget
# tested. For Hopper-like tasks (state columns of unlike scales) use config/learner_airl_hopper.yaml.
learner:
  ros__parameters:
    task: seals/Swimmer-v1        # the simulator's task the bags were recorded in
    algorithm: airl               # airl | gcl | gan_gcl (mce / me need the point-mass grid)
    bags: []                      # bag directories of expert Transitions (recorder task:=<the same env>)
    horizon: 0                    # episode length H (0 = the task's: 1000 for seals)
    iterations: 125               # training iterations in total (resume continues up to this)
    generator: ppo                # the generator's stable-baselines3 learner: ppo | sac
    gen_episodes: 4               # generator episodes sampled (and learned from) per iteration
    n_envs: 8                     # environment copies stepped in lockstep
    gen_lr: 0.0003                # generator learning rate
    normalize_obs: true           # running normalisation of the generator's observations
    disc_steps: 8                 # discriminator Adam steps per iteration
    replay_episodes: 500          # past generator episodes in the negative class (0 = on-policy AIRL)
    replay_fraction: 0.5          # the buffer's share of the negative class
    disc_batch_size: 512          # transitions per class per step (0 = all)
    disc_lr: 0.001                # reward net learning rate
    discount: 0.99                # gamma of the generator and of AIRL's shaping gamma h(s') - h(s)
    hidden: [32, 32]              # reward net layers (g, h)
    reward_inputs: state          # g sees the whole observation
    reward_input_norm: false      # airl: g and h standardise their inputs (running statistics, saved with the net)
    # reward_obs_exclude: [0]     # observation columns g does not see (seals/Swimmer-v1: its x position; default none)
    # snapshot_at: [250, 375]     # iterations whose reward net is also saved (<net_output stem>.it<N>.safetensors; default none)
    reward_mean_of_snapshots: false   # publish the standardised mean of the snapshots and the final net (needs snapshot_at)
    seed: 0
    torch_threads: 1              # 1 = the same net on every machine; 0 = one thread per core (results depend on the core count)
    # seeds: [0, 1, 2]           # one run per seed, publishing their standardised mean (replaces seed; Swimmer: 1.02 +- 0.04 for the mean of three)
    output: ""                    # only names the stem of the files below ("" = <first bag>/reward_model.safetensors)
    net_output: ""                # the reward net (safetensors); "" = <output stem>.net.safetensors
    plot: ""                      # loss curves PNG; "" = <output stem>.curves.png
    policy_output: ""             # the generator's policy (demonstrator policy:=sb3); "" = <output stem>.policy.safetensors
    checkpoint: ""                # training state (safetensors); "" = none
    checkpoint_every: 10          # iterations between checkpoints (and loss-curve updates)
    resume: false                 # continue from 'checkpoint' if it exists
    log_every: 10                 # a progress line every this many iterations
    exit_after_learning: false    # exit once the reward is learned and saved
