"""The learner's adversarial parameter rows (airl / gcl / gan_gcl: the stable-baselines3
generator, the discriminator, the reward net, seeds and output files), a part of
``nodes/learner.py``'s :data:`~mce_irl_ros.nodes.learner.PARAMS` kept here so the node file
holds its ROS wiring (issue #30: node files <= 300 lines).  Defaults are the point mass's; the
node swaps in a gymnasium task's (``learning.adversarial.config.learner_defaults``).
"""
from __future__ import annotations

from mce_irl_ros.learning import registry
from mce_irl_ros.learning.adversarial.config import ADVERSARIAL_DEFAULTS, learner_defaults
from mce_irl_ros.ros.params import Param

__all__ = ["ADVERSARIAL_PARAMS", "COUNT", "COUNT0", "POSITIVE", "SEED"]

_D = learner_defaults(gym=False)      # the point mass's; a gymnasium task's: learner._for_task()
_A = "/".join(registry.names(registry.ADVERSARIAL)) + ": "   # "airl/gcl/gan_gcl: "
COUNT, COUNT0 = {"minimum": 1, "maximum": 10**9}, {"minimum": 0, "maximum": 10**9}   # counts
POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}    # a float > 0
SEED, _LR = {"minimum": 0, "maximum": 2**62}, {**POSITIVE, "maximum": 1.0}
_N1, _N0, _POS, _SEED = COUNT, COUNT0, POSITIVE, SEED


def _per_task(k: str) -> str:
    return " (default: the point mass {}, a gymnasium task {}).".format(
        *(ADVERSARIAL_DEFAULTS[t][k] for t in ("point_mass", "gym")))


ADVERSARIAL_PARAMS: list[Param] = [
    Param("iterations", _D["iterations"], _A + "training iterations in total (a resumed run "
          "continues up to this).", **_N1),
    Param("generator", _D["generator"], _A + "the generator's stable-baselines3 learner.",
          choices=("ppo", "sac")),
    Param("gen_episodes", _D["gen_episodes"], _A + "generator episodes sampled (and learned "
          "from) per iteration" + _per_task("gen_episodes"), **_N1),
    Param("n_envs", _D["n_envs"], _A + "environments stepped in lockstep by the generator.",
          minimum=1, maximum=1024),
    Param("disc_steps", _D["disc_steps"], _A + "discriminator / reward gradient steps per "
          "iteration (the benchmarks' settings, docs/benchmarks.md)" + _per_task("disc_steps"),
          **_N1),
    Param("replay_episodes", _D["replay_episodes"], "airl: past generator episodes kept for the "
          "discriminator's negative class (on the point mass the early generators' falls into the "
          "pit teach g the pit; docs/benchmarks.md); 0 = on-policy AIRL"
          + _per_task("replay_episodes"), **_N0),
    Param("replay_fraction", _D["replay_fraction"], "airl: the buffer's share of the "
          "discriminator's negative class.", minimum=0.0, maximum=1.0),
    Param("disc_batch_size", _D["disc_batch_size"], _A + "discriminator minibatch of transitions "
          "per class (0 = all).", **_N0),
    Param("disc_lr", _D["disc_lr"], _A + "Adam learning rate of the reward net.", **_LR),
    Param("gen_lr", _D["gen_lr"], _A + "the generator's learning rate" + _per_task("gen_lr"), **_LR),
    Param("normalize_obs", _D["normalize_obs"], _A + "normalise the generator's observations "
          "(running mean / std; the reward net always sees them as recorded)"
          + _per_task("normalize_obs")),
    Param("discount", _D["discount"], _A + "gamma of the generator and of AIRL's shaping term.",
          maximum=1.0, **_POS),
    Param("hidden", _D["hidden"], _A + "hidden layer widths of the reward net (g, h, r_theta)."),
    Param("reward_inputs", _D["reward_inputs"], _A + "what g / r_theta see: 'position' (the point "
          "mass's x, y; its reward is positional) or 'state' (the whole observation; the only "
          "choice for a gymnasium task)" + _per_task("reward_inputs"),
          choices=("position", "state")),
    Param("reward_obs_exclude", _D["reward_obs_exclude"], _A + "observation columns g / r_theta "
          "do not see (e.g. [0]: seals/Swimmer-v1's x position, which its true reward does not "
          "use; AIRL's h still sees them). A column outside the observations is refused when the "
          "run is built."),
    Param("reward_input_norm", _D["reward_input_norm"], "airl: g and h standardise their inputs "
          "by running statistics of the states (both classes, updated before each discriminator "
          "step; saved in the net file), so a state column's units do not matter"
          + _per_task("reward_input_norm")),
    Param("snapshot_at", _D["snapshot_at"], _A + "iterations at which the reward net is also "
          "saved, beside net_output as <net_output stem>.it<N>.safetensors (the final net too, as "
          ".it<iterations>); [] = none."),
    Param("reward_mean_of_snapshots", False, _A + "publish and save as net_output the mean of the "
          "snapshot_at nets and the final one, each standardised by its mean / std on the "
          "demonstrations' states, instead of the final net alone (a vote of the run's rewards: "
          "docs/adversarial.md, \"The mean of a run's snapshots\")."),
    Param("seed", _D["seed"], _A + "seed of the nets, the generator and its envs.", **_SEED),
    Param("seeds", _D["seeds"], _A + "two or more seeds (they replace 'seed'): one run per seed, "
          "one after another, each saving its files as <file stem>.seed<N> (net, policy, curves, "
          "checkpoint); the published reward, saved as net_output, is the mean of their final "
          "nets, each standardised by its mean / std on the demonstrations' states (what "
          "reward_mean writes from K runs; docs/adversarial.md); [] = one run with 'seed'."),
    Param("torch_threads", 1, _A + "torch's threads for training. 1 (the benchmarks' setting) "
          "learns the same net on every machine; 0 = torch's default, one per core, whose float "
          "sums, and so the learned net, depend on the core count.", minimum=0, maximum=1024),
    Param("checkpoint_every", 10, _A + "save 'checkpoint' (and the loss curves) every this many "
          "iterations (0 = only at the end).", **_N0),
    Param("log_every", 1, _A + "a progress line every this many iterations.", **_N1),
    Param("net_output", "", _A + "the reward net file (safetensors; '' = <output without "
          ".safetensors>.net.safetensors)."),
    Param("plot", "", _A + "loss curves PNG ('' = <output without .safetensors>.curves.png)."),
    Param("policy_output", "", _A + "the generator's policy after learning (safetensors; the "
          "demonstrator's policy:=sb3 acts with it; '' = <output without "
          ".safetensors>.policy.safetensors)."),
]
