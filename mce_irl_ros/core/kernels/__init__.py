"""Compiled (numba) kernels for soft value iteration and occupancy at scale.

One option selects the implementation everywhere: ``engine``

* ``"numpy"``: the reference path (numpy + scipy's compiled CSR products), always available;
* ``"numba"``: CSR kernels (:mod:`._numba_impl`): the backward step streams T once; the
  forward step either recomputes the policy from ``V`` (no ``(H, S, A)`` table) in a gather
  phase and scatters in a second phase over the same rows (an (S*A,) float64 buffer between
  them), or, with a stored policy (a dense one, or the ``policy_table`` of a lazy pass), only
  scatters; a vectorised exp; multi-threaded over blocks of states;
* ``"auto"`` (default): ``"numpy"`` unless T is sparse, numba imports and one pass is big
  enough, and then ``"numba"``: for a lazy pass (``store="lazy"``, which ``store="auto"``
  picks only when the dense (H, S, A) policy and Q would not fit in
  :data:`DENSE_MEMORY_FRACTION` of the available memory) from ``nnz * H >= AUTO_MIN_WORK``,
  for a dense pass from ``nnz * H >= AUTO_DENSE_MIN_WORK`` (the kernel then writes the dense
  policy in the backward step and the forward step only scatters).  Measured on this
  project's 2-core machine (docs/archive/benchmarks-log-2026.md, "Core at scale (issue #34):
  the rounds of 2026-12-24", CPU seconds per soft VI + occupancy pass, interleaved in one
  process, A = 8, 8 successors, H = 100): at S = 100k the kernel with the dense policy costs
  0.64-0.72x the numpy path with the same tables and the lazy kernel (three random sweeps of
  T per step) 0.71-0.77x; at S = 30k and 10k the numpy path is the cheaper (0.94x, 0.89x the
  dense kernel: V fits in L2), so below ``AUTO_DENSE_MIN_WORK`` (S ~ 62k at that shape) a
  dense pass stays on numpy (which also keeps small problems free of the numba import and
  compile).
  ``policy_table`` (a stored pi_t for a lazy pass) is never chosen by "auto": where the dense
  float64 policy fits the memory budget ``store="auto"`` keeps it (and the kernel uses it as
  its table); where it does not, a float32 table would change results by ~1e-7 relative
  (the float64 default is 1e-10 from the reference) and at S = 1M (3.2 GB) breaks the 4 GB
  budget of issue #34, so it is opt-in (``policy_table="float32"`` or
  ``set_defaults(policy_table=...)``).

The process-wide default is :func:`set_defaults` (or the environment variables
``MCE_IRL_ENGINE`` / ``MCE_IRL_THREADS`` read at import).  numba is imported lazily, on
the first kernel call; compiled code is cached on disk (``cache=True``), so only the
first process that uses a dtype pays the compile (a few seconds).

``threads``: ``None`` (default) = all of numba's threads (``NUMBA_NUM_THREADS``,
normally the core count), an int = that many.  The backward step is bit-identical for
any thread count; the forward step sums per-thread partial occupancies in a fixed
order (differences to one thread: summation order only, <= 1e-12 relative).
"""
from __future__ import annotations

import math
import os
import weakref

import numpy as np
import scipy.sparse as sp

__all__ = ["ENGINES", "POLICY_TABLES", "numba_available", "resolve_engine", "resolve_threads",
           "resolve_policy_table", "set_defaults", "get_defaults", "CSRKernel", "csr_kernel",
           "check_memory", "available_memory", "dense_tables_fit", "DENSE_MEMORY_FRACTION"]

ENGINES = ("auto", "numba", "numpy")
#: ``policy_table`` choices of a lazy finite-horizon pass: keep pi_t(a|s) for every t ("float32" /
#: "float64": an (H, S, A) array of that dtype) so that the forward pass only scatters.
POLICY_TABLES = ("off", "float32", "float64")
AUTO_MIN_WORK = 2_000_000
#: ``engine="auto"`` runs a dense pass (stored (H, S, A) policy) with the kernel from this
#: ``nnz * H`` (S ~ 62k with A = 8, 8 successors, H = 100); smaller ones with numpy.  Measured
#: (CPU s per pass, interleaved): S = 30k numpy 0.94x the kernel, S = 100k the kernel 0.64-0.72x
#: numpy; the crossover in between was not measured.
AUTO_DENSE_MIN_WORK = 400_000_000
#: ``store="auto"`` keeps dense (H, S, A) tables while they fit in this share of the available
#: memory (:func:`available_memory`); above it only V is kept (lazy tables, the kernel).
DENSE_MEMORY_FRACTION = 0.25
_DEFAULTS = {"engine": os.environ.get("MCE_IRL_ENGINE", "auto") or "auto",
             "threads": int(os.environ["MCE_IRL_THREADS"]) if os.environ.get("MCE_IRL_THREADS") else None,
             "policy_table": os.environ.get("MCE_IRL_POLICY_TABLE", "off") or "off"}
