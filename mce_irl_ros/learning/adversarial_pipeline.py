"""From recorded continuous transitions to a neural reward by AIRL / GCL / GAN-GCL (no rclpy).

The learner node's ``algorithm:=airl|gcl|gan_gcl`` path; the tabular path (MCE / ME IRL)
is :mod:`mce_irl_ros.learning.pipeline`.  Pieces:

1. :func:`rollouts_from_transitions` groups transitions ``(state, action, next_state,
   episode_id, step)`` -- from bags or a live topic -- into fixed-length
   :class:`~mce_irl_ros.core.generators.Rollouts` of float observations and continuous
   actions (episodes need every step ``0 .. H-1``; truncation is never a termination).
2. :class:`AdversarialConfig` + :class:`AdversarialRun`: the reward net (AIRL: a
   :class:`~mce_irl_ros.core.reward_nets.ShapedRewardNet` ``f = g + gamma h' - h``;
   GCL / GAN-GCL: ``r_theta(s)``), an :class:`~mce_irl_ros.learning.generators_sb3.SB3Generator`
   (stable-baselines3 PPO or SAC) on the task's gymnasium environment, and the algorithm
   of :mod:`mce_irl_ros.core.adversarial`.  ``train`` runs iterations with a progress
   callback and periodic checkpoints; :meth:`AdversarialRun.save_checkpoint` /
   :meth:`AdversarialRun.load_checkpoint` write / read one safetensors file (reward net,
   discriminator optimiser, generator with its optimisers / replay buffer, RNG states,
   iteration, history; no pickle) so a resumed run continues where it stopped.
3. :func:`grid_reward` / :func:`reward_model_from_net`: the learned ``reward_test`` (AIRL's
   ``g``) on the point-mass position grid as a :class:`~mce_irl_ros.learning.pipeline.RewardModel`
   (what the learner publishes and the executor plans with); a gymnasium task has no grid,
   and its reward is the net itself, described by a :class:`NetRewardModel`;
   :func:`plot_history` draws the loss curves.

The true reward is never used for learning; :func:`grid_correlation` (evaluation only)
compares a learned grid reward with it.
"""
from __future__ import annotations

import functools
import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

__all__ = [
    "ALGORITHMS", "AdversarialConfig", "AdversarialRun", "rollouts_from_transitions",
    "point_mass_env_factory", "grid_reward", "reward_model_from_net", "grid_correlation",
    "plot_history", "reward_test_fn", "CHECKPOINT_FORMAT", "NetRewardModel", "gym_task_env_factory",
]

#: ``algorithm`` parameter -> RewardModel.algorithm.
ALGORITHMS: dict[str, str] = {"airl": "airl", "gcl": "gcl", "gan_gcl": "gan_gcl"}
CHECKPOINT_FORMAT = "mce_irl_ros/adversarial_checkpoint"
log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- demonstrations
def rollouts_from_transitions(states, actions, next_states, episode_ids, steps, horizon: int):
    """Group transitions into ``(N, H)`` float :class:`Rollouts` (continuous actions).

    Returns ``(rollouts, info)``; ``info`` counts episodes used / dropped (incomplete,
    malformed: non-finite values or a discrete action) and steps beyond ``H`` (ignored).
    A repeated step keeps its first occurrence.  Raises ValueError if no episode is usable.
    """
    import torch

    from mce_irl_ros.core.generators import Rollouts

    H = int(horizon)
    if H < 1:
        raise ValueError(f"horizon must be >= 1, got {H}")
    ep = np.asarray(episode_ids).reshape(-1)
    st = np.asarray(steps).reshape(-1)
    N = ep.shape[0]
    if N == 0:
        raise ValueError("no transitions to learn from")
    S = np.asarray(states, dtype=np.float64).reshape(N, -1)
    NS = np.asarray(next_states, dtype=np.float64).reshape(N, -1)
    if isinstance(actions, np.ndarray) and actions.dtype != object:
        A = np.asarray(actions, dtype=np.float64).reshape(N, -1)
    else:
        lens = {len(np.atleast_1d(a)) for a in actions}
        k = max(lens)
        A = np.full((N, k), np.nan)
        for i, a in enumerate(actions):
            a = np.atleast_1d(np.asarray(a, dtype=np.float64))
            if a.shape[0] == k:
                A[i] = a
    if A.shape[1] < 2:
        raise ValueError("the neural algorithms learn from continuous actions (action=[vx, vy, ...]); "
                         "these transitions carry discrete action indices")
    good = np.all(np.isfinite(S), 1) & np.all(np.isfinite(NS), 1) & np.all(np.isfinite(A), 1)
    from mce_irl_ros.learning.pipeline import complete_episodes

    keep, ids, dropped, cut = complete_episodes(ep, st, good, H)
    ids = [int(i) for i in ids]
    if not keep:
        raise ValueError(f"no complete episode of {H} steps among {N} transitions in "
                         f"{len(np.unique(ep))} episodes (dropped: {dropped}); set the horizon to the "
                         "recorded episode length")
    I = np.stack(keep)                                   # (n, H)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    roll = Rollouts(obs=t(S[I]), acts=t(A[I]), next_obs=t(NS[I]),
                    dones=torch.zeros(I.shape, dtype=torch.bool))
    info = {"n_episodes": len(keep), "n_transitions": N, "n_malformed": int((~good).sum()),
            "dropped_episodes": dropped, "n_cut_to_horizon": cut, "episode_ids": ids}
    return roll, info


