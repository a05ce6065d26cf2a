"""The `imitation` side of bench/bench_airl.py.  Runs ONLY inside .venv-imitation.

It calls the peer library (imitation 1.0.1: ``imitation.algorithms.adversarial.airl.AIRL``
with its ``BasicShapedRewardNet`` and a stable-baselines3 PPO generator); nothing of it is
copied here.  bench_airl.py talks to this script through files: a job in JSON, the
demonstrations in .npz (np.load(allow_pickle=False)), results in JSON.  No pickle.

    PYTHONPATH=. .venv-imitation/bin/python -m bench._imitation_airl_side JOB.json   # from the repo root

Job keys: ``env`` (bench/_airl_common.ENVS), ``demos`` (.npz), ``seeds``, ``airl_steps``,
``retrain_steps``, ``gen_episodes`` (per round: PPO n_steps = gen_episodes * L / n_envs),
``n_envs``, ``disc_steps`` (n_disc_updates_per_round), ``demo_batch_size``, ``disc_lr``,
``gen_lr``, ``hidden``, ``discount``, ``n_eval``, ``retrain_gamma`` (default 0.99),
``retrain_recipe`` (optional: _airl_common.retrain's ``recipe``), ``out`` (JSON),
``config`` (``"bench"``, the default: the settings above, matched to ours; ``"published"``:
imitation's own tuned benchmark configuration for the env, PUBLISHED below), ``reward_dir``
(optional: each seed's learned g(s) is exported there as ``imitation_reward_seed<k>.npz``,
_airl_common.save_mlp_reward, so bench_airl.py rescore retrains it in the project's venv).
``retrain_steps`` 0: no retraining here (the generator's score and the exported reward only).
"""
from __future__ import annotations

import json
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

from bench import _airl_common as common  # noqa: E402

#: imitation's tuned AIRL configuration for the seals envs, as its benchmarking/
#: airl_seals_{swimmer,hopper}_best_hp_eval.json files list it (10M steps there): PPO settings,
#: ``rl_batch`` environment steps per round (``n_steps * n_envs``), the discriminator's
#: updates per round / demo batch / generator replay buffer.  The same files add, for every
#: env: ReLU (64, 64) policy nets behind a RunningNorm features extractor, and a
#: BasicShapedRewardNet with RunningNorm inputs inside a NormalizedRewardNet (RunningNorm
#: output).  One deviation here: the reward is state-only (``use_action=False``) so that the
#: bench's retraining protocol (a state reward) applies to it as to ours.
PUBLISHED = {
    "seals/Swimmer-v1": dict(ppo=dict(batch_size=64, clip_range=0.1, ent_coef=0.006137718463434523, gae_lambda=0.95,
                                      gamma=0.999, learning_rate=0.0013390060486393868, max_grad_norm=2.0,
                                      n_epochs=5, vf_coef=0.6162112311062333),
                             rl_batch=16384, demo_batch_size=128, n_disc_updates_per_round=16,
                             gen_replay_buffer_capacity=16384),
    "seals/Hopper-v1": dict(ppo=dict(batch_size=512, clip_range=0.1, ent_coef=0.009709494745755033, gae_lambda=0.98,
                                     gamma=0.995, learning_rate=0.0005807211840258373, max_grad_norm=0.9,
                                     n_epochs=20, vf_coef=0.20315938606555833),
                            rl_batch=8192, demo_batch_size=2048, n_disc_updates_per_round=16,
                            gen_replay_buffer_capacity=8192),
}