_IMPL = None
_IMPL_ERR: Exception | None = None


def set_defaults(*, engine: str | None = None, threads: int | None | str = "keep",
                 policy_table: str | None = None) -> dict:
    """Set the process-wide default ``engine``, ``threads`` and/or ``policy_table``; returns
    the previous ones."""
    old = dict(_DEFAULTS)
    if engine is not None:
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        _DEFAULTS["engine"] = engine
    if policy_table is not None:
        _check_policy_table(policy_table)
        _DEFAULTS["policy_table"] = policy_table
    if threads != "keep":
        _DEFAULTS["threads"] = None if threads is None else int(threads)
    return old


def get_defaults() -> dict:
    return dict(_DEFAULTS)


def _impl():
    """The jitted module, imported on first use (None if numba is missing)."""
    global _IMPL, _IMPL_ERR
    if _IMPL is None and _IMPL_ERR is None:
        try:
            from mce_irl_ros.core.kernels import _numba_impl
            _IMPL = _numba_impl
        except ImportError as e:  # pragma: no cover - numba is in requirements.txt
            _IMPL_ERR = e
    return _IMPL


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover
        return False
    return True


def dense_tables_fit(nbytes: float) -> bool:
    """Whether ``nbytes`` of dense tables fit in :data:`DENSE_MEMORY_FRACTION` of the available
    memory (True when the available memory is unknown)."""
    avail = available_memory()
    return avail is None or nbytes <= DENSE_MEMORY_FRACTION * avail


def resolve_engine(engine: str | None, mdp, work: float, *, lazy: bool = True) -> str:
    """``"numba"`` or ``"numpy"`` for ``engine`` on ``mdp``; ``work`` = nnz * steps; ``lazy``:
    whether the pass works from V alone (no stored (H, S, A) policy).  "auto": the kernel
    for a sparse T from ``work >= AUTO_MIN_WORK`` (lazy) / ``AUTO_DENSE_MIN_WORK`` (dense)."""
    engine = _DEFAULTS["engine"] if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "numpy":
        return "numpy"
    if engine == "numba":
        if _impl() is None:
            raise ImportError(f"engine='numba' needs numba: {_IMPL_ERR}")
        return "numba"
    if mdp.is_sparse and work >= (AUTO_MIN_WORK if lazy else AUTO_DENSE_MIN_WORK) and \
            numba_available() and _impl() is not None:
        return "numba"
    return "numpy"


def _check_policy_table(choice):
    if choice not in POLICY_TABLES:
        raise ValueError(f"policy_table must be one of {POLICY_TABLES} or None, got {choice!r}")


def resolve_policy_table(choice: str | None, lazy: bool) -> np.dtype | None:
    """The dtype of the (H, S, A) policy table a finite-horizon pass keeps, or None.

    ``choice``: ``None`` = the process default (:func:`set_defaults`, environment variable
    ``MCE_IRL_POLICY_TABLE``, initially ``"off"``), ``"off"``, ``"float32"`` or ``"float64"``.
    Only a lazy pass keeps one (a dense pass keeps the policy itself)."""
    choice = _DEFAULTS["policy_table"] if choice is None else choice
    _check_policy_table(choice)
    if not lazy or choice == "off":
        return None
    return np.dtype(choice)


def resolve_threads(threads: int | None) -> int:
    threads = _DEFAULTS["threads"] if threads is None else threads
    import numba
    n = numba.config.NUMBA_NUM_THREADS
    if threads is None:
        return int(n)
    threads = int(threads)
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    return min(threads, int(n))


