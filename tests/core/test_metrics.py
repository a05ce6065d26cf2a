"""EPIC distance, returns, KL and feature gaps (mce_irl_ros.core.metrics)."""
import numpy as np
import pytest
import scipy.sparse as sp

from mce_irl_ros.core import envs
from mce_irl_ros.core.metrics import (
    canonicalize_reward,
    epic_distance,
    expected_features,
    expected_kl,
    feature_gap,
    hard_value_iteration,
    normalised_return,
    optimal_policy_return,
    policy_return,
)
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.shaping import as_reward_terms, potential_shaping
from mce_irl_ros.core.soft_vi import soft_value_iteration
from mce_irl_ros.core.trajectories import sample_trajectories

SQRT_HALF = np.sqrt(0.5)


def brute_epic(R1, R2, gamma, W=None):
    """EPIC straight from the definition on dense (S, A, S) arrays, uniform D_S, D_A."""
    def canon(R):
        m = R.mean(axis=(1, 2))
        return R + gamma * m[None, None, :] - m[:, None, None] - gamma * m.mean()

    x, y = canon(R1).ravel(), canon(R2).ravel()
    w = np.full(x.size, 1.0 / x.size) if W is None else W.ravel() / W.sum()
    xc, yc = x - w @ x, y - w @ y
    rho = (w @ (xc * yc)) / np.sqrt((w @ (xc * xc)) * (w @ (yc * yc)))
    return np.sqrt((1 - rho) / 2)


@pytest.fixture(scope="module")
def small():
    return envs.random_mdp(10, 3, 3, seed=0, discount=0.9)


# ------------------------------------------------------------------ EPIC
def test_epic_matches_definition(small):
    mdp = small.mdp
    rng = np.random.default_rng(1)
    R1, R2 = rng.standard_normal((2, 10, 3, 10))
    np.testing.assert_allclose(epic_distance(R1, R2, mdp), brute_epic(R1, R2, 0.9), atol=1e-12)
    W = mdp.dense_transitions()
    np.testing.assert_allclose(epic_distance(R1, R2, mdp, coverage="transitions"),
                               brute_epic(R1, R2, 0.9, W), atol=1e-12)
    # explicit coverage weights
    Wc = rng.random((10, 3, 10))
    np.testing.assert_allclose(epic_distance(R1, R2, mdp, coverage=Wc), brute_epic(R1, R2, 0.9, Wc),
                               atol=1e-12)
    # all layouts of the same reward give the same answer
    rs, rsa = rng.standard_normal(10), rng.standard_normal((10, 3))
    for a, b in [(rs, R1), (rsa, R1), (rs, rsa)]:
        da = as_reward_terms(a, 10, 3).dense()
        db = as_reward_terms(b, 10, 3).dense()
        for cov in ("uniform", "transitions"):
            np.testing.assert_allclose(epic_distance(a, b, mdp, coverage=cov),
                                       epic_distance(da, db, mdp, coverage=cov), atol=1e-12)
    Rsp = sp.random(30, 10, density=0.3, random_state=3, format="csr")
    for cov in ("uniform", "transitions"):
        np.testing.assert_allclose(epic_distance(Rsp, rsa, mdp, coverage=cov),
                                   epic_distance(Rsp.toarray().reshape(10, 3, 10), rsa, mdp, coverage=cov),
                                   atol=1e-12)


def test_canonical_reward_is_shaping_invariant(small):
    mdp = small.mdp
    rng = np.random.default_rng(2)
    R, phi = rng.standard_normal((10, 3, 10)), rng.standard_normal(10)
    C = canonicalize_reward(R, 0.9).dense()
    Cs = canonicalize_reward(potential_shaping(mdp, R, phi, output="dense"), 0.9).dense()
    np.testing.assert_allclose(C, Cs, atol=1e-12)
    np.testing.assert_allclose(canonicalize_reward(C, 0.9).dense(), C, atol=1e-12)  # idempotent