def demonstrations_fingerprint(demos) -> str:
    h = hashlib.sha256()
    for x in (demos.obs, demos.acts, demos.next_obs):
        h.update(np.ascontiguousarray(x.detach().cpu().numpy()).tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- environments
def point_mass_env_factory(model_path: str | None = None, episode_length: int | None = None,
                           **task_kwargs) -> Callable[[], object]:
    """Factory of the continuous point-mass gymnasium env (the simulator's physics)."""
    def make():
        from mce_irl_ros.tasks.gym_env import PointMassRiskyEnv
        from mce_irl_ros.tasks.point_mass import PointMassRiskyTask

        kw = dict(task_kwargs)
        if episode_length is not None:
            kw["episode_length"] = int(episode_length)
        return PointMassRiskyEnv(continuous=True, task=PointMassRiskyTask(model_path or None, **kw))
    make.__name__ = "point_mass_continuous"
    return make


def gym_task_env_factory(env_id: str, episode_length: int = 0) -> Callable[[], object]:
    """Factory of a gymnasium task as the simulator steps it (tasks.gym_task.GymTaskEnv:
    actions normalised to [-1, 1], fixed length, early termination absorbed)."""
    def make():
        from mce_irl_ros.tasks.gym_task import GymTaskEnv

        return GymTaskEnv(env_id, episode_length=episode_length)
    make.__name__ = env_id
    return make


# ----------------------------------------------------------------------------- configuration
@dataclass
class AdversarialConfig:
    """Hyper-parameters of one adversarial run (JSON round-trip: :meth:`to_json`)."""

    iterations: int = 60
    generator: str = "ppo"                    # "ppo" | "sac" (stable-baselines3)
    gen_episodes: int = 16                    # generator episodes sampled per iteration
    n_envs: int = 8
    gen_lr: float = 1e-3
    gen_epochs: int = 10                      # PPO epochs per improvement
    gen_batch_size: int = 256
    gen_hidden: tuple[int, ...] = (64, 64)
    normalize_obs: bool = False
    normalize_reward: bool = True             # PPO: scale the relabelled rewards (VecNormalize-like)
    discount: float = 0.99
    gae_lambda: float = 0.95
    disc_steps: int = 4                       # discriminator / reward steps per iteration
    disc_batch_size: int | None = 512      # per class (AIRL / GAN-GCL: None = all)
    disc_lr: float = 1e-3
    hidden: tuple[int, ...] = (32, 32)        # reward net (g, h, r_theta) layers
    reward_obs_indices: tuple[int, ...] | None = None   # g / r_theta input columns (None: all)
    # or the columns g / r_theta do not see (e.g. (0,), seals/Swimmer-v1's x position; AIRL's h
    # still sees them); resolved against the observations' width by reward_columns()
    reward_obs_exclude: tuple[int, ...] | None = None
    generator_reward: str = "f_minus_log_pi"  # AIRL: "f_minus_log_pi" | "f"
    weight_decay: float = 0.0
    seed: int = 0
    # AIRL: a buffer of past generator episodes in the discriminator's negative class
    # (core.adversarial.AIRL replay_episodes / replay_fraction; 0 = on-policy AIRL)
    replay_episodes: int = 0
    replay_fraction: float | None = None   # None: 0.5 when replay_episodes > 0
    potential_penalty: float = 0.0            # AIRL: lambda * mean(h^2) in the discriminator loss
    reward_input_norm: bool = False           # AIRL: g and h standardise their inputs (RunningNorm)

    def __post_init__(self):
        self.gen_hidden = tuple(int(h) for h in self.gen_hidden)
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.reward_obs_indices is not None:
            self.reward_obs_indices = tuple(int(i) for i in self.reward_obs_indices)
        if self.reward_obs_exclude is not None:
            self.reward_obs_exclude = tuple(sorted({int(i) for i in self.reward_obs_exclude})) or None
            if self.reward_obs_exclude and min(self.reward_obs_exclude) < 0:
                raise ValueError(f"reward_obs_exclude must be column indices >= 0, got "
                                 f"{list(self.reward_obs_exclude)}")
            if self.reward_obs_exclude and self.reward_obs_indices is not None:
                raise ValueError("give reward_obs_indices (the columns g sees) or reward_obs_exclude "
                                 "(those it does not), not both")
        if self.generator not in ("ppo", "sac"):
            raise ValueError(f"generator must be 'ppo' or 'sac', got {self.generator!r}")
        for name in ("iterations", "gen_episodes", "n_envs", "disc_steps", "gen_epochs", "gen_batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")

    def to_json(self) -> dict:
        d = asdict(self)
        return json.loads(json.dumps(d))

    @classmethod
    def from_json(cls, d: dict) -> AdversarialConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def reward_columns(config: AdversarialConfig, obs_dim: int) -> tuple[int, ...] | None:
    """The observation columns of ``obs_dim`` that g / r_theta see under ``config``
    (``reward_obs_indices``, or all but ``reward_obs_exclude``; None: all of them).
    ValueError names a column outside the observations, or an exclusion of every column."""
    if not config.reward_obs_exclude:
        return config.reward_obs_indices
    bad = [c for c in config.reward_obs_exclude if c >= obs_dim]
    if bad:
        raise ValueError(f"reward_obs_exclude: column(s) {bad} are not in [0, {obs_dim}) "
                         f"(the observations have {obs_dim} columns)")
    keep = tuple(i for i in range(obs_dim) if i not in config.reward_obs_exclude)
    if not keep:
        raise ValueError(f"reward_obs_exclude excludes all {obs_dim} observation columns")
    return keep


# ----------------------------------------------------------------------------- the run
class AdversarialRun:
    """One AIRL / GCL / GAN-GCL run on fixed-length continuous demonstrations."""

    def __init__(self, algorithm: str, demonstrations, env_fn: Callable[[], object],
                 config: AdversarialConfig | None = None, *, env_name: str = ""):
        import torch

        from mce_irl_ros.core.adversarial import AIRL, GANGCL, GCL
        from mce_irl_ros.core.reward_nets import BasicRewardNet, MLPStateFn, ShapedRewardNet
        from mce_irl_ros.learning.generators_sb3 import GaussianBCPolicy, SB3Generator

        algo = str(algorithm).lower()
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown adversarial algorithm {algorithm!r}: supported are {sorted(ALGORITHMS)}")
        self.algorithm = algo
        self.cfg = cfg = config or AdversarialConfig()
        self.demos = demonstrations
        self.env_name = env_name
        self.fingerprint = demonstrations_fingerprint(demonstrations)
        torch.manual_seed(cfg.seed)
        L = demonstrations.length
        kw = dict(learning_rate=cfg.gen_lr, batch_size=cfg.gen_batch_size,
                  policy_kwargs={"net_arch": list(cfg.gen_hidden)})
        if cfg.generator == "ppo":
            kw.update(n_epochs=cfg.gen_epochs, gae_lambda=cfg.gae_lambda)
        self.generator = SB3Generator(env_fn, algo=cfg.generator, length=L, discount=cfg.discount,
                                      n_envs=cfg.n_envs, algo_kwargs=kw, seed=cfg.seed,
                                      episodes_per_improve=cfg.gen_episodes,
                                      normalize_obs=cfg.normalize_obs,
                                      normalize_reward=cfg.normalize_reward and cfg.generator == "ppo")
        obs_dim = int(np.prod(demonstrations.obs.shape[2:]))
        if obs_dim != int(np.prod(self.generator.obs_shape)):
            raise ValueError(f"demonstrations have {obs_dim}-dimensional observations, the environment "
                             f"{self.generator.obs_shape}")
        if demonstrations.acts.shape[2:] != (self.generator.act_dim,):
            raise ValueError(f"demonstrations have actions of shape {tuple(demonstrations.acts.shape[2:])}, "
                             f"the environment ({self.generator.act_dim},)")
        torch.manual_seed(cfg.seed)
        if cfg.reward_input_norm and algo != "airl":
            raise ValueError(f"reward_input_norm is an AIRL option (its discriminator steps update the "
                             f"statistics), not {algo}'s")
        norm = bool(cfg.reward_input_norm)
        g = MLPStateFn(obs_dim, cfg.hidden, obs_indices=reward_columns(cfg, obs_dim), input_norm=norm)
        common = dict(lr=cfg.disc_lr, n_gen_episodes=cfg.gen_episodes, weight_decay=cfg.weight_decay,
                      seed=cfg.seed)
        if algo == "airl":
            self.net = ShapedRewardNet(g, MLPStateFn(obs_dim, cfg.hidden, input_norm=norm), cfg.discount)
            self.trainer = AIRL(demonstrations, self.generator, self.net, disc_steps=cfg.disc_steps,
                                batch_size=cfg.disc_batch_size, generator_reward=cfg.generator_reward,
                                replay_episodes=cfg.replay_episodes, replay_fraction=cfg.replay_fraction,
                                potential_penalty=cfg.potential_penalty, **common)
        elif algo == "gcl":
            self.net = BasicRewardNet(g)
            self.bc = GaussianBCPolicy(obs_dim, self.generator.act_low, self.generator.act_high).fit(
                demonstrations, seed=cfg.seed)
            self.trainer = GCL(demonstrations, self.generator, self.net, demo_policy=self.bc,
                               reward_steps=cfg.disc_steps,
                               demo_batch_size=None if cfg.disc_batch_size is None
                               else max(1, cfg.disc_batch_size // L), **common)
        else:
            self.net = BasicRewardNet(g)
            self.trainer = GANGCL(demonstrations, self.generator, self.net, disc_steps=cfg.disc_steps,
                                  batch_size=None if cfg.disc_batch_size is None
                                  else max(1, cfg.disc_batch_size // L), **common)
        self.started = time.time()
        self.seconds = 0.0          # training wall time, accumulated over resumes

    # -------------------------------------------------------------- properties
    @property
    def iteration(self) -> int:
        return int(self.trainer.iteration)

    @property
    def history(self) -> dict[str, list[float]]:
        return self.trainer.history

    @property
    def env_steps(self) -> int:
        return int(self.generator.env_steps)

    # -------------------------------------------------------------- training
    def train(self, n_iterations: int | None = None, *, progress: Callable[[int, dict], None] | None = None,
              checkpoint_path: str | None = None, checkpoint_every: int = 0,
              should_stop: Callable[[], bool] | None = None) -> int:
        """Run until ``config.iterations`` in total (or ``n_iterations`` more); ``progress(it,
        last_stats)`` after each iteration; a checkpoint every ``checkpoint_every`` iterations
        and at the end.  Returns the iteration reached."""
        target = self.cfg.iterations if n_iterations is None else self.iteration + int(n_iterations)
        left = target - self.iteration
        if left <= 0:
            return self.iteration
        t0 = time.perf_counter()

        def cb(it, algo, hist):
            hist.setdefault("env_steps", []).append(float(self.generator.env_steps))
            last = {k: v[-1] for k, v in hist.items() if v}
            if progress is not None:
                progress(it, last)
            if checkpoint_path and checkpoint_every and it % checkpoint_every == 0 and it < target:
                self.seconds += time.perf_counter() - cb.t
                cb.t = time.perf_counter()
                self.save_checkpoint(checkpoint_path)
            return bool(should_stop and should_stop())
        cb.t = t0
        self.trainer.train(left, callback=cb)
        self.seconds += time.perf_counter() - cb.t
        if checkpoint_path:
            self.save_checkpoint(checkpoint_path)
        return self.iteration

    # -------------------------------------------------------------- checkpoints
    def save_checkpoint(self, path) -> None:
        """Everything needed to continue (safetensors; written atomically)."""
        import os
        import secrets
        from pathlib import Path

        from safetensors.torch import save_file

        from mce_irl_ros.learning.generators_sb3 import optimizer_tensors

        tensors = {f"net.{k}": v.detach().cpu().contiguous().clone() for k, v in self.net.state_dict().items()}
        t_opt, m_opt = optimizer_tensors(self.trainer.optimizer, "disc_opt.")
        tensors.update(t_opt)
        g_t, g_m = self.generator.state_tensors("gen.")
        tensors.update(g_t)
        tensors["trainer_rng"] = self.trainer.torch_gen.get_state().clone()
        if self.algorithm == "gan_gcl":
            tensors["log_z"] = self.trainer.log_z.detach().clone().reshape(1)
        if self.algorithm == "gcl":
            tensors.update({f"bc.{k}": v.detach().clone() for k, v in self.bc.state_dict().items()})
        if self.algorithm == "airl":
            tensors.update(self.trainer.replay_tensors("airl_replay."))
        state = {"algorithm": self.algorithm, "config": self.cfg.to_json(), "iteration": self.iteration,
                 "history": self.history, "disc_opt": m_opt, "generator": g_m,
                 "net_config": self.net.config(), "demos": self.fingerprint,
                 "n_demonstrations": self.demos.n_episodes, "seconds": self.seconds, "env": self.env_name,
                 "saved_at": time.time()}
        if self.algorithm == "gan_gcl":
            state["init_log_z_done"] = True
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        save_file(tensors, str(tmp), metadata={"format": CHECKPOINT_FORMAT, "state": json.dumps(state)})
        os.replace(tmp, path)

    @staticmethod
    def read_checkpoint_state(path) -> dict:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            md = fh.metadata() or {}
        if md.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not an adversarial checkpoint (format {md.get('format')!r})")
        return json.loads(md["state"])

    @staticmethod
    def reward_net_from_checkpoint(path):
        """The trained reward net of a :meth:`save_checkpoint` file alone (no environment, no
        generator: e.g. to score the reward again), in eval mode."""
        from safetensors.torch import load_file

        from mce_irl_ros.core.reward_nets import build_module

        state = AdversarialRun.read_checkpoint_state(path)
        net = build_module(state["net_config"])
        net.load_state_dict({k[4:]: v for k, v in load_file(str(path)).items() if k.startswith("net.")})
        return net.eval()

    def load_checkpoint(self, path, *, require_same_demonstrations: bool = True) -> dict:
        """Restore a :meth:`save_checkpoint` file into this run (same algorithm and config)."""
        import torch
        from safetensors.torch import load_file

        from mce_irl_ros.learning.generators_sb3 import load_optimizer_tensors

        state = self.read_checkpoint_state(path)
        if state["algorithm"] != self.algorithm:
            raise ValueError(f"{path}: checkpoint of {state['algorithm']!r}, this run is {self.algorithm!r}")
        if json.dumps(state["net_config"], sort_keys=True) != json.dumps(self.net.config(), sort_keys=True):
            raise ValueError(f"{path}: checkpointed reward net {state['net_config']} differs from {self.net.config()}")
        if require_same_demonstrations and state["demos"] != self.fingerprint:
            raise ValueError(f"{path}: the checkpoint was trained on other demonstrations "
                             f"({state['n_demonstrations']} episodes, fingerprint {state['demos']}; now "
                             f"{self.demos.n_episodes}, {self.fingerprint})")
        tensors = load_file(str(path))
        self.net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
        load_optimizer_tensors(self.trainer.optimizer, tensors, state["disc_opt"], "disc_opt.")
        self.generator.load_state_tensors(tensors, state["generator"], "gen.")
        self.trainer.torch_gen.set_state(tensors["trainer_rng"].clone())
        if self.algorithm == "gan_gcl":
            with torch.no_grad():
                self.trainer.log_z.fill_(float(tensors["log_z"][0]))
            self.trainer._init_log_z = float(tensors["log_z"][0])   # do not re-initialise on resume
        if self.algorithm == "gcl":
            self.bc.load_state_dict({k[3:]: v for k, v in tensors.items() if k.startswith("bc.")})
            self.trainer._demo_log_ptilde = self.bc.log_prob(self.demos).sum(dim=1)
        if self.algorithm == "airl":
            self.trainer.load_replay_tensors(tensors, "airl_replay.")
        self.trainer.iteration = int(state["iteration"])
        self.trainer.history.clear()
        self.trainer.history.update({k: [float(x) for x in v] for k, v in state["history"].items()})
        self.seconds = float(state.get("seconds", 0.0))
        return state

    # -------------------------------------------------------------- outputs
    def reward_test_fn(self):
        """``reward_test(obs) -> (B,)`` (AIRL's ``g``; GCL / GAN-GCL's ``r_theta``), numpy in / out."""
        return reward_test_fn(self.net)


def reward_test_fn(net):
    """``obs (B, ...) -> net.reward_test (B,)``, numpy in / out, no gradients
    (:func:`~mce_irl_ros.core.reward_nets.numpy_reward_test`: the numpy snapshot of an MLP's
    weights where the net has one, the torch net otherwise)."""
    from mce_irl_ros.core.reward_nets import numpy_reward_test

    return numpy_reward_test(net)


# ----------------------------------------------------------------------------- grid outputs
def grid_reward(net, discretiser, obs_dim: int = 4, fill: float = 0.0) -> np.ndarray:
    """``reward_test`` at every cell centre ``[x, y, fill, ...]`` (a state-only reward; the
    point mass's velocity set to ``fill`` = 0 unless given), ``(S,)``."""
    import torch

    c = discretiser.centres()
    x = np.concatenate([c, np.full((c.shape[0], obs_dim - 2), float(fill))], axis=1)
    with torch.no_grad():
        return net.reward_test(torch.as_tensor(x, dtype=torch.float64)).detach().cpu().numpy().astype(np.float64)


def reward_model_from_net(net, discretiser, *, algorithm: str, horizon: int, task: str,
                          num_actions: int = 9, metadata: dict | None = None,
                          reward_model_id: str = ""):
    """The learned reward on the grid as a :class:`~mce_irl_ros.learning.pipeline.RewardModel` (state
    reward, the task's objective: horizon ``H``, discount 1). ``algorithm``: one of
    :data:`ALGORITHMS`, or the label of a served net (:func:`load_served_net`);
    ``reward_model_id``: '' = a new one from the grid reward (a served net keeps its own)."""
    from mce_irl_ros.learning.pipeline import RewardModel

    r = grid_reward(net, discretiser)
    return RewardModel(reward=r, grid_low=discretiser.low, grid_high=discretiser.high,
                       grid_bins=discretiser.bins, num_actions=num_actions, discount=1.0,
                       horizon=int(horizon), task=task, algorithm=ALGORITHMS.get(algorithm, algorithm),
                       metadata=json.loads(json.dumps(metadata or {}, default=_json_default)),
                       reward_model_id=reward_model_id)


@dataclass
class ServedNet:
    """A saved reward net to serve without learning (the learner's ``reward_net``)."""

    net: object            # the RewardNet, in eval mode
    algorithm: str         # the file's ``algorithm``; "mean" for reward_mean's output; else "reward"
    metadata: dict         # the file's safetensors metadata (strings)
    path: str

    @functools.cached_property
    def reward_model_id(self) -> str:
        """The file's own id, else ``<algorithm>-<UTC time>-<8 hex of the file's sha256>``
        (the file is hashed only when an id is asked for and it has none)."""
        from mce_irl_ros.learning.pipeline import stamped_reward_model_id

        if self.metadata.get("reward_model_id"):
            return self.metadata["reward_model_id"]
        with open(self.path, "rb") as f:
            return stamped_reward_model_id(self.algorithm, hashlib.file_digest(f, "sha256"))


def load_served_net(path, *, task: str | None = None, obs_dim: int | None = None,
                    states_of: str = "this task's") -> ServedNet:
    """A reward net file to serve for ``task``: a learner's ``net_output`` (or a snapshot), or
    ``reward_mean``'s output (whose members are read here too). Read as safetensors (nothing is
    unpickled). ValueError names the file and what is wrong: missing, not a reward-net file,
    saved for another task (its ``task`` metadata; not checked without ``task``), dependent on
    the action (a reward of states alone is wanted), or not a function of ``obs_dim``-element
    states (a net of another task's observations; not checked without ``obs_dim``; the message
    calls them ``states_of`` states, e.g. "the bags'")."""
    from pathlib import Path

    from safetensors import safe_open

    from mce_irl_ros.core.reward_nets import MeanRewardNet, load_reward_net, numpy_reward_test

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"reward net {path}: no such file")
    try:
        with safe_open(str(p), framework="pt") as fh:
            meta = dict(fh.metadata() or {})
        net = load_reward_net(p).eval()
    except Exception as exc:   # a foreign or damaged file: say which and why
        raise ValueError(f"reward net {path}: not a saved reward net ({type(exc).__name__}: {exc})") from None
    saved_task = meta.get("task")
    if task is not None and saved_task and saved_task != task:
        raise ValueError(f"reward net {path} was learned for task {saved_task!r} (its metadata), not {task!r}")
    if not getattr(net, "state_only", False):
        raise ValueError(f"reward net {path}: its reward depends on the action; a reward of states "
                         "alone is needed (a served net is evaluated at each transition's state, a "
                         "mean is standardised on the demonstrations' states)")
    if obs_dim is not None:
        try:
            r = np.asarray(numpy_reward_test(net)(np.zeros((2, int(obs_dim)))), dtype=np.float64).reshape(-1)
        except (RuntimeError, ValueError, IndexError) as exc:
            raise ValueError(f"reward net {path}: not a reward of {states_of} {obs_dim}-element states "
                             f"({exc})") from None
        if r.shape != (2,):
            raise ValueError(f"reward net {path}: {r.shape[0]} rewards for 2 states")
    algorithm = meta.get("algorithm") or ("mean" if isinstance(net, MeanRewardNet) else "reward")
    return ServedNet(net, algorithm, meta, str(path))


@dataclass
class NetRewardModel:
    """A learned reward that is a net on the full observation (a gymnasium task: no grid).

    ``reward_test(obs)`` of the net saved in ``net_file`` (AIRL's ``g``; GCL / GAN-GCL's
    ``r_theta``) is the reward; ``reward_model_id`` is ``<algorithm>-<UTC time>-<8 hex of a
    hash of the net's parameters>`` and goes on every RewardEstimate made with it."""

    algorithm: str
    task: str
    obs_dim: int
    horizon: int
    reward_model_id: str = ""
    net_file: str = ""
    metadata: dict = field(default_factory=dict)

    @classmethod
    def from_net(cls, net, *, algorithm: str, task: str, obs_dim: int, horizon: int,
                 net_file: str = "", metadata: dict | None = None) -> NetRewardModel:
        from mce_irl_ros.learning.pipeline import stamped_reward_model_id

        h = hashlib.sha256()
        for name, p in sorted(net.state_dict().items()):
            h.update(name.encode())
            h.update(np.ascontiguousarray(p.detach().cpu().numpy()).tobytes())
        return cls(ALGORITHMS[algorithm], task, int(obs_dim), int(horizon),
                   stamped_reward_model_id(ALGORITHMS[algorithm], h), net_file,
                   json.loads(json.dumps(metadata or {}, default=_json_default)))


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def grid_correlation(reward: np.ndarray, true_reward: np.ndarray, mask: np.ndarray) -> float:
    """Pearson correlation of a grid reward with the true one on the cells in ``mask``
    (evaluation only)."""
    m = np.asarray(mask, dtype=bool)
    a, b = np.asarray(reward, dtype=np.float64)[m], np.asarray(true_reward, dtype=np.float64)[m]
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


# ----------------------------------------------------------------------------- plots
def plot_history(history: dict[str, Sequence[float]], path, *, title: str = "") -> str:
    """Loss curves (PNG): discriminator / reward loss, accuracies, generator objective and
    entropy, per iteration.  Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("discriminator / reward loss", ["disc_loss", "loss"]),
              ("discriminator accuracy", ["disc_acc_expert", "disc_acc_gen"]),
              ("generator objective", ["gen_objective"]),
              ("generator entropy (-mean log pi)", ["gen_entropy"])]
    if "log_z" in history or "log_z_estimate" in history:
        panels.append(("log Z", ["log_z", "log_z_estimate"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
    x_key = "env_steps" if history.get("env_steps") else None
    for ax, (name, keys) in zip(np.atleast_1d(axes), panels):
        for k in keys:
            y = history.get(k)
            if y:
                x = history[x_key][:len(y)] if x_key else np.arange(1, len(y) + 1)
                ax.plot(x[:len(y)], y, label=k)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("environment steps" if x_key else "iteration", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(str(path), dpi=80)
    plt.close(fig)
    return str(path)


# ----------------------------------------------------------------------------- one learn (the node's job)
@dataclass
class AdversarialLearnResult:
    """What :func:`learn_adversarial` produced (``model`` and ``seconds`` like ``pipeline.LearnResult``)."""

    model: object                  # pipeline.RewardModel (the reward on the grid) or NetRewardModel
    run: AdversarialRun
    seconds: float                 # this call's wall time
    resumed_from: int = 0          # iteration of the checkpoint resumed (0 = fresh)
    net_path: str = ""
    plot_path: str = ""
    policy_path: str = ""
    demos_info: dict = field(default_factory=dict)
    net: object = None             # the published reward net: run.net, or the snapshots' MeanRewardNet
    snapshot_paths: list[str] = field(default_factory=list)   # reward nets saved at ``snapshot_at``
    member_paths: list[str] = field(default_factory=list)     # learn_adversarial_seeds: each seed's net


def snapshot_path(net_output: str, iteration: int) -> str:
    """Where :func:`learn_adversarial` saves the reward net of ``iteration``:
    ``<net_output without .safetensors>.it<iteration>.safetensors``."""
    stem = net_output[:-len(".safetensors")] if net_output.endswith(".safetensors") else net_output
    return f"{stem}.it{int(iteration)}.safetensors"


def check_snapshot_at(snapshot_at: Sequence[int], iterations: int, *, mean: bool = False) -> tuple[int, ...]:
    """``snapshot_at`` as a sorted tuple of iterations in ``[1, iterations)`` (ValueError naming
    the bad entry otherwise; ``mean`` needs at least one, the final net being the last member)."""
    pts = list(snapshot_at or ())
    for p in pts:
        if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or not 1 <= int(p) < int(iterations):
            raise ValueError(f"snapshot_at: {p!r} is not an iteration in [1, {int(iterations)}) (the final "
                             "net is always the last snapshot)")
    if len(set(int(p) for p in pts)) != len(pts):
        raise ValueError(f"snapshot_at: repeated iterations in {pts}")
    if mean and not pts:
        raise ValueError("the mean of the snapshots needs snapshot_at: at least one iteration before the end")
    return tuple(sorted(int(p) for p in pts))


def _load_snapshot(path: str, fingerprint: str, algorithm: str):
    """A snapshot written by this run (or the run it resumes): ValueError naming the file if it
    is missing or of other demonstrations / another algorithm."""
    import os

    from safetensors import safe_open

    from mce_irl_ros.core.reward_nets import load_reward_net

    if not os.path.exists(path):
        raise ValueError(f"reward snapshot {path} is missing: the run passed its iteration without "
                         "saving it (resumed from a checkpoint of a run without snapshot_at?)")
    with safe_open(path, framework="pt") as fh:
        meta = fh.metadata() or {}
    if meta.get("demonstrations") != fingerprint or meta.get("algorithm") != algorithm:
        raise ValueError(f"reward snapshot {path} is of another run (algorithm {meta.get('algorithm')!r}, "
                         f"demonstrations {meta.get('demonstrations')!r}; this run: {algorithm!r}, "
                         f"{fingerprint!r})")
    return load_reward_net(path).eval()


def _learned_model(net, discretiser, *, algorithm: str, task: str, obs_dim: int, horizon: int,
                   net_file: str, metadata: dict):
    """The published model of a learned ``net``: the grid RewardModel (``discretiser`` given: the
    point mass) or a :class:`NetRewardModel` (a gymnasium task)."""
    if discretiser is not None:
        return reward_model_from_net(net, discretiser, algorithm=algorithm, horizon=horizon,
                                     task=task, metadata=metadata)
    return NetRewardModel.from_net(net, algorithm=algorithm, task=task, obs_dim=obs_dim,
                                   horizon=horizon, net_file=net_file, metadata=metadata)


def learn_adversarial(algorithm: str, arrays: dict, *, horizon: int, env_fn, config: AdversarialConfig,
                      discretiser=None, task_name: str, checkpoint: str = "", resume: bool = False,
                      checkpoint_every: int = 0, progress=None, should_stop=None, net_output: str = "",
                      plot_output: str = "", policy_output: str = "", metadata: dict | None = None,
                      snapshot_at: Sequence[int] = (), reward_mean: bool = False,
                      info: Callable[[str], None] = log.info) -> AdversarialLearnResult:
    """Demonstrations from transition ``arrays`` (``state``, ``raw_action`` or ``action``,
    ``next_state``, ``episode_id``, ``step``) -> a trained run -> the grid reward model
    (``discretiser`` given: the point mass) or a :class:`NetRewardModel` (``discretiser``
    None: a gymnasium task, whose reward is the net on the full observation).

    With ``resume`` and an existing ``checkpoint`` the run continues from it up to
    ``config.iterations`` (a checkpoint of another algorithm, reward net or demonstration
    set raises ValueError).  The net (safetensors, :func:`~mce_irl_ros.core.reward_nets.save_reward_net`)
    the loss curves (PNG) and the generator's policy (``policy_output``,
    :func:`~mce_irl_ros.learning.generators_sb3.save_policy`: what the demonstrator's
    ``policy: sb3`` acts with) are written when paths are given; checkpoints go to ``checkpoint``
    every ``checkpoint_every`` iterations and at the end.

    ``snapshot_at`` (iterations) saves the reward net at those iterations and at the end to
    :func:`snapshot_path` files beside ``net_output`` (required then).  With ``reward_mean``
    the published reward is the :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` of
    those snapshots and the final net, each standardised on the demonstrations' states
    (docs/adversarial.md, "The mean of a run's snapshots"); ``net_output`` then holds that
    mean (self-contained), the final net alone its ``.it<iterations>`` snapshot.
    """
    import os

    from mce_irl_ros.core.reward_nets import MeanRewardNet, save_reward_net

    t0 = time.perf_counter()
    snapshot_at = check_snapshot_at(snapshot_at, config.iterations, mean=reward_mean)
    if snapshot_at and not net_output:
        raise ValueError("snapshot_at needs net_output: the snapshots are saved beside it")
    for p in (net_output, plot_output, policy_output, checkpoint):
        if p:
            os.makedirs(os.path.dirname(os.path.abspath(p)), exist_ok=True)
    acts = arrays.get("raw_action", arrays.get("action"))
    demos, dinfo = rollouts_from_transitions(arrays["state"], acts, arrays["next_state"],
                                             arrays["episode_id"], arrays["step"], horizon)
    info(f"{algorithm}: {dinfo['n_episodes']} demonstration episodes of {horizon} steps from "
         f"{dinfo['n_transitions']} transitions (dropped {dinfo['dropped_episodes']})")
    run = AdversarialRun(algorithm, demos, env_fn, config, env_name=task_name)
    fingerprint = demonstrations_fingerprint(demos)

    def save_snapshot(it: int) -> str:
        path = snapshot_path(net_output, it)
        save_reward_net(path, run.net, metadata={
            "algorithm": algorithm, "task": task_name, "iteration": str(int(it)),
            "env_steps": str(int(run.env_steps)), "demonstrations": fingerprint})
        info(f"{algorithm}: saved the reward net of iteration {it} ({run.env_steps} environment steps) "
             f"to {path}")
        return path
    resumed = 0
    if checkpoint and resume and os.path.exists(checkpoint):
        st = run.load_checkpoint(checkpoint)
        resumed = int(st["iteration"])
        info(f"{algorithm}: resumed from checkpoint {checkpoint} at iteration {resumed} "
             f"({run.env_steps} environment steps)")
    if run.iteration < config.iterations:
        info(f"{algorithm}: training iterations {run.iteration + 1}..{config.iterations} "
             f"({config.gen_episodes} generator episodes x {horizon} steps each, {config.generator.upper()} "
             f"generator)")

        def on_iter(it, last):
            if checkpoint_every and plot_output and it % checkpoint_every == 0:
                try:
                    plot_history(run.history, plot_output, title=f"{algorithm} (iteration {it})")
                except Exception as exc:  # plotting must never stop learning
                    info(f"cannot write the loss curves {plot_output}: {exc}")
            if it in snapshot_at:
                save_snapshot(it)
            if progress is not None:
                progress(it, last)
        run.train(progress=on_iter, checkpoint_path=checkpoint or None, checkpoint_every=checkpoint_every,
                  should_stop=should_stop)
    meta = {"algorithm": algorithm, "config": config.to_json(), "iterations": run.iteration,
            "env_steps": run.env_steps, "train_seconds": round(run.seconds, 3),
            "n_demonstrations": demos.n_episodes, "n_transitions": dinfo["n_transitions"],
            "dropped_episodes": dinfo["dropped_episodes"], "resumed_from_iteration": resumed,
            "reward": ("reward_test on the grid (AIRL: g) at the cell centres, velocity 0"
                       if discretiser is not None else
                       "reward_test (AIRL: g) of the net in net_file, on the full observation"),
            "net_file": net_output or "",
            "history": {k: [float(x) for x in v] for k, v in run.history.items()
                        if k in ("disc_loss", "loss", "disc_acc_expert", "disc_acc_gen",
                                 "gen_objective", "gen_entropy", "env_steps")}}
    meta.update(metadata or {})
    obs_dim = int(np.prod(demos.obs.shape[2:]))
    net, snaps = run.net, []
    if snapshot_at and run.iteration >= config.iterations:   # a run cut short keeps what it saved
        snaps = [snapshot_path(net_output, it) for it in snapshot_at] + [save_snapshot(run.iteration)]
        meta["snapshots"] = {"iterations": list(snapshot_at) + [run.iteration], "files": snaps}
        if reward_mean:
            members = [_load_snapshot(p, fingerprint, algorithm) for p in snaps[:-1]] + [run.net]
            states = demos.obs.reshape(-1, obs_dim)   # s_0 .. s_{L-1}
            net = MeanRewardNet.standardised(members, states.detach().cpu().numpy())
            meta["reward"] = ("the mean of the snapshots' reward_test (AIRL: g), each standardised "
                              "by its mean / std on the demonstrations' states")
            meta["snapshots"].update(shift=net.shift.tolist(), scale=net.scale.tolist())
            info(f"{algorithm}: the published reward is the standardised mean of the {len(snaps)} "
                 f"snapshots (iterations {meta['snapshots']['iterations']}; their std on the "
                 f"demonstrations' states {[round(x, 4) for x in net.scale.tolist()]})")
    model = _learned_model(net, discretiser, algorithm=algorithm, task=task_name, obs_dim=obs_dim,
                           horizon=horizon, net_file=net_output, metadata=meta)
    if net_output:
        save_reward_net(net_output, net, metadata={"reward_model_id": model.reward_model_id,
                                                   "algorithm": algorithm, "task": task_name,
                                                   "horizon": str(int(horizon))})
    if policy_output:
        from mce_irl_ros.learning.generators_sb3 import save_policy

        save_policy(policy_output, run.generator, metadata={
            "reward_model_id": model.reward_model_id, "algorithm": algorithm, "task": task_name,
            "iterations": run.iteration, "env_steps": run.env_steps})
    if plot_output and run.history:
        plot_history(run.history, plot_output, title=f"{algorithm}: {run.iteration} iterations, "
                     f"{run.env_steps} environment steps")
    return AdversarialLearnResult(model, run, time.perf_counter() - t0, resumed, net_output, plot_output,
                                  policy_output, dinfo, net, snaps)


# ----------------------------------------------------------------------------- the mean of K seeds' runs
def seed_path(path: str, seed: int) -> str:
    """Where :func:`learn_adversarial_seeds` keeps the run of ``seed`` for an output ``path``:
    ``<path without its extension>.seed<seed><extension>`` (``runs/s.net.safetensors`` ->
    ``runs/s.net.seed24.safetensors``; ``''`` stays ``''``)."""
    if not path:
        return ""
    for ext in (".safetensors", ".png"):
        if path.endswith(ext):
            return f"{path[:-len(ext)]}.seed{int(seed)}{ext}"
    return f"{path}.seed{int(seed)}"


def set_torch_threads(n: int) -> int:
    """Torch's intra-op threads for training: ``n`` (>= 1); 0 leaves torch's setting as it is
    (its default, one per core, unless this process set another). Returns the count in use.
    With more than one thread torch splits its sums across them, so float results, and over
    an adversarial run the learned net, depend on the thread count: one thread gives the same
    net on every machine (the benchmarks' setting)."""
    import torch

    if n < 0:
        raise ValueError(f"torch threads must be >= 0 (0 = torch's default), got {n}")
    if n:
        torch.set_num_threads(int(n))
    return torch.get_num_threads()


def check_seeds(seeds: Sequence[int]) -> tuple[int, ...]:
    """``seeds`` as a tuple of two or more distinct integers >= 0 (ValueError naming the bad entry)."""
    out = []
    for s in seeds or ():
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or int(s) < 0:
            raise ValueError(f"seeds: {s!r} is not a seed (an integer >= 0)")
        out.append(int(s))
    if len(out) < 2:
        raise ValueError(f"seeds: {out} has {len(out)} seed; the mean of several runs needs two or more")
    if len(set(out)) != len(out):
        raise ValueError(f"seeds: repeated seeds in {out}")
    return tuple(out)


def learn_adversarial_seeds(algorithm: str, arrays: dict, *, seeds: Sequence[int], horizon: int, env_fn,
                            config: AdversarialConfig, discretiser=None, task_name: str,
                            checkpoint: str = "", resume: bool = False, checkpoint_every: int = 0,
                            progress=None, should_stop=None, net_output: str = "", plot_output: str = "",
                            policy_output: str = "", metadata: dict | None = None,
                            info: Callable[[str], None] = log.info) -> AdversarialLearnResult:
    """One :func:`learn_adversarial` run per seed of ``seeds`` (``config.seed`` replaced), one
    after another, then the published reward: the
    :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` of their final nets, each
    standardised by its mean / std on the demonstrations' states (what the ``reward_mean`` tool
    writes from K learner runs; docs/adversarial.md, "The mean of several seeds' rewards").

    Each run keeps its own files at :func:`seed_path` of ``net_output``, ``plot_output``,
    ``policy_output`` and ``checkpoint`` (so ``resume`` continues each run from its own
    checkpoint, and a finished run is not trained again); ``net_output`` holds the mean.
    ``progress(seed, iteration, last)`` is called as the runs train.  If ``should_stop`` ends a
    run early, the result is that run's, with no mean (``net`` is None).
    """
    from mce_irl_ros.core.reward_nets import MeanRewardNet, save_reward_net

    t0 = time.perf_counter()
    seeds = check_seeds(seeds)
    results = []
    for k, seed in enumerate(seeds, 1):
        info(f"{algorithm}: run {k} of {len(seeds)} of the mean, seed {seed}")
        res = learn_adversarial(
            algorithm, arrays, horizon=horizon, env_fn=env_fn,
            config=replace(config, seed=int(seed)), discretiser=discretiser, task_name=task_name,
            checkpoint=seed_path(checkpoint, seed), resume=resume, checkpoint_every=checkpoint_every,
            progress=None if progress is None else (lambda it, last, s=seed: progress(s, it, last)),
            should_stop=should_stop, net_output=seed_path(net_output, seed),
            plot_output=seed_path(plot_output, seed), policy_output=seed_path(policy_output, seed),
            metadata=dict(metadata or {}, seed=int(seed)), info=info)
        if res.run.iteration < config.iterations:   # stopped: no mean of unfinished runs
            res.seconds = time.perf_counter() - t0
            res.net = None
            return res
        results.append(res)
    first = results[0]
    obs_dim = int(np.prod(first.run.demos.obs.shape[2:]))
    states = first.run.demos.obs.reshape(-1, obs_dim).detach().cpu().numpy()
    net = MeanRewardNet.standardised([r.net.eval() for r in results], states)
    files = [r.net_path for r in results]
    meta = {"algorithm": algorithm, "config": config.to_json(), "seeds": list(seeds),
            "reward": ("the mean of the seeds' final reward_test (AIRL: g), each standardised by its "
                       "mean / std on the demonstrations' states"),
            "members": [{"seed": s, "net_file": f, "iterations": r.run.iteration, "env_steps": r.run.env_steps,
                         "reward_model_id": r.model.reward_model_id} for s, f, r in zip(seeds, files, results)],
            "shift": net.shift.tolist(), "scale": net.scale.tolist(),
            "iterations": sum(r.run.iteration for r in results),
            "env_steps": sum(r.run.env_steps for r in results), "net_file": net_output or ""}
    meta.update(metadata or {})
    info(f"{algorithm}: the published reward is the standardised mean of {len(seeds)} runs' rewards "
         f"(seeds {list(seeds)}; their std on the demonstrations' states "
         f"{[round(x, 4) for x in net.scale.tolist()]})")
    model = _learned_model(net, discretiser, algorithm=algorithm, task=task_name, obs_dim=obs_dim,
                           horizon=horizon, net_file=net_output, metadata=meta)
    if net_output:   # its folder: made by the first run, whose files sit beside it (seed_path)
        save_reward_net(net_output, net, metadata={
            "reward_model_id": model.reward_model_id, "algorithm": algorithm, "task": task_name,
            "horizon": str(int(horizon)), "seeds": json.dumps(list(seeds)),
            "members": json.dumps(files), "shift": json.dumps(net.shift.tolist()),
            "scale": json.dumps(net.scale.tolist())})
    last = results[-1]
    return AdversarialLearnResult(model, last.run, time.perf_counter() - t0, first.resumed_from, net_output,
                                  "", "", first.demos_info, net, [], member_paths=files)
