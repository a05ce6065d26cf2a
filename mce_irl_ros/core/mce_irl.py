"""Maximum Causal Entropy IRL (primer sec. 3) on tabular MDPs.

Linear rewards r_theta = theta^T phi are learned by maximising the likelihood

    L(theta) = theta^T mu_E - E_{s0 ~ D}[V^soft_{theta,0}(s0)]          (eq. 41)

whose gradient is the feature-expectation gap mu_E - mu_{pi_theta} (eq. 34/48).
-L is convex (it is the Lagrange dual of eq. 10-12), so besides the dual
ascent of Algorithm 1 (``method="gradient"`` / ``"adam"``) we offer quasi-Newton
(``"lbfgs"``) and a truncated Newton method with exact Hessian-vector products
(``"newton"``, the default): the Hessian of E[V_0] is the Jacobian of
mu_{pi_theta}, computed by forward-mode differentiation through soft VI and
the occupancy recursion at the cost of one extra backward/forward pass.

Non-linear torch rewards use the same likelihood gradient (eq. 48): the
surrogate loss (D_pi - D_E) . r_theta with D_pi held fixed.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from mce_irl_ros.core.demonstrations import (
    ExpertVisitation,
    as_state_action_features,
    expert_visitation,
    feature_expectations,
)
from mce_irl_ros.core.irl_result import IRLResult, new_history
from mce_irl_ros.core.mce_irl_torch import train_reward_net
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.occupancy import occupancy_measures, policy_transition_matrix
from mce_irl_ros.core.soft_vi import LazyTable, soft_value_iteration

__all__ = ["IRLResult", "mce_irl", "LinearIRLObjective"]

log = logging.getLogger(__name__)

METHODS = ("newton", "lbfgs", "gradient", "adam")


class LinearIRLObjective:
    """Negative log-likelihood -L(theta), its gradient and Hessian-vector products.

    ``planner`` selects the likelihood model: ``"mce"`` (soft VI, eq. 32) or
    ``"me"`` (the trajectory-level ME IRL model of eq. 55/56, see me_irl.py).
    """

    def __init__(self, mdp: TabularMDP, features, expert: ExpertVisitation, *, backup="logsumexp",
                 l2: float = 0.0, initial: np.ndarray | None = None):
        self.mdp = mdp
        self.phi, self.state_only = as_state_action_features(mdp, features)
        self.expert = expert
        self.mu_E = feature_expectations(expert.s, expert.sa, self.phi, self.state_only)
        self.backup = backup
        self.l2 = float(l2)
        self.initial = mdp.initial if initial is None else np.asarray(initial, dtype=mdp.dtype)
        self.passes = 0
        self._cache_theta = None
        self._cache = None

    @property
    def dim(self) -> int:
        return self.phi.shape[-1]

    def reward(self, theta: np.ndarray) -> np.ndarray:
        return self.phi @ theta

    def _solve(self, theta):
        if self._cache_theta is not None and np.array_equal(theta, self._cache_theta):
            return self._cache
        # Free the previous point's V (H, S) and occupancy (H+1, S) before computing the new
        # ones: keeping both doubled the fit's peak memory (4.5 GB at S = 1M, H = 100).
        self._cache_theta = self._cache = None
        r = self.reward(theta)
        res = soft_value_iteration(self.mdp, r, backup=self.backup)
        occ = occupancy_measures(self.mdp, res.policy, initial=self.initial)
        self.passes += 1
        mu = feature_expectations(occ.discounted, occ.discounted_sa, self.phi, self.state_only)
        V0 = res.V[0] if res.V.ndim == 2 else res.V
        ll = float(theta @ self.mu_E - self.initial @ V0)
        self._cache_theta = np.array(theta, copy=True)
        self._cache = (ll, mu, res, occ)
        return self._cache

    def value_and_grad(self, theta):
        """(-L(theta) + l2/2 |theta|^2, gradient = mu_pi - mu_E + l2 theta)."""
        if not np.all(np.isfinite(theta)):
            # A trust-region or line-search trial point overflowed: report an
            # infinitely bad objective so the optimiser backs off.
            return np.inf, np.zeros_like(theta)
        ll, mu, _, _ = self._solve(theta)
        f = -ll + 0.5 * self.l2 * float(theta @ theta)
        g = mu - self.mu_E + self.l2 * theta
        return f, g

    def solution(self, theta):
        return self._solve(theta)

    # ------------------------------------------------------- Hessian-vector
    def _policy_solver(self, theta, pi):
        """Solver for (I - gamma P_pi) x = b and its transpose, factorised once per theta.

        Every Hessian-vector product at the same theta (a Newton step makes several)
        reuses one sparse LU factorisation instead of two fresh solves each.
        """
        cached = getattr(self, "_solver_cache", None)
        if cached is not None and np.array_equal(cached[0], theta):
            return cached[1]
        mdp = self.mdp
        S, gamma = mdp.n_states, mdp.discount
        P_pi = policy_transition_matrix(mdp, pi)
        if sp.issparse(P_pi):
            import scipy.sparse.linalg as spla  # (lazily: importing the core stays light)

            lu = spla.splu((sp.identity(S, format="csc") - gamma * P_pi).tocsc())

            def solve(b, transpose):
                return lu.solve(np.ascontiguousarray(b), trans="T" if transpose else "N")
        else:
            import scipy.linalg as sla
            fac = sla.lu_factor(np.eye(S) - gamma * P_pi)

            def solve(b, transpose):
                return sla.lu_solve(fac, b, trans=1 if transpose else 0)
        self._solver_cache = (np.array(theta, copy=True), solve)
        return solve

    def hessp(self, theta, v):
        """d mu_pi / d theta . v  (+ l2 v): forward-mode through soft VI and occupancy.

        Finite horizon: memory (H, S) + O(S A) (no (H, S, A) array, also with lazy
        tables); cost about two soft VI + occupancy passes per product.
        """
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(v))):
            return np.zeros_like(v)
        _, _, res, occ = self._solve(theta)
        mdp, phi = self.mdp, self.phi
        S, A = mdp.n_states, mdp.n_actions
        gamma = mdp.discount
        dr = phi @ v
        dr = np.broadcast_to(dr[:, None], (S, A)) if self.state_only else dr
        pi = res.policy
        if mdp.horizon is not None:
            # Only dV (H, S) is kept: dQ_t = dr + gamma T dV_{t+1} is recomputed in the
            # forward sweep, and a lazy policy (store="lazy") is evaluated per step, so no
            # (H, S, A) array is built (same arithmetic as storing d advantage).
            H = mdp.horizon
            lazy = isinstance(pi, LazyTable)
            buf = np.empty((S, A), dtype=pi.dtype) if lazy else None

            def pi_at(t):
                return pi.at(t, out=buf) if lazy else pi[t]

            def dQ_at(t):
                return dr if t == H - 1 else dr + gamma * mdp.expect_next(dVs[t + 1])

            dVs = np.empty((H, S))
            for t in range(H - 1, -1, -1):
                dVs[t] = np.einsum("sa,sa->s", pi_at(t), dQ_at(t))
            dd = np.zeros(S)
            dx_disc = np.zeros((S, A))
            g = 1.0
            for t in range(H):
                pt = pi_at(t)
                dpi = pt * (dQ_at(t) - dVs[t][:, None])
                dx = dd[:, None] * pt + occ.per_time[t][:, None] * dpi
                dx_disc += g * dx
                dd = mdp.push_forward(dx)
                g *= gamma
        else:
            solve = self._policy_solver(theta, pi)
            r_pi = np.einsum("sa,sa->s", pi, dr)
            dV = solve(r_pi, False)                          # (I - gamma P_pi) dV = r_pi
            dQ = dr + gamma * mdp.expect_next(dV)
            dpi = pi * (dQ - dV[:, None])
            D = occ.discounted
            rhs = gamma * mdp.push_forward(D[:, None] * dpi)
            dD = solve(rhs, True)                            # (I - gamma P_pi)^T dD = rhs
            dx_disc = dD[:, None] * pi + D[:, None] * dpi
        self.passes += 1
        hv = (dx_disc.sum(axis=1) @ phi) if self.state_only else np.tensordot(dx_disc, phi, axes=([0, 1], [0, 1]))
        return hv + self.l2 * v


def _record(hist, objective, theta, t0, verbose, it):
    ll, mu, _, _ = objective.solution(theta)
    gap = float(np.max(np.abs(objective.mu_E - mu)))
    f, g = objective.value_and_grad(theta)
    hist["log_likelihood"].append(ll)
    hist["feature_gap"].append(gap)
    hist["grad_norm"].append(float(np.linalg.norm(g)))
    hist["planning_passes"].append(objective.passes)
    if verbose:
        log.info("iter %3d  log-lik %.10g  feature gap %.3e  passes %d  %.2fs",
                 it, ll, gap, objective.passes, time.perf_counter() - t0)
    # Stationarity of the (regularised) objective; equals the feature gap when l2 == 0.
    return float(np.max(np.abs(g)))


def optimise_linear(objective: LinearIRLObjective, *, method="newton", theta0=None, lr=0.1,
                    max_iter=200, gap_tol=1e-6, verbose=False, callback=None):
    """Maximise the likelihood over theta; returns (theta, history, converged, iterations, message)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    d = objective.dim
    theta = np.zeros(d) if theta0 is None else np.array(theta0, dtype=float)
    if theta.shape != (d,):
        raise ValueError(f"theta0 has shape {theta.shape}, expected ({d},)")
    hist = new_history()
    t0 = time.perf_counter()
    state = {"it": 0, "done": False}

    def cb(xk, *args):
        state["it"] += 1
        gap = _record(hist, objective, xk, t0, verbose, state["it"])
        if callback is not None:
            callback(state["it"], xk, hist)
        if gap <= gap_tol:
            state["done"] = True
            raise StopIteration

    gap0 = _record(hist, objective, theta, t0, verbose, 0)
    if gap0 <= gap_tol:
        return theta, hist, True, 0, "initial theta already matches the expert's features"

    if method in ("newton", "lbfgs"):
        import scipy.optimize as so  # (lazily: importing the core stays light)

        best = {"x": theta}

        def cb_wrap(intermediate_result):
            best["x"] = np.array(intermediate_result.x, copy=True)
            cb(best["x"])

        if method == "newton":
            opts = dict(maxiter=max_iter, gtol=gap_tol * 1e-3)
            res = so.minimize(objective.value_and_grad, theta, jac=True, hessp=objective.hessp,
                              method="trust-krylov" if d > 1 else "trust-ncg",
                              callback=cb_wrap, options=opts)
        else:
            res = so.minimize(objective.value_and_grad, theta, jac=True, method="L-BFGS-B",
                              callback=cb_wrap,
                              options=dict(maxiter=max_iter, gtol=gap_tol * 1e-3, ftol=0.0, maxcor=20))
        theta = np.array(res.x if not state["done"] else best["x"], copy=True)
        msg = "feature gap below tolerance" if state["done"] else str(res.message)
        if method == "newton" and not state["done"] and state["it"] < max_iter:
            # Near the optimum the trust-region model can stall on round-off in
            # f (the likelihood is flat along unidentifiable directions);
            # L-BFGS only needs gradients, so finish with it from here.
            msg = f"Newton stopped ({res.message}); continued with L-BFGS"
            res = so.minimize(objective.value_and_grad, theta, jac=True, method="L-BFGS-B",
                              callback=cb_wrap,
                              options=dict(maxiter=max_iter - state["it"], gtol=gap_tol * 1e-3,
                                           ftol=0.0, maxcor=20))
            theta = np.array(res.x if not state["done"] else best["x"], copy=True)
            if state["done"]:
                msg += ": feature gap below tolerance"
        if not state["done"] and (len(hist["feature_gap"]) == 0 or hist["feature_gap"][-1] > gap_tol):
            # record the final point if the optimiser stopped for its own reason
            gap = _record(hist, objective, theta, t0, verbose, state["it"] + 1)
            state["done"] = gap <= gap_tol
        return theta, hist, state["done"], state["it"], msg

    # Dual ascent (Algorithm 1): theta <- theta + lr * (mu_E - mu_pi), plain or Adam.
    m = np.zeros(d)
    v = np.zeros(d)
    b1, b2, eps = 0.9, 0.999, 1e-8
    for k in range(1, max_iter + 1):
        _, g = objective.value_and_grad(theta)
        if method == "gradient":
            theta = theta - lr * g
        else:
            m = b1 * m + (1 - b1) * g
            v = b2 * v + (1 - b2) * g * g
            theta = theta - lr * (m / (1 - b1 ** k)) / (np.sqrt(v / (1 - b2 ** k)) + eps)
        try:
            cb(theta)
        except StopIteration:
            return theta, hist, True, k, "feature gap below tolerance"
    return theta, hist, False, max_iter, f"stopped after max_iter={max_iter} iterations"