@pytest.mark.parametrize("coverage", ["uniform", "transitions"])
def test_epic_equivalent_rewards_are_zero(small, coverage):
    mdp = small.mdp
    rng = np.random.default_rng(3)
    for r in (rng.standard_normal(10), rng.standard_normal((10, 3)), rng.standard_normal((10, 3, 10))):
        phi = 10 * rng.standard_normal(10)
        shaped = potential_shaping(mdp, r, phi, output="dense")
        assert epic_distance(r, r, mdp, coverage=coverage) < 1e-6
        assert epic_distance(r, shaped, mdp, coverage=coverage) < 1e-6
        assert epic_distance(r, 7.5 * shaped, mdp, coverage=coverage) < 1e-6
        assert epic_distance(r, 0.01 * r + 3.0, mdp, coverage=coverage) < 1e-6
        assert abs(epic_distance(r, -r, mdp, coverage=coverage) - 1.0) < 1e-9
        assert abs(epic_distance(r, -2.0 * shaped, mdp, coverage=coverage) - 1.0) < 1e-9


def test_epic_symmetry_range_and_independence():
    rng = np.random.default_rng(4)
    S, A = 30, 4
    mdp = envs.random_mdp(S, A, 4, seed=4, discount=0.9).mdp
    values = []
    for _ in range(5):
        R1, R2 = rng.standard_normal((2, S, A, S))
        d12 = epic_distance(R1, R2, mdp)
        assert d12 == pytest.approx(epic_distance(R2, R1, mdp), abs=1e-12)
        assert 0.0 <= d12 <= 1.0
        values.append(d12)
    # 3600 triples: rho has standard deviation ~ 1/60, so D_rho ~ 0.707 +- 0.01
    assert np.all(np.abs(np.array(values) - SQRT_HALF) < 0.04), values
    # independent state rewards on many states
    big = envs.random_mdp(5000, 2, 2, seed=0, discount=0.9, sparse=True).mdp
    d = epic_distance(rng.standard_normal(5000), rng.standard_normal(5000), big)
    assert abs(d - SQRT_HALF) < 0.03


def test_epic_triangle_inequality(small):
    rng = np.random.default_rng(5)
    for _ in range(20):
        a, b, c = rng.standard_normal((3, 10, 3, 10))
        mdp = small.mdp
        assert epic_distance(a, c, mdp) <= epic_distance(a, b, mdp) + epic_distance(b, c, mdp) + 1e-12


def test_epic_sampled_estimate_agrees(small):
    mdp = small.mdp
    rng = np.random.default_rng(6)
    R1 = rng.standard_normal((10, 3, 10))
    R2 = R1 + 1.5 * rng.standard_normal((10, 3, 10))
    for cov in ("uniform", "transitions"):
        exact = epic_distance(R1, R2, mdp, coverage=cov)
        est = epic_distance(R1, R2, mdp, coverage=cov, n_samples=200_000, rng=0)
        assert abs(est - exact) < 0.01, (cov, exact, est)


def test_epic_large_sparse_mdp_exact():
    """S = 20k: no (S, A, S) tensor; shaped copies via RewardTerms stay at distance 0."""
    task = envs.random_mdp(20_000, 4, 4, seed=1, discount=0.95, reward_kind="state_action")
    mdp, r = task.mdp, task.reward
    phi = np.random.default_rng(0).standard_normal(20_000)
    shaped = potential_shaping(mdp, r, phi, output="terms")
    for cov in ("uniform", "transitions"):
        assert epic_distance(r, shaped, mdp, coverage=cov) < 1e-6
        assert abs(epic_distance(r, -shaped, mdp, coverage=cov) - 1) < 1e-9
    # The sparse (on-support) layout is right for planning but is zero off the support of T,
    # so it is a *different* reward as far as the uniform-coverage canonicalisation goes.
    on_support = potential_shaping(mdp, r, phi, output="sparse")
    assert epic_distance(r, on_support, mdp) > 0.05


def test_epic_degenerate_and_errors(small):
    mdp = small.mdp
    r = np.random.default_rng(7).standard_normal(10)
    assert epic_distance(np.zeros(10), np.full(10, 3.0), mdp) == 0.0      # both constant
    assert np.isnan(epic_distance(np.zeros(10), r, mdp))                 # undefined
    with pytest.raises(ValueError):
        epic_distance(r, r)                                              # no discount
    with pytest.raises(ValueError):
        epic_distance(r, r, discount=0.9, coverage="transitions")        # needs the mdp
    assert epic_distance(r, 2 * r, discount=0.9) < 1e-6                  # mdp optional