def available_memory() -> int | None:
    """Bytes the kernel may still allocate (MemAvailable, or the cgroup limit if lower)."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for ln in f:
                if ln.startswith("MemAvailable:"):
                    avail = int(ln.split()[1]) * 1024
                    break
    except OSError:
        return None
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as f:
                lim = f.read().strip()
            if lim.isdigit():
                used = 0
                for upath in ("/sys/fs/cgroup/memory.current", "/sys/fs/cgroup/memory/memory.usage_in_bytes"):
                    try:
                        with open(upath) as g:
                            used = int(g.read().strip())
                        break
                    except OSError:
                        continue
                free = int(lim) - used
                if free < (avail or free + 1):
                    avail = free
            break
        except OSError:
            continue
    return avail


def check_memory(nbytes: int, what: str) -> None:
    """Refuse (MemoryError with the estimate) an allocation that would not fit in memory."""
    avail = available_memory()
    if avail is not None and nbytes > avail:
        raise MemoryError(
            f"{what} needs {nbytes / 2**30:.2f} GiB but only {avail / 2**30:.2f} GiB of memory is "
            f"available; use store='lazy' / fewer states, or free memory")


class CSRKernel:
    """The CSR arrays of one MDP in the compute dtype, and the kernel calls on them."""

    __slots__ = ("S", "A", "indptr", "indices", "data", "dtype", "_acc", "_xbuf", "__weakref__")

    def __init__(self, mdp):
        self.S, self.A = mdp.n_states, mdp.n_actions
        self.dtype = mdp.dtype
        P = mdp.transition_matrix
        if not sp.issparse(P):
            P = sp.csr_matrix(P)
        P = P.tocsr()
        if not P.has_canonical_format:
            P = P.copy()
            P.sum_duplicates()
        idx = np.int32 if max(P.nnz, P.shape[0] + 1, P.shape[1]) < 2**31 - 1 else np.int64
        self.indptr = np.ascontiguousarray(P.indptr, dtype=idx)
        self.indices = np.ascontiguousarray(P.indices, dtype=idx)
        self.data = np.ascontiguousarray(P.data, dtype=self.dtype)
        self._acc = None
        self._xbuf = None

    @property
    def nbytes(self) -> int:
        return self.indptr.nbytes + self.indices.nbytes + self.data.nbytes

    def _dummy(self, ndim=2):
        return np.zeros((1,) * ndim, dtype=self.dtype)

    def backward_step(self, r, gamma, V_next, c, V_out, Q_out=None, P_out=None, threads=None):
        """``V_out = backup(r + gamma T V_next)`` (``V_next=None``: ``Q = r``); optional Q, pi."""
        impl = _impl()
        nch = _chunks(self.S, resolve_threads(threads))
        has_next = V_next is not None
        d2 = self._dummy(2)
        args = (self.indptr, self.indices, self.data, r, float(gamma),
                V_next if has_next else self._dummy(1), has_next, float(c), V_out,
                d2 if Q_out is None else Q_out, d2 if P_out is None else P_out,
                Q_out is not None, P_out is not None)
        if nch == 1:                      # no thread pool: one call of the serial kernel
            impl.backward_chunk(0, self.S, *args)
        else:
            _set_threads(nch)
            impl.backward_par(*args, nch)
        return V_out

    def forward_step(self, r, gamma, V_next, V_t, c, d_t, d_next, disc_sa, g, pol=None, threads=None,
                     norm_pol=False):
        """``d_next = sum_{s,a} d_t(s) pi_t(a|s) T(.|s,a)``; ``disc_sa += g d_t pi_t``.

        ``pol`` (S, A) given (any float dtype, e.g. a slice of a float32 policy table): use
        it, each row divided by its sum when ``norm_pol``; else pi_t = exp(Q_t - V_t - c)
        recomputed from ``V_next`` (``None`` at the last step: Q = r) and ``V_t``.
        """
        impl = _impl()
        nch = _chunks(self.S, resolve_threads(threads))
        has_next = V_next is not None
        if self._xbuf is None:            # (S*A,) float64 scratch of the two phases, kept
            self._xbuf = np.empty(self.S * self.A, dtype=np.float64)
        args = (self.indptr, self.indices, self.data, r, float(gamma),
                V_next if has_next else self._dummy(1), has_next,
                V_t if V_t is not None else self._dummy(1), float(c),
                pol if pol is not None else self._dummy(2), pol is not None, bool(norm_pol), d_t)
        if nch == 1:
            d_next.fill(0.0)
            impl.forward_chunk(0, self.S, *args, d_next, disc_sa, float(g), self._xbuf)
        else:
            if self._acc is None or self._acc.shape != (nch, self.S):
                self._acc = np.zeros((nch, self.S), dtype=self.dtype)   # kept zero by the kernel
            _set_threads(nch)
            impl.forward_par(*args, d_next, disc_sa, float(g), self._xbuf, self._acc, nch)
        return d_next

    def max_abs_diff(self, x, y, threads=None):
        return float(_impl().max_abs_diff(x, y))


# Smallest block of states worth a thread: below it the wake-up of a worker per step costs
# more than the block's work (measured: 2 threads at S = 3k-10k were 3-14x slower than 1).
MIN_BLOCK = 16_384


def _chunks(S: int, threads: int) -> int:
    """Blocks of states: one per thread, none smaller than ``MIN_BLOCK`` states."""
    return max(1, min(threads, math.ceil(S / MIN_BLOCK)))


def _set_threads(n: int) -> None:
    import numba
    numba.set_num_threads(n)


_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def csr_kernel(mdp) -> CSRKernel:
    """Cached :class:`CSRKernel` of ``mdp`` (built on first use, freed with the MDP)."""
    k = _KERNELS.get(mdp)
    if k is None:
        k = CSRKernel(mdp)
        _KERNELS[mdp] = k
    return k
