"""numba kernels of one soft-VI backward step and one occupancy forward step over CSR.

Imported only through :mod:`mce_irl_ros.core.kernels` (which imports it lazily, so the
core works without numba).  Both kernels work on the ``(S*A, S)`` CSR arrays
``indptr, indices, data`` of T (row ``s*A + a`` is ``T(.|s, a)``) and on the reward
``r`` (S, A).  States are split into ``nchunks`` contiguous blocks: ``*_chunk`` does one
block serially (called directly for one thread, without the thread pool), ``*_par`` runs
the blocks with ``prange``.  Within a block every state is done in order, so the backward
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

_SERIAL = dict(cache=True, nogil=True, fastmath=False, error_model="numpy", boundscheck=False)
_PARALLEL = dict(_SERIAL, parallel=True)


@nb.njit(**_SERIAL)
def backward_chunk(lo, hi, indptr, indices, data, r, gamma, Vn, has_next, c, Vout,
                   Qout, Pout, write_q, write_p):
    """States ``lo:hi`` of one backward step (called directly for one thread)."""
    A = r.shape[1]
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


@nb.njit(**_PARALLEL)
def backward_par(indptr, indices, data, r, gamma, Vn, has_next, c, Vout,
                 Qout, Pout, write_q, write_p, nchunks):
    S = r.shape[0]
    step = (S + nchunks - 1) // nchunks
    for ch in prange(nchunks):
        lo = ch * step
        backward_chunk(lo, min(S, lo + step), indptr, indices, data, r, gamma, Vn, has_next, c,
                       Vout, Qout, Pout, write_q, write_p)


@nb.njit(**_SERIAL)
def forward_chunk(lo, hi, indptr, indices, data, r, gamma, Vn, has_next, Vt, c, pol, use_pol,
                  d_t, dst, disc_sa, g):
    """States ``lo:hi`` of one forward step, scattered into ``dst`` (S,) (accumulated)."""
    A = r.shape[1]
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
            for k in range(k0, k1):
                dst[np.uint64(indices[k])] += x * data[k]


@nb.njit(**_PARALLEL)
def forward_par(indptr, indices, data, r, gamma, Vn, has_next, Vt, c, pol, use_pol,
                d_t, d_next, disc_sa, g, acc, nchunks):
    """Chunk ``ch`` scatters into ``acc[ch]`` (all zero on entry, left zero on exit)."""
    S = r.shape[0]
    step = (S + nchunks - 1) // nchunks
    for ch in prange(nchunks):
        lo = ch * step
        forward_chunk(lo, min(S, lo + step), indptr, indices, data, r, gamma, Vn, has_next, Vt, c,
                      pol, use_pol, d_t, acc[ch], disc_sa, g)
    for ch in prange(nchunks):
        lo = ch * step
        hi = min(S, lo + step)
        for s in range(lo, hi):
            tot = 0.0
            for j in range(nchunks):
                tot += acc[j, s]
                acc[j, s] = 0.0
            d_next[s] = tot


@nb.njit(**_SERIAL)
def max_abs_diff(x, y):
    m = 0.0
    for i in range(x.shape[0]):
        d = abs(x[i] - y[i])
        if d > m or d != d:
            m = d
    return m
