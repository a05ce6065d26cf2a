import numpy as np
import pytest

from mce_irl_ros.core import mce_irl, occupancy_measures, soft_value_iteration
from mce_irl_ros.core.demonstrations import expert_visitation
from mce_irl_ros.core.mce_irl import LinearIRLObjective
from tests.core._util import dense_random_mdp, sparse_random_mdp


def _expert(mdp, reward):
    res = soft_value_iteration(mdp, reward)
    return res, occupancy_measures(mdp, res.policy)


@pytest.mark.parametrize("horizon,gamma", [(10, 1.0), (10, 0.9), (None, 0.9)])
@pytest.mark.parametrize("method", ["newton", "lbfgs"])
def test_linear_mce_irl_matches_features_and_recovers_policy(horizon, gamma, method):
    mdp = dense_random_mdp(S=25, A=3, horizon=horizon, discount=gamma, seed=4)
    rng = np.random.default_rng(0)
    phi = rng.normal(size=(25, 5))
    theta_true = rng.normal(size=5)
    ex, occ = _expert(mdp, phi @ theta_true)
    out = mce_irl(mdp, phi, occ, method=method, gap_tol=1e-8)
    assert out.converged, out.message
    assert out.feature_gap <= 1e-8
    assert out.iterations <= 50
    # Random features are generically identifiable: theta itself is recovered.
    np.testing.assert_allclose(out.theta, theta_true, atol=1e-5)
    np.testing.assert_allclose(out.policy, ex.policy, atol=1e-6)
    ll = np.array(out.history["log_likelihood"])
    assert ll[-1] >= ll[0] and np.isfinite(ll).all()


def test_dual_ascent_algorithm_1_and_adam_reach_the_gap():
    mdp = dense_random_mdp(S=15, A=3, horizon=8, discount=1.0, seed=1)
    phi = np.random.default_rng(1).normal(size=(15, 4))
    _, occ = _expert(mdp, phi @ np.array([1.0, -0.5, 0.3, 0.0]))
    for method, lr in (("gradient", 0.2), ("adam", 0.05)):
        out = mce_irl(mdp, phi, occ, method=method, lr=lr, gap_tol=1e-5, max_iter=5000)
        assert out.converged, (method, out.message)
        gaps = out.history["feature_gap"]
        assert gaps[-1] <= 1e-5 < gaps[0]


def test_state_action_features_and_trajectory_demos():
    mdp = dense_random_mdp(S=10, A=3, horizon=6, discount=1.0, seed=2)
    rng = np.random.default_rng(2)
    phi = rng.normal(size=(10, 3, 4))
    ex, occ = _expert(mdp, phi @ np.array([0.5, -1.0, 0.2, 0.7]))
    out = mce_irl(mdp, phi, occ.discounted_sa)
    assert out.converged and out.reward.shape == (10, 3)
    np.testing.assert_allclose(out.policy, ex.policy, atol=1e-6)
    # Trajectories: hand-rolled sampler so this test does not depend on core.trajectories.
    n, H = 4000, 6
    T = mdp.dense_transitions()
    states = np.zeros((n, H + 1), dtype=np.int64)
    actions = np.zeros((n, H), dtype=np.int64)
    states[:, 0] = rng.choice(10, size=n, p=mdp.initial)
    for t in range(H):
        u = rng.random((n, 1))
        actions[:, t] = (ex.policy[t][states[:, t]].cumsum(1) < u).sum(1)
        u = rng.random((n, 1))
        states[:, t + 1] = (T[states[:, t], actions[:, t]].cumsum(1) < u).sum(1)
    demos = [(s, a) for s, a in zip(states, actions)]
    vis = expert_visitation(mdp, demos)
    assert vis.n_trajectories == n
    np.testing.assert_allclose(vis.sa, occ.discounted_sa, atol=0.05)
    out = mce_irl(mdp, phi, demos)
    assert out.converged
    # The MLE from samples matches the sample's feature counts exactly and the
    # expert's policy approximately.
    assert np.abs(out.policy - ex.policy).max() < 0.15


def test_hessian_vector_product_matches_finite_differences():
    for horizon in (7, None):
        mdp = sparse_random_mdp(S=30, A=3, k=4, horizon=horizon, discount=0.9, seed=3)
        rng = np.random.default_rng(3)
        phi = rng.normal(size=(30, 3, 4))
        _, occ = _expert(mdp, phi @ rng.normal(size=4))
        obj = LinearIRLObjective(mdp, phi, expert_visitation(mdp, occ))
        theta, v = rng.normal(size=4), rng.normal(size=4)
        eps = 1e-5
        g_plus = obj.value_and_grad(theta + eps * v)[1]
        g_minus = obj.value_and_grad(theta - eps * v)[1]
        fd = (g_plus - g_minus) / (2 * eps)
        np.testing.assert_allclose(obj.hessp(theta, v), fd, rtol=1e-5, atol=1e-7)
        # and the gradient itself matches finite differences of the objective
        f_plus = obj.value_and_grad(theta + eps * v)[0]
        f_minus = obj.value_and_grad(theta - eps * v)[0]
        assert obj.value_and_grad(theta)[1] @ v == pytest.approx((f_plus - f_minus) / (2 * eps), rel=1e-6)


def test_torch_reward_net_fits_the_expert():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    mdp = dense_random_mdp(S=16, A=3, horizon=8, discount=1.0, seed=5)
    rng = np.random.default_rng(5)
    x = rng.normal(size=(16, 3))
    true_r = np.tanh(x @ np.array([1.0, -1.0, 0.5])) * 2
    ex, occ = _expert(mdp, true_r)
    net = torch.nn.Sequential(torch.nn.Linear(3, 32), torch.nn.Tanh(), torch.nn.Linear(32, 1))
    out = mce_irl(mdp, x, occ, reward_net=net, lr=2e-2, max_iter=600, gap_tol=1e-3)
    gaps = out.history["feature_gap"]
    assert out.reward.shape == (16,)
    assert gaps[-1] < 0.1 * gaps[0]
    assert out.history["log_likelihood"][-1] > out.history["log_likelihood"][0]
    assert np.abs(out.policy - ex.policy).max() < 0.1


def test_clear_errors():
    mdp = dense_random_mdp(S=6, A=2, horizon=4)
    with pytest.raises(ValueError, match="features have shape"):
        mce_irl(mdp, np.zeros((5, 2)), np.ones(6) / 6)
    with pytest.raises(ValueError, match="occupancy array has shape"):
        mce_irl(mdp, np.eye(6), np.ones(5))
    with pytest.raises(ValueError, match="method"):
        mce_irl(mdp, np.eye(6), np.ones(6), method="sgd")
    with pytest.raises(ValueError, match="horizon"):
        mce_irl(mdp, np.eye(6), [(np.zeros(4, int), np.zeros(3, int))])
    with pytest.raises(ValueError, match="state-action features need"):
        mce_irl(mdp, np.zeros((6, 2, 3)), np.ones(6))
