"""The numba kernel against the numpy/scipy reference (issue #34), lazy tables, float32,
threads, and the input checks.  Small MDPs only: every test runs in well under a second
once the kernels are compiled (cache=True; the first run compiles for a few seconds)."""
import numpy as np
import pytest
import scipy.sparse as sp

import mce_irl_ros.core.soft_vi as sv
from mce_irl_ros.core import MDPValidationError, TabularMDP, mce_irl
from mce_irl_ros.core import kernels as kn
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.soft_vi import LazyTable, soft_value_iteration

pytest.importorskip("numba")


def kernel_mdp(S=300, A=4, k=5, horizon=20, discount=0.97, seed=0, n_absorbing=10, dtype=np.float64,
               table_dtype=np.float64):
    """Random sparse MDP with ``n_absorbing`` absorbing states (every action a self-loop)."""
    rng = np.random.default_rng(seed)
    cols = np.stack([rng.choice(S, size=k, replace=False) for _ in range(S * A)])
    vals = rng.dirichlet(np.full(k, 0.5), size=S * A)
    absorbing = rng.choice(S, size=n_absorbing, replace=False)
    for s in absorbing:
        rows = s * A + np.arange(A)
        cols[rows] = np.arange(k)[None, :] + (s - k if s >= k else 0)
        cols[rows, 0] = s
        cols[rows] = np.sort(cols[rows], axis=1)
        vals[rows] = 0.0
        vals[rows, np.flatnonzero(cols[rows[0]] == s)[0]] = 1.0
    P = sp.csr_matrix((vals.ravel().astype(table_dtype), cols.ravel(), np.arange(0, S * A * k + 1, k)),
                      shape=(S * A, S))
    d0 = rng.dirichlet(np.ones(S))
    mdp = TabularMDP(P, d0, horizon=horizon, discount=discount, dtype=dtype)
    r = rng.normal(size=(S, A))
    r[rng.choice(S, size=S // 5, replace=False)] = 0.0          # zero-reward states
    r[absorbing] = 0.0
    return mdp, r


@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
@pytest.mark.parametrize("gamma", [1.0, 0.93])
def test_finite_horizon_kernel_matches_reference(backup, gamma):
    mdp, r = kernel_mdp(discount=gamma)
    a = soft_value_iteration(mdp, r, backup=backup, engine="numba", store="dense")
    b = soft_value_iteration(mdp, r, backup=backup, engine="numpy", store="dense")
    assert a.engine == "numba" and b.engine == "numpy"
    assert np.abs(a.V - b.V).max() <= 1e-10
    assert np.abs(a.Q - b.Q).max() <= 1e-10
    assert np.abs(a.policy - b.policy).max() <= 1e-10
    oa = occupancy_measures(mdp, a.policy, engine="numba")
    ob = occupancy_measures(mdp, b.policy, engine="numpy")
    assert np.abs(oa.per_time - ob.per_time).max() <= 1e-10
    assert np.abs(oa.discounted_sa - ob.discounted_sa).max() <= 1e-10
    np.testing.assert_allclose(oa.per_time.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
def test_lazy_tables_match_dense_and_fused_occupancy(engine, backup):
    mdp, r = kernel_mdp(seed=1, horizon=15)
    dense = soft_value_iteration(mdp, r, backup=backup, engine="numpy", store="dense")
    lazy = soft_value_iteration(mdp, r, backup=backup, engine=engine, store="lazy")
    assert isinstance(lazy.policy, LazyTable) and isinstance(lazy.Q, LazyTable) and lazy.is_lazy
    assert lazy.policy.shape == dense.policy.shape and len(lazy.policy) == 15
    assert np.abs(lazy.policy[3] - dense.policy[3]).max() <= 1e-12
    assert np.abs(lazy.policy[-1] - dense.policy[-1]).max() <= 1e-12
    assert abs(lazy.policy[2, 7, 1] - dense.policy[2, 7, 1]) <= 1e-12
    assert np.abs(np.asarray(lazy.Q) - dense.Q).max() <= 1e-10
    assert np.abs(lazy.advantage - dense.advantage).max() <= 1e-10
    np.testing.assert_allclose(lazy.policy.sum(axis=-1), 1.0, atol=1e-12)   # delegated to the array
    assert np.abs((lazy.policy * 2.0) - 2 * dense.policy).max() <= 1e-12
    lazy2 = soft_value_iteration(mdp, r, backup=backup, engine=engine, store="lazy")
    o_lazy = occupancy_measures(mdp, lazy2.policy, engine=engine)
    assert lazy2.policy._full is None                    # the fused pass made no (H, S, A) table
    o_ref = occupancy_measures(mdp, dense.policy, engine="numpy")
    assert np.abs(o_lazy.per_time - o_ref.per_time).max() <= 1e-10
    assert np.abs(o_lazy.discounted - o_ref.discounted).max() <= 1e-10
    o_sa = occupancy_measures(mdp, lazy2.policy, engine=engine, per_time_sa=True)
    g = mdp.discount ** np.arange(15)
    assert np.abs(np.tensordot(g, o_sa.per_time_sa, 1) - o_ref.discounted_sa).max() <= 1e-10


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("table", ["float64", "float32"])
def test_policy_table_matches_reference(engine, table):
    """policy_table: pi_t kept for every t; the occupancy pass only scatters (issue #34)."""
    mdp, r = kernel_mdp(seed=8, horizon=20, discount=0.95)
    ref = soft_value_iteration(mdp, r, backup="mellowmax", engine="numpy", store="dense")
    res = soft_value_iteration(mdp, r, backup="mellowmax", engine=engine, store="lazy", policy_table=table)
    assert res.is_lazy and res.policy.table.dtype == np.dtype(table) and res.policy.table.shape == (20, 300, 4)
    assert np.abs(res.V - ref.V).max() <= 1e-10
    tol = 1e-10 if table == "float64" else 1e-5            # the float32 bound of this file
    assert np.abs(res.policy.table - ref.policy).max() <= tol
    assert np.abs(res.policy[3] - ref.policy[3]).max() <= 1e-12   # indexing: exact float64
    occ = occupancy_measures(mdp, res.policy, engine=engine)
    o_ref = occupancy_measures(mdp, ref.policy, engine="numpy")
    assert np.abs(occ.per_time - o_ref.per_time).max() <= tol
    assert np.abs(occ.discounted_sa - o_ref.discounted_sa).max() <= tol
    np.testing.assert_allclose(occ.per_time.sum(axis=1), 1.0, atol=1e-12)   # float32 rows renormalised
    if table == "float64":
        assert res.policy._full is res.policy.table              # the table is the dense policy
    else:
        assert res.policy._full is None
    assert soft_value_iteration(mdp, r, engine=engine, store="dense", policy_table=table).policy.dtype \
        == np.float64                                            # dense: the policy is the table
    old = kn.set_defaults(policy_table=table)
    try:
        assert soft_value_iteration(mdp, r, engine=engine, store="lazy").policy.table.dtype == np.dtype(table)
    finally:
        kn.set_defaults(policy_table=old["policy_table"])
    assert soft_value_iteration(mdp, r, engine=engine, store="lazy").policy.table is None
    with pytest.raises(ValueError, match="policy_table must be one of"):
        soft_value_iteration(mdp, r, policy_table="float16")


@pytest.mark.parametrize("backup", ["logsumexp", "mellowmax"])
def test_infinite_horizon_kernel_matches_reference(backup):
    mdp, r = kernel_mdp(horizon=None, discount=0.9, seed=2)
    a = soft_value_iteration(mdp, r, backup=backup, engine="numba", tol=1e-12)
    b = soft_value_iteration(mdp, r, backup=backup, engine="numpy", tol=1e-12)
    assert a.converged and b.converged and abs(a.iterations - b.iterations) <= 1
    assert np.abs(a.V - b.V).max() <= 1e-10
    assert np.abs(a.policy - b.policy).max() <= 1e-10
    oa = occupancy_measures(mdp, a.policy, engine="numba")
    ob = occupancy_measures(mdp, b.policy, engine="numpy")
    assert np.abs(oa.discounted - ob.discounted).max() <= 1e-10


def test_threads_agree_with_one_thread(monkeypatch):
    import numba
    monkeypatch.setattr(kn, "MIN_BLOCK", 256)             # let a small MDP use every thread
    mdp, r = kernel_mdp(S=2000, A=3, k=4, horizon=12, seed=3)
    n = numba.config.NUMBA_NUM_THREADS
    one = soft_value_iteration(mdp, r, engine="numba", store="lazy", threads=1)
    many = soft_value_iteration(mdp, r, engine="numba", store="lazy", threads=n)
    assert np.array_equal(one.V, many.V)                 # per-state work: bit-identical
    o1 = occupancy_measures(mdp, one.policy, engine="numba", threads=1)
    on = occupancy_measures(mdp, many.policy, engine="numba", threads=n)
    assert np.abs(o1.per_time - on.per_time).max() <= 1e-12
    assert np.abs(o1.discounted_sa - on.discounted_sa).max() <= 1e-12
    # (float64: the dense path's compiled signatures, no compile of its own on a cold cache)
    t1 = soft_value_iteration(mdp, r, engine="numba", store="lazy", threads=1, policy_table="float64")
    tn = soft_value_iteration(mdp, r, engine="numba", store="lazy", threads=n, policy_table="float64")
    assert np.array_equal(t1.policy.table, tn.policy.table)
    ot1 = occupancy_measures(mdp, t1.policy, engine="numba", threads=1)
    otn = occupancy_measures(mdp, tn.policy, engine="numba", threads=n)
    assert np.abs(ot1.per_time - otn.per_time).max() <= 1e-12
    assert kn._chunks(2000, 4) == 4 and kn._chunks(100, 4) == 1
    monkeypatch.undo()
    assert kn._chunks(2000, 4) == 1 and kn._chunks(10**6, 4) == 4


def test_vectorised_exp_against_libm():
    from mce_irl_ros.core.kernels import _numba_impl as impl
    x = np.concatenate([np.linspace(-708.0, 709.0, 20001), np.random.default_rng(9).uniform(-50, 5, 5000),
                        [0.0, -0.0, 1e-300, -1e-300, 0.5 * np.log(2), -0.5 * np.log(2)]])
    out = np.empty_like(x)
    impl.exp_into(x, out)
    ref = np.exp(x)
    assert np.max(np.abs(out - ref) / ref) <= 5e-16
    low = np.array([-708.5, -745.0, -1e300, -np.inf])
    impl.exp_into(low, out[:4])
    assert np.all(out[:4] == 0.0)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_float32_mode_error_vs_float64(engine):
    mdp64, r = kernel_mdp(S=500, horizon=40, seed=4, discount=1.0)
    mdp32 = TabularMDP(mdp64.transition_matrix.astype(np.float32), mdp64.initial, horizon=40,
                       discount=1.0, dtype=np.float32)
    a = soft_value_iteration(mdp32, r, engine=engine, store="lazy")
    b = soft_value_iteration(mdp64, r, engine="numpy", store="dense")
    assert a.V.dtype == np.float32
    rel = np.abs(a.V - b.V).max() / np.abs(b.V).max()
    assert rel <= 1e-5, rel
    oa = occupancy_measures(mdp32, a.policy, engine=engine)
    ob = occupancy_measures(mdp64, b.policy, engine="numpy")
    assert np.abs(oa.per_time - ob.per_time).max() <= 1e-5


def test_float32_table_accepted_with_scaled_tolerance():
    rng = np.random.default_rng(5)
    S, A, k = 50, 2, 8
    vals = rng.dirichlet(np.ones(k), size=S * A).astype(np.float32)
    vals /= vals.sum(axis=1, keepdims=True)                  # normalised in float32
    cols = np.stack([rng.choice(S, size=k, replace=False) for _ in range(S * A)])
    P32 = sp.csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, S * A * k + 1, k)), shape=(S * A, S))
    m = TabularMDP(P32, np.full(S, 1 / S), horizon=5)          # float64 compute, float32 table
    assert m.dtype == np.float64 and np.all(m.row_tolerance() >= 4 * np.finfo(np.float32).eps * k)
    bad = P32.copy()
    bad.data[3 * k + 1] += 1e-4                             # row 3 = (s=1, a=1)
    with pytest.raises(MDPValidationError, match=r"s=1, a=1\) \(row 3\)"):
        TabularMDP(bad, np.full(S, 1 / S), horizon=5)
    # a float64 table keeps the 1e-8 tolerance
    assert np.all(TabularMDP(P32.astype(np.float64), np.full(S, 1 / S), horizon=5,
                             validate=False).row_tolerance() == 1e-8)


