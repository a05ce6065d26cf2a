"""MCE IRL with a non-linear (torch) reward: the likelihood gradient of eq. 48.

    grad_theta L = E_D[sum_t gamma^t grad r_theta] - E_pi_theta[sum_t gamma^t grad r_theta]
                 = sum_{s,a} (D_E(s,a) - D_pi(s,a)) grad r_theta(s,a)

so the surrogate loss ``sum (D_pi - D_E) * r_theta`` (D_pi detached) has exactly
this gradient (negated); soft VI and the occupancy pass run in numpy float64.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from mce_irl_ros.core.demonstrations import ExpertVisitation
from mce_irl_ros.core.irl_result import IRLResult, new_history
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.soft_vi import soft_value_iteration

log = logging.getLogger(__name__)


def train_reward_net(mdp: TabularMDP, inputs, expert: ExpertVisitation, net, *, lr=1e-2, max_iter=500,
                     gap_tol=1e-6, backup="logsumexp", verbose=False, callback=None, seed=0, t0=None,
                     weight_decay=0.0):
    import torch

    torch.manual_seed(seed)
    t0 = time.perf_counter() if t0 is None else t0
    S, A = mdp.n_states, mdp.n_actions
    x = inputs if isinstance(inputs, torch.Tensor) else torch.as_tensor(np.asarray(inputs), dtype=torch.float64)
    net = net.to(dtype=x.dtype)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    hist = new_history()
    converged = False
    it = 0
    res = occ = None

    def forward():
        r = net(x)
        r = r.reshape(r.shape[0], -1).squeeze(-1) if r.ndim > 1 and r.shape[-1] == 1 else r
        if r.shape not in ((S,), (S, A)):
            raise ValueError(f"reward_net must output (S,)=({S},) or (S, A)=({S}, {A}) rewards, got {tuple(r.shape)}")
        return r

    for it in range(1, max_iter + 1):
        r = forward()
        r_np = r.detach().cpu().numpy().astype(np.float64)
        res = soft_value_iteration(mdp, r_np, backup=backup)
        occ = occupancy_measures(mdp, res.policy)
        if r.ndim == 1:
            d_pi, d_E = occ.discounted, expert.s
        else:
            if expert.sa is None:
                raise ValueError("a state-action reward net needs demonstrations with actions")
            d_pi, d_E = occ.discounted_sa, expert.sa
        diff = torch.as_tensor(d_pi - d_E, dtype=r.dtype)
        loss = (diff * r).sum()
        opt.zero_grad()
        loss.backward()
        gnorm = float(torch.sqrt(sum((p.grad ** 2).sum() for p in net.parameters() if p.grad is not None)))
        V0 = res.V[0] if res.V.ndim == 2 else res.V
        ll = float((d_E * r_np).sum() - mdp.initial @ V0)
        gap = float(np.abs(d_pi - d_E).sum())
        hist["log_likelihood"].append(ll)
        hist["feature_gap"].append(gap)
        hist["grad_norm"].append(gnorm)
        hist["planning_passes"].append(it)
        if verbose and (it % 25 == 0 or it == 1):
            log.info("iter %4d  log-lik %.6g  occupancy L1 gap %.3e  |grad| %.3e  %.1fs",
                     it, ll, gap, gnorm, time.perf_counter() - t0)
        if callback is not None:
            callback(it, net, hist)
        if gap <= gap_tol:
            converged = True
            break
        opt.step()

    with torch.no_grad():
        r_final = forward().cpu().numpy().astype(np.float64)
    res = soft_value_iteration(mdp, r_final, backup=backup)
    occ = occupancy_measures(mdp, res.policy)
    return IRLResult(reward=r_final, policy=res.policy, theta=None, history=hist, converged=converged,
                     iterations=it, message="occupancy gap below tolerance" if converged else
                     f"stopped after max_iter={max_iter}", soft_vi=res, occupancy=occ, reward_net=net,
                     wall_time=time.perf_counter() - t0)
