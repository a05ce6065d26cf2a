"""Dynamics-free reward learning: AIRL, GCL and GAN-GCL (primer §4).

All three alternate a reward / discriminator update on demonstrations and
generator samples with an improvement step of the generator (any
:class:`~mce_irl_ros.core.generators.Generator`; on known tabular dynamics the
exact :class:`~mce_irl_ros.core.generators.TabularSoftGenerator`).  Episodes have
a fixed length ``L`` (primer §2.1): no termination, so no reward-sign bias.

AIRL (§4.5)
    Discriminator on transitions, ``D = exp f / (exp f + pi(a|s))`` (eq. 84), i.e.
    ``logit D = f(s, a, s') - log pi(a|s)``, trained by the cross-entropy of eq. 86
    (demonstrations ``1``, generator samples ``0``).  ``f`` is a
    :class:`~mce_irl_ros.core.reward_nets.ShapedRewardNet`
    ``g(s[, a]) + gamma h(s') - h(s)`` (eq. 129); ``reward_test = g``.
GCL (§4.2)
    Importance-sampled maximum likelihood of the ME IRL model
    ``p_theta(tau) = exp R_theta(tau) / Z``: the loss
    ``-mean_D R_theta + log mean_j exp(R_theta(tau_j) - log mu(tau_j))`` over
    samples ``tau_j`` from the mixture ``mu = (q + p~) / 2`` of the sampler and a
    behavioural-cloning fit of the demonstrator (eq. 60-61, with the
    self-normalised weights ``p_theta / mu`` of eq. 83); the sampler ``pi_q`` is
    then improved on the entropy-regularised return of eq. 59.
GAN-GCL (§4.4)
    Trajectory discriminator ``D(tau) = exp(R_theta(tau)) / Z / (exp(R_theta(tau)) / Z + q(tau))``
    (eq. 68), ``logit = R_theta(tau) - log Z - log q(tau)`` with a learned ``log Z``;
    the generator minimises ``log(1 - D) - log D``, i.e. maximises the
    entropy-regularised return of ``r_theta`` (eq. 69-72).

The trajectory models of GCL and GAN-GCL (eq. 55, 66) assume deterministic
dynamics *and a deterministic initial state* (one ``Z``); with ``gamma = 1`` and
a finite horizon the soft-optimal policy induces exactly ``p_theta``.

Every ``train`` returns an :class:`AdversarialResult` whose ``history`` holds one
entry per iteration (losses, discriminator accuracies, the generator's
objective and entropy on its samples, the improvement step's statistics).  A
``callback(iteration, algorithm, history)`` runs after each iteration (it may add
its own keys to ``history``); a truthy return value stops training.
"""
from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from mce_irl_ros.core.generators import (
    LOG_PROB_FLOOR,
    Generator,
    GeneratorReward,
    Rollouts,
    TabularBCPolicy,
    Transitions,
)
from mce_irl_ros.core.reward_nets import RewardNet, ShapedRewardNet

__all__ = ["AdversarialResult", "AIRL", "GCL", "GANGCL", "GENERATOR_REWARDS"]

log = logging.getLogger(__name__)

#: AIRL generator rewards: the primer's ``log D - log(1 - D) = f - log pi`` (eq. 85/87), or ``f`` alone.
GENERATOR_REWARDS = ("f_minus_log_pi", "f")


@dataclass
class AdversarialResult:
    """Trained reward net and generator, and the per-iteration ``history``."""

    reward_net: RewardNet
    generator: Generator
    history: dict[str, list[float]]
    iterations: int
    wall_time: float
    log_z: float | None = None          # GAN-GCL's learned log Z
    info: dict[str, object] = field(default_factory=dict)


