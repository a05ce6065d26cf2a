"""A learned reward net as the model the learner publishes (no rclpy).

:func:`grid_reward` / :func:`reward_model_from_net`: the learned ``reward_test`` (AIRL's
``g``) on the point-mass position grid as a :class:`~mce_irl_ros.io.reward_model_types.RewardModel`
(what the learner publishes and the executor plans with); a gymnasium task has no grid, and
its reward is the net itself, described by a :class:`NetRewardModel`; :func:`learned_model`
picks one of the two.  :func:`grid_correlation` (evaluation only) compares a grid reward with
the true one.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.io.reward_model_types import RewardModel, stamped_reward_model_id
from mce_irl_ros.learning import registry

__all__ = ["grid_reward", "reward_model_from_net", "NetRewardModel", "learned_model",
           "grid_correlation", "model_label"]


def model_label(algorithm: str) -> str:
    """The label a model learned by ``algorithm`` carries (the registry's; a served net's own
    label, e.g. 'mean', as it is)."""
    a = registry.lookup(algorithm)
    return a.label if a is not None else algorithm


def _plain(metadata: dict | None) -> dict:
    return json.loads(json_dumps(metadata or {}, lenient=True))


def grid_reward(net, discretiser, obs_dim: int = 4, fill: float = 0.0) -> np.ndarray:
    """``reward_test`` at every cell centre ``[x, y, fill, ...]`` (a state-only reward; the
    point mass's velocity set to ``fill`` = 0 unless given), ``(S,)``."""
    import torch

    c = discretiser.centres()
    x = np.concatenate([c, np.full((c.shape[0], obs_dim - 2), float(fill))], axis=1)
    with torch.no_grad():
        return net.reward_test(torch.as_tensor(x, dtype=torch.float64)).detach().cpu().numpy().astype(np.float64)


def reward_model_from_net(net, discretiser, *, algorithm: str, horizon: int, task: str,
                          num_actions: int = 9, metadata: dict | None = None,
                          reward_model_id: str = ""):
    """The learned reward on the grid as a :class:`~mce_irl_ros.io.reward_model_types.RewardModel` (state
    reward, the task's objective: horizon ``H``, discount 1). ``algorithm``: one of
    the registry's (:mod:`mce_irl_ros.learning.registry`), or the label of a served net (:func:`load_served_net`);
    ``reward_model_id``: '' = a new one from the grid reward (a served net keeps its own)."""
    r = grid_reward(net, discretiser)
    return RewardModel(reward=r, grid_low=discretiser.low, grid_high=discretiser.high,
                       grid_bins=discretiser.bins, num_actions=num_actions, discount=1.0,
                       horizon=int(horizon), task=task, algorithm=model_label(algorithm),
                       metadata=_plain(metadata),
                       reward_model_id=reward_model_id)




@dataclass
class NetRewardModel:
    """A learned reward that is a net on the full observation (a gymnasium task: no grid).

    ``reward_test(obs)`` of the net saved in ``net_file`` (AIRL's ``g``; GCL / GAN-GCL's
    ``r_theta``) is the reward; ``reward_model_id`` is ``<algorithm>-<UTC time>-<8 hex of a
    hash of the net's parameters>`` and goes on every RewardEstimate made with it."""

    algorithm: str
    task: str
    obs_dim: int
    horizon: int
    reward_model_id: str = ""
    net_file: str = ""
    metadata: dict = field(default_factory=dict)

    @classmethod
    def from_net(cls, net, *, algorithm: str, task: str, obs_dim: int, horizon: int,
                 net_file: str = "", metadata: dict | None = None) -> NetRewardModel:
        label = registry.get(algorithm, registry.ADVERSARIAL).label
        h = hashlib.sha256()
        for name, p in sorted(net.state_dict().items()):
            h.update(name.encode())
            h.update(np.ascontiguousarray(p.detach().cpu().numpy()).tobytes())
        return cls(label, task, int(obs_dim), int(horizon), stamped_reward_model_id(label, h),
                   net_file, _plain(metadata))



def grid_correlation(reward: np.ndarray, true_reward: np.ndarray, mask: np.ndarray) -> float:
    """Pearson correlation of a grid reward with the true one on the cells in ``mask``
    (evaluation only)."""
    m = np.asarray(mask, dtype=bool)
    a, b = np.asarray(reward, dtype=np.float64)[m], np.asarray(true_reward, dtype=np.float64)[m]
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])




def learned_model(net, discretiser, *, algorithm: str, task: str, obs_dim: int, horizon: int,
                   net_file: str, metadata: dict):
    """The published model of a learned ``net``: the grid RewardModel (``discretiser`` given: the
    point mass) or a :class:`NetRewardModel` (a gymnasium task)."""
    if discretiser is not None:
        return reward_model_from_net(net, discretiser, algorithm=algorithm, horizon=horizon,
                                     task=task, metadata=metadata)
    return NetRewardModel.from_net(net, algorithm=algorithm, task=task, obs_dim=obs_dim,
                                   horizon=horizon, net_file=net_file, metadata=metadata)


