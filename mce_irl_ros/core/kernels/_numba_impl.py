"""numba kernels of one soft-VI backward step and one occupancy forward step over CSR.

Imported only through :mod:`mce_irl_ros.core.kernels` (which imports it lazily, so the
core works without numba).  Both kernels work on the ``(S*A, S)`` CSR arrays
``indptr, indices, data`` of T (row ``s*A + a`` is ``T(.|s, a)``) and on the reward
``r`` (S, A).  States are split into ``nchunks`` contiguous blocks: ``*_chunk`` does one
block serially (called directly for one thread, without the thread pool), ``*_par`` runs
the blocks with ``prange``.  Chunk boundaries are multiples of :data:`BS` states and each
chunk works in blocks of ``BS`` states aligned to state 0, so every state is computed by
the same instructions for any number of threads (the backward step is bit-identical).
Sums over successors and the log-sum-exp accumulate in float64 registers whatever the
storage dtype.

Backward step (t < H-1: ``has_next``; t = H-1: ``Q_t = r``):

    Q_t(s, a) = r(s, a) + gamma * sum_k T_k V_{t+1}(j_k)
    V_t(s)    = m + log sum_a exp(Q_t(s, a) - m) - c        (m = max_a Q_t, c = log A for mellowmax)

Forward step (the policy recomputed from V when no (H, S, A) table is stored): phase 1 gathers
``V_{t+1}`` through T for the chunk's rows and writes ``x = d_t(s) pi_t(a|s)``, with
``pi_t(a|s) = exp(Q_t(s, a) - V_t(s) - c)``, into a ``(S*A,)`` buffer; phase 2 scatters
``x`` through the same rows into d_{t+1}.  Measured (docs/archive/benchmarks-log-2026.md,
"Core at scale (issue #34): the rounds of 2026-12-24"):
gathering and scattering in the same loop keeps two random-access (S,) vectors in cache
at once (V_{t+1} and d_{t+1}: 1.6 MB at S = 100k against a 1 MiB L2, 16 MB at 1M against
a 16 MiB L3), which cost more than reading the chunk's rows of T a second time.  With a
stored policy table (``use_pol``: the ``(S, A)`` slice ``pi_t``, float32 or float64, written
by the backward step) phase 1 only multiplies, so the step makes one random-access sweep
(the scatter) instead of two.

``exp`` is :func:`_exp` below, a Cody-Waite range reduction + degree-13 polynomial +
exponent-bit scaling (max relative error 2.2e-16 against libm), written so that LLVM
vectorises the loops over a block's ``BS * A`` exponents (AVX2 here; the PyPI llvmlite
has no SVML, so ``math.exp`` is a scalar libm call per element).  Arguments below -708
give 0 (libm: a subnormal below 3.3e-308).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import prange, types
from numba.extending import intrinsic

# contract: let LLVM fuse a*b+c into FMA (more accurate, not reassociating sums).
_SERIAL = dict(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy", boundscheck=False)
_PARALLEL = dict(_SERIAL, parallel=True)

#: states per block: the block's Q / exponent buffers (BS * A float64) stay in L1
BS = 32
_U1 = np.uint64(1)

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_ROUND = 6755399441055744.0          # 1.5 * 2**52: x + _ROUND rounds x to an integer in the low bits
_EXP_BIAS = 0x3FF0000000000000       # 1023 << 52


@intrinsic
def _f64_bits(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


@intrinsic
def _bits_f64(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


@nb.njit(inline="always", **_SERIAL)
def _exp(x):
    """exp(x) for float64 x, 0 below -708; branch-free so that loops of it vectorise."""
    xc = min(max(x, -708.0), 709.0)
    t = xc * _LOG2E + _ROUND
    n = t - _ROUND                                   # nearest integer to x / ln 2
    f = (xc - n * _LN2_HI) - n * _LN2_LO            # |f| <= ln2 / 2
    p = 1.0 / 6227020800.0
    p = p * f + 1.0 / 479001600.0
    p = p * f + 1.0 / 39916800.0
    p = p * f + 1.0 / 3628800.0
    p = p * f + 1.0 / 362880.0
    p = p * f + 1.0 / 40320.0
    p = p * f + 1.0 / 5040.0
    p = p * f + 1.0 / 720.0
    p = p * f + 1.0 / 120.0
    p = p * f + 1.0 / 24.0
    p = p * f + 1.0 / 6.0
    p = p * f + 0.5
    p = p * f + 1.0
    p = p * f + 1.0
    scale = _bits_f64((_f64_bits(t) << 52) + _EXP_BIAS)   # 2**n from the low bits of t
    return p * scale if x >= -708.0 else 0.0


@nb.njit(inline="always", **_SERIAL)
def _row_dot(indptr, indices, data, row, v):
    """``sum_k data[k] v[indices[k]]`` over CSR row ``row`` (uint64) of T: the random gather."""
    acc = 0.0
    for k in range(np.uint64(indptr[row]), np.uint64(indptr[row + _U1])):
        acc += data[k] * v[np.uint64(indices[k])]
    return acc


@nb.njit(**_SERIAL)
def exp_into(x, out):
    """``out = exp(x)`` elementwise with :func:`_exp` (for tests)."""
    for i in range(x.shape[0]):
        out[i] = _exp(x[i])


@nb.njit(**_SERIAL)
def backward_chunk(lo, hi, indptr, indices, data, r, gamma, Vn, has_next, c, Vout,
                   Qout, Pout, write_q, write_p):
    """States ``lo:hi`` of one backward step (called directly for one thread).

    Indices are uint64 throughout (numba adds a negative-index wrap-around to every
    signed index it cannot prove non-negative: measured 1.3-2x on the gather loop).
    """
    A = np.uint64(r.shape[1])
    rf = r.reshape(-1)
    q = np.empty(BS * r.shape[1], dtype=np.float64)
    e = np.empty(BS * r.shape[1], dtype=np.float64)
    m = np.empty(BS, dtype=np.float64)
    for b0 in range(lo, hi, BS):
        u0 = np.uint64(b0)
        u1 = np.uint64(min(hi, b0 + BS))
        n = (u1 - u0) * A
        for s in range(u0, u1):
            i = s - u0
            mm = -np.inf
            for a in range(A):
                row = s * A + a
                acc = _row_dot(indptr, indices, data, row, Vn) if has_next else 0.0
                qa = rf[row] + gamma * acc
                q[i * A + a] = qa
                if qa > mm:
                    mm = qa
            m[i] = mm
        for i in range(u1 - u0):
            mi = m[i]
            for a in range(A):
                e[i * A + a] = q[i * A + a] - mi
        for j in range(n):
            e[j] = _exp(e[j])
        for s in range(u0, u1):
            i = s - u0
            z = 0.0
            for a in range(A):
                z += e[i * A + a]
            Vout[s] = m[i] + math.log(z) - c
            if write_q:
                for a in range(A):
                    Qout[s, a] = q[i * A + a]
            if write_p:
                for a in range(A):
                    Pout[s, a] = e[i * A + a] / z


@nb.njit(**_PARALLEL)
def backward_par(indptr, indices, data, r, gamma, Vn, has_next, c, Vout,
                 Qout, Pout, write_q, write_p, nchunks):
    S = r.shape[0]
    step = _chunk_step(S, nchunks)
    for ch in prange(nchunks):
        lo = min(S, ch * step)
        backward_chunk(lo, min(S, lo + step), indptr, indices, data, r, gamma, Vn, has_next, c,
                       Vout, Qout, Pout, write_q, write_p)


@nb.njit(**_SERIAL)
def _chunk_step(S, nchunks):
    """States per chunk: ceil(S / nchunks) rounded up to a multiple of BS."""
    step = (S + nchunks - 1) // nchunks
    return (step + BS - 1) // BS * BS


@nb.njit(**_SERIAL)
def forward_chunk(lo, hi, indptr, indices, data, r, gamma, Vn, has_next, Vt, c, pol, use_pol,
                  norm_pol, d_t, dst, disc_sa, g, xbuf):
    """States ``lo:hi`` of one forward step, scattered into ``dst`` (S,) (accumulated).

    ``use_pol``: pi_t is ``pol`` (S, A) (a stored table, any float dtype; ``norm_pol``:
    divide each row by its float64 sum, so that a float32 table moves no mass); then
    only phase 2 reads T.  ``xbuf`` (S*A,) float64 scratch: rows ``lo*A:hi*A`` are
    written then read.
    """
    A = np.uint64(r.shape[1])
    rf = r.reshape(-1)
    dsa = disc_sa.reshape(-1)
    pf = pol.reshape(-1)
    # phase 1: x(s, a) = d_t(s) pi_t(a|s) for the chunk's rows (gathers V_{t+1} only)
    for b0 in range(lo, hi, BS):
        u0 = np.uint64(b0)
        u1 = np.uint64(min(hi, b0 + BS))
        if use_pol:
            for s in range(u0, u1):
                ds = d_t[s]
                if norm_pol:
                    z = 0.0
                    for a in range(A):
                        z += pf[s * A + a]
                    ds = ds / z
                for a in range(A):
                    row = s * A + a
                    x = ds * pf[row]
                    xbuf[row] = x
                    dsa[row] += g * x
            continue
        for s in range(u0, u1):
            vt = Vt[s] + c
            for a in range(A):
                row = s * A + a
                acc = _row_dot(indptr, indices, data, row, Vn) if has_next else 0.0
                xbuf[row] = rf[row] + gamma * acc - vt
        for j in range(u0 * A, u1 * A):
            xbuf[j] = _exp(xbuf[j])
        for s in range(u0, u1):
            ds = d_t[s]
            for a in range(A):
                row = s * A + a
                x = ds * xbuf[row]
                xbuf[row] = x
                dsa[row] += g * x
    # phase 2: d_{t+1} += x T (scatters into dst only)
    for s in range(np.uint64(lo), np.uint64(hi)):
        if d_t[s] == 0.0:
            continue
        for a in range(A):
            row = s * A + a
            x = xbuf[row]
            for k in range(np.uint64(indptr[row]), np.uint64(indptr[row + _U1])):
                dst[np.uint64(indices[k])] += x * data[k]


@nb.njit(**_PARALLEL)
def forward_par(indptr, indices, data, r, gamma, Vn, has_next, Vt, c, pol, use_pol, norm_pol,
                d_t, d_next, disc_sa, g, xbuf, acc, nchunks):
    """Chunk ``ch`` scatters into ``acc[ch]`` (all zero on entry, left zero on exit)."""
    S = r.shape[0]
    step = _chunk_step(S, nchunks)
    for ch in prange(nchunks):
        lo = min(S, ch * step)
        forward_chunk(lo, min(S, lo + step), indptr, indices, data, r, gamma, Vn, has_next, Vt, c,
                      pol, use_pol, norm_pol, d_t, acc[ch], disc_sa, g, xbuf)
    for ch in prange(nchunks):
        lo = min(S, ch * step)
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
