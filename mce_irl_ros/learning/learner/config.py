"""The learner's settings: its parameter values checked together and turned into what a learn
needs (no rclpy).

The node declares its parameters (types and ranges, ``nodes/learner.py``'s ``PARAMS``) and
hands the values to :meth:`LearnerSettings.from_params`, which makes the checks that involve
the algorithm, the task or several parameters at once and derives the rest: the registry
entry of ``algorithm``, the tabular :class:`~mce_irl_ros.learning.pipeline.TabularConfig` or
the :class:`~mce_irl_ros.learning.adversarial.config.AdversarialConfig`, the output file names.
A refused combination is a :class:`SettingsError` naming the parameter (the node exits 2).
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mce_irl_ros.learning import registry
from mce_irl_ros.learning.adversarial.config import (
    AdversarialConfig,
    check_seeds,
    check_snapshot_at,
)

if TYPE_CHECKING:
    from mce_irl_ros.learning.pipeline import TabularConfig

__all__ = ["SettingsError", "LearnerSettings", "DEFAULT_OUTPUT_NAME", "check_algorithm",
           "algorithm_description"]

DEFAULT_OUTPUT_NAME = "reward_model.safetensors"


class SettingsError(ValueError):
    """A parameter value or combination the learner refuses at start-up (exit 2)."""


def algorithm_description() -> str:
    """The ``algorithm`` parameter's description, from the registry."""
    return ("IRL algorithm, one of the registry's: " + registry.describe(registry.TABULAR)
            + "; or a neural reward learned with a stable-baselines3 generator: "
            + registry.describe(registry.ADVERSARIAL) + ".")


def check_algorithm(name: Any) -> registry.Algorithm:
    """The registry entry of the ``algorithm`` parameter (its name or label, any case)."""
    a = registry.lookup(str(name))
    if a is None:
        raise SettingsError(f"parameter 'algorithm': unknown IRL algorithm {name!r}: supported "
                            f"are {sorted(registry.names())} ({registry.describe()})")
    return a


def _ints(v: Any) -> bool:
    return all(isinstance(x, int) and not isinstance(x, bool) for x in v)


