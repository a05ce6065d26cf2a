"""executor: acts with the soft-optimal policy of a learned reward and reports the true return.

Graph (docs/ros_interfaces.md)::

    reward_model (RewardModel, TRANSIENT_LOCAL)  -->  executor   (only without reward_model_file)
    observation (Observation)                    -->  executor  -->  action (Action)
    episode_event (EpisodeEvent)                 -->  executor

The reward comes from ``reward_model_file`` (a file written by the learner) or from the
latched ``reward_model`` topic. On the model's grid the task is discretised
(``T(s'|s,a)`` estimated by simulating the MJCF model, as the learner does) and soft value
iteration gives the time-indexed policy pi_t(a|s). Each ``observation`` (lockstep contract)
is answered with an ``action`` for the same episode and step: sampled from
pi_t(.|cell(observation)), or its argmax with ``greedy``. Observations that arrive before a
policy exists are held (the latest one) and answered once it is ready.

Malformed input is counted and dropped (rate-limited log line, ``dropped`` /
``other_dropped`` in the summary): observations as in the demonstrator (a repeated
(episode_id, step) is answered again with the same action; step 0 of a known id after it got
further is a restarted simulator reusing ids: its cached actions are forgotten), episode
events that are malformed, repeated or for an episode it never acted in, reward models that
are malformed or over ``max_reward_elements`` (the current policy is kept).

The true return of every episode the executor acted in is taken from its EpisodeEvent END
(``episode_return``). After ``num_episodes`` such episodes the mean is logged, written to
``summary_file`` (JSON) if set, and the node exits if ``exit_when_done``.

    executor --ros-args -p reward_model_file:=bags/expert/reward_model.safetensors \\
             -p num_episodes:=20 -p summary_file:=out/executor.json
"""
from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mce_irl_ros.io.reward_model import RewardModelFileError, load_reward_model
from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.runtime import (
    QOS_DATA,
    QOS_LATCHED,
    ConfigError,
    DropCounter,
    NodeBase,
    check_model_file,
    run,
)

#: Episodes remembered for the per-episode bookkeeping (bounded memory in long runs).
_EPISODES_KEPT = 1024


def reward_model_from_msg(msg: Any, *, max_elements: int = 1 << 20) -> pl.RewardModel:
    """A :class:`~mce_irl_ros.learning.pipeline.RewardModel` from a RewardModel message (ValueError if bad)."""
    d = conv.reward_model_from_msg(msg, max_elements=max_elements)
    if d.reward.ndim not in (1, 2):
        raise ValueError(f"reward of shape {list(d.reward.shape)} is not supported (need [S] or "
                         "[S, A])")
    return pl.RewardModel(reward=d.reward, grid_low=d.grid_low, grid_high=d.grid_high,
                          grid_bins=d.grid_bins, num_actions=d.num_actions, discount=d.discount,
                          horizon=d.horizon, task=d.task, algorithm=d.algorithm,
                          reward_model_id=d.reward_model_id or "unnamed", metadata=d.metadata)