def test_bad_input_named_before_computing():
    S, A = 4, 2
    indptr = np.arange(0, S * A + 1)
    good = np.array([0, 1, 2, 3, 0, 1, 2, 3])
    d0 = np.full(S, 0.25)
    bad_idx = good.copy()
    bad_idx[5] = 7
    with pytest.raises(MDPValidationError, match=r"column index 7 out of range \[0, 4\) in row 5"):
        TabularMDP(sp.csr_matrix((np.ones(8), bad_idx, indptr), shape=(S * A, S)), d0, horizon=3)
    bad_idx[5] = -1
    with pytest.raises(MDPValidationError, match="row 5"):
        TabularMDP(sp.csr_matrix((np.ones(8), bad_idx, indptr), shape=(S * A, S)), d0, horizon=3)
    data = np.ones(8)
    data[6] = np.nan
    with pytest.raises(MDPValidationError, match=r"non-finite values at \(s=3, a=0\)"):
        TabularMDP(sp.csr_matrix((data, good, indptr), shape=(S * A, S)), d0, horizon=3)
    data[6] = -1.0
    with pytest.raises(MDPValidationError, match=r"negative probabilities at \(s=3, a=0\)"):
        TabularMDP(sp.csr_matrix((data, good, indptr), shape=(S * A, S)), d0, horizon=3)
    m = TabularMDP(sp.csr_matrix((np.ones(8), good, indptr), shape=(S * A, S)), d0, horizon=3)
    with pytest.raises(MDPValidationError, match="reward has shape"):
        soft_value_iteration(m, np.zeros((S + 1, A)), engine="numba")
    bad_d0 = d0.copy()
    bad_d0[2] = -0.25
    with pytest.raises(MDPValidationError, match="first at s=2"):
        TabularMDP(sp.csr_matrix((np.ones(8), good, indptr), shape=(S * A, S)), bad_d0, horizon=3)