def mce_irl(
    mdp: TabularMDP,
    features,
    demonstrations,
    *,
    method: str = "newton",
    reward_net=None,
    theta0: np.ndarray | None = None,
    lr: float | None = None,
    max_iter: int | None = None,
    gap_tol: float = 1e-6,
    l2: float = 0.0,
    backup: str = "logsumexp",
    verbose: bool = False,
    callback: Callable | None = None,
    seed: int = 0,
) -> IRLResult:
    """Learn a reward from demonstrations by MCE IRL.

    Parameters
    ----------
    features: (S, d) state features, (S, A, d) state-action features or
        (S, A, S, d) transition features (dense MDPs), or — with ``reward_net`` —
        the tensor of inputs fed to the network.
    demonstrations: trajectories (``.states`` (n, H+1) and ``.actions`` (n, H)
        integer arrays, or a list of (states, actions)), an :class:`Occupancy`,
        or a discounted visitation array (S,) / (S, A).
    method: linear rewards only — ``"newton"`` (trust-region Newton with exact
        Hessian-vector products), ``"lbfgs"``, ``"gradient"`` (Algorithm 1) or
        ``"adam"``.  Every method works without (H, S, A) arrays when soft VI keeps lazy
        tables (large S, see :func:`~mce_irl_ros.core.soft_vi.soft_value_iteration`);
        there a Newton iteration costs several Hessian-vector products of about two
        passes each, while ``"lbfgs"`` needs one pass per evaluation (gradient only), the
        cheaper choice at large S (docs/benchmarks.md, "Core at scale", table 4).
    reward_net: a ``torch.nn.Module`` mapping ``features`` to rewards (S,) or
        (S, A); trained with Adam on the likelihood gradient of eq. 48.
    gap_tol: stop when the sup-norm feature gap |mu_E - mu_pi| <= gap_tol
        (with ``l2 > 0``: when the regularised gradient |mu_pi - mu_E + l2 theta|
        is, since the MAP estimate does not match features exactly).
    l2: Gaussian prior / ridge penalty ``l2/2 |theta|^2`` (MAP estimate).  Useful
        with few sampled trajectories, where the MLE overfits rare states.
    """
    t0 = time.perf_counter()
    expert = expert_visitation(mdp, demonstrations)
    if reward_net is not None:
        return train_reward_net(mdp, features, expert, reward_net, lr=lr or 1e-2,
                                max_iter=max_iter or 500, gap_tol=gap_tol, backup=backup,
                                verbose=verbose, callback=callback, seed=seed, t0=t0)
    objective = LinearIRLObjective(mdp, features, expert, backup=backup, l2=l2)
    if max_iter is None:
        max_iter = 100 if method in ("newton", "lbfgs") else 2000
    if lr is None:
        lr = 0.05 if method == "adam" else 1.0
    theta, hist, converged, iters, msg = optimise_linear(
        objective, method=method, theta0=theta0, lr=lr, max_iter=max_iter, gap_tol=gap_tol,
        verbose=verbose, callback=callback)
    _, _, res, occ = objective.solution(theta)
    return IRLResult(reward=objective.reward(theta), policy=res.policy, theta=theta, history=hist,
                     converged=converged, iterations=iters, message=msg, soft_vi=res, occupancy=occ,
                     wall_time=time.perf_counter() - t0)