class _Trainer:
    """Shared bookkeeping: optimiser, history, callback, logging."""

    keys: tuple = ()

    def __init__(self, demonstrations: Rollouts, generator: Generator, reward_net: RewardNet, *,
                 lr: float, weight_decay: float, n_gen_episodes: int | None, seed: int,
                 extra_params=()):
        if demonstrations.n_episodes == 0:
            raise ValueError("no demonstrations")
        if demonstrations.length != generator.length:
            raise ValueError(f"demonstrations have length {demonstrations.length}, the generator's "
                             f"episodes {generator.length}: fixed-length episodes must agree")
        self.demos = demonstrations
        self.generator = generator
        self.reward_net = reward_net
        self.n_gen_episodes = int(n_gen_episodes or demonstrations.n_episodes)
        self.torch_gen = torch.Generator().manual_seed(int(seed))
        params = list(reward_net.parameters()) + list(extra_params)
        self.optimizer = torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)
        self.history: dict[str, list[float]] = {k: [] for k in self.keys}
        self.iteration = 0

    def _record(self, stats: dict[str, float]) -> None:
        for k, v in stats.items():
            self.history.setdefault(k, []).append(float(v))

    def _minibatch(self, n: int, batch_size: int | None) -> torch.Tensor | None:
        if batch_size is None or batch_size >= n:
            return None
        return torch.randint(0, n, (int(batch_size),), generator=self.torch_gen)

    def _loop(self, n_iterations: int, step: Callable[[], dict[str, float]], callback, log_every: int,
              name: str) -> int:
        t0 = time.perf_counter()
        for _ in range(int(n_iterations)):
            self.iteration += 1
            stats = step()
            stats["wall_time"] = time.perf_counter() - t0
            self._record(stats)
            if log_every and (self.iteration % log_every == 0 or self.iteration == 1):
                log.info("%s iter %4d  %s", name, self.iteration,
                         "  ".join(f"{k} {v:.4g}" for k, v in stats.items() if k != "wall_time"))
            if callback is not None and callback(self.iteration, self, self.history):
                break
        return self.iteration

    def _improve(self, reward: GeneratorReward, rollouts: Rollouts) -> dict[str, float]:
        """The generator's objective and entropy on ``rollouts``, then one improvement step on
        ``reward`` (its statistics prefixed ``gen_``)."""
        stats = _generator_stats(self.generator, rollouts, reward)
        stats.update({f"gen_{k}": v for k, v in self.generator.improve(reward).items()})
        return stats


