"""Sampling trajectories from a tabular MDP and their empirical occupancy.

Sampling is vectorised over trajectories: per step one uniform draw per
trajectory picks the action (row-wise cumulative policy) and one picks the
successor by ``searchsorted`` in the CSR transitions' cumulative data (``O(n log
nnz)`` per step, never a dense ``(S, A, S)`` tensor).

Occupancy convention (same as :func:`~mce_irl_ros.core.occupancy.occupancy_measures`):
``D(s, a) = sum_{t<H} gamma^t P(s_t = s, a_t = a)`` and ``D(s) = sum_a D(s, a)``;
``per_time[t, s] = P(s_t = s)`` for ``t = 0..H``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP

__all__ = ["Trajectories", "EmpiricalOccupancy", "sample_trajectories", "empirical_occupancy"]


@dataclass
class Trajectories:
    """``n`` trajectories of ``L`` steps: ``states`` (n, L+1) int64, ``actions`` (n, L) int64.

    ``states[:, t+1]`` is the successor of ``(states[:, t], actions[:, t])``.
    """

    states: np.ndarray
    actions: np.ndarray

    def __post_init__(self):
        self.states = np.asarray(self.states, dtype=np.int64)
        self.actions = np.asarray(self.actions, dtype=np.int64)
        if self.states.ndim != 2 or self.actions.ndim != 2:
            raise ValueError("states must be (n, L+1) and actions (n, L)")
        n, L = self.actions.shape
        if self.states.shape != (n, L + 1):
            raise ValueError(f"states has shape {self.states.shape}, expected ({n}, {L + 1})")

    @property
    def n(self) -> int:
        return int(self.actions.shape[0])

    @property
    def length(self) -> int:
        return int(self.actions.shape[1])

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, idx) -> Trajectories:
        idx = np.atleast_1d(np.arange(self.n)[idx])
        return Trajectories(self.states[idx], self.actions[idx])


@dataclass
class EmpiricalOccupancy:
    """Monte-Carlo estimates with the field names of ``occupancy_measures``' result."""

    discounted_sa: np.ndarray          # (S, A)
    discounted: np.ndarray             # (S,)
    per_time: np.ndarray               # (L+1, S)

    def __iter__(self):
        """Unpacks as ``(discounted_sa, discounted)``."""
        yield self.discounted_sa
        yield self.discounted


