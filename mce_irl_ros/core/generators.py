"""Generators (policies that sample episodes) for the dynamics-free algorithms.

The algorithms of :mod:`~mce_irl_ros.core.adversarial` (AIRL, GCL, GAN-GCL) see a
generator only through the :class:`Generator` interface:

``sample(n_episodes) -> Rollouts``
    ``n`` episodes of the generator's fixed length ``L`` (primer §2.1), with
    ``log_probs`` = ``log pi(a_t | s_t)`` of the policy that acted.
``log_prob(rollouts) -> Tensor (N, L)``
    ``log pi(a_t | s_t)`` of the *current* policy for any rollouts (e.g. the
    demonstrations, which AIRL's and GAN-GCL's discriminators need).
``improve(reward: GeneratorReward) -> dict``
    One improvement step of the policy on the per-step reward
    ``reward.fn(s, a, s', done) - reward.log_pi_coef * log pi(a | s)``,
    i.e. on ``E[sum_t gamma^t (fn + log_pi_coef * H(pi(.|s_t)))]`` (eq. 59, 85, 88);
    returns scalar statistics for the history.
``discount``, ``length``
    ``gamma`` of the returns and the episode length ``L``.

Tensors are torch: integer ids for tabular states / discrete actions, floats
otherwise; ``(N, L, ...)`` for rollouts.  A stable-baselines3 generator (SAC /
PPO on a gymnasium env wrapped in a time limit) fits the same interface: sample
with the current policy, ``log_prob`` through ``policy.evaluate_actions`` /
``actor.action_log_prob``, and ``improve`` = some RL steps on the reward
``fn(s, a, s', done) - log_pi_coef * log_probs`` computed on its rollouts (the
``log_probs`` recorded when acting, as imitation does), plus the learner's own
entropy bonus, if any.

:class:`TabularSoftGenerator` is the exact generator for known tabular dynamics:
``improve`` is soft value iteration on the given reward (the exact optimum of
the entropy-regularised objective), optionally a partial step; sampling uses
:func:`~mce_irl_ros.core.trajectories.sample_trajectories`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp
import torch

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.metrics import hard_value_iteration
from mce_irl_ros.core.soft_vi import soft_value_iteration
from mce_irl_ros.core.trajectories import Trajectories, sample_trajectories

__all__ = [
    "Rollouts", "Transitions", "GeneratorReward", "Generator", "TabularSoftGenerator",
    "TabularBCPolicy", "rollouts_from_trajectories",
]

#: log-probabilities are floored here (instead of -inf for actions a policy never takes).
LOG_PROB_FLOOR = float(np.log(1e-300))


# ----------------------------------------------------------------- data
@dataclass
class Transitions:
    """Flat ``(B, ...)`` transitions (see :meth:`Rollouts.transitions`).

    ``weights`` (optional, ``(B,)``): each row stands for that many samples
    (see :meth:`unique`); ``None`` means one each.
    """

    obs: torch.Tensor
    acts: torch.Tensor
    next_obs: torch.Tensor
    dones: torch.Tensor
    log_probs: torch.Tensor | None
    timesteps: torch.Tensor
    weights: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.acts.shape[0])

    def __getitem__(self, idx) -> Transitions:
        pick = lambda x: None if x is None else x[idx]  # noqa: E731
        return Transitions(self.obs[idx], self.acts[idx], self.next_obs[idx], self.dones[idx],
                           pick(self.log_probs), self.timesteps[idx], pick(self.weights))

    @property
    def is_discrete(self) -> bool:
        """Integer observations and actions (tabular ids): :meth:`unique` pays off."""
        return not (self.obs.dtype.is_floating_point or self.acts.dtype.is_floating_point)

    def unique(self) -> Transitions:
        """Identical rows ``(s, a, s', done, log pi)`` merged into one with summed ``weights``.

        Any per-row mean (a loss) is unchanged when taken as the weighted mean; for
        tabular data this turns ``N * L`` samples into at most ``S * A * S`` rows.
        ``timesteps`` of a merged row are those of its first occurrence.
        """
        B = len(self)
        cols = [self.obs.reshape(B, -1), self.acts.reshape(B, -1), self.next_obs.reshape(B, -1),
                self.dones.reshape(B, -1)]
        if self.log_probs is not None:
            cols.append(self.log_probs.reshape(B, -1))
        keys = torch.cat([c.to(torch.float64) for c in cols], dim=1).numpy()
        order = np.lexsort(keys.T[::-1])             # rows sorted, ties in original order
        sk = keys[order]
        start = np.ones(B, dtype=bool)
        start[1:] = (sk[1:] != sk[:-1]).any(axis=1)
        group = np.cumsum(start) - 1
        w = np.ones(B) if self.weights is None else self.weights.detach().numpy().astype(np.float64)
        counts = np.bincount(group, weights=w[order])
        out = self[torch.as_tensor(order[start])]
        out.weights = torch.as_tensor(counts, dtype=torch.float64)
        return out


@dataclass
class Rollouts:
    """``N`` episodes of fixed length ``L``: every field has leading dims ``(N, L)``.

    ``dones[i, t]``: ``next_obs[i, t]`` is terminal (absorbing, value 0).  Fixed-length
    episodes are truncated, not terminated, so this is all ``False`` for them.
    ``log_probs``: ``log pi(a_t | s_t)`` of the acting policy (``None`` when unknown,
    e.g. demonstrations).  ``states``: optional ``(N, L+1)`` integer state ids kept
    by tabular generators (so tabular policies can be evaluated on any rollouts,
    whatever the observation encoding).
    """

    obs: torch.Tensor
    acts: torch.Tensor
    next_obs: torch.Tensor
    dones: torch.Tensor
    log_probs: torch.Tensor | None = None
    states: torch.Tensor | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        N, L = self.acts.shape[:2]
        for name in ("obs", "next_obs", "dones") + (("log_probs",) if self.log_probs is not None else ()):
            x = getattr(self, name)
            if tuple(x.shape[:2]) != (N, L):
                raise ValueError(f"Rollouts.{name} has leading shape {tuple(x.shape[:2])}, expected ({N}, {L})")
        if self.states is not None and tuple(self.states.shape) != (N, L + 1):
            raise ValueError(f"Rollouts.states has shape {tuple(self.states.shape)}, expected ({N}, {L + 1})")

    @property
    def n_episodes(self) -> int:
        return int(self.acts.shape[0])

    @property
    def length(self) -> int:
        return int(self.acts.shape[1])

    def __len__(self) -> int:
        return self.n_episodes

    def __getitem__(self, idx) -> Rollouts:
        """Episodes ``idx`` (int array, slice or tensor)."""
        if isinstance(idx, int):
            idx = [idx]
        pick = lambda x: None if x is None else x[idx]  # noqa: E731
        return Rollouts(self.obs[idx], self.acts[idx], self.next_obs[idx], self.dones[idx],
                        pick(self.log_probs), pick(self.states), dict(self.info))

    def timesteps(self) -> torch.Tensor:
        """``(N, L)`` time index ``t`` of every step."""
        return torch.arange(self.length).expand(self.n_episodes, self.length)

    def transitions(self) -> Transitions:
        """All ``N * L`` steps, flattened episode-major."""
        flat = lambda x: None if x is None else x.reshape((-1,) + tuple(x.shape[2:]))  # noqa: E731
        return Transitions(flat(self.obs), flat(self.acts), flat(self.next_obs), flat(self.dones),
                           flat(self.log_probs), flat(self.timesteps()))

    def discounted_sum(self, per_step: torch.Tensor, discount: float) -> torch.Tensor:
        """``sum_t gamma^t x[:, t]`` for ``x`` of shape ``(N, L)`` (differentiable)."""
        w = torch.as_tensor(discount, dtype=per_step.dtype) ** torch.arange(self.length, dtype=per_step.dtype)
        return (per_step * w).sum(dim=1)

    def evaluate(self, fn: Callable) -> torch.Tensor:
        """``fn(obs, acts, next_obs, dones)`` on every step, reshaped to ``(N, L)``."""
        t = self.transitions()
        return fn(t.obs, t.acts, t.next_obs, t.dones).reshape(self.n_episodes, self.length)


@dataclass
class GeneratorReward:
    """The per-step reward a generator is improved on.

        r_hat(s, a, s') = fn(s, a, s', done) - log_pi_coef * log pi(a | s)

    ``fn`` is the policy-independent part (AIRL's ``f``, GCL's ``r_theta``); it is
    called under ``torch.no_grad()``.  ``log_pi_coef = 1`` gives the entropy-
    regularised return of eq. 59 / 88; ``0`` leaves any entropy bonus to the
    generator's own learner.
    """

    fn: Callable[..., torch.Tensor]
    log_pi_coef: float = 1.0

    def __call__(self, obs, acts, next_obs, dones) -> torch.Tensor:
        with torch.no_grad():
            return self.fn(obs, acts, next_obs, dones)

    def on_rollouts(self, rollouts: Rollouts) -> torch.Tensor:
        """``r_hat`` on every step of ``rollouts`` (needs their ``log_probs``), ``(N, L)``."""
        r = rollouts.evaluate(self)
        if self.log_pi_coef:
            if rollouts.log_probs is None:
                raise ValueError("these rollouts carry no log_probs")
            r = r - self.log_pi_coef * rollouts.log_probs.to(r.dtype)
        return r


@runtime_checkable
class Generator(Protocol):
    """What the adversarial algorithms need from a policy (see the module docstring)."""

    discount: float
    length: int

    def sample(self, n_episodes: int) -> Rollouts: ...

    def log_prob(self, rollouts: Rollouts) -> torch.Tensor: ...

    def improve(self, reward: GeneratorReward) -> dict[str, float]: ...


# ----------------------------------------------------------------- tabular helpers
def _encode(states: np.ndarray, features: torch.Tensor | None) -> torch.Tensor:
    idx = torch.as_tensor(np.asarray(states), dtype=torch.long)
    return idx if features is None else features[idx]


def rollouts_from_trajectories(trajs: Trajectories, features: np.ndarray | None = None,
                               log_probs: np.ndarray | None = None) -> Rollouts:
    """:class:`Rollouts` from sampled tabular :class:`~mce_irl_ros.core.trajectories.Trajectories`.

    Observations are the integer state ids, or ``features[s]`` (float64) when a
    ``(S, d)`` feature matrix is given; ``dones`` are all ``False`` (fixed length).
    """
    feats = None if features is None else torch.as_tensor(np.asarray(features), dtype=torch.float64)
    S = trajs.states
    N, L = trajs.actions.shape
    return Rollouts(
        obs=_encode(S[:, :L], feats), acts=torch.as_tensor(trajs.actions, dtype=torch.long),
        next_obs=_encode(S[:, 1:], feats), dones=torch.zeros((N, L), dtype=torch.bool),
        log_probs=None if log_probs is None else torch.as_tensor(log_probs, dtype=torch.float64),
        states=torch.as_tensor(S, dtype=torch.long))


def _require_states(rollouts: Rollouts) -> np.ndarray:
    if rollouts.states is None:
        raise ValueError("a tabular policy needs rollouts with integer state ids (Rollouts.states)")
    return rollouts.states.numpy()


class TabularBCPolicy:
    """Stationary behavioural cloning ``pi(a|s) = (n(s,a) + alpha) / (n(s) + A alpha)``.

    GCL's demonstrator density ``p~`` (eq. 60); ``alpha`` (Laplace smoothing) keeps
    every action's probability positive.
    """

    def __init__(self, n_states: int, n_actions: int, smoothing: float = 1.0):
        if smoothing <= 0:
            raise ValueError("smoothing must be positive (the mixture density needs pi(a|s) > 0)")
        self.n_states, self.n_actions, self.smoothing = int(n_states), int(n_actions), float(smoothing)
        self.policy = np.full((self.n_states, self.n_actions), 1.0 / self.n_actions)

    def fit(self, demonstrations: Rollouts) -> TabularBCPolicy:
        s = _require_states(demonstrations)[:, :-1].reshape(-1)
        a = demonstrations.acts.numpy().reshape(-1)
        counts = np.bincount(s * self.n_actions + a, minlength=self.n_states * self.n_actions)
        counts = counts.reshape(self.n_states, self.n_actions) + self.smoothing
        self.policy = counts / counts.sum(axis=1, keepdims=True)
        return self

    def log_prob(self, rollouts: Rollouts) -> torch.Tensor:
        s = _require_states(rollouts)[:, :-1]
        return torch.as_tensor(np.log(self.policy[s, rollouts.acts.numpy()]), dtype=torch.float64)


class TabularSoftGenerator:
    """Exact generator on a known tabular MDP (checks of the algorithms; primer §4).

    ``improve(reward)`` tabulates ``E_{s'}[reward.fn(s, a, s')]`` on the MDP and
    solves the regularised objective exactly: with temperature
    ``tau = reward.log_pi_coef + entropy_coef`` the optimum of
    ``E[sum_t gamma^t (fn - tau log pi)]`` is soft value iteration on ``fn / tau``
    (``tau = 1``: soft VI on ``fn``, the optimum of eq. 59 / 85 / 88); ``tau = 0``
    is an unregularised learner (hard value iteration, ties split uniformly).
    ``step_size`` in ``(0, 1]`` mixes the new policy into the old one
    (``pi <- (1 - eta) pi + eta pi*``, a partial step; ``1`` = exact).

    Infinite-horizon MDPs (``gamma < 1``) give stationary policies; sampled episodes
    are truncated at ``episode_length`` (required).  Finite-horizon MDPs give
    time-indexed ``(H, S, A)`` policies and episodes of length ``H`` (default).

    Parameters
    ----------
    features: optional ``(S, d)`` observation features; observations are integer
        state ids by default (for the tabular reward nets).
    entropy_coef: the generator's own entropy bonus (like an RL learner's
        ``ent_coef``), added to ``reward.log_pi_coef``.
    policy: initial policy (default uniform).
    seed: seed or Generator for sampling.
    """

    def __init__(self, mdp: TabularMDP, *, episode_length: int | None = None,
                 features: np.ndarray | None = None, entropy_coef: float = 0.0,
                 step_size: float = 1.0, policy: np.ndarray | None = None, seed=None):
        self.mdp = mdp
        S, A = mdp.n_states, mdp.n_actions
        if mdp.horizon is None:
            if episode_length is None:
                raise ValueError("an infinite-horizon MDP needs an explicit episode_length")
            self.length = int(episode_length)
        else:
            self.length = mdp.horizon if episode_length is None else int(episode_length)
            if self.length > mdp.horizon:
                raise ValueError(f"episode_length {self.length} exceeds the horizon {mdp.horizon}")
        if self.length < 1:
            raise ValueError("episode_length must be >= 1")
        if not 0.0 < step_size <= 1.0:
            raise ValueError(f"step_size must be in (0, 1], got {step_size}")
        if entropy_coef < 0:
            raise ValueError("entropy_coef must be non-negative")
        self.discount = mdp.discount
        self.entropy_coef = float(entropy_coef)
        self.step_size = float(step_size)
        self.features = None if features is None else torch.as_tensor(np.asarray(features), dtype=torch.float64)
        if self.features is not None and self.features.shape[0] != S:
            raise ValueError(f"features have {self.features.shape[0]} rows, MDP has {S} states")
        shape = (S, A) if mdp.horizon is None else (mdp.horizon, S, A)
        self.policy = np.full(shape, 1.0 / A) if policy is None else np.array(policy, dtype=np.float64)
        if self.policy.shape == (S, A) and mdp.horizon is not None:
            self.policy = np.broadcast_to(self.policy, shape).copy()
        if self.policy.shape != shape:
            raise ValueError(f"policy has shape {self.policy.shape}, expected {shape}")
        self.rng = np.random.default_rng(seed)
        P = sp.csr_matrix(mdp.transition_matrix)
        P.eliminate_zeros()
        rows = np.repeat(np.arange(S * A), np.diff(P.indptr))
        self._support = (rows, P.indices.astype(np.int64), P.data.copy())

    # -------------------------------------------------------------- encoding
    @property
    def n_states(self) -> int:
        return self.mdp.n_states

    @property
    def n_actions(self) -> int:
        return self.mdp.n_actions

    def encode(self, states) -> torch.Tensor:
        """Observation tensor of integer state ids (ids, or their feature rows)."""
        return _encode(states, self.features)

    def _log_policy(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.maximum(np.log(self.policy), LOG_PROB_FLOOR)

    def _time_policy(self) -> np.ndarray:
        """``(L, S, A)`` view: the stationary policy repeated, or the first L steps."""
        if self.policy.ndim == 2:
            return np.broadcast_to(self.policy, (self.length,) + self.policy.shape)
        return self.policy[:self.length]

    # -------------------------------------------------------------- interface
    def sample(self, n_episodes: int) -> Rollouts:
        trajs = sample_trajectories(self.mdp, self.policy, int(n_episodes), self.rng, length=self.length)
        return self.demonstrations(trajs, with_log_probs=True)

    def demonstrations(self, trajs: Trajectories, *, with_log_probs: bool = False) -> Rollouts:
        """Rollouts of sampled trajectories in this generator's observation encoding."""
        out = rollouts_from_trajectories(trajs, None if self.features is None else self.features.numpy())
        if with_log_probs:
            out.log_probs = self.log_prob(out)
        return out

    def log_prob(self, rollouts: Rollouts) -> torch.Tensor:
        s = _require_states(rollouts)[:, :-1]
        a = rollouts.acts.numpy()
        if s.shape[1] > self.length:
            raise ValueError(f"rollouts are longer ({s.shape[1]}) than the generator's episodes ({self.length})")
        lp = self._log_policy()
        if lp.ndim == 2:
            out = lp[s, a]
        else:
            out = lp[np.arange(s.shape[1])[None, :], s, a]
        return torch.as_tensor(out, dtype=torch.float64)

    def improve(self, reward: GeneratorReward) -> dict[str, float]:
        r = self.expected_reward(reward)
        tau = float(reward.log_pi_coef) + self.entropy_coef
        if tau < 0:
            raise ValueError(f"negative entropy temperature {tau}")
        if tau > 0:
            res = soft_value_iteration(self.mdp, r / tau)
            new, iters = res.policy, res.iterations
        else:
            _, new = hard_value_iteration(self.mdp, r)
            iters = 0
        old = self.policy
        self.policy = new if self.step_size == 1.0 else (1.0 - self.step_size) * old + self.step_size * new
        return {"temperature": tau, "policy_change": float(np.abs(self.policy - old).max()),
                "planning_iterations": float(iters)}

    # -------------------------------------------------------------- tables
    def expected_reward(self, fn: Callable) -> np.ndarray:
        """``E_{s'~T(.|s,a)}[fn(s, a, s', done=False)]``, shape ``(S, A)`` (numpy float64)."""
        rows, cols, p = self._support
        A = self.n_actions
        with torch.no_grad():
            vals = fn(self.encode(rows // A), torch.as_tensor(rows % A, dtype=torch.long), self.encode(cols),
                      torch.zeros(len(rows), dtype=torch.bool))
        vals = vals.detach().cpu().numpy().astype(np.float64).reshape(-1)
        out = np.bincount(rows, weights=p * vals, minlength=self.n_states * A)
        return out.reshape(self.n_states, A)

    def state_values(self, fn: Callable) -> np.ndarray:
        """``fn(obs)`` on every state, shape ``(S,)`` (e.g. a state-only ``g`` or ``h``)."""
        with torch.no_grad():
            return fn(self.encode(np.arange(self.n_states))).detach().cpu().numpy().astype(np.float64)

    def reward_table(self, net) -> np.ndarray:
        """A reward net's ``reward_test`` as a tabular reward: ``(S,)`` if state-only, else ``(S, A)``."""
        if getattr(net, "state_only", False):
            return self.state_values(lambda obs: net.reward_test(obs))
        return self.expected_reward(net.reward_test)
