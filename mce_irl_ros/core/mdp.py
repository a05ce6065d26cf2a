"""Tabular MDPs with dense or sparse stochastic dynamics.

The transition model T(s' | s, a) is stored either as a dense ``(S, A, S)`` array
or as a scipy.sparse matrix of shape ``(S * A, S)`` whose row ``s * A + a`` is the
distribution over successors of ``(s, a)``.  Internally both are kept as a
``(S * A, S)`` operator ``P`` (dense ndarray or CSR) plus its transpose, so that
the two operations every algorithm needs are single matrix-vector products:

* ``expect_next(V)``  -> ``E_{s'~T(.|s,a)}[V(s')]`` of shape ``(S, A)`` (backward pass)
* ``push_forward(x)`` -> ``sum_{s,a} x(s,a) T(s'|s,a)`` of shape ``(S,)`` (forward pass)

No ``(S, A, S)`` tensor is ever created from sparse input.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

ArrayLike = np.ndarray | sp.spmatrix | sp.sparray

__all__ = ["TabularMDP", "MDPValidationError"]


class MDPValidationError(ValueError):
    """Raised when an MDP's transitions, initial distribution or reward are malformed."""


def _is_sparse(x) -> bool:
    return sp.issparse(x)


def _check_csr_structure(P) -> None:
    """indptr monotone from 0 to nnz and every column index in [0, S): name the first bad row."""
    n_rows, n_cols = P.shape
    indptr, indices = np.asarray(P.indptr), np.asarray(P.indices)
    if indptr.shape != (n_rows + 1,) or indptr[0] != 0 or indptr[-1] > len(indices):
        raise MDPValidationError(
            f"CSR indptr is malformed: shape {indptr.shape} for {n_rows} rows, "
            f"first {indptr[:1].tolist()}, last {indptr[-1:].tolist()} with {len(indices)} indices")
    steps = np.diff(indptr)
    if (steps < 0).any():
        row = int(np.flatnonzero(steps < 0)[0])
        raise MDPValidationError(f"CSR indptr decreases at row {row} ({indptr[row]} -> {indptr[row + 1]})")
    nnz = int(indptr[-1])
    idx = indices[:nnz]
    if nnz and (int(idx.min()) < 0 or int(idx.max()) >= n_cols):
        k = int(np.flatnonzero((idx < 0) | (idx >= n_cols))[0])
        row = int(np.searchsorted(indptr, k, side="right") - 1)
        raise MDPValidationError(
            f"transition column index {int(idx[k])} out of range [0, {n_cols}) in row {row} "
            f"(entry {k} of the CSR arrays)")


def _compact_index(P):
    """int32 CSR index arrays when they fit (12 instead of 16 bytes per non-zero to stream)."""
    if P.indices.dtype == np.int32 and P.indptr.dtype == np.int32:
        return P
    if max(P.nnz, P.shape[0] + 1, P.shape[1]) < 2**31 - 1:
        P.indices = P.indices.astype(np.int32)
        P.indptr = P.indptr.astype(np.int32)
    return P


@dataclass(frozen=True)
class _Shape:
    n_states: int
    n_actions: int


