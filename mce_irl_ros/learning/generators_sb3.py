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

:class:`GaussianBCPolicy` is a behavioural-cloning density ``p~`` for GCL on continuous
actions (same squashed-Gaussian family and action-space convention).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Union

import numpy as np
import torch

from mce_irl_ros.core.generators import GeneratorReward, Rollouts

__all__ = [
    "SB3Generator", "GaussianBCPolicy", "SquashedActorCriticPolicy", "RelabelReplayBuffer",
    "RunningNormalizer", "save_policy", "load_policy", "PolicyActor",
    "optimizer_tensors", "load_optimizer_tensors", "ALGOS",
]

ALGOS = ("ppo", "sac")
POLICY_FORMAT = "mce_irl_ros/sb3_policy"
#: SB3's squashed Gaussian clamps actions this close to +-1 before atanh (float32 eps).
_ACT_EPS = float(np.finfo(np.float32).eps)


# ----------------------------------------------------------------- SB3 pieces (lazy)
def _sb3():
    import stable_baselines3 as sb3  # noqa: F401  (lazy: heavy import)

    return sb3


def _squashed_policy_class():
    from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.preprocessing import get_action_dim

    class _Squashed(ActorCriticPolicy):
        """SB3's ActorCriticPolicy with SAC's tanh-squashed Gaussian (actions in (-1, 1))."""

        def _build(self, lr_schedule) -> None:
            self.action_dist = SquashedDiagGaussianDistribution(get_action_dim(self.action_space))
            super()._build(lr_schedule)

    _Squashed.__name__ = _Squashed.__qualname__ = "SquashedActorCriticPolicy"
    return _Squashed


_SQUASHED = None


def SquashedActorCriticPolicy(*args, **kwargs):  # noqa: N802  (a class factory in disguise)
    """The PPO policy class used here: tanh-squashed Gaussian on ``[-1, 1]^k``."""
    global _SQUASHED
    if _SQUASHED is None:
        _SQUASHED = _squashed_policy_class()
    return _SQUASHED(*args, **kwargs)


def _squashed_cls():
    global _SQUASHED
    if _SQUASHED is None:
        _SQUASHED = _squashed_policy_class()
    return _SQUASHED


class RunningNormalizer:
    """Running mean / variance of observations (the policy's input only; SB3 convention:
    ``clip((x - mean) / sqrt(var + eps), -clip, clip)``)."""

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4
        self.clip, self.eps = float(clip), float(eps)

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape((-1,) + self.mean.shape)
        bm, bv, bn = x.mean(axis=0), x.var(axis=0), x.shape[0]
        delta, tot = bm - self.mean, self.count + bn
        self.mean = self.mean + delta * bn / tot
        m2 = self.var * self.count + bv * bn + delta ** 2 * self.count * bn / tot
        self.var, self.count = m2 / tot, tot

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(x, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.eps),
                       -self.clip, self.clip)

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}mean": torch.as_tensor(self.mean), f"{prefix}var": torch.as_tensor(self.var),
                f"{prefix}count": torch.tensor([self.count], dtype=torch.float64)}

    def load(self, tensors: Mapping[str, torch.Tensor], prefix: str) -> None:
        self.mean = tensors[f"{prefix}mean"].numpy().astype(np.float64).copy()
        self.var = tensors[f"{prefix}var"].numpy().astype(np.float64).copy()
        self.count = float(tensors[f"{prefix}count"][0])


