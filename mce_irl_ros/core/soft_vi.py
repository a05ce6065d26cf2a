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
a non-expansion.  Every log-sum-exp is shifted so that no exponential overflows
or underflows (one shift per step, rows far below it by their own max), so
rewards of magnitude 1e3 over horizons of 1e3 neither overflow nor lose the policy
to round-off.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP

try:  # scipy's compiled kernels: y += A @ x without temporaries (scipy is pinned).
    from scipy.sparse import _sparsetools as _spt
    _csr_matvec = _spt.csr_matvec
    _csc_matvec = _spt.csc_matvec
except (ImportError, AttributeError):  # pragma: no cover - other scipy builds
    _csr_matvec = _csc_matvec = None

__all__ = ["SoftVIResult", "LazyTable", "soft_value_iteration", "soft_backup", "logsumexp_rows"]

BACKUPS = ("logsumexp", "mellowmax")

# Dense (S, A, S) inputs with at most this fraction of non-zeros (and at least
# _DENSE_MIN_ENTRIES entries) are planned with a CSR copy of T, made once per MDP.
_DENSE_TO_CSR_DENSITY = 0.25
_DENSE_MIN_ENTRIES = 1 << 16


class _TransitionOps:
    """The two products of every backward / forward pass, written into buffers.

    ``backup_into(V, gamma, r, out, work)``: ``out = r + gamma * E_{s'~T(.|s,a)}[V(s')]`` (S, A).
    ``push_into(x, out)``: ``out = sum_{s,a} x(s, a) T(. | s, a)`` (S,).

    Sparse operators (CSR input, or dense input with few non-zeros) call scipy's
    compiled CSR kernels directly: the backward product accumulates into ``out``
    pre-filled with ``r``, and the forward product scatters the rows of the
    ``(S*A, S)`` CSR matrix (its transpose seen as CSC), which streams ``x`` and
    keeps the ``(S,)`` accumulator in cache; this is several times faster than
    a gather through a transposed CSR copy.  Dense operators use BLAS gemv on
    the ``(S*A, S)`` matrix in both directions.  The object holds no scratch
    state (``work`` is the caller's ``(S,)`` buffer), so concurrent calls are safe.
    Like the MDP's own transposed copy, it assumes T is not mutated in place.
    """

    __slots__ = ("S", "A", "kind", "P", "PT", "_csr", "__weakref__")

    def __init__(self, mdp: TabularMDP):
        self.S, self.A = mdp.n_states, mdp.n_actions
        P = mdp.transition_matrix
        if not sp.issparse(P) and P.size >= _DENSE_MIN_ENTRIES:
            nnz = int(np.count_nonzero(P))
            if nnz <= _DENSE_TO_CSR_DENSITY * P.size:
                P = sp.csr_matrix(P)
        if sp.issparse(P):
            self.kind = "sparse"
            P = P.tocsr()
            self.P = P
            self.PT = None
            ok = (_csr_matvec is not None and P.indptr.dtype == P.indices.dtype
                  and P.indices.dtype in (np.int32, np.int64)
                  and P.data.dtype == mdp.dtype and P.has_canonical_format)
            self._csr = (P.indptr, P.indices, P.data) if ok else None
            if self._csr is None:
                self.PT = P.T.tocsr()
        else:
            self.kind = "dense"
            self.P = np.ascontiguousarray(P)
            self.PT = None
            self._csr = None

    def backup_into(self, V: np.ndarray, gamma: float, r: np.ndarray, out: np.ndarray,
                    work: np.ndarray | None = None) -> np.ndarray:
        S, A = self.S, self.A
        dt = self.P.dtype
        if self._csr is not None and out.flags.c_contiguous and V.dtype == out.dtype == dt:
            if gamma == 1.0:
                gv = np.ascontiguousarray(V)
            elif work is not None and work.dtype == dt and work.flags.c_contiguous:
                gv = np.multiply(V, gamma, out=work)
            else:
                gv = V * gamma
            np.copyto(out, r)
            indptr, indices, data = self._csr
            _csr_matvec(S * A, S, indptr, indices, data, gv, out.reshape(-1))
            return out
        if self.kind == "dense" and out.flags.c_contiguous and V.dtype == out.dtype == dt:
            np.dot(self.P, V, out=out.reshape(-1))
            np.multiply(out, gamma, out=out)
        else:
            np.multiply((self.P @ V).reshape(S, A), gamma, out=out)
        out += r
        return out

    def push_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        xf = x.reshape(-1)
        dt = self.P.dtype
        if self._csr is not None and out.flags.c_contiguous and xf.dtype == out.dtype == dt:
            xf = np.ascontiguousarray(xf)
            out.fill(0.0)
            indptr, indices, data = self._csr
            _csc_matvec(self.S, self.S * self.A, indptr, indices, data, xf, out)
            return out
        if self.kind == "dense":
            if out.flags.c_contiguous and xf.dtype == out.dtype == dt:
                return np.dot(xf, self.P, out=out)
            return _assign(out, xf @ self.P)
        return _assign(out, (self.PT if self.PT is not None else self.P.T) @ xf)


