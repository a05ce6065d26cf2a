"""Potential shaping (Theorem 4.2, Remark 4.1) and decomposability (Definition 4.3)."""
import numpy as np
import pytest
import scipy.sparse as sp

from mce_irl_ros.core import envs
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.metrics import hard_value_iteration
from mce_irl_ros.core.shaping import (
    RewardTerms,
    as_reward_terms,
    is_decomposable,
    linked_components,
    potential_shaping,
)
from mce_irl_ros.core.soft_vi import soft_value_iteration

TOL = 1e-9


def _rewards(task, rng):
    S, A = task.mdp.n_states, task.mdp.n_actions
    return {"state": rng.standard_normal(S), "state_action": rng.standard_normal((S, A)),
            "triple": rng.standard_normal((S, A, S))}


# ------------------------------------------------------------- output layouts
def test_shaping_layouts_agree():
    rng = np.random.default_rng(0)
    task = envs.random_mdp(9, 3, 3, seed=0, discount=0.8, sparse=True)
    mdp = task.mdp
    phi = rng.standard_normal(9)
    for r in _rewards(task, rng).values():
        dense = potential_shaping(mdp, r, phi, output="dense")
        spars = potential_shaping(mdp, r, phi, output="sparse")
        terms = potential_shaping(mdp, r, phi, output="terms")
        assert dense.shape == (9, 3, 9)
        assert sp.issparse(spars) and spars.shape == (27, 9)
        P = mdp.transition_matrix
        np.testing.assert_array_equal(spars.indptr, P.indptr)   # aligned with T's pattern
        np.testing.assert_array_equal(spars.indices, P.indices)
        assert isinstance(terms, RewardTerms)
        np.testing.assert_allclose(terms.dense(), dense, atol=1e-13)
        # brute force r + gamma phi(s') - phi(s)
        R = as_reward_terms(r, 9, 3).dense()
        np.testing.assert_allclose(dense, R + 0.8 * phi[None, None, :] - phi[:, None, None], atol=1e-13)
        # every layout has the same expected reward E_{s'}[r'] = E r + gamma P phi - phi
        want = mdp.expected_reward(R) + 0.8 * mdp.expect_next(phi) - phi[:, None]
        np.testing.assert_allclose(mdp.expected_reward(dense), want, atol=1e-12)
        np.testing.assert_allclose(mdp.expected_reward(spars), want, atol=1e-12)
        np.testing.assert_allclose(terms.expected(mdp), want, atol=1e-12)
    # auto: dense for dense MDPs, sparse for sparse ones
    dmdp = envs.random_mdp(9, 3, 3, seed=0, discount=0.8, sparse=False).mdp
    assert isinstance(potential_shaping(dmdp, np.zeros(9), phi), np.ndarray)
    assert sp.issparse(potential_shaping(mdp, np.zeros(9), phi))
    with pytest.raises(ValueError):
        potential_shaping(mdp, np.zeros(9), np.zeros(8))


# ------------------------------------------------------------- Theorem 4.2
@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("sparse", [False, True])
def test_theorem_4_2_infinite_horizon(backup, seed, sparse):
    """Soft advantages are invariant to r' = r + gamma phi(s') - phi(s), and Q' = Q - phi (eq. 94).

    (mellowmax is shift-equivariant like log-sum-exp, so the proof carries over.)
    """
    rng = np.random.default_rng(100 + seed)
    task = envs.random_mdp(15, 4, 3, seed=seed, discount=0.9, sparse=sparse)
    mdp = task.mdp
    phi = 5.0 * rng.standard_normal(15)
    for name, r in _rewards(task, rng).items():
        base = soft_value_iteration(mdp, r, backup=backup, tol=1e-13)
        shaped = soft_value_iteration(mdp, potential_shaping(mdp, r, phi), backup=backup, tol=1e-13)
        assert base.converged and shaped.converged
        np.testing.assert_allclose(shaped.advantage, base.advantage, atol=TOL, rtol=0, err_msg=name)
        np.testing.assert_allclose(shaped.Q, base.Q - phi[:, None], atol=TOL, rtol=0, err_msg=name)
        np.testing.assert_allclose(shaped.policy, base.policy, atol=TOL, rtol=0, err_msg=name)


