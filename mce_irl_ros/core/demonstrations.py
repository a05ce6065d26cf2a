"""Expert statistics from demonstrations: trajectories or occupancy measures.

Everything the IRL algorithms need from an expert is its discounted visitation

    D_E(s, a) = E_{tau ~ expert}[ sum_{t<H} gamma^t 1[S_t = s, A_t = a] ]

(or the state marginal D_E(s) when the reward is state-only).  This module turns
the accepted demonstration formats into that array.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.occupancy import Occupancy

__all__ = ["ExpertVisitation", "expert_visitation", "feature_expectations", "as_state_action_features"]


@dataclass
class ExpertVisitation:
    """Discounted expert visitation: ``sa`` (S, A) if actions are known, ``s`` (S,) always."""

    s: np.ndarray
    sa: np.ndarray | None
    initial: np.ndarray | None   # empirical initial distribution (trajectories only)
    n_trajectories: int | None = None


def _trajectory_arrays(demos) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(demos, "states") and hasattr(demos, "actions"):
        return np.asarray(demos.states), np.asarray(demos.actions)
    if isinstance(demos, Sequence) and len(demos) > 0 and isinstance(demos[0], (tuple, list)):
        lengths = {len(a) for _, a in demos}
        if len(lengths) != 1:
            raise ValueError(f"trajectories must have a fixed length (got lengths {sorted(lengths)}); "
                             "the primer (sec. 2.1) advises fixed-horizon episodes")
        return (np.stack([np.asarray(s) for s, _ in demos]), np.stack([np.asarray(a) for _, a in demos]))
    raise TypeError("demonstrations must be trajectories (object with .states/.actions, or a list of "
                    "(states, actions) pairs), an Occupancy, or an occupancy array shaped (S,) or (S, A)")


def expert_visitation(mdp: TabularMDP, demos) -> ExpertVisitation:
    """Discounted visitation of the demonstrations on ``mdp``.

    Accepted: an :class:`Occupancy`; an array (S, A) or (S,) of discounted
    visitation; trajectories with integer ``states`` (n, H+1) or (n, H) and
    ``actions`` (n, H).
    """
    S, A = mdp.n_states, mdp.n_actions
    if isinstance(demos, Occupancy):
        return ExpertVisitation(s=np.asarray(demos.discounted, float), sa=np.asarray(demos.discounted_sa, float),
                                initial=None)
    if isinstance(demos, np.ndarray) and demos.dtype.kind == "f":
        if demos.shape == (S, A):
            return ExpertVisitation(s=demos.sum(axis=1), sa=demos, initial=None)
        if demos.shape == (S,):
            return ExpertVisitation(s=demos, sa=None, initial=None)
        raise ValueError(f"occupancy array has shape {demos.shape}; expected ({S},) or ({S}, {A})")
    states, actions = _trajectory_arrays(demos)
    if states.ndim != 2 or actions.ndim != 2 or states.shape[0] != actions.shape[0]:
        raise ValueError(f"trajectory arrays must be (n, H+1) states and (n, H) actions, got "
                         f"{states.shape} and {actions.shape}")
    n, H = actions.shape
    if mdp.horizon is not None and H != mdp.horizon:
        raise ValueError(f"trajectories have {H} actions but the MDP horizon is {mdp.horizon}")
    for name, arr, hi in (("state", states, S), ("action", actions, A)):
        if arr.dtype.kind not in "iu":
            raise ValueError(f"{name} indices must be integers, got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() >= hi):
            raise ValueError(f"{name} index out of range [0, {hi}): min {arr.min()}, max {arr.max()}")
    w = mdp.discount ** np.arange(H)
    sa = np.zeros(S * A)
    np.add.at(sa, (states[:, :H] * A + actions).ravel(), np.broadcast_to(w, (n, H)).ravel())
    sa = sa.reshape(S, A) / n
    init = np.bincount(states[:, 0], minlength=S) / n
    return ExpertVisitation(s=sa.sum(axis=1), sa=sa, initial=init, n_trajectories=n)


def as_state_action_features(mdp: TabularMDP, features: np.ndarray) -> tuple[np.ndarray, bool]:
    """Normalise features to (S, d) state-only or (S, A, d); returns (phi, state_only).

    (S, A, S, d) transition features are reduced to E_{s'}[phi(s, a, s')], which
    gives the same expected reward and feature expectations.
    """
    S, A = mdp.n_states, mdp.n_actions
    phi = np.asarray(features, dtype=mdp.dtype)
    if phi.ndim == 1 and phi.shape[0] == S:
        phi = phi[:, None]
    if phi.ndim == 2 and phi.shape[0] == S:
        return phi, True
    if phi.ndim == 3 and phi.shape[:2] == (S, A):
        return phi, False
    if phi.ndim == 4 and phi.shape[:3] == (S, A, S):
        T = mdp.dense_transitions()
        return np.einsum("sak,sakd->sad", T, phi), False
    raise ValueError(f"features have shape {phi.shape}; expected (S, d), (S, A, d) or (S, A, S, d) "
                     f"with S={S}, A={A}")


def feature_expectations(visitation_s: np.ndarray, visitation_sa: np.ndarray | None,
                         phi: np.ndarray, state_only: bool) -> np.ndarray:
    if state_only:
        return visitation_s @ phi
    if visitation_sa is None:
        raise ValueError("state-action features need demonstrations with actions "
                         "(trajectories or an (S, A) occupancy), got a state-only occupancy")
    return np.tensordot(visitation_sa, phi, axes=([0, 1], [0, 1]))
