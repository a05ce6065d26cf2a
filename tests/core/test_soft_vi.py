import numpy as np
import pytest
from scipy.special import logsumexp

from mce_irl_ros.core import TabularMDP, soft_value_iteration
from tests.core._util import dense_random_mdp, sparse_random_mdp


def naive_finite(T, r_sa, H, gamma, mellow=False):
    """Direct transcription of eq. 32 with scipy's logsumexp (reference)."""
    S, A, _ = T.shape
    V = np.zeros((H, S))
    Q = np.zeros((H, S, A))
    for t in reversed(range(H)):
        Q[t] = r_sa if t == H - 1 else r_sa + gamma * T @ V[t + 1]
        V[t] = logsumexp(Q[t], axis=1) - (np.log(A) if mellow else 0.0)
    return V, Q


@pytest.mark.parametrize("gamma", [1.0, 0.9])
@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
def test_finite_horizon_matches_equation_32(gamma, backup):
    m = dense_random_mdp(S=9, A=4, horizon=7, discount=gamma)
    r = np.random.default_rng(3).normal(size=(9, 4))
    res = soft_value_iteration(m, r, backup=backup)
    V, Q = naive_finite(m.dense_transitions(), r, 7, gamma, mellow=backup == "mellowmax")
    assert res.V.shape == (7, 9) and res.Q.shape == (7, 9, 4) and res.policy.shape == (7, 9, 4)
    np.testing.assert_allclose(res.Q[-1], r, atol=0)             # eq. 24
    np.testing.assert_allclose(res.V, V, atol=1e-12)
    np.testing.assert_allclose(res.Q, Q, atol=1e-12)
    np.testing.assert_allclose(res.policy.sum(-1), 1.0, atol=1e-12)
    from scipy.special import softmax
    np.testing.assert_allclose(res.policy, softmax(Q, axis=-1), atol=1e-12)


def test_reward_shapes_give_same_policy():
    m = dense_random_mdp(S=8, A=3, horizon=5)
    r = np.random.default_rng(0).normal(size=8)
    a = soft_value_iteration(m, r)
    b = soft_value_iteration(m, np.repeat(r[:, None], 3, 1))
    c = soft_value_iteration(m, np.broadcast_to(r[:, None, None], (8, 3, 8)).copy())
    np.testing.assert_allclose(a.policy, b.policy, atol=1e-14)
    np.testing.assert_allclose(a.policy, c.policy, atol=1e-14)


def test_sparse_equals_dense():
    m = sparse_random_mdp(S=30, A=4, k=5, horizon=12, discount=0.97)
    md = TabularMDP(m.dense_transitions(), m.initial, horizon=12, discount=0.97)
    r = np.random.default_rng(5).normal(size=(30, 4))
    a, b = soft_value_iteration(m, r), soft_value_iteration(md, r)
    np.testing.assert_allclose(a.V, b.V, atol=1e-12)
    np.testing.assert_allclose(a.policy, b.policy, atol=1e-12)


@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
def test_infinite_horizon_fixed_point(backup):
    m = dense_random_mdp(S=10, A=3, horizon=None, discount=0.9)
    r = np.random.default_rng(1).normal(size=10)
    res = soft_value_iteration(m, r, backup=backup, tol=1e-12)
    assert res.converged and res.iterations > 1 and res.residual <= 1e-12
    assert res.V.shape == (10,) and res.Q.shape == (10, 3)
    T = m.dense_transitions()
    Q = r[:, None] + 0.9 * T @ res.V
    V = logsumexp(Q, axis=1) - (np.log(3) if backup == "mellowmax" else 0)
    np.testing.assert_allclose(res.V, V, atol=1e-10)
    np.testing.assert_allclose(res.Q, Q, atol=1e-10)


def test_infinite_horizon_reports_non_convergence():
    m = dense_random_mdp(S=10, A=3, horizon=None, discount=0.99)
    res = soft_value_iteration(m, np.ones(10), max_iter=5)
    assert not res.converged and res.iterations == 5 and res.residual > 1e-3


def test_finite_horizon_long_limit_approaches_stationary():
    mi = dense_random_mdp(S=6, A=2, horizon=None, discount=0.8)
    mf = mi.with_(horizon=300)
    r = np.random.default_rng(2).normal(size=6)
    inf, fin = soft_value_iteration(mi, r), soft_value_iteration(mf, r)
    np.testing.assert_allclose(fin.V[0], inf.V, atol=1e-9)
    np.testing.assert_allclose(fin.policy[0], inf.policy, atol=1e-9)


def test_stable_for_large_rewards_and_long_horizons():
    m = sparse_random_mdp(S=50, A=4, k=3, horizon=1000, discount=1.0)
    r = np.random.default_rng(0).normal(size=(50, 4)) * 1e3
    res = soft_value_iteration(m, r, store_q=False)
    assert np.all(np.isfinite(res.V)) and np.all(np.isfinite(res.policy))
    np.testing.assert_allclose(res.policy.sum(-1), 1.0, atol=1e-12)
    # Values grow linearly (~1e3 per step over 1e3 steps) yet stay exact: a
    # constant shift of the reward shifts V_t by (H - t) c and leaves pi unchanged.
    shifted = soft_value_iteration(m, r + 5e2, store_q=False)
    np.testing.assert_allclose(shifted.policy, res.policy, atol=1e-9)
    np.testing.assert_allclose(shifted.V[0] - res.V[0], 5e2 * 1000, rtol=1e-12)


def test_rejects_unknown_backup():
    with pytest.raises(ValueError, match="backup"):
        soft_value_iteration(dense_random_mdp(), np.zeros(12), backup="max")