class _Sampler:
    """Successor sampling from cumulative CSR data.

    Each row's cumulative probabilities are offset by the row index, so one
    monotone key array serves every row: row ``r``'s keys lie in ``(r, r + 1]``.
    The resolution is that of a double near ``S*A`` (about ``1e-10`` at
    ``S*A = 1e6``); successors rarer than that are under-sampled.
    """

    def __init__(self, mdp: TabularMDP):
        P = mdp.transition_matrix
        P = sp.csr_matrix(P, copy=True) if sp.issparse(P) else sp.csr_matrix(P)
        P.eliminate_zeros()
        self.indptr = P.indptr.astype(np.int64)
        self.indices = P.indices.astype(np.int64)
        counts = np.diff(self.indptr)
        rows = np.repeat(np.arange(P.shape[0], dtype=np.int64), counts)
        csum = np.cumsum(P.data)
        base = np.concatenate([[0.0], csum])[self.indptr[:-1]]
        within = csum - np.repeat(base, counts)
        self.mass = np.concatenate([[0.0], csum])[self.indptr[1:]] - base
        self.key = rows + within

    def sample(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        target = rows + u * self.mass[rows]
        idx = np.searchsorted(self.key, target, side="right")
        idx = np.clip(idx, self.indptr[rows], self.indptr[rows + 1] - 1)
        return self.indices[idx]


def _sample_categorical_rows(cum: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Index of the first entry with ``cum > u * cum[-1]`` per row of ``cum`` (n, K)."""
    k = (cum <= (u * cum[:, -1])[:, None]).sum(axis=1)
    return np.minimum(k, cum.shape[1] - 1)


def sample_trajectories(
    mdp: TabularMDP,
    policy: np.ndarray,
    n: int,
    rng: int | np.random.Generator | None = None,
    *,
    length: int | None = None,
    initial: np.ndarray | None = None,
) -> Trajectories:
    """Sample ``n`` trajectories of ``policy`` in ``mdp``.

    Finite horizon: ``policy`` is time-indexed ``(H, S, A)`` or stationary
    ``(S, A)``; ``length`` defaults to (and may not exceed) ``H``.  Infinite
    horizon: ``policy`` is ``(S, A)`` and ``length`` is required.
    ``initial`` overrides ``mdp.initial``.
    """
    gen = np.random.default_rng(rng)
    S, A = mdp.n_states, mdp.n_actions
    pi = np.asarray(policy, dtype=np.float64)
    if mdp.horizon is not None:
        H = mdp.horizon
        L = H if length is None else int(length)
        if L > H:
            raise ValueError(f"length {L} exceeds the horizon {H}")
    else:
        if length is None:
            raise ValueError("an infinite-horizon MDP needs an explicit trajectory length")
        L = int(length)
    if L < 0:
        raise ValueError(f"length must be non-negative, got {L}")
    if pi.shape == (S, A):
        time_indexed = False
    elif mdp.horizon is not None and pi.ndim == 3 and pi.shape[1:] == (S, A) and pi.shape[0] >= L:
        time_indexed = True
    else:
        raise ValueError(f"policy has shape {pi.shape}; expected ({S}, {A})"
                         + (f" or ({mdp.horizon}, {S}, {A})" if mdp.horizon is not None else ""))
    if (pi < 0).any() or not np.isfinite(pi).all():
        raise ValueError("policy has negative or non-finite entries")
    cum_pi = np.cumsum(pi, axis=-1)

    d0 = mdp.initial if initial is None else np.asarray(initial, dtype=np.float64)
    cum0 = np.cumsum(d0)
    states = np.empty((n, L + 1), dtype=np.int64)
    actions = np.empty((n, L), dtype=np.int64)
    s = np.searchsorted(cum0, gen.random(n) * cum0[-1], side="right")
    s = np.minimum(s, S - 1)
    states[:, 0] = s
    sampler = _Sampler(mdp)
    for t in range(L):
        cp = cum_pi[t] if time_indexed else cum_pi
        a = _sample_categorical_rows(cp[s], gen.random(n))
        actions[:, t] = a
        s = sampler.sample(s * A + a, gen.random(n))
        states[:, t + 1] = s
    return Trajectories(states, actions)


def empirical_occupancy(trajs: Trajectories, mdp: TabularMDP,
                        discount: float | None = None) -> EmpiricalOccupancy:
    """Discounted visitation of sampled trajectories (averaged over trajectories).

    ``discounted_sa[s, a] = mean_i sum_{t<L} gamma^t 1[s_t = s, a_t = a]``,
    ``discounted = discounted_sa.sum(1)`` and ``per_time[t, s]`` the fraction of
    trajectories in ``s`` at time ``t`` (``t = 0..L``).  ``discount`` defaults to
    ``mdp.discount``.
    """
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount if discount is None else float(discount)
    n, L = trajs.actions.shape
    w = np.broadcast_to(gamma ** np.arange(L), (n, L))
    idx = (trajs.states[:, :L] * A + trajs.actions).reshape(-1)
    D = np.bincount(idx, weights=w.reshape(-1), minlength=S * A).reshape(S, A) / max(n, 1)
    t_idx = (np.arange(L + 1)[None, :] * S + trajs.states).reshape(-1)
    per_time = np.bincount(t_idx, minlength=(L + 1) * S).reshape(L + 1, S) / max(n, 1)
    return EmpiricalOccupancy(D, D.sum(axis=1), per_time)