@pytest.mark.parametrize("gamma", [0.7, 1.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_theorem_4_2_finite_horizon_time_dependent_potential(gamma, seed):
    """Finite horizon, honestly.

    With Q_{H-1} = r (no terminal value), shaping by a *time-independent* phi adds
    gamma^H phi(s_H) to every return -- a terminal reward -- so the soft values
    are not invariant (see the next test).  Theorem 4.2's argument goes through
    step by step for a time-dependent potential phi_t with phi_H = 0:
    r'_t = r + gamma phi_{t+1}(s') - phi_t(s) gives Q'_t = Q_t - phi_t and
    A'_t = A_t.  We realise phi_t as a stationary potential on the time-unrolled
    MDP (state t*S + s), where the ordinary potential_shaping applies, and
    compare its layer-t advantages at time t with the original's A_t.
    """
    rng = np.random.default_rng(seed)
    H, S, A = 6, 10, 3
    task = envs.random_mdp(S, A, 3, seed=seed, horizon=H, discount=gamma)
    mdp = task.mdp
    U = envs.unroll_time(mdp)
    phi_t = 3.0 * rng.standard_normal((H + 1, S))
    phi_t[H] = 0.0
    for name, r in _rewards(task, rng).items():
        base = soft_value_iteration(mdp, r)
        R = as_reward_terms(r, S, A).dense()                       # (S, A, S)
        # r on the unrolled MDP: r((t,s), a, (t+1,s')) = r(s, a, s') (stored on T's pattern)
        Pu = sp.csr_matrix(U.transition_matrix)
        rows = np.repeat(np.arange(Pu.shape[0]), np.diff(Pu.indptr))
        su, au, sn = rows // A, rows % A, Pu.indices
        r_u = sp.csr_matrix((R[su % S, au, sn % S], Pu.indices, Pu.indptr), shape=Pu.shape)
        unrolled = soft_value_iteration(U, r_u)
        shaped = soft_value_iteration(U, potential_shaping(U, r_u, phi_t.reshape(-1)))
        for t in range(H):
            layer = slice(t * S, (t + 1) * S)
            np.testing.assert_allclose(unrolled.advantage[t, layer], base.advantage[t], atol=TOL,
                                       rtol=0, err_msg=f"{name}: unrolling changed A_{t}")
            np.testing.assert_allclose(shaped.advantage[t, layer], base.advantage[t], atol=TOL,
                                       rtol=0, err_msg=f"{name}: A'_{t} != A_{t}")
            np.testing.assert_allclose(shaped.Q[t, layer], base.Q[t] - phi_t[t][:, None], atol=TOL,
                                       rtol=0, err_msg=f"{name}: Q'_{t} != Q_{t} - phi_{t}")


def test_finite_horizon_stationary_potential_is_not_invariant():
    """The caveat above, executed: a stationary phi changes A_{H-1} (by the gamma E[phi(s')] term)."""
    rng = np.random.default_rng(5)
    task = envs.random_mdp(10, 3, 3, seed=5, horizon=5, discount=0.9)
    mdp = task.mdp
    phi = 3.0 * rng.standard_normal(10)
    base = soft_value_iteration(mdp, task.reward)
    shaped = soft_value_iteration(mdp, potential_shaping(mdp, task.reward, phi))
    H = mdp.horizon
    gap = np.abs(shaped.advantage[H - 1] - base.advantage[H - 1]).max()
    assert gap > 1e-2
    # ... and it is exactly the terminal term: the last step sees r + gamma E[phi(s')] - phi(s).
    last = mdp.expected_reward(task.reward) + 0.9 * mdp.expect_next(phi)
    adv_last = last - np.log(np.exp(last).sum(axis=1, keepdims=True))
    np.testing.assert_allclose(shaped.advantage[H - 1], adv_last, atol=1e-12)


# ------------------------------------------------------------- Remark 4.1
def test_remark_4_1_single_state_rescaling_changes_advantage():
    one = envs.single_state((0.0, 1.0), discount=0.9)
    res = soft_value_iteration(one.mdp, one.reward, tol=1e-14)
    r = np.array([0.0, 1.0])
    np.testing.assert_allclose(res.advantage[0], r - np.log(np.exp(r).sum()), atol=1e-10)
    for lam in (0.5, 2.0, 10.0):
        scaled = soft_value_iteration(one.mdp, lam * one.reward, tol=1e-14)
        np.testing.assert_allclose(scaled.advantage[0], lam * r - np.log(np.exp(lam * r).sum()), atol=1e-10)
        assert np.abs(scaled.advantage - res.advantage).max() > 0.05
        assert not np.allclose(scaled.policy, res.policy, atol=1e-3)


@pytest.mark.parametrize("horizon,gamma", [(None, 0.9), (6, 1.0)])
def test_remark_4_1_random_mdps(horizon, gamma):
    for seed in range(3):
        task = envs.random_mdp(12, 3, 3, seed=seed, horizon=horizon, discount=gamma,
                               reward_kind="state_action")
        mdp, r = task.mdp, task.reward
        base = soft_value_iteration(mdp, r, tol=1e-13)
        for lam in (0.5, 3.0):
            scaled = soft_value_iteration(mdp, lam * r, tol=1e-13)
            assert np.abs(scaled.advantage - base.advantage).max() > 1e-2
        # Theorem 4.1 (hard optimality) by contrast survives positive rescaling, and
        # (infinite horizon; a stationary phi is a terminal reward otherwise) shaping.
        phi = np.random.default_rng(seed).standard_normal(12)
        r2 = 3.0 * (r if horizon is not None else potential_shaping(mdp, r, phi))
        Q, _ = hard_value_iteration(mdp, r, tol=1e-13)
        Q2, _ = hard_value_iteration(mdp, r2, tol=1e-13)
        np.testing.assert_array_equal(Q.argmax(axis=-1), Q2.argmax(axis=-1))


# ------------------------------------------------------------- Definition 4.3
def test_decomposability_primer_examples():
    assert not is_decomposable(envs.two_state_cycle(self_loops=False).mdp)
    assert is_decomposable(envs.two_state_cycle(self_loops=True).mdp)
    # The checkerboard argument needs no walls: on an even torus every move flips colour.
    checker = envs.gridworld(6, 4, stay_action=False, boundary="wrap").mdp
    assert not is_decomposable(checker)
    labels = linked_components(checker)
    x, y = np.arange(24) % 6, np.arange(24) // 6
    colour = (x + y) % 2
    assert len(np.unique(labels)) == 2
    assert np.all(labels[colour == 0] == labels[colour == 0][0])
    assert np.all(labels[colour == 1] == labels[colour == 1][0])
    assert labels[colour == 0][0] != labels[colour == 1][0]
    assert is_decomposable(envs.gridworld(6, 4, stay_action=True, boundary="wrap").mdp)
    assert is_decomposable(envs.gridworld(6, 4, stay_action=True).mdp)
    # Slip does not help without stay: it still only moves to neighbours.
    assert not is_decomposable(envs.gridworld(6, 4, stay_action=False, slip=0.3, boundary="wrap").mdp)


def test_decomposability_walls_and_odd_tori_link_the_colours():
    # Clipping at walls creates self-transitions, which link a border cell with its neighbours.
    assert is_decomposable(envs.gridworld(6, 4, stay_action=False, boundary="clip").mdp)
    # An odd cycle is not bipartite.
    assert is_decomposable(envs.gridworld(5, 4, stay_action=False, boundary="wrap").mdp)


def test_states_that_are_nobodys_successor():
    rp = envs.risky_path().mdp       # s0 is never a successor
    assert not is_decomposable(rp)
    assert is_decomposable(rp, only_successors=True)
    labels = linked_components(rp)
    assert labels[0] not in labels[1:]
    assert len(np.unique(labels[1:])) == 1
    assert is_decomposable(envs.single_state((0.0, 1.0)).mdp)


def test_decomposability_dense_sparse_and_explicit_zeros():
    for seed in range(3):
        d = envs.random_mdp(20, 2, 2, seed=seed, sparse=False).mdp
        s = envs.random_mdp(20, 2, 2, seed=seed, sparse=True).mdp
        assert is_decomposable(d) == is_decomposable(s)
        np.testing.assert_array_equal(linked_components(d), linked_components(s))
    # An explicitly stored zero is not a transition.
    P = sp.csr_matrix((np.array([1.0, 0.0, 1.0]), np.array([1, 0, 0]), np.array([0, 2, 3])),
                      shape=(2, 2))
    cyc = TabularMDP(P, np.array([1.0, 0.0]), discount=0.9, n_actions=1)
    assert cyc.nnz == 2          # the explicit zero is dropped on construction
    assert not is_decomposable(cyc)
    # atol: tiny probabilities can be ignored
    T = np.zeros((2, 1, 2))
    T[0, 0] = [1e-12, 1 - 1e-12]
    T[1, 0, 0] = 1.0
    m = TabularMDP(T, np.array([1.0, 0.0]), discount=0.9)
    assert is_decomposable(m) and not is_decomposable(m, atol=1e-9)


def test_decomposability_large_sparse():
    big = envs.random_mdp(100_000, 8, 8, seed=0).mdp
    assert is_decomposable(big)
    assert linked_components(big).shape == (100_000,)
