"""Occupancy measures (state and state-action visitation) of a policy.

Finite horizon H, time-indexed policy pi_t (H, S, A):

    d_0 = D,   d_{t+1}(s') = sum_{s,a} d_t(s) pi_t(a|s) T(s'|s,a)

``per_time`` is the (H+1, S) array of state distributions d_0 .. d_H (rows sum
to one); ``discounted`` is sum_{t<H} gamma^t d_t (the rho of eq. 16 summed over
t) and ``discounted_sa`` is sum_{t<H} gamma^t d_t(s) pi_t(a|s).  Feature
expectations E[sum_t gamma^t phi(S_t, A_t)] are ``discounted_sa`` contracted
with phi.

Infinite horizon (gamma < 1), stationary pi: the discounted stationary
occupancy D = sum_t gamma^t d_t solves (I - gamma P_pi^T) D = d_0; its total
mass is 1 / (1 - gamma).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.kernels import check_memory, csr_kernel, resolve_engine
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.soft_vi import LazyTable, _transition_ops

__all__ = ["Occupancy", "occupancy_measures", "policy_transition_matrix"]


@dataclass
class Occupancy:
    discounted: np.ndarray          # (S,)
    discounted_sa: np.ndarray       # (S, A)
    per_time: np.ndarray | None = None     # (H+1, S) finite horizon only
    per_time_sa: np.ndarray | None = None  # (H, S, A) when requested

    @property
    def total_mass(self) -> float:
        return float(self.discounted.sum())


def policy_transition_matrix(mdp: TabularMDP, policy: np.ndarray):
    """P_pi(s'|s) = sum_a pi(a|s) T(s'|s,a) for a stationary policy, (S, S)."""
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.transition_matrix
    w = policy.reshape(-1)
    if sp.issparse(P):
        agg = sp.csr_matrix((np.ones(S * A), (np.repeat(np.arange(S), A), np.arange(S * A))),
                            shape=(S, S * A))
        return (agg @ sp.diags(w) @ P).tocsr()
    return np.einsum("sa,sak->sk", policy, P.reshape(S, A, S))


def occupancy_measures(
    mdp: TabularMDP,
    policy,
    initial: np.ndarray | None = None,
    *,
    per_time_sa: bool = False,
    tol: float = 1e-12,
    engine: str | None = None,
    threads: int | None = None,
) -> Occupancy:
    """Visitation frequencies of ``policy`` on ``mdp``.

    ``policy`` is (H, S, A) for a finite horizon (a stationary (S, A) policy is
    broadcast over time) and (S, A) for an infinite horizon.  ``initial``
    overrides the MDP's initial distribution.  A lazy policy
    (:class:`~mce_irl_ros.core.soft_vi.LazyTable`, ``soft_value_iteration(...,
    store="lazy")``) is evaluated one time step at a time; with the numba engine
    the policy is recomputed inside the fused forward kernel (one pass over T per
    step, no (S, A) policy slice in memory).  ``engine`` / ``threads``: see
    :mod:`mce_irl_ros.core.kernels`.
    """
    S, A = mdp.n_states, mdp.n_actions
    d0 = mdp.initial if initial is None else np.asarray(initial, dtype=mdp.dtype)
    if d0.shape != (S,):
        raise ValueError(f"initial distribution has shape {d0.shape}, expected ({S},)")
    gamma = mdp.discount
    lazy = isinstance(policy, LazyTable)
    if not lazy:
        policy = np.asarray(policy)
    if mdp.horizon is not None:
        H = mdp.horizon
        if not lazy and policy.shape == (S, A):
            policy = np.broadcast_to(policy, (H, S, A))
        if policy.shape != (H, S, A):
            raise ValueError(f"policy has shape {policy.shape}, expected ({H}, {S}, {A}) or ({S}, {A})")
        item = mdp.dtype.itemsize
        check_memory(((H + 1) * S + 3 * S * A + (H * S * A if per_time_sa else 0)) * item,
                     f"occupancy measures (S={S}, A={A}, H={H})")
        eng = resolve_engine(engine, mdp, float(mdp.nnz) * H, lazy=lazy)
        per_time = np.empty((H + 1, S), dtype=mdp.dtype)
        per_time[0] = d0
        disc_sa = np.zeros((S, A), dtype=mdp.dtype)
        pts = np.empty((H, S, A), dtype=mdp.dtype) if per_time_sa else None
        if eng == "numba" and not per_time_sa:
            _forward_numba(mdp, policy, per_time, disc_sa, threads)
            return Occupancy(discounted=disc_sa.sum(axis=1), discounted_sa=disc_sa, per_time=per_time)
        ops = _transition_ops(mdp)
        sa_buf = None if per_time_sa else np.empty((S, A), dtype=mdp.dtype)
        pol_buf = np.empty((S, A), dtype=mdp.dtype) if lazy else None
        tmp = None
        g = 1.0
        for t in range(H):
            sa = pts[t] if pts is not None else sa_buf
            pol_t = policy.forward_policy(t, pol_buf) if lazy else policy[t]
            np.multiply(pol_t, per_time[t][:, None], out=sa)
            if g == 1.0:
                disc_sa += sa
            else:
                if tmp is None:
                    tmp = np.empty((S, A), dtype=mdp.dtype)
                np.multiply(sa, g, out=tmp)
                disc_sa += tmp
            ops.push_into(sa, per_time[t + 1])
            g *= gamma
        return Occupancy(discounted=disc_sa.sum(axis=1), discounted_sa=disc_sa,
                         per_time=per_time, per_time_sa=pts)

    if lazy:
        policy = np.asarray(policy)
    if policy.shape != (S, A):
        raise ValueError(f"an infinite-horizon policy must be stationary with shape ({S}, {A}), got {policy.shape}")
    P_pi = policy_transition_matrix(mdp, policy)
    if sp.issparse(P_pi):
        import scipy.sparse.linalg as spla  # (lazily: importing the core stays light)

        M = (sp.identity(S, format="csc") - gamma * P_pi.T.tocsc()).tocsc()
        if S <= 20_000:
            D = spla.spsolve(M, d0)
        else:
            D, info = spla.bicgstab(M, d0, x0=d0 / (1 - gamma), rtol=tol)
            if info != 0:
                raise RuntimeError(f"stationary occupancy solve did not converge (bicgstab info={info})")
    else:
        D = np.linalg.solve(np.eye(S) - gamma * P_pi.T, d0)
    D = np.maximum(np.asarray(D).reshape(-1), 0.0)
    return Occupancy(discounted=D, discounted_sa=D[:, None] * policy)


def _forward_numba(mdp, policy, per_time, disc_sa, threads):
    """The finite-horizon forward recursion with the compiled kernel (see core.kernels)."""
    kern = csr_kernel(mdp)
    H = per_time.shape[0] - 1
    gamma = mdp.discount
    ours = isinstance(policy, LazyTable) and policy._mdp is mdp
    table = policy.table if ours else None
    fused = ours and table is None and policy.kind == "policy" and policy._full is None
    if fused:
        V, r = policy._V, np.ascontiguousarray(policy._r, dtype=mdp.dtype)
        c = np.log(mdp.n_actions) if policy._backup == "mellowmax" else 0.0
    else:
        pol_buf = np.empty((mdp.n_states, mdp.n_actions), dtype=mdp.dtype)
    g = 1.0
    for t in range(H):
        if table is not None:             # the stored pi_t: the step only scatters
            kern.forward_step(table[t], gamma, None, None, 0.0, per_time[t], per_time[t + 1], disc_sa, g,
                              pol=table[t], threads=threads, norm_pol=table.dtype != mdp.dtype)
        elif fused:
            kern.forward_step(r, gamma, V[t + 1] if t + 1 < H else None, V[t], c, per_time[t],
                              per_time[t + 1], disc_sa, g, threads=threads)
        else:
            pol_t = policy.at(t, out=pol_buf) if isinstance(policy, LazyTable) else policy[t]
            pol_t = np.ascontiguousarray(pol_t, dtype=mdp.dtype)
            # r is only read for its shape when the policy is given: pass pol_t.
            kern.forward_step(pol_t, gamma, None, None, 0.0, per_time[t], per_time[t + 1], disc_sa, g,
                              pol=pol_t, threads=threads)
        g *= gamma
