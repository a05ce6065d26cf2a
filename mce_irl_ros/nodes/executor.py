"""executor: acts with the soft-optimal policy of a learned reward and reports the true return.

Graph (docs/ros_interfaces.md)::

    reward_model (RewardModel, TRANSIENT_LOCAL)  -->  executor   (only without reward_model_file)
    observation (Observation)                    -->  executor  -->  action (Action)
    episode_event (EpisodeEvent)                 -->  executor

The reward comes from ``reward_model_file`` (a file written by the learner) or from the
latched ``reward_model`` topic. On the model's grid the task (``task``: one with a position
grid in the task registry) is discretised (``T(s'|s,a)`` estimated by simulating the MJCF
model, as the learner does; the logic is imported after the node exists) and soft value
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

A managed (lifecycle) node (:mod:`mce_irl_ros.ros.lifecycle`): *configure* makes the task
and planner, loads ``reward_model_file`` (or subscribes to ``reward_model``) and creates the
topics; *activate* starts answering; *deactivate* stops at once (the task's stop action for
the last observation answered; later ones are held); *cleanup* / *shutdown* release it all. A
bad model or task leaves it unconfigured with the reason. ``autostart`` (default) does
configure + activate at start-up (refused: exit 2); false waits for ``ros2 lifecycle set``.

The true return of every episode the executor acted in is taken from its EpisodeEvent END
(``episode_return``). After ``num_episodes`` such episodes the mean is logged, written to
``summary_file`` (JSON) if set, and the node exits if ``exit_when_done``. The logic that is
not ROS wiring (planning, answer cache, return tally) is :mod:`mce_irl_ros.learning.execution`.

    executor --ros-args -p reward_model_file:=bags/expert/reward_model.safetensors \\
             -p num_episodes:=20 -p summary_file:=out/executor.json
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mce_irl_ros.ros.lifecycle import ManagedNode
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, make_task, run
from mce_irl_ros.tasks import registry

_SEED_MAX = 2**63 - 1

PARAMS = ParamSpec("executor", [
    Param("reward_model_file", "", "Reward model file (safetensors, from the learner); '' = use "
          "the latched 'reward_model' topic."),
    Param("task", registry.DEFAULT_TASK, "The task the reward model is for (a task of the "
          "registry with a position grid); must be the simulator's."),
    Param("num_episodes", 10, "Episodes to act in and average the true return over (0 = keep "
          "going, never report).", minimum=0, maximum=1_000_000_000),
    Param("exit_when_done", True, "Exit (code 0) after num_episodes episodes have ENDed."),
    Param("summary_file", "", "Write the result (mean return, per-episode returns, model id) to "
          "this JSON file ('' = only log it)."),
    Param("greedy", False, "Take argmax_a pi_t(a|s) instead of sampling the soft-optimal "
          "policy."),
    Param("seed", 0, "Seed of the action sampler (-1 = OS entropy).", minimum=-1,
          maximum=_SEED_MAX),
    Param("model_path", "", "MJCF model of the task ('' = packaged); must be the simulator's."),
    Param("samples_per_pair", 32, "Simulated samples per (cell, action) for the transition "
          "estimate (as in the learner).", minimum=1, maximum=1_000_000),
    Param("model_seed", 0, "Seed of the transition estimate.", minimum=0, maximum=_SEED_MAX),
    Param("max_reward_elements", 1 << 20, "Largest reward array accepted on 'reward_model' "
          "(values; larger models are counted and dropped).", minimum=1, maximum=1 << 31),
    Param("publish_markers", True, "Publish the executed trajectory and the policy's action per "
          "cell (MarkerArray, latched) on 'visualization/trajectory' / "
          "'visualization/policy_actions'."),
    Param("trajectory_every_steps", 10, "Publish the trajectory every N actions too (0 = only "
          "when its episode ends).", minimum=0, maximum=1_000_000),
    Param("autostart", True, "Configure and activate at start-up; false = stay 'unconfigured' "
          "until `ros2 lifecycle set /executor configure` (then 'activate')."),
])


def _import_logic() -> None:  # scipy through the task code: once the node exists (#31)
    global RewardModelFileError, load_reward_model, ex, conv, viz
    from mce_irl_ros.io.reward_model import RewardModelFileError, load_reward_model
    from mce_irl_ros.learning import execution as ex
    from mce_irl_ros.ros import conversions as conv
    from mce_irl_ros.ros import visualization as viz


class Executor(ManagedNode):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("executor", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        self.prm = p = self.declare_params(PARAMS)
        _import_logic()
        self.model_file, self.num_episodes = p.reward_model_file, p.num_episodes
        self.exit_when_done, self.summary_file = p.exit_when_done, p.summary_file
        self.greedy, self.seed, self.max_reward_elements = p.greedy, p.seed, p.max_reward_elements
        self.log = self.get_logger()
        self.tally = ex.ReturnTally(self.num_episodes)
        self.observations_repeated = self.actions_published = self.models_received = 0
        self.obs_drops = DropCounter(self, "observation")
        self.other_drops = DropCounter(self, "message")
        self.released()
        self.start(p.autostart)

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        p = self.prm
        if not registry.get(p.task).has_grid:
            raise ConfigError(f"parameter 'task': task {p.task!r} has no position grid; the "
                              "executor acts with the policy of a tabular reward on one")
        self.task = make_task(p.task, p.model_path, 0)
        self.rng = np.random.default_rng(None if self.seed < 0 else self.seed)
        self.planner = ex.ModelPolicy(self.task, samples_per_pair=p.samples_per_pair,
                                      model_seed=p.model_seed, greedy=self.greedy, rng=self.rng)
        self.obs_guard = conv.SequenceGuard("observation", restart_on_step0=True)
        self.event_guard = conv.SequenceGuard("episode_event", restart_on_step0=True)

        from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, RewardModel
        from visualization_msgs.msg import MarkerArray

        pub, sub = self.managed_publisher, self.managed_subscription
        self.trajectory_every = p.trajectory_every_steps
        if p.publish_markers:   # before a model file is planned for: that publishes markers
            self.markers = viz.ExecutorMarkers(self.task.discrete_velocities)
            self.pub_trajectory = pub(MarkerArray, viz.TRAJECTORY_TOPIC, QOS_LATCHED)
            self.pub_policy_markers = pub(MarkerArray, viz.POLICY_ACTIONS_TOPIC, QOS_LATCHED)
        if self.model_file:
            try:
                model = load_reward_model(self.model_file)
                self._set_model(model, f"file {self.model_file}")
            except RewardModelFileError as exc:
                raise ConfigError(f"parameter 'reward_model_file': {exc}") from None
            except ValueError as exc:
                raise ConfigError(f"reward model {self.model_file!r} cannot be used: {exc}") from None
        else:
            sub(RewardModel, "reward_model", self._on_reward_model, QOS_LATCHED)
            self.log.info("waiting for a reward model on 'reward_model'")
        self.pub_action = pub(Action, "action", QOS_DATA)
        sub(Observation, "observation", self._on_observation, QOS_DATA)
        sub(EpisodeEvent, "episode_event", self._on_event, QOS_DATA)
        self._m_action = Action()

    def released(self) -> None:
        self.planner = self.task = self.markers = self._last = self._pending = None
        self.answers = ex.AnswerCache(4097)       # (episode, step) -> action, recent only

    def activate(self) -> None:
        if self._pending is not None and self.policy is not None:
            o, self._pending = self._pending, None
            self._act(o, "")

    def deactivate(self) -> None:
        if self._last is not None:   # stop now: the stop command for the last step answered
            o, stop = self._last, ex.stop_action(self.task)
            self.answers.put((o.episode_id, o.step), stop)
            conv.action_msg(stop, o.episode_id, o.step, stamp_ns=self.now_ns(),
                            msg=self._m_action, n_actions=self.task.n_actions,
                            action_dim=self.task.action_dim)
            self.pub_action.publish(self._m_action)

    @property
    def policy(self):
        return self.planner.policy if self.planner is not None else None

    # ------------------------------------------------------------------ model -> policy
    def _set_model(self, model: Any, source: str) -> None:
        info = self.planner.set_model(model)
        self.models_received += 1
        if self.markers is not None:
            self.pub_policy_markers.publish(self.markers.policy(model, self.policy.policy,
                                                                self.now_ns()))
        self.log.info(f"policy for reward model {model.reward_model_id} ({model.algorithm}, from "
                      f"{source}) ready: {info}")

    def _on_reward_model(self, msg: Any) -> None:
        try:
            model = conv.msg_to_reward_model(msg, max_elements=self.max_reward_elements)
            self._set_model(model, "topic 'reward_model'")
        except ValueError as exc:  # ConversionError is a ValueError
            self.other_drops.drop("reward_model", f"unusable reward model: {exc}")
            return
        if self._pending is not None and self.lc_state == "active":
            o, self._pending = self._pending, None
            self._act(o, "")

    # ------------------------------------------------------------------ lockstep
    def _on_observation(self, msg: Any) -> None:
        try:
            o = conv.observation_from_msg(msg, dim=self.task.obs_dim)
            seq = self.obs_guard.check(o.episode_id, o.step, o.stamp_ns)
        except conv.ConversionError as exc:
            self.obs_drops.drop(exc.reason, f"{exc} (episode {msg.episode_id}, step {msg.step})")
            return
        if seq == conv.REPEAT:
            self.observations_repeated += 1
        elif seq == conv.RESTART:  # a restarted simulator reusing this id: forget its actions
            self.answers.forget_episode(o.episode_id)
        if self.policy is None or self.lc_state != "active":
            if self._pending is None:
                why = "before a reward model" if self.policy is None else "while inactive"
                self.log.info(f"observation received {why}: holding it")
            self._pending = o
            return
        self._act(o, msg.header.frame_id)

    def _act(self, o: conv.ObservationData, frame_id: str) -> None:
        key = (o.episode_id, o.step)
        a = self.answers.get(key)
        if a is None:  # a re-sent observation gets the same action
            a = self.planner.action(o.observation, o.step)
            self.answers.put(key, a)
        conv.action_msg(a, o.episode_id, o.step, stamp_ns=self.now_ns(), frame_id=frame_id,
                        msg=self._m_action, n_actions=self.task.n_actions,
                        action_dim=self.task.action_dim)
        self.pub_action.publish(self._m_action)
        self.actions_published += 1
        self._last = o
        self.tally.acted(o.episode_id, self.policy.model.reward_model_id)
        if self.markers is not None:
            self.markers.add(o.episode_id, o.observation)
            if self.trajectory_every and len(self.markers.points) % self.trajectory_every == 0:
                self.pub_trajectory.publish(self.markers.trajectory(self.now_ns()))

    def _on_event(self, msg: Any) -> None:
        try:
            ev = conv.episode_event_from_msg(msg)
            seq = self.event_guard.accept(ev.episode_id, ev.event, ev.stamp_ns)
        except conv.ConversionError as exc:
            self.other_drops.drop(exc.reason, f"episode_event: {exc}")
            return
        what = self.tally.on_event(ev.event, ev.episode_id, ev.episode_return,
                                   restarted=seq == conv.RESTART, start=conv.EVENT_START,
                                   truncated=conv.EVENT_TRUNCATED)
        name = conv.EVENT_NAMES[ev.event]
        if (self.markers is not None and ev.episode_id == self.markers.episode
                and what in (ex.TRUNCATED, ex.COUNTED, ex.FINISHED)):
            self.pub_trajectory.publish(self.markers.trajectory(self.now_ns()))
        if what == ex.UNKNOWN_EPISODE:
            self.other_drops.drop("unknown_episode", f"episode_event {name} for episode "
                                  f"{ev.episode_id}, in which this executor did not act")
        elif what == ex.DUPLICATE:
            self.other_drops.drop("duplicate", f"episode_event {name} for episode "
                                  f"{ev.episode_id}, already counted")
        elif what == ex.TRUNCATED:
            self.log.info(f"episode {ev.episode_id} truncated after {ev.steps} steps (not counted)")
        elif what in (ex.COUNTED, ex.FINISHED):
            self.log.info(f"episode {ev.episode_id} ({len(self.tally.returns)}"
                          f"/{self.num_episodes or 'inf'}): true return {ev.episode_return:.3f}, "
                          f"mean so far {self.result()['mean_return']:.3f}")
            if what == ex.FINISHED:
                self._finish()

    def _finish(self) -> None:
        res = self.result()
        self.log.info(f"mean true return over {res['episodes']} episodes: {res['mean_return']:.3f}"
                      f" +- {res['std_return']:.3f} (reward model {res['reward_model_id']})")
        if self.summary_file:
            self.log.info(f"wrote {ex.write_json(self.summary_file, res)}")
        if self.exit_when_done:
            self.request_exit(0, f"{res['episodes']} episodes done")

    # the bookkeeping as the node's attributes (tests/nodes/test_fuzz_validation.py reads them)
    _acted = property(lambda self: self.tally.episodes_acted)
    _last_action = property(lambda self: self.answers.entries)

    @property
    def done(self) -> bool:
        return self.tally.done

    @property
    def returns(self) -> list[float]:
        return self.tally.returns

    def result(self) -> dict:
        return self.tally.result(self.planner and self.planner.model, greedy=self.greedy,
                                 actions_published=self.actions_published)

    def summary(self) -> dict:
        res = self.result()
        return {"node": "executor", "episodes": res["episodes"], "mean_return": res["mean_return"],
                "reward_model_id": res["reward_model_id"], "models_received": self.models_received,
                "actions_published": self.actions_published,
                "observations_repeated": self.observations_repeated,
                "observations_dropped": self.obs_drops.total, "dropped": self.obs_drops.as_dict(),
                "other_dropped": self.other_drops.as_dict(), "lifecycle_state": self.lc_state,
                "lifecycle_error": self.lc_error}


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``executor [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Executor(context=ctx), args, prog="executor")


if __name__ == "__main__":
    raise SystemExit(main())
