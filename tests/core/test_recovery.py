"""Issue 2, item 10: reward recovery on decomposable random MDPs.

Expert: soft-optimal under a known state-only reward.  Learner: linear MCE IRL
on one-hot state features.  EPIC (uniform coverage, paper scale) to the true
reward must be < 0.05 from exact occupancy measures and < 0.2 from 500 sampled
trajectories.  The sampled case uses the MAP estimate with a small Gaussian
prior (l2) where noted: with finite samples the unregularised MLE overfits
rarely visited states.  Measured on these seeds (2026-12-12): exact ~1e-6;
sampled S=10: 0.025-0.062, S=20 (l2=0.01): 0.067-0.156.
"""
import numpy as np
import pytest

from mce_irl_ros.core import mce_irl, occupancy_measures, soft_value_iteration
from mce_irl_ros.core.envs import random_mdp
from mce_irl_ros.core.metrics import epic_distance
from mce_irl_ros.core.shaping import is_decomposable
from mce_irl_ros.core.trajectories import sample_trajectories

SUITE = [  # (n_states, branching, horizon, discount, l2)
    (10, 3, 50, 0.95, 0.0),
    (20, 3, 50, 0.95, 0.01),
    (20, 3, 30, 1.0, 0.01),
]


def _task(S, b, H, gamma, seed):
    task = random_mdp(n_states=S, n_actions=4, branching=b, seed=seed, horizon=H, discount=gamma)
    assert task.reward.shape == (S,)
    assert is_decomposable(task.mdp)
    return task


@pytest.mark.parametrize("S,b,H,gamma,l2", SUITE)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovery_from_exact_occupancy(S, b, H, gamma, l2, seed):
    task = _task(S, b, H, gamma, seed)
    expert = soft_value_iteration(task.mdp, task.reward)
    occ = occupancy_measures(task.mdp, expert.policy)
    out = mce_irl(task.mdp, np.eye(S), occ)
    assert out.converged and out.iterations <= 50
    assert epic_distance(out.reward, task.reward, mdp=task.mdp) < 0.05


@pytest.mark.parametrize("S,b,H,gamma,l2", SUITE)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovery_from_500_trajectories(S, b, H, gamma, l2, seed):
    task = _task(S, b, H, gamma, seed)
    expert = soft_value_iteration(task.mdp, task.reward)
    demos = sample_trajectories(task.mdp, expert.policy, 500, np.random.default_rng(100 + seed))
    out = mce_irl(task.mdp, np.eye(S), demos, l2=l2)
    assert out.converged
    assert epic_distance(out.reward, task.reward, mdp=task.mdp) < 0.2
