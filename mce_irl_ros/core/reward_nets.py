"""Torch reward networks for the dynamics-free algorithms (primer §4).

Two layers, kept apart so that the algorithms never care what the nets look like:

* **scalar functions** ``fn(obs, acts) -> (B,)`` of a state or a state-action pair:
  :class:`TabularStateFn` / :class:`TabularStateActionFn` (a table indexed by integer
  state / action ids, i.e. a linear function of one-hot inputs) and
  :class:`MLPStateFn` / :class:`MLPStateActionFn` (float observations, discrete
  actions one-hot encoded or continuous actions concatenated).  State functions
  ignore ``acts``; ``fn.uses_actions`` says which kind a module is.
* **reward nets** ``net(obs, acts, next_obs, dones) -> (B,)`` over transitions:
  :class:`BasicRewardNet` ``r(s[, a])`` (GCL, GAN-GCL) and :class:`ShapedRewardNet`,
  the AIRL discriminator's

      f(s, a, s') = g(s[, a]) + gamma * (1 - done) * h(s') - h(s)        (eq. 129)

  which exposes ``f`` (= ``forward``), ``g`` (:meth:`RewardNet.reward_test`, the
  reward to transfer, Thm 4.5) and ``h`` (:meth:`ShapedRewardNet.potential`).

``dones`` marks *termination* (``s'`` is absorbing with value 0).  Fixed-length
episodes (primer §2.1) are truncated, never terminated, so their ``dones`` are all
``False`` -- including the last step, whose ``h(s')`` must still count.

Every net has a JSON-able ``config()``; :func:`build_module` rebuilds a net (fresh
parameters) from it.  Files (safetensors ``state_dict`` plus that config, no pickle)
are written and read by :mod:`mce_irl_ros.io.reward_nets` (``save_reward_net`` /
``load_reward_net``), never here: the core does no file I/O.

Parameters are float64 by default (``dtype=``), like the rest of the core.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

__all__ = [
    "TabularStateFn", "TabularStateActionFn", "MLPStateFn", "MLPStateActionFn", "RunningNorm",
    "RewardNet", "BasicRewardNet", "ShapedRewardNet", "MeanRewardNet",
    "reward_standardisation", "standardised_mean", "standardised_mean_reward", "numpy_reward_test",
    "TransitionRewardFn", "numpy_shaped_reward",
    "build_module",
]

_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


#: numpy twins of ``_ACTIVATIONS`` (MLPStateFn.numpy_forward)
_NUMPY_ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh,
                      "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
                      "silu": lambda x: x * 0.5 * (1.0 + np.tanh(0.5 * x))}


def _as_index(x: torch.Tensor, n: int, name: str) -> torch.Tensor:
    if x.dtype.is_floating_point or x.dtype == torch.bool:
        raise TypeError(f"{name} must be integer ids for a tabular function, got dtype {x.dtype}")
    x = x.long()
    if x.numel() and (int(x.min()) < 0 or int(x.max()) >= n):
        raise IndexError(f"{name} ids must lie in [0, {n}), got range [{int(x.min())}, {int(x.max())}]")
    return x


# ----------------------------------------------------------------- scalar functions
class _ScalarFn(nn.Module):
    """Base of the scalar functions: ``forward(obs, acts=None) -> (B,)``."""

    uses_actions = False

    def update_input_norm(self, obs: torch.Tensor) -> None:
        """Add ``obs`` to the input statistics (only :class:`MLPStateFn` with ``input_norm``)."""

    def config(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError


class TabularStateFn(_ScalarFn):
    """``g(s) = table[s]`` for integer state ids (equivalently linear in one-hot ``s``)."""

    def __init__(self, n_states: int, *, init: float = 0.0, dtype=torch.float64):
        super().__init__()
        self.n_states = int(n_states)
        self.table = nn.Parameter(torch.full((self.n_states,), float(init), dtype=dtype))

    def forward(self, obs: torch.Tensor, acts: torch.Tensor | None = None) -> torch.Tensor:
        return self.table[_as_index(obs, self.n_states, "obs")]

    def config(self):
        return {"class": type(self).__name__, "n_states": self.n_states,
                "dtype": str(self.table.dtype).replace("torch.", "")}


class TabularStateActionFn(_ScalarFn):
    """``g(s, a) = table[s, a]`` for integer state and action ids."""

    uses_actions = True

    def __init__(self, n_states: int, n_actions: int, *, init: float = 0.0, dtype=torch.float64):
        super().__init__()
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        self.table = nn.Parameter(torch.full((self.n_states, self.n_actions), float(init), dtype=dtype))

    def forward(self, obs: torch.Tensor, acts: torch.Tensor | None = None) -> torch.Tensor:
        if acts is None:
            raise ValueError("TabularStateActionFn needs actions")
        return self.table[_as_index(obs, self.n_states, "obs"), _as_index(acts, self.n_actions, "acts")]

    def config(self):
        return {"class": type(self).__name__, "n_states": self.n_states, "n_actions": self.n_actions,
                "dtype": str(self.table.dtype).replace("torch.", "")}


def _mlp(in_dim: int, hidden: Sequence[int], activation: str, dtype) -> nn.Sequential:
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
    layers, d = [], in_dim
    for width in hidden:
        layers += [nn.Linear(d, int(width), dtype=dtype), _ACTIVATIONS[activation]()]
        d = int(width)
    layers.append(nn.Linear(d, 1, dtype=dtype))
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """``(x - mean) / sqrt(var + eps)`` per input column, with the mean and (population)
    variance of every batch passed to :meth:`update` (Chan et al.'s pooled update; buffers, so
    they are saved with the net).  ``forward`` never updates: the trainer decides which
    inputs count (AIRL: the states of each discriminator step), and labelling rewards or
    evaluating the net leaves the statistics alone.  Before any update it is the identity."""

    def __init__(self, dim: int, eps: float = 1e-5, dtype=torch.float64):
        super().__init__()
        self.eps = float(eps)
        self.register_buffer("mean", torch.zeros(int(dim), dtype=dtype))
        self.register_buffer("var", torch.ones(int(dim), dtype=dtype) - self.eps)
        self.register_buffer("count", torch.zeros((), dtype=dtype))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, self.mean.shape[0]).to(self.mean.dtype)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        if float(self.count) == 0.0:
            self.mean.copy_(b_mean)
            self.var.copy_(b_var)
            self.count.fill_(n)
            return
        tot = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta ** 2 * self.count * n / tot
        self.mean.add_(delta * n / tot)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / torch.sqrt(self.var + self.eps)


class MLPStateFn(_ScalarFn):
    """``g(s)``: an MLP on float observations ``(B, obs_dim)``.

    ``obs_indices`` (optional): the MLP sees only these observation columns (e.g. the
    position ``[0, 1]`` of a point mass whose reward does not depend on its velocity).
    ``input_norm``: the MLP sees its columns standardised by a :class:`RunningNorm`
    (statistics from :meth:`update_input_norm`; raw inputs by default).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (32, 32), *, activation: str = "relu",
                 dtype=torch.float64, obs_indices: Sequence[int] | None = None,
                 input_norm: bool = False):
        super().__init__()
        self.obs_dim, self.hidden, self.activation = int(obs_dim), tuple(int(h) for h in hidden), activation
        self.obs_indices = None if obs_indices is None else tuple(int(i) for i in obs_indices)
        if self.obs_indices is not None and (not self.obs_indices or min(self.obs_indices) < 0
                                             or max(self.obs_indices) >= self.obs_dim):
            raise ValueError(f"obs_indices must be non-empty indices into [0, {self.obs_dim}), "
                             f"got {obs_indices!r}")
        in_dim = self.obs_dim if self.obs_indices is None else len(self.obs_indices)
        self.norm = RunningNorm(in_dim, dtype=dtype) if input_norm else None
        self.net = _mlp(in_dim, self.hidden, activation, dtype)

    def _columns(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.reshape(obs.shape[0], -1)
        if self.obs_indices is not None:
            x = x[:, list(self.obs_indices)]
        return x.to(self.net[0].weight.dtype)

    def update_input_norm(self, obs: torch.Tensor) -> None:
        if self.norm is not None:
            self.norm.update(self._columns(obs))

    def forward(self, obs: torch.Tensor, acts: torch.Tensor | None = None) -> torch.Tensor:
        x = self._columns(obs)
        if self.norm is not None:
            x = self.norm(x)
        return self.net(x).squeeze(-1)

    def numpy_forward(self):
        """A numpy copy of this function for inference: ``fn(obs (B, obs_dim)) -> (B,)``,
        float64, the same operations as :meth:`forward` (column selection, standardisation,
        the MLP).  A snapshot: later training of the module does not change it.  For one
        state at a time (a learner node's estimate of a live transition, a gymnasium
        wrapper's reward per step) it costs 5-8x less than a torch call
        (bench/bench_reward_inference.py; docs/adversarial.md, "Inference")."""
        layers = [(m.weight.detach().cpu().numpy().astype(np.float64).T.copy(),
                   m.bias.detach().cpu().numpy().astype(np.float64).copy())
                  for m in self.net if isinstance(m, nn.Linear)]
        act = _NUMPY_ACTIVATIONS[self.activation]
        cols = None if self.obs_indices is None else list(self.obs_indices)
        norm = self.norm is not None
        if norm:
            mean = self.norm.mean.detach().cpu().numpy().astype(np.float64).copy()
            scale = np.sqrt(self.norm.var.detach().cpu().numpy().astype(np.float64) + self.norm.eps)
        obs_dim = self.obs_dim

        def fn(obs):
            x = np.asarray(obs, dtype=np.float64)
            x = x.reshape(x.shape[0], -1)
            if x.shape[1] != obs_dim:
                raise ValueError(f"observations of {x.shape[1]} columns, the net takes {obs_dim}")
            if cols is not None:
                x = x[:, cols]
            if norm:
                x = (x - mean) / scale
            for i, (w, b) in enumerate(layers):
                x = x @ w + b
                if i < len(layers) - 1:
                    x = act(x)
            return x[:, 0]
        return fn

    def config(self):
        cfg = {"class": type(self).__name__, "obs_dim": self.obs_dim, "hidden": list(self.hidden),
               "activation": self.activation, "dtype": str(self.net[0].weight.dtype).replace("torch.", "")}
        if self.obs_indices is not None:
            cfg["obs_indices"] = list(self.obs_indices)
        if self.norm is not None:
            cfg["input_norm"] = True
        return cfg


class MLPStateActionFn(_ScalarFn):
    """``g(s, a)``: an MLP on ``[obs, one_hot(a)]`` (``n_actions``) or ``[obs, a]`` (``act_dim``)."""

    uses_actions = True

    def __init__(self, obs_dim: int, *, n_actions: int | None = None, act_dim: int | None = None,
                 hidden: Sequence[int] = (32, 32), activation: str = "relu", dtype=torch.float64):
        super().__init__()
        if (n_actions is None) == (act_dim is None):
            raise ValueError("give exactly one of n_actions (discrete) and act_dim (continuous)")
        self.obs_dim = int(obs_dim)
        self.n_actions = None if n_actions is None else int(n_actions)
        self.act_dim = None if act_dim is None else int(act_dim)
        self.hidden, self.activation = tuple(int(h) for h in hidden), activation
        a_in = self.n_actions if self.n_actions is not None else self.act_dim
        self.net = _mlp(self.obs_dim + a_in, self.hidden, activation, dtype)

    def forward(self, obs: torch.Tensor, acts: torch.Tensor | None = None) -> torch.Tensor:
        if acts is None:
            raise ValueError("MLPStateActionFn needs actions")
        dtype = self.net[0].weight.dtype
        x = obs.reshape(obs.shape[0], -1).to(dtype)
        if self.n_actions is not None:
            a = nn.functional.one_hot(_as_index(acts, self.n_actions, "acts"), self.n_actions).to(dtype)
        else:
            a = acts.reshape(acts.shape[0], -1).to(dtype)
        return self.net(torch.cat([x, a], dim=-1)).squeeze(-1)

    def config(self):
        return {"class": type(self).__name__, "obs_dim": self.obs_dim, "n_actions": self.n_actions,
                "act_dim": self.act_dim, "hidden": list(self.hidden), "activation": self.activation,
                "dtype": str(self.net[0].weight.dtype).replace("torch.", "")}


# ----------------------------------------------------------------- reward nets
class RewardNet(nn.Module):
    """A reward over transitions: ``forward(obs, acts, next_obs, dones) -> (B,)``.

    ``reward_test`` is the reward meant for re-use (re-optimisation, transfer,
    evaluation); it equals ``forward`` unless a subclass says otherwise.
    """

    def forward(self, obs, acts, next_obs, dones):  # pragma: no cover - abstract
        raise NotImplementedError

    def reward_test(self, obs, acts=None, next_obs=None, dones=None) -> torch.Tensor:
        return self.forward(obs, acts, next_obs, dones)

    def update_input_norm(self, obs: torch.Tensor) -> None:
        """Add the states ``obs`` to the input statistics of every scalar function that
        standardises its inputs (``MLPStateFn(input_norm=True)``); a no-op otherwise."""
        for m in self.modules():
            if m is not self and isinstance(m, _ScalarFn):
                m.update_input_norm(obs)

    @property
    def has_input_norm(self) -> bool:
        return any(isinstance(m, RunningNorm) for m in self.modules())

    def _test_fn(self) -> _ScalarFn | None:
        """The scalar function ``reward_test`` evaluates (None: not a single one)."""
        return None

    def reward_test_numpy(self):
        """``reward_test`` as a numpy function of the states, ``fn(obs (B, d)) -> (B,)``, when
        it is an :class:`MLPStateFn` (:meth:`MLPStateFn.numpy_forward`, a snapshot of the
        weights); None otherwise (tabular or state-action functions: use the torch net)."""
        fn = self._test_fn()
        return fn.numpy_forward() if isinstance(fn, MLPStateFn) else None

    @property
    def state_only(self) -> bool:
        """True when ``reward_test`` depends on the state alone."""
        raise NotImplementedError  # pragma: no cover

    def config(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError


class BasicRewardNet(RewardNet):
    """``r(s[, a])`` from one scalar function (the GCL / GAN-GCL reward ``r_theta``)."""

    def __init__(self, base: _ScalarFn):
        super().__init__()
        self.base = base

    def forward(self, obs, acts=None, next_obs=None, dones=None) -> torch.Tensor:
        return self.base(obs, acts)

    def _test_fn(self):
        return self.base

    @property
    def state_only(self) -> bool:
        return not self.base.uses_actions

    def config(self):
        return {"class": type(self).__name__, "base": self.base.config()}


class ShapedRewardNet(RewardNet):
    """AIRL's ``f(s, a, s') = g(s[, a]) + gamma (1 - done) h(s') - h(s)`` (eq. 129).

    ``forward`` / :meth:`f` is ``f`` (the discriminator's logit is ``f - log pi``);
    :meth:`reward_test` is ``g`` alone, the reward Thm 4.5 recovers up to a
    constant (state-only ``g``, deterministic decomposable dynamics); :meth:`potential`
    is ``h`` (``V^soft`` up to a constant at the optimum).  ``g`` may be a
    state-action function (primer: an option; then only ``f`` is guaranteed).
    """

    def __init__(self, g: _ScalarFn, h: _ScalarFn, discount: float):
        super().__init__()
        if h.uses_actions:
            raise ValueError("the potential h must be a function of the state only")
        if not 0.0 <= float(discount) <= 1.0:
            raise ValueError(f"discount must be in [0, 1], got {discount}")
        self.g = g
        self.h = h
        self.discount = float(discount)

    def potential(self, obs) -> torch.Tensor:
        return self.h(obs)

    def f(self, obs, acts, next_obs, dones=None) -> torch.Tensor:
        g = self.g(obs, acts)
        h_next = self.h(next_obs)
        if dones is not None:
            h_next = h_next * (1.0 - dones.to(h_next.dtype))
        return g + self.discount * h_next - self.h(obs)

    def forward(self, obs, acts, next_obs, dones=None) -> torch.Tensor:
        return self.f(obs, acts, next_obs, dones)

    def reward_test(self, obs, acts=None, next_obs=None, dones=None) -> torch.Tensor:
        return self.g(obs, acts)

    def _test_fn(self):
        return self.g

    @property
    def state_only(self) -> bool:
        return not self.g.uses_actions

    def config(self):
        return {"class": type(self).__name__, "g": self.g.config(), "h": self.h.config(),
                "discount": self.discount}


def reward_standardisation(fns: Sequence, states) -> list:
    """``[(mean, std), ...]`` of each reward ``fn(states (n, d)) -> (n,)`` (numpy in / out) on
    ``states``: what :class:`MeanRewardNet` divides by, so that rewards of different scale
    (snapshots of one AIRL run: g's spread grows as the run goes on) weigh the same.
    ValueError: no rewards, fewer than 2 states, or a reward constant or non-finite on them."""
    if not fns:
        raise ValueError("reward standardisation: no rewards to average")
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[0] < 2:
        raise ValueError(f"reward standardisation: states must be (n >= 2, d), got {states.shape}")
    out = []
    for k, fn in enumerate(fns):
        g = np.asarray(fn(states), dtype=np.float64).reshape(-1)
        mu, sd = float(g.mean()), float(g.std())
        if not (np.isfinite(mu) and np.isfinite(sd)) or sd <= 1e-12 * max(1.0, abs(mu)):   # round-off
            raise ValueError(f"reward standardisation: reward {k} is constant or non-finite on the "
                             f"{states.shape[0]} reference states (mean {mu}, std {sd})")
        out.append((mu, sd))
    return out


def standardised_mean(fns: Sequence, scales: Sequence):
    """``obs -> (B,)``: the mean over ``fns`` of ``(fn(obs) - mean) / std`` (numpy), with
    ``scales`` the ``(mean, std)`` pairs of :func:`reward_standardisation`."""
    fns, scales = list(fns), [(float(m), float(s)) for m, s in scales]
    if len(fns) != len(scales) or not fns:
        raise ValueError(f"standardised mean: {len(fns)} rewards, {len(scales)} (mean, std) pairs")

    def fn(obs):
        return sum((np.asarray(f(obs), dtype=np.float64).reshape(-1) - mu) / sd
                   for f, (mu, sd) in zip(fns, scales)) / len(fns)
    return fn


def standardised_mean_reward(fns: Sequence, states):
    """``obs -> (B,)``: the mean of the numpy rewards ``fns``, each standardised by its mean
    and standard deviation on ``states`` (:func:`reward_standardisation`; the same as a
    :class:`MeanRewardNet` of nets whose ``reward_test`` these are)."""
    return standardised_mean(fns, reward_standardisation(fns, states))


class MeanRewardNet(RewardNet):
    """The mean of several reward nets' ``reward_test``, each standardised first:

        r(s[, a]) = 1/K  sum_k (g_k(s[, a]) - mu_k) / sd_k

    with ``mu_k``, ``sd_k`` the mean and standard deviation of ``g_k`` on reference states
    (:meth:`standardised`: the demonstrations').  Built from snapshots of one AIRL run it is
    a vote of the run's rewards: a feature one snapshot alone rewards is diluted by the
    others (docs/benchmarks.md, "Swimmer: the mean of a run's last three rewards").  The
    shift changes no policy's ranking on fixed-length episodes; the scale sets each member's
    weight.  A reward, not a discriminator: ``forward`` is ``reward_test``.  Saved and loaded
    like any reward net (the members' weights and the statistics in one file)."""

    def __init__(self, members: Sequence[RewardNet], shift: Sequence[float], scale: Sequence[float]):
        super().__init__()
        members = list(members)
        if not members:
            raise ValueError("MeanRewardNet needs at least one member")
        if not (len(shift) == len(scale) == len(members)):
            raise ValueError(f"MeanRewardNet: {len(members)} members, {len(shift)} shifts, "
                             f"{len(scale)} scales")
        sc = torch.as_tensor(np.asarray(scale, dtype=np.float64))
        sh = torch.as_tensor(np.asarray(shift, dtype=np.float64))
        if not (torch.isfinite(sc).all() and torch.isfinite(sh).all() and (sc > 0).all()):
            raise ValueError(f"MeanRewardNet: shifts must be finite and scales > 0, got {shift}, {scale}")
        self.members = nn.ModuleList(members)
        self.register_buffer("shift", sh)
        self.register_buffer("scale", sc)

    @classmethod
    def standardised(cls, members: Sequence[RewardNet], states) -> MeanRewardNet:
        """The mean of ``members`` standardised on ``states`` ((n, d) array)."""
        from_fns = [numpy_reward_test(m) for m in members]
        stats = reward_standardisation(from_fns, states)
        return cls(members, [m for m, _ in stats], [s for _, s in stats])

    def forward(self, obs, acts=None, next_obs=None, dones=None) -> torch.Tensor:
        return self.reward_test(obs, acts)

    def reward_test(self, obs, acts=None, next_obs=None, dones=None) -> torch.Tensor:
        total = 0.0
        for k, m in enumerate(self.members):
            total = total + (m.reward_test(obs, acts) - self.shift[k].to(obs.dtype)) / self.scale[k].to(obs.dtype)
        return total / len(self.members)

    def reward_test_numpy(self):
        """The same mean through each member's numpy snapshot (None if one has none)."""
        fns = [m.reward_test_numpy() for m in self.members]
        if any(f is None for f in fns):
            return None
        return standardised_mean(fns, zip(self.shift.tolist(), self.scale.tolist()))

    @property
    def state_only(self) -> bool:
        return all(m.state_only for m in self.members)

    def config(self):
        return {"class": type(self).__name__, "members": [m.config() for m in self.members]}


def numpy_reward_test(net: RewardNet):
    """``obs (B, ...) -> net.reward_test (B,)``, numpy in / out, no gradients: the numpy
    snapshot of the weights where the net has one (:meth:`RewardNet.reward_test_numpy`,
    5-8x cheaper per call on one state at a time), the torch net otherwise."""
    fast = net.reward_test_numpy()
    return fast if fast is not None else _through_torch(net.reward_test)


def _through_torch(module_fn):
    """``obs (B, ...) -> module_fn(obs as a float64 (B, d) tensor) (B,)``, numpy in / out, no
    gradients: a torch function of the states as a numpy one."""
    def fn(obs):
        x = torch.as_tensor(np.asarray(obs, dtype=np.float64))
        with torch.no_grad():
            return module_fn(x.reshape(x.shape[0], -1)).numpy()
    return fn


class TransitionRewardFn:
    """A numpy reward over transitions, ``fn(obs (B, d), next_obs (B, d), dones (B,) = None) ->
    (B,)``; ``takes_next_obs`` tells a caller (a retraining wrapper, a rollout's learned
    return) to pass the next states as well as the states, where a state reward
    (``fn(obs)``, :func:`numpy_reward_test`) takes the states alone."""

    takes_next_obs = True

    def __init__(self, fn: Callable):
        self._fn = fn

    def __call__(self, obs, next_obs, dones=None) -> np.ndarray:
        return self._fn(obs, next_obs, dones)


def numpy_shaped_reward(net: ShapedRewardNet) -> TransitionRewardFn:
    """AIRL's whole ``f(s, s') = g(s) + gamma (1 - done) h(s') - h(s)`` (eq. 129) as a numpy
    :class:`TransitionRewardFn`, no gradients: ``g`` shaped by the potential ``h`` it was learned
    with.  Potential shaping keeps every discounted optimal policy (Ng et al. 1999; primer
    §4.5) at the net's own discount, and with ``h`` near the soft value it hands a learner the
    advantage of each step rather than a sum it has to propagate.  ``g`` and ``h`` go through
    their numpy snapshots where they are :class:`MLPStateFn` (the torch net otherwise).
    ValueError: not a :class:`ShapedRewardNet` (no ``h`` to shape with), or ``g`` takes actions."""
    if not isinstance(net, ShapedRewardNet):
        raise ValueError(f"a shaped reward needs AIRL's ShapedRewardNet (g and its potential h), "
                         f"got {type(net).__name__}")
    if net.g.uses_actions:
        raise ValueError("a shaped reward over states needs a state-only g; this net's g takes actions")

    g, h = (m.numpy_forward() if isinstance(m, MLPStateFn) else _through_torch(m) for m in (net.g, net.h))
    gamma = float(net.discount)

    def shaped(obs, next_obs, dones=None):
        obs, next_obs = np.asarray(obs, dtype=np.float64), np.asarray(next_obs, dtype=np.float64)
        if obs.shape != next_obs.shape:
            raise ValueError(f"shaped reward: obs {obs.shape} and next_obs {next_obs.shape} differ in shape")
        h_next = np.asarray(h(next_obs), dtype=np.float64)
        if dones is not None:   # s' absorbing (termination): its value is 0
            h_next = h_next * (1.0 - np.asarray(dones, dtype=np.float64).reshape(h_next.shape))
        return np.asarray(g(obs), dtype=np.float64) + gamma * h_next - np.asarray(h(obs), dtype=np.float64)
    return TransitionRewardFn(shaped)


# ----------------------------------------------------------------- rebuilding from config()
_FN_CLASSES = {c.__name__: c for c in (TabularStateFn, TabularStateActionFn, MLPStateFn, MLPStateActionFn)}


def build_module(config: Mapping[str, Any]) -> nn.Module:
    """Rebuild a scalar function or reward net (fresh parameters) from its ``config()``."""
    cfg = dict(config)
    name = cfg.pop("class", None)
    if "dtype" in cfg:
        dt = getattr(torch, str(cfg.pop("dtype")), None)
        if not isinstance(dt, torch.dtype):
            raise ValueError(f"unknown dtype in reward-net config: {config.get('dtype')!r}")
        cfg["dtype"] = dt
    if name == "BasicRewardNet":
        return BasicRewardNet(build_module(cfg["base"]))
    if name == "ShapedRewardNet":
        return ShapedRewardNet(build_module(cfg["g"]), build_module(cfg["h"]), cfg["discount"])
    if name == "MeanRewardNet":   # shift / scale are buffers: placeholders until loaded
        k = len(cfg["members"])
        return MeanRewardNet([build_module(m) for m in cfg["members"]], [0.0] * k, [1.0] * k)
    if name in _FN_CLASSES:
        cls = _FN_CLASSES[name]
        if name.startswith("Tabular"):
            args = [cfg.pop("n_states")] + ([cfg.pop("n_actions")] if "n_actions" in cfg else [])
            return cls(*args, **cfg)
        return cls(cfg.pop("obs_dim"), **cfg)
    raise ValueError(f"unknown reward-net class in config: {name!r}")
