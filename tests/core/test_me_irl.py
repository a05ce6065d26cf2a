import numpy as np
import pytest

from mce_irl_ros.core import TabularMDP, mce_irl, occupancy_measures, soft_value_iteration
from mce_irl_ros.core.envs import risky_path
from mce_irl_ros.core.me_irl import me_irl, me_partition
from tests.core._util import dense_random_mdp


def _deterministic_mdp(S=20, A=3, H=10, seed=0):
    rng = np.random.default_rng(seed)
    T = np.zeros((S, A, S))
    T[np.arange(S)[:, None], np.arange(A)[None], rng.integers(0, S, size=(S, A))] = 1.0
    return TabularMDP(T, rng.dirichlet(np.ones(S)), horizon=H, discount=1.0)


def test_me_equals_mce_on_deterministic_dynamics():
    mdp = _deterministic_mdp()
    r = np.random.default_rng(1).normal(size=20)
    res, part = soft_value_iteration(mdp, r), me_partition(mdp, r)
    np.testing.assert_allclose(part.log_W[:-1], res.V, atol=1e-12)
    np.testing.assert_allclose(part.policy, res.policy, atol=1e-12)
    occ = occupancy_measures(mdp, res.policy)
    np.testing.assert_allclose(part.occupancy.discounted_sa, occ.discounted_sa, atol=1e-12)
    phi = np.random.default_rng(2).normal(size=(20, 6))
    a = mce_irl(mdp, phi, occ, method="lbfgs")
    b = me_irl(mdp, phi, occ, variant="deterministic")
    assert a.converged and b.converged
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-4)


def test_deterministic_variant_refuses_stochastic_dynamics():
    with pytest.raises(ValueError, match="deterministic dynamics"):
        me_irl(dense_random_mdp(), np.eye(12), np.ones(12), variant="deterministic")


def test_naive_partition_is_optimistic():
    """eq. 56's backup is log E exp V >= E V (Jensen): ME overvalues lotteries."""
    mdp = dense_random_mdp(S=10, A=3, horizon=6, discount=1.0)
    r = np.random.default_rng(0).normal(size=10) * 3
    assert np.all(me_partition(mdp, r).log_W[0] >= soft_value_iteration(mdp, r).V[0] - 1e-12)


def _outcome_features():
    phi = np.zeros((4, 2))
    phi[2, 0] = 1.0     # goal
    phi[3, 1] = 1.0     # low-reward outcome of the shortcut
    return phi


def test_risky_path_mce_recovers_safe_path_me_takes_shortcut():
    """Figure 1: features say only which outcome was reached (goal / trap)."""
    task = risky_path()
    mdp, phi = task.mdp, _outcome_features()
    risky, start = task.info["risky_action"], 0
    expert = soft_value_iteration(mdp, task.reward)
    occ = occupancy_measures(mdp, expert.policy)
    p_expert = expert.policy[0, start, risky]
    assert p_expert < 1e-6                      # the expert never gambles on the -100 trap
    mce = mce_irl(mdp, phi, occ)
    me = me_irl(mdp, phi, occ, variant="naive")
    assert mce.converged and me.converged
    p_mce = soft_value_iteration(mdp, mce.reward).policy[0, start, risky]
    assert p_mce < 1e-3                          # MCE's reward yields the expert's safe path
    # ME IRL explains the same data with a model that takes the shortcut a third
    # of the time (it believes it can pay log T to choose the lucky outcome).
    assert me.policy[0, start, risky] > 0.3
    # ...and it learns a trap penalty much smaller than MCE's relative to the goal.
    assert (me.theta[0] - me.theta[1]) < 0.75 * (mce.theta[0] - mce.theta[1])


def test_risky_path_mild_trap_replanned_me_reward_is_riskier():
    task = risky_path()
    mdp, phi = task.mdp, _outcome_features()
    true_r = phi @ np.array([1.0, -1.0])
    expert = soft_value_iteration(mdp, true_r)
    occ = occupancy_measures(mdp, expert.policy)
    p_expert = expert.policy[0, 0, 1]
    mce, me = mce_irl(mdp, phi, occ), me_irl(mdp, phi, occ)
    np.testing.assert_allclose(mce.theta, [1.0, -1.0], atol=1e-5)   # identifiable here
    p_mce = soft_value_iteration(mdp, mce.reward).policy[0, 0, 1]
    p_me = soft_value_iteration(mdp, me.reward).policy[0, 0, 1]
    assert abs(p_mce - p_expert) < 1e-4
    assert p_me > p_expert + 0.1                 # measured: 0.265 vs 0.075