def test_refuses_a_problem_that_does_not_fit(monkeypatch):
    mdp, r = kernel_mdp(S=100, horizon=10)
    monkeypatch.setattr(kn, "available_memory", lambda: 10_000)
    with pytest.raises(MemoryError, match=r"soft value iteration .* needs .* GiB but only"):
        soft_value_iteration(mdp, r, engine="numba")
    # 100 states, A = 4, H = 10: V + scratch 17.6 kB fit in 30 kB, with a float64 policy table (+32 kB) not
    monkeypatch.setattr(kn, "available_memory", lambda: 30_000)
    soft_value_iteration(mdp, r, engine="numba", store="lazy")
    with pytest.raises(MemoryError, match=r"policy_table=float64\) needs"):
        soft_value_iteration(mdp, r, engine="numba", store="lazy", policy_table="float64")
    monkeypatch.undo()
    res = soft_value_iteration(mdp, r, store="lazy")
    monkeypatch.setattr(kn, "available_memory", lambda: 10_000)
    with pytest.raises(MemoryError, match="materialising the policy table"):
        np.asarray(res.policy)
    with pytest.raises(MemoryError, match="occupancy measures"):
        occupancy_measures(mdp, res.policy)


def test_auto_engine_and_store(monkeypatch):
    mdp, r = kernel_mdp(S=50, horizon=5)
    res = soft_value_iteration(mdp, r)
    assert res.engine == "numpy" and isinstance(res.policy, np.ndarray)   # small: reference, dense
    assert kn.resolve_engine("auto", mdp, kn.AUTO_MIN_WORK) == "numba"            # from V alone
    assert kn.resolve_engine("auto", mdp, kn.AUTO_MIN_WORK, lazy=False) == "numpy"  # dense, small
    assert kn.resolve_engine("auto", mdp, kn.AUTO_MIN_WORK - 1) == "numpy"
    assert kn.resolve_engine("auto", mdp, kn.AUTO_DENSE_MIN_WORK - 1, lazy=False) == "numpy"
    assert kn.resolve_engine("auto", mdp, kn.AUTO_DENSE_MIN_WORK, lazy=False) == "numba"  # dense, big
    dmdp = TabularMDP(mdp.transition_matrix.toarray().reshape(50, 4, 50), mdp.initial, horizon=5)
    assert kn.resolve_engine("auto", dmdp, 1e18) == "numpy"                     # dense T: BLAS
    monkeypatch.setattr(kn, "AUTO_DENSE_MIN_WORK", 0)     # a "big" dense pass: the kernel, dense tables
    big = soft_value_iteration(mdp, r)
    assert big.engine == "numba" and isinstance(big.policy, np.ndarray)
    assert np.abs(big.V - res.V).max() <= 1e-10 and np.abs(big.policy - res.policy).max() <= 1e-10
    o_big, o_ref = occupancy_measures(mdp, big.policy), occupancy_measures(mdp, res.policy, engine="numpy")
    assert np.abs(o_big.per_time - o_ref.per_time).max() <= 1e-10
    assert soft_value_iteration(mdp, r, store="lazy").policy.table is None   # auto: no policy_table
    monkeypatch.undo()
    assert kn.dense_tables_fit(1e6) and not kn.dense_tables_fit(1e18)
    old = kn.set_defaults(engine="numba")
    try:
        assert soft_value_iteration(mdp, r).engine == "numba"
    finally:
        kn.set_defaults(**{"engine": old["engine"]})
    with pytest.raises(ValueError, match="engine must be one of"):
        soft_value_iteration(mdp, r, engine="cuda")
    with pytest.raises(ValueError, match="store must be one of"):
        soft_value_iteration(mdp, r, store="disk")