class TabularMDP:
    """A finite MDP ``(S, A, T, D, horizon, discount)``.

    Parameters
    ----------
    transitions:
        Dense ``(S, A, S)`` array, or a scipy.sparse matrix of shape ``(S*A, S)``
        with row ``s*A + a`` holding ``T(. | s, a)``.
    initial:
        Initial state distribution ``D(s)``, shape ``(S,)``.
    horizon:
        Number of decisions ``H`` per episode (``int >= 1``) or ``None`` for an
        infinite horizon (then ``discount < 1`` is required).
    discount:
        ``gamma`` in ``[0, 1]``.
    n_actions:
        Required only when ``transitions`` is sparse (its shape does not carry A).
    validate:
        Check stochasticity; ``atol`` is the tolerance for rows summing to one.
    """

    def __init__(
        self,
        transitions: ArrayLike,
        initial: np.ndarray,
        horizon: int | None = None,
        discount: float = 1.0,
        *,
        n_actions: int | None = None,
        validate: bool = True,
        atol: float = 1e-8,
        dtype=np.float64,
    ):
        self.dtype = np.dtype(dtype)
        in_dtype = getattr(transitions, "dtype", None)
        # Rounding of the table as given: float32 rows sum to 1 only within ~n * 6e-8.
        eps_in = float(np.finfo(in_dtype).eps) if (
            in_dtype is not None and np.dtype(in_dtype).kind == "f") else 0.0
        self._input_eps = max(eps_in, float(np.finfo(self.dtype).eps))
        if _is_sparse(transitions):
            if getattr(transitions, "ndim", 2) != 2:
                raise MDPValidationError(f"sparse transitions must be 2-D (S*A, S), got ndim={transitions.ndim}")
            if transitions.format == "csr":
                _check_csr_structure(transitions)          # before scipy touches bad indices
            P = sp.csr_matrix(transitions, dtype=self.dtype, copy=True)  # never reorder the caller's arrays
            _check_csr_structure(P)
            P = _compact_index(P)
            P.eliminate_zeros()
            n_rows, S = P.shape
            if n_actions is None:
                if n_rows % S != 0:
                    raise MDPValidationError(
                        f"sparse transitions have shape {P.shape}: rows ({n_rows}) must be S*A "
                        f"with S = n_columns = {S}; pass n_actions explicitly if S*A != rows")
                n_actions = n_rows // S
            if n_rows != S * n_actions:
                raise MDPValidationError(
                    f"sparse transitions have {n_rows} rows but S*A = {S}*{n_actions} = {S * n_actions}")
            P.sum_duplicates()
            P.sort_indices()
            self._dense = None
        else:
            T = np.asarray(transitions, dtype=self.dtype)
            if T.ndim != 3 or T.shape[0] != T.shape[2]:
                raise MDPValidationError(
                    f"dense transitions must have shape (S, A, S), got {T.shape}")
            S, A = T.shape[0], T.shape[1]
            if n_actions is not None and n_actions != A:
                raise MDPValidationError(f"n_actions={n_actions} disagrees with transitions shape {T.shape}")
            n_actions = A
            self._dense = T
            P = T.reshape(S * A, S)
        if S == 0 or n_actions == 0:
            raise MDPValidationError(f"MDP must have at least one state and action, got S={S}, A={n_actions}")
        self.n_states = int(S)
        self.n_actions = int(n_actions)
        self._P = P
        self._PT_cache = None       # transposed copy, built on the first push_forward

        init = np.asarray(initial, dtype=self.dtype).reshape(-1)
        if init.shape != (S,):
            raise MDPValidationError(f"initial distribution has shape {np.shape(initial)}, expected ({S},)")
        self.initial = init

        if horizon is not None:
            if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
                raise MDPValidationError(f"horizon must be a positive int or None, got {horizon!r}")
            horizon = int(horizon)
        self.horizon = horizon
        discount = float(discount)
        if not (0.0 <= discount <= 1.0) or not np.isfinite(discount):
            raise MDPValidationError(f"discount must be in [0, 1], got {discount}")
        if horizon is None and discount >= 1.0:
            raise MDPValidationError(
                f"an infinite-horizon MDP needs discount < 1 for the soft values to exist, got {discount}")
        self.discount = discount
        if validate:
            self.validate(atol=atol)

    @property
    def _PT(self):
        if self._PT_cache is None:
            P = self._P
            self._PT_cache = P.T.tocsr() if _is_sparse(P) else np.ascontiguousarray(P.T)
        return self._PT_cache

    # ------------------------------------------------------------------ checks
    def row_tolerance(self, atol: float = 1e-8) -> np.ndarray | float:
        """Per-row tolerance on ``|sum_j T(j|s,a) - 1|``: ``max(atol, 4 eps n)``.

        ``eps`` is the machine epsilon of the table as given (float32: 1.2e-7) and
        ``n`` the row's number of non-zeros, the rounding a normalised row of that
        dtype can carry; for float64 input this is ``atol`` (1e-8) for any n < 1e7.
        """
        P = self._P
        n = np.diff(P.indptr) if _is_sparse(P) else np.count_nonzero(P, axis=1)
        return np.maximum(atol, 4.0 * self._input_eps * np.maximum(n, 1))

    def validate(self, atol: float = 1e-8) -> None:
        """Raise MDPValidationError naming the first offending (s, a) row or state."""
        S, A = self.n_states, self.n_actions
        P = self._P
        data = P.data if _is_sparse(P) else P
        if not np.all(np.isfinite(data)):
            bad = self._first_bad_row(lambda rows: ~np.isfinite(rows).all(axis=1))
            raise MDPValidationError(f"transitions contain non-finite values at (s={bad // A}, a={bad % A})")
        if (data < 0).any():
            bad = self._first_bad_row(lambda rows: (rows < 0).any(axis=1))
            raise MDPValidationError(
                f"transitions contain negative probabilities at (s={bad // A}, a={bad % A})")
        sums = np.asarray(P.sum(axis=1, dtype=np.float64)).reshape(-1)
        tol = self.row_tolerance(atol)
        off = np.abs(sums - 1.0) > tol
        if off.any():
            i = int(np.argmax(off))
            raise MDPValidationError(
                f"transition row T(.|s={i // A}, a={i % A}) (row {i}) sums to {sums[i]:.12g}, not 1 "
                f"({int(off.sum())} of {S * A} rows are off by more than their tolerance; this row's is "
                f"{tol[i]:.3g} = max(atol={atol}, 4 eps n) for eps={self._input_eps:.3g})")
        if not np.all(np.isfinite(self.initial)) or (self.initial < 0).any():
            bad = int(np.flatnonzero(~np.isfinite(self.initial) | (self.initial < 0))[0])
            raise MDPValidationError(
                f"initial distribution has negative or non-finite entries (first at s={bad}: "
                f"{self.initial[bad]})")
        init_tol = max(atol, 4.0 * float(np.finfo(self.initial.dtype).eps) * np.sqrt(S))
        if abs(self.initial.sum(dtype=np.float64) - 1.0) > init_tol:
            raise MDPValidationError(f"initial distribution sums to {self.initial.sum():.12g}, not 1")

    def _first_bad_row(self, pred) -> int:
        P = self._P
        if _is_sparse(P):
            # Map offending data entries back to their rows.
            row_of = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
            vals = P.data[:, None]
            bad = np.nonzero(pred(vals))[0]
            return int(row_of[bad[0]])
        return int(np.nonzero(pred(P))[0][0])

    # --------------------------------------------------------------- operators
    @property
    def is_sparse(self) -> bool:
        return _is_sparse(self._P)

    @property
    def transition_matrix(self):
        """The ``(S*A, S)`` operator (dense ndarray or CSR)."""
        return self._P

    @property
    def nnz(self) -> int:
        return int(self._P.nnz) if self.is_sparse else int(np.count_nonzero(self._P))

    def dense_transitions(self) -> np.ndarray:
        """``(S, A, S)`` array; refuses above 5e7 entries (use the sparse operator)."""
        S, A = self.n_states, self.n_actions
        if self._dense is not None:
            return self._dense
        if S * A * S > 5e7:
            raise MemoryError(f"dense (S, A, S) tensor would have {S * A * S:.3g} entries")
        return np.asarray(self._P.todense()).reshape(S, A, S)

    def expect_next(self, values: np.ndarray) -> np.ndarray:
        """``E[V(s') | s, a]`` for ``V`` of shape ``(S,)`` -> ``(S, A)``."""
        return (self._P @ values).reshape(self.n_states, self.n_actions)

    def push_forward(self, sa_mass: np.ndarray) -> np.ndarray:
        """``sum_{s,a} x(s,a) T(s'|s,a)`` for ``x`` of shape ``(S, A)`` -> ``(S,)``."""
        return self._PT @ sa_mass.reshape(-1)

    def successors(self, s: int, a: int):
        """(next_states, probabilities) of ``(s, a)``."""
        row = s * self.n_actions + a
        P = self._P
        if self.is_sparse:
            lo, hi = P.indptr[row], P.indptr[row + 1]
            return P.indices[lo:hi].copy(), P.data[lo:hi].copy()
        nz = np.nonzero(P[row])[0]
        return nz, P[row, nz]

    def is_deterministic(self, atol: float = 1e-12) -> bool:
        P = self._P
        if self.is_sparse:
            return bool(np.all(np.abs(P.max(axis=1).toarray().reshape(-1) - 1.0) <= atol))
        return bool(np.all(np.abs(P.max(axis=1) - 1.0) <= atol))

    # ----------------------------------------------------------------- rewards
    def expected_reward(self, reward: np.ndarray) -> np.ndarray:
        """Broadcast a reward r(s), r(s,a) or r(s,a,s') to ``E_{s'}[r]`` of shape (S, A).

        A ``(S, A, S)`` reward may also be given as a sparse ``(S*A, S)`` matrix
        aligned with the transitions.
        """
        S, A = self.n_states, self.n_actions
        if _is_sparse(reward):
            if reward.shape != (S * A, S):
                raise MDPValidationError(f"sparse reward must have shape ({S * A}, {S}), got {reward.shape}")
            R = sp.csr_matrix(reward)
            if not np.all(np.isfinite(R.data)):
                raise MDPValidationError("reward contains NaN or inf")
            P = self._P if self.is_sparse else sp.csr_matrix(self._P)
            return np.asarray(P.multiply(R).sum(axis=1)).reshape(S, A).astype(self.dtype)
        r = np.asarray(reward, dtype=self.dtype)
        if not np.all(np.isfinite(r)):
            raise MDPValidationError("reward contains NaN or inf")
        if r.shape == (S,):
            return np.broadcast_to(r[:, None], (S, A))
        if r.shape == (S, A):
            return r
        if r.shape == (S, A, S):
            if self.is_sparse:
                return np.asarray(self._P.multiply(r.reshape(S * A, S)).sum(axis=1)).reshape(S, A)
            return np.einsum("ijk,ijk->ij", self._dense, r)
        raise MDPValidationError(
            f"reward has shape {r.shape}; expected ({S},), ({S}, {A}) or ({S}, {A}, {S})")

    # --------------------------------------------------------------- utilities
    def with_(self, **changes) -> TabularMDP:
        """A copy with ``horizon``, ``discount`` or ``initial`` replaced (shares T)."""
        kw = dict(transitions=self._P if self.is_sparse else self._dense, initial=self.initial,
                  horizon=self.horizon, discount=self.discount, n_actions=self.n_actions,
                  dtype=self.dtype)
        kw.update(changes)
        mdp = TabularMDP(validate=False, **kw)
        if "initial" in changes:
            init = mdp.initial
            tol = max(1e-8, 4.0 * float(np.finfo(init.dtype).eps) * np.sqrt(mdp.n_states))
            if not np.all(np.isfinite(init)) or (init < 0).any() or abs(init.sum(dtype=np.float64) - 1.0) > tol:
                raise MDPValidationError("initial distribution must be non-negative and sum to 1")
        return mdp

    def __repr__(self) -> str:
        kind = f"sparse nnz={self.nnz}" if self.is_sparse else "dense"
        return (f"TabularMDP(S={self.n_states}, A={self.n_actions}, horizon={self.horizon}, "
                f"discount={self.discount}, {kind})")
