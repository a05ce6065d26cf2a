"""The result of an IRL run (linear or torch reward) and its optimisation history.

Shared by :mod:`mce_irl_ros.core.mce_irl` (linear rewards, eq. 41 / 34),
:mod:`mce_irl_ros.core.mce_irl_torch` (torch rewards, eq. 48) and
:mod:`mce_irl_ros.core.me_irl`, so that none of them imports another for it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mce_irl_ros.core.occupancy import Occupancy
from mce_irl_ros.core.soft_vi import SoftVIResult

__all__ = ["IRLResult", "new_history"]


@dataclass
class IRLResult:
    """Learned reward, its soft-optimal policy and the optimisation history.

    ``history`` holds one entry per outer iteration with keys ``log_likelihood``
    (per demonstration, up to a theta-independent constant), ``feature_gap``
    (sup-norm of mu_E - mu_pi; for torch rewards the L1 occupancy gap),
    ``grad_norm`` and ``planning_passes`` (cumulative soft-VI evaluations).
    """

    reward: np.ndarray
    policy: np.ndarray
    theta: np.ndarray | None
    history: dict[str, list[float]]
    converged: bool
    iterations: int
    message: str
    soft_vi: SoftVIResult | None = None
    occupancy: Occupancy | None = None
    reward_net: object = None
    wall_time: float = 0.0

    @property
    def feature_gap(self) -> float:
        return self.history["feature_gap"][-1] if self.history["feature_gap"] else float("nan")


def new_history() -> dict[str, list[float]]:
    """An empty optimisation history, one list per key of :attr:`IRLResult.history`."""
    return {"log_likelihood": [], "feature_gap": [], "grad_norm": [], "planning_passes": []}
