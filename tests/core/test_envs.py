"""Structure of the tabular benchmark tasks (mce_irl_ros.core.envs)."""
import numpy as np
import pytest
import scipy.sparse as sp

from mce_irl_ros.core import envs
from mce_irl_ros.core.mdp import TabularMDP


def row_sums(mdp: TabularMDP) -> np.ndarray:
    return np.asarray(mdp.transition_matrix.sum(axis=1)).reshape(-1)


ALL_TASKS = [
    lambda: envs.risky_path(),
    lambda: envs.gridworld(4, 3, stay_action=True),
    lambda: envs.gridworld(4, 3, stay_action=False, slip=0.2),
    lambda: envs.gridworld(4, 4, stay_action=False, boundary="wrap", sparse=True),
    lambda: envs.windy_cliff(7, 4, wind=0.3),
    lambda: envs.random_mdp(30, 4, 3, seed=1),
    lambda: envs.random_mdp(30, 4, 3, seed=1, sparse=True, reward_kind="state_action", n_features=5),
    lambda: envs.two_state_cycle(False),
    lambda: envs.two_state_cycle(True),
    lambda: envs.single_state((0.0, 1.0)),
]


@pytest.mark.parametrize("make", ALL_TASKS)
def test_every_task_is_a_valid_mdp(make):
    task = make()
    mdp = task.mdp
    S, A = mdp.n_states, mdp.n_actions
    np.testing.assert_allclose(row_sums(mdp), 1.0, atol=1e-12)
    P = mdp.transition_matrix
    assert np.all((P.data if mdp.is_sparse else P) >= 0)
    assert mdp.initial.shape == (S,) and abs(mdp.initial.sum() - 1) < 1e-12
    assert task.reward.shape in ((S,), (S, A))
    if task.features is not None:
        assert task.features.shape[: task.reward.ndim] == task.reward.shape
        if "theta" in task.info:
            np.testing.assert_allclose(task.features @ task.info["theta"], task.reward, atol=1e-12)


def test_risky_path_matches_figure_1_and_seals():
    task = envs.risky_path()
    mdp = task.mdp
    T = mdp.dense_transitions()
    assert (mdp.n_states, mdp.n_actions, mdp.horizon, mdp.discount) == (4, 2, 5, 1.0)
    np.testing.assert_array_equal(mdp.initial, [1, 0, 0, 0])
    np.testing.assert_array_equal(task.reward, [0.0, 0.0, 1.0, -100.0])
    assert T[0, 0, 1] == 1.0                          # sure path s0 -> s1
    np.testing.assert_array_equal(T[0, 1], [0, 0, 0.5, 0.5])  # shortcut: s2 or s3, 50/50
    assert T[1, 0, 2] == 1.0 and T[1, 1, 1] == 1.0    # s1 -> s2, or wait
    for s in (2, 3):                                  # absorbing goal and trap
        np.testing.assert_array_equal(T[s, :, s], [1.0, 1.0])
    # Returns over the horizon (reward of the current state, 5 steps):
    # safe 0,0,1,1,1 = 3; risky 0 + 0.5 * 4 * 1 + 0.5 * 4 * (-100) = -198; best case 4.
    r = task.reward
    safe = r[0] + r[1] + 3 * r[2]
    risky = r[0] + 0.5 * 4 * r[2] + 0.5 * 4 * r[3]
    assert safe == 3.0 and risky == -198.0 and r[0] + 4 * r[2] > safe


def test_risky_path_options():
    mdp = envs.risky_path(horizon=10, discount=0.9).mdp
    assert mdp.horizon == 10 and mdp.discount == 0.9
    assert envs.risky_path(horizon=None, discount=0.9).mdp.horizon is None


def test_gridworld_moves_and_walls():
    task = envs.gridworld(3, 3, stay_action=True)
    T = task.mdp.dense_transitions()
    s = lambda x, y: y * 3 + x  # noqa: E731
    centre = s(1, 1)
    expected = {0: s(1, 0), 1: s(2, 1), 2: s(1, 2), 3: s(0, 1), 4: centre}
    for a, nxt in expected.items():
        assert T[centre, a, nxt] == 1.0
    # walls clip: from the corner (0, 0), up and left stay put
    assert T[s(0, 0), 0, s(0, 0)] == 1.0 and T[s(0, 0), 3, s(0, 0)] == 1.0
    assert task.mdp.is_deterministic()
    assert task.info["goal"] == 8 and task.reward[8] == 1.0 and task.reward.sum() == 1.0


