"""From recorded transitions to a learned tabular reward, and its evaluation (no rclpy).

The learner and executor nodes are thin shells around this module:

1. :func:`build_demonstrations` turns arrays of transitions ``(state, action,
   next_state, episode_id, step)`` -- from bags or a live topic -- into fixed-horizon
   trajectories on the position grid (:class:`~mce_irl_ros.core.trajectories.Trajectories`).
   The state is ``[x, y, ...]`` (only the position is discretised); the action is a
   discrete index ``[a]`` or a continuous command ``[vx, vy]`` in ``[-1, 1]^2``, mapped to
   the nearest of the task's discrete actions (the 9 "king moves", ``discretise_actions``).
2. :func:`make_problem` discretises the task: the grid and ``T(s'|s,a)`` estimated by
   simulating the MJCF model (:func:`~mce_irl_ros.tasks.grid.estimate_transitions`).
3. :func:`learn_reward` runs MCE IRL (``algorithm="mce"``, :func:`~mce_irl_ros.core.mce_irl`)
   or, for comparison, ME IRL (``"me"``, :func:`~mce_irl_ros.core.me_irl.me_irl`) with
   one-hot state (default) or state-action features and returns a :class:`RewardModel`:
   the reward on the grid plus everything needed to use it elsewhere (grid spec, action
   count, discount, horizon, task name, algorithm, id, metadata).
4. Evaluation helpers: :func:`evaluate_model` (EPIC distance to the true grid reward, and
   the return under the true reward of the soft-optimal policy for the learned reward, on
   the estimated MDP, normalised between a uniformly random policy and the expert) and
   :func:`rollout_policy` (run a grid policy on the real physics, e.g. to make synthetic
   demonstrations).

The true reward is only ever used by the evaluation helpers, never for learning.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from mce_irl_ros.core.mce_irl import IRLResult
from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.core.metrics import epic_distance, normalised_return, policy_return
from mce_irl_ros.core.occupancy import occupancy_measures
from mce_irl_ros.core.soft_vi import soft_value_iteration
from mce_irl_ros.core.trajectories import Trajectories, empirical_occupancy
from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.io.reward_model_types import (  # re-exported: the one RewardModel type
    RewardModel,
    new_reward_model_id,
    stamped_reward_model_id,
)
from mce_irl_ros.learning import registry
from mce_irl_ros.tasks import registry as tasks
from mce_irl_ros.tasks.grid import (
    GridDiscretiser,
    TransitionEstimate,
    estimate_transitions,
    true_reward_on_grid,
)
from mce_irl_ros.tasks.point_mass import PointMassRiskyTask, default_task

__all__ = [
    "FEATURES", "TabularConfig", "RewardModel", "Demonstrations", "Problem", "LearnResult",
    "Evaluation", "check_algorithm", "action_indices", "build_demonstrations", "make_problem",
    "problem_for_model", "state_features", "learn_reward", "soft_policy", "evaluate_model",
    "rollout_policy", "new_reward_model_id", "stamped_reward_model_id", "GridPolicy",
]

FEATURES = registry.FEATURES   # the feature maps of the linear reward (one-hot)


def check_algorithm(name: str) -> str:
    """Canonical name of a tabular algorithm of the registry (its name or its label, any
    case; :mod:`mce_irl_ros.learning.registry`); ValueError if unknown."""
    return registry.get(name, registry.TABULAR).name


@dataclass(frozen=True)
class TabularConfig:
    """Settings of a tabular learn (the registry's config of 'mce' / 'me'): the keyword
    arguments of :func:`learn_reward`.  ``method`` None = the algorithm's default optimiser."""

    features: str = "state"
    method: str | None = None
    max_iter: int | None = None
    gap_tol: float = 1e-3
    l2: float = 1e-2
    initial: str = "empirical"

    def __post_init__(self):
        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {self.features!r}")

    def as_kwargs(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ----------------------------------------------------------------------------- demonstrations
#: The task whose grid and discrete actions the tabular path uses (the task registry's default:
#: the point mass; its discretise_actions maps a command to the nearest "king move").
_TASK = tasks.default()


def action_indices(actions, n_actions: int = _TASK.n_actions) -> np.ndarray:
    """Discrete action index per transition, ``-1`` where the action is malformed.

    ``actions`` is ``(N,)`` indices, ``(N, 1)`` indices as floats (the ``action=[float(a)]``
    convention), ``(N, 2)`` continuous commands in ``[-1, 1]^2`` (clipped, then each axis
    rounded to ``{-1, 0, 1}``: the nearest king move), or a ragged sequence of those rows.
    """
    if isinstance(actions, np.ndarray) and actions.dtype != object:
        arr = actions.astype(np.float64)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2:
            raise ValueError(f"actions must be (N,), (N, 1) or (N, 2), got shape {actions.shape}")
        return _indices_fixed(arr, n_actions)
    out = np.full(len(actions), -1, dtype=np.int64)
    for i, a in enumerate(actions):
        try:
            row = np.asarray(a, dtype=np.float64).reshape(1, -1)
        except (TypeError, ValueError):
            continue
        out[i] = _indices_fixed(row, n_actions)[0]
    return out


def _indices_fixed(arr: np.ndarray, n_actions: int) -> np.ndarray:
    n, k = arr.shape
    out = np.full(n, -1, dtype=np.int64)
    finite = np.all(np.isfinite(arr), axis=1)
    if k == 1:
        v = arr[:, 0]
        ok = finite & (v == np.round(np.where(finite, v, 0))) & (v >= 0) & (v < n_actions)
        out[ok] = v[ok].astype(np.int64)
    elif (_TASK.discretise_actions is not None and k == _TASK.action_dim
          and n_actions == _TASK.n_actions):
        idx = np.asarray(_TASK.discretise_actions(np.where(finite[:, None], arr, 0.0)))
        out[finite] = idx[finite]
    return out


@dataclass
class Demonstrations:
    """Fixed-horizon expert trajectories on the grid and what was dropped to get them."""

    trajectories: Trajectories         # states (n, H+1), actions (n, H)
    episode_ids: np.ndarray            # (n,) the episode key of each trajectory
    horizon: int
    n_transitions: int                 # transitions given
    n_malformed: int                   # transitions with bad state / action values
    dropped_episodes: dict[str, int]   # reason -> count
    n_cut_to_horizon: int = 0          # episodes with steps >= H (those steps are ignored)

    @property
    def n(self) -> int:
        return self.trajectories.n

    def summary(self) -> str:
        drop = ", ".join(f"{k}: {v}" for k, v in self.dropped_episodes.items() if v) or "none"
        return (f"{self.n} episodes of {self.horizon} steps from {self.n_transitions} transitions "
                f"({self.n_malformed} malformed; episodes dropped: {drop})")


def complete_episodes(episode_ids: np.ndarray, steps: np.ndarray, good: np.ndarray,
                      horizon: int) -> tuple[list, list, dict, int]:
    """Group transitions into complete fixed-length episodes.

    Returns ``(episodes, ids, dropped, n_cut)``: per usable episode the transition indices of
    steps ``0 .. H-1`` in order (a repeated step keeps its first arrival; steps ``>= H`` are
    cut, counted in ``n_cut``), the episode ids, and the episodes dropped as ``incomplete``
    (a step missing) or ``malformed`` (a transition with ``good`` False)."""
    ep = np.asarray(episode_ids).reshape(-1)
    st = np.asarray(steps).reshape(-1)
    dropped = {"incomplete": 0, "malformed": 0}
    n_cut = 0
    order = np.lexsort((np.arange(ep.shape[0]), st, ep))    # by episode, step, arrival
    bounds = np.flatnonzero(np.diff(ep[order])) + 1
    episodes, ids = [], []
    for idx in np.split(order, bounds):
        steps_e = st[idx]
        first = np.concatenate([[True], np.diff(steps_e) != 0])     # drop repeated steps
        idx, steps_e = idx[first], steps_e[first]
        n_cut += int(steps_e[-1] >= horizon)
        keep = steps_e < horizon
        idx, steps_e = idx[keep], steps_e[keep]
        if steps_e.size != horizon or steps_e[0] != 0:
            dropped["incomplete"] += 1
            continue
        if not np.all(good[idx]):
            dropped["malformed"] += 1
            continue
        episodes.append(idx)
        ids.append(ep[idx[0]])
    return episodes, ids, dropped, n_cut


def build_demonstrations(states, actions, next_states, episode_ids, steps,
                         discretiser: GridDiscretiser, horizon: int,
                         n_actions: int = _TASK.n_actions) -> Demonstrations:
    """Group transitions by episode and discretise them into ``(n, H+1)`` / ``(n, H)`` trajectories.

    An episode is used when it has every step ``0 .. H-1`` with well-formed values; steps
    beyond ``H`` are ignored (counted in ``n_cut_to_horizon``), a repeated step keeps its
    first occurrence. State ``t`` is the cell of ``state[t]``, the final state the cell of
    ``next_state[H-1]``. ``episode_ids`` may be any integers (e.g. a key that combines the
    bag, the topic and the episode id). Raises ValueError if no episode is usable.
    """
    horizon = int(horizon)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    S = np.asarray(states, dtype=np.float64)
    NS = np.asarray(next_states, dtype=np.float64)
    ep = np.asarray(episode_ids).reshape(-1)
    st = np.asarray(steps).reshape(-1)
    N = ep.shape[0]
    if N == 0:
        raise ValueError("no transitions to learn from")
    if S.ndim != 2 or NS.shape != S.shape or S.shape[0] != N or st.shape[0] != N or S.shape[1] < 2:
        raise ValueError(f"states {S.shape} and next_states {NS.shape} must be (N, d>=2) with "
                         f"N = {N} episode ids and steps ({st.shape[0]})")
    a = action_indices(actions, n_actions)
    if a.shape[0] != N:
        raise ValueError(f"got {a.shape[0]} actions for {N} transitions")
    good = (a >= 0) & np.all(np.isfinite(S[:, :2]), axis=1) & np.all(np.isfinite(NS[:, :2]), axis=1)
    cells = np.where(good, discretiser.index(np.where(good[:, None], S[:, :2], 0.0)), -1)
    next_cells = np.where(good, discretiser.index(np.where(good[:, None], NS[:, :2], 0.0)), -1)

    episodes, ids, dropped, n_cut = complete_episodes(ep, st, good, horizon)
    traj_s = [np.concatenate([cells[idx], next_cells[idx[-1:]]]) for idx in episodes]
    traj_a = [a[idx] for idx in episodes]
    if not traj_s:
        lengths = np.unique(np.bincount(np.unique(ep, return_inverse=True)[1]))
        raise ValueError(f"no complete episode of {horizon} steps among {N} transitions in "
                         f"{len(np.unique(ep))} episodes (episode lengths seen: {lengths.tolist()[:10]}; "
                         f"dropped: {dropped}); set the horizon to the recorded episode length")
    return Demonstrations(Trajectories(np.stack(traj_s), np.stack(traj_a)), np.asarray(ids), horizon,
                          N, int((~good).sum()), dropped, n_cut)


# ----------------------------------------------------------------------------- the tabular problem
@dataclass
class Problem:
    """The task discretised: grid, estimated tabular MDP and its side information."""

    task: PointMassRiskyTask
    discretiser: GridDiscretiser
    mdp: TabularMDP
    estimate: TransitionEstimate
    samples_per_pair: int
    transition_seed: int | None        # seed of the T(s'|s,a) estimate

    @property
    def seed(self) -> int | None:
        """The old name of :attr:`transition_seed`."""
        return self.transition_seed

    @property
    def valid_states(self) -> np.ndarray:
        """(S,) cells the mass can be in (not inside walls)."""
        return ~self.estimate.blocked_cells

    def fits(self, model: RewardModel) -> bool:
        """Whether ``model`` lives on this problem's grid and action set."""
        d = self.discretiser
        return (tuple(model.grid_bins) == tuple(d.bins) and np.allclose(model.grid_low, d.low)
                and np.allclose(model.grid_high, d.high) and model.num_actions == self.mdp.n_actions)


def make_problem(task: PointMassRiskyTask | None = None, *, bins: Sequence[int] = _TASK.grid.bins,
                 low: Sequence[float] | None = None, high: Sequence[float] | None = None,
                 samples_per_pair: int = 32, seed: int | None = 0,
                 horizon: int | None = None, discount: float = 1.0) -> Problem:
    """Grid ``bins`` over ``[low, high]`` (default: the task's arena) and ``T`` estimated by
    simulating ``samples_per_pair`` control steps per cell and action."""
    task = default_task() if task is None else task
    low = task.arena.low if low is None else low
    high = task.arena.high if high is None else high
    disc = GridDiscretiser(low, high, tuple(int(b) for b in np.broadcast_to(np.asarray(bins), (2,))))
    mdp, info = estimate_transitions(task, disc, samples_per_pair=int(samples_per_pair), seed=seed,
                                     horizon=horizon, discount=discount, return_info=True)
    return Problem(task, disc, mdp, info, int(samples_per_pair), seed)


def problem_for_model(model: RewardModel, task: PointMassRiskyTask | None = None, *,
                      samples_per_pair: int = 32, seed: int | None = 0) -> Problem:
    """The problem a reward model lives on (its grid, horizon and discount) for ``task``."""
    task = default_task() if task is None else task
    if model.task and model.task != task.name:
        raise ValueError(f"reward model is for task {model.task!r}, not {task.name!r}")
    if model.num_actions != task.n_actions:
        raise ValueError(f"reward model has {model.num_actions} actions; task {task.name!r} has "
                         f"{task.n_actions}")
    if len(model.grid_bins) != 2:
        raise ValueError(f"reward model grid must be 2-D (x, y), got bins {list(model.grid_bins)}")
    return make_problem(task, bins=model.grid_bins, low=model.grid_low, high=model.grid_high,
                        samples_per_pair=samples_per_pair, seed=seed,
                        horizon=model.horizon or None, discount=model.discount)


def state_features(n_states: int, n_actions: int, kind: str = "state") -> np.ndarray:
    """One-hot features: ``(S, S)`` for r(s) (``"state"``) or ``(S, A, S*A)`` for r(s, a)."""
    if kind == "state":
        return np.eye(n_states)
    if kind == "state_action":
        return np.eye(n_states * n_actions).reshape(n_states, n_actions, n_states * n_actions)
    raise ValueError(f"features must be one of {FEATURES}, got {kind!r}")


@dataclass
class LearnResult:
    model: RewardModel
    irl: IRLResult
    seconds: float
    expert_visitation: np.ndarray | None = None   # (S,) discounted state visitation of the demos


def learn_reward(problem: Problem, demos: Demonstrations, *, algorithm: str = "mce",
                 features: str = "state", method: str | None = None,
                 max_iter: int | None = None, gap_tol: float = 1e-3, l2: float = 1e-2,
                 initial: str = "empirical",
                 callback: Callable[[int, np.ndarray, dict], None] | None = None,
                 metadata: dict | None = None) -> LearnResult:
    """Learn a reward from ``demos`` on ``problem`` and wrap it as a :class:`RewardModel`.

    ``algorithm``: ``"mce"`` (default method Newton) or ``"me"`` (L-BFGS; the naive
    eq. 56 model on stochastic dynamics). ``initial``: ``"empirical"`` uses the start-cell
    distribution of the demonstrations (what the expert statistics are conditioned on),
    ``"task"`` the task's. ``callback(iteration, theta, history)`` is called after every
    outer iteration (history has ``feature_gap``, ``log_likelihood``, ...). ``l2`` is the
    ridge penalty of the MAP estimate (see :func:`~mce_irl_ros.core.mce_irl`): with one-hot
    features and tens of demonstrations the unpenalised MLE sends the reward of rarely
    visited cells to large magnitudes (EPIC on the expert's cells 0.66 vs 0.12 with
    ``l2=1e-2``, 50 demonstrations, equal returns) and needs ~10x more iterations.
    """
    algo = registry.get(algorithm, registry.TABULAR)
    method = method or algo.default_method
    mdp = problem.mdp
    if mdp.horizon != demos.horizon:
        mdp = mdp.with_(horizon=demos.horizon)
    if initial == "empirical":
        d0 = np.bincount(demos.trajectories.states[:, 0], minlength=mdp.n_states).astype(float)
        mdp = mdp.with_(initial=d0 / d0.sum())
    elif initial != "task":
        raise ValueError(f"initial must be 'empirical' or 'task', got {initial!r}")
    phi = state_features(mdp.n_states, mdp.n_actions, features)
    t0 = time.perf_counter()
    res = algo.trainer(mdp, phi, demos.trajectories, method=method, max_iter=max_iter,
                       gap_tol=gap_tol, l2=l2, callback=callback)
    seconds = time.perf_counter() - t0
    reward = res.reward
    meta = {
        "features": features, "method": method,
        "gap_tol": gap_tol, "l2": l2, "max_iter": max_iter, "initial": initial,
        "converged": bool(res.converged), "iterations": int(res.iterations), "message": res.message,
        "feature_gap": float(res.feature_gap), "learn_seconds": round(seconds, 4),
        "n_demonstrations": demos.n, "n_transitions": demos.n_transitions,
        "n_malformed": demos.n_malformed, "dropped_episodes": dict(demos.dropped_episodes),
        "samples_per_pair": problem.samples_per_pair, "transition_seed": problem.transition_seed,
        "task_episode_length": problem.task.episode_length,
        "history": {k: [float(x) for x in v] for k, v in res.history.items()
                    if k in ("feature_gap", "log_likelihood")},
    }
    meta.update(metadata or {})
    model = RewardModel(
        reward=reward, grid_low=problem.discretiser.low, grid_high=problem.discretiser.high,
        grid_bins=problem.discretiser.bins, num_actions=mdp.n_actions, discount=mdp.discount,
        horizon=mdp.horizon or 0, task=problem.task.name, algorithm=algo.label,
        metadata=json.loads(json_dumps(meta, lenient=True)))
    return LearnResult(model, res, seconds,
                       expert_visitation=empirical_occupancy(demos.trajectories, mdp).discounted)


# ----------------------------------------------------------------------------- evaluation / planning
def _check_model_on(model: RewardModel, problem: Problem) -> None:
    if not problem.fits(model):
        raise ValueError(f"reward model grid {model.grid_spec()} with {model.num_actions} actions does "
                         f"not match the problem's {problem.discretiser.spec()} with "
                         f"{problem.mdp.n_actions} actions")


def soft_policy(model: RewardModel, mdp: TabularMDP) -> np.ndarray:
    """Soft-optimal (MCE) policy for the model's reward on ``mdp`` (with the model's horizon
    and discount): ``(H, S, A)``, or ``(S, A)`` for an infinite-horizon model."""
    horizon = model.horizon or None
    if mdp.horizon != horizon or mdp.discount != model.discount:
        mdp = mdp.with_(horizon=horizon, discount=model.discount)
    return soft_value_iteration(mdp, model.reward).policy


class GridPolicy:
    """The soft-optimal policy for a reward model, acting on continuous observations.

    ``policy`` is ``(H, S, A)`` (finite horizon; step ``t >= H`` uses the last slice) or
    ``(S, A)``. ``deterministic=True`` takes the most likely action instead of sampling;
    ``seed`` is a seed or a ``numpy.random.Generator`` (used as is).
    """

    def __init__(self, model: RewardModel, problem: Problem, *, deterministic: bool = False,
                 seed=None):
        _check_model_on(model, problem)
        self.model = model
        self.discretiser = problem.discretiser
        self.policy = soft_policy(model, problem.mdp)
        self.deterministic = bool(deterministic)
        self.rng = np.random.default_rng(seed)

    def probabilities(self, observation, step: int) -> np.ndarray:
        s = int(self.discretiser.index(np.asarray(observation, dtype=np.float64)[:2]))
        pi = self.policy
        return pi[min(max(int(step), 0), pi.shape[0] - 1), s] if pi.ndim == 3 else pi[s]

    def action(self, observation, step: int) -> int:
        p = self.probabilities(observation, step)
        if self.deterministic:
            return int(np.argmax(p))
        return int(self.rng.choice(p.shape[0], p=p / p.sum()))


@dataclass
class Evaluation:
    """Learned reward vs. the truth on the estimated MDP (see :func:`evaluate_model`)."""

    epic_expert: float          # EPIC distance to the true grid reward, expert-visited cells
    epic_uniform: float         # EPIC distance, uniform over every cell the mass can occupy
    learned_return: float       # true return of the soft-optimal policy for the learned reward
    expert_return: float        # true return of the expert policy
    random_return: float        # true return of the uniform policy
    normalised_return: float    # (learned - random) / (expert - random)

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in self.__dict__.items()}


def evaluate_model(model: RewardModel, problem: Problem, expert_policy: np.ndarray | None = None,
                   *, true_reward: np.ndarray | None = None) -> Evaluation:
    """Compare a learned model with the true reward (evaluation only).

    ``expert_policy`` (``(H, S, A)`` or ``(S, A)``) defaults to the soft-optimal policy for
    the true reward. Returns are exact expectations on the estimated MDP (from the task's
    start distribution). EPIC (with the model's discount) is given for two coverage
    distributions over states: the expert's state occupancy (where demonstrations say
    something about the reward) and uniform over the cells the mass can occupy (cells the
    expert never visits, e.g. the pit it avoids, have unidentifiable rewards and push this
    one towards 0.7, the value for unrelated rewards).
    """
    _check_model_on(model, problem)
    mdp = problem.mdp
    if model.horizon and mdp.horizon != model.horizon:
        mdp = mdp.with_(horizon=model.horizon)
    r_true = (true_reward_on_grid(problem.task, problem.discretiser) if true_reward is None
              else np.asarray(true_reward, dtype=np.float64))
    if expert_policy is None:
        expert_policy = soft_value_iteration(mdp, r_true).policy
    expert_pi = np.asarray(expert_policy, dtype=np.float64)
    if mdp.horizon and expert_pi.ndim == 2:
        expert_pi = np.broadcast_to(expert_pi, (mdp.horizon,) + expert_pi.shape)
    visits = occupancy_measures(mdp, expert_pi).discounted
    valid = problem.valid_states.astype(np.float64)
    epic = [epic_distance(model.reward, r_true, mdp, coverage_states=w / w.sum(),
                          discount=model.discount) for w in (visits, valid)]
    learned = policy_return(mdp, soft_policy(model, mdp), r_true)
    expert = policy_return(mdp, expert_pi, r_true)
    uniform = np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)
    rand = policy_return(mdp, uniform, r_true)
    return Evaluation(float(epic[0]), float(epic[1]), float(learned), float(expert), float(rand),
                      float(normalised_return(learned, rand, expert)))


