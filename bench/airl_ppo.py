"""PPO recipes of the AIRL benchmark (bench/bench_airl.py): the experts' (imitation's model
cards, rl-baselines3-zoo), training an expert on the true reward (``train-expert``), and the
protocols that retrain a fresh PPO on a learned reward (``--retrain-recipe``, ``--retrain-ppo``,
``--retrain-gamma``).  No file or results folder is read here.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bench import _airl_common as common

#: PPO hyper-parameters of the experts imitation released for its benchmarks, as their model
#: cards list them (rl-baselines3-zoo tuned values, seals/*-v0 cards; 1M steps each).  Both
#: cards normalise rewards (VecNormalize, norm_reward) and observations (a running-mean
#: features extractor); here: SB3Generator(normalize_reward, normalize_obs).  One change: a
#: rollout is two whole 1000-step episodes (2000 steps) instead of 2048 steps of one env, so
#: every episode is complete (no variable horizon).
MODEL_CARD_PPO = {
    "seals/Swimmer-v1": dict(gamma=0.999, batch_size=8, clip_range=0.1, ent_coef=5.167107294612664e-08,
                             gae_lambda=0.95, learning_rate=0.0001214437022727675, max_grad_norm=2.0,
                             n_epochs=20, vf_coef=0.6162112311062333, activation="Tanh"),
    "seals/Hopper-v1": dict(gamma=0.995, batch_size=512, clip_range=0.1, ent_coef=0.0010159833764878474,
                            gae_lambda=0.98, learning_rate=0.0003904770450788824, max_grad_norm=0.9,
                            n_epochs=20, vf_coef=0.20315938606555833, activation="ReLU"),
}

#: The rl-baselines3-zoo PPO entry for (gym) Swimmer-v3 as its model card lists it: SB3's
#: default PPO (lr 3e-4, batch 64, 10 epochs, clip 0.2) with gamma 0.9999 and normalised
#: observations (the card also adds a time feature; not here).  16x fewer gradient steps per
#: sample than the seals card's batch of 8, which takes ~1.5 h per 1M steps on these cores.
ZOO_PPO = {
    "seals/Swimmer-v1": dict(gamma=0.9999, batch_size=64, clip_range=0.2, ent_coef=0.0, gae_lambda=0.95,
                             learning_rate=3e-4, max_grad_norm=0.5, n_epochs=10, vf_coef=0.5, activation="Tanh",
                             normalize_reward=False),
}
RECIPES = {"model-card": MODEL_CARD_PPO, "zoo": ZOO_PPO}



def _recipe(env: str, recipe: str) -> dict:
    """The PPO settings of ``recipe`` for ``env``: PPO keyword arguments plus ``gamma``,
    ``n_envs``, ``episodes`` (per update), ``normalize_obs``, ``normalize_reward`` and
    optionally ``activation`` (a torch.nn name; nets (64, 64) then)."""
    if recipe == "default":
        pm = env == "point_mass"
        return dict(gamma=0.99 if pm else 0.999, learning_rate=1e-3 if pm else 3e-4, n_epochs=10,
                    batch_size=256, ent_coef=0.0, n_envs=8, episodes=16 if pm else 8,
                    normalize_obs=not pm, normalize_reward=False)
    if recipe not in RECIPES:
        raise SystemExit(f"unknown recipe {recipe!r} (default, {', '.join(RECIPES)})")
    if env not in RECIPES[recipe]:
        raise SystemExit(f"no {recipe} recipe for {env}; have {sorted(RECIPES[recipe])}")
    # two whole episodes per update, both normalisations unless the recipe says otherwise
    return dict(dict(n_envs=2, episodes=2, normalize_obs=True, normalize_reward=True), **RECIPES[recipe][env])


def train_expert(env: str, steps: int, out: Path, seed: int = 0, recipe: str = "default",
                 overrides: dict | None = None, log=print) -> dict:
    """SB3 PPO (tanh-squashed, core.generators_sb3) on the TRUE reward, saved with save_policy.

    ``recipe``: ``"default"`` (8 envs x 1 episode per update, batch 256, gamma 0.999) or
    ``"model-card"`` (MODEL_CARD_PPO: the hyper-parameters of imitation's released experts) or
    ``"zoo"`` (ZOO_PPO); ``overrides`` replace entries of a recipe (``--ppo batch_size=32``)."""
    import torch

    from mce_irl_ros.learning.sb3.generator import SB3Generator, save_policy

    torch.set_num_threads(1)
    L = common.ENVS[env]["length"]
    kw = dict(_recipe(env, recipe), **(overrides or {}))
    n_envs, episodes, gamma = kw.pop("n_envs"), kw.pop("episodes"), kw.pop("gamma")
    norm_obs, norm_reward = kw.pop("normalize_obs"), kw.pop("normalize_reward")
    activation = kw.pop("activation", None)
    if activation is not None:
        kw["policy_kwargs"] = dict(activation_fn=getattr(torch.nn, activation),
                                   net_arch=dict(pi=[64, 64], vf=[64, 64]))
    gen = SB3Generator(common.make_env_fn(env), algo="ppo", length=L, n_envs=n_envs,
                       episodes_per_improve=episodes, discount=gamma, algo_kwargs=kw, seed=seed,
                       normalize_obs=norm_obs, normalize_reward=norm_reward)
    t0 = time.perf_counter()
    it = 0
    every = max(1, 20_000 // (L * episodes))
    best = -np.inf
    while gen.env_steps < steps:
        r = gen.sample(episodes)
        gen.improve(None)
        it += 1
        if it % every == 0:
            ret = float(r.info['env_reward'].sum(1).mean())
            best = max(best, ret)
            log(f"expert {env} ({recipe}): {gen.env_steps} steps, return {ret:.2f} (best {best:.2f}), "
                f"{time.perf_counter() - t0:.0f} s")
    ev = gen.evaluate(32)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_policy(out, gen, metadata={"trained_on": "true reward", "env_steps": gen.env_steps, "recipe": recipe,
                                    "eval_return": ev["mean"], "seed": seed,
                                    "train_wall_s": round(time.perf_counter() - t0, 1)})
    log(f"expert {env}: saved {out} (return {ev['mean']:.2f} +- {ev['std']:.2f}, "
        f"{time.perf_counter() - t0:.0f} s)")
    return ev


#: The fixed default retrain protocol (_airl_common.retrain: 8 envs x 250 steps per update,
#: batch 256, 10 epochs, lr 1e-3, GAE 0.95) plus VecNormalize of observations and rewards:
#: the one change that makes a reward's scale irrelevant to the retrained PPO.
RETRAIN_VECNORM = dict(n_envs=8, episodes=2, normalize_obs=True, normalize_reward=True, batch_size=256,
                       n_epochs=10, learning_rate=1e-3, gamma=0.99, gae_lambda=0.95, ent_coef=0.0)
#: RETRAIN_VECNORM with the learning rate decayed linearly from 1e-3 to 0 over the run
#: (rl-baselines3-zoo's ``lin_`` schedules): at a constant 1e-3 a policy can collapse in the
#: last updates of a run on the very reward it is trained on (docs/archive/benchmarks-log-2026.md, "Hopper: a
#: twice longer retrain"), so the score would measure PPO's luck, not the reward.
RETRAIN_VECNORM_LIN = dict(RETRAIN_VECNORM, learning_rate="lin_1e-3")
RETRAIN_RECIPES = {"vecnorm": RETRAIN_VECNORM, "vecnorm-lin": RETRAIN_VECNORM_LIN}
#: what ``rescore --retrain-reward`` retrains our AIRL rewards on (see _reward_from_checkpoint)
RETRAIN_REWARDS = ("g", "shaped")


def _retrain_recipe(args) -> dict | None:
    """The retrain PPO recipe (None: _airl_common.retrain's fixed default protocol)."""
    name = getattr(args, "retrain_recipe", "default")
    if name in RETRAIN_RECIPES:
        rec = RETRAIN_RECIPES[name]
        return dict(rec) if args.env != "point_mass" else dict(rec, episodes=16)
    return None if name == "default" else _recipe(args.env, name)


def _retrain_ppo(args) -> dict:
    """Keyword arguments of the retrain PPO on top of its recipe: the discount
    (``--retrain-gamma``; a recipe's own unless given) and ``--retrain-ppo`` overrides."""
    kw = _overrides(getattr(args, "retrain_ppo", []))
    gamma = args.retrain_gamma if args.retrain_gamma is not None else _recipe_discount(args)
    return dict(kw, gamma=kw.get("gamma", gamma))


def _recipe_discount(args) -> float:
    """The retrain recipe's own discount (0.99 for the fixed default protocol)."""
    return (_retrain_recipe(args) or {}).get("gamma", 0.99)


def _overrides(items) -> dict:
    """``["batch_size=32", "activation=Tanh"]`` -> ``{"batch_size": 32, "activation": "Tanh"}``
    (numbers parsed as int / float, never evaluated)."""
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--ppo {item!r}: expected KEY=VALUE")
        for cast in (int, float):
            try:
                out[key] = cast(val)
                break
            except ValueError:
                continue
        else:
            out[key] = {"true": True, "false": False}.get(val.lower(), val)
    return out