class Executor(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("executor", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.param
        self.model_file = p("reward_model_file", "", "Reward model file (safetensors, from the "
                            "learner); '' = use the latched 'reward_model' topic.")
        self.num_episodes = p("num_episodes", 10, "Episodes to act in and average the true return "
                              "over (0 = keep going, never report).", minimum=0)
        self.exit_when_done = p("exit_when_done", True, "Exit (code 0) after num_episodes "
                                "episodes have ENDed.")
        self.summary_file = p("summary_file", "", "Write the result (mean return, per-episode "
                              "returns, model id) to this JSON file ('' = only log it).")
        self.greedy = p("greedy", False, "Take argmax_a pi_t(a|s) instead of sampling the soft-"
                        "optimal policy.")
        self.seed = p("seed", 0, "Seed of the action sampler (-1 = OS entropy).", minimum=-1)
        model_path = p("model_path", "", "MJCF model of the task ('' = packaged); must be the "
                       "simulator's.")
        self.samples_per_pair = p("samples_per_pair", 32, "Simulated samples per (cell, action) "
                                  "for the transition estimate (as in the learner).", minimum=1)
        self.model_seed = p("model_seed", 0, "Seed of the transition estimate.", minimum=0)
        self.max_reward_elements = p("max_reward_elements", 1 << 20, "Largest reward array "
                                     "accepted on 'reward_model' (values; larger models are "
                                     "counted and dropped).", minimum=1)

        from mce_irl_ros.tasks.point_mass import ModelFileError, PointMassRiskyTask

        if model_path:
            check_model_file(model_path)
        try:
            self.task = PointMassRiskyTask(model_path or None)
        except ModelFileError as exc:
            raise ConfigError(str(exc)) from None
        self.rng = np.random.default_rng(None if self.seed < 0 else self.seed)
        self.log = self.get_logger()
        self.policy: pl.GridPolicy | None = None
        self._problem: pl.Problem | None = None
        self._pending = None                      # latest observation before a policy existed
        self._last_action: dict[tuple[int, int], int] = {}
        self._acted: dict[int, str] = {}          # episode id -> reward_model_id it started with
        self._counted: dict[int, None] = {}       # episode ids whose END/TRUNCATED was used
        self.obs_guard = conv.SequenceGuard("observation", restart_on_step0=True)
        self.event_guard = conv.SequenceGuard("episode_event", restart_on_step0=True)
        self.observations_repeated = 0
        self.returns: list[float] = []
        self.episode_models: list[str] = []
        self.truncated = 0
        self.actions_published = 0
        self.models_received = 0
        self.done = False
        self.obs_drops = DropCounter(self, "observation")
        self.other_drops = DropCounter(self, "message")

        from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, RewardModel

        if self.model_file:
            try:
                model = load_reward_model(self.model_file)
                self._set_model(model, f"file {self.model_file}")
            except RewardModelFileError as exc:
                raise ConfigError(f"parameter 'reward_model_file': {exc}") from None
            except ValueError as exc:
                raise ConfigError(f"reward model {self.model_file!r} cannot be used: {exc}") from None
        else:
            self.create_subscription(RewardModel, "reward_model", self._on_reward_model, QOS_LATCHED)
            self.log.info("waiting for a reward model on 'reward_model'")
        self.pub_action = self.create_publisher(Action, "action", QOS_DATA)
        self.create_subscription(Observation, "observation", self._on_observation, QOS_DATA)
        self.create_subscription(EpisodeEvent, "episode_event", self._on_event, QOS_DATA)
        self._m_action = Action()

    # ------------------------------------------------------------------ model -> policy
    def _set_model(self, model: pl.RewardModel, source: str) -> None:
        t0 = time.perf_counter()
        prob = self._problem
        if prob is None or not prob.fits(model):  # else reuse the T estimate of the same grid
            prob = pl.problem_for_model(model, self.task, samples_per_pair=self.samples_per_pair,
                                        seed=self.model_seed)
        t1 = time.perf_counter()
        policy = pl.GridPolicy(model, prob, deterministic=self.greedy, seed=self.rng)
        self._problem, self.policy = prob, policy
        self.models_received += 1
        H = policy.policy.shape[0] if policy.policy.ndim == 3 else "inf"
        self.log.info(f"policy for reward model {model.reward_model_id} ({model.algorithm}, from "
                      f"{source}) ready: {model.n_states} cells, H={H}; T estimated in "
                      f"{t1 - t0:.2f} s, soft VI in {time.perf_counter() - t1:.3f} s")

    def _on_reward_model(self, msg: Any) -> None:
        try:
            model = reward_model_from_msg(msg, max_elements=self.max_reward_elements)
            self._set_model(model, "topic 'reward_model'")
        except ValueError as exc:  # ConversionError is a ValueError
            self.other_drops.drop("reward_model", f"unusable reward model: {exc}")
            return
        if self._pending is not None:
            o, self._pending = self._pending, None
            self._act(o, "")

    # ------------------------------------------------------------------ lockstep
    def _on_observation(self, msg: Any) -> None:
        try:
            o = conv.observation_from_msg(msg)
            seq = self.obs_guard.check(o.episode_id, o.step, o.stamp_ns)
        except conv.ConversionError as exc:
            self.obs_drops.drop(exc.reason, f"{exc} (episode {msg.episode_id}, step {msg.step})")
            return
        if seq == conv.REPEAT:
            self.observations_repeated += 1
        elif seq == conv.RESTART:  # a restarted simulator reusing this id: forget its actions
            for k in [k for k in self._last_action if k[0] == o.episode_id]:
                del self._last_action[k]
        if self.policy is None:
            if self._pending is None:
                self.log.info("observation received before a reward model: holding it")
            self._pending = o
            return
        self._act(o, msg.header.frame_id)

    def _act(self, o: conv.ObservationData, frame_id: str) -> None:
        key = (o.episode_id, o.step)
        a = self._last_action.get(key)
        if a is None:  # a re-sent observation gets the same action
            a = self.policy.action(o.observation, o.step)
            if len(self._last_action) > 4096:
                self._last_action.clear()
            self._last_action[key] = a
        conv.action_msg(a, o.episode_id, o.step, stamp_ns=self.now_ns(), frame_id=frame_id,
                        msg=self._m_action, n_actions=self.task.n_actions)
        self.pub_action.publish(self._m_action)
        self.actions_published += 1
        if o.episode_id not in self._acted:
            self._acted[o.episode_id] = self.policy.model.reward_model_id
            while len(self._acted) > _EPISODES_KEPT:
                del self._acted[next(iter(self._acted))]

    def _on_event(self, msg: Any) -> None:
        try:
            ev = conv.episode_event_from_msg(msg)
            seq = self.event_guard.accept(ev.episode_id, ev.event, ev.stamp_ns)
        except conv.ConversionError as exc:
            self.other_drops.drop(exc.reason, f"episode_event: {exc}")
            return
        if ev.event == conv.EVENT_START:
            if seq == conv.RESTART:  # a restarted simulator reusing this id
                self._counted.pop(ev.episode_id, None)
            return
        if ev.episode_id not in self._acted:
            self.other_drops.drop("unknown_episode", f"episode_event "
                                  f"{conv.EVENT_NAMES[ev.event]} for episode {ev.episode_id}, "
                                  "in which this executor did not act")
            return
        if ev.episode_id in self._counted:
            self.other_drops.drop("duplicate", f"episode_event {conv.EVENT_NAMES[ev.event]} for "
                                  f"episode {ev.episode_id}, already counted")
            return
        self._counted[ev.episode_id] = None
        while len(self._counted) > _EPISODES_KEPT:
            del self._counted[next(iter(self._counted))]
        if ev.event == conv.EVENT_TRUNCATED:
            self.truncated += 1
            self.log.info(f"episode {ev.episode_id} truncated after {ev.steps} steps (not counted)")
            return
        if self.done:
            return
        self.returns.append(ev.episode_return)
        self.episode_models.append(self._acted[ev.episode_id])
        self.log.info(f"episode {ev.episode_id} ({len(self.returns)}"
                      f"/{self.num_episodes or 'inf'}): true return {ev.episode_return:.3f}, "
                      f"mean so far {self.result()['mean_return']:.3f}")
        if self.num_episodes and len(self.returns) >= self.num_episodes:
            self._finish()

    def _finish(self) -> None:
        self.done = True
        res = self.result()
        self.log.info(f"mean true return over {res['episodes']} episodes: {res['mean_return']:.3f}"
                      f" +- {res['std_return']:.3f} (reward model {res['reward_model_id']})")
        if self.summary_file:
            path = Path(self.summary_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(res, indent=2, sort_keys=True, allow_nan=True) + "\n")
            os.replace(tmp, path)
            self.log.info(f"wrote {path}")
        if self.exit_when_done:
            self.request_exit(0, f"{res['episodes']} episodes done")

    def result(self) -> dict:
        r = np.asarray(self.returns, dtype=np.float64)
        finite = r[np.isfinite(r)]
        model = self.policy.model if self.policy is not None else None
        return {
            "episodes": int(r.size), "episode_returns": r.tolist(),
            "mean_return": float(finite.mean()) if finite.size else math.nan,
            "std_return": float(finite.std()) if finite.size else math.nan,
            "episodes_without_return": int(r.size - finite.size),
            "episodes_truncated": self.truncated,
            "reward_model_id": model.reward_model_id if model else "",
            "algorithm": model.algorithm if model else "",
            "episode_reward_model_ids": sorted(set(self.episode_models)),
            "policy": "greedy" if self.greedy else "soft",
            "actions_published": self.actions_published,
        }

    def summary(self) -> dict:
        res = self.result()
        return {"node": "executor", "episodes": res["episodes"], "mean_return": res["mean_return"],
                "reward_model_id": res["reward_model_id"], "models_received": self.models_received,
                "actions_published": self.actions_published,
                "observations_repeated": self.observations_repeated,
                "observations_dropped": self.obs_drops.total, "dropped": self.obs_drops.as_dict(),
                "other_dropped": self.other_drops.as_dict()}


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``executor [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Executor(context=ctx), args, prog="executor")


if __name__ == "__main__":
    raise SystemExit(main())
