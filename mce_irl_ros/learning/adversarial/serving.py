"""Serving a saved reward net (the learner's ``reward_net``; no rclpy).

:func:`load_served_net` reads and checks a reward-net file -- a learner's ``net_output`` (or
a snapshot) or ``reward_mean``'s output -- as safetensors (nothing unpickled): a reward net,
state-only, of this task and of this task's observation size.  :func:`serve` turns it into
what the learner publishes: the model (the grid :class:`~mce_irl_ros.io.reward_model_types.RewardModel`
on the point mass, a :class:`~mce_irl_ros.learning.adversarial.net_reward.NetRewardModel` on a gymnasium
task) and the numpy ``reward_test`` every RewardEstimate is computed with.
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass

import numpy as np

from mce_irl_ros.io.reward_model_types import stamped_reward_model_id
from mce_irl_ros.learning.adversarial.net_reward import NetRewardModel, reward_model_from_net
from mce_irl_ros.learning.adversarial.run import reward_test_fn

__all__ = ["ServedNet", "load_served_net", "Served", "serve"]


@dataclass
class ServedNet:
    """A saved reward net to serve without learning (the learner's ``reward_net``)."""

    net: object            # the RewardNet, in eval mode
    algorithm: str         # the file's ``algorithm``; "mean" for reward_mean's output; else "reward"
    metadata: dict         # the file's safetensors metadata (strings)
    path: str

    @functools.cached_property
    def reward_model_id(self) -> str:
        """The file's own id, else ``<algorithm>-<UTC time>-<8 hex of the file's sha256>``
        (the file is hashed only when an id is asked for and it has none)."""
        if self.metadata.get("reward_model_id"):
            return self.metadata["reward_model_id"]
        with open(self.path, "rb") as f:
            return stamped_reward_model_id(self.algorithm, hashlib.file_digest(f, "sha256"))


def load_served_net(path, *, task: str | None = None, obs_dim: int | None = None,
                    states_of: str = "this task's") -> ServedNet:
    """A reward net file to serve for ``task``: a learner's ``net_output`` (or a snapshot), or
    ``reward_mean``'s output (whose members are read here too). Read as safetensors (nothing is
    unpickled). ValueError names the file and what is wrong: missing, not a reward-net file,
    saved for another task (its ``task`` metadata; not checked without ``task``), dependent on
    the action (a reward of states alone is wanted), or not a function of ``obs_dim``-element
    states (a net of another task's observations; not checked without ``obs_dim``; the message
    calls them ``states_of`` states, e.g. "the bags'")."""
    from pathlib import Path

    from safetensors import safe_open

    from mce_irl_ros.core.reward_nets import MeanRewardNet, numpy_reward_test
    from mce_irl_ros.io.reward_nets import load_reward_net

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"reward net {path}: no such file")
    try:
        with safe_open(str(p), framework="pt") as fh:
            meta = dict(fh.metadata() or {})
        net = load_reward_net(p).eval()
    except Exception as exc:   # a foreign or damaged file: say which and why
        raise ValueError(f"reward net {path}: not a saved reward net ({type(exc).__name__}: {exc})") from None
    saved_task = meta.get("task")
    if task is not None and saved_task and saved_task != task:
        raise ValueError(f"reward net {path} was learned for task {saved_task!r} (its metadata), not {task!r}")
    if not getattr(net, "state_only", False):
        raise ValueError(f"reward net {path}: its reward depends on the action; a reward of states "
                         "alone is needed (a served net is evaluated at each transition's state, a "
                         "mean is standardised on the demonstrations' states)")
    if obs_dim is not None:
        try:
            r = np.asarray(numpy_reward_test(net)(np.zeros((2, int(obs_dim)))), dtype=np.float64).reshape(-1)
        except (RuntimeError, ValueError, IndexError) as exc:
            raise ValueError(f"reward net {path}: not a reward of {states_of} {obs_dim}-element states "
                             f"({exc})") from None
        if r.shape != (2,):
            raise ValueError(f"reward net {path}: {r.shape[0]} rewards for 2 states")
    algorithm = meta.get("algorithm") or ("mean" if isinstance(net, MeanRewardNet) else "reward")
    return ServedNet(net, algorithm, meta, str(path))




@dataclass
class Served:
    """A served net put in use: the model to publish and the reward of a state batch."""

    served: ServedNet
    model: object          # RewardModel (the point mass's grid) or NetRewardModel (gym task)
    reward_fn: object      # obs (B, d) -> (B,) numpy
    discretiser: object = None


def serve(path: str, *, task: str, obs_dim: int, horizon: int, discretiser=None) -> Served:
    """Load ``path`` for ``task`` (ValueError naming what is wrong) and make the model the
    learner publishes: with ``discretiser`` (the point mass) the net's ``reward_test`` on the
    grid, else a :class:`NetRewardModel` of the file.  Estimates carry the file's own
    ``reward_model_id`` (:attr:`ServedNet.reward_model_id`)."""
    served = load_served_net(path, task=task, obs_dim=obs_dim)
    meta = {"source": "served", "net_file": path, "file_metadata": served.metadata}
    if discretiser is None:
        model = NetRewardModel(served.algorithm, task, obs_dim, horizon, served.reward_model_id,
                               path, meta)
    else:
        model = reward_model_from_net(served.net, discretiser, algorithm=served.algorithm,
                                      horizon=horizon, task=task, metadata=meta,
                                      reward_model_id=served.reward_model_id)
    return Served(served, model, reward_test_fn(served.net), discretiser)
