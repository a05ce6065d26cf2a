"""Policy files: the acting part of an :class:`~mce_irl_ros.learning.sb3.generator.SB3Generator`
(SB3 policy parameters, observation normaliser, action map) in a safetensors file, and the
:class:`PolicyActor` rebuilt from one (what ``demonstrator policy:=sb3`` and the benchmarks' experts
load).  No pickle: weights are tensors, the config is JSON in the metadata (``format``
:data:`POLICY_FORMAT`); writes are atomic (:func:`mce_irl_ros.io.files.atomic_write_bytes`).
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from mce_irl_ros.io.files import atomic_write_bytes
from mce_irl_ros.learning.sb3.support import (
    ACT_EPS,
    RunningNormalizer,
    import_sb3,
    json_safe,
    policy_kwargs_json,
    squashed_policy_cls,
)

if TYPE_CHECKING:
    from mce_irl_ros.learning.sb3.generator import SB3Generator

__all__ = ["POLICY_FORMAT", "save_policy", "load_policy", "PolicyActor"]

POLICY_FORMAT = "mce_irl_ros/sb3_policy"


def save_policy(path, gen: SB3Generator, metadata: Mapping[str, Any] | None = None) -> None:
    """The acting part of a generator (SB3 policy parameters + normaliser + action map) as a
    safetensors file that :func:`load_policy` turns back into an actor (no pickle), written atomically."""
    from safetensors.torch import save

    tensors = {f"policy.{k}": v.detach().cpu().contiguous().clone() for k, v in gen.policy.state_dict().items()}
    if gen.normalizer is not None:
        tensors.update(gen.normalizer.tensors("obs_norm."))
    cfg = {"algo": gen.algo, "obs_shape": list(gen.obs_shape), "act_low": gen.act_low.tolist(),
           "act_high": gen.act_high.tolist(), "normalize_obs": gen.normalizer is not None,
           "policy_kwargs": policy_kwargs_json(gen.policy), "env": gen.env_id if isinstance(gen.env_id, str) else "",
           "length": gen.length, "discount": gen.discount, "metadata": json_safe(dict(metadata or {}))}
    atomic_write_bytes(path, save(tensors, metadata={"format": POLICY_FORMAT, "config": json.dumps(cfg)}))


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
                    -1 + ACT_EPS, 1 - ACT_EPS)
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
    import_sb3()
    obs_space = gym.spaces.Box(-np.inf, np.inf, shape=tuple(cfg["obs_shape"]), dtype=np.float32)
    unit = gym.spaces.Box(-1.0, 1.0, shape=(len(cfg["act_low"]),), dtype=np.float32)
    pk = dict(cfg.get("policy_kwargs") or {})
    if "activation_fn" in pk:
        pk["activation_fn"] = getattr(torch.nn, pk["activation_fn"])
    lr = lambda _: 0.0  # noqa: E731
    if cfg["algo"] == "ppo":
        policy = squashed_policy_cls()(obs_space, unit, lr, **pk)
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

