import numpy as np
import pytest

from mce_irl_ros.core import occupancy_measures, soft_value_iteration
from tests.core._util import dense_random_mdp, sparse_random_mdp


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_finite_horizon_occupancy_by_matrix_powers(gamma):
    m = dense_random_mdp(S=7, A=3, horizon=6, discount=gamma)
    pi = soft_value_iteration(m, np.random.default_rng(0).normal(size=7)).policy
    occ = occupancy_measures(m, pi, per_time_sa=True)
    T = m.dense_transitions()
    d = m.initial.copy()
    D = np.zeros(7)
    Dsa = np.zeros((7, 3))
    for t in range(6):
        np.testing.assert_allclose(occ.per_time[t], d, atol=1e-14)
        D += gamma ** t * d
        Dsa += gamma ** t * d[:, None] * pi[t]
        d = np.einsum("s,sa,sak->k", d, pi[t], T)
    np.testing.assert_allclose(occ.per_time[6], d, atol=1e-14)
    assert occ.per_time.shape == (7, 7) and occ.per_time_sa.shape == (6, 7, 3)
    np.testing.assert_allclose(occ.per_time.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(occ.discounted, D, atol=1e-13)
    np.testing.assert_allclose(occ.discounted_sa, Dsa, atol=1e-13)
    assert occ.total_mass == pytest.approx(sum(gamma ** t for t in range(6)))


def test_infinite_horizon_stationary_occupancy():
    for m in (dense_random_mdp(S=9, A=2, horizon=None, discount=0.9),
              sparse_random_mdp(S=40, A=3, k=4, horizon=None, discount=0.9)):
        pi = soft_value_iteration(m, np.random.default_rng(0).normal(size=m.n_states)).policy
        occ = occupancy_measures(m, pi)
        assert occ.total_mass == pytest.approx(10.0, rel=1e-10)
        # Compare with a long finite-horizon roll-out of the stationary policy.
        long = occupancy_measures(m.with_(horizon=600), pi)
        np.testing.assert_allclose(occ.discounted_sa, long.discounted_sa, atol=1e-10)


def test_shape_errors():
    m = dense_random_mdp(S=5, A=2, horizon=4)
    with pytest.raises(ValueError, match="policy has shape"):
        occupancy_measures(m, np.ones((3, 5, 2)) / 2)
    mi = m.with_(horizon=None, discount=0.5)
    with pytest.raises(ValueError, match="stationary"):
        occupancy_measures(mi, np.ones((4, 5, 2)) / 2)
