import numpy as np
import pytest
import scipy.sparse as sp

from mce_irl_ros.core import MDPValidationError, TabularMDP
from tests.core._util import dense_random_mdp, sparse_random_mdp


def test_dense_and_sparse_operators_agree():
    m = dense_random_mdp(S=10, A=3)
    P = sp.csr_matrix(m.transition_matrix)
    ms = TabularMDP(P, m.initial, horizon=m.horizon, discount=m.discount)
    assert ms.is_sparse and not m.is_sparse and ms.n_actions == 3
    v = np.random.default_rng(1).normal(size=10)
    x = np.random.default_rng(2).random((10, 3))
    np.testing.assert_allclose(m.expect_next(v), ms.expect_next(v), atol=1e-14)
    np.testing.assert_allclose(m.push_forward(x), ms.push_forward(x), atol=1e-14)
    T = m.dense_transitions()
    np.testing.assert_allclose(m.expect_next(v), T @ v, atol=1e-14)
    np.testing.assert_allclose(m.push_forward(x), np.einsum("sa,sak->k", x, T), atol=1e-14)


def test_reward_shapes_broadcast_to_expected_reward():
    m = dense_random_mdp(S=6, A=2)
    rng = np.random.default_rng(0)
    r_s = rng.normal(size=6)
    np.testing.assert_allclose(m.expected_reward(r_s), np.repeat(r_s[:, None], 2, axis=1))
    r_sas = rng.normal(size=(6, 2, 6))
    expect = (m.dense_transitions() * r_sas).sum(-1)
    np.testing.assert_allclose(m.expected_reward(r_sas), expect)
    ms = TabularMDP(sp.csr_matrix(m.transition_matrix), m.initial, horizon=4)
    np.testing.assert_allclose(ms.expected_reward(r_sas), expect)
    with pytest.raises(MDPValidationError, match="reward has shape"):
        m.expected_reward(np.zeros(5))
    with pytest.raises(MDPValidationError, match="NaN"):
        m.expected_reward(np.full(6, np.nan))


def test_validation_errors_name_the_problem():
    T = np.full((3, 2, 3), 1 / 3)
    d0 = np.ones(3) / 3
    bad = T.copy()
    bad[1, 0] = [0.5, 0.5, 0.5]
    with pytest.raises(MDPValidationError, match=r"s=1, a=0.*sums to 1.5"):
        TabularMDP(bad, d0, horizon=3)
    neg = T.copy()
    neg[2, 1] = [1.5, -0.5, 0.0]
    with pytest.raises(MDPValidationError, match=r"negative probabilities at \(s=2, a=1\)"):
        TabularMDP(neg, d0, horizon=3)
    with pytest.raises(MDPValidationError, match=r"shape \(S, A, S\)"):
        TabularMDP(np.ones((3, 2, 4)) / 4, d0, horizon=3)
    with pytest.raises(MDPValidationError, match="initial distribution has shape"):
        TabularMDP(T, np.ones(4) / 4, horizon=3)
    with pytest.raises(MDPValidationError, match="initial distribution sums"):
        TabularMDP(T, np.ones(3), horizon=3)
    with pytest.raises(MDPValidationError, match="discount < 1"):
        TabularMDP(T, d0, horizon=None, discount=1.0)
    with pytest.raises(MDPValidationError, match="horizon"):
        TabularMDP(T, d0, horizon=0)
    with pytest.raises(MDPValidationError, match=r"discount must be in \[0, 1\]"):
        TabularMDP(T, d0, horizon=3, discount=1.5)
    P = sp.csr_matrix(np.full((7, 3), 1 / 3))
    with pytest.raises(MDPValidationError, match="rows .* must be S\\*A"):
        TabularMDP(P, d0, horizon=3)


def test_sparse_row_sum_error_and_successors():
    m = sparse_random_mdp(S=20, A=2, k=3)
    nxt, p = m.successors(4, 1)
    assert len(nxt) == 3 and abs(p.sum() - 1) < 1e-12
    P = m.transition_matrix.copy()
    P.data[P.indptr[9]] += 0.1          # row 9 = (s=4, a=1)
    with pytest.raises(MDPValidationError, match=r"s=4, a=1"):
        TabularMDP(P, m.initial, horizon=3)


def test_is_deterministic():
    T = np.zeros((3, 2, 3))
    T[np.arange(3)[:, None], np.arange(2)[None], [[1, 2], [2, 0], [0, 1]]] = 1
    assert TabularMDP(T, [1, 0, 0], horizon=2).is_deterministic()
    assert not dense_random_mdp().is_deterministic()


def test_sparse_index_arrays_compacted_and_transpose_built_on_demand():
    m = sparse_random_mdp(S=20, A=3, k=4)
    P = m.transition_matrix
    assert P.indices.dtype == np.int32 and P.indptr.dtype == np.int32   # 12 B per non-zero to stream
    assert m._PT_cache is None                                          # no transposed copy until needed
    x = np.random.default_rng(0).random((20, 3))
    np.testing.assert_allclose(m.push_forward(x), np.einsum("sa,sak->k", x, m.dense_transitions()),
                               atol=1e-14)
    assert m._PT_cache is not None
