"""Hyper-parameters of an adversarial run (AIRL / GCL / GAN-GCL) and their defaults, in one place.

:class:`AdversarialConfig` is the config dataclass of every adversarial algorithm of the
registry (:mod:`mce_irl_ros.learning.registry`); its field defaults are the library's.  The
learner's defaults differ by task: :data:`TASK_DEFAULTS` holds them (the point-mass and the
seals benchmark settings, docs/benchmarks.md) and :func:`learner_defaults` merges the two, so
the learner's parameter defaults, descriptions and config files all read this one table.
Also here: the checks of the run-shaping settings (``seeds``, ``snapshot_at``) and the file
names they produce (:func:`seed_path`, :func:`snapshot_path`), and torch's thread count.
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

__all__ = ["AdversarialConfig", "TASK_DEFAULTS", "ADVERSARIAL_DEFAULTS", "learner_defaults",
           "reward_columns", "check_seeds", "check_snapshot_at", "seed_path", "snapshot_path",
           "set_torch_threads", "task_kind"]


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



#: The learner's defaults of the adversarial settings that differ between the point mass and
#: a gymnasium task (the point-mass and the seals benchmark settings, docs/benchmarks.md). A
#: gymnasium task's are the best configuration the benchmark tested on seals/Swimmer-v1:
#: 8 discriminator steps and a buffer of 500 past generator episodes (0.95 +- 0.02 of the
#: expert for a PPO retrained on the reward, six seeds fixed in advance); Hopper's tested
#: configuration is config/learner_airl_hopper.yaml.  ``reward_inputs`` 'position' means
#: ``reward_obs_indices=(0, 1)`` (the point mass's x, y), 'state' the whole observation.
TASK_DEFAULTS: dict[str, dict] = {
    "point_mass": {"gen_episodes": 16, "gen_lr": 1e-3, "disc_steps": 16, "replay_episodes": 1000,
                   "reward_inputs": "position", "normalize_obs": False, "reward_input_norm": False},
    "gym": {"gen_episodes": 4, "gen_lr": 3e-4, "disc_steps": 8, "replay_episodes": 500,
            "reward_inputs": "state", "normalize_obs": True, "reward_input_norm": False},
}
#: the name the learner and tests/test_config_files.py know it by
ADVERSARIAL_DEFAULTS = TASK_DEFAULTS
#: The learner's defaults of the other adversarial settings (same for every task).
_LEARNER_COMMON = {"replay_fraction": 0.5, "seed": 0, "snapshot_at": [], "seeds": [],
                   "reward_obs_exclude": []}


def task_kind(gym: bool) -> str:
    return "gym" if gym else "point_mass"


def learner_defaults(gym: bool) -> dict:
    """Every adversarial setting's learner default for a gymnasium task (``gym``) or the point
    mass: the :class:`AdversarialConfig` field defaults, overridden by :data:`TASK_DEFAULTS`
    (``disc_batch_size`` None shown as 0 = all, ``hidden`` as a list)."""
    d = AdversarialConfig()
    out = {f.name: getattr(d, f.name) for f in fields(AdversarialConfig)}
    out["hidden"] = list(d.hidden)
    out["disc_batch_size"] = d.disc_batch_size or 0
    out.update(_LEARNER_COMMON)
    out.update(TASK_DEFAULTS[task_kind(gym)])
    return out


def snapshot_path(net_output: str, iteration: int) -> str:
    """Where :func:`~mce_irl_ros.learning.adversarial.learn.learn_adversarial` saves the reward
    net of ``iteration``: ``<net_output without .safetensors>.it<iteration>.safetensors``."""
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


