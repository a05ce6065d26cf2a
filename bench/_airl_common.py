"""What both sides of bench/bench_airl.py share: environments, the retraining protocol, evaluation.

Imported by bench/bench_airl.py (the project's .venv: gymnasium 1.4, stable-baselines3 2.9.2,
mujoco 4) and by bench/_imitation_airl_side.py (.venv-imitation: gymnasium 0.29,
stable-baselines3 2.2.1, mujoco 2.3.7), so it uses only APIs both versions have and imports
nothing of imitation nor of the project's learning code.  The point-mass env is the
project's gymnasium wrapper (mce_irl_ros.tasks.gym_env, plain gymnasium + mujoco); its
trajectories were checked identical under mujoco 2.3.7 and 4.0.1 (docs/archive/benchmarks-log-2026.md).

Retraining protocol (the score of a learned reward): a fresh stable-baselines3 PPO
("MlpPolicy", Gaussian actions clipped to the Box; the same hyper-parameters for every
reward) trained for ``steps`` environment steps on ``r_t = reward_fn(s_t)`` (a state reward
of the state the action is taken in, like the point mass's true reward), then evaluated by
the environment's true return over ``n_eval`` episodes with the stochastic policy.
"""
from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence

import numpy as np

#: benchmark env name -> (episode length, retrain PPO n_steps per env)
ENVS = {
    "point_mass": {"length": 50, "n_steps": 100},
    "seals/Swimmer-v1": {"length": 1000, "n_steps": 250},
    "seals/Hopper-v1": {"length": 1000, "n_steps": 250},
    "seals/HalfCheetah-v1": {"length": 1000, "n_steps": 250},
}


def make_env_fn(name: str) -> Callable[[], object]:
    """Zero-argument factory of the benchmark env (fixed-length episodes)."""
    if name == "point_mass":
        def make():
            from mce_irl_ros.tasks.gym_env import PointMassRiskyEnv
            return PointMassRiskyEnv(continuous=True)
        make.__name__ = "point_mass"
        return make
    if name.startswith("seals/"):
        def make():
            import gymnasium as gym
            import seals  # noqa: F401  (registers seals/*)
            return gym.make(name)
        make.__name__ = name
        return make
    raise ValueError(f"unknown benchmark env {name!r}; known: {sorted(ENVS)}")


def rollout_returns(act: Callable[[np.ndarray], np.ndarray], env_fn, n_episodes: int, seed: int,
                    length: int, state_reward: Callable[[np.ndarray], np.ndarray] | None = None,
                    states_out: list | None = None):
    """Undiscounted true returns of ``n`` fixed-length episodes (``act(obs (B, d)) -> (B, k)``).
    With ``state_reward``: ``(true returns, learned returns)``, the learned return being
    ``sum_t state_reward(s_t)`` over the states actions are taken in (what retrain's PPO gets;
    a reward over transitions, ``takes_next_obs``: ``sum_t state_reward(s_t, s_t+1, term_t)``).
    ``states_out`` (a list): each step's ``(n, d)`` states actions are taken in are appended."""
    envs = [env_fn() for _ in range(n_episodes)]
    obs = np.stack([np.asarray(e.reset(seed=seed + i)[0], dtype=np.float64) for i, e in enumerate(envs)])
    ret, learned = np.zeros(n_episodes), np.zeros(n_episodes)
    for _ in range(length):
        if states_out is not None:
            states_out.append(obs)
        a = np.asarray(act(obs), dtype=np.float64).reshape(n_episodes, -1)
        nxt, terms = [], []
        for i, e in enumerate(envs):
            lo, hi = e.action_space.low, e.action_space.high
            o, r, term, trunc, _ = e.step(np.clip(a[i], lo, hi).astype(e.action_space.dtype))
            ret[i] += float(r)
            nxt.append(np.asarray(o, dtype=np.float64))
            terms.append(float(term))
        nxt = np.stack(nxt)
        if state_reward is not None:
            learned += learned_reward(state_reward, obs, nxt, np.asarray(terms)).reshape(n_episodes)
        obs = nxt
    return ret if state_reward is None else (ret, learned)


