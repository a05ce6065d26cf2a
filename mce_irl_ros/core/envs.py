"""Tabular benchmark tasks: RiskyPath, gridworlds, a windy cliff, random MDPs.

Every constructor returns a :class:`TabularTask` bundling a
:class:`~mce_irl_ros.core.mdp.TabularMDP`, its ground-truth reward, an optional
feature matrix in which that reward is linear, a name and free-form ``info``.

Conventions
-----------
* A state-only reward ``r`` of shape ``(S,)`` is ``r(s)`` of the *current* state
  (the broadcasting :meth:`TabularMDP.expected_reward` applies, and the one
  seals' tabular environments use).
* Grid cell ``(x, y)`` is state ``y * width + x``; ``x`` is the column, ``y`` the row.
* Large transition models are built directly as CSR ``(S*A, S)`` matrices; no
  ``(S, A, S)`` tensor is formed unless a dense MDP is asked for.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP

__all__ = [
    "TabularTask",
    "risky_path",
    "gridworld",
    "windy_cliff",
    "random_mdp",
    "two_state_cycle",
    "single_state",
    "unroll_time",
    "GRID_ACTIONS",
]

#: Action index -> (dx, dy) for the grid worlds; index 4 (stay) exists only with ``stay_action``.
GRID_ACTIONS = ((0, -1), (1, 0), (0, 1), (-1, 0), (0, 0))
GRID_ACTION_NAMES = ("up", "right", "down", "left", "stay")

# Above this many (S, A, S) entries the "auto" choice builds a sparse MDP.
_DENSE_LIMIT = 2_000_000


@dataclass
class TabularTask:
    """An MDP with its ground-truth reward.

    Attributes
    ----------
    mdp: the dynamics, initial distribution, horizon and discount.
    reward: ground-truth reward, ``(S,)`` or ``(S, A)``.
    features: ``(S, d)`` or ``(S, A, d)`` feature matrix, or ``None``; when given,
        ``reward == features @ info["theta"]`` (where ``theta`` is known).
    name: short identifier.
    info: task-specific extras (grid shape, special states, true parameters, ...).
    """

    mdp: TabularMDP
    reward: np.ndarray
    features: np.ndarray | None
    name: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return self.mdp.n_states

    @property
    def n_actions(self) -> int:
        return self.mdp.n_actions


def _want_sparse(sparse: bool | None, S: int, A: int) -> bool:
    if sparse is None:
        return S * A * S > _DENSE_LIMIT
    return bool(sparse)


def _csr_from_triplets(rows, cols, vals, S: int, A: int) -> sp.csr_matrix:
    """CSR ``(S*A, S)`` from (row, col, value) triplets; duplicates are summed."""
    P = sp.csr_matrix((np.asarray(vals, dtype=np.float64),
                       (np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64))),
                      shape=(S * A, S))
    P.sum_duplicates()
    P.sort_indices()
    return P


def _make_mdp(P: sp.csr_matrix, S: int, A: int, initial, horizon, discount, sparse) -> TabularMDP:
    if _want_sparse(sparse, S, A):
        return TabularMDP(P, initial, horizon=horizon, discount=discount, n_actions=A)
    return TabularMDP(P.toarray().reshape(S, A, S), initial, horizon=horizon, discount=discount)


def _one_hot(i: int, n: int) -> np.ndarray:
    v = np.zeros(n)
    v[i] = 1.0
    return v


# ----------------------------------------------------------------- RiskyPath
def risky_path(horizon: int | None = 5, discount: float = 1.0) -> TabularTask:
    """RiskyPath (primer Figure 1; seals ``RiskyPath-v0``).

    States ``s0..s3``, actions ``0`` (safe) and ``1`` (risky), start in ``s0``:

    * ``s0 --0--> s1`` surely; ``s0 --1--> s2`` or ``s3`` with probability 1/2 each;
    * ``s1 --0--> s2`` surely; ``s1 --1--> s1`` (waits);
    * ``s2`` (goal) and ``s3`` (the low-reward outcome) are absorbing.

    State reward ``r = (0, 0, 1, -100)`` and horizon 5, as in seals (whose tabular
    environments are undiscounted).  The safe path has the higher expected
    return; the shortcut reaches the goal sooner half of the time, which is what
    fools models that ignore the dynamics' stochasticity (ME IRL, primer §3.3).
    Features are one-hot states, so ``theta == reward``.
    """
    S, A = 4, 2
    T = np.zeros((S, A, S))
    T[0, 0, 1] = 1.0
    T[0, 1, 2] = 0.5
    T[0, 1, 3] = 0.5
    T[1, 0, 2] = 1.0
    T[1, 1, 1] = 1.0
    T[2, :, 2] = 1.0
    T[3, :, 3] = 1.0
    reward = np.array([0.0, 0.0, 1.0, -100.0])
    mdp = TabularMDP(T, _one_hot(0, S), horizon=horizon, discount=discount)
    return TabularTask(mdp, reward, np.eye(S), "risky_path",
                       {"theta": reward.copy(), "safe_action": 0, "risky_action": 1,
                        "goal": 2, "trap": 3})


# ----------------------------------------------------------------- grids
def _grid_transitions(width: int, height: int, moves: Sequence, slip: float, boundary: str,
                      wind: float = 0.0, wind_dir=(0, 0)):
    """Triplets of the grid dynamics, vectorised over cells.

    With probability ``1 - slip`` the chosen move happens, otherwise one of the
    *other* moves (uniformly).  Then, with probability ``wind``, the agent is
    pushed one more cell along ``wind_dir``.  ``boundary="clip"``: moves into a
    wall leave that coordinate unchanged; ``"wrap"``: the grid is a torus.
    """
    S = width * height
    A = len(moves)
    xs = np.tile(np.arange(width), height)
    ys = np.repeat(np.arange(height), width)
    s_idx = np.arange(S)

    def step(x, y, dx, dy):
        if boundary == "wrap":
            return (x + dx) % width, (y + dy) % height
        return np.clip(x + dx, 0, width - 1), np.clip(y + dy, 0, height - 1)

    rows, cols, vals = [], [], []
    for a in range(A):
        if A == 1:
            outcome = [(a, 1.0)]
        else:
            outcome = [(b, (1.0 - slip) if b == a else slip / (A - 1)) for b in range(A)]
        for b, pb in outcome:
            if pb <= 0.0:
                continue
            nx, ny = step(xs, ys, *moves[b])
            for blown, pw in ((False, 1.0 - wind), (True, wind)):
                if pw <= 0.0:
                    continue
                fx, fy = step(nx, ny, *wind_dir) if blown else (nx, ny)
                rows.append(s_idx * A + a)
                cols.append(fy * width + fx)
                vals.append(np.full(S, pb * pw))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def gridworld(
    width: int = 5,
    height: int = 5,
    stay_action: bool = True,
    slip: float = 0.0,
    reward: np.ndarray | None = None,
    *,
    goal: int | Sequence[int] | None = None,
    start: int | Sequence[int] | None = 0,
    horizon: int | None = None,
    discount: float = 0.9,
    boundary: str = "clip",
    sparse: bool | None = None,
) -> TabularTask:
    """A ``width x height`` grid with moves up/right/down/left (and ``stay``).

    Parameters
    ----------
    stay_action: add action 4 (stay put).
    slip: probability that the chosen move is replaced by a uniformly random
        *other* action (so each action's intended move has probability ``1-slip``).
    reward: ``(S,)`` or ``(S, A)`` ground truth; default ``+1`` in ``goal``
        (default the far corner ``(width-1, height-1)``), ``0`` elsewhere.
    start: initial state index, ``(x, y)`` tuple, or ``None`` for uniform.
    boundary: ``"clip"`` (walls: a move into a wall stays put) or ``"wrap"`` (torus).
        Note for :func:`~mce_irl_ros.core.shaping.is_decomposable`: wall clipping
        creates self-transitions at the border, which 1-step-links neighbouring
        cells of both checkerboard colours; the primer's checkerboard argument
        (§4.5.5) holds exactly for the torus with even width and height.
    sparse: force a sparse (CSR) or dense MDP; default by size.

    Features are one-hot states, so ``theta == reward`` for the default reward.
    """
    if width < 1 or height < 1:
        raise ValueError(f"grid must be at least 1x1, got {width}x{height}")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be in [0, 1], got {slip}")
    if boundary not in ("clip", "wrap"):
        raise ValueError(f"boundary must be 'clip' or 'wrap', got {boundary!r}")
    moves = GRID_ACTIONS if stay_action else GRID_ACTIONS[:4]
    S, A = width * height, len(moves)
    rows, cols, vals = _grid_transitions(width, height, moves, slip, boundary)
    P = _csr_from_triplets(rows, cols, vals, S, A)

    def as_state(c):
        if isinstance(c, (tuple, list, np.ndarray)):
            return int(c[1]) * width + int(c[0])
        return int(c)

    if start is None:
        init = np.full(S, 1.0 / S)
    else:
        init = _one_hot(as_state(start), S)
    mdp = _make_mdp(P, S, A, init, horizon, discount, sparse)
    goal_state = as_state(goal) if goal is not None else S - 1
    if reward is None:
        reward = np.zeros(S)
        reward[goal_state] = 1.0
        theta = reward.copy()
    else:
        reward = np.asarray(reward, dtype=np.float64)
        theta = reward.copy() if reward.shape == (S,) else None
    info = {"width": width, "height": height, "goal": goal_state, "boundary": boundary,
            "slip": slip, "action_names": GRID_ACTION_NAMES[:A], "moves": moves}
    if theta is not None:
        info["theta"] = theta
    return TabularTask(mdp, reward, np.eye(S), f"gridworld{width}x{height}", info)


def windy_cliff(
    width: int = 7,
    height: int = 4,
    wind: float = 0.2,
    *,
    rew_default: float = -1.0,
    rew_goal: float = 10.0,
    rew_cliff: float = -100.0,
    horizon: int | None = 20,
    discount: float = 0.95,
    sparse: bool | None = None,
) -> TabularTask:
    """Cliff walking with wind blowing towards the cliff.

    Row ``y = 0`` is ``S C C ... C G``: start at ``(0, 0)``, goal at
    ``(width-1, 0)``, the cells between are the cliff.  Actions are the four
    moves (walls clip).  After the move, with probability ``wind`` the agent is
    pushed one further row towards the cliff (``y - 1``).  A cliff cell has
    reward ``rew_cliff`` and every action there returns the agent to the start;
    the goal is absorbing with reward ``rew_goal`` per step; all other cells cost
    ``rew_default``.

    Features are the indicators ``(ordinary, cliff, goal)``, so
    ``reward == features @ info["theta"]`` with ``theta = (rew_default, rew_cliff, rew_goal)``.
    """
    if width < 3 or height < 2:
        raise ValueError(f"windy_cliff needs width >= 3 and height >= 2, got {width}x{height}")
    if not 0.0 <= wind <= 1.0:
        raise ValueError(f"wind must be in [0, 1], got {wind}")
    moves = GRID_ACTIONS[:4]
    S, A = width * height, 4
    start, goal = 0, width - 1
    cliff = np.arange(1, width - 1)
    rows, cols, vals = _grid_transitions(width, height, moves, 0.0, "clip",
                                         wind=wind, wind_dir=(0, -1))
    # Replace the rows of cliff cells (-> start) and of the goal (absorbing).
    special = np.concatenate([cliff, [goal]])
    keep = ~np.isin(rows // A, special)
    rows, cols, vals = rows[keep], cols[keep], vals[keep]
    sp_rows = (special[:, None] * A + np.arange(A)[None, :]).reshape(-1)
    sp_cols = np.repeat(np.where(special == goal, goal, start), A)
    rows = np.concatenate([rows, sp_rows])
    cols = np.concatenate([cols, sp_cols])
    vals = np.concatenate([vals, np.ones(len(sp_rows))])
    P = _csr_from_triplets(rows, cols, vals, S, A)
    mdp = _make_mdp(P, S, A, _one_hot(start, S), horizon, discount, sparse)
    kind = np.zeros(S, dtype=int)
    kind[cliff] = 1
    kind[goal] = 2
    features = np.eye(3)[kind]
    theta = np.array([rew_default, rew_cliff, rew_goal], dtype=np.float64)
    reward = features @ theta
    return TabularTask(mdp, reward, features, f"windy_cliff{width}x{height}",
                       {"width": width, "height": height, "start": start, "goal": goal,
                        "cliff": cliff, "wind": wind, "theta": theta,
                        "action_names": GRID_ACTION_NAMES[:4]})


# ----------------------------------------------------------------- random MDPs
def _distinct_columns(rng: np.random.Generator, n_rows: int, n_cols: int, k: int) -> np.ndarray:
    """``(n_rows, k)`` sorted distinct integers in ``[0, n_cols)`` per row, uniformly.

    Robert Floyd's subset sampling, vectorised over rows: O(n_rows * k^2) time,
    O(n_rows * k) memory.
    """
    out = np.empty((n_rows, k), dtype=np.int64)
    for i, j in enumerate(range(n_cols - k, n_cols)):
        t = rng.integers(0, j + 1, size=n_rows)
        if i:
            dup = (out[:, :i] == t[:, None]).any(axis=1)
            t = np.where(dup, j, t)
        out[:, i] = t
    out.sort(axis=1)
    return out


def random_mdp(
    n_states: int = 10,
    n_actions: int = 3,
    branching: int = 2,
    seed: int = 0,
    horizon: int | None = None,
    discount: float = 0.9,
    sparse: bool | None = None,
    reward_kind: str = "state",
    *,
    n_features: int | None = None,
    dirichlet_alpha: float = 1.0,
    initial: str = "random",
) -> TabularTask:
    """A seeded random MDP.

    Each ``(s, a)`` has ``branching`` distinct successors chosen uniformly, with
    probabilities drawn from ``Dirichlet(dirichlet_alpha)``.  The transitions are
    built directly as CSR ``(S*A, S)`` (``S*A*branching`` non-zeros), so
    ``n_states=100_000, n_actions=8, branching=8`` takes about a second.

    Parameters
    ----------
    sparse: ``None`` picks sparse above ~2e6 dense entries.
    reward_kind: ``"state"`` -> reward ``(S,)``; ``"state_action"`` -> ``(S, A)``.
    n_features: if given, features are standard normal, ``(S, d)`` or
        ``(S, A, d)`` by ``reward_kind``, and the reward is ``features @ theta``
        with ``theta ~ N(0, I)`` (stored in ``info["theta"]``); otherwise the
        reward is i.i.d. standard normal and ``features`` is ``None``.
    initial: ``"random"`` (Dirichlet(1) over states), ``"uniform"`` or ``"first"``.
    """
    S, A, k = int(n_states), int(n_actions), int(branching)
    if S < 1 or A < 1:
        raise ValueError(f"need n_states >= 1 and n_actions >= 1, got {S}, {A}")
    if not 1 <= k <= S:
        raise ValueError(f"branching must be in [1, n_states={S}], got {k}")
    if reward_kind not in ("state", "state_action"):
        raise ValueError(f"reward_kind must be 'state' or 'state_action', got {reward_kind!r}")
    rng = np.random.default_rng(seed)
    cols = _distinct_columns(rng, S * A, S, k)
    probs = rng.gamma(dirichlet_alpha, size=(S * A, k))
    probs /= probs.sum(axis=1, keepdims=True)
    indptr = np.arange(0, S * A * k + 1, k, dtype=np.int64)
    P = sp.csr_matrix((probs.reshape(-1), cols.reshape(-1), indptr), shape=(S * A, S))

    if initial == "random":
        init = rng.gamma(1.0, size=S)
        init /= init.sum()
    elif initial == "uniform":
        init = np.full(S, 1.0 / S)
    elif initial == "first":
        init = _one_hot(0, S)
    else:
        raise ValueError(f"initial must be 'random', 'uniform' or 'first', got {initial!r}")

    shape = (S,) if reward_kind == "state" else (S, A)
    info: dict[str, Any] = {"seed": seed, "branching": k, "reward_kind": reward_kind}
    if n_features:
        features = rng.standard_normal(shape + (int(n_features),))
        theta = rng.standard_normal(int(n_features))
        reward = features @ theta
        info["theta"] = theta
    else:
        features = None
        reward = rng.standard_normal(shape)
    if _want_sparse(sparse, S, A):
        mdp = TabularMDP(P, init, horizon=horizon, discount=discount, n_actions=A)
    else:
        mdp = TabularMDP(P.toarray().reshape(S, A, S), init, horizon=horizon, discount=discount)
    return TabularTask(mdp, reward, features, f"random_mdp_S{S}_A{A}_b{k}_seed{seed}", info)


# ----------------------------------------------------------------- tiny MDPs
def two_state_cycle(self_loops: bool = False, horizon: int | None = None,
                    discount: float = 0.9) -> TabularTask:
    """Two states that swap each step (primer §4.5.5, not decomposable).

    Without ``self_loops`` there is one action, ``0 -> 1 -> 0 -> ...``.  With
    ``self_loops`` action 0 switches and action 1 stays, which makes the
    dynamics decomposable.  Reward ``(0, 1)``; start in state 0.
    """
    if self_loops:
        T = np.zeros((2, 2, 2))
        T[0, 0, 1] = T[1, 0, 0] = 1.0
        T[0, 1, 0] = T[1, 1, 1] = 1.0
    else:
        T = np.zeros((2, 1, 2))
        T[0, 0, 1] = T[1, 0, 0] = 1.0
    reward = np.array([0.0, 1.0])
    mdp = TabularMDP(T, _one_hot(0, 2), horizon=horizon, discount=discount)
    return TabularTask(mdp, reward, np.eye(2), "two_state_cycle" + ("_self_loops" if self_loops else ""),
                       {"theta": reward.copy()})


def single_state(rewards: Sequence[float] = (0.0, 1.0), horizon: int | None = None,
                 discount: float = 0.9) -> TabularTask:
    """One state, ``len(rewards)`` actions that all loop back (primer Remark 4.1).

    The reward is ``(S, A) = (1, A)``.  Its soft advantage is ``r(a) - logsumexp(r)``
    (infinite horizon) for any discount.
    """
    r = np.asarray(rewards, dtype=np.float64).reshape(1, -1)
    A = r.shape[1]
    T = np.ones((1, A, 1))
    mdp = TabularMDP(T, np.ones(1), horizon=horizon, discount=discount)
    return TabularTask(mdp, r, None, "single_state", {})


# ----------------------------------------------------------------- time unrolling
def unroll_time(mdp: TabularMDP) -> TabularMDP:
    """The finite-horizon MDP with time folded into the state.

    State ``t * S + s`` (``t = 0..H``) is ``s`` at time ``t``; every transition
    goes from layer ``t`` to layer ``t + 1`` and layer ``H`` is absorbing.  The
    horizon and discount are kept, the initial distribution sits on layer 0.
    A time-dependent quantity ``x_t(s)`` becomes a stationary one on the
    unrolled states, e.g. a potential with ``phi_H = 0`` for exact finite-horizon
    shaping (see ``tests/core/test_shaping.py``).  Always sparse.
    """
    if mdp.horizon is None:
        raise ValueError("unroll_time needs a finite horizon")
    H, S, A = mdp.horizon, mdp.n_states, mdp.n_actions
    P = sp.csr_matrix(mdp.transition_matrix)
    P.eliminate_zeros()
    coo = P.tocoo()
    rows, cols, vals = [], [], []
    for t in range(H):
        rows.append(coo.row + t * S * A)
        cols.append(coo.col + (t + 1) * S)
        vals.append(coo.data)
    last = np.arange(S * A) + H * S * A
    rows.append(last)
    cols.append(H * S + last % (S * A) // A)
    vals.append(np.ones(S * A))
    Sx = (H + 1) * S
    Px = _csr_from_triplets(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), Sx, A)
    init = np.zeros(Sx)
    init[:S] = mdp.initial
    return TabularMDP(Px, init, horizon=H, discount=mdp.discount, n_actions=A)