@dataclass
class LearnerSettings:
    """Every learner parameter (by its parameter name, except where noted) and what follows."""

    task: str
    gym: bool
    algo: registry.Algorithm
    values: dict                                   # the parameter values as declared
    bins: tuple[int, ...] = (12, 12)               # grid_bins
    output: str = ""
    net_output: str = ""
    plot: str = ""
    policy_output: str = ""
    seeds: tuple[int, ...] = ()
    snapshot_at: tuple[int, ...] = ()
    tabular: TabularConfig | None = None
    adversarial: AdversarialConfig | None = None

    # ---- the parameters the learner reads by name
    def __getattr__(self, name: str) -> Any:
        values = self.__dict__.get("values")
        if values is not None and name in values:
            return values[name]
        raise AttributeError(name)

    @property
    def algorithm(self) -> str:
        return self.algo.name

    @property
    def neural(self) -> bool:
        return not self.algo.tabular

    @property
    def reward_mean(self) -> bool:
        return bool(self.values["reward_mean_of_snapshots"])

    @property
    def relearn_every(self) -> int:
        return int(self.values["relearn_every_episodes"])

    @property
    def max_live(self) -> int:
        return int(self.values["max_live_transitions"])

    # ---- checks
    @classmethod
    def from_params(cls, values: Mapping[str, Any], *, gym: bool) -> LearnerSettings:
        v = dict(values)
        task = v["task"]
        algo = check_algorithm(v["algorithm"])
        if gym and algo.tabular and not v["reward_net"]:
            raise SettingsError(f"parameter 'algorithm': {algo.name!r} learns a tabular reward "
                                f"on the point-mass grid; task {task!r} has continuous states: use "
                                f"{', '.join(registry.names(registry.ADVERSARIAL)[:-1])} or "
                                f"{registry.names(registry.ADVERSARIAL)[-1]}")
        bins = v["grid_bins"]
        if len(bins) != 2 or not _ints(bins) or any(b < 1 for b in bins):
            raise SettingsError(f"parameter 'grid_bins' must be two positive integers, got {bins!r}")
        s = cls(task, gym, algo, v, bins=tuple(int(b) for b in bins), output=v["output"],
                net_output=v["net_output"], plot=v["plot"], policy_output=v["policy_output"])
        if algo.tabular:   # (the pipeline imports the core: not before the node exists)
            from mce_irl_ros.learning.pipeline import TabularConfig

            s.tabular = TabularConfig(features=v["features"], method=v["method"] or None,
                                      max_iter=v["max_iter"], gap_tol=v["gap_tol"], l2=v["l2"])
        else:
            s._check_adversarial()
        s._check_inputs()
        return s

    def _check_adversarial(self) -> None:
        v, algo = self.values, self.algo
        hidden, excl = v["hidden"], v["reward_obs_exclude"]
        if isinstance(hidden, bool) or not hidden or not _ints(hidden) or min(hidden) <= 0:
            raise SettingsError(f"parameter 'hidden' must be positive integers, got {hidden!r}")
        if v["reward_input_norm"] and not algo.accepts("reward_input_norm"):
            raise SettingsError(f"parameter 'reward_input_norm' is an airl option (its "
                                f"discriminator steps update the statistics), not "
                                f"{algo.name}'s")
        if excl and not (_ints(excl) and min(excl) >= 0):
            raise SettingsError(f"parameter 'reward_obs_exclude' must be column indices >= 0, "
                                f"got {excl!r}")
        if excl and v["reward_inputs"] == "position":
            raise SettingsError("parameter 'reward_obs_exclude' is for reward_inputs:=state "
                                "('position' already gives g the point mass's x, y alone)")
        if self.gym and v["reward_inputs"] == "position":
            raise SettingsError("parameter 'reward_inputs': 'position' is the point mass's (x, y); "
                                "a gymnasium task's reward net sees the whole observation ('state')")
        if v["seeds"]:
            try:
                self.seeds = check_seeds(v["seeds"])
            except ValueError as exc:
                raise SettingsError(f"parameter 'seeds': {exc}") from None
            if v["snapshot_at"] or self.reward_mean:
                raise SettingsError("parameter 'seeds': the mean of several seeds' runs is not "
                                    "combined with snapshot_at / reward_mean_of_snapshots; give "
                                    "one or the other")
        try:
            self.snapshot_at = check_snapshot_at(v["snapshot_at"], v["iterations"],
                                                 mean=self.reward_mean)
        except ValueError as exc:
            raise SettingsError(f"parameter 'snapshot_at' / 'reward_mean_of_snapshots': "
                                f"{exc}") from None
        replay = v["replay_episodes"] if algo.accepts("replay") else 0
        try:
            self.adversarial = AdversarialConfig(
                iterations=v["iterations"], generator=v["generator"],
                gen_episodes=v["gen_episodes"], n_envs=v["n_envs"], disc_steps=v["disc_steps"],
                disc_batch_size=v["disc_batch_size"] or None, disc_lr=v["disc_lr"],
                gen_lr=v["gen_lr"], discount=v["discount"], hidden=tuple(hidden),
                normalize_obs=v["normalize_obs"],
                reward_obs_indices=(0, 1) if v["reward_inputs"] == "position" else None,
                seed=v["seed"], replay_episodes=replay,
                replay_fraction=v["replay_fraction"] if replay else None,
                reward_input_norm=bool(v["reward_input_norm"]),
                reward_obs_exclude=excl or None)
        except ValueError as exc:
            raise SettingsError(f"bad {algo.name} parameters: {exc}") from None

    def _check_inputs(self) -> None:
        v = self.values
        bags, live, served, ck = v["bags"], v["live"], v["reward_net"], v["checkpoint"]
        if v["resume"] and not ck:
            raise SettingsError("parameter 'resume' is true but 'checkpoint' is empty")
        if served and (bags or live or ck):
            given = [k for k, x in (("bags", bags), ("live", live), ("checkpoint", ck)) if x]
            raise SettingsError(f"parameter 'reward_net': serving {served!r} learns nothing, "
                                f"but {' and '.join(given)} asked for learning; give one or "
                                "the other")
        if self.neural and live:
            raise SettingsError(f"algorithm {self.algorithm!r} learns from bags only (live:=true "
                                f"is for {' / '.join(registry.names(registry.TABULAR))}); live "
                                "transitions still get reward estimates")
        if not bags and not live and not served:
            raise SettingsError("nothing to learn from: give bags:=[...] and/or live:=true "
                                "(or reward_net:=<file> to serve a saved net)")
        for b in bags:
            if os.path.islink(b) and not os.path.exists(b):
                raise SettingsError(f"parameter 'bags': {b!r} is a symbolic link that does not "
                                    "resolve (dangling, or a loop)")
            if not os.path.exists(b):
                raise SettingsError(f"parameter 'bags': {b!r} does not exist")
        if not self.output and bags:
            self.output = str(Path(bags[0]) / DEFAULT_OUTPUT_NAME)
        if self.neural and self.output:
            stem = self.output[:-len(".safetensors")] if self.output.endswith(".safetensors") \
                else self.output
            self.net_output = self.net_output or f"{stem}.net.safetensors"
            self.plot = self.plot or f"{stem}.curves.png"
            self.policy_output = self.policy_output or f"{stem}.policy.safetensors"
        if self.gym:   # no grid model to write: the net file is the reward
            self.output = ""
