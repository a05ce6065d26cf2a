"""For tabular learners: the spec's state grid (bounds given, or taken from the data), its
action discretisation, and ``T(s'|s,a)`` estimated from the data (counts) for a robot the
project has no simulator of.

The grid is the tasks' :class:`~mce_irl_ros.tasks.grid.GridDiscretiser` (2-D, over the state
dimensions ``tabular.dims``); actions are ``king_moves`` (a 2-D command in ``[-1, 1]^2`` ->
the nearest of the 9 king moves, the point mass's rule; scale the command in the spec) or
``index`` (the action is already ``[a]``).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.io.bag import TransitionColumns
from mce_irl_ros.io.sources.report import grid_bounds
from mce_irl_ros.io.sources.spec import SpecError, TabularSpec
from mce_irl_ros.tasks.grid import GridDiscretiser
from mce_irl_ros.tasks.point_mass import N_ACTIONS, action_index

__all__ = ["grid_bounds", "discretiser", "discrete_actions", "mdp_from_data"]


def discretiser(tab: TabularSpec, cols: TransitionColumns) -> GridDiscretiser:
    """The grid of ``tab`` (2-D)."""
    if len(tab.dims) != 2:
        raise SpecError("tabular.dims", f"the grid is 2-D: give two state dimensions, got "
                                        f"{list(tab.dims)}")
    low, high, _ = grid_bounds(tab, cols)
    return GridDiscretiser(low, high, tab.bins)


def discrete_actions(tab: TabularSpec, actions: np.ndarray) -> tuple[np.ndarray, int]:
    """``(index per row (-1 = unusable), number of actions)``."""
    a = np.asarray(actions, dtype=np.float64)
    finite = np.all(np.isfinite(a), axis=1) if a.ndim == 2 else np.isfinite(a)
    if tab.actions == "king_moves":
        if a.ndim != 2 or a.shape[1] != 2:
            raise SpecError("tabular.actions", f"king_moves needs 2-D actions, got {a.shape}")
        idx = np.full(a.shape[0], -1, dtype=np.int64)
        idx[finite] = action_index(np.clip(a[finite], -1.0, 1.0))
        return idx, N_ACTIONS
    if tab.actions == "index":
        v = a.reshape(a.shape[0], -1)[:, 0]
        ok = finite & (v >= 0) & (v == np.round(np.where(finite, v, 0)))
        idx = np.where(ok, np.where(ok, v, 0).astype(np.int64), -1)
        return idx, int(idx.max()) + 1 if idx.size and idx.max() >= 0 else 0
    raise SpecError("tabular.actions", f"{tab.actions!r} gives no discrete actions")


def mdp_from_data(cols: TransitionColumns, disc: GridDiscretiser, actions: np.ndarray,
                  n_actions: int, *, dims=(0, 1), horizon: int | None = None,
                  discount: float = 1.0) -> tuple[TabularMDP, np.ndarray]:
    """``T(s'|s,a)`` as the observed frequencies (a pair never seen stays in its cell) and the
    start distribution from the episodes' first states; returns ``(mdp, counts (S, A))``."""
    dims = list(dims)
    s = disc.index(cols.state[:, dims])
    s2 = disc.index(cols.next_state[:, dims])
    ok = actions >= 0
    S, A = disc.n_states, int(n_actions)
    rows = s[ok] * A + actions[ok]
    counts = np.bincount(rows, minlength=S * A).astype(np.float64)
    unseen = np.flatnonzero(counts == 0)
    r = np.concatenate([rows, unseen])
    c = np.concatenate([s2[ok], unseen // A])
    P = sp.csr_matrix((np.ones(r.shape[0]), (r, c)), shape=(S * A, S))
    P = sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P
    first = cols.step == 0
    d0 = np.bincount(s[first], minlength=S).astype(np.float64)
    d0 = d0 / d0.sum() if d0.sum() > 0 else np.full(S, 1.0 / S)
    return (TabularMDP(sp.csr_matrix(P), d0, horizon=horizon, discount=discount, n_actions=A),
            counts.reshape(S, A))