def _mean(x: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    if weights is None:
        return x.mean()
    w = weights.to(x.dtype)
    return (x * w).sum() / w.sum()


def _generator_stats(gen: Generator, rollouts: Rollouts, reward: GeneratorReward) -> dict[str, float]:
    """The generator's objective (mean episode return of ``r_hat``) and entropy on its samples."""
    r_hat = reward.on_rollouts(rollouts)
    lp = rollouts.log_probs
    return {"gen_objective": float(rollouts.discounted_sum(r_hat, gen.discount).mean()),
            "gen_entropy": float(-lp.mean()) if lp is not None else float("nan")}


# ----------------------------------------------------------------- AIRL
class AIRL(_Trainer):
    """Adversarial IRL (primer §4.5; Fu et al. 2018).

    Parameters
    ----------
    demonstrations: expert :class:`Rollouts` (same fixed length as the generator's).
    generator: any :class:`Generator`.
    reward_net: a :class:`ShapedRewardNet` ``f = g + gamma h' - h`` with the
        generator's discount.
    generator_reward: what the generator is improved on.

        ``"f_minus_log_pi"`` (default) -- the primer's ``r_hat = log D - log(1 - D)
        = f - log pi`` (eq. 85/87): the generator then maximises the
        entropy-regularised return of ``f`` (eq. 88), whose optimum
        ``pi = exp A^soft_f`` is what makes ``f* = A^soft_r = log pi_E`` the fixed
        point (§4.5.2) and the discriminator step a likelihood step (Thm 4.3),
        whatever RL learner the generator uses.  The default because the
        guarantee then holds without relying on the learner's own entropy bonus.

        ``"f"`` -- the generator gets ``f`` alone (what the imitation library
        feeds its generator; see its issue #451): equivalent only if the learner
        adds an entropy bonus of weight exactly 1 itself (``TabularSoftGenerator(
        entropy_coef=1)``, SAC with ``alpha = 1``); with an unregularised learner
        the generator turns greedy and the fixed point is lost.
    disc_steps: discriminator gradient steps per iteration.
    batch_size: per-class minibatch of transitions (default: all).
    deduplicate: merge identical transitions into weighted rows before the
        full-batch discriminator steps (the same loss, much less work on tabular
        data); default: when ``batch_size`` is ``None`` and the observations and
        actions are integer ids.
    n_gen_episodes: generator episodes sampled per iteration (default: as many
        as demonstrations).
    lr, weight_decay: Adam on the reward net's parameters.
    replay_episodes: capacity (episodes, first in first out) of a buffer of *past*
        generator episodes for the discriminator's negative class (default 0: none,
        the primer's on-policy AIRL).  With ``replay_fraction`` ``rho > 0`` the negative
        class of eq. 86 becomes the mixture ``(1 - rho) pi + rho B`` of the fresh samples
        and the buffer: ``-E_D log D - (1 - rho) E_pi log(1 - D) - rho E_B log(1 - D)``.
        The logit of a replayed sample is ``f - log pi(a|s)`` with the *current* policy's
        ``log pi`` (recomputed every iteration), as for the demonstrations.  What it buys
        (docs/adversarial.md, "Replay of generator samples"): a state the generator
        visited once and then learned to avoid (the point mass's pit, which the expert
        never enters) stays in the negative class, so ``g`` keeps its penalty there
        instead of drifting back once the fresh samples stop covering it.  What it costs:
        the optimal discriminator is then ``p_E / (p_E + mu)`` for the mixture ``mu``, not
        for ``pi``, so the fixed point ``f* = log pi_E`` of §4.5.2 holds only as the
        buffer's share of states the current policy visits goes to zero
        (``rho -> 0``, or a buffer of policies that agree with the current one).
    replay_fraction: ``rho``, the buffer's weight in the negative class (used only when
        the buffer holds episodes; default 0.5 when ``replay_episodes > 0``).
    potential_penalty: ``lambda >= 0``: adds ``lambda * mean(h(s)^2 + h(s')^2)`` over both
        classes' transitions to the discriminator loss (default 0).  It keeps the
        potential ``h`` small, so that differences the discriminator needs are carried
        by ``g`` where ``g`` can carry them (the shaping term is still free to do what
        only it can: in the point mass's pit ``s' = s`` and ``gamma h(s') - h(s) =
        (gamma - 1) h(s)``).

    A reward net whose scalar functions standardise their inputs (``MLPStateFn(...,
    input_norm=True)``, a :class:`~mce_irl_ros.core.reward_nets.RunningNorm`) gets the states
    ``s`` and ``s'`` of both classes' minibatches added to its statistics before each
    discriminator step; the generator's rewards use the statistics as they stand.
    """

    keys = ("disc_loss", "disc_acc_expert", "disc_acc_gen", "gen_objective", "gen_entropy")

    def __init__(self, demonstrations: Rollouts, generator: Generator, reward_net: ShapedRewardNet, *,
                 generator_reward: str = "f_minus_log_pi", disc_steps: int = 10, lr: float = 0.05,
                 batch_size: int | None = None, n_gen_episodes: int | None = None,
                 weight_decay: float = 0.0, deduplicate: bool | None = None, seed: int = 0,
                 replay_episodes: int = 0, replay_fraction: float | None = None,
                 potential_penalty: float = 0.0):
        if generator_reward not in GENERATOR_REWARDS:
            raise ValueError(f"generator_reward must be one of {GENERATOR_REWARDS}, got {generator_reward!r}")
        if not isinstance(reward_net, ShapedRewardNet):
            raise TypeError("AIRL needs a ShapedRewardNet (f = g + gamma h' - h, eq. 129)")
        if not math.isclose(reward_net.discount, generator.discount):
            raise ValueError(f"reward_net.discount={reward_net.discount} differs from the generator's "
                             f"{generator.discount}")
        super().__init__(demonstrations, generator, reward_net, lr=lr, weight_decay=weight_decay,
                         n_gen_episodes=n_gen_episodes, seed=seed)
        self.generator_reward_kind = generator_reward
        self.disc_steps = int(disc_steps)
        self.batch_size = batch_size
        self._expert = demonstrations.transitions()
        if deduplicate is None:       # full batches of tabular ids: merge repeated transitions
            deduplicate = batch_size is None and self._expert.is_discrete
        if deduplicate and batch_size is not None:
            raise ValueError("deduplicate needs full batches (batch_size=None)")
        self.deduplicate = bool(deduplicate)
        self.replay_episodes = int(replay_episodes)
        if self.replay_episodes < 0:
            raise ValueError(f"replay_episodes must be >= 0, got {replay_episodes}")
        if replay_fraction is None:
            replay_fraction = 0.5 if self.replay_episodes > 0 else 0.0
        if not 0.0 <= float(replay_fraction) < 1.0:
            raise ValueError(f"replay_fraction must be in [0, 1), got {replay_fraction}")
        if replay_fraction > 0 and self.replay_episodes == 0:
            raise ValueError("replay_fraction > 0 needs a buffer (replay_episodes > 0)")
        self.replay_fraction = float(replay_fraction)
        if float(potential_penalty) < 0:
            raise ValueError(f"potential_penalty must be >= 0, got {potential_penalty}")
        self.potential_penalty = float(potential_penalty)
        #: a net that standardises its inputs (MLPStateFn(input_norm=True)) gets the states of
        #: every discriminator step, expert and generator, added to its statistics first
        self._input_norm = reward_net.has_input_norm
        #: past generator episodes, oldest first (``log_probs`` dropped: recomputed when used)
        self.replay: Rollouts | None = None

    def generator_reward(self) -> GeneratorReward:
        """``f`` with ``log_pi_coef`` 1 (``"f_minus_log_pi"``) or 0 (``"f"``)."""
        return GeneratorReward(self.reward_net.f, 1.0 if self.generator_reward_kind == "f_minus_log_pi" else 0.0)

    def logits(self, t: Transitions) -> torch.Tensor:
        """``logit D = f(s, a, s') - log pi(a|s)`` (eq. 84), ``log pi`` taken from ``t.log_probs``."""
        f = self.reward_net.f(t.obs, t.acts, t.next_obs, t.dones)
        return f - t.log_probs.to(f.dtype).clamp_min(LOG_PROB_FLOOR)

    def _potential_sq(self, t: Transitions) -> torch.Tensor:
        h = self.reward_net.potential
        return h(t.obs) ** 2 + h(t.next_obs) ** 2

    def _disc_step(self, expert: Transitions, gen: Transitions,
                   replay: Transitions | None = None) -> dict[str, float]:
        stats = {}
        rho = self.replay_fraction if replay is not None and len(replay) else 0.0
        for _ in range(self.disc_steps):
            ie = self._minibatch(len(expert), self.batch_size)
            ig = self._minibatch(len(gen), self.batch_size)
            e = expert if ie is None else expert[ie]
            g = gen if ig is None else gen[ig]
            if self._input_norm:   # the states of this step, both classes (g and h standardise them)
                self.reward_net.update_input_norm(torch.cat([e.obs, e.next_obs, g.obs, g.next_obs]))
            le, lg = self.logits(e), self.logits(g)
            # eq. 86 per class: -E_D log D - E_pi log(1 - D)
            neg = _mean(F.softplus(lg), g.weights)
            if rho > 0:      # negative class (1 - rho) pi + rho B
                ir = self._minibatch(len(replay), self.batch_size)
                b = replay if ir is None else replay[ir]
                neg = (1.0 - rho) * neg + rho * _mean(F.softplus(self.logits(b)), b.weights)
            loss = _mean(F.softplus(-le), e.weights) + neg
            if self.potential_penalty > 0:
                loss = loss + self.potential_penalty * 0.5 * (_mean(self._potential_sq(e), e.weights)
                                                              + _mean(self._potential_sq(g), g.weights))
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            stats = {"disc_loss": float(loss.detach()),
                     "disc_acc_expert": float(_mean((le > 0).double(), e.weights)),
                     "disc_acc_gen": float(_mean((lg < 0).double(), g.weights))}
        return stats

    def _step(self) -> dict[str, float]:
        rollouts = self.generator.sample(self.n_gen_episodes)
        expert = self._expert
        expert.log_probs = self.generator.log_prob(self.demos).reshape(-1)  # current pi on expert (s, a)
        gen = rollouts.transitions()
        replay = self._replay_transitions()
        if self.deduplicate:
            expert, gen = expert.unique(), gen.unique()
            replay = None if replay is None else replay.unique()
        stats = self._disc_step(expert, gen, replay)
        self._remember(rollouts)
        if self.replay_episodes:
            stats["replay_episodes"] = float(self.replay.n_episodes)
        reward = self.generator_reward()
        stats.update(self._improve(reward, rollouts))
        return stats

    def _replay_transitions(self) -> Transitions | None:
        """The buffer's transitions with the current policy's ``log pi`` (None when empty)."""
        if self.replay_fraction <= 0 or self.replay is None or self.replay.n_episodes == 0:
            return None
        past = self.replay[:]
        past.log_probs = self.generator.log_prob(past)
        return past.transitions()

    def _remember(self, rollouts: Rollouts) -> None:
        """Add this iteration's episodes to the buffer (after the discriminator used them fresh)."""
        if self.replay_episodes <= 0:
            return
        new = Rollouts(rollouts.obs.detach(), rollouts.acts.detach(), rollouts.next_obs.detach(),
                       rollouts.dones.detach(), None, None if rollouts.states is None else rollouts.states.detach())
        if self.replay is not None and self.replay.n_episodes:
            if (self.replay.states is None) != (new.states is None):
                raise ValueError("replayed and new rollouts disagree on carrying state ids")
            new = _concat(self.replay, new)
        self.replay = new[max(0, new.n_episodes - self.replay_episodes):]

    def replay_tensors(self, prefix: str = "replay.") -> dict[str, torch.Tensor]:
        """The buffer as tensors (checkpoints; empty when there is none)."""
        if self.replay is None or self.replay.n_episodes == 0:
            return {}
        out = {f"{prefix}{k}": getattr(self.replay, k).clone() for k in ("obs", "acts", "next_obs", "dones")}
        if self.replay.states is not None:
            out[f"{prefix}states"] = self.replay.states.clone()
        return out

    def load_replay_tensors(self, tensors, prefix: str = "replay.") -> None:
        """Inverse of :meth:`replay_tensors` (no such tensors: an empty buffer)."""
        if f"{prefix}obs" not in tensors:
            self.replay = None
            return
        self.replay = Rollouts(*(tensors[f"{prefix}{k}"].clone() for k in ("obs", "acts", "next_obs")),
                               tensors[f"{prefix}dones"].clone().bool(), None,
                               tensors[f"{prefix}states"].clone() if f"{prefix}states" in tensors else None)

    def train(self, n_iterations: int, *, callback=None, log_every: int = 0) -> AdversarialResult:
        t0 = time.perf_counter()
        it = self._loop(n_iterations, self._step, callback, log_every, "AIRL")
        return AdversarialResult(self.reward_net, self.generator, self.history, it, time.perf_counter() - t0,
                                 info={"generator_reward": self.generator_reward_kind})


# ----------------------------------------------------------------- GCL
def _default_demo_policy(demos: Rollouts, generator: Generator):
    n_states, n_actions = getattr(generator, "n_states", None), getattr(generator, "n_actions", None)
    if demos.states is None or n_states is None or n_actions is None:
        raise ValueError("give demo_policy (an object with log_prob(rollouts) -> (N, L)); the default "
                         "tabular behavioural cloning needs state ids and a tabular generator")
    return TabularBCPolicy(n_states, n_actions).fit(demos)


def _concat(a: Rollouts, b: Rollouts) -> Rollouts:
    cat = lambda x, y: None if x is None or y is None else torch.cat([x, y])  # noqa: E731
    return Rollouts(torch.cat([a.obs, b.obs]), torch.cat([a.acts, b.acts]), torch.cat([a.next_obs, b.next_obs]),
                    torch.cat([a.dones, b.dones]), cat(a.log_probs, b.log_probs), cat(a.states, b.states))


class GCL(_Trainer):
    """Guided cost learning (primer §4.2; Finn et al. 2016).

    Each iteration samples ``n_gen_episodes`` episodes from the sampler ``q``,
    adds ``n_demo_samples`` demonstrations, weighs this pool by the mixture
    ``mu = w_q q + w_d p~`` (``w`` = the pool's shares; ``1/2, 1/2`` by default,
    eq. 60) and takes ``reward_steps`` Adam steps on the negative log-likelihood
    estimate (the pool has ``M`` episodes ``tau_j``)

        -mean_{tau ~ D} R_theta(tau) + log (1/M) sum_j exp(R_theta(tau_j) - log mu(tau_j))

    whose gradient is ``-E_D grad R + sum_j w_j grad R(tau_j)`` with
    self-normalised ``w_j ∝ exp R_theta(tau_j) / mu(tau_j)`` (eq. 61, 83).  Then
    ``q`` is improved on ``r_theta`` with the entropy term (eq. 59:
    ``log_pi_coef = 1``).  ``R_theta(tau) = sum_t gamma^t r_theta(s_t, a_t, s_{t+1})``.

    ``demo_policy``: ``p~``, an object with ``log_prob(rollouts) -> (N, L)``
    (default: :class:`TabularBCPolicy` fitted to the demonstrations).
    """

    keys = ("loss", "log_z_estimate", "ess", "gen_objective", "gen_entropy")

    def __init__(self, demonstrations: Rollouts, generator: Generator, reward_net: RewardNet, *,
                 demo_policy=None, reward_steps: int = 10, lr: float = 0.05,
                 n_gen_episodes: int | None = None, n_demo_samples: int | None = None,
                 demo_batch_size: int | None = None, weight_decay: float = 0.0, seed: int = 0):
        super().__init__(demonstrations, generator, reward_net, lr=lr, weight_decay=weight_decay,
                         n_gen_episodes=n_gen_episodes, seed=seed)
        self.demo_policy = demo_policy if demo_policy is not None else _default_demo_policy(demonstrations, generator)
        self.reward_steps = int(reward_steps)
        self.n_demo_samples = self.n_gen_episodes if n_demo_samples is None else int(n_demo_samples)
        self.demo_batch_size = demo_batch_size
        self._demo_log_ptilde = self.demo_policy.log_prob(demonstrations).sum(dim=1)

    def returns(self, rollouts: Rollouts) -> torch.Tensor:
        """``R_theta(tau) = sum_t gamma^t r_theta`` per episode (differentiable)."""
        return rollouts.discounted_sum(rollouts.evaluate(self.reward_net), self.generator.discount)

    def sample_pool(self):
        """``(q_rollouts, pool, log_mu)``: fresh sampler episodes, the importance pool
        (sampler episodes + ``n_demo_samples`` demonstrations, with the current
        ``log pi_q`` in ``log_probs``) and ``log mu(tau)`` of every pool episode (eq. 60)."""
        q = self.generator.sample(self.n_gen_episodes)
        n_d = min(self.n_demo_samples, self.demos.n_episodes)
        idx = torch.randperm(self.demos.n_episodes, generator=self.torch_gen)[:n_d]
        d = self.demos[idx]
        d.log_probs = self.generator.log_prob(d)
        pool = _concat(q, d)
        M, N = q.n_episodes, n_d
        log_q = pool.log_probs.sum(dim=1)
        log_p = torch.cat([self.demo_policy.log_prob(q).sum(dim=1), self._demo_log_ptilde[idx]])
        w_q, w_d = M / (M + N), N / (M + N)
        log_mu = torch.logaddexp(math.log(w_q) + log_q, math.log(w_d) + log_p) if N else log_q
        return q, pool, log_mu

    def log_partition_estimate(self, pool: Rollouts, log_mu: torch.Tensor) -> torch.Tensor:
        """``log (1/M) sum_j exp(R_theta(tau_j) - log mu(tau_j))`` (differentiable; eq. 79)."""
        return torch.logsumexp(self.returns(pool) - log_mu, dim=0) - math.log(pool.n_episodes)

    def _step(self) -> dict[str, float]:
        q, pool, log_mu = self.sample_pool()
        for _ in range(self.reward_steps):
            ib = self._minibatch(self.demos.n_episodes, self.demo_batch_size)
            demos = self.demos if ib is None else self.demos[ib]
            log_z = self.log_partition_estimate(pool, log_mu)
            loss = -self.returns(demos).mean() + log_z
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        with torch.no_grad():
            w = torch.softmax(self.returns(pool) - log_mu, dim=0)
            ess = float(1.0 / (w ** 2).sum())
        stats = {"loss": float(loss.detach()), "log_z_estimate": float(log_z.detach()), "ess": ess}
        reward = GeneratorReward(self.reward_net, 1.0)
        stats.update(self._improve(reward, q))
        return stats

    def train(self, n_iterations: int, *, callback=None, log_every: int = 0) -> AdversarialResult:
        t0 = time.perf_counter()
        it = self._loop(n_iterations, self._step, callback, log_every, "GCL")
        return AdversarialResult(self.reward_net, self.generator, self.history, it, time.perf_counter() - t0)


# ----------------------------------------------------------------- GAN-GCL
class GANGCL(_Trainer):
    """GAN-GCL (primer §4.4; Finn, Christiano et al. 2016).

    Trajectory discriminator ``logit D(tau) = R_theta(tau) - log Z - log q(tau)``
    (eq. 68) with ``log q(tau) = sum_t log pi_q(a_t | s_t)`` (eq. 66; the current
    generator's, for demonstrations too) and a learned scalar ``log Z``, trained
    by the cross-entropy of eq. 73 (``disc_steps`` Adam steps per iteration on
    ``theta`` and ``log Z``); the generator is then improved on ``r_theta`` with the
    entropy term (eq. 69-72: ``log_pi_coef = 1``).

    ``init_log_z``: a float, or ``"importance"`` (default) for the importance
    estimate ``log mean_j exp(R_theta(tau_j) - log q(tau_j))`` on the first
    generator batch (eq. 79 with ``mu~ = q``) -- ``log q`` of a whole episode is
    of order ``-L log A``, far from a zero initialisation.
    """

    keys = ("disc_loss", "disc_acc_expert", "disc_acc_gen", "log_z", "gen_objective", "gen_entropy")

    def __init__(self, demonstrations: Rollouts, generator: Generator, reward_net: RewardNet, *,
                 disc_steps: int = 10, lr: float = 0.05, n_gen_episodes: int | None = None,
                 batch_size: int | None = None, init_log_z: str | float = "importance",
                 weight_decay: float = 0.0, seed: int = 0):
        dtype = next(reward_net.parameters()).dtype
        self.log_z = torch.nn.Parameter(torch.zeros((), dtype=dtype))
        super().__init__(demonstrations, generator, reward_net, lr=lr, weight_decay=weight_decay,
                         n_gen_episodes=n_gen_episodes, seed=seed, extra_params=[self.log_z])
        if not (init_log_z == "importance" or isinstance(init_log_z, (int, float))):
            raise ValueError(f"init_log_z must be a float or 'importance', got {init_log_z!r}")
        self._init_log_z = init_log_z
        if isinstance(init_log_z, (int, float)):
            with torch.no_grad():
                self.log_z.fill_(float(init_log_z))
        self.disc_steps = int(disc_steps)
        self.batch_size = batch_size

    def returns(self, rollouts: Rollouts) -> torch.Tensor:
        return rollouts.discounted_sum(rollouts.evaluate(self.reward_net), self.generator.discount)

    def logits(self, rollouts: Rollouts, log_q: torch.Tensor) -> torch.Tensor:
        """``R_theta(tau) - log Z - log q(tau)`` per episode."""
        return self.returns(rollouts) - self.log_z - log_q

    def _step(self) -> dict[str, float]:
        q = self.generator.sample(self.n_gen_episodes)
        log_q_gen = q.log_probs.clamp_min(LOG_PROB_FLOOR).sum(dim=1)
        log_q_demo = self.generator.log_prob(self.demos).clamp_min(LOG_PROB_FLOOR).sum(dim=1)
        if self.iteration == 1 and self._init_log_z == "importance":
            with torch.no_grad():
                est = torch.logsumexp(self.returns(q) - log_q_gen, 0) - math.log(q.n_episodes)
                self.log_z.fill_(float(est))
        stats = {}
        for _ in range(self.disc_steps):
            ie = self._minibatch(self.demos.n_episodes, self.batch_size)
            ig = self._minibatch(q.n_episodes, self.batch_size)
            de, lqe = (self.demos, log_q_demo) if ie is None else (self.demos[ie], log_q_demo[ie])
            ge, lqg = (q, log_q_gen) if ig is None else (q[ig], log_q_gen[ig])
            le, lg = self.logits(de, lqe), self.logits(ge, lqg)
            loss = F.softplus(-le).mean() + F.softplus(lg).mean()      # eq. 73
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            stats = {"disc_loss": float(loss.detach()), "disc_acc_expert": float((le > 0).double().mean()),
                     "disc_acc_gen": float((lg < 0).double().mean())}
        stats["log_z"] = float(self.log_z.detach())
        reward = GeneratorReward(self.reward_net, 1.0)
        stats.update(self._improve(reward, q))
        return stats

    def train(self, n_iterations: int, *, callback=None, log_every: int = 0) -> AdversarialResult:
        t0 = time.perf_counter()
        it = self._loop(n_iterations, self._step, callback, log_every, "GAN-GCL")
        return AdversarialResult(self.reward_net, self.generator, self.history, it, time.perf_counter() - t0,
                                 log_z=float(self.log_z.detach()))