def learned_reward(reward_fn, obs: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray) -> np.ndarray:
    """One step's learned rewards ``(B,)``: ``reward_fn(obs)`` for a state reward, ``reward_fn(obs,
    next_obs, terminated)`` for a reward over transitions (``reward_fn.takes_next_obs``: AIRL's
    shaped ``f``, core.reward_nets.numpy_shaped_reward)."""
    if getattr(reward_fn, "takes_next_obs", False):
        return np.asarray(reward_fn(obs, next_obs, terminated), dtype=np.float64)
    return np.asarray(reward_fn(obs), dtype=np.float64)


def _demo_distance(visited: list, demo_states: np.ndarray) -> float:
    """The energy distance of rollout_returns' ``states_out`` steps to the demonstrations' states."""
    from mce_irl_ros.core.metrics import state_energy_distance
    return state_energy_distance(np.concatenate(visited, axis=0), demo_states)


def random_returns(env_fn, n_episodes: int, seed: int, length: int, state_reward=None):
    """The true returns of a uniform-random policy on ``n_episodes`` episodes (reset seeds
    ``seed + i``, actions drawn from ``default_rng(seed)``); with ``state_reward``, the pair
    (true returns, learned returns) as rollout_returns gives it."""
    rng = np.random.default_rng(seed)
    env = env_fn()
    lo, hi = env.action_space.low, env.action_space.high
    return rollout_returns(lambda o: rng.uniform(lo, hi, size=(o.shape[0],) + lo.shape), env_fn,
                           n_episodes, seed, length, state_reward=state_reward)


def schedule(value, name: str = "learning_rate"):
    """A PPO hyper-parameter as SB3 takes it: a number as it is, ``"lin_X"`` as the linear
    schedule from X at the start to 0 at the end of the run (rl-baselines3-zoo's spelling).
    SB3 calls it with the fraction of the run still to go, counted after each rollout, so the
    last update of a run has 0, and a run that overshoots its budget a negative fraction,
    clamped to 0 here (a negative learning rate would climb the loss).  Anything else: ValueError."""
    if not isinstance(value, str):
        return value
    head, _, x = value.partition("_")
    try:
        start = float(x)
    except ValueError:
        start = None
    if head != "lin" or start is None or not start > 0:
        raise ValueError(f"{name} {value!r}: expected a number or 'lin_X' with X > 0 (e.g. lin_1e-3)")
    return lambda progress_remaining: max(float(progress_remaining), 0.0) * start


def sb3_act(model, deterministic: bool = False):
    return lambda obs: model.predict(obs.astype(np.float32), deterministic=deterministic)[0]