# ------------------------------------------------------------------ returns
def test_policy_return_risky_path():
    task = envs.risky_path()
    mdp = task.mdp
    safe = np.zeros((5, 4, 2))
    safe[..., 0] = 1.0
    risky = safe.copy()
    risky[0, 0] = [0.0, 1.0]
    assert policy_return(mdp, safe, task.reward) == pytest.approx(3.0, abs=1e-12)
    assert policy_return(mdp, risky, task.reward) == pytest.approx(-198.0, abs=1e-12)
    assert policy_return(mdp, safe[0], task.reward) == pytest.approx(3.0, abs=1e-12)  # stationary
    assert optimal_policy_return(mdp, task.reward, task.reward, soft=False) == pytest.approx(3.0)
    soft = optimal_policy_return(mdp, task.reward, task.reward, soft=True)
    assert 0.0 < soft < 3.0
    # a learned reward that prefers the shortcut
    naive = np.array([0.0, 0.0, 1.0, 1.0])   # absorbing outcomes look alike
    assert optimal_policy_return(mdp, naive, task.reward, soft=False) == pytest.approx(-198.0)


def test_policy_return_matches_monte_carlo():
    task = envs.random_mdp(15, 3, 3, seed=2, horizon=8, discount=0.9, reward_kind="state_action")
    mdp = task.mdp
    pi = soft_value_iteration(mdp, task.reward).policy
    exact = policy_return(mdp, pi, task.reward)
    tr = sample_trajectories(mdp, pi, 40_000, rng=0)
    g = (task.reward[tr.states[:, :-1], tr.actions] * 0.9 ** np.arange(8)).sum(axis=1)
    assert abs(g.mean() - exact) < 4 * g.std() / np.sqrt(len(g))


def test_optimal_policy_return_shaping_invariant_and_hard_vi():
    task = envs.random_mdp(20, 4, 3, seed=3, discount=0.9)
    mdp, r = task.mdp, task.reward
    phi = np.random.default_rng(3).standard_normal(20)
    shaped = potential_shaping(mdp, r, phi)
    base = optimal_policy_return(mdp, r, r)
    assert optimal_policy_return(mdp, shaped, r) == pytest.approx(base, abs=1e-8)
    hard = optimal_policy_return(mdp, r, r, soft=False)
    assert optimal_policy_return(mdp, shaped, r, soft=False) == pytest.approx(hard, abs=1e-8)
    assert hard >= base - 1e-9                         # greedy is optimal for the true reward
    assert optimal_policy_return(mdp, -r, r, soft=False) < base
    # hard VI is a fixed point of the Bellman optimality equation
    Q, pi = hard_value_iteration(mdp, r, tol=1e-13)
    np.testing.assert_allclose(Q, r[:, None] + 0.9 * mdp.expect_next(Q.max(axis=1)), atol=1e-10)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0)


def test_normalised_return():
    assert normalised_return(5.0, 1.0, 9.0) == pytest.approx(0.5)
    assert normalised_return(1.0, 1.0, 9.0) == 0.0 and normalised_return(9.0, 1.0, 9.0) == 1.0
    assert np.isnan(normalised_return(1.0, 2.0, 2.0))


# ------------------------------------------------------------------ KL
def test_expected_kl_finite_horizon():
    task = envs.random_mdp(8, 3, 3, seed=4, horizon=5, discount=1.0)
    mdp = task.mdp
    piE = soft_value_iteration(mdp, task.reward).policy
    piL = soft_value_iteration(mdp, 0.5 * task.reward).policy
    assert expected_kl(mdp, piE, piE) == pytest.approx(0.0, abs=1e-14)
    kl = expected_kl(mdp, piE, piL)
    assert kl > 0
    # gamma = 1: the KL between trajectory distributions, E_E[sum_t log piE/piL]
    tr = sample_trajectories(mdp, piE, 40_000, rng=1)
    t = np.arange(5)
    llr = (np.log(piE[t, tr.states[:, :-1], tr.actions]) - np.log(piL[t, tr.states[:, :-1], tr.actions])).sum(1)
    assert abs(llr.mean() - kl) < 4 * llr.std() / np.sqrt(len(llr))
    assert expected_kl(mdp, piE, piL, per_step=True) == pytest.approx(kl / 5)
    # zero learner probability on an expert action -> inf
    bad = piL.copy()
    bad[0, :, 0] = 0.0
    bad[0] /= bad[0].sum(axis=-1, keepdims=True)
    assert np.isinf(expected_kl(mdp, piE, bad))