def _published_trainer(job, env_name, venv, trajs, seed):
    """The generator, reward net and AIRL trainer of imitation's published configuration."""
    import torch as th
    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.policies.base import NormalizeFeaturesExtractor
    from imitation.rewards.reward_nets import BasicShapedRewardNet, NormalizedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO

    if env_name not in PUBLISHED:
        raise SystemExit(f"no published imitation configuration for {env_name}; have {sorted(PUBLISHED)}")
    cfg = PUBLISHED[env_name]
    ppo = dict(cfg["ppo"])
    n_envs = venv.num_envs
    gen = PPO("MlpPolicy", venv, n_steps=cfg["rl_batch"] // n_envs, seed=seed, device="cpu", verbose=0,
              policy_kwargs=dict(activation_fn=th.nn.ReLU, net_arch=dict(pi=[64, 64], vf=[64, 64]),
                                 features_extractor_class=NormalizeFeaturesExtractor,
                                 features_extractor_kwargs=dict(normalize_class=RunningNorm)), **ppo)
    base = BasicShapedRewardNet(venv.observation_space, venv.action_space, use_state=True, use_action=False,
                                use_next_state=False, use_done=False, discount_factor=ppo["gamma"],
                                normalize_input_layer=RunningNorm)
    net = NormalizedRewardNet(base, normalize_output_layer=RunningNorm)
    trainer = AIRL(demonstrations=trajs, demo_batch_size=cfg["demo_batch_size"], venv=venv, gen_algo=gen,
                   reward_net=net, n_disc_updates_per_round=cfg["n_disc_updates_per_round"],
                   gen_replay_buffer_capacity=cfg["gen_replay_buffer_capacity"], allow_variable_horizon=False,
                   log_dir=job.get("log_dir", "/tmp/imitation_airl_logs"))
    return gen, trainer


def export_reward(net, predict, path, probe_obs, meta: dict) -> None:
    """imitation's BasicRewardNet g(s) (``reward_test``: an ``mlp`` Sequential of RunningNorm,
    Linear, activations and a SqueezeLayer) -> _airl_common.save_mlp_reward, with imitation's
    own outputs ``predict(probe_obs)`` (its ``predict`` of g) as the probe outputs.  Refuses
    what it does not know."""
    import torch as th
    from imitation.util.networks import RunningNorm

    if getattr(net, "use_action", False) or getattr(net, "use_next_state", False) or getattr(net, "use_done", False):
        raise ValueError("export_reward: a state-only reward net expected (use_action/next_state/done False)")
    kinds = {th.nn.ReLU: "relu", th.nn.Tanh: "tanh", th.nn.LeakyReLU: "leaky_relu"}
    layers, arrays = [], {}
    for i, (name, mod) in enumerate(net.mlp.named_children()):
        if isinstance(mod, RunningNorm):
            layers.append({"kind": "norm", "eps": float(mod.eps)})
            arrays[f"{i}.mean"] = mod.running_mean.detach().cpu().numpy()
            arrays[f"{i}.var"] = mod.running_var.detach().cpu().numpy()
        elif isinstance(mod, th.nn.Linear):
            layers.append({"kind": "linear"})
            arrays[f"{i}.weight"] = mod.weight.detach().cpu().numpy()
            arrays[f"{i}.bias"] = mod.bias.detach().cpu().numpy()
        elif type(mod) in kinds:
            layers.append({"kind": kinds[type(mod)], **({"slope": float(mod.negative_slope)}
                                                         if isinstance(mod, th.nn.LeakyReLU) else {})})
        elif type(mod).__name__ == "SqueezeLayer":
            layers.append({"kind": "squeeze"})
        else:
            raise ValueError(f"export_reward: layer {name} ({type(mod).__name__}) has no exported form")
    o = np.asarray(probe_obs, dtype=np.float32)
    common.save_mlp_reward(path, layers, arrays, o.astype(np.float64), predict(o), meta)


