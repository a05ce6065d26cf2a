"""Small fixtures shared by the core tests (kept independent of core.envs)."""
import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core import TabularMDP


def dense_random_mdp(S=12, A=3, horizon=8, discount=0.95, seed=0, concentration=0.5):
    rng = np.random.default_rng(seed)
    T = rng.dirichlet(np.full(S, concentration), size=(S, A))
    d0 = rng.dirichlet(np.ones(S))
    return TabularMDP(T, d0, horizon=horizon, discount=discount)


def sparse_random_mdp(S=40, A=3, k=4, horizon=8, discount=0.95, seed=0):
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(S * A), k)
    cols = np.concatenate([rng.choice(S, size=k, replace=False) for _ in range(S * A)])
    vals = rng.dirichlet(np.ones(k), size=S * A).ravel()
    P = sp.csr_matrix((vals, (rows, cols)), shape=(S * A, S))
    d0 = rng.dirichlet(np.ones(S))
    return TabularMDP(P, d0, horizon=horizon, discount=discount)
