"""Trajectory sampling and empirical occupancy (mce_irl_ros.core.trajectories)."""
import numpy as np
import pytest

from mce_irl_ros.core import envs
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.soft_vi import soft_value_iteration
from mce_irl_ros.core.trajectories import Trajectories, empirical_occupancy, sample_trajectories


def _assert_feasible(mdp, tr, stride=1):
    s, a, s2 = tr.states[::stride, :-1], tr.actions[::stride], tr.states[::stride, 1:]
    P = mdp.transition_matrix
    probs = np.asarray(P[(s * mdp.n_actions + a).ravel(), s2.ravel()]).reshape(-1)
    assert np.all(probs > 0)


def test_shapes_dtypes_feasibility_and_seed():
    task = envs.random_mdp(12, 3, 3, seed=0, horizon=7, discount=0.9)
    mdp = task.mdp
    pi = soft_value_iteration(mdp, task.reward).policy
    tr = sample_trajectories(mdp, pi, 500, rng=3)
    assert isinstance(tr, Trajectories)
    assert tr.states.shape == (500, 8) and tr.actions.shape == (500, 7)
    assert tr.states.dtype == np.int64 and tr.actions.dtype == np.int64
    assert tr.n == len(tr) == 500 and tr.length == 7
    assert tr.states.min() >= 0 and tr.states.max() < 12 and tr.actions.max() < 3
    _assert_feasible(mdp, tr)
    assert np.all(mdp.initial[tr.states[:, 0]] > 0)
    again = sample_trajectories(mdp, pi, 500, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(tr.states, again.states)
    np.testing.assert_array_equal(tr.actions, again.actions)
    sub = tr[:10]
    assert sub.states.shape == (10, 8)


def test_time_indexed_policy_is_followed():
    mdp = envs.gridworld(3, 3, stay_action=True, horizon=6, start=4).mdp
    pi = np.zeros((6, 9, 5))
    pi[0::2, :, 1] = 1.0      # right at even t
    pi[1::2, :, 4] = 1.0      # stay at odd t
    tr = sample_trajectories(mdp, pi, 50, rng=0)
    np.testing.assert_array_equal(tr.actions, np.tile([1, 4, 1, 4, 1, 4], (50, 1)))
    np.testing.assert_array_equal(tr.states[0], [4, 5, 5, 5, 5, 5, 5])  # walls clip at x = 2


def test_risky_path_outcomes():
    task = envs.risky_path()
    pi = np.zeros((5, 4, 2))
    pi[..., 1] = 1.0            # always gamble
    tr = sample_trajectories(task.mdp, pi, 20_000, rng=0)
    trap = (tr.states[:, 1] == 3).mean()
    assert abs(trap - 0.5) < 0.02
    assert set(np.unique(tr.states[:, 1])) == {2, 3}
    assert np.all(tr.states[:, 1:2] == tr.states[:, 2:])        # absorbing


@pytest.mark.parametrize("sparse", [False, True])
def test_empirical_occupancy_converges_finite_horizon(sparse):
    task = envs.random_mdp(20, 3, 4, seed=1, horizon=10, discount=0.95, sparse=sparse)
    mdp = task.mdp
    pi = soft_value_iteration(mdp, task.reward).policy
    exact = occupancy_measures(mdp, pi)
    emp = empirical_occupancy(sample_trajectories(mdp, pi, 20_000, rng=1), mdp)
    mass = sum(0.95 ** t for t in range(10))
    assert emp.discounted_sa.sum() == pytest.approx(mass)        # convention: sum_{t<H} gamma^t
    assert exact.discounted_sa.sum() == pytest.approx(mass)
    l1 = np.abs(emp.discounted_sa - exact.discounted_sa).sum() / mass
    assert l1 < 0.05, l1
    np.testing.assert_allclose(emp.discounted, emp.discounted_sa.sum(axis=1))
    assert np.abs(emp.per_time - exact.per_time).sum(axis=1).max() < 0.05
    sa, s = emp                                                  # unpacks as (sa, s)
    assert sa.shape == (20, 3) and s.shape == (20,)


def test_empirical_occupancy_converges_infinite_horizon():
    task = envs.random_mdp(20, 3, 4, seed=2, discount=0.9, reward_kind="state_action")
    mdp = task.mdp
    pi = soft_value_iteration(mdp, task.reward).policy
    exact = occupancy_measures(mdp, pi)
    tr = sample_trajectories(mdp, pi, 20_000, rng=2, length=200)    # 0.9^200 ~ 7e-10 truncation
    emp = empirical_occupancy(tr, mdp)
    l1 = np.abs(emp.discounted_sa - exact.discounted_sa).sum() * (1 - 0.9)
    assert l1 < 0.05, l1


def test_stationary_policy_in_finite_horizon_and_length():
    mdp = envs.random_mdp(6, 2, 2, seed=3, horizon=5).mdp
    pi = np.full((6, 2), 0.5)
    assert sample_trajectories(mdp, pi, 10, rng=0).actions.shape == (10, 5)
    assert sample_trajectories(mdp, pi, 10, rng=0, length=3).actions.shape == (10, 3)
    with pytest.raises(ValueError):
        sample_trajectories(mdp, pi, 10, rng=0, length=6)
    inf = envs.random_mdp(6, 2, 2, seed=3).mdp
    with pytest.raises(ValueError):
        sample_trajectories(inf, pi, 10, rng=0)
    with pytest.raises(ValueError):
        sample_trajectories(inf, np.full((5, 6, 2), 0.5), 10, rng=0, length=5)


def test_large_sparse_mdp_sampling():
    task = envs.random_mdp(100_000, 8, 8, seed=0, discount=0.9)
    mdp = task.mdp
    pi = np.full((100_000, 8), 1 / 8)
    tr = sample_trajectories(mdp, pi, 2_000, rng=0, length=50)
    assert tr.states.shape == (2_000, 51)
    _assert_feasible(mdp, tr, stride=10)
    emp = empirical_occupancy(tr, mdp)
    assert emp.discounted_sa.shape == (100_000, 8)
    assert emp.discounted_sa.sum() == pytest.approx((1 - 0.9 ** 50) / (1 - 0.9))


def test_successor_frequencies_match_probabilities():
    # one (s, a) row with skewed probabilities, sampled many times
    T = np.zeros((3, 1, 3))
    T[0, 0] = [0.1, 0.6, 0.3]
    T[1, 0, 0] = T[2, 0, 0] = 1.0
    from mce_irl_ros.core.mdp import TabularMDP
    mdp = TabularMDP(T, np.array([1.0, 0, 0]), horizon=1, discount=1.0)
    tr = sample_trajectories(mdp, np.ones((3, 1)), 100_000, rng=0)
    freq = np.bincount(tr.states[:, 1], minlength=3) / 100_000
    np.testing.assert_allclose(freq, [0.1, 0.6, 0.3], atol=0.006)