def rollout_policy(task: PointMassRiskyTask, discretiser: GridDiscretiser, policy: np.ndarray,
                   n_episodes: int, seed: int = 0, *, first_episode_id: int = 0) -> dict:
    """Run a grid policy ``(H, S, A)`` or ``(S, A)`` on the real physics for ``n_episodes``.

    At each step the action is drawn from ``policy[t, cell(position)]``. Returns transition
    arrays ``state`` (N, 4), ``action`` (N, 1) (the index as a float, the ``action=[a]``
    convention), ``next_state`` (N, 4), ``episode_id`` (N,), ``step`` (N,), the true
    ``reward`` (N,) (evaluation only) and ``returns`` (n_episodes,).
    """
    pi = np.asarray(policy, dtype=np.float64)
    H = task.episode_length
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("state", "action", "next_state", "episode_id", "step", "reward")}
    returns = np.zeros(n_episodes)
    for e in range(n_episodes):
        obs = task.reset(int(rng.integers(2 ** 63)))
        for t in range(H):
            p = pi[min(t, pi.shape[0] - 1)] if pi.ndim == 3 else pi
            s = int(discretiser.index(obs[:2]))
            a = int(rng.choice(p.shape[1], p=p[s] / p[s].sum()))
            nxt, r, _ = task.step(a)
            for k, v in (("state", obs), ("action", [float(a)]), ("next_state", nxt),
                         ("episode_id", first_episode_id + e), ("step", t), ("reward", r)):
                out[k].append(v)
            returns[e] += r
            obs = nxt
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays["episode_id"] = arrays["episode_id"].astype(np.int64)
    arrays["step"] = arrays["step"].astype(np.int64)
    arrays["returns"] = returns
    return arrays
