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

    demonstrator --ros-args -p seed:=1 -p greedy:=false --params-file config/demonstrator.yaml
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.runtime import (
    QOS_DATA,
    ConfigError,
    DropCounter,
    NodeBase,
    make_task,
    run,
    wait_matched,
)


class Demonstrator(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("demonstrator", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.param
        self.task_name = p("task", "point_mass", "The simulator's task: 'point_mass' or a "
                           "gymnasium env id (then policy 'sb3' or 'random').")
        self.policy_kind = p("policy", "expert", "'expert': the soft-optimal policy of the true "
                             "reward; 'random': uniform random actions (baseline); 'sb3': a "
                             "stable-baselines3 policy file (sb3_policy) acting with continuous "
                             "[vx, vy] commands.", choices=("expert", "random", "sb3"))
        self.greedy = p("greedy", False, "Expert: take argmax_a pi_t(a|s) instead of sampling "
                        "(sb3: the policy's deterministic action).")
        self.sb3_policy = p("sb3_policy", "", "policy 'sb3': the policy file (safetensors, "
                            "written by core.generators_sb3.save_policy; e.g. an RL expert "
                            "trained on the true reward).")
        self.seed = p("seed", 0, "Seed of the action sampler (-1 = OS entropy).", minimum=-1)
        model_path = p("model_path", "", "MJCF model of the task ('' = packaged); must be the "
                       "simulator's.")
        self.episode_length = p("episode_length", 50, "Planning horizon H = the simulator's "
                                "episode_length (steps >= H use the last policy).", minimum=1)
        self.grid_bins = p("grid_bins", [12, 12], "Position grid bins [nx, ny].")
        self.grid_low = p("grid_low", [-1.0, -1.0], "Grid lower corner [x, y].")
        self.grid_high = p("grid_high", [1.0, 1.0], "Grid upper corner [x, y].")
        self.samples_per_pair = p("samples_per_pair", 32, "Simulated samples per (cell, action) "
                                  "for the transition estimate.", minimum=1)
        self.model_seed = p("model_seed", 0, "Seed of the transition estimate.", minimum=0)
        self.match_timeout_s = p("match_timeout_s", 1.0, "Before publishing an action while a "
                                 "discovered 'action' subscriber is not matched yet, wait up "
                                 "to this long for it (so a recorder, also a restarted one, "
                                 "misses no action). 0 = never wait.", minimum=0.0)
        self.reward_scale = p("reward_scale", 1.0, "Inverse temperature: plan with "
                              "reward_scale * r (larger = closer to optimal).", minimum=0.0,
                              exclusive_minimum=True)

        from mce_irl_ros.tasks.gym_task import is_gym_task

        if is_gym_task(self.task_name) and self.policy_kind == "expert":
            raise ConfigError(f"policy 'expert' plans on the point-mass grid; for task "
                              f"{self.task_name!r} use policy 'sb3' (a trained expert) or 'random'")
        # a gymnasium task is built for its spaces only (the dims the policy and messages have)
        self.task = make_task(self.task_name, model_path, self.episode_length)
        self.n_actions = self.task.n_actions
        self.obs_dim = getattr(self.task, "obs_dim", conv.OBSERVATION_DIM)
        self.action_dim = getattr(self.task, "action_dim", conv.CONTINUOUS_ACTION_DIM)
        self.rng = np.random.default_rng(None if self.seed < 0 else self.seed)
        self.disc = None
        self.sb3 = None
        if self.policy_kind == "expert":
            self._build_expert()
        elif self.policy_kind == "sb3":
            self._load_sb3()

        from mce_irl_interfaces.msg import Action, Observation

        self.pub_action = self.create_publisher(Action, "action", QOS_DATA)
        self.sub_obs = self.create_subscription(Observation, "observation", self._on_observation,
                                                QOS_DATA)
        self._m_action = Action()
        self.drops = DropCounter(self, "observation")
        self.guard = conv.SequenceGuard("observation", restart_on_step0=True)
        self._answers: dict = {}                  # (episode_id, step) -> action, recent only
        self._gave_up_at = -1                     # discovered 'action' subscribers at a timeout
        self.observations = 0
        self.observations_repeated = 0
        self.actions_published = 0
        self.action_counts = np.zeros(self.n_actions, dtype=np.int64)
        self.get_logger().info(f"ready: policy={self.policy_kind}"
                               + ("" if self.policy_kind == "random" else
                                  f" ({'greedy' if self.greedy else 'sampled'})"))

    def _build_expert(self) -> None:
        from mce_irl_ros.core import soft_value_iteration
        from mce_irl_ros.tasks.grid import (
            GridDiscretiser,
            estimate_transitions,
            true_reward_on_grid,
        )

        for name, v in (("grid_bins", self.grid_bins), ("grid_low", self.grid_low),
                        ("grid_high", self.grid_high)):
            if len(v) != 2:
                raise ConfigError(f"parameter {name!r} must have 2 entries, got {v!r}")
        try:
            self.disc = GridDiscretiser(self.grid_low, self.grid_high, self.grid_bins)
        except ValueError as exc:
            raise ConfigError(f"bad grid parameters: {exc}") from None
        t0 = time.perf_counter()
        mdp = estimate_transitions(self.task, self.disc, samples_per_pair=self.samples_per_pair,
                                   seed=self.model_seed, horizon=self.episode_length)
        t1 = time.perf_counter()
        reward = self.reward_scale * true_reward_on_grid(self.task, self.disc)
        res = soft_value_iteration(mdp, reward, store_q=False)
        t2 = time.perf_counter()
        pol = np.asarray(res.policy, dtype=np.float64)  # (H, S, A)
        self.H = pol.shape[0]
        self.cdf = np.cumsum(pol, axis=2)
        self.cdf[..., -1] = 1.0  # guard against round-off: the last bin always catches u < 1
        self.argmax = np.argmax(pol, axis=2)
        start_value = float(np.dot(mdp.initial, res.V[0]))
        self.get_logger().info(
            f"expert: {self.disc.n_states} cells x {self.n_actions} actions, H={self.H}; "
            f"T estimated in {t1 - t0:.2f} s, soft VI in {t2 - t1:.3f} s; "
            f"soft value of the start distribution {start_value:.3f}")

    def _load_sb3(self) -> None:
        if not self.sb3_policy:
            raise ConfigError("policy 'sb3' needs the parameter 'sb3_policy' (a policy file)")
        from mce_irl_ros.learning.generators_sb3 import load_policy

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
        """The action for an observation at ``step``: a discrete index, or (``policy: sb3``)
        a continuous command in ``[-1, 1]^2``."""
        if self.sb3 is not None:
            a = self.sb3.act(np.asarray(observation, dtype=np.float64), deterministic=self.greedy)[0]
            return np.clip(a, -1.0, 1.0)
        if not self.n_actions:   # a gymnasium task, policy 'random': uniform in [-1, 1]^k
            return self.rng.uniform(-1.0, 1.0, self.action_dim)
        if self.disc is None:
            return int(self.rng.integers(self.n_actions))
        s = int(self.disc.index(observation[:2]))
        t = step if step < self.H else self.H - 1
        if self.greedy:
            return int(self.argmax[t, s])
        row = self.cdf[t, s]
        return int(np.searchsorted(row, self.rng.random(), side="right"))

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
            self._answers.clear()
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
        a = self._answers.get(key) if seq == conv.REPEAT else None
        if a is None:
            a = self.act(o.observation, o.step)
            if len(self._answers) >= 256:
                self._answers.clear()
            self._answers[key] = a
        conv.action_msg(a, o.episode_id, o.step, stamp_ns=self.now_ns(),
                        frame_id=msg.header.frame_id, msg=self._m_action,
                        n_actions=self.n_actions, action_dim=self.action_dim)
        self.pub_action.publish(self._m_action)
        self.actions_published += 1
        if self.sb3 is None and self.n_actions:
            self.action_counts[a] += 1

    def summary(self) -> dict:
        from mce_irl_ros.tasks.point_mass import ACTION_NAMES

        return {"node": "demonstrator", "policy": self.policy_kind, "greedy": self.greedy,
                "observations": self.observations, "actions_published": self.actions_published,
                "observations_repeated": self.observations_repeated,
                "observations_dropped": self.drops.total, "dropped": self.drops.as_dict(),
                "action_histogram": {ACTION_NAMES[i]: int(c)
                                     for i, c in enumerate(self.action_counts) if c}}


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``demonstrator [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Demonstrator(context=ctx), args, prog="demonstrator")


if __name__ == "__main__":
    raise SystemExit(main())