def test_gridworld_slip_probabilities():
    slip = 0.3
    T = envs.gridworld(3, 3, stay_action=False, slip=slip).mdp.dense_transitions()
    centre = 4
    # intended move right with 1 - slip, each other move slip / 3
    np.testing.assert_allclose(T[centre, 1, 5], 1 - slip)
    for other in (1, 7, 3):
        np.testing.assert_allclose(T[centre, 1, other], slip / 3)
    # with stay: 4 other actions
    T5 = envs.gridworld(3, 3, stay_action=True, slip=slip).mdp.dense_transitions()
    np.testing.assert_allclose(T5[centre, 1, 5], 1 - slip)
    np.testing.assert_allclose(T5[centre, 1, centre], slip / 4)


def test_gridworld_wrap_and_sparse_agree_with_dense():
    dense = envs.gridworld(4, 3, stay_action=False, slip=0.1, boundary="wrap", sparse=False).mdp
    spar = envs.gridworld(4, 3, stay_action=False, slip=0.1, boundary="wrap", sparse=True).mdp
    assert spar.is_sparse and not dense.is_sparse
    np.testing.assert_allclose(spar.dense_transitions(), dense.dense_transitions())
    T = dense.dense_transitions()
    # torus: left from x = 0 goes to x = 3 (with probability 1 - slip)
    np.testing.assert_allclose(T[0, 3, 3], 0.9)


def test_gridworld_custom_reward_start():
    r = np.arange(6.0)
    task = envs.gridworld(3, 2, reward=r, start=None)
    np.testing.assert_array_equal(task.reward, r)
    np.testing.assert_allclose(task.mdp.initial, 1 / 6)
    task = envs.gridworld(3, 2, start=(2, 1))
    assert task.mdp.initial[5] == 1.0
    with pytest.raises(ValueError):
        envs.gridworld(3, 2, slip=1.5)


def test_windy_cliff_structure():
    w = 0.25
    task = envs.windy_cliff(6, 3, wind=w)
    T = task.mdp.dense_transitions()
    S, A = 18, 4
    s = lambda x, y: y * 6 + x  # noqa: E731
    info = task.info
    assert info["start"] == 0 and info["goal"] == 5
    np.testing.assert_array_equal(info["cliff"], [1, 2, 3, 4])
    assert np.all(task.reward[info["cliff"]] == -100.0) and task.reward[5] == 10.0
    assert task.reward[s(0, 0)] == -1.0 and task.reward[s(3, 2)] == -1.0
    for c in info["cliff"]:                      # falling in sends you back to the start
        np.testing.assert_array_equal(T[c, :, 0], np.ones(A))
    np.testing.assert_array_equal(T[5, :, 5], np.ones(A))   # goal absorbing
    # wind pushes one row towards the cliff (y - 1)
    np.testing.assert_allclose(T[s(2, 2), 1, s(3, 2)], 1 - w)
    np.testing.assert_allclose(T[s(2, 2), 1, s(3, 1)], w)
    # at the start, moving up: intended (0,1) with 1-w, blown back to (0,0) with w
    np.testing.assert_allclose(T[s(0, 0), 2, s(0, 1)], 1 - w)
    np.testing.assert_allclose(T[s(0, 0), 2, s(0, 0)], w)
    assert T.shape == (S, A, S)