def _replay_buffer_class():
    from stable_baselines3.common.buffers import ReplayBuffer

    class _Relabel(ReplayBuffer):
        """ReplayBuffer whose sampled rewards are recomputed by ``relabel`` (the current
        ``fn``) and whose observations are normalised at sampling time (stored raw)."""

        relabel: Callable | None = None
        normalizer: RunningNormalizer | None = None
        to_env_action: Callable | None = None

        def sample(self, batch_size, env=None):
            data = super().sample(batch_size, env=env)
            rewards = data.rewards
            if self.relabel is not None:
                acts = data.actions if self.to_env_action is None else self.to_env_action(data.actions)
                with torch.no_grad():
                    r = self.relabel(data.observations.double(), acts.double(),
                                     data.next_observations.double(), data.dones.reshape(-1).bool())
                rewards = r.reshape(-1, 1).to(data.rewards.dtype)
            obs, nxt = data.observations, data.next_observations
            if self.normalizer is not None:
                obs = torch.as_tensor(self.normalizer(obs.numpy()), dtype=obs.dtype)
                nxt = torch.as_tensor(self.normalizer(nxt.numpy()), dtype=nxt.dtype)
            return data._replace(observations=obs, next_observations=nxt, rewards=rewards)

    _Relabel.__name__ = _Relabel.__qualname__ = "RelabelReplayBuffer"
    return _Relabel


_RELABEL = None


def RelabelReplayBuffer(*args, **kwargs):  # noqa: N802
    """SAC's replay buffer with relabelled rewards (see :class:`SB3Generator`)."""
    return _relabel_cls()(*args, **kwargs)


def _relabel_cls():
    global _RELABEL
    if _RELABEL is None:
        _RELABEL = _replay_buffer_class()
    return _RELABEL


def _spaces_stub(observation_space, action_space):
    """A never-stepped env carrying the spaces SB3 builds its model for."""
    import gymnasium as gym

    class _Stub(gym.Env):
        def __init__(self):
            self.observation_space = observation_space
            self.action_space = action_space

        def reset(self, *, seed=None, options=None):  # pragma: no cover - never called
            raise RuntimeError("the SB3 model's env is a stub; SB3Generator steps its own envs")

        def step(self, action):  # pragma: no cover - never called
            raise RuntimeError("the SB3 model's env is a stub; SB3Generator steps its own envs")

    return _Stub()


def _null_logger():
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


