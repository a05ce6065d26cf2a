"""Behavioural cloning ``p~(a|s)`` on continuous actions: GCL's demonstrator density (eq. 60),
a tanh-squashed Gaussian MLP in the same action-space convention as
:class:`~mce_irl_ros.learning.sb3.generator.SB3Generator` (densities in the environment's action
space).  Pure torch; stable-baselines3 is not needed.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from mce_irl_ros.core.generators import Rollouts
from mce_irl_ros.learning.sb3.support import ACT_EPS

__all__ = ["GaussianBCPolicy"]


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
        u = ((acts.double() - (self.act_high + self.act_low) / 2) / scale).clamp(-1 + ACT_EPS, 1 - ACT_EPS)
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