def test_random_mdp_structure_and_seeding():
    S, A, b = 50, 3, 4
    t1 = envs.random_mdp(S, A, b, seed=7, sparse=True)
    t2 = envs.random_mdp(S, A, b, seed=7, sparse=True)
    t3 = envs.random_mdp(S, A, b, seed=8, sparse=True)
    P1, P2, P3 = (t.mdp.transition_matrix for t in (t1, t2, t3))
    assert (P1 != P2).nnz == 0 and (P1 != P3).nnz > 0
    np.testing.assert_array_equal(t1.reward, t2.reward)
    assert P1.nnz == S * A * b
    counts = np.diff(P1.indptr)
    assert np.all(counts == b)                  # b distinct successors per (s, a)
    for row in range(S * A):
        cols = P1.indices[P1.indptr[row]:P1.indptr[row + 1]]
        assert len(np.unique(cols)) == b
    assert np.all(P1.data > 0)
    np.testing.assert_allclose(row_sums(t1.mdp), 1.0, atol=1e-12)
    # random (not one-hot / not uniform) initial distribution
    assert np.all(t1.mdp.initial > 0) and t1.mdp.initial.std() > 0
    # dense version is the same MDP
    d = envs.random_mdp(S, A, b, seed=7, sparse=False)
    np.testing.assert_allclose(d.mdp.dense_transitions(), t1.mdp.dense_transitions())
    np.testing.assert_allclose(d.mdp.initial, t1.mdp.initial)


def test_random_mdp_successors_cover_the_state_space():
    # Floyd's sampling is uniform: every state is hit roughly equally often.
    t = envs.random_mdp(20, 5, 5, seed=3, sparse=True)
    hits = np.bincount(t.mdp.transition_matrix.indices, minlength=20)
    assert hits.min() > 0.4 * hits.mean() and hits.max() < 1.6 * hits.mean()


def test_random_mdp_features_and_reward_kinds():
    t = envs.random_mdp(12, 3, 2, seed=0, n_features=4)
    assert t.features.shape == (12, 4) and t.reward.shape == (12,)
    np.testing.assert_allclose(t.features @ t.info["theta"], t.reward)
    t = envs.random_mdp(12, 3, 2, seed=0, n_features=4, reward_kind="state_action", horizon=6)
    assert t.features.shape == (12, 3, 4) and t.reward.shape == (12, 3)
    assert t.mdp.horizon == 6
    t = envs.random_mdp(12, 3, 2, seed=0, reward_kind="state_action")
    assert t.features is None and t.reward.shape == (12, 3)
    assert envs.random_mdp(12, 3, 2, seed=0, initial="first").mdp.initial[0] == 1.0
    with pytest.raises(ValueError):
        envs.random_mdp(5, 2, 6)
    with pytest.raises(ValueError):
        envs.random_mdp(5, 2, 2, reward_kind="nope")


def test_random_mdp_large_is_sparse_csr():
    S, A, b = 100_000, 8, 8
    t = envs.random_mdp(S, A, b, seed=0)
    P = t.mdp.transition_matrix
    assert t.mdp.is_sparse and sp.issparse(P)
    assert P.shape == (S * A, S) and P.nnz == S * A * b
    assert t.reward.shape == (S,) and t.mdp.initial.shape == (S,)


def test_two_state_cycle_and_single_state():
    T = envs.two_state_cycle(False).mdp.dense_transitions()
    assert T.shape == (2, 1, 2)
    np.testing.assert_array_equal(T[:, 0], [[0, 1], [1, 0]])
    T = envs.two_state_cycle(True).mdp.dense_transitions()
    assert T.shape == (2, 2, 2)
    np.testing.assert_array_equal(T[:, 1], np.eye(2))
    one = envs.single_state((0.0, 1.0, 2.0))
    assert one.mdp.n_states == 1 and one.mdp.n_actions == 3 and one.reward.shape == (1, 3)


def test_unroll_time_layers():
    base = envs.random_mdp(6, 2, 3, seed=2, horizon=4, discount=0.8, sparse=True).mdp
    u = envs.unroll_time(base)
    S, H = 6, 4
    assert u.n_states == (H + 1) * S and u.horizon == H and u.discount == 0.8
    P = u.dense_transitions()
    Pb = base.dense_transitions()
    for t in range(H):
        blk = P[t * S:(t + 1) * S, :, (t + 1) * S:(t + 2) * S]
        np.testing.assert_allclose(blk, Pb)
        assert P[t * S:(t + 1) * S].sum() == pytest.approx(S * 2)
    np.testing.assert_allclose(P[H * S:, :, H * S:], np.repeat(np.eye(S)[:, None, :], 2, axis=1))
    np.testing.assert_allclose(u.initial[:S], base.initial)
    with pytest.raises(ValueError):
        envs.unroll_time(base.with_(horizon=None, discount=0.9))
