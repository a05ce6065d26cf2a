"""stable-baselines3 generators for the dynamics-free algorithms (continuous control).

:class:`SB3Generator` implements the :class:`~mce_irl_ros.core.generators.Generator`
protocol (``sample`` / ``log_prob`` / ``improve``, ``discount``, ``length``) on a
gymnasium environment with **fixed-length episodes**, with the reinforcement learning done
by stable-baselines3 (``"ppo"`` or ``"sac"``); nothing of PPO or SAC is written here.
stable-baselines3 is imported lazily (constructing a generator imports it), so importing
this module stays cheap.

What the generator does, and why (docs/adversarial.md, "Continuous control"):

* **Fixed-length episodes.** ``sample(n)`` runs ``n`` episodes of exactly ``length`` steps
  in ``n_envs`` copies of the environment, stepped in lockstep.  Truncation is never a
  termination: ``Rollouts.dones`` stays ``False`` (also at the last step, whose ``h(s')``
  counts), PPO bootstraps ``V(s_L)`` at the end of every episode, SAC stores ``done=0``.
  An environment that terminates early or truncates before ``length`` raises
  ``ValueError`` (use fixed-horizon variants such as ``seals/*-v1``).
* **One action space.** Both learners act with a tanh-squashed Gaussian (SAC natively; PPO
  through :class:`SquashedActorCriticPolicy`) on ``[-1, 1]^k``, mapped affinely onto the
  environment's Box ``[low, high]``.  ``Rollouts.acts`` are the actions the environment
  received, and every ``log_prob`` is a density *in the environment's action space*
  (``log pi_[-1,1](u) - sum_i log((high_i - low_i) / 2)``), for the generator's own samples
  and for demonstrations alike.  So demonstrations recorded from the environment (clipped
  to the Box, as any recorder sees them) and generator samples are scored by the same
  density -- no clipping mismatch between the two classes the discriminator separates.
* **improve(reward)** relabels with the current ``reward.fn(s, a, s', done)``:

  - PPO: the rewards of the last sampled episodes (reused when the policy has not changed
    since ``sample``, as AIRL's iteration does: sample -> discriminator -> improve) are
    ``fn - log_pi_coef * log pi(a|s)`` with the ``log pi`` recorded when acting (the
    primer's ``log D - log(1 - D)``, eq. 85/87); they go into an SB3 ``RolloutBuffer``
    (one column per episode, GAE with the truncation bootstrap) and ``PPO.train()`` runs.
  - SAC: the replay buffer's batches are relabelled with the *current* ``fn`` at every
    gradient step (:class:`RelabelReplayBuffer`); the entropy term is SAC's own with a
    temperature fixed to ``alpha = log_pi_coef`` (the same objective, eq. 88).  With
    ``log_pi_coef = 0`` SAC keeps its configured ``ent_coef`` (e.g. ``"auto"``).

* **Checkpoints** (:meth:`SB3Generator.state_tensors` / :meth:`load_state_tensors`,
  :func:`save_policy` / :func:`load_policy`) are safetensors: parameters, optimiser
  states, the SAC replay buffer and the observation normaliser as tensors, everything else
  JSON in the metadata.  SB3's own ``.zip`` (cloudpickle) is never used.

One concern per module: this one is the generator (acting, sampling, improving);
:mod:`~mce_irl_ros.learning.sb3.support` holds the SB3 building blocks (squashed policy, relabelling
replay buffer, observation normaliser), :mod:`~mce_irl_ros.learning.sb3.checkpoint` the generator's
checkpoints, :mod:`~mce_irl_ros.learning.sb3.policy` the policy files (:func:`save_policy`,
:func:`load_policy`, :class:`PolicyActor`), :mod:`~mce_irl_ros.learning.sb3.optimizer_state` optimiser
state <-> tensors and :mod:`~mce_irl_ros.learning.sb3.bc_policy` :class:`GaussianBCPolicy`, the
behavioural-cloning density ``p~`` for GCL on continuous actions.  Their public names are
importable from here too.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch

from mce_irl_ros.core.generators import GeneratorReward, Rollouts
from mce_irl_ros.learning.sb3.bc_policy import GaussianBCPolicy
from mce_irl_ros.learning.sb3.checkpoint import (
    generator_state_tensors,
    load_generator,
    load_generator_state_tensors,
    save_generator,
)
from mce_irl_ros.learning.sb3.optimizer_state import load_optimizer_tensors, optimizer_tensors
from mce_irl_ros.learning.sb3.policy import PolicyActor, load_policy, save_policy
from mce_irl_ros.learning.sb3.support import (
    ACT_EPS,
    ALGOS,
    RelabelReplayBuffer,
    RunningNormalizer,
    SquashedActorCriticPolicy,
    import_sb3,
    json_safe,
    null_logger,
    policy_kwargs_json,
    relabel_buffer_cls,
    spaces_stub,
    squashed_policy_cls,
)

__all__ = [
    "SB3Generator", "GaussianBCPolicy", "SquashedActorCriticPolicy", "RelabelReplayBuffer",
    "RunningNormalizer", "save_policy", "load_policy", "PolicyActor",
    "optimizer_tensors", "load_optimizer_tensors", "ALGOS",
]


# ----------------------------------------------------------------- the generator
EnvFactory = str | Callable[[], Any]


def _make_env_fn(env: EnvFactory, env_kwargs: dict | None) -> Callable[[], Any]:
    if callable(env):
        return env
    import gymnasium as gym

    if isinstance(env, str) and env.startswith("seals/"):
        import seals  # noqa: F401  (registers the seals/* ids)
    if isinstance(env, str) and env.startswith("mce_irl_ros/"):
        from mce_irl_ros.tasks.gym_env import register_envs
        register_envs()
    return lambda: gym.make(env, **(env_kwargs or {}))


class SB3Generator:
    """A stable-baselines3 learner (PPO or SAC) behind the Generator protocol.

    Parameters
    ----------
    env: a gymnasium id (``"mce_irl_ros/PointMassRiskyContinuous-v0"``,
        ``"seals/Swimmer-v1"``) or a zero-argument factory; ``n_envs`` copies are stepped
        in lockstep.  The observation space must be a Box, the action space a Box.
    algo: ``"ppo"`` (default) or ``"sac"``.
    length: the fixed episode length ``L`` (default: the env's ``episode_length``
        attribute or ``spec.max_episode_steps``).
    discount: ``gamma`` of the returns (the learner's ``gamma`` and the reward net's).
    algo_kwargs: passed to ``PPO(...)`` / ``SAC(...)`` (``learning_rate``, ``n_epochs``,
        ``batch_size``, ``gae_lambda``, ``ent_coef``, ``policy_kwargs``, ...).
    episodes_per_improve: PPO: episodes collected by ``improve`` when no fresh sample can
        be reused (default: ``n_envs``).
    gradient_steps_per_env_step: SAC: gradient steps per new environment step.
    normalize_obs: normalise the policy's inputs with running statistics, updated at the end
        of each ``improve`` with the episodes sampled since (so every ``log pi`` within one
        AIRL iteration is the same policy's); the reward net sees raw observations.
    normalize_reward: PPO: divide the relabelled rewards by a running standard deviation
        of the discounted returns (VecNormalize's reward scaling; the objective's optimum
        is unchanged).
    seed: seeds SB3 (global torch / numpy RNGs, as SB3 does) and the environments.
    """

    def __init__(self, env: EnvFactory, *, algo: str = "ppo", length: int | None = None,
                 discount: float = 0.99, n_envs: int = 8, algo_kwargs: dict | None = None,
                 env_kwargs: dict | None = None, episodes_per_improve: int | None = None,
                 gradient_steps_per_env_step: float = 1.0, normalize_obs: bool = False,
                 normalize_reward: bool = False, seed: int = 0, dtype=torch.float64):
        algo = str(algo).lower()
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
        from gymnasium import spaces

        self.algo = algo
        self.env_id = env if isinstance(env, str) else getattr(env, "__name__", "factory")
        self._env_fn = _make_env_fn(env, env_kwargs)
        self.n_envs = int(n_envs)
        if self.n_envs < 1:
            raise ValueError("n_envs must be >= 1")
        self.envs = [self._env_fn() for _ in range(self.n_envs)]
        e0 = self.envs[0]
        if not isinstance(e0.observation_space, spaces.Box) or not isinstance(e0.action_space, spaces.Box):
            raise ValueError(f"SB3Generator needs Box observation and action spaces, got "
                             f"{e0.observation_space} / {e0.action_space}")
        if length is None:
            length = getattr(e0.unwrapped, "episode_length", None)
            if length is None and e0.spec is not None:
                length = e0.spec.max_episode_steps
        if length is None or int(length) < 1:
            raise ValueError("give the fixed episode length (length=...)")
        self.length = int(length)
        self.discount = float(discount)
        self.dtype = dtype
        self.seed = int(seed)
        self.obs_space = e0.observation_space
        self.obs_shape = tuple(self.obs_space.shape)
        self.act_low = np.asarray(e0.action_space.low, dtype=np.float64)
        self.act_high = np.asarray(e0.action_space.high, dtype=np.float64)
        if not (np.all(np.isfinite(self.act_low)) and np.all(np.isfinite(self.act_high))):
            raise ValueError("the action space must be a bounded Box")
        self.act_dim = int(np.prod(e0.action_space.shape))
        self._act_scale = (self.act_high - self.act_low) / 2.0
        self._act_centre = (self.act_high + self.act_low) / 2.0
        #: log |d a_env / d u| summed over action dims: env-space density = policy density - this
        self.log_jacobian = float(np.sum(np.log(self._act_scale)))
        self.normalizer = RunningNormalizer(self.obs_shape) if normalize_obs else None
        self.normalize_reward = bool(normalize_reward)
        self._ret_rms = RunningNormalizer(()) if normalize_reward else None
        self.gradient_steps_per_env_step = float(gradient_steps_per_env_step)
        self.episodes_per_improve = int(episodes_per_improve or self.n_envs)
        self.algo_kwargs = dict(algo_kwargs or {})
        self.model = self._build_model()
        self.env_steps = 0
        self.improvements = 0
        self._version = 0
        self._pending: dict | None = None
        self._since_improve = 0
        self._seeded = [False] * self.n_envs
        self._norm_pending: list[np.ndarray] = []   # observations for the normaliser (at improve)

    # -------------------------------------------------------------- construction
    def _build_model(self):
        import_sb3()
        import gymnasium as gym
        from stable_baselines3 import PPO, SAC

        unit = gym.spaces.Box(-1.0, 1.0, shape=(self.act_dim,), dtype=np.float32)
        obs_space = self.obs_space
        if self.normalizer is not None or obs_space.dtype != np.float32:
            obs_space = gym.spaces.Box(-np.inf, np.inf, shape=self.obs_shape, dtype=np.float32)
        stub = spaces_stub(obs_space, unit)
        kw = dict(self.algo_kwargs)
        kw.setdefault("gamma", self.discount)
        if not math.isclose(kw["gamma"], self.discount):
            raise ValueError(f"algo_kwargs gamma {kw['gamma']} differs from discount {self.discount}")
        kw.setdefault("seed", self.seed)
        kw.setdefault("device", "cpu")
        kw.setdefault("verbose", 0)
        if self.algo == "ppo":
            n = self.length * self.episodes_per_improve
            kw.setdefault("n_steps", n)
            kw.setdefault("batch_size", min(256, n))
            import warnings
            with warnings.catch_warnings():   # SB3's n_steps/batch_size advice: our buffers are (L, N)
                warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
                model = PPO(squashed_policy_cls(), stub, **kw)
        else:
            kw.setdefault("ent_coef", 1.0)
            kw.setdefault("learning_starts", 0)
            kw.setdefault("buffer_size", 1_000_000)
            kw["replay_buffer_class"] = relabel_buffer_cls()
            model = SAC("MlpPolicy", stub, **kw)
            rb = model.replay_buffer
            rb.normalizer = self.normalizer
            rb.to_env_action = self._to_env_tensor
        model.set_logger(null_logger())
        model._current_progress_remaining = 1.0
        return model

    @property
    def policy(self):
        return self.model.policy

    # -------------------------------------------------------------- action / obs maps
    def to_env_action(self, u: np.ndarray) -> np.ndarray:
        return self._act_centre + self._act_scale * np.asarray(u, dtype=np.float64)

    def to_policy_action(self, a: np.ndarray) -> np.ndarray:
        u = (np.asarray(a, dtype=np.float64) - self._act_centre) / self._act_scale
        return np.clip(u, -1.0 + ACT_EPS, 1.0 - ACT_EPS)

    def _to_env_tensor(self, u: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(self._act_centre, dtype=torch.float64) + \
            torch.as_tensor(self._act_scale, dtype=torch.float64) * u.double()

    def policy_obs(self, obs: np.ndarray) -> np.ndarray:
        """What the SB3 policy sees (normalised if ``normalize_obs``), float32."""
        x = obs if self.normalizer is None else self.normalizer(obs)
        return np.asarray(x, dtype=np.float32)

    def _dist(self, pobs: torch.Tensor):
        if self.algo == "ppo":
            return self.policy.get_distribution(pobs)
        actor = self.model.actor
        mean, log_std, _ = actor.get_action_dist_params(pobs)
        return actor.action_dist.proba_distribution(mean, log_std)

    # -------------------------------------------------------------- acting
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Environment actions for a batch of observations ``(B, *obs_shape)``."""
        with torch.no_grad():
            d = self._dist(torch.as_tensor(self.policy_obs(np.atleast_2d(obs))))
            u = d.get_actions(deterministic=deterministic)
        return self.to_env_action(u.numpy())

    def _run_batch(self, n: int, deterministic: bool = False, record_values: bool = False) -> dict:
        """``n <= n_envs`` episodes in lockstep; arrays are (n, L, ...)."""
        L = self.length
        envs = self.envs[:n]
        obs_l = []
        for k, env in enumerate(envs):
            if not self._seeded[k]:          # seed each env once; later resets continue its RNG
                o, _ = env.reset(seed=self.seed * 1000 + k)
                self._seeded[k] = True
            else:
                o, _ = env.reset()
            obs_l.append(np.asarray(o, dtype=np.float64).reshape(self.obs_shape))
        obs = np.stack(obs_l)
        OB = np.zeros((n, L) + self.obs_shape)
        NO = np.zeros_like(OB)
        U = np.zeros((n, L, self.act_dim), dtype=np.float32)
        LP = np.zeros((n, L))
        V = np.zeros((n, L), dtype=np.float32)
        R = np.zeros((n, L))
        PO = np.zeros((n, L) + self.obs_shape, dtype=np.float32)
        for t in range(L):
            pobs = self.policy_obs(obs)
            with torch.no_grad():
                pt = torch.as_tensor(pobs)
                if self.algo == "ppo":
                    u, v, lp = self.policy(pt, deterministic=deterministic)
                    if record_values:
                        V[:, t] = v.reshape(-1).numpy()
                else:
                    actor = self.model.actor
                    mean, log_std, _ = actor.get_action_dist_params(pt)
                    if deterministic:
                        u = torch.tanh(mean)
                        lp = actor.action_dist.proba_distribution(mean, log_std).log_prob(u)
                    else:
                        u, lp = actor.action_dist.log_prob_from_params(mean, log_std)
            u = u.numpy().astype(np.float32).reshape(n, self.act_dim)
            a_env = self.to_env_action(u)
            OB[:, t], PO[:, t], U[:, t], LP[:, t] = obs, pobs, u, lp.reshape(-1).numpy()
            for k, env in enumerate(envs):
                o2, r, term, trunc, _ = env.step(a_env[k].astype(env.action_space.dtype))
                if term:
                    raise ValueError(f"{self.env_id}: episode terminated at step {t + 1} < {L}; "
                                     "SB3Generator needs fixed-length episodes (use a fixed-horizon "
                                     "variant, e.g. seals/*-v1)")
                if trunc and t + 1 < L:
                    raise ValueError(f"{self.env_id}: episode truncated at step {t + 1} < length {L}")
                NO[k, t] = np.asarray(o2, dtype=np.float64).reshape(self.obs_shape)
                R[k, t] = float(r)
            obs = NO[:, t].copy()
        self.env_steps += n * L
        return {"obs": OB, "next_obs": NO, "u": U, "log_prob_u": LP, "values": V, "env_reward": R,
                "policy_obs": PO}

    def _rollouts(self, parts: list[dict]) -> tuple[Rollouts, dict]:
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        N, L = cat["u"].shape[:2]
        t = lambda x: torch.as_tensor(x, dtype=self.dtype)  # noqa: E731
        roll = Rollouts(obs=t(cat["obs"]), acts=t(self.to_env_action(cat["u"].astype(np.float64))),
                        next_obs=t(cat["next_obs"]), dones=torch.zeros((N, L), dtype=torch.bool),
                        log_probs=t(cat["log_prob_u"] - self.log_jacobian),
                        info={"env_reward": cat["env_reward"]})
        return roll, cat

    def _collect(self, n_episodes: int, *, record_values: bool, deterministic: bool = False) -> tuple[Rollouts, dict]:
        parts, left = [], int(n_episodes)
        if left < 1:
            raise ValueError("n_episodes must be >= 1")
        while left > 0:
            k = min(left, self.n_envs)
            parts.append(self._run_batch(k, deterministic=deterministic, record_values=record_values))
            left -= k
        return self._rollouts(parts)

    # -------------------------------------------------------------- Generator protocol
    def sample(self, n_episodes: int) -> Rollouts:
        """``n`` fixed-length episodes of the current (stochastic) policy.

        ``log_probs`` are the acting policy's, in the environment's action space;
        ``info["env_reward"]`` holds the environment's own rewards (evaluation only; the
        algorithms never read it).  The episodes are kept for the next :meth:`improve`
        while the policy is unchanged (PPO) / added to the replay buffer (SAC).
        """
        roll, cat = self._collect(n_episodes, record_values=self.algo == "ppo")
        if self.algo == "ppo":
            self._pending = {"version": self._version, "roll": roll, "cat": cat}
        else:
            self._add_replay(cat)
        self._norm_pending.append(cat["obs"])
        return roll

    def log_prob(self, rollouts: Rollouts) -> torch.Tensor:
        """``log pi(a_t | s_t)`` of the current policy, ``(N, L)``, density in the environment's
        action space (actions on the Box boundary are moved inside by float32 eps)."""
        N, L = rollouts.acts.shape[:2]
        obs = rollouts.obs.detach().cpu().numpy().reshape((N * L,) + self.obs_shape)
        acts = rollouts.acts.detach().cpu().numpy().reshape(N * L, self.act_dim)
        u = torch.as_tensor(self.to_policy_action(acts), dtype=torch.float32)
        with torch.no_grad():
            lp = self._dist(torch.as_tensor(self.policy_obs(obs))).log_prob(u)
        return (lp.double() - self.log_jacobian).reshape(N, L).to(self.dtype)

    def improve(self, reward: GeneratorReward | None) -> dict[str, float]:
        """One improvement step on ``reward.fn - reward.log_pi_coef * log pi`` (see the module
        docstring); returns the learner's statistics.  ``reward=None`` trains on the
        environment's own reward with the learner's own entropy settings (an RL expert)."""
        t0 = time.perf_counter()
        stats = self._improve_ppo(reward) if self.algo == "ppo" else self._improve_sac(reward)
        # the observation statistics change only here, after the update: within one AIRL
        # iteration (sample -> log_prob of the demonstrations -> discriminator -> improve) every
        # log pi is the same policy's
        if self.normalizer is not None:
            for x in self._norm_pending:
                self.normalizer.update(x.reshape((-1,) + self.obs_shape))
        self._norm_pending = []
        self._version += 1
        self.improvements += 1
        stats["env_steps"] = float(self.env_steps)
        stats["improve_seconds"] = time.perf_counter() - t0
        return stats

    # -------------------------------------------------------------- PPO
    def _improve_ppo(self, reward: GeneratorReward) -> dict[str, float]:
        from stable_baselines3.common.buffers import RolloutBuffer

        p = self._pending
        if p is None or p["version"] != self._version:
            roll, cat = self._collect(self.episodes_per_improve, record_values=True)
            self._norm_pending.append(cat["obs"])
        else:
            roll, cat = p["roll"], p["cat"]
        self._pending = None
        if reward is None:       # the environment's own reward (training an expert)
            r_hat = np.asarray(cat["env_reward"], dtype=np.float64)
        else:
            r_hat = reward.on_rollouts(roll).detach().cpu().numpy().astype(np.float64)   # (N, L)
        N, L = r_hat.shape
        r_train = r_hat
        if self._ret_rms is not None:
            disc = np.zeros((N, L))
            acc = np.zeros(N)
            for t in range(L):
                acc = acc * self.discount + r_hat[:, t]
                disc[:, t] = acc
            self._ret_rms.update(disc.reshape(-1))
            r_train = r_hat / np.sqrt(self._ret_rms.var + 1e-8)
        model = self.model
        buf = RolloutBuffer(L, model.observation_space, model.action_space, device="cpu",
                            gae_lambda=model.gae_lambda, gamma=model.gamma, n_envs=N)
        for t in range(L):
            buf.add(cat["policy_obs"][:, t], cat["u"][:, t], r_train[:, t].astype(np.float32),
                    np.full(N, t == 0, dtype=np.float32),
                    torch.as_tensor(cat["values"][:, t]), torch.as_tensor(cat["log_prob_u"][:, t]))
        with torch.no_grad():
            last = self.policy.predict_values(torch.as_tensor(self.policy_obs(cat["next_obs"][:, -1])))
        # truncation, not termination: bootstrap V(s_L) for every episode
        buf.compute_returns_and_advantage(last_values=last, dones=np.zeros(N, dtype=bool))
        model.rollout_buffer = buf
        model.train()
        vals = dict(model.logger.name_to_value)
        model.logger.dump(self.improvements)
        model.num_timesteps = self.env_steps
        out = {"mean_return": float(r_hat.sum(axis=1).mean())}
        for k in ("train/approx_kl", "train/value_loss", "train/policy_gradient_loss",
                  "train/entropy_loss", "train/clip_fraction", "train/explained_variance", "train/std"):
            if k in vals:
                out[k.split("/", 1)[1]] = float(vals[k])
        return out

    # -------------------------------------------------------------- SAC
    def _add_replay(self, cat: dict) -> None:
        rb = self.model.replay_buffer
        obs = cat["obs"].reshape((-1,) + self.obs_shape).astype(np.float32)
        nxt = cat["next_obs"].reshape((-1,) + self.obs_shape).astype(np.float32)
        u = cat["u"].reshape(-1, self.act_dim)
        n = obs.shape[0]
        idx = (rb.pos + np.arange(n)) % rb.buffer_size
        rb.observations[idx, 0] = obs
        rb.next_observations[idx, 0] = nxt
        rb.actions[idx, 0] = u
        rb.rewards[idx, 0] = cat["env_reward"].reshape(-1)     # replaced when relabelled
        rb.dones[idx, 0] = 0.0                                   # truncation is not termination
        rb.timeouts[idx, 0] = 0.0
        if rb.pos + n >= rb.buffer_size:
            rb.full = True
        rb.pos = int((rb.pos + n) % rb.buffer_size)
        self._since_improve += n

    def _improve_sac(self, reward: GeneratorReward) -> dict[str, float]:
        model = self.model
        rb = model.replay_buffer
        if self._since_improve == 0:
            roll, cat = self._collect(self.episodes_per_improve, record_values=False)
            self._add_replay(cat)
            self._norm_pending.append(cat["obs"])
        c = 0.0 if reward is None else float(reward.log_pi_coef)
        if c > 0:
            if model.ent_coef_optimizer is not None:
                raise ValueError("SAC with ent_coef='auto' cannot realise log_pi_coef > 0; construct the "
                                 "generator with a fixed ent_coef (it is set to log_pi_coef) or use "
                                 "generator_reward='f' (log_pi_coef = 0)")
            model.ent_coef_tensor = torch.tensor(c, device=model.device)
        rb.relabel = None if reward is None else reward.fn     # None: the stored env rewards
        steps = max(1, int(round(self._since_improve * self.gradient_steps_per_env_step)))
        self._since_improve = 0
        try:
            model.train(gradient_steps=steps, batch_size=model.batch_size)
        finally:
            rb.relabel = None
        model.num_timesteps = self.env_steps
        vals = dict(model.logger.name_to_value)
        model.logger.dump(self.improvements)
        out = {"gradient_steps": float(steps)}
        for k in ("train/actor_loss", "train/critic_loss", "train/ent_coef"):
            if k in vals:
                out[k.split("/", 1)[1]] = float(vals[k])
        return out

    # -------------------------------------------------------------- evaluation
    def evaluate(self, n_episodes: int, *, deterministic: bool = False,
                 reward_fn: Callable | None = None) -> dict[str, float]:
        """Mean (undiscounted) return of the environment's reward -- or of ``reward_fn(obs,
        acts, next_obs, dones)`` -- over ``n_episodes`` fresh episodes (counted in ``env_steps``)."""
        steps = self.env_steps
        roll, cat = self._collect(n_episodes, record_values=False, deterministic=deterministic)
        self.env_steps = steps
        if reward_fn is None:
            ret = cat["env_reward"].sum(axis=1)
        else:
            with torch.no_grad():
                ret = roll.evaluate(reward_fn).sum(dim=1).numpy()
        return {"mean": float(np.mean(ret)), "std": float(np.std(ret)), "n": int(len(ret))}

    # -------------------------------------------------------------- state (safetensors)
    def _modules(self) -> dict[str, torch.nn.Module]:
        if self.algo == "ppo":
            return {"policy": self.policy}
        mods = {"policy": self.policy}
        return mods

    def config(self) -> dict:
        return json_safe({"algo": self.algo, "env": self.env_id if isinstance(self.env_id, str) else "",
                           "length": self.length, "discount": self.discount, "n_envs": self.n_envs,
                           "obs_shape": list(self.obs_shape), "act_low": self.act_low.tolist(),
                           "act_high": self.act_high.tolist(), "normalize_obs": self.normalizer is not None,
                           "normalize_reward": self.normalize_reward,
                           "algo_kwargs": {k: v for k, v in self.algo_kwargs.items()
                                           if isinstance(v, (int, float, str, bool, list, dict, type(None)))},
                           "policy_kwargs": policy_kwargs_json(self.policy)})

    def state_tensors(self, prefix: str = "gen.") -> tuple[dict[str, torch.Tensor], dict]:
        """Everything needed to continue training: parameters, optimiser states, the SAC
        replay buffer and entropy temperature, normalisers, counters
        (:func:`~mce_irl_ros.learning.sb3.checkpoint.generator_state_tensors`)."""
        return generator_state_tensors(self, prefix)

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor], meta: dict, prefix: str = "gen.") -> None:
        """Inverse of :meth:`state_tensors` (the generator must be built with the same config)."""
        load_generator_state_tensors(self, tensors, meta, prefix)

    def save(self, path, metadata: Mapping[str, str] | None = None) -> None:
        """The whole generator state (for :meth:`load`) in one safetensors file, written atomically."""
        save_generator(self, path, metadata)

    def load(self, path) -> SB3Generator:
        return load_generator(self, path)
