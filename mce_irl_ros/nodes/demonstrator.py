"""demonstrator: the expert that generates the demonstrations.

At start-up it builds the discretised model of the task (``tasks.estimate_transitions``:
T(s'|s,a) on the position grid, simulated with the MJCF physics) and runs soft value
iteration with the TRUE reward (``core.soft_value_iteration``, finite horizon =
``episode_length``, so the policy is time-indexed). On each ``observation`` it publishes the
``action`` for (cell(observation), step): sampled from the soft-optimal policy
pi_t(a|s), or its argmax with ``greedy``. ``policy: random`` publishes uniform random actions
instead (the normalisation baseline).

Malformed observations (wrong length, NaN/inf, too large, a stamp older than the last one of
the episode, a step below the episode's latest, a step > 0 of a forgotten older episode) are
counted, logged (throttled) and dropped. A repeated (episode_id, step) is the simulator asking
again (its action timed out): it is answered again with the same action
(``observations_repeated``).

The planning and the policies are :mod:`mce_irl_ros.learning.execution` (no rclpy).

    demonstrator --ros-args -p seed:=1 -p greedy:=false --params-file config/demonstrator.yaml
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mce_irl_ros.ros.dds import wait_matched
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.qos import QOS_DATA
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, NodeBase, make_task, run
from mce_irl_ros.tasks import registry

_SEED_MAX = 2**63 - 1

PARAMS = ParamSpec("demonstrator", [
    Param("task", registry.DEFAULT_TASK, "The simulator's task: a task of the registry "
          "('point_mass') or a gymnasium env id (then policy 'sb3' or 'random')."),
    Param("policy", "expert", "'expert': the soft-optimal policy of the true reward (a task "
          "with a position grid); 'random': uniform random actions (baseline); 'sb3': a "
          "stable-baselines3 policy file (sb3_policy) acting with continuous commands.",
          choices=("expert", "random", "sb3")),
    Param("greedy", False, "Expert: take argmax_a pi_t(a|s) instead of sampling (sb3: the "
          "policy's deterministic action)."),
    Param("sb3_policy", "", "policy 'sb3': the policy file (safetensors, written by "
          "learning.sb3.policy.save_policy; e.g. an RL expert trained on the true reward)."),
    Param("seed", 0, "Seed of the action sampler (-1 = OS entropy).", minimum=-1,
          maximum=_SEED_MAX),
    Param("model_path", "", "MJCF model of the task ('' = packaged); must be the simulator's."),
    Param("episode_length", 50, "Planning horizon H = the simulator's episode_length (steps >= "
          "H use the last policy).", minimum=1, maximum=1_000_000),
    Param("grid_bins", [], "Position grid bins per axis ([] = the task's default grid)."),
    Param("grid_low", [], "Grid lower corner ([] = the task's default grid)."),
    Param("grid_high", [], "Grid upper corner ([] = the task's default grid)."),
    Param("samples_per_pair", 32, "Simulated samples per (cell, action) for the transition "
          "estimate.", minimum=1, maximum=1_000_000),
    Param("model_seed", 0, "Seed of the transition estimate.", minimum=0, maximum=_SEED_MAX),
    Param("match_timeout_s", 1.0, "Before publishing an action while a discovered 'action' "
          "subscriber is not matched yet, wait up to this long for it (so a recorder, also a "
          "restarted one, misses no action). 0 = never wait.", minimum=0.0, maximum=3600.0),
    Param("reward_scale", 1.0, "Inverse temperature: plan with reward_scale * r (larger = "
          "closer to optimal).", minimum=0.0, exclusive_minimum=True, maximum=1.0e6),
])


def _import_logic() -> None:
    """The planning and the conversions (scipy through the task code), imported once the rclpy
    node exists, so that it is discoverable first (issue #31). Its topics still come after the
    expert: the simulator starts stepping when they are matched."""
    global conv, ex
    from mce_irl_ros.learning import execution as ex
    from mce_irl_ros.ros import conversions as conv


class Demonstrator(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("demonstrator", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.declare_params(PARAMS)
        _import_logic()
        self.task_name, self.policy_kind, self.greedy = p.task, p.policy, p.greedy
        self.sb3_policy, self.seed, self.match_timeout_s = p.sb3_policy, p.seed, p.match_timeout_s
        self.episode_length = p.episode_length
        definition = registry.get(self.task_name)
        if self.policy_kind == "expert" and not definition.has_grid:
            raise ConfigError(f"policy 'expert' plans on a task's position grid; for task "
                              f"{self.task_name!r} use policy 'sb3' (a trained expert) or 'random'")
        # a gymnasium task is built for its spaces only (the dims the policy and messages have)
        self.task = make_task(self.task_name, p.model_path, self.episode_length)
        self.n_actions = self.task.n_actions
        self.obs_dim, self.action_dim = self.task.obs_dim, self.task.action_dim
        self.rng = np.random.default_rng(None if self.seed < 0 else self.seed)
        self.expert: ex.ExpertPolicy | None = None
        self.sb3 = None
        if self.policy_kind == "expert":
            self._build_expert(definition, p)
        elif self.policy_kind == "sb3":
            self._load_sb3()

        from mce_irl_interfaces.msg import Action, Observation

        self.pub_action = self.create_publisher(Action, "action", QOS_DATA)
        self.sub_obs = self.create_subscription(Observation, "observation", self._on_observation,
                                                QOS_DATA)
        self._m_action = Action()
        self.drops = DropCounter(self, "observation")
        self.guard = conv.SequenceGuard("observation", restart_on_step0=True)
        self.answers = ex.AnswerCache(256)        # (episode_id, step) -> action, recent only
        self._gave_up_at = -1                     # discovered 'action' subscribers at a timeout
        self.observations = 0
        self.observations_repeated = 0
        self.actions_published = 0
        self.action_counts = np.zeros(self.n_actions, dtype=np.int64)
        self.get_logger().info(f"ready: policy={self.policy_kind}"
                               + ("" if self.policy_kind == "random" else
                                  f" ({'greedy' if self.greedy else 'sampled'})"))

    def _build_expert(self, definition: registry.TaskDefinition, p: Any) -> None:
        g = definition.grid
        grid = {"grid_bins": p.grid_bins or list(g.bins), "grid_low": p.grid_low or list(g.low),
                "grid_high": p.grid_high or list(g.high)}
        for name, v in grid.items():
            if len(v) != g.dim:
                raise ConfigError(f"parameter {name!r} must have {g.dim} entries, got {v!r}")
        try:
            disc = definition.make_discretiser(grid["grid_low"], grid["grid_high"],
                                               grid["grid_bins"])
        except ValueError as exc:
            raise ConfigError(f"bad grid parameters: {exc}") from None
        e = self.expert = ex.ExpertPolicy(self.task, disc, horizon=self.episode_length,
                                          samples_per_pair=p.samples_per_pair,
                                          model_seed=p.model_seed, reward_scale=p.reward_scale)
        self.get_logger().info(
            f"expert: {disc.n_states} cells x {self.n_actions} actions, H={e.H}; "
            f"T estimated in {e.seconds[0]:.2f} s, soft VI in {e.seconds[1]:.3f} s; "
            f"soft value of the start distribution {e.start_value:.3f}")

    def _load_sb3(self) -> None:
        if not self.sb3_policy:
            raise ConfigError("policy 'sb3' needs the parameter 'sb3_policy' (a policy file)")
        from mce_irl_ros.learning.sb3.generator import load_policy

        try:
            self.sb3 = load_policy(self.sb3_policy, seed=None if self.seed < 0 else self.seed)
        except FileNotFoundError:
            raise ConfigError(f"parameter 'sb3_policy': {self.sb3_policy!r} does not exist") from None
        except (ValueError, OSError) as exc:
            raise ConfigError(f"parameter 'sb3_policy': {exc}") from None
        if self.sb3.obs_shape != (self.obs_dim,) or self.sb3.act_dim != self.action_dim:
            raise ConfigError(f"parameter 'sb3_policy': {self.sb3_policy!r} acts on observations of "
                              f"shape {self.sb3.obs_shape} with {self.sb3.act_dim} actions; task "
                              f"{self.task_name!r} has ({self.obs_dim},) and {self.action_dim}")
        self.get_logger().info(f"sb3 policy {self.sb3_policy} ({self.sb3.algo}, "
                               f"{'deterministic' if self.greedy else 'sampled'})")

    def act(self, observation: np.ndarray, step: int):
        """The action for an observation at ``step``: a discrete index, or (``policy: sb3``, a
        gymnasium task's 'random') a continuous command in ``[-1, 1]^action_dim``."""
        if self.sb3 is not None:
            a = self.sb3.act(np.asarray(observation, dtype=np.float64), deterministic=self.greedy)[0]
            return np.clip(a, -1.0, 1.0)
        if self.expert is None:
            return ex.random_action(self.rng, self.n_actions, self.action_dim)
        return self.expert.action(observation, step, self.rng, self.greedy)

    def _on_observation(self, msg: Any) -> None:
        self.observations += 1
        try:
            o = conv.observation_from_msg(msg, dim=self.obs_dim)
            seq = self.guard.check(o.episode_id, o.step, o.stamp_ns)
        except conv.ConversionError as exc:
            self.drops.drop(exc.reason, f"{exc} (episode {msg.episode_id}, step {msg.step})")
            return
        key = (o.episode_id, o.step)
        if seq == conv.REPEAT:
            self.observations_repeated += 1
        elif seq == conv.RESTART:
            self.answers.clear()
        if self.match_timeout_s > 0:
            # every discovered 'action' subscriber (a recorder, also one restarted mid-episode)
            # must be matched before we publish, or it never gets this action (VOLATILE).
            # The check is one graph count (~6 us); after a timeout we wait again only once
            # the number of discovered subscribers changes (one that never matches -- an
            # incompatible QoS -- costs one timeout, not one per step).
            known = self.count_subscribers(self.pub_action.topic_name)
            if known > self.pub_action.get_subscription_count() and known != self._gave_up_at:
                if wait_matched(self, self.pub_action, self.match_timeout_s):
                    self._gave_up_at = -1
                else:
                    self._gave_up_at = known
                    self.get_logger().warning("not every 'action' subscriber is matched after "
                                              f"{self.match_timeout_s:g} s; publishing anyway",
                                              throttle_duration_sec=10.0)
        a = self.answers.get(key) if seq == conv.REPEAT else None
        if a is None:
            a = self.act(o.observation, o.step)
            self.answers.put(key, a)
        conv.action_msg(a, o.episode_id, o.step, stamp_ns=self.now_ns(),
                        frame_id=msg.header.frame_id, msg=self._m_action,
                        n_actions=self.n_actions, action_dim=self.action_dim)
        self.pub_action.publish(self._m_action)
        self.actions_published += 1
        if self.sb3 is None and self.n_actions:
            self.action_counts[a] += 1

    def summary(self) -> dict:
        names = self.task.action_names
        return {"node": "demonstrator", "policy": self.policy_kind, "greedy": self.greedy,
                "observations": self.observations, "actions_published": self.actions_published,
                "observations_repeated": self.observations_repeated,
                "observations_dropped": self.drops.total, "dropped": self.drops.as_dict(),
                "action_histogram": {names[i]: int(c)
                                     for i, c in enumerate(self.action_counts) if c}}


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``demonstrator [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Demonstrator(context=ctx), args, prog="demonstrator")


if __name__ == "__main__":
    raise SystemExit(main())