def test_mce_irl_with_lazy_tables_and_kernel(monkeypatch):
    from mce_irl_ros.core.envs import random_mdp
    task = random_mdp(n_states=30, n_actions=3, branching=4, horizon=8, discount=1.0, sparse=True,
                      n_features=3, seed=6)
    mdp = task.mdp
    expert = soft_value_iteration(mdp, task.reward)
    demo = occupancy_measures(mdp, expert.policy)
    ref = mce_irl(mdp, task.features, demo, method="newton", gap_tol=1e-8, max_iter=15)
    monkeypatch.setattr(sv, "DENSE_AUTO_BYTES", 0)          # force lazy tables
    old = kn.set_defaults(engine="numba")
    try:
        fit = mce_irl(mdp, task.features, demo, method="newton", gap_tol=1e-8, max_iter=15)
    finally:
        kn.set_defaults(engine=old["engine"])
    assert isinstance(fit.policy, LazyTable)
    assert fit.converged == ref.converged and fit.iterations == ref.iterations
    assert fit.feature_gap <= 1e-6
    np.testing.assert_allclose(fit.theta, ref.theta, atol=1e-6)
    assert fit.policy._full is None                         # hessp did not materialise pi


def test_hessp_with_lazy_tables_matches_dense(monkeypatch):
    from mce_irl_ros.core.demonstrations import expert_visitation
    from mce_irl_ros.core.envs import random_mdp
    from mce_irl_ros.core.mce_irl import LinearIRLObjective
    task = random_mdp(n_states=40, n_actions=3, branching=4, horizon=9, discount=0.95, sparse=True,
                      n_features=3, seed=7)
    mdp = task.mdp
    demo = expert_visitation(mdp, occupancy_measures(mdp, soft_value_iteration(mdp, task.reward).policy))
    theta, v = np.array([0.3, -0.2, 0.5]), np.array([1.0, -2.0, 0.5])
    dense = LinearIRLObjective(mdp, task.features, demo).hessp(theta, v)
    monkeypatch.setattr(sv, "DENSE_AUTO_BYTES", 0)          # force lazy tables
    obj = LinearIRLObjective(mdp, task.features, demo)
    lazy = obj.hessp(theta, v)
    assert obj.solution(theta)[2].is_lazy and obj.solution(theta)[2].policy._full is None
    np.testing.assert_allclose(lazy, dense, rtol=1e-10, atol=1e-12)
