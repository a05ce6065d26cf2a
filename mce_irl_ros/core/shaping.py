"""Potential shaping (primer §4.5.3) and the decomposability condition (Definition 4.3).

Rewards
-------
A reward may be given as ``(S,)`` (``r(s)`` of the current state), ``(S, A)``,
dense ``(S, A, S)``, a sparse ``(S*A, S)`` matrix (row ``s*A + a``; entries not
stored are zero), or a :class:`RewardTerms` -- the structured form

    R(s, a, s') = sa[s, a] + next_state[s'] + triple(s, a, s')

that represents a potential-shaped reward exactly *everywhere* in O(S*A + nnz)
memory, also off the support of the transitions (what EPIC's canonicalisation
needs; a sparse matrix aligned with ``T`` is only right on the support).

Decomposability
---------------
States ``u, v`` are 1-step linked if some state ``s`` has both among its
successors, under any actions (``T(u|s,a) > 0`` and ``T(v|s,b) > 0``).  "Linked"
is the transitive closure.  ``T`` is decomposable iff all pairs of states are
linked.  Reading of the definition used here: a state that is no state's
successor is linked to nothing, not even itself, so an MDP with such a state is
not decomposable unless ``S == 1`` (a single state is always its own successor).
``only_successors=True`` instead asks the condition only of states that are
somebody's successor (the states Theorem 4.5's conclusion is about).

The linked relation is computed as connected components of the bipartite graph
"source state s -- successor state s'", which takes O(S + nnz) memory; no
``S x S`` matrix is formed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP

__all__ = ["RewardTerms", "as_reward_terms", "potential_shaping", "linked_components",
           "is_decomposable"]


@dataclass
class RewardTerms:
    """``R(s,a,s') = sa[s,a] + next_state[s'] + triple(s,a,s')``; any term may be ``None``.

    ``triple`` is dense ``(S, A, S)`` or sparse ``(S*A, S)`` (zero where not stored).
    """

    n_states: int
    n_actions: int
    sa: np.ndarray | None = None
    next_state: np.ndarray | None = None
    triple: np.ndarray | sp.spmatrix | None = None

    # Linear-space operations (a positively rescaled or negated reward, a sum).
    def __mul__(self, c) -> RewardTerms:
        c = float(c)
        return RewardTerms(self.n_states, self.n_actions,
                           None if self.sa is None else c * np.asarray(self.sa),
                           None if self.next_state is None else c * np.asarray(self.next_state),
                           None if self.triple is None else c * self.triple)

    __rmul__ = __mul__

    def __neg__(self) -> RewardTerms:
        return self * -1.0

    def __add__(self, other) -> RewardTerms:
        if not isinstance(other, RewardTerms):
            return NotImplemented
        if (other.n_states, other.n_actions) != (self.n_states, self.n_actions):
            raise ValueError("cannot add rewards of different (S, A)")

        def plus(x, y):
            if x is None:
                return y
            if y is None:
                return x
            if sp.issparse(x) or sp.issparse(y):
                S, A = self.n_states, self.n_actions
                x = x if sp.issparse(x) else np.asarray(x).reshape(S * A, S)
                y = y if sp.issparse(y) else np.asarray(y).reshape(S * A, S)
                out = x + y
                return sp.csr_matrix(out) if sp.issparse(out) else np.asarray(out)
            return np.asarray(x) + np.asarray(y)

        return RewardTerms(self.n_states, self.n_actions, plus(self.sa, other.sa),
                           plus(self.next_state, other.next_state), plus(self.triple_matrix(),
                                                                         other.triple_matrix()))

    def triple_matrix(self):
        """The triple term as an ``(S*A, S)`` dense array or CSR matrix (or ``None``)."""
        if self.triple is None:
            return None
        S, A = self.n_states, self.n_actions
        if sp.issparse(self.triple):
            return sp.csr_matrix(self.triple)
        return np.asarray(self.triple).reshape(S * A, S)

    def dense(self) -> np.ndarray:
        """``(S, A, S)`` array (small problems only)."""
        S, A = self.n_states, self.n_actions
        if S * A * S > 5e7:
            raise MemoryError(f"dense (S, A, S) reward would have {S * A * S:.3g} entries")
        out = np.zeros((S, A, S))
        if self.sa is not None:
            out += self.sa[:, :, None]
        if self.next_state is not None:
            out += self.next_state[None, None, :]
        M = self.triple_matrix()
        if M is not None:
            out += (M.toarray() if sp.issparse(M) else M).reshape(S, A, S)
        return out

    def at(self, s, a, s_next) -> np.ndarray:
        """Values at (broadcast) index arrays ``(s, a, s')``."""
        s, a, s_next = np.broadcast_arrays(*(np.asarray(x, dtype=np.int64) for x in (s, a, s_next)))
        out = np.zeros(s.shape)
        if self.sa is not None:
            out += self.sa[s, a]
        if self.next_state is not None:
            out += self.next_state[s_next]
        M = self.triple_matrix()
        if M is not None:
            rows = (s * self.n_actions + a).reshape(-1)
            cols = s_next.reshape(-1)
            if sp.issparse(M):
                vals = np.asarray(M[rows, cols]).reshape(s.shape)
            else:
                vals = M[rows, cols].reshape(s.shape)
            out += vals
        return out

    def on_transitions(self, mdp: TabularMDP) -> sp.csr_matrix:
        """CSR ``(S*A, S)`` with the values on the stored pattern of ``mdp``'s transitions."""
        P = sp.csr_matrix(mdp.transition_matrix)
        rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
        vals = self.at(rows // self.n_actions, rows % self.n_actions, P.indices)
        return sp.csr_matrix((vals, P.indices.copy(), P.indptr.copy()), shape=P.shape)

    def expected(self, mdp: TabularMDP) -> np.ndarray:
        """``E_{s'~T}[R(s, a, s')]``, shape ``(S, A)``."""
        S, A = self.n_states, self.n_actions
        out = np.zeros((S, A))
        if self.sa is not None:
            out += self.sa
        if self.next_state is not None:
            out += mdp.expect_next(self.next_state)
        M = self.triple_matrix()
        if M is not None:
            P = mdp.transition_matrix
            if sp.issparse(M) or sp.issparse(P):
                prod = sp.csr_matrix(P).multiply(M) if sp.issparse(P) else sp.csr_matrix(M).multiply(P)
                out += np.asarray(prod.sum(axis=1)).reshape(S, A)
            else:
                out += (P * M).sum(axis=1).reshape(S, A)
        return out


def as_reward_terms(reward, n_states: int | None = None,
                    n_actions: int | None = None) -> RewardTerms:
    """Wrap any supported reward layout as :class:`RewardTerms` (no copy of large parts)."""
    if isinstance(reward, RewardTerms):
        return reward
    if sp.issparse(reward):
        rows, S = reward.shape
        if n_states is not None and n_states != S:
            raise ValueError(f"sparse reward has {S} columns, expected n_states={n_states}")
        A = n_actions if n_actions is not None else rows // S
        if rows != S * A:
            raise ValueError(f"sparse reward has shape {reward.shape}, expected (S*A, S)")
        return RewardTerms(S, A, triple=sp.csr_matrix(reward, dtype=np.float64))
    r = np.asarray(reward, dtype=np.float64)
    if not np.all(np.isfinite(r)):
        raise ValueError("reward contains NaN or inf")
    if r.ndim == 1:
        S = r.shape[0]
        A = 1 if n_actions is None else n_actions
        return RewardTerms(S, A, sa=np.broadcast_to(r[:, None], (S, A)))
    if r.ndim == 2:
        return RewardTerms(r.shape[0], r.shape[1], sa=r)
    if r.ndim == 3 and r.shape[0] == r.shape[2]:
        return RewardTerms(r.shape[0], r.shape[1], triple=r)
    raise ValueError(f"reward has shape {r.shape}; expected (S,), (S, A), (S, A, S) or sparse (S*A, S)")


def potential_shaping(mdp: TabularMDP, reward, potential: np.ndarray, *,
                      discount: float | None = None, output: str = "auto"):
    """``r'(s, a, s') = r(s, a, s') + gamma * phi(s') - phi(s)`` (primer eq. 90 with lambda = 1).

    Parameters
    ----------
    reward: any layout from the module docstring.
    potential: ``phi``, shape ``(S,)``.
    discount: ``gamma``; default ``mdp.discount``.
    output:
        ``"dense"``  -> ``(S, A, S)`` array;
        ``"sparse"`` -> CSR ``(S*A, S)`` on the stored pattern of ``mdp``'s
        transitions (exact for planning -- ``mdp.expected_reward`` accepts it --
        but zero off the support of ``T``);
        ``"terms"``  -> :class:`RewardTerms`, exact everywhere in O(S*A + nnz);
        ``"auto"``   -> dense for a dense MDP, sparse for a sparse one.

    Finite horizons: with a time-independent ``phi`` the shaped return telescopes
    to ``sum_t gamma^t r_t + gamma^H phi(s_H) - phi(s_0)``; the ``phi(s_H)`` term
    acts as a terminal reward, so soft values with ``Q_{H-1} = r`` are *not*
    shaping-invariant at every step.  Exact finite-horizon invariance needs a
    time-dependent potential with ``phi_H = 0``; see
    :func:`~mce_irl_ros.core.envs.unroll_time`.
    """
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount if discount is None else float(discount)
    phi = np.asarray(potential, dtype=np.float64).reshape(-1)
    if phi.shape != (S,):
        raise ValueError(f"potential has shape {np.shape(potential)}, expected ({S},)")
    base = as_reward_terms(reward, S, A)
    if (base.n_states, base.n_actions) != (S, A):
        raise ValueError(f"reward is for S={base.n_states}, A={base.n_actions}; MDP has S={S}, A={A}")
    sa = -np.broadcast_to(phi[:, None], (S, A)) if base.sa is None else base.sa - phi[:, None]
    nxt = gamma * phi if base.next_state is None else base.next_state + gamma * phi
    shaped = RewardTerms(S, A, sa=sa, next_state=nxt, triple=base.triple)
    if output == "auto":
        output = "sparse" if mdp.is_sparse else "dense"
    if output == "terms":
        return shaped
    if output == "dense":
        return shaped.dense()
    if output == "sparse":
        return shaped.on_transitions(mdp)
    raise ValueError(f"output must be 'auto', 'dense', 'sparse' or 'terms', got {output!r}")


def _successor_pairs(mdp: TabularMDP, atol: float):
    """(source_state, successor_state) arrays for every ``T(s'|s,a) > atol``."""
    P = mdp.transition_matrix
    A = mdp.n_actions
    if sp.issparse(P):
        P = sp.csr_matrix(P)
        rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
        keep = P.data > atol
        return rows[keep] // A, P.indices[keep]
    rows, cols = np.nonzero(P > atol)
    return rows // A, cols


def linked_components(mdp: TabularMDP, *, atol: float = 0.0) -> np.ndarray:
    """Labels ``(S,)`` of the "linked" classes of Definition 4.3.

    Two states that are somebody's successors share a label iff they are linked.
    A state that is no state's successor is linked to nothing and gets a label of
    its own.  Labels are ``0..k-1``.
    """
    S = mdp.n_states
    src, dst = _successor_pairs(mdp, atol)
    # Bipartite graph: nodes 0..S-1 are sources, S..2S-1 successors.
    G = sp.coo_matrix((np.ones(len(src), dtype=np.int8), (src, dst + S)), shape=(2 * S, 2 * S)).tocsr()
    from scipy.sparse.csgraph import connected_components  # (lazily: the core stays light)

    _, labels = connected_components(G, directed=False)
    _, out = np.unique(labels[S:], return_inverse=True)
    return out.astype(np.int64)


def is_decomposable(mdp: TabularMDP, *, atol: float = 0.0, only_successors: bool = False) -> bool:
    """Whether ``mdp``'s transitions satisfy the decomposability condition (Definition 4.3).

    ``atol``: probabilities ``<= atol`` count as impossible transitions.
    ``only_successors``: require only the states that are somebody's successor
    to be linked (default: all states, so a never-reached state breaks it).
    """
    S = mdp.n_states
    src, dst = _successor_pairs(mdp, atol)
    is_succ = np.zeros(S, dtype=bool)
    is_succ[dst] = True
    if not only_successors and not is_succ.all():
        return False
    labels = linked_components(mdp, atol=atol)
    return bool(np.unique(labels[is_succ]).size <= 1)