# ----------------------------------------------------------------- optimiser state <-> tensors
def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
    """An optimiser's ``state_dict`` as flat tensors plus JSON (``param_groups`` and the
    non-tensor per-parameter entries)."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"{prefix}{pid}.{k}"] = v.detach().cpu().contiguous().clone()
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars,
                     "state_ids": sorted(int(p) for p in sd["state"])}


def load_optimizer_tensors(opt: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: dict,
                           prefix: str) -> None:
    """Inverse of :func:`optimizer_tensors` (in place)."""
    state: dict[int, dict] = {int(p): {} for p in meta["state_ids"]}
    for key, v in tensors.items():
        if key.startswith(prefix):
            pid, _, name = key[len(prefix):].partition(".")
            state.setdefault(int(pid), {})[name] = v.clone()
    for key, v in meta["scalars"].items():
        pid, _, name = key.partition(".")
        state.setdefault(int(pid), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


# ----------------------------------------------------------------- the generator
EnvFactory = Union[str, Callable[[], Any]]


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
        _sb3()
        import gymnasium as gym
        from stable_baselines3 import PPO, SAC

        unit = gym.spaces.Box(-1.0, 1.0, shape=(self.act_dim,), dtype=np.float32)
        obs_space = self.obs_space
        if self.normalizer is not None or obs_space.dtype != np.float32:
            obs_space = gym.spaces.Box(-np.inf, np.inf, shape=self.obs_shape, dtype=np.float32)
        stub = _spaces_stub(obs_space, unit)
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
                model = PPO(_squashed_cls(), stub, **kw)
        else:
            kw.setdefault("ent_coef", 1.0)
            kw.setdefault("learning_starts", 0)
            kw.setdefault("buffer_size", 1_000_000)
            kw["replay_buffer_class"] = _relabel_cls()
            model = SAC("MlpPolicy", stub, **kw)
            rb = model.replay_buffer
            rb.normalizer = self.normalizer
            rb.to_env_action = self._to_env_tensor
        model.set_logger(_null_logger())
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
        return np.clip(u, -1.0 + _ACT_EPS, 1.0 - _ACT_EPS)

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
        O = np.zeros((n, L) + self.obs_shape)
        NO = np.zeros_like(O)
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
            O[:, t], PO[:, t], U[:, t], LP[:, t] = obs, pobs, u, lp.reshape(-1).numpy()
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
        return {"obs": O, "next_obs": NO, "u": U, "log_prob_u": LP, "values": V, "env_reward": R,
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
        return _json_safe({"algo": self.algo, "env": self.env_id if isinstance(self.env_id, str) else "",
                           "length": self.length, "discount": self.discount, "n_envs": self.n_envs,
                           "obs_shape": list(self.obs_shape), "act_low": self.act_low.tolist(),
                           "act_high": self.act_high.tolist(), "normalize_obs": self.normalizer is not None,
                           "normalize_reward": self.normalize_reward,
                           "algo_kwargs": {k: v for k, v in self.algo_kwargs.items()
                                           if isinstance(v, (int, float, str, bool, list, dict, type(None)))},
                           "policy_kwargs": _policy_kwargs_json(self.policy)})

    def state_tensors(self, prefix: str = "gen.") -> tuple[dict[str, torch.Tensor], dict]:
        """Everything needed to continue training: parameters, optimiser states, the SAC
        replay buffer and entropy temperature, normalisers, counters."""
        tensors: dict[str, torch.Tensor] = {}
        meta: dict[str, Any] = {"config": self.config(), "env_steps": self.env_steps,
                                "improvements": self.improvements, "version": self._version,
                                "n_updates": int(getattr(self.model, "_n_updates", 0)),
                                "seeded": list(self._seeded)}
        for k, v in self.policy.state_dict().items():
            tensors[f"{prefix}policy.{k}"] = v.detach().cpu().contiguous().clone()
        opts = {"policy": self.policy.optimizer} if self.algo == "ppo" else \
            {"actor": self.model.actor.optimizer, "critic": self.model.critic.optimizer}
        if self.algo == "sac" and self.model.ent_coef_optimizer is not None:
            opts["ent_coef"] = self.model.ent_coef_optimizer
            tensors[f"{prefix}log_ent_coef"] = self.model.log_ent_coef.detach().clone()
        meta["optimizers"] = {}
        for name, opt in opts.items():
            t, m = optimizer_tensors(opt, f"{prefix}opt.{name}.")
            tensors.update(t)
            meta["optimizers"][name] = m
        if self.algo == "sac":
            tensors[f"{prefix}ent_coef_tensor"] = torch.as_tensor(self.model.ent_coef_tensor).reshape(1).float()
            rb = self.model.replay_buffer
            n = rb.buffer_size if rb.full else rb.pos
            for name in ("observations", "next_observations", "actions"):
                tensors[f"{prefix}replay.{name}"] = torch.as_tensor(getattr(rb, name)[:n, 0].copy())
            meta["replay"] = {"pos": int(rb.pos), "full": bool(rb.full), "size": int(n)}
        if self.normalizer is not None:
            tensors.update(self.normalizer.tensors(f"{prefix}obs_norm."))
        if self._ret_rms is not None:
            tensors.update(self._ret_rms.tensors(f"{prefix}ret_norm."))
        meta["np_random"] = _json_safe(np.random.get_state(legacy=False))
        meta["env_rngs"] = [_json_safe(_env_rng_state(e)) for e in self.envs]
        tensors[f"{prefix}torch_rng"] = torch.get_rng_state().clone()
        return tensors, meta

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor], meta: dict, prefix: str = "gen.") -> None:
        """Inverse of :meth:`state_tensors` (the generator must be built with the same config)."""
        mine, theirs = self.config(), meta["config"]
        for key in ("algo", "length", "obs_shape", "act_low", "act_high", "normalize_obs", "policy_kwargs"):
            if json.dumps(mine.get(key), sort_keys=True) != json.dumps(theirs.get(key), sort_keys=True):
                raise ValueError(f"checkpointed generator has {key}={theirs.get(key)!r}, this one "
                                 f"{mine.get(key)!r}")
        sd = {k[len(prefix) + 7:]: v for k, v in tensors.items() if k.startswith(f"{prefix}policy.")}
        self.policy.load_state_dict(sd)
        opts = {"policy": self.policy.optimizer} if self.algo == "ppo" else \
            {"actor": self.model.actor.optimizer, "critic": self.model.critic.optimizer}
        if self.algo == "sac" and self.model.ent_coef_optimizer is not None:
            with torch.no_grad():
                self.model.log_ent_coef.copy_(tensors[f"{prefix}log_ent_coef"])
            opts["ent_coef"] = self.model.ent_coef_optimizer
        for name, opt in opts.items():
            load_optimizer_tensors(opt, tensors, meta["optimizers"][name], f"{prefix}opt.{name}.")
        if self.algo == "sac":
            self.model.ent_coef_tensor = tensors[f"{prefix}ent_coef_tensor"].reshape(()).clone()
            rb = self.model.replay_buffer
            r = meta["replay"]
            n = r["size"]
            for name in ("observations", "next_observations", "actions"):
                getattr(rb, name)[:n, 0] = tensors[f"{prefix}replay.{name}"].numpy()
            rb.dones[:n] = 0.0
            rb.pos, rb.full = int(r["pos"]), bool(r["full"])
        if self.normalizer is not None:
            self.normalizer.load(tensors, f"{prefix}obs_norm.")
        if self._ret_rms is not None and f"{prefix}ret_norm.mean" in tensors:
            self._ret_rms.load(tensors, f"{prefix}ret_norm.")
        self.env_steps = int(meta["env_steps"])
        self.improvements = int(meta["improvements"])
        self._version = int(meta["version"])
        self.model._n_updates = int(meta.get("n_updates", 0))
        self.model.num_timesteps = self.env_steps
        self._pending = None
        self._norm_pending = []
        self._since_improve = 0
        self._seeded = [bool(x) for x in meta.get("seeded", [True] * self.n_envs)]
        if "np_random" in meta:
            st = meta["np_random"]
            np.random.set_state({"bit_generator": st["bit_generator"], "state": {
                "key": np.asarray(st["state"]["key"], dtype=np.uint32), "pos": int(st["state"]["pos"])},
                "has_gauss": st["has_gauss"], "gauss": st["gauss"]})
        for e, st in zip(self.envs, meta.get("env_rngs", [])):
            _set_env_rng_state(e, st)
        if f"{prefix}torch_rng" in tensors:
            torch.set_rng_state(tensors[f"{prefix}torch_rng"].clone())

    def save(self, path, metadata: Mapping[str, str] | None = None) -> None:
        """The whole generator state (for :meth:`load`) in one safetensors file."""
        from safetensors.torch import save_file

        tensors, meta = self.state_tensors()
        md = {"format": "mce_irl_ros/sb3_generator", "state": json.dumps(meta)}
        md.update({str(k): str(v) for k, v in (metadata or {}).items()})
        save_file(tensors, str(path), metadata=md)

    def load(self, path) -> SB3Generator:
        from safetensors import safe_open
        from safetensors.torch import load_file

        with safe_open(str(path), framework="pt") as fh:
            md = fh.metadata() or {}
        if md.get("format") != "mce_irl_ros/sb3_generator":
            raise ValueError(f"{path}: not an SB3Generator state file")
        self.load_state_tensors(load_file(str(path)), json.loads(md["state"]))
        return self


def _env_rng_state(env) -> dict | None:
    try:
        return env.unwrapped.np_random.bit_generator.state
    except Exception:  # pragma: no cover - envs without np_random
        return None


def _set_env_rng_state(env, st) -> None:
    if st is None:
        return
    try:
        rng = env.unwrapped.np_random
        rng.bit_generator.state = st
        task = getattr(env.unwrapped, "task", None)
        if task is not None:
            task.rng = rng
    except Exception:  # pragma: no cover
        pass


def _policy_kwargs_json(policy) -> dict:
    kw = {}
    net_arch = getattr(policy, "net_arch", None)
    if net_arch is not None:
        kw["net_arch"] = _json_safe(net_arch)
    act = getattr(policy, "activation_fn", None)
    if act is not None:
        kw["activation_fn"] = act.__name__
    if hasattr(policy, "log_std_init"):
        kw["log_std_init"] = float(policy.log_std_init)
    return kw


# ----------------------------------------------------------------- policy files (for the demonstrator)
def save_policy(path, gen: SB3Generator, metadata: Mapping[str, Any] | None = None) -> None:
    """The acting part of a generator (SB3 policy parameters + normaliser + action map) as a
    safetensors file that :func:`load_policy` turns back into an actor (no pickle)."""
    from safetensors.torch import save_file

    tensors = {f"policy.{k}": v.detach().cpu().contiguous().clone() for k, v in gen.policy.state_dict().items()}
    if gen.normalizer is not None:
        tensors.update(gen.normalizer.tensors("obs_norm."))
    cfg = {"algo": gen.algo, "obs_shape": list(gen.obs_shape), "act_low": gen.act_low.tolist(),
           "act_high": gen.act_high.tolist(), "normalize_obs": gen.normalizer is not None,
           "policy_kwargs": _policy_kwargs_json(gen.policy), "env": gen.env_id if isinstance(gen.env_id, str) else "",
           "length": gen.length, "discount": gen.discount, "metadata": _json_safe(dict(metadata or {}))}
    save_file(tensors, str(path), metadata={"format": POLICY_FORMAT, "config": json.dumps(cfg)})


class PolicyActor:
    """An SB3 policy rebuilt from a :func:`save_policy` file: ``act(obs, deterministic)``."""

    def __init__(self, policy, cfg: dict, normalizer: RunningNormalizer | None, seed: int | None = None):
        self.policy, self.cfg, self.normalizer = policy, cfg, normalizer
        self.algo = cfg["algo"]
        low, high = np.asarray(cfg["act_low"]), np.asarray(cfg["act_high"])
        self._centre, self._scale = (high + low) / 2.0, (high - low) / 2.0
        self.obs_shape = tuple(cfg["obs_shape"])
        self.act_dim = len(low)
        self._gen = torch.Generator().manual_seed(0 if seed is None else int(seed))

    def _dist(self, pobs):
        if self.algo == "ppo":
            return self.policy.get_distribution(pobs)
        actor = self.policy.actor
        mean, log_std, _ = actor.get_action_dist_params(pobs)
        return actor.action_dist.proba_distribution(mean, log_std)

    def act(self, obs, deterministic: bool = False) -> np.ndarray:
        x = np.atleast_2d(np.asarray(obs, dtype=np.float64)).reshape((-1,) + self.obs_shape)
        if self.normalizer is not None:
            x = self.normalizer(x)
        with torch.no_grad():
            d = self._dist(torch.as_tensor(x, dtype=torch.float32))
            if deterministic:
                u = d.mode()
            else:  # own generator: reproducible, independent of the global torch RNG
                dist = d.distribution
                g = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=self._gen)
                u = torch.tanh(g)
        return self._centre + self._scale * u.numpy().astype(np.float64)

    def log_prob(self, obs, acts) -> np.ndarray:
        x = np.atleast_2d(np.asarray(obs, dtype=np.float64)).reshape((-1,) + self.obs_shape)
        if self.normalizer is not None:
            x = self.normalizer(x)
        u = np.clip((np.asarray(acts, dtype=np.float64).reshape(len(x), -1) - self._centre) / self._scale,
                    -1 + _ACT_EPS, 1 - _ACT_EPS)
        with torch.no_grad():
            lp = self._dist(torch.as_tensor(x, dtype=torch.float32)).log_prob(torch.as_tensor(u, dtype=torch.float32))
        return lp.double().numpy() - float(np.sum(np.log(self._scale)))


def load_policy(path, seed: int | None = None) -> PolicyActor:
    """Rebuild the actor saved by :func:`save_policy` (SB3 imported here; no pickle)."""
    import gymnasium as gym
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as fh:
        md = fh.metadata() or {}
    if md.get("format") != POLICY_FORMAT:
        raise ValueError(f"{path}: not an mce_irl_ros SB3 policy file (format {md.get('format')!r})")
    cfg = json.loads(md["config"])
    tensors = load_file(str(path))
    _sb3()
    obs_space = gym.spaces.Box(-np.inf, np.inf, shape=tuple(cfg["obs_shape"]), dtype=np.float32)
    unit = gym.spaces.Box(-1.0, 1.0, shape=(len(cfg["act_low"]),), dtype=np.float32)
    pk = dict(cfg.get("policy_kwargs") or {})
    if "activation_fn" in pk:
        pk["activation_fn"] = getattr(torch.nn, pk["activation_fn"])
    lr = lambda _: 0.0  # noqa: E731
    if cfg["algo"] == "ppo":
        policy = _squashed_cls()(obs_space, unit, lr, **pk)
    else:
        from stable_baselines3.sac.policies import SACPolicy
        pk.pop("log_std_init", None)
        policy = SACPolicy(obs_space, unit, lr, **pk)
    policy.load_state_dict({k[7:]: v for k, v in tensors.items() if k.startswith("policy.")})
    policy.set_training_mode(False)
    norm = None
    if cfg.get("normalize_obs"):
        norm = RunningNormalizer(tuple(cfg["obs_shape"]))
        norm.load(tensors, "obs_norm.")
    return PolicyActor(policy, cfg, norm, seed=seed)


# ----------------------------------------------------------------- GCL's p~ for continuous actions
class GaussianBCPolicy(torch.nn.Module):
    """Behavioural cloning ``p~(a|s)``: a tanh-squashed Gaussian MLP fitted by maximum
    likelihood to the demonstrations (GCL's demonstrator density, eq. 60).  ``log_prob``
    is a density in the environment's action space, like :class:`SB3Generator`'s."""

    def __init__(self, obs_dim: int, act_low, act_high, hidden: Sequence[int] = (64, 64),
                 min_log_std: float = -5.0):
        super().__init__()
        self.act_low = torch.as_tensor(np.asarray(act_low, dtype=np.float64))
        self.act_high = torch.as_tensor(np.asarray(act_high, dtype=np.float64))
        k = self.act_low.numel()
        layers, d = [], int(obs_dim)
        for w in hidden:
            layers += [torch.nn.Linear(d, int(w), dtype=torch.float64), torch.nn.Tanh()]
            d = int(w)
        layers.append(torch.nn.Linear(d, 2 * k, dtype=torch.float64))
        self.net = torch.nn.Sequential(*layers)
        self.min_log_std = float(min_log_std)
        self.k = k

    def _log_prob(self, obs: torch.Tensor, acts: torch.Tensor) -> torch.Tensor:
        scale = (self.act_high - self.act_low) / 2
        u = ((acts.double() - (self.act_high + self.act_low) / 2) / scale).clamp(-1 + _ACT_EPS, 1 - _ACT_EPS)
        out = self.net(obs.double())
        mean, log_std = out[:, :self.k], out[:, self.k:].clamp(self.min_log_std, 2.0)
        g = torch.atanh(u)
        lp = torch.distributions.Normal(mean, log_std.exp()).log_prob(g).sum(-1)
        return lp - torch.log(1 - u ** 2 + 1e-6).sum(-1) - torch.log(scale).sum()

    def fit(self, demonstrations: Rollouts, *, epochs: int = 200, lr: float = 3e-3, weight_decay: float = 1e-4,
            seed: int = 0) -> GaussianBCPolicy:
        t = demonstrations.transitions()
        torch.manual_seed(seed)
        opt = torch.optim.Adam(self.parameters(), lr=lr, weight_decay=weight_decay)
        for _ in range(int(epochs)):
            loss = -self._log_prob(t.obs, t.acts).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        self.final_nll = float(loss.detach())
        return self

    def log_prob(self, rollouts: Rollouts) -> torch.Tensor:
        N, L = rollouts.acts.shape[:2]
        t = rollouts.transitions()
        with torch.no_grad():
            return self._log_prob(t.obs, t.acts).reshape(N, L)
