"""Position grid of a task and a simulated estimate of T(s' | s, a) on it.

``GridDiscretiser`` maps positions to cells (flat index ``s = iy * nx + ix``, so
``values.reshape(ny, nx)`` is an image with y along the rows).
``estimate_transitions`` builds a sparse :class:`~mce_irl_ros.core.mdp.TabularMDP`
by *simulating the MJCF model*: for each cell and discrete action it samples
start positions uniformly in the free part of the cell, runs one control step of
the real physics (noise and pit included, via ``mujoco.rollout``) and counts the
destination cells.

A task here is one with a position grid in :mod:`mce_irl_ros.tasks.registry` (the point mass):
it has ``n_actions``, ``discrete_velocities``, ``free_space``, ``in_region``,
``sample_start``, ``simulate_batch``, ``reward_at`` and ``spec``. The ``task`` /
``discretiser`` arguments default to the registry's default task and its default grid.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.tasks import registry

__all__ = [
    "GridDiscretiser", "TransitionEstimate", "estimate_transitions", "true_reward_on_grid",
    "default_discretiser", "task_spec", "DEFAULT_BINS",
]

#: The default task's grid bins.
DEFAULT_BINS = registry.default().grid.bins


class GridDiscretiser:
    """Uniform grid over the rectangle ``[low, high]`` with ``bins`` cells per axis.

    Positions outside the rectangle are clipped to the border cells.
    """

    def __init__(self, low: Sequence[float], high: Sequence[float], bins: int | Sequence[int]):
        self.low = np.asarray(low, dtype=np.float64).reshape(2)
        self.high = np.asarray(high, dtype=np.float64).reshape(2)
        b = np.broadcast_to(np.asarray(bins), (2,))
        if np.any(b < 1) or not np.all(np.asarray(b) == np.round(b)):
            raise ValueError(f"bins must be positive ints, got {bins!r}")
        if not np.all(self.high > self.low):
            raise ValueError(f"need high > low, got low={self.low}, high={self.high}")
        self.bins = tuple(int(x) for x in b)
        self.nx, self.ny = self.bins
        self.cell_size = (self.high - self.low) / np.asarray(self.bins)

    @property
    def n_states(self) -> int:
        return self.nx * self.ny

    def cell_of(self, points) -> np.ndarray:
        """Integer ``(ix, iy)`` of points ``(..., 2)`` (clipped), shape ``(..., 2)``."""
        p = np.asarray(points, dtype=np.float64)
        ij = np.floor((p - self.low) / self.cell_size).astype(np.int64)
        return np.clip(ij, 0, np.asarray(self.bins) - 1)

    def ravel(self, ix, iy) -> np.ndarray:
        return np.asarray(iy) * self.nx + np.asarray(ix)

    def unravel(self, s) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(s)
        return s % self.nx, s // self.nx

    def index(self, points) -> np.ndarray:
        """Flat cell index of points ``(..., 2)`` -> ``(...)``."""
        ij = self.cell_of(points)
        return self.ravel(ij[..., 0], ij[..., 1])

    __call__ = index

    def centres(self) -> np.ndarray:
        """``(S, 2)`` cell centres in flat-index order."""
        ix, iy = self.unravel(np.arange(self.n_states))
        return self.low + (np.stack([ix, iy], axis=-1) + 0.5) * self.cell_size

    def centre(self, s) -> np.ndarray:
        """Centre(s) of cell index/indices ``s`` (the inverse map)."""
        ix, iy = self.unravel(s)
        return self.low + (np.stack([ix, iy], axis=-1) + 0.5) * self.cell_size

    def bounds(self, s) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` corners of cell(s) ``s``."""
        ix, iy = self.unravel(s)
        lo = self.low + np.stack([ix, iy], axis=-1) * self.cell_size
        return lo, lo + self.cell_size

    def spec(self) -> dict:
        return {"bins": list(self.bins), "low": self.low.tolist(), "high": self.high.tolist()}

    def __repr__(self) -> str:
        return f"GridDiscretiser(low={self.low.tolist()}, high={self.high.tolist()}, bins={self.bins})"


def default_discretiser() -> GridDiscretiser:
    """The default task's default grid (the point mass: 12 x 12 cells over [-1, 1]^2, cell 1/6:
    its layout is aligned with it)."""
    return registry.default().make_discretiser()


def _default_task() -> Any:
    return registry.default().make()


@dataclass
class TransitionEstimate:
    """Side information of :func:`estimate_transitions` (``return_info=True``)."""

    counts: sp.csr_matrix          # (S*A, S) raw destination counts (absorbing rows: 1)
    pit_cells: np.ndarray          # (S,) bool, absorbing
    blocked_cells: np.ndarray      # (S,) bool, no free space (inside walls), absorbing + unreachable
    free_fraction: np.ndarray      # (S,) fraction of the cell where the sphere centre may be
    samples_per_pair: int
    n_simulated: int
    seconds: float
    extras: dict = field(default_factory=dict)


def _sample_free_in_cell(task, disc, s: int, n: int, rng, max_tries: int = 64):
    lo, hi = disc.bounds(s)
    out = np.empty((0, 2))
    drawn = kept = 0
    for _ in range(max_tries):
        cand = rng.uniform(lo, hi, size=(max(4 * n, 64), 2))
        ok = task.free_space(cand)
        drawn += len(cand)
        kept += int(ok.sum())
        out = np.concatenate([out, cand[ok]])
        if len(out) >= n:
            return out[:n], kept / drawn
        if drawn >= 256 and kept == 0:
            break
    return (out[:n] if len(out) >= n else None), kept / max(drawn, 1)


