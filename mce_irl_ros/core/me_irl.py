"""Maximum Entropy (ME) IRL (primer sec. 3.3).

Deterministic dynamics (eq. 55): p_theta(tau) = exp(sum_t gamma^t r_theta(s_t, a_t)) / Z_theta
over feasible trajectories — identical to MCE IRL when gamma = 1.

Stochastic dynamics, the naive variant (eq. 56):

    p^_theta(tau) ∝ D(s0) prod_t T(s_{t+1} | s_t, a_t) exp(gamma^t r_theta(s_t, a_t)).

Its partition function obeys an *optimistic* backward recursion (log-space):

    log W_H(s) = 0
    log W_t(s) = logsumexp_a [ gamma^t r(s, a) + log E_{s'~T(.|s,a)} exp(log W_{t+1}(s')) ]

i.e. log E exp V instead of MCE's E V: the model believes it can pay a "log
cost" to pick lucky outcomes (eq. 57), which is why it learns rewards that favour
risky shortcuts (RiskyPath, Figure 1).  Expected features under p^ need the
*tilted* transitions T(s'|s,a) W_{t+1}(s') / E_T[W_{t+1}], computed per non-zero
of T in log space.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.demonstrations import expert_visitation, feature_expectations
from mce_irl_ros.core.irl_result import IRLResult
from mce_irl_ros.core.mce_irl import LinearIRLObjective, optimise_linear
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.occupancy import Occupancy
from mce_irl_ros.core.soft_vi import logsumexp_rows

__all__ = ["me_irl", "me_partition", "MEPartition"]


@dataclass
class MEPartition:
    log_W: np.ndarray            # (H+1, S) log partition of the remaining trajectory
    policy: np.ndarray           # (H, S, A) action marginals of p^ given the state
    occupancy: Occupancy         # visitation under p^ (tilted dynamics)


def _row_of_nnz(P: sp.csr_matrix) -> np.ndarray:
    return np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))


def me_partition(mdp: TabularMDP, reward: np.ndarray) -> MEPartition:
    """Partition function and visitation of the trajectory model of eq. 55/56."""
    if mdp.horizon is None:
        raise ValueError("ME IRL (eq. 55/56) is defined here for finite horizons; set mdp.horizon")
    S, A, H, gamma = mdp.n_states, mdp.n_actions, mdp.horizon, mdp.discount
    r = mdp.expected_reward(reward)
    P = mdp.transition_matrix
    P = P if sp.issparse(P) else sp.csr_matrix(P)
    rows = _row_of_nnz(P)
    logP = np.log(P.data)
    log_W = np.zeros((H + 1, S))
    log_EW = np.empty((H, S * A))
    policy = np.empty((H, S, A))
    for t in range(H - 1, -1, -1):
        lw = log_W[t + 1]
        # log E_{s'} exp lw(s') per (s, a), max-shifted per row over its non-zeros.
        vals = logP + lw[P.indices]
        m = np.full(S * A, -np.inf)
        np.maximum.at(m, rows, vals)
        acc = np.bincount(rows, weights=np.exp(vals - m[rows]), minlength=S * A)
        log_EW[t] = np.log(acc) + m
        q = (gamma ** t) * r + log_EW[t].reshape(S, A)
        log_W[t], policy[t] = logsumexp_rows(q)
    # Forward pass under the tilted dynamics.
    per_time = np.empty((H + 1, S))
    per_time[0] = mdp.initial
    disc_sa = np.zeros((S, A))
    g = 1.0
    for t in range(H):
        sa = per_time[t][:, None] * policy[t]
        disc_sa += g * sa
        tilt = np.exp(logP + log_W[t + 1][P.indices] - log_EW[t][rows])
        Pt = sp.csr_matrix((tilt, P.indices, P.indptr), shape=P.shape)
        per_time[t + 1] = Pt.T @ sa.reshape(-1)
        g *= gamma
    occ = Occupancy(discounted=disc_sa.sum(axis=1), discounted_sa=disc_sa, per_time=per_time)
    return MEPartition(log_W=log_W, policy=policy, occupancy=occ)


class MEIRLObjective(LinearIRLObjective):
    """-log p^_theta(D): the MCE objective with the ME trajectory model as planner."""

    def _solve(self, theta):
        if self._cache_theta is not None and np.array_equal(theta, self._cache_theta):
            return self._cache
        part = me_partition(self.mdp, self.reward(theta))
        occ = part.occupancy
        self.passes += 1
        mu = feature_expectations(occ.discounted, occ.discounted_sa, self.phi, self.state_only)
        ll = float(theta @ self.mu_E - self.initial @ part.log_W[0])
        self._cache_theta = np.array(theta, copy=True)
        self._cache = (ll, mu, part, occ)
        return self._cache

    def hessp(self, theta, v):  # pragma: no cover - not offered
        raise NotImplementedError("ME IRL uses L-BFGS or gradient methods")


def me_irl(
    mdp: TabularMDP,
    features,
    demonstrations,
    *,
    variant: str = "auto",
    method: str = "lbfgs",
    theta0: np.ndarray | None = None,
    lr: float | None = None,
    max_iter: int | None = None,
    gap_tol: float = 1e-6,
    l2: float = 0.0,
    verbose: bool = False,
    callback=None,
) -> IRLResult:
    """Learn a linear reward under the ME IRL trajectory model.

    ``variant="deterministic"`` is eq. 55 and refuses stochastic dynamics;
    ``"naive"`` is eq. 56 (dynamics factors re-introduced); ``"auto"`` picks by
    ``mdp.is_deterministic()``.  Both share one recursion: on deterministic
    dynamics the tilted and true transitions coincide.

    The returned ``policy`` is the action marginal of the ME trajectory model,
    which is NOT realisable under stochastic dynamics; to act on the learned
    reward, re-plan with :func:`soft_value_iteration`.
    """
    t0 = time.perf_counter()
    deterministic = mdp.is_deterministic()
    if variant == "auto":
        variant = "deterministic" if deterministic else "naive"
    if variant not in ("deterministic", "naive"):
        raise ValueError(f"variant must be 'auto', 'deterministic' or 'naive', got {variant!r}")
    if variant == "deterministic" and not deterministic:
        raise ValueError("variant='deterministic' (eq. 55) needs deterministic dynamics; this MDP is "
                         "stochastic — use variant='naive' (eq. 56) or, correctly, mce_irl")
    if method not in ("lbfgs", "gradient", "adam"):
        raise ValueError(f"me_irl supports method 'lbfgs', 'gradient' or 'adam', got {method!r}")
    expert = expert_visitation(mdp, demonstrations)
    objective = MEIRLObjective(mdp, features, expert, l2=l2)
    if max_iter is None:
        max_iter = 200 if method == "lbfgs" else 2000
    if lr is None:
        lr = 0.05 if method == "adam" else 1.0
    theta, hist, converged, iters, msg = optimise_linear(
        objective, method=method, theta0=theta0, lr=lr, max_iter=max_iter, gap_tol=gap_tol,
        verbose=verbose, callback=callback)
    _, _, part, occ = objective.solution(theta)
    return IRLResult(reward=objective.reward(theta), policy=part.policy, theta=theta, history=hist,
                     converged=converged, iterations=iters, message=f"{variant}: {msg}", soft_vi=None,
                     occupancy=occ, wall_time=time.perf_counter() - t0)