def test_expected_kl_infinite_horizon():
    task = envs.random_mdp(8, 3, 3, seed=5, discount=0.8)
    mdp = task.mdp
    piE = soft_value_iteration(mdp, task.reward).policy
    piL = np.full((8, 3), 1 / 3)
    D = occupancy_measures(mdp, piE).discounted
    want = float(D @ (piE * np.log(piE / piL)).sum(axis=1))
    assert expected_kl(mdp, piE, piL) == pytest.approx(want, rel=1e-12)
    assert expected_kl(mdp, piE, piL, per_step=True) == pytest.approx(want * 0.2, rel=1e-10)


# ------------------------------------------------------------------ features
def test_feature_gap():
    task = envs.random_mdp(10, 3, 3, seed=6, horizon=6, discount=0.9, n_features=4)
    mdp, phi = task.mdp, task.features
    piE = soft_value_iteration(mdp, task.reward).policy
    piL = np.full((10, 3), 1 / 3)
    same = feature_gap(phi, occupancy_measures(mdp, piE), occupancy_measures(mdp, piE))
    assert same.linf == 0.0 and same.l2 == 0.0
    g = feature_gap(phi, piE, piL, mdp=mdp)
    oE, oL = occupancy_measures(mdp, piE), occupancy_measures(mdp, piL)
    muE, muL = oE.discounted @ phi, oL.discounted @ phi
    assert g.linf == pytest.approx(np.abs(muE - muL).max())
    assert g.l2 == pytest.approx(np.linalg.norm(muE - muL))
    np.testing.assert_allclose(g.expert, muE)
    # the expert's return is linear in its feature expectations (eq. 3)
    assert policy_return(mdp, piE, task.reward) == pytest.approx(muE @ task.info["theta"])
    # state-action features and one-hot features (mu = occupancy)
    phi_sa = np.random.default_rng(0).standard_normal((10, 3, 2))
    np.testing.assert_allclose(expected_features(phi_sa, oE.discounted_sa),
                               np.einsum("sa,sad->d", oE.discounted_sa, phi_sa))
    oh = feature_gap(np.eye(10), oE, oL)
    assert oh.linf == pytest.approx(np.abs(oE.discounted - oL.discounted).max())


def test_state_energy_distance_matches_scipy_in_1d_and_orders_shifts():
    from scipy.stats import energy_distance

    from mce_irl_ros.core.metrics import state_energy_distance
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, 300), rng.normal(0.5, 2, 400)
    assert state_energy_distance(a, b, standardise=False) == pytest.approx(energy_distance(a, b), rel=1e-10)
    ref = rng.normal(size=(500, 4))
    same = rng.normal(size=(500, 4))
    near, far = same + [0.3, 0, 0, 0], same + [3.0, 0, 0, 0]
    d_same, d_near, d_far = (state_energy_distance(s, ref) for s in (same, near, far))
    assert d_same < 0.15 < d_near < d_far
    assert state_energy_distance(ref, ref) == pytest.approx(0.0, abs=1e-6)
    # standardising: a coordinate in large units does not swamp one in small units
    scaled = np.column_stack([ref[:, 0] * 1000.0, ref[:, 1:]])
    moved = np.column_stack([scaled[:, 0], ref[:, 1:] + [1.0, 0, 0]])
    d_std, d_raw = state_energy_distance(moved, scaled), state_energy_distance(moved, scaled, standardise=False)
    assert d_std > 0.3 and d_raw < d_std / 3
    # thinning keeps the estimate close, and is deterministic in the seed
    big_x, big_y = rng.normal(size=(3000, 2)), rng.normal(1.0, 1.0, size=(3000, 2))
    full = state_energy_distance(big_x, big_y, max_samples=3000)
    thin = state_energy_distance(big_x, big_y, max_samples=1000, seed=1)
    assert thin == state_energy_distance(big_x, big_y, max_samples=1000, seed=1)
    assert thin == pytest.approx(full, rel=0.1)


def test_state_energy_distance_errors():
    from mce_irl_ros.core.metrics import state_energy_distance
    with pytest.raises(ValueError, match="reference must be a non-empty"):
        state_energy_distance(np.zeros((3, 2)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="states have 2 coordinates, reference 3"):
        state_energy_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="states has a non-finite"):
        state_energy_distance(np.array([[0.0, np.nan]]), np.zeros((3, 2)))
