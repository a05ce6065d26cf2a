"""numba kernels of one soft-VI backward step and one occupancy forward step over CSR.

Imported only through :mod:`mce_irl_ros.core.kernels` (which imports it lazily, so the
core works without numba).  Both kernels work on the ``(S*A, S)`` CSR arrays
``indptr, indices, data`` of T (row ``s*A + a`` is ``T(.|s, a)``) and on the reward
``r`` (S, A).  States are split into ``nchunks`` contiguous blocks processed in
parallel (``prange``); within a block every state is done in order, so the backward
step is bit-identical for any number of threads.  Sums over successors and the
log-sum-exp accumulate in float64 registers whatever the storage dtype.

Backward step (t < H-1: ``has_next``; t = H-1: ``Q_t = r``):

    Q_t(s, a) = r(s, a) + gamma * sum_k T_k V_{t+1}(j_k)
    V_t(s)    = m + log sum_a exp(Q_t(s, a) - m) - c        (m = max_a Q_t, c = log A for mellowmax)

Forward step, fused with the policy: the same row of T is read once from memory and
used twice from cache, first to recompute Q_t(s, a) (so pi_t(a|s) =
exp(Q_t(s, a) - V_t(s) - c) needs no (H, S, A) table), then to scatter
``x = d_t(s) pi_t(a|s)`` into d_{t+1}.  With several chunks each chunk scatters into
its own row of ``acc`` (nchunks, S) and the rows are summed in chunk order.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

_OPTS = dict(cache=True, nogil=True, parallel=True, fastmath=False, error_model="numpy")


@nb.njit(**_OPTS)
def backward_step(indptr, indices, data, r, gamma, Vn, has_next, c, Vout,
                  Qout, Pout, write_q, write_p, nchunks):
    S, A = r.shape
    step = (S + nchunks - 1) // nchunks
    for ch in prange(nchunks):
        lo = ch * step
        hi = min(S, lo + step)
        q = np.empty(A, dtype=np.float64)
        for s in range(lo, hi):
            m = -np.inf
            for a in range(A):
                row = s * A + a
                acc = 0.0
                if has_next:
                    for k in range(np.int64(indptr[row]), np.int64(indptr[row + 1])):
                        acc += data[k] * Vn[np.uint64(indices[k])]
                qa = r[s, a] + gamma * acc
                q[a] = qa
                if qa > m:
                    m = qa
            z = 0.0
            for a in range(A):
                z += math.exp(q[a] - m)
            lse = m + math.log(z)
            Vout[s] = lse - c
            if write_q:
                for a in range(A):
                    Qout[s, a] = q[a]
            if write_p:
                for a in range(A):
                    Pout[s, a] = math.exp(q[a] - lse)


@nb.njit(**_OPTS)
def forward_step(indptr, indices, data, r, gamma, Vn, has_next, Vt, c, pol, use_pol,
                 d_t, d_next, disc_sa, g, acc, nchunks):
    """d_next = push-forward of d_t under pi_t; disc_sa += g * d_t pi_t."""
    S, A = r.shape
    step = (S + nchunks - 1) // nchunks
    if nchunks == 1:
        for s in range(S):
            d_next[s] = 0.0
    else:
        for ch in prange(nchunks):
            for s in range(S):
                acc[ch, s] = 0.0
    for ch in prange(nchunks):
        lo = ch * step
        hi = min(S, lo + step)
        for s in range(lo, hi):
            ds = d_t[s]
            if ds == 0.0:
                continue
            vt = Vt[s] + c
            for a in range(A):
                row = s * A + a
                k0 = np.int64(indptr[row])
                k1 = np.int64(indptr[row + 1])
                if use_pol:
                    p = pol[s, a]
                else:
                    e = 0.0
                    if has_next:
                        for k in range(k0, k1):
                            e += data[k] * Vn[np.uint64(indices[k])]
                    p = math.exp(r[s, a] + gamma * e - vt)
                x = ds * p
                disc_sa[s, a] += g * x
                if nchunks == 1:
                    for k in range(k0, k1):
                        d_next[np.uint64(indices[k])] += x * data[k]
                else:
                    for k in range(k0, k1):
                        acc[ch, np.uint64(indices[k])] += x * data[k]
    if nchunks > 1:
        for ch in prange(nchunks):
            lo = ch * step
            hi = min(S, lo + step)
            for s in range(lo, hi):
                tot = 0.0
                for j in range(nchunks):
                    tot += acc[j, s]
                d_next[s] = tot


@nb.njit(**_OPTS)
def max_abs_diff(x, y, nchunks):
    n = x.shape[0]
    step = (n + nchunks - 1) // nchunks
    out = np.zeros(nchunks)
    for ch in prange(nchunks):
        lo = ch * step
        hi = min(n, lo + step)
        m = 0.0
        for i in range(lo, hi):
            d = abs(x[i] - y[i])
            if d > m or d != d:
                m = d
        out[ch] = m
    res = 0.0
    for ch in range(nchunks):
        if out[ch] > res or out[ch] != out[ch]:
            res = out[ch]
    return res