def retrain(env_name: str, reward_fn: Callable[[np.ndarray], np.ndarray] | None, steps: int, seed: int,
            *, n_envs: int = 8, n_eval: int = 50, ppo_kwargs: dict | None = None,
            recipe: dict | None = None, curve_at: Sequence[int] = (), n_curve: int = 10,
            demo_states: np.ndarray | None = None,
            progress: Callable[[dict], None] | None = None) -> dict[str, float]:
    """A fresh SB3 PPO trained on ``reward_fn(s_t)`` (``None``: the true reward; a reward over
    transitions, ``reward_fn.takes_next_obs``: ``reward_fn(s_t, s_t+1, terminated_t)``) for ``steps``
    environment steps; returns the true return of its stochastic policy and the wall time.

    ``curve_at``: environment-step counts at which the policy so far is also evaluated, on
    ``n_curve`` episodes (seeds 60_000 + seed + i), by its true return and (learned reward) its
    learned return: ``curve`` in the result, one ``{steps, true_return, learned_return}`` per
    count, taken at the first update boundary at or past it, and the final policy's
    ``learned_return`` on the scoring episodes.  The evaluation saves and restores
    torch's, numpy's and Python's global random states, so the training run, and the final
    score, are the same as without it.

    ``recipe`` (optional) replaces the default hyper-parameters with an expert's PPO recipe
    (bench_airl._recipe: PPO keyword arguments plus ``gamma``, ``n_envs``, ``episodes`` per
    update, ``normalize_obs`` / ``normalize_reward`` -> VecNormalize, ``activation`` -> (64, 64)
    nets); ``ppo_kwargs`` still apply on top.

    ``demo_states`` (optional, ``(m, d)``: the demonstrations' states): the result, and every
    curve point, also gets ``demo_energy_distance``, the energy distance
    (core.metrics.state_energy_distance) between the states the policy visits in those
    evaluation episodes and the demonstrations' -- how closely it imitates, measured without
    any reward.

    ``progress`` (optional): called with ``{"steps", "wall_s"}`` each time the run passes
    another tenth of ``steps``, and with each curve point (``{"steps", "wall_s", "true_return",
    ...}``) as it is taken, so that an hour-long retrain says how far it is; it changes nothing
    of the run."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    spec = ENVS[env_name]
    env_fn = make_env_fn(env_name)

    class LearnedReward(gym.Wrapper):
        def reset(self, **kw):
            o, info = self.env.reset(**kw)
            self._obs = np.asarray(o, dtype=np.float64)
            return o, info

        def step(self, action):
            o, r, term, trunc, info = self.env.step(action)
            info = dict(info, true_reward=r)
            nxt = np.asarray(o, dtype=np.float64)
            r = float(learned_reward(reward_fn, self._obs[None], nxt[None], np.asarray([float(term)]))[0])
            self._obs = nxt
            return o, r, term, trunc, info

    def make(i):
        def f():
            e = env_fn()
            return LearnedReward(e) if reward_fn is not None else e
        return f

    kw = dict(n_steps=spec["n_steps"], batch_size=256, n_epochs=10, learning_rate=1e-3, gamma=0.99,
              gae_lambda=0.95, ent_coef=0.0, seed=seed, device="cpu", verbose=0)
    norm_obs = norm_reward = False
    if recipe is not None:
        rc = dict(recipe)
        n_envs = int(rc.pop("n_envs"))
        kw["n_steps"] = int(rc.pop("episodes")) * spec["length"] // n_envs
        norm_obs, norm_reward = bool(rc.pop("normalize_obs")), bool(rc.pop("normalize_reward"))
        activation = rc.pop("activation", None)
        if activation is not None:
            kw["policy_kwargs"] = dict(activation_fn=getattr(torch.nn, activation),
                                       net_arch=dict(pi=[64, 64], vf=[64, 64]))
        kw.update(rc)
    kw.update(ppo_kwargs or {})
    for key in ("learning_rate", "clip_range"):   # "lin_X": decayed linearly to 0 over the run
        if key in kw:
            kw[key] = schedule(kw[key], key)
    venv = DummyVecEnv([make(i) for i in range(n_envs)])
    venv.seed(seed)
    if norm_obs or norm_reward:
        venv = VecNormalize(venv, norm_obs=norm_obs, norm_reward=norm_reward, gamma=kw["gamma"])
    t0 = time.perf_counter()
    import warnings
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
        model = PPO("MlpPolicy", venv, **kw)

    def policy_act():   # the stochastic policy on raw observations (VecNormalize's statistics as they are)
        act = sb3_act(model)
        return (lambda obs, _act=act: _act(venv.normalize_obs(obs))) if norm_obs else act  # noqa: E731

    curve, eval_wall = [], 0.0
    milestones = sorted(int(m) for m in curve_at if 0 < int(m) < int(steps))
    tenths = [int(steps) * k // 10 for k in range(1, 10)] if progress is not None else []
    callback = None
    if milestones or tenths:
        from stable_baselines3.common.callbacks import BaseCallback

        class Curve(BaseCallback):
            def _on_rollout_start(self) -> None:   # the policy after the last update, before the next rollout
                nonlocal eval_wall
                if tenths and self.num_timesteps >= tenths[0]:
                    while tenths and self.num_timesteps >= tenths[0]:
                        tenths.pop(0)
                    progress({"steps": int(self.num_timesteps), "wall_s": time.perf_counter() - t0})
                if not milestones or self.num_timesteps < milestones[0]:
                    return
                while milestones and self.num_timesteps >= milestones[0]:
                    milestones.pop(0)
                t = time.perf_counter()
                states = (torch.get_rng_state(), np.random.get_state(), random.getstate())
                visited = [] if demo_states is not None else None
                try:
                    true, learned = rollout_returns(policy_act(), env_fn, n_curve, 60_000 + seed, spec["length"],
                                                    state_reward=reward_fn or (lambda o: np.zeros(len(o))),
                                                    states_out=visited)
                finally:
                    torch.set_rng_state(states[0]), np.random.set_state(states[1]), random.setstate(states[2])
                curve.append({"steps": int(self.num_timesteps), "true_return": float(true.mean()),
                              "learned_return": float(learned.mean()) if reward_fn is not None else None})
                if demo_states is not None:
                    curve[-1]["demo_energy_distance"] = _demo_distance(visited, demo_states)
                eval_wall += time.perf_counter() - t
                if progress is not None:
                    progress(dict(curve[-1], wall_s=time.perf_counter() - t0))

            def _on_step(self) -> bool:
                return True

        callback = Curve()
    model.learn(total_timesteps=int(steps), callback=callback)
    wall = time.perf_counter() - t0 - eval_wall
    if norm_obs:   # the policy acts on normalised observations (frozen statistics)
        venv.training = False
    visited = [] if demo_states is not None else None
    if curve_at and reward_fn is not None:   # the final policy's learned return too (same episodes, same score)
        ret, learned = rollout_returns(policy_act(), env_fn, n_eval, 50_000 + seed, spec["length"],
                                       state_reward=reward_fn, states_out=visited)
    else:
        ret, learned = rollout_returns(policy_act(), env_fn, n_eval, 50_000 + seed, spec["length"],
                                       states_out=visited), None
    out = {"true_return": float(ret.mean()), "true_return_std": float(ret.std()), "wall_s": wall,
           "steps": int(model.num_timesteps),
           "last_learning_rate": float(model.policy.optimizer.param_groups[0]["lr"])}   # of the last update
    if demo_states is not None:
        out["demo_energy_distance"] = _demo_distance(visited, demo_states)
    if curve_at:
        out["curve"] = curve
        out["learned_return"] = None if learned is None else float(learned.mean())
    return out


def normalised(score: float, random: float, expert: float) -> float:
    return float((score - random) / (expert - random))


def save_demos(path, obs, acts, returns, env_name: str, source: str) -> None:
    """Demonstrations as .npz (no pickle): obs (N, L+1, d), acts (N, L, k), true returns (N,)."""
    np.savez(path, obs=np.asarray(obs, dtype=np.float64), acts=np.asarray(acts, dtype=np.float64),
             returns=np.asarray(returns, dtype=np.float64), env=np.asarray(env_name), source=np.asarray(source))


def load_demos(path) -> dict:
    z = np.load(path, allow_pickle=False)
    return {"obs": z["obs"], "acts": z["acts"], "returns": z["returns"], "env": str(z["env"]),
            "source": str(z["source"])}


# ----------------------------------------------------------------------------- exported rewards
#: layer kinds of an exported MLP reward (save_mlp_reward / load_mlp_reward)
MLP_LAYER_KINDS = ("norm", "linear", "relu", "tanh", "leaky_relu", "squeeze")


def save_mlp_reward(path, layers, arrays: dict[str, np.ndarray], probe_x, probe_y, meta: dict) -> None:
    """A feed-forward state reward as .npz (no pickle), so that a reward learned in one venv is
    evaluated in another by the same retraining code.  ``layers``: a list of dicts with
    ``kind`` in MLP_LAYER_KINDS (``norm`` also ``eps``: ``(x - mean) / sqrt(var + eps)``;
    ``linear``: ``x @ weight.T + bias``); ``arrays``: ``"<i>.<name>"`` -> array for layer i
    (``mean``/``var``, ``weight``/``bias``).  ``probe_x`` / ``probe_y``: states and the source
    library's own outputs on them, which load_mlp_reward checks the reloaded net against."""
    import json
    for i, layer in enumerate(layers):
        if layer.get("kind") not in MLP_LAYER_KINDS:
            raise ValueError(f"layer {i}: kind {layer.get('kind')!r} not one of {MLP_LAYER_KINDS}")
    np.savez(path, layers=np.asarray(json.dumps(layers)), meta=np.asarray(json.dumps(meta)),
             probe_x=np.asarray(probe_x, dtype=np.float64), probe_y=np.asarray(probe_y, dtype=np.float64),
             **{f"a.{k}": np.asarray(v, dtype=np.float64) for k, v in arrays.items()})


