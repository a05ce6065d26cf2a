"""stable-baselines3 building blocks of :class:`~mce_irl_ros.learning.sb3.generator.SB3Generator`
and of the policy files (:mod:`mce_irl_ros.learning.sb3.policy`).

* :class:`SquashedActorCriticPolicy`: SB3's ``ActorCriticPolicy`` with SAC's tanh-squashed
  Gaussian, so PPO and SAC act on the same ``[-1, 1]^k`` (mapped affinely onto the env's Box);
* :class:`RelabelReplayBuffer`: SAC's replay buffer whose sampled rewards are recomputed with the
  current reward ``fn`` at every gradient step (the observations normalised at sampling time);
* :class:`RunningNormalizer`: running mean / variance of the policy's observations (SB3 convention);
* the never-stepped env stub SB3 builds its model for, a logger that writes nothing, and the
  JSON views (:func:`json_safe`, :func:`policy_kwargs_json`) checkpoints store.

stable-baselines3 and gymnasium are imported lazily (the class factories import them on first use),
so importing this module stays cheap.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import torch

__all__ = ["ALGOS", "ACT_EPS", "SquashedActorCriticPolicy", "RelabelReplayBuffer", "RunningNormalizer",
           "import_sb3", "squashed_policy_cls", "relabel_buffer_cls", "spaces_stub", "null_logger",
           "json_safe", "policy_kwargs_json"]

ALGOS = ("ppo", "sac")
#: SB3's squashed Gaussian clamps actions this close to +-1 before atanh (float32 eps).
ACT_EPS = float(np.finfo(np.float32).eps)


# ----------------------------------------------------------------- SB3 pieces (lazy)
def import_sb3():
    """Import stable-baselines3 (lazily: a heavy import)."""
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


def squashed_policy_cls():
    """The :class:`SquashedActorCriticPolicy` class itself (built on first use)."""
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
    return relabel_buffer_cls()(*args, **kwargs)


def relabel_buffer_cls():
    """The :class:`RelabelReplayBuffer` class itself (built on first use)."""
    global _RELABEL
    if _RELABEL is None:
        _RELABEL = _replay_buffer_class()
    return _RELABEL


def spaces_stub(observation_space, action_space):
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


def null_logger():
    """An SB3 logger that records values (``name_to_value``) but writes nothing."""
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


# ----------------------------------------------------------------- JSON views for checkpoints
def json_safe(x):
    """``x`` with numpy scalars / arrays as Python numbers / lists, tuples as lists, keys as str."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def policy_kwargs_json(policy) -> dict:
    """The SB3 policy's architecture keywords as JSON (what a policy file needs to rebuild it)."""
    kw = {}
    net_arch = getattr(policy, "net_arch", None)
    if net_arch is not None:
        kw["net_arch"] = json_safe(net_arch)
    act = getattr(policy, "activation_fn", None)
    if act is not None:
        kw["activation_fn"] = act.__name__
    if hasattr(policy, "log_std_init"):
        kw["log_std_init"] = float(policy.log_std_init)
    return kw

