"""Soft value iteration (primer eq. 32) in log space.

Finite horizon H (``mdp.horizon`` an int): time-indexed

    Q_{H-1}(s, a) = r(s, a)                                    (eq. 24)
    Q_t(s, a)     = r(s, a) + gamma * E_{s'~T}[V_{t+1}(s')]    (eq. 32)
    V_t(s)        = log sum_a exp Q_t(s, a)                    (eq. 28)
    pi_t(a | s)   = exp(Q_t(s, a) - V_t(s))

Infinite horizon (``mdp.horizon is None``, gamma < 1): the stationary fixed point
of the same equations, found by successive approximation with a sup-norm
stopping rule and a reported convergence status.

``backup="mellowmax"`` replaces the log-sum-exp by the log-mean-exp of eq. 33,
a non-expansion.  Every log-sum-exp is max-shifted, so rewards of magnitude 1e3
over horizons of 1e3 neither overflow nor lose the policy to round-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .mdp import TabularMDP

__all__ = ["SoftVIResult", "soft_value_iteration", "soft_backup", "logsumexp_rows"]

BACKUPS = ("logsumexp", "mellowmax")


def logsumexp_rows(q: np.ndarray, out_prob: Optional[np.ndarray] = None):
    """Row-wise max-shifted log-sum-exp of a ``(S, A)`` array.

    Returns ``(v, prob)`` with ``v[s] = log sum_a exp q[s, a]`` and
    ``prob[s] = softmax(q[s])``.  ``prob`` is written into ``out_prob`` if given.
    Rows that are entirely ``-inf`` get ``v = -inf`` and a uniform ``prob``.
    """
    m = q.max(axis=1)
    finite = np.isfinite(m)
    if not finite.all():
        m = np.where(finite, m, 0.0)
    prob = np.subtract(q, m[:, None], out=out_prob)
    np.exp(prob, out=prob)
    z = prob.sum(axis=1)
    if not finite.all():
        dead = ~finite
        prob[dead] = 1.0 / q.shape[1]
        z = np.where(dead, 1.0, z)
    prob /= z[:, None]
    v = np.log(z)
    v += m
    if not finite.all():
        v[~finite] = -np.inf
    return v, prob


@dataclass
class SoftVIResult:
    """Output of :func:`soft_value_iteration`.

    Finite horizon: ``V`` (H, S), ``Q`` and ``policy`` (H, S, A).
    Infinite horizon: ``V`` (S,), ``Q`` and ``policy`` (S, A).
    """

    V: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    backup: str
    converged: bool = True
    iterations: int = 0
    residual: float = 0.0

    @property
    def advantage(self) -> np.ndarray:
        """Soft advantage A(s, a) = Q(s, a) - V(s) (= log pi for the log-sum-exp backup)."""
        return self.Q - self.V[..., None]

    @property
    def log_policy(self) -> np.ndarray:
        if self.backup == "logsumexp":
            return self.advantage
        with np.errstate(divide="ignore"):
            return np.log(self.policy)

    @property
    def is_finite_horizon(self) -> bool:
        return self.Q.ndim == 3


def soft_backup(q: np.ndarray, backup: str = "logsumexp", out_prob=None):
    """V(s) from Q(s, .) by log-sum-exp or mellowmax; also the Boltzmann policy."""
    v, prob = logsumexp_rows(q, out_prob)
    if backup == "mellowmax":
        v -= math.log(q.shape[1])
    return v, prob


def soft_value_iteration(
    mdp: TabularMDP,
    reward: np.ndarray,
    backup: str = "logsumexp",
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    init_V: Optional[np.ndarray] = None,
    store_q: bool = True,
) -> SoftVIResult:
    """Soft (Boltzmann-rational) planning for ``reward`` on ``mdp``.

    Parameters
    ----------
    reward: shaped (S,), (S, A) or (S, A, S) (or a sparse (S*A, S) matrix
        aligned with the transitions); reduced to E_{s'}[r(s, a, s')].
    backup: ``"logsumexp"`` (eq. 28/32) or ``"mellowmax"`` (eq. 33).
    tol: infinite horizon only; stop when ``max|V_k+1 - V_k| <= tol``.
    max_iter: infinite horizon only; iteration cap (``converged=False`` if hit).
    init_V: infinite horizon only; warm start.
    store_q: finite horizon only; ``False`` skips keeping Q (H, S, A) to save
        memory (``.Q`` is then ``None`` and ``.advantage`` unavailable).
    """
    if backup not in BACKUPS:
        raise ValueError(f"backup must be one of {BACKUPS}, got {backup!r}")
    r = mdp.expected_reward(reward)
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount
    if mdp.horizon is not None:
        H = mdp.horizon
        V = np.empty((H, S), dtype=mdp.dtype)
        policy = np.empty((H, S, A), dtype=mdp.dtype)
        Q = np.empty((H, S, A), dtype=mdp.dtype) if store_q else None
        q = np.array(r, dtype=mdp.dtype, copy=True)
        for t in range(H - 1, -1, -1):
            if t < H - 1:
                np.multiply(mdp.expect_next(V[t + 1]), gamma, out=q)
                q += r
            if store_q:
                Q[t] = q
            v, _ = soft_backup(q, backup, out_prob=policy[t])
            V[t] = v
        return SoftVIResult(V=V, Q=Q, policy=policy, backup=backup, converged=True, iterations=H)

    # Infinite horizon: successive approximation to the fixed point.
    if gamma >= 1.0:
        raise ValueError("infinite-horizon soft VI needs discount < 1")
    V = np.zeros(S, dtype=mdp.dtype) if init_V is None else np.array(init_V, dtype=mdp.dtype)
    prob = np.empty((S, A), dtype=mdp.dtype)
    q = np.empty((S, A), dtype=mdp.dtype)
    residual = np.inf
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        np.multiply(mdp.expect_next(V), gamma, out=q)
        q += r
        v_new, _ = soft_backup(q, backup, out_prob=prob)
        residual = float(np.max(np.abs(v_new - V)))
        V = v_new
        if residual <= tol:
            converged = True
            break
        if not np.isfinite(residual):
            break
    # Q and policy consistent with the returned V.
    np.multiply(mdp.expect_next(V), gamma, out=q)
    q += r
    v_final, _ = soft_backup(q, backup, out_prob=prob)
    return SoftVIResult(V=v_final, Q=q, policy=prob, backup=backup, converged=converged,
                        iterations=it, residual=residual)