def _assign(out, value):
    out[...] = value
    return out


_OPS_CACHE: weakref.WeakKeyDictionary[TabularMDP, _TransitionOps] = weakref.WeakKeyDictionary()


def _transition_ops(mdp: TabularMDP) -> _TransitionOps:
    """Cached :class:`_TransitionOps` of ``mdp`` (built on first use, freed with the MDP)."""
    ops = _OPS_CACHE.get(mdp)
    if ops is None:
        ops = _TransitionOps(mdp)
        _OPS_CACHE[mdp] = ops
    return ops


def _rowmax(q: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` into ``out``; a loop over columns is ~3x faster for small A."""
    A = q.shape[1]
    if A == 1 or A > 32:
        return np.max(q, axis=1, out=out)
    np.maximum(q[:, 0], q[:, 1], out=out)
    for a in range(2, A):
        np.maximum(out, q[:, a], out=out)
    return out


# Rows whose largest exp(q - shift) falls below this are redone with their own max shift
# (their exponentials would lose precision to underflow): shift - 460 > row max.
_Z_MIN = 1e-200
# Below this max(q) the exponentials are taken unshifted (sum_a exp(q) <= A e^700 < 1e306).
_NO_SHIFT_MAX = 700.0


def _logsumexp_rowwise(q, prob, v, m):
    """Exact per-row max-shifted log-sum-exp (the reference path; handles -inf rows)."""
    S, A = q.shape
    _rowmax(q, m)
    finite = np.isfinite(m)
    all_finite = bool(finite.all())
    if not all_finite:
        m[~finite] = 0.0
    np.subtract(q, m[:, None], out=prob)
    np.exp(prob, out=prob)
    z = np.dot(prob, np.ones(A, dtype=prob.dtype), out=v) if v.flags.c_contiguous and v.dtype == prob.dtype \
        else _assign(v, prob.sum(axis=1))
    if not all_finite:
        dead = ~finite
        prob[dead] = 1.0 / A
        z[dead] = 1.0
    prob /= z[:, None]
    np.log(z, out=v)
    v += m
    if not all_finite:
        v[~finite] = -np.inf
    return v, prob


def _logsumexp_into(q: np.ndarray, prob: np.ndarray, v: np.ndarray, m: np.ndarray | None = None):
    """Shifted row log-sum-exp of ``q`` (S, A) into ``v`` (S,), softmax into ``prob``.

    All rows are shifted by one scalar ``c`` (no per-row broadcast): ``c = max(q)``,
    or ``c = 0`` (no shift pass) when ``max(q) <= 700``; either way no exponential
    can overflow.  Any row whose own max lies so far below ``c`` that its
    exponentials would underflow (``sum_a exp(q - c) < 1e-200``) is redone with its
    own row max, as are all rows when ``q`` has a non-finite entry.  The result
    equals the per-row max-shifted one up to rounding (at the scale of max|q|).
    ``prob`` may alias ``q``.  Rows that are entirely ``-inf`` get ``v = -inf`` and
    a uniform ``prob``.
    """
    S, A = q.shape
    if m is None or m is v or m.shape != (S,):
        m = np.empty(S, dtype=v.dtype)
    if (S == 0 or not (v.flags.c_contiguous and v.dtype == prob.dtype == q.dtype)
            or np.may_share_memory(prob, q)):
        return _logsumexp_rowwise(q, prob, v, m)
    c = float(q.max())
    if not math.isfinite(c):
        return _logsumexp_rowwise(q, prob, v, m)
    if c <= _NO_SHIFT_MAX:
        c = 0.0                          # exp(q) cannot overflow: skip the shift pass
        np.exp(q, out=prob)
    else:
        np.subtract(q, c, out=prob)
        np.exp(prob, out=prob)
    z = np.dot(prob, np.ones(A, dtype=prob.dtype), out=v)
    low = None
    if float(z.min()) < _Z_MIN:
        low = np.flatnonzero(z < _Z_MIN)
        z[low] = 1.0                     # placeholder, rows redone below
    np.reciprocal(z, out=m)
    prob *= m[:, None]
    np.log(z, out=v)
    v += c
    if low is not None:
        ql = q[low]
        pl, vl = np.empty_like(ql), np.empty(len(low), dtype=v.dtype)
        _logsumexp_rowwise(ql, pl, vl, np.empty(len(low), dtype=v.dtype))
        prob[low] = pl
        v[low] = vl
    return v, prob


def logsumexp_rows(q: np.ndarray, out_prob: np.ndarray | None = None):
    """Row-wise shifted log-sum-exp of a ``(S, A)`` array (see :func:`_logsumexp_into`).

    Returns ``(v, prob)`` with ``v[s] = log sum_a exp q[s, a]`` and
    ``prob[s] = softmax(q[s])``.  ``prob`` is written into ``out_prob`` if given.
    Rows that are entirely ``-inf`` get ``v = -inf`` and a uniform ``prob``.
    """
    q = np.asarray(q)
    dtype = np.result_type(q.dtype, np.float64) if q.dtype.kind != "f" else q.dtype
    prob = np.empty(q.shape, dtype=dtype) if out_prob is None else out_prob
    v = np.empty(q.shape[0], dtype=prob.dtype)
    return _logsumexp_into(q, prob, v)



# ``store="auto"`` stores the finite-horizon Q / policy tables while they fit in
# ``kernels.DENSE_MEMORY_FRACTION`` of the available memory and are at most this many bytes
# (None: no cap of its own); above it they are evaluated lazily per time step from V.
DENSE_AUTO_BYTES: int | None = None
STORES = ("auto", "dense", "lazy")


class LazyTable(np.lib.mixins.NDArrayOperatorsMixin):
    """A finite-horizon ``(H, S, A)`` policy or Q table evaluated per time step from V.

    ``table[t]`` (or ``table.at(t)``) recomputes the ``(S, A)`` slice at time ``t``
    from ``V[t + 1]`` and ``V[t]`` with one pass over T (no ``(H, S, A)`` array);
    ``table[t, s]`` etc. index that slice.  Anything else (``np.asarray(table)``,
    arithmetic, ``table.sum(...)``, fancy indexing over time) materialises the full
    array once (memory checked first) and works on it, so the object stands in for
    the array that ``store="dense"`` returns.
    """

    __array_priority__ = 20

    def __init__(self, mdp: TabularMDP, r: np.ndarray, V: np.ndarray, backup: str, kind: str,
                 engine: str, threads: int | None, table: np.ndarray | None = None):
        self._mdp, self._r, self._V, self._backup = mdp, r, V, backup
        self._kind, self._engine, self._threads = kind, engine, threads
        self._full = None
        # the stored (H, S, A) policy of ``policy_table="float32"/"float64"`` (policy kind only)
        self._table = table if kind == "policy" else None
        if self._table is not None and self._table.dtype == V.dtype:
            self._full = self._table            # exact: it is the dense policy

    @property
    def table(self) -> np.ndarray | None:
        """The stored (H, S, A) policy table (``policy_table=...``), or None."""
        return self._table

    def forward_policy(self, t: int, out: np.ndarray) -> np.ndarray:
        """pi_t as the occupancy pass uses it: the stored table's slice (a table in a lower
        precision than V with each row divided by its sum, so that no mass is lost), else
        :meth:`at`."""
        if self._table is None or self._table.dtype == self._V.dtype:
            return self.at(t, out=out)
        np.copyto(out, self._table[t])
        out /= out.sum(axis=1, keepdims=True)
        return out

    # array-like metadata without evaluation
    @property
    def shape(self):
        return (self._V.shape[0], self._mdp.n_states, self._mdp.n_actions)

    @property
    def ndim(self) -> int:
        return 3

    @property
    def dtype(self):
        return self._V.dtype

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def kind(self) -> str:
        return self._kind

    def __len__(self) -> int:
        return self.shape[0]

    def __iter__(self):
        for t in range(self.shape[0]):
            yield self.at(t)

    def __repr__(self) -> str:
        return f"LazyTable({self._kind}, shape={self.shape}, dtype={self.dtype}, engine={self._engine})"

    def at(self, t: int, out: np.ndarray | None = None) -> np.ndarray:
        """The ``(S, A)`` slice at time ``t`` (a new array unless ``out`` is given)."""
        H = self.shape[0]
        t = int(t)
        if t < 0:
            t += H
        if not 0 <= t < H:
            raise IndexError(f"time index {t} out of range for horizon {H}")
        if self._full is not None:
            return self._full[t] if out is None else _assign(out, self._full[t])
        mdp, V = self._mdp, self._V
        S, A = mdp.n_states, mdp.n_actions
        out = np.empty((S, A), dtype=V.dtype) if out is None else out
        V_next = V[t + 1] if t + 1 < H else None
        v = np.empty(S, dtype=V.dtype)
        if self._engine == "numba":
            kern = _kernels().csr_kernel(mdp)
            c = math.log(A) if self._backup == "mellowmax" else 0.0
            if self._kind == "q":
                kern.backward_step(self._r, mdp.discount, V_next, c, v, Q_out=out, threads=self._threads)
            else:
                kern.backward_step(self._r, mdp.discount, V_next, c, v, P_out=out, threads=self._threads)
            return out
        q = out if self._kind == "q" else np.empty((S, A), dtype=V.dtype)
        if V_next is None:
            np.copyto(q, self._r)
        else:
            _transition_ops(mdp).backup_into(V_next, mdp.discount, self._r, q, np.empty(S, dtype=V.dtype))
        if self._kind == "policy":
            _backup_into(q, out, v, self._backup, np.empty(S, dtype=V.dtype))
        return out

    def materialize(self) -> np.ndarray:
        """The full ``(H, S, A)`` array (computed once, then kept)."""
        if self._full is None:
            from mce_irl_ros.core.kernels import check_memory
            nbytes = self.size * self.dtype.itemsize
            check_memory(nbytes, f"materialising the {self._kind} table {self.shape}")
            full = np.empty(self.shape, dtype=self.dtype)
            for t in range(self.shape[0]):
                self.at(t, out=full[t])
            self._full = full
        return self._full

    def __array__(self, dtype=None, copy=None):
        a = self.materialize()
        if dtype is not None and np.dtype(dtype) != a.dtype:
            return a.astype(dtype)
        return a.copy() if copy else a

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        inputs = tuple(x.materialize() if isinstance(x, LazyTable) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            return self.at(key)
        if isinstance(key, tuple) and key and isinstance(key[0], (int, np.integer)):
            return self.at(key[0])[key[1:]]
        return self.materialize()[key]

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.materialize(), name)


def _kernels():
    from mce_irl_ros.core import kernels
    return kernels


@dataclass
class SoftVIResult:
    """Output of :func:`soft_value_iteration`.

    Finite horizon: ``V`` (H, S), ``Q`` and ``policy`` (H, S, A) (arrays, or
    :class:`LazyTable` objects with ``store="lazy"``).
    Infinite horizon: ``V`` (S,), ``Q`` and ``policy`` (S, A).
    """

    V: np.ndarray
    Q: np.ndarray | LazyTable | None
    policy: np.ndarray | LazyTable
    backup: str
    converged: bool = True
    iterations: int = 0
    residual: float = 0.0
    engine: str = "numpy"

    @property
    def advantage(self) -> np.ndarray:
        """Soft advantage A(s, a) = Q(s, a) - V(s) (= log pi for the log-sum-exp backup)."""
        return np.asarray(self.Q) - self.V[..., None]

    @property
    def log_policy(self) -> np.ndarray:
        if self.backup == "logsumexp":
            return self.advantage
        with np.errstate(divide="ignore"):
            return np.log(np.asarray(self.policy))

    @property
    def is_finite_horizon(self) -> bool:
        return self.V.ndim == 2

    @property
    def is_lazy(self) -> bool:
        return isinstance(self.policy, LazyTable)


def soft_backup(q: np.ndarray, backup: str = "logsumexp", out_prob=None):
    """V(s) from Q(s, .) by log-sum-exp or mellowmax; also the Boltzmann policy."""
    v, prob = logsumexp_rows(q, out_prob)
    if backup == "mellowmax":
        v -= math.log(q.shape[1])
    return v, prob


def _backup_into(q, prob, v, backup, m):
    _logsumexp_into(q, prob, v, m)
    if backup == "mellowmax":
        v -= math.log(q.shape[1])
    return v


def soft_value_iteration(
    mdp: TabularMDP,
    reward: np.ndarray,
    backup: str = "logsumexp",
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    init_V: np.ndarray | None = None,
    store_q: bool = True,
    store: str = "auto",
    engine: str | None = None,
    threads: int | None = None,
    policy_table: str | None = None,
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
    store: finite horizon only; ``"dense"`` keeps the (H, S, A) policy (and Q)
        arrays, ``"lazy"`` keeps only V (H, S) and returns :class:`LazyTable`
        objects that recompute a time slice from V when indexed (what
        :func:`~mce_irl_ros.core.occupancy.occupancy_measures` and MCE IRL use,
        without any (H, S, A) table); ``"auto"`` is dense while the tables fit in a
        quarter of the available memory (``kernels.DENSE_MEMORY_FRACTION``), lazy above.
    engine: ``"numpy"`` (reference), ``"numba"`` (compiled fused kernel) or
        ``"auto"``; ``None`` = the default of :func:`mce_irl_ros.core.kernels.set_defaults`.
    threads: numba threads (``None`` = all); ignored by the numpy engine.
    policy_table: finite horizon, lazy store only: ``"float32"`` / ``"float64"`` keep
        pi_t(a|s) for every t in an (H, S, A) array of that dtype (``H*S*A*4`` / ``*8``
        bytes), written by the backward pass, so that the occupancy pass only scatters
        (one random-access sweep over T per step instead of two) and float64 slices of the
        lazy policy are read, not recomputed; ``"off"``: only V; ``None`` = the process
        default (:func:`mce_irl_ros.core.kernels.set_defaults`, initially ``"off"``).  A
        float32 table's rows are renormalised in float64 by the occupancy pass; indexing the
        lazy policy still recomputes exact float64 slices.
    """
    if backup not in BACKUPS:
        raise ValueError(f"backup must be one of {BACKUPS}, got {backup!r}")
    if store not in STORES:
        raise ValueError(f"store must be one of {STORES}, got {store!r}")
    kernels = _kernels()
    kernels.resolve_policy_table(policy_table, False)       # validates the choice
    r = mdp.expected_reward(reward)
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount
    steps = mdp.horizon if mdp.horizon is not None else 50
    lazy = False
    if mdp.horizon is not None:
        table_bytes = mdp.horizon * S * A * mdp.dtype.itemsize * (2 if store_q else 1)
        lazy = store == "lazy" or (store == "auto" and (
            not kernels.dense_tables_fit(table_bytes)
            or (DENSE_AUTO_BYTES is not None and table_bytes > DENSE_AUTO_BYTES)))
    eng = kernels.resolve_engine(engine, mdp, float(mdp.nnz) * steps, lazy=lazy)
    if eng == "numba":
        r = np.ascontiguousarray(r, dtype=mdp.dtype)
    c = math.log(A) if backup == "mellowmax" else 0.0
    item = mdp.dtype.itemsize
    m = np.empty(S, dtype=mdp.dtype)            # (S,) scratch of the backup
    work = np.empty(S, dtype=mdp.dtype)         # (S,) scratch: gamma * V
    if mdp.horizon is not None:
        H = mdp.horizon
        tdt = kernels.resolve_policy_table(policy_table, lazy)
        pt_bytes = 0 if tdt is None else H * S * A * tdt.itemsize
        kernels.check_memory(H * S * item + (0 if lazy else table_bytes) + pt_bytes + 3 * S * A * item,
                             f"soft value iteration (S={S}, A={A}, H={H}, store={'lazy' if lazy else 'dense'}"
                             f"{'' if tdt is None else f', policy_table={tdt.name}'})")
        V = np.empty((H, S), dtype=mdp.dtype)
        ptable = None if tdt is None else np.empty((H, S, A), dtype=tdt)
        if eng == "numba":
            kern = kernels.csr_kernel(mdp)
            policy = ptable if lazy else np.empty((H, S, A), dtype=mdp.dtype)
            Q = np.empty((H, S, A), dtype=mdp.dtype) if (store_q and not lazy) else None
            for t in range(H - 1, -1, -1):
                kern.backward_step(r, gamma, V[t + 1] if t < H - 1 else None, c, V[t],
                                   Q_out=None if Q is None else Q[t],
                                   P_out=None if policy is None else policy[t], threads=threads)
        else:
            ops = _transition_ops(mdp)
            policy = None if lazy else np.empty((H, S, A), dtype=mdp.dtype)
            Q = np.empty((H, S, A), dtype=mdp.dtype) if (store_q and not lazy) else None
            scratch = np.empty((S, A), dtype=mdp.dtype) if Q is None else None
            pscratch = np.empty((S, A), dtype=mdp.dtype) if lazy else None
            for t in range(H - 1, -1, -1):
                q = Q[t] if Q is not None else scratch
                if t == H - 1:
                    np.copyto(q, r)
                else:
                    ops.backup_into(V[t + 1], gamma, r, q, work)
                _backup_into(q, pscratch if lazy else policy[t], V[t], backup, m)
                if ptable is not None:
                    np.copyto(ptable[t], pscratch, casting="same_kind")
        if lazy:
            policy = LazyTable(mdp, r, V, backup, "policy", eng, threads, table=ptable)
            Q = LazyTable(mdp, r, V, backup, "q", eng, threads) if store_q else None
        return SoftVIResult(V=V, Q=Q, policy=policy, backup=backup, converged=True, iterations=H,
                            engine=eng)

    # Infinite horizon: successive approximation to the fixed point.
    if gamma >= 1.0:
        raise ValueError("infinite-horizon soft VI needs discount < 1")
    V = np.zeros(S, dtype=mdp.dtype) if init_V is None else np.array(init_V, dtype=mdp.dtype)
    V_new = np.empty(S, dtype=mdp.dtype)
    diff = np.empty(S, dtype=mdp.dtype)
    prob = np.empty((S, A), dtype=mdp.dtype)
    q = np.empty((S, A), dtype=mdp.dtype)
    residual = np.inf
    converged = False
    it = 0
    if eng == "numba":
        kern = kernels.csr_kernel(mdp)
        for it in range(1, max_iter + 1):  # noqa: B007 (it is reported)
            kern.backward_step(r, gamma, V, c, V_new, threads=threads)
            residual = kern.max_abs_diff(V_new, V, threads=threads)
            V, V_new = V_new, V
            if residual <= tol:
                converged = True
                break
            if not np.isfinite(residual):
                break
        kern.backward_step(r, gamma, V, c, V_new, Q_out=q, P_out=prob, threads=threads)
        return SoftVIResult(V=V_new, Q=q, policy=prob, backup=backup, converged=converged,
                            iterations=it, residual=residual, engine=eng)
    ops = _transition_ops(mdp)
    for it in range(1, max_iter + 1):  # noqa: B007 (it is reported)
        ops.backup_into(V, gamma, r, q, work)
        _backup_into(q, prob, V_new, backup, m)
        np.subtract(V_new, V, out=diff)
        np.abs(diff, out=diff)
        residual = float(diff.max())
        V, V_new = V_new, V
        if residual <= tol:
            converged = True
            break
        if not np.isfinite(residual):
            break
    # Q and policy consistent with the returned V.
    ops.backup_into(V, gamma, r, q, work)
    v_final = _backup_into(q, prob, V_new, backup, m)
    return SoftVIResult(V=v_final, Q=q, policy=prob, backup=backup, converged=converged,
                        iterations=it, residual=residual, engine=eng)