def run_seed(job: dict, seed: int, demos: dict) -> dict:
    import torch as th
    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.data.types import Trajectory
    from imitation.rewards.reward_nets import BasicShapedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    th.set_num_threads(1)
    env_name = job["env"]
    L = common.ENVS[env_name]["length"]
    env_fn = common.make_env_fn(env_name)
    trajs = [Trajectory(obs=demos["obs"][i].astype(np.float32), acts=demos["acts"][i].astype(np.float32),
                        infos=None, terminal=True) for i in range(demos["obs"].shape[0])]
    n_envs = int(job["n_envs"])
    venv = DummyVecEnv([env_fn for _ in range(n_envs)])
    venv.seed(seed)
    n_steps = int(job["gen_episodes"]) * L // n_envs
    import warnings
    warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
    if job.get("config", "bench") == "published":
        gen, trainer = _published_trainer(job, env_name, venv, trajs, seed)
    else:
        gen = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=256, n_epochs=10, learning_rate=job["gen_lr"],
                  gamma=job["discount"], gae_lambda=0.95, ent_coef=0.0, seed=seed, device="cpu", verbose=0,
                  policy_kwargs={"net_arch": [64, 64]})
        hidden = tuple(job["hidden"])
        net = BasicShapedRewardNet(venv.observation_space, venv.action_space, reward_hid_sizes=hidden,
                                   potential_hid_sizes=hidden, use_state=True, use_action=False,
                                   use_next_state=False, use_done=False, discount_factor=job["discount"],
                                   normalize_input_layer=RunningNorm)
        trainer = AIRL(demonstrations=trajs, demo_batch_size=int(job["demo_batch_size"]), venv=venv,
                       gen_algo=gen, reward_net=net, n_disc_updates_per_round=int(job["disc_steps"]),
                       disc_opt_kwargs={"lr": job["disc_lr"]}, allow_variable_horizon=False,
                       log_dir=job.get("log_dir", "/tmp/imitation_airl_logs"))
    t0 = time.perf_counter()
    trainer.train(total_timesteps=int(job["airl_steps"]))
    wall = time.perf_counter() - t0
    gen_ret = common.rollout_returns(common.sb3_act(gen), env_fn, int(job["n_eval"]), 50_000 + seed, L)
    reward_test = trainer.reward_test
    k = venv.action_space.shape[0]

    def g(obs):
        o = np.asarray(obs, dtype=np.float32)
        z = np.zeros((o.shape[0], k), dtype=np.float32)
        return reward_test.predict(o, z, o, np.zeros(o.shape[0], dtype=bool))

    out = {"seed": seed, "airl_wall_s": wall, "airl_env_steps": int(gen.num_timesteps),
           "generator_true_return": float(gen_ret.mean()), "retrain": None}
    if job.get("reward_dir"):
        rng = np.random.default_rng(seed)
        states = demos["obs"].reshape(-1, demos["obs"].shape[2])
        probe = np.concatenate([states[rng.choice(len(states), min(256, len(states)), replace=False)],
                                rng.normal(size=(64, states.shape[1])) * states.std(0) + states.mean(0)])
        path = os.path.join(job["reward_dir"], f"imitation_reward_seed{seed}.npz")
        export_reward(reward_test, g, path, probe, {"library": "imitation", "env": env_name, "seed": seed,
                                                     "config": job.get("config", "bench"),
                                                     "airl_env_steps": int(gen.num_timesteps),
                                                     "generator_true_return": out["generator_true_return"]})
        out["reward_file"] = path
    if int(job["retrain_steps"]) > 0:
        out["retrain"] = common.retrain(env_name, g, int(job["retrain_steps"]), seed, n_eval=int(job["n_eval"]),
                                        ppo_kwargs={"gamma": float(job.get("retrain_gamma", 0.99))},
                                        recipe=job.get("retrain_recipe"))
    grid = job.get("grid")
    if grid is not None:   # the learned g on the point-mass grid (cell centres, velocity 0)
        c = np.asarray(grid, dtype=np.float64)
        x = np.concatenate([c, np.zeros((c.shape[0], demos["obs"].shape[2] - 2))], axis=1)
        out["grid_g"] = [float(v) for v in g(x)]
    return out


def main(path: str) -> int:
    with open(path) as fh:
        job = json.load(fh)
    import gymnasium
    import imitation
    import mujoco
    import stable_baselines3

    demos = common.load_demos(job["demos"])
    results = {"versions": {"imitation": imitation.__version__, "stable_baselines3": stable_baselines3.__version__,
                            "gymnasium": gymnasium.__version__, "mujoco": mujoco.__version__},
               "runs": []}
    for seed in job["seeds"]:
        r = run_seed(job, int(seed), demos)
        results["runs"].append(r)
        print(json.dumps({"imitation_seed": seed, "airl_wall_s": round(r["airl_wall_s"], 1),
                          "generator_true_return": round(r["generator_true_return"], 2),
                          "retrain_true_return": round(r["retrain"]["true_return"], 2) if r["retrain"] else None}),
              flush=True)
        with open(job["out"], "w") as fh:
            json.dump(results, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
