"""Evaluation metrics: EPIC distance, policy returns, KL, feature gaps.

EPIC (Gleave et al. 2020, "Quantifying Differences in Reward Functions")
-----------------------------------------------------------------------
The canonically shaped reward is

    C(R)(s,a,s') = R(s,a,s') + E[gamma R(s',A,S') - R(s,A,S') - gamma R(S,A,S')],

with ``S, S' ~ D_S`` and ``A ~ D_A`` independent, and the EPIC distance is the
Pearson distance ``D_rho = sqrt((1 - rho) / 2)`` between ``C(R1)`` and ``C(R2)``
for ``(s, a, s')`` drawn from a coverage distribution.  It lies in ``[0, 1]``:
``0`` for rewards equivalent up to potential shaping and positive rescaling,
``1`` for a negation, about ``sqrt(1/2) = 0.707`` for independent rewards.

Everything here is exact and never forms an ``(S, A, S)`` tensor for ``(S,)``,
``(S, A)``, sparse or :class:`~mce_irl_ros.core.shaping.RewardTerms` rewards:
a canonical reward is again ``F(s,a) + G(s') + R(s,a,s')`` (only ``F`` and
``G`` change), and the Pearson moments of such sums have closed forms under
the product coverage and are O(nnz) sums under the transition coverage.
``n_samples`` switches to a Monte-Carlo estimate instead (for checking).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.shaping import RewardTerms, as_reward_terms
from mce_irl_ros.core.soft_vi import soft_value_iteration

__all__ = [
    "canonicalize_reward",
    "epic_distance",
    "pearson_distance",
    "expected_reward",
    "policy_return",
    "optimal_policy_return",
    "hard_value_iteration",
    "expected_kl",
    "expected_features",
    "feature_gap",
    "FeatureGap",
    "normalised_return",
    "state_energy_distance",
]


# ----------------------------------------------------------------- helpers
def _dist(x, n: int, name: str) -> np.ndarray:
    if x is None:
        return np.full(n, 1.0 / n)
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.shape != (n,) or (x < 0).any() or not np.isfinite(x).all() or x.sum() <= 0:
        raise ValueError(f"{name} must be a non-negative ({n},) vector with positive mass")
    return x / x.sum()


def _infer_sizes(rewards, mdp: TabularMDP | None):
    if mdp is not None:
        return mdp.n_states, mdp.n_actions
    S = A = None
    for r in rewards:
        if isinstance(r, RewardTerms):
            S, A = r.n_states, r.n_actions
        elif sp.issparse(r):
            S, A = r.shape[1], r.shape[0] // r.shape[1]
        else:
            shp = np.shape(r)
            S = shp[0]
            if len(shp) >= 2:
                A = shp[1]
    return S, (1 if A is None else A)


def _terms(reward, S: int, A: int) -> RewardTerms:
    t = as_reward_terms(reward, S, A)
    if (t.n_states, t.n_actions) != (S, A):
        raise ValueError(f"reward is for (S, A) = ({t.n_states}, {t.n_actions}), expected ({S}, {A})")
    return t


def _sa(t: RewardTerms) -> np.ndarray:
    return np.zeros((t.n_states, t.n_actions)) if t.sa is None else np.asarray(t.sa, dtype=np.float64)


def _nxt(t: RewardTerms) -> np.ndarray:
    return np.zeros(t.n_states) if t.next_state is None else np.asarray(t.next_state, dtype=np.float64)


def canonicalize_reward(reward, discount: float, *, n_states: int | None = None,
                        n_actions: int | None = None, state_dist=None,
                        action_dist=None) -> RewardTerms:
    """EPIC's canonically shaped reward ``C(R)`` as :class:`RewardTerms` (exact).

    ``state_dist`` (``D_S``) and ``action_dist`` (``D_A``) default to uniform.
    """
    S0, A0 = _infer_sizes([reward], None)
    t = _terms(reward, S0 if n_states is None else n_states, A0 if n_actions is None else n_actions)
    S, A = t.n_states, t.n_actions
    p = _dist(state_dist, S, "state_dist")
    q = _dist(action_dist, A, "action_dist")
    gamma = float(discount)
    F, G = _sa(t), _nxt(t)
    # m(x) = E_{A~q, S''~p} R(x, A, S'')
    inner = F + float(p @ G)
    M = t.triple_matrix()
    if M is not None:
        inner = inner + np.asarray(M @ p).reshape(S, A)
    m = inner @ q
    c = float(p @ m)
    return RewardTerms(S, A, sa=F - m[:, None] - gamma * c, next_state=G + gamma * m, triple=t.triple)


def _product_moments(X: RewardTerms, Y: RewardTerms, w_sa: np.ndarray, p: np.ndarray):
    """Weighted covariance and variances of X and Y under w_sa(s,a) * p(s')."""
    _S, _A = X.n_states, X.n_actions
    F1, G1, R1 = _sa(X).reshape(-1), _nxt(X), X.triple_matrix()
    F2, G2, R2 = _sa(Y).reshape(-1), _nxt(Y), Y.triple_matrix()

    def mean(F, G, R):
        mu = w_sa @ F + p @ G
        if R is not None:
            mu += w_sa @ np.asarray(R @ p).reshape(-1)
        return float(mu)

    # Centre the s' term and then the (s,a) term, so that the second moments below
    # are covariances (and round-off stays relative to the spread, not the mean).
    G1 = G1 - p @ G1
    G2 = G2 - p @ G2
    F1 = F1 - mean(F1, G1, R1)
    F2 = F2 - mean(F2, G2, R2)

    def second(Fa, Ga, Ra, Fb, Gb, Rb):
        out = w_sa @ (Fa * Fb) + (w_sa @ Fa) * (p @ Gb) + (w_sa @ Fb) * (p @ Ga) + p @ (Ga * Gb)
        if Rb is not None:
            out += w_sa @ (Fa * np.asarray(Rb @ p).reshape(-1))
            out += w_sa @ np.asarray(Rb @ (p * Ga)).reshape(-1)
        if Ra is not None:
            out += w_sa @ (Fb * np.asarray(Ra @ p).reshape(-1))
            out += w_sa @ np.asarray(Ra @ (p * Gb)).reshape(-1)
        if Ra is not None and Rb is not None:
            if sp.issparse(Ra):
                RR = Ra.multiply(Rb)
            elif sp.issparse(Rb):
                RR = Rb.multiply(Ra)
            else:
                RR = Ra * Rb
            out += w_sa @ np.asarray(RR @ p).reshape(-1)
        return float(out)

    cov = second(F1, G1, R1, F2, G2, R2)
    v1 = second(F1, G1, R1, F1, G1, R1)
    v2 = second(F2, G2, R2, F2, G2, R2)
    return cov, v1, v2


def _support_values(X: RewardTerms, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    A = X.n_actions
    return X.at(rows // A, rows % A, cols)


def _weighted_moments(x: np.ndarray, y: np.ndarray, w: np.ndarray):
    w = w / w.sum()
    xc = x - w @ x
    yc = y - w @ y
    return float(w @ (xc * yc)), float(w @ (xc * xc)), float(w @ (yc * yc))


def pearson_distance(cov: float, var1: float, var2: float, *, rtol: float = 1e-12,
                     scale: float = 1.0) -> float:
    """``sqrt((1 - rho) / 2)`` from moments.

    A variance below ``rtol * scale**2`` counts as zero: if both are zero the
    rewards are (canonically) constant and hence equivalent -> ``0.0``; if only
    one is, the correlation is undefined -> ``nan``.
    """
    z1 = var1 <= rtol * scale ** 2
    z2 = var2 <= rtol * scale ** 2
    if z1 and z2:
        return 0.0
    if z1 or z2:
        return float("nan")
    rho = cov / np.sqrt(var1 * var2)
    rho = float(np.clip(rho, -1.0, 1.0))
    return float(np.sqrt(max(0.0, (1.0 - rho) / 2.0)))


def epic_distance(
    r1,
    r2,
    mdp: TabularMDP | None = None,
    coverage_states=None,
    coverage_actions=None,
    discount: float | None = None,
    *,
    coverage: str | np.ndarray | sp.spmatrix = "uniform",
    canon_states=None,
    canon_actions=None,
    n_samples: int | None = None,
    rng: int | np.random.Generator | None = None,
) -> float:
    """EPIC pseudometric between two tabular rewards (0 = equivalent, 1 = opposite).

    Parameters
    ----------
    r1, r2: ``(S,)``, ``(S, A)``, ``(S, A, S)``, sparse ``(S*A, S)`` or
        :class:`RewardTerms` (mixtures allowed).  ``(S,)`` is ``r(s)`` of the
        current state.
    mdp: supplies ``S``, ``A``, the default ``discount`` and, for
        ``coverage="transitions"``, ``T``.
    coverage_states, coverage_actions: distributions over states ``(S,)`` and
        actions ``(A,)`` of the coverage (default uniform); also ``D_S`` and ``D_A``
        of the canonicalisation unless ``canon_states``/``canon_actions`` are given.
    discount: ``gamma`` of the canonicalisation (default ``mdp.discount``; required
        without an ``mdp``).  Must match the ``gamma`` of any shaping to be ignored.
    coverage:
        ``"uniform"``: ``(s, a, s') ~ coverage_states x coverage_actions x coverage_states``
        (with the defaults: uniform over all ``S*A*S`` triples);
        ``"transitions"``: ``s ~ coverage_states, a ~ coverage_actions, s' ~ T(.|s,a)``;
        an array of non-negative weights, dense ``(S, A, S)`` or sparse ``(S*A, S)``.
    n_samples: estimate the Pearson correlation from this many sampled triples
        instead of computing it exactly (exact is O(S*A + nnz) and the default
        for every size).
    rng: seed or Generator for ``n_samples``.
    """
    S, A = _infer_sizes([r1, r2], mdp)
    if discount is None:
        if mdp is None:
            raise ValueError("epic_distance needs a discount (or an mdp to take it from)")
        discount = mdp.discount
    ps = _dist(coverage_states, S, "coverage_states")
    qa = _dist(coverage_actions, A, "coverage_actions")
    cs = ps if canon_states is None else _dist(canon_states, S, "canon_states")
    ca = qa if canon_actions is None else _dist(canon_actions, A, "canon_actions")
    C1 = canonicalize_reward(_terms(r1, S, A), discount, state_dist=cs, action_dist=ca)
    C2 = canonicalize_reward(_terms(r2, S, A), discount, state_dist=cs, action_dist=ca)
    w_sa = (ps[:, None] * qa[None, :]).reshape(-1)

    if isinstance(coverage, str) and coverage not in ("uniform", "transitions"):
        raise ValueError(f"coverage must be 'uniform', 'transitions' or an array, got {coverage!r}")
    if isinstance(coverage, str) and coverage == "transitions" and mdp is None:
        raise ValueError("coverage='transitions' needs the mdp")

    if n_samples is not None:
        gen = np.random.default_rng(rng)
        n = int(n_samples)
        sa = gen.choice(S * A, size=n, p=w_sa)
        if isinstance(coverage, str) and coverage == "uniform":
            nxt = gen.choice(S, size=n, p=ps)
        else:
            W = _coverage_matrix(coverage, mdp, S, A, w_sa)
            rows_all = np.repeat(np.arange(S * A), np.diff(W.indptr))
            flat = W.data / W.data.sum()
            pick = gen.choice(len(flat), size=n, p=flat)
            sa, nxt = rows_all[pick], W.indices[pick]
        x = _support_values(C1, sa, nxt)
        y = _support_values(C2, sa, nxt)
        cov, v1, v2 = _weighted_moments(x, y, np.ones(n))
        scale = max(np.abs(x).max(), np.abs(y).max(), 1e-300)
        return pearson_distance(cov, v1, v2, scale=scale)

    if isinstance(coverage, str) and coverage == "uniform":
        if any(t.triple is not None and not sp.issparse(t.triple) for t in (C1, C2)):
            # A dense (S, A, S) term is already S*A*S numbers: evaluate explicitly,
            # which centres exactly (better round-off than the closed form).
            x, y = C1.dense().reshape(-1), C2.dense().reshape(-1)
            cov, v1, v2 = _weighted_moments(x, y, np.outer(w_sa, ps).reshape(-1))
            scale = max(np.abs(x).max(), np.abs(y).max(), 1e-300)
            return pearson_distance(cov, v1, v2, scale=scale)
        cov, v1, v2 = _product_moments(C1, C2, w_sa, ps)
        scale = _scale(C1, C2)
        return pearson_distance(cov, v1, v2, scale=scale)

    W = _coverage_matrix(coverage, mdp, S, A, w_sa)
    rows = np.repeat(np.arange(S * A), np.diff(W.indptr))
    keep = W.data > 0
    rows, cols, w = rows[keep], W.indices[keep], W.data[keep]
    x = _support_values(C1, rows, cols)
    y = _support_values(C2, rows, cols)
    cov, v1, v2 = _weighted_moments(x, y, w)
    scale = max(np.abs(x).max(initial=0.0), np.abs(y).max(initial=0.0), 1e-300)
    return pearson_distance(cov, v1, v2, scale=scale)


def _scale(*terms: RewardTerms) -> float:
    s = 1e-300
    for t in terms:
        for part in (t.sa, t.next_state):
            if part is not None and np.size(part):
                s = max(s, float(np.abs(part).max()))
        M = t.triple_matrix()
        if M is not None:
            data = M.data if sp.issparse(M) else M
            if np.size(data):
                s = max(s, float(np.abs(data).max()))
    return s


def _coverage_matrix(coverage, mdp, S, A, w_sa) -> sp.csr_matrix:
    """Coverage weights as CSR (S*A, S)."""
    if isinstance(coverage, str):  # "transitions"
        P = sp.csr_matrix(mdp.transition_matrix)
        return sp.csr_matrix(sp.diags(w_sa) @ P)
    if sp.issparse(coverage):
        W = sp.csr_matrix(coverage, dtype=np.float64)
    else:
        W = sp.csr_matrix(np.asarray(coverage, dtype=np.float64).reshape(S * A, S))
    if W.shape != (S * A, S) or (W.data < 0).any() or W.data.sum() <= 0:
        raise ValueError(f"coverage weights must be non-negative with shape ({S * A}, {S}) "
                         f"or ({S}, {A}, {S}) and positive mass")
    return W


# ----------------------------------------------------------------- returns
def expected_reward(mdp: TabularMDP, reward) -> np.ndarray:
    """``E_{s'}[r(s, a, s')]`` ``(S, A)`` for every reward layout (incl. RewardTerms)."""
    if isinstance(reward, RewardTerms) or (sp.issparse(reward) and not mdp.is_sparse):
        return _terms(reward, mdp.n_states, mdp.n_actions).expected(mdp)
    return np.asarray(mdp.expected_reward(reward), dtype=np.float64)


def _time_policy(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    S, A = mdp.n_states, mdp.n_actions
    pi = np.asarray(policy, dtype=np.float64)
    if mdp.horizon is not None:
        H = mdp.horizon
        if pi.shape == (S, A):
            pi = np.broadcast_to(pi, (H, S, A))
        if pi.shape != (H, S, A):
            raise ValueError(f"policy has shape {pi.shape}, expected ({H}, {S}, {A}) or ({S}, {A})")
    elif pi.shape != (S, A):
        raise ValueError(f"infinite-horizon policy must be ({S}, {A}), got {pi.shape}")
    return pi


def policy_return(mdp: TabularMDP, policy: np.ndarray, reward) -> float:
    """Exact ``G(pi) = E[sum_{t<H} gamma^t r(S_t, A_t, S_{t+1})]`` (primer eq. 2).

    Computed as ``<discounted state-action occupancy, E_{s'} r>``; ``policy`` is
    ``(H, S, A)`` or stationary ``(S, A)``.
    """
    pi = _time_policy(mdp, policy)
    occ = occupancy_measures(mdp, pi)
    return float(np.sum(occ.discounted_sa * expected_reward(mdp, reward)))


def hard_value_iteration(mdp: TabularMDP, reward, *, tol: float = 1e-10, max_iter: int = 100_000,
                         tie_tol: float = 1e-9):
    """Optimal (hard) Q values and a greedy policy.

    Returns ``(Q, policy)``: ``(H, S, A)`` each for a finite horizon, ``(S, A)``
    for an infinite one.  Ties (within ``tie_tol`` relative to the Q scale) share
    probability uniformly.
    """
    r = expected_reward(mdp, reward)
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount

    def greedy(q):
        m = q.max(axis=1, keepdims=True)
        tie = q >= m - tie_tol * max(1.0, float(np.abs(q).max()))
        return tie / tie.sum(axis=1, keepdims=True)

    if mdp.horizon is not None:
        H = mdp.horizon
        Q = np.empty((H, S, A))
        Q[H - 1] = r
        for t in range(H - 2, -1, -1):
            Q[t] = r + gamma * mdp.expect_next(Q[t + 1].max(axis=1))
        return Q, np.stack([greedy(Q[t]) for t in range(H)])
    V = np.zeros(S)
    for _ in range(max_iter):
        q = r + gamma * mdp.expect_next(V)
        v_new = q.max(axis=1)
        res = float(np.max(np.abs(v_new - V)))
        V = v_new
        if res <= tol:
            break
    q = r + gamma * mdp.expect_next(V)
    return q, greedy(q)


def optimal_policy_return(mdp: TabularMDP, learned_reward, true_reward, soft: bool = True,
                          *, backup: str = "logsumexp") -> float:
    """Return under ``true_reward`` of the policy optimal for ``learned_reward``.

    ``soft=True``: the MCE (soft VI, ``backup``) policy; ``soft=False``: a greedy
    policy from hard value iteration (ties split uniformly).
    """
    r_learned = expected_reward(mdp, learned_reward)
    if soft:
        policy = soft_value_iteration(mdp, r_learned, backup=backup).policy
    else:
        _, policy = hard_value_iteration(mdp, r_learned)
    return policy_return(mdp, policy, true_reward)


def expected_kl(mdp: TabularMDP, expert_policy: np.ndarray, policy: np.ndarray, *,
                per_step: bool = False) -> float:
    """``E_{expert}[sum_{t<H} gamma^t KL(pi_E,t(.|S_t) || pi_t(.|S_t))]``.

    The KL of each visited state weighted by the expert's discounted state
    occupancy; for ``gamma = 1`` and a finite horizon it is the KL between the
    two trajectory distributions.  ``per_step=True`` divides by the total
    occupancy mass (an average per-step KL).  ``inf`` if the learner gives zero
    probability to an action the expert takes in a visited state.
    """
    piE = _time_policy(mdp, expert_policy)
    pi = _time_policy(mdp, policy)
    occ = occupancy_measures(mdp, piE)
    if mdp.horizon is not None:
        H = mdp.horizon
        weights = occ.per_time[:H] * (mdp.discount ** np.arange(H))[:, None]
    else:
        weights = occ.discounted
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(piE > 0, piE * (np.log(piE) - np.log(pi)), 0.0)
    kl_state = terms.sum(axis=-1)
    vis = weights > 0
    total = float(np.sum(weights[vis] * kl_state[vis]))
    if per_step:
        total /= float(weights.sum())
    return total


# ----------------------------------------------------------------- features
@dataclass
class FeatureGap:
    linf: float
    l2: float
    expert: np.ndarray
    learner: np.ndarray


def _occupancy_sa(x):
    return np.asarray(getattr(x, "discounted_sa", x), dtype=np.float64)


def expected_features(features: np.ndarray, occupancy) -> np.ndarray:
    """``mu = sum_{s,a} D(s,a) phi(s,a)`` for ``(S, d)`` or ``(S, A, d)`` features.

    ``occupancy``: ``(S, A)`` (or ``(S,)`` with state features) discounted
    occupancy, or any object with ``.discounted_sa``.
    """
    phi = np.asarray(features, dtype=np.float64)
    D = _occupancy_sa(occupancy)
    if phi.ndim == 2:
        Ds = D.sum(axis=1) if D.ndim == 2 else D
        return Ds @ phi
    if phi.ndim == 3:
        return np.einsum("sa,sad->d", D, phi)
    raise ValueError(f"features must be (S, d) or (S, A, d), got {phi.shape}")


def feature_gap(features: np.ndarray, expert, learner, mdp: TabularMDP | None = None) -> FeatureGap:
    """``||mu_expert - mu_learner||_inf`` and ``||.||_2``.

    Without ``mdp``, ``expert`` and ``learner`` are occupancies (``(S, A)`` arrays,
    occupancy results, or empirical occupancies); with ``mdp`` they are policies.
    """
    if mdp is not None:
        expert = occupancy_measures(mdp, _time_policy(mdp, expert))
        learner = occupancy_measures(mdp, _time_policy(mdp, learner))
    muE = expected_features(features, expert)
    muL = expected_features(features, learner)
    d = muE - muL
    return FeatureGap(float(np.max(np.abs(d))), float(np.linalg.norm(d)), muE, muL)


def normalised_return(score: float, random: float, expert: float) -> float:
    """``(score - random) / (expert - random)``: 0 = random, 1 = expert (``nan`` if they tie)."""
    den = expert - random
    if den == 0:
        return float("nan")
    return float((score - random) / den)


def _mean_pairwise(a: np.ndarray, b: np.ndarray, chunk: int = 1024) -> float:
    """``mean_{i,j} ||a_i - b_j||_2``, in row chunks (never more than ``chunk x len(b)`` at once)."""
    total = 0.0
    for i in range(0, len(a), chunk):
        d = a[i:i + chunk, None, :] - b[None, :, :]
        total += float(np.sqrt(np.einsum("ijk,ijk->ij", d, d)).sum())
    return total / (len(a) * len(b))


def state_energy_distance(states, reference, *, max_samples: int = 2000, seed: int = 0,
                          standardise: bool = True) -> float:
    """How far a policy's states are from a reference set (the demonstrations'): the energy
    distance ``sqrt(2 E|X - Y| - E|X - X'| - E|Y - Y'|)`` (Szekely & Rizzo) between the two
    samples, ``X`` from ``states`` and ``Y`` from ``reference``, with the Euclidean norm.

    It is 0 only for equal distributions, needs no bandwidth, and for 1-D samples it is
    ``scipy.stats.energy_distance``.  With ``standardise`` (default) every coordinate is first
    divided by the reference's standard deviation (after subtracting its mean; a constant
    coordinate keeps scale 1), so no single feature's units dominate.  Each sample larger than
    ``max_samples`` is thinned to that many rows drawn without replacement (``seed``), which
    keeps the cost ``O(max_samples^2 d)``.  It uses no reward: it is a check of imitation that
    needs only the demonstrations, e.g. to choose among learned rewards by how closely the
    policy trained on each visits the demonstrator's states.

    ``states`` (n, d) and ``reference`` (m, d) (1-D arrays are one coordinate); ValueError on
    an empty sample, a dimension mismatch or a non-finite value.
    """
    x = np.asarray(states, dtype=np.float64)
    y = np.asarray(reference, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    y = y[:, None] if y.ndim == 1 else y
    for name, a in (("states", x), ("reference", y)):
        if a.ndim != 2 or len(a) == 0:
            raise ValueError(f"state_energy_distance: {name} must be a non-empty (n, d) array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"state_energy_distance: {name} has a non-finite value")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"state_energy_distance: states have {x.shape[1]} coordinates, reference {y.shape[1]}")
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[rng.choice(len(x), max_samples, replace=False)]
    if len(y) > max_samples:
        y = y[rng.choice(len(y), max_samples, replace=False)]
    if standardise:
        mu, sd = y.mean(axis=0), y.std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        x, y = (x - mu) / sd, (y - mu) / sd
    e2 = 2.0 * _mean_pairwise(x, y) - _mean_pairwise(x, x) - _mean_pairwise(y, y)
    return float(np.sqrt(max(e2, 0.0)))