def _leaky_relu(slope: float):
    return lambda x: np.where(x > 0, x, slope * x)


def load_mlp_reward(path, tol: float = 1e-4):
    """``(reward_fn(obs (B, d)) -> (B,), meta)`` of a save_mlp_reward file.  Raises ValueError
    naming the file if a layer is unknown, an array is missing or misshaped, or the reloaded
    net's outputs on the saved probe states differ from the source library's by more than
    ``tol`` (relative to their scale)."""
    import json
    z = np.load(path, allow_pickle=False)
    try:
        layers = json.loads(str(z["layers"]))
        meta = json.loads(str(z["meta"]))
        probe_x, probe_y = z["probe_x"], z["probe_y"]
    except KeyError as e:
        raise ValueError(f"{path}: not an exported reward (no {e})") from None
    arrays = {k[2:]: z[k] for k in z.files if k.startswith("a.")}

    def need(i, name):
        if f"{i}.{name}" not in arrays:
            raise ValueError(f"{path}: layer {i} ({layers[i]['kind']}) has no array {name!r}")
        return arrays[f"{i}.{name}"]

    ops = []
    for i, layer in enumerate(layers):
        kind = layer.get("kind")
        if kind == "norm":
            mean, scale = need(i, "mean"), np.sqrt(need(i, "var") + float(layer["eps"]))
            ops.append(lambda x, m=mean, s=scale: (x - m) / s)
        elif kind == "linear":
            w, b = need(i, "weight"), need(i, "bias")
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(f"{path}: layer {i}: weight {w.shape} / bias {b.shape} do not fit")
            ops.append(lambda x, w=w, b=b: x @ w.T + b)
        elif kind == "relu":
            ops.append(lambda x: np.maximum(x, 0.0))
        elif kind == "tanh":
            ops.append(np.tanh)
        elif kind == "leaky_relu":
            ops.append(_leaky_relu(float(layer.get("slope", 0.01))))
        elif kind == "squeeze":
            ops.append(lambda x: x.reshape(x.shape[0]))
        else:
            raise ValueError(f"{path}: layer {i}: unknown kind {kind!r} (known: {MLP_LAYER_KINDS})")

    def reward_fn(obs):
        x = np.asarray(obs, dtype=np.float64)
        for op in ops:
            x = op(x)
        return x.reshape(x.shape[0])

    got = reward_fn(probe_x)
    err = float(np.max(np.abs(got - probe_y))) / max(1.0, float(np.max(np.abs(probe_y))))
    if not err <= tol:
        raise ValueError(f"{path}: the reloaded reward differs from the source library's on the saved "
                         f"probe states (relative max error {err:.3g} > {tol})")
    return reward_fn, dict(meta, probe_rel_err=err)