def estimate_transitions(
    task: Any = None,
    discretiser: GridDiscretiser | None = None,
    *,
    samples_per_pair: int = 32,
    seed: int | None = 0,
    horizon: int | None = None,
    discount: float = 1.0,
    initial_velocity: str = "previous_action",
    n_initial_samples: int = 4096,
    return_info: bool = False,
):
    """Estimate ``T(s' | s, a)`` on the grid by simulating one control step of the MJCF model.

    For every non-absorbing cell and discrete action, ``samples_per_pair`` start
    positions are drawn uniformly in the cell's free space (where the sphere fits
    between the walls).  The start velocity is what the dynamics leave after a
    control step: the command of a uniformly random previous action
    (``initial_velocity="previous_action"``; the velocity servo tracks commands to
    within ~1 %), or ``"zero"``.  One control step is simulated with the task's
    noise and pit rule and the destination cells are counted.

    Pit-absorbing structure, consistent with the physics (a fallen mass is frozen
    until the episode ends): cells whose centre lies in the pit have
    ``T(s | s, a) = 1`` for every action, and a sample that fell is counted in the
    pit cell it entered (the nearest pit cell if the grid is not aligned with the
    pit).  Cells without free space (inside walls) are unreachable and get
    self-loops too.

    Returns a sparse ``TabularMDP`` (``horizon`` defaults to the task's episode
    length; ``initial`` is the start-cell distribution of ``task.reset``), or
    ``(mdp, TransitionEstimate)`` with ``return_info=True``.
    """
    task = _default_task() if task is None else task
    disc = default_discretiser() if discretiser is None else discretiser
    if samples_per_pair < 1:
        raise ValueError(f"samples_per_pair must be >= 1, got {samples_per_pair}")
    if initial_velocity not in ("previous_action", "zero"):
        raise ValueError(f"initial_velocity must be 'previous_action' or 'zero', got {initial_velocity!r}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    S, A, n = disc.n_states, task.n_actions, int(samples_per_pair)
    centres = disc.centres()
    pit_cells = task.in_region("pit", centres)
    blocked = np.zeros(S, dtype=bool)
    free_frac = np.zeros(S)

    sim_cells, starts = [], []
    for s in range(S):
        if pit_cells[s]:
            continue
        pts, frac = _sample_free_in_cell(task, disc, s, n * A, rng)
        free_frac[s] = frac
        if pts is None:
            blocked[s] = True
            continue
        sim_cells.append(s)
        starts.append(pts.reshape(A, n, 2))
    sim_cells = np.asarray(sim_cells, dtype=np.int64)
    pos = np.stack(starts) if starts else np.zeros((0, A, n, 2))  # (C, A, n, 2)
    C = len(sim_cells)
    vels = task.discrete_velocities
    cmd = np.broadcast_to(vels[None, :, None, :], (C, A, n, 2))
    if initial_velocity == "previous_action":
        v0 = vels[rng.integers(0, A, size=(C, A, n))]
    else:
        v0 = np.zeros((C, A, n, 2))
    final, fell, _ = task.simulate_batch(pos.reshape(-1, 2), v0.reshape(-1, 2), cmd.reshape(-1, 2), rng)
    dest = disc.index(final)
    if fell.any():
        pit_idx = np.nonzero(pit_cells)[0]
        if pit_idx.size == 0:
            raise ValueError("the mass fell into the pit but no grid cell centre lies in the pit; "
                             "use a finer grid")
        off = fell & ~pit_cells[dest]
        if off.any():
            d2 = ((final[off, None, :] - centres[None, pit_idx, :]) ** 2).sum(-1)
            dest[off] = pit_idx[np.argmin(d2, axis=1)]
    rows = (sim_cells[:, None, None] * A + np.arange(A)[None, :, None]).repeat(n, axis=2).reshape(-1)
    absorbing = np.nonzero(pit_cells | blocked)[0]
    abs_rows = (absorbing[:, None] * A + np.arange(A)[None, :]).reshape(-1)
    all_rows = np.concatenate([rows, abs_rows])
    all_cols = np.concatenate([dest, np.repeat(absorbing, A)])
    weights = np.concatenate([np.full(rows.size, 1.0), np.full(abs_rows.size, float(n))])
    counts = sp.csr_matrix((weights, (all_rows, all_cols)), shape=(S * A, S))
    counts.sum_duplicates()
    P = counts.multiply(1.0 / n).tocsr()

    init_pts = task.sample_start(int(n_initial_samples), rng)
    initial = np.bincount(disc.index(init_pts), minlength=S).astype(np.float64)
    initial /= initial.sum()
    H = task.episode_length if horizon is None else horizon
    mdp = TabularMDP(P, initial, horizon=H, discount=discount, n_actions=A)
    if not return_info:
        return mdp
    info = TransitionEstimate(
        counts=counts, pit_cells=pit_cells, blocked_cells=blocked, free_fraction=free_frac,
        samples_per_pair=n, n_simulated=int(C * A * n), seconds=time.perf_counter() - t0,
        extras={"fell_fraction": float(fell.mean()) if fell.size else 0.0})
    return mdp, info


def true_reward_on_grid(task: Any = None,
                        discretiser: GridDiscretiser | None = None) -> np.ndarray:
    """``(S,)`` true reward of each cell (the task's reward at the cell centre)."""
    task = _default_task() if task is None else task
    disc = default_discretiser() if discretiser is None else discretiser
    return task.reward_at(disc.centres())


def task_spec(task: Any = None,
              discretiser: GridDiscretiser | None = None) -> dict:
    """JSON-serialisable tag for bags and reward models (task name, grid, actions)."""
    task = _default_task() if task is None else task
    disc = default_discretiser() if discretiser is None else discretiser
    return task.spec(disc)
