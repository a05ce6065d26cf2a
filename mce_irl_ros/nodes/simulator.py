"""simulator: MuJoCo physics of the built-in point-mass task (or of a gymnasium env, ``task``)
on the ROS graph.

Publishes ``joint_states``, ``observation``, ``transition``, ``episode_event`` and
``evaluation/true_reward``; subscribes ``action``; serves ``simulator/reset``
(see docs/ros_interfaces.md).

Lockstep (default): publish ``observation`` (step t), wait for an ``action`` with the same
episode_id and step, step the physics, publish ``transition``, ``evaluation/true_reward``,
the next ``observation`` (then ``joint_states``; ``observation_first`` moves the observation
to the front). After ``episode_length`` steps: EpisodeEvent
END, then reset and EpisodeEvent START (until ``num_episodes`` have ENDed). Nothing is paced:
it runs as fast as the action round trip allows. Stepping starts only once the consumers
exist (``wait_for_subscribers`` / ``wait_for_recorder``, checked on matched endpoint counts).

Realtime: a timer steps at ``control_rate * real_time_factor`` Hz with the latest valid
action of the current episode (``stay`` if none, or if it is older than ``action_timeout_s``).

Malformed actions (wrong length, NaN/inf, out of range, wrong episode or step, a stamp older
than the last accepted action of the episode) are counted by reason, logged in one throttled
line and dropped. The summary line at exit (``summary {...}``) carries the counts.

Faults (docs/reliability.md): a controller that dies is replaced without a manual step (the
observation is re-published every ``action_timeout_s`` until a valid action comes; a
re-publish is counted in ``observations_republished``, not ``observations_published``).
``first_episode_id: -1`` gives a restarted simulator fresh episode ids; with
``pause_when_unmatched`` the lockstep run holds while a start condition (e.g. the recorder)
is unmet and resumes when it is met again.

    simulator --ros-args -p num_episodes:=10 -p seed:=3 --params-file config/simulator.yaml
    simulator --ros-args -p task:=seals/Hopper-v1 -p num_episodes:=30 -p seed:=10000

``task`` other than ``point_mass`` is a gymnasium env id (tasks.gym_task.GymTask): its
observations on ``observation`` / ``transition``, its actions as ``action_dim`` floats in
[-1, 1] (its Box, normalised), its MuJoCo one-dof joints on ``joint_states``, its reward on
``evaluation/true_reward``; ``episode_length`` 0 = its TimeLimit (seals: 1000).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.dds import wait_acked
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED
from mce_irl_ros.ros.resend import ResendBuffer
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, NodeBase, make_task, run

_U32_MAX = 2 ** 32 - 1
_OUTPUT_TOPICS = ("joint_states", "observation", "transition", "episode_event",
                  "evaluation/true_reward")


class Simulator(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("simulator", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.param
        self.task_name = p("task", "point_mass", "'point_mass' (the built-in task) or a "
                           "gymnasium env id with a Box action space, e.g. seals/Hopper-v1 "
                           "(fixed-horizon seals variants: no early termination).")
        model_path = p("model_path", "", "MJCF model file of the point-mass task; '' = the "
                       "packaged mce_irl_ros/tasks/assets/point_mass.xml.")
        self.episode_length = p("episode_length", 50, "Control steps per episode (fixed "
                                "length; the last transition has truncated=true); 0 = the "
                                "task's own (a gymnasium env's TimeLimit).",
                                minimum=0, maximum=_U32_MAX)
        self.seed = p("seed", 0, "Seed of the first episode; episode k is reset with seed + k. "
                      "-1 = draw seeds from OS entropy.", minimum=-1)
        self.num_episodes = p("num_episodes", 0, "Episodes to run to their END (0 = forever).",
                              minimum=0)
        first_id = p("first_episode_id", 0, "episode_id of the first episode (then +1 per "
                     "episode). -1 = microseconds since the epoch at start-up, so a restarted "
                     "simulator never reuses an id (receivers drop repeated (episode_id, step) "
                     "as duplicates; see docs/reliability.md).", minimum=-1,
                     maximum=2 ** 63 - 1)
        self.first_episode_id = time.time_ns() // 1000 if first_id < 0 else first_id
        self.mode = p("mode", "lockstep", "'lockstep': step when the action for the current "
                      "(episode, step) arrives, as fast as possible; 'realtime': step on a timer "
                      "with the latest action.", choices=("lockstep", "realtime"))
        self.control_rate = p("control_rate", 0.0, "Realtime mode: control steps per simulated "
                              "second; 0 = 1 / control_dt of the model (10 Hz).", minimum=0.0)
        self.real_time_factor = p("real_time_factor", 1.0, "Realtime mode: wall-clock speed-up "
                                  "(the timer runs at control_rate * real_time_factor Hz).",
                                  minimum=0.0, exclusive_minimum=True)
        self.exit_when_done = p("exit_when_done", True, "Exit after num_episodes episodes "
                                "(else stay up, idle, and keep serving simulator/reset).")
        self.action_timeout_s = p("action_timeout_s", 1.0, "Lockstep: if no valid action "
                                  "arrives within this time, warn and re-publish the current "
                                  "observation. Realtime: the latest action expires after this "
                                  "time (then 'stay'). 0 = never.", minimum=0.0)
        self.wait_spec = p("wait_for_subscribers", 1, "Lockstep start condition. An int N: wait "
                           "until >= N publishers are matched on 'action' and >= N subscribers "
                           "on 'observation'. A list of topics ('action', 'observation', "
                           "'transition', ... optionally 'name:N'): wait until each has >= N "
                           "(default 1) matched peers (publishers for 'action', subscribers for "
                           "the outputs). Realtime mode waits only for listed topics.",
                           dynamic_typing=True)
        self.match_timeout_s = p("match_timeout_s", 3.0, "Before the first step, also wait up "
                                 "to this long until every endpoint already discovered on the "
                                 "simulator's topics is matched (so no subscriber misses the "
                                 "start).", minimum=0.0)
        self.wait_for_recorder = p("wait_for_recorder", False, "Also wait until >= 1 subscriber "
                                   "is matched on 'transition' (a recorder) before stepping, and "
                                   "(up to match_timeout_s) until the recorder acknowledges "
                                   "(recorder/ack) that it hears the controller's 'action'.")
        self.pause_when_unmatched = p(
            "pause_when_unmatched", False, "Lockstep: check the start conditions "
            "(wait_for_subscribers, wait_for_recorder) before every step too; while one is "
            "unmet (e.g. the recorder was killed and DDS unmatched it, ~3 s) hold the step "
            "(the action is kept) and resume once it is met again and every discovered "
            "endpoint is matched (a restarted recorder misses nothing published after that).")
        self.evaluation = p("evaluation", False, "Evaluation run: fill Transition.reward with the "
                            "true reward (else NaN). evaluation/true_reward and "
                            "EpisodeEvent.episode_return are always published.")
        self.ack_timeout_s = p("ack_timeout_s", 5.0, "Before exiting, wait up to this long "
                               "until every matched subscriber has acknowledged everything "
                               "published (so a recorder gets the whole run); 0 = do not wait.",
                               minimum=0.0)
        self.ack_every_episode = p("ack_every_episode", False, "Also wait for the "
                                   "acknowledgements at each episode end (bounds a slow "
                                   "subscriber's backlog to one episode; costs up to a DDS "
                                   "heartbeat, ~50 ms, per episode).")
        self.observation_first = p("observation_first", False, "Lockstep: publish the next "
                                   "observation before transition / evaluation/true_reward "
                                   "(the contract's order is transition, true_reward, "
                                   "observation). DDS orders nothing across topics, so no "
                                   "subscriber can rely on either; this lets the controller "
                                   "work while the simulator publishes the rest (~25-50 % more "
                                   "steps/s here with a recorder).")
        self.frame_id = p("frame_id", "world", "header.frame_id of the published messages.")
        self.resend_buffer = p("resend_buffer", 50000, "Keep what was published (and the "
                               "actions used) since the oldest acknowledgement of a live "
                               "recorder (recorder/ack), at most this many messages, and "
                               "re-send it on recorder/resend to a restarted recorder that "
                               "asks: a killed recorder then loses nothing. Buffering runs only "
                               "while a recorder session is known. 0 = off.", minimum=0)
        self.resend_wait_s = p("resend_wait_s", 3.0, "Answer a restarted recorder's resend "
                               "request once it records live data on every topic it asks "
                               "about (then the gap is known exactly), or after this long.",
                               minimum=0.0)

        self.task = make_task(self.task_name, model_path, self.episode_length)
        self.episode_length = self.task.episode_length
        self.action_dim = getattr(self.task, "action_dim", conv.CONTINUOUS_ACTION_DIM)
        # the action of a realtime step without a fresh one: 'stay' (index 0) or a zero vector
        self._idle_action = ((0, np.array([0.0])) if self.task.n_actions else
                             (np.zeros(self.action_dim), np.zeros(self.action_dim)))
        if self.control_rate == 0.0:
            self.control_rate = 1.0 / self.task.control_dt
        self._wait_targets = self._parse_wait_spec(self.wait_spec)

        # ---- graph
        from mce_irl_interfaces.msg import (
            Action,
            EpisodeEvent,
            Observation,
            RewardEstimate,
            Transition,
        )
        from mce_irl_interfaces.srv import Reset
        from sensor_msgs.msg import JointState

        self.pub_joint = self.create_publisher(JointState, "joint_states", QOS_DATA)
        self.pub_obs = self.create_publisher(Observation, "observation", QOS_DATA)
        self.pub_transition = self.create_publisher(Transition, "transition", QOS_DATA)
        self.pub_event = self.create_publisher(EpisodeEvent, "episode_event", QOS_DATA)
        self.pub_true_reward = self.create_publisher(RewardEstimate, "evaluation/true_reward",
                                                     QOS_DATA)
        self.sub_action = self.create_subscription(Action, "action", self._on_action, QOS_DATA)
        self.srv_reset = self.create_service(Reset, "simulator/reset", self._on_reset)
        from mce_irl_interfaces.msg import RecorderAck, ResendBatch

        self.sub_ack = self.create_subscription(RecorderAck, "recorder/ack", self._on_ack,
                                                QOS_LATCHED)
        self.pub_resend = self.create_publisher(ResendBatch, "recorder/resend", QOS_DATA)
        self._outputs = {"joint_states": self.pub_joint, "observation": self.pub_obs,
                         "transition": self.pub_transition, "episode_event": self.pub_event,
                         "evaluation/true_reward": self.pub_true_reward}
        # reused message objects (serialised at publish; saves constructor time)
        self._m_obs, self._m_tr = Observation(), Transition()
        self._m_rw, self._m_js, self._m_ev = RewardEstimate(), JointState(), EpisodeEvent()

        # ---- resend buffer (recorder/ack, recorder/resend)
        from rclpy.serialization import serialize_message

        from mce_irl_ros.io.bag import cdr_trimmer

        self._ser = serialize_message
        self._trim = {cls: (cdr_trimmer(cls) or (lambda b: b))
                      for cls in (Observation, Transition, RewardEstimate, JointState,
                                  EpisodeEvent, Action)}
        self._topic = {name: pub.topic_name for name, pub in self._outputs.items()}
        self._topic["action"] = self.sub_action.topic_name
        self.resend = ResendBuffer(self.resend_buffer)
        self._resend_timer = None
        self._await_since: float | None = None
        self.ack_drops = DropCounter(self, "recorder ack")

        # ---- episode state
        self.started = False
        self.finished = False
        self.episode_id = self.first_episode_id - 1
        self.t = 0
        self.obs = self.task.observation
        self.episode_return = 0.0
        self.episode_seed = 0
        self.in_episode = False
        self._seed_rng = np.random.default_rng()  # only for seed = -1
        self._episode_index = 0
        self.episodes_ended = 0
        self.episodes_truncated = 0
        self.steps = 0
        self.transitions_published = 0
        self.observations_published = 0
        self.observations_republished = 0
        self.pauses = 0
        self.paused_s = 0.0
        self._held: Any | None = None       # the action of a paused step
        self._paused_since: float | None = None
        self._last_action_stamp = -1
        self.actions_received = 0
        self.actions_used = 0
        self.idle_steps = 0
        self.action_timeouts = 0
        self.ack_timeouts = 0
        self.drops = DropCounter(self, "action")
        self._last_obs_time = time.monotonic()
        self._run_t0: float | None = None
        self._run_t1: float | None = None
        self._latest_action: tuple[Any, np.ndarray, float] | None = None
        self._last_wait_log = time.monotonic()
        self._soft_since: float | None = None

        if self.mode == "realtime":
            period = 1.0 / (self.control_rate * self.real_time_factor)
            self._step_timer = self.create_timer(period, self._on_realtime_tick)
        elif self.action_timeout_s > 0:
            self._timeout_timer = self.create_timer(min(0.1, self.action_timeout_s / 2),
                                                    self._on_timeout_check)
        self._wait_timer = self.create_timer(0.01, self._check_start)
        self.get_logger().info(
            f"{self.task!r} from {self.task.model_path}; mode={self.mode}, "
            f"episode_length={self.episode_length}, num_episodes={self.num_episodes or 'inf'}, "
            f"seed={self.seed}, first episode id {self.first_episode_id}"
            + (f", rate={self.control_rate * self.real_time_factor:g} Hz"
               if self.mode == "realtime" else ""))

    # ------------------------------------------------------------------ start condition
    def _parse_wait_spec(self, spec: Any) -> list[tuple[str, int]]:
        targets: list[tuple[str, int]] = []
        if isinstance(spec, bool) or spec is None:
            raise ConfigError("parameter 'wait_for_subscribers' must be an int or a list of "
                              f"topics, got {spec!r}")
        if isinstance(spec, int):
            if spec < 0:
                raise ConfigError(f"parameter 'wait_for_subscribers' must be >= 0, got {spec}")
            if spec and self.mode == "lockstep":
                targets += [("action", spec), ("observation", spec)]
        elif isinstance(spec, str):
            spec = [s for s in spec.replace(",", " ").split() if s]
            return self._parse_wait_spec(spec) if spec else self._parse_wait_spec(0)
        else:
            for item in spec:
                if not isinstance(item, str):
                    raise ConfigError("parameter 'wait_for_subscribers' list entries must be "
                                      f"topic names, got {item!r}")
                name, _, n = item.partition(":")
                name = name.strip().lstrip("/")
                if name not in _OUTPUT_TOPICS and name != "action":
                    raise ConfigError(f"parameter 'wait_for_subscribers': unknown topic {name!r} "
                                      f"(one of action, {', '.join(_OUTPUT_TOPICS)})")
                try:
                    k = int(n) if n else 1
                except ValueError:
                    raise ConfigError(f"parameter 'wait_for_subscribers': bad count in "
                                      f"{item!r}") from None
                targets.append((name, k))
        if self.wait_for_recorder and not any(t == "transition" for t, _ in targets):
            targets.append(("transition", 1))
        return targets

    def _matched(self, topic: str) -> int:
        if topic == "action":
            return self.sub_action.get_publisher_count()
        return self._outputs[topic].get_subscription_count()

    def _known(self, topic: str) -> int:
        """Endpoints on ``topic`` in the ROS graph (discovered, matched or not)."""
        if topic == "action":
            return self.count_publishers("action")
        return self.count_subscribers(topic)

    def _missing(self) -> tuple[list[str], list[str]]:
        """(unmet start conditions, discovered endpoints that are not matched yet)."""
        hard = []
        for topic, n in self._wait_targets:
            have = self._matched(topic)
            if have < n:
                kind = "publisher(s)" if topic == "action" else "subscriber(s)"
                hard.append(f"{topic}: {have}/{n} {kind}")
        # Every subscriber already in the graph must be matched before the first sample: a
        # VOLATILE writer never sends a reader what it wrote before matching it (a recorder
        # seen on 'transition' but not yet on 'observation' would miss step 0).
        soft = []
        for topic in ("action",) + _OUTPUT_TOPICS:
            known, have = self._known(topic), self._matched(topic)
            if have < known:
                soft.append(f"{topic}: {have}/{known} discovered endpoint(s) matched")
        if self.wait_for_recorder:
            unheard = self._recorder_unheard()
            if unheard:
                soft.append(unheard)
        return hard, soft

    def _recorder_unheard(self) -> str:
        """'' once a known recorder session reports (recorder/ack) that it hears the
        controller's 'action' (or records no action); else what is missing. Our own topics'
        matches we see ourselves; who the recorder hears on 'action' only it knows."""
        return self.resend.unheard(self._topic["action"])

    def _check_start(self) -> None:
        if self.started:
            self._wait_timer.cancel()
            return
        hard, soft = self._missing()
        now = time.monotonic()
        if hard:
            self._soft_since = None
        elif soft:
            if self._soft_since is None:
                self._soft_since = now
            if now - self._soft_since >= self.match_timeout_s:
                self.get_logger().warning(
                    f"starting although {', '.join(soft)} after {self.match_timeout_s:g} s "
                    "(incompatible QoS?)")
                soft = []
        if hard or soft:
            if now - self._last_wait_log >= 3.0:
                self.get_logger().info("waiting for " + ", ".join(hard + soft))
                self._last_wait_log = now
            return
        self._wait_timer.cancel()
        self._begin()

    def _begin(self) -> None:
        self.started = True
        if self._wait_targets:
            self.get_logger().info("consumers matched (" + ", ".join(
                f"{t}: {self._matched(t)}" for t, _ in self._wait_targets) + "); starting")
        self._run_t0 = time.monotonic()
        self._start_episode()

    # ------------------------------------------------------------------ episodes
    def _next_seed(self) -> int:
        if self.seed >= 0:
            return self.seed + self._episode_index
        return int(self._seed_rng.integers(0, 2 ** 63))

    def _start_episode(self, seed: int | None = None) -> None:
        if self._held is not None:  # a reset while paused: the held action is void
            self._held = None
            self._pause_timer.cancel()
            self.destroy_timer(self._pause_timer)
            self.paused_s += time.monotonic() - (self._paused_since or time.monotonic())
            self._paused_since = None
        self.episode_seed = self._next_seed() if seed is None else int(seed)
        self._episode_index += 1
        self.episode_id += 1
        self.obs = self.task.reset(self.episode_seed)
        self.t = 0
        self.episode_return = 0.0
        self.in_episode = True
        self._latest_action = None
        self._last_action_stamp = -1
        stamp = self.now_ns()
        self._publish_event(conv.EVENT_START, 0, math.nan, stamp)
        self._publish_observation(stamp)
        self._publish_joint_state(stamp)

    def _end_episode(self, event: int, stamp: int) -> None:
        self.in_episode = False
        self._publish_event(event, self.t, self.episode_return, stamp)
        if event == conv.EVENT_END:
            self.episodes_ended += 1
        else:
            self.episodes_truncated += 1

    def _episode_done(self, stamp: int) -> None:
        self._end_episode(conv.EVENT_END, stamp)
        last = bool(self.num_episodes) and self.episodes_ended >= self.num_episodes
        if last:
            self._run_t1 = time.monotonic()
        self._wait_acked(final=last)
        if last:
            self.finished = True
            self.get_logger().info(f"done: {self.episodes_ended} episodes, {self.steps} steps"
                                   + (f" ({self._rate():.0f} steps/s)" if self._rate() else ""))
            if self.exit_when_done:
                self.request_exit(0, "all episodes done")
            return
        self._start_episode()

    def _wait_acked(self, final: bool = False) -> None:
        if self.ack_timeout_s <= 0 or not (final or self.ack_every_episode):
            return
        late = wait_acked(self, self._outputs, self.ack_timeout_s)
        if late:
            self.ack_timeouts += 1
            self.get_logger().warning(
                f"subscribers of {late} did not acknowledge within {self.ack_timeout_s:g} s "
                "(a subscriber died or is stuck?)", throttle_duration_sec=5.0)

    # ------------------------------------------------------------------ publishing
    def _publish(self, name: str, msg: Any, stamp: int, buffer: bool = True) -> None:
        """Publish ``msg`` on output ``name``; while a recorder session is known, serialise it
        once, publish the bytes and keep them in the resend buffer."""
        pub = self._outputs[name]
        if not (buffer and self.resend.active):
            pub.publish(msg)
            return
        data = self._trim[type(msg)](self._ser(msg))
        pub.publish(data)
        self._keep(self._topic[name], stamp, data)

    def _keep(self, topic: str, stamp: int, data: bytes) -> None:
        if self.resend.add(topic, stamp, data):
            self.get_logger().warning(
                f"resend buffer full ({self.resend_buffer} messages): a recorder has not "
                "acknowledged for a while (killed and not restarted?); the oldest messages "
                "are forgotten from now on (counted in resend_buffer_overflow)")

    def _publish_observation(self, stamp: int, again: bool = False) -> None:
        conv.observation_msg(self.obs, self.episode_id, self.t, stamp_ns=stamp,
                             frame_id=self.frame_id, msg=self._m_obs, validate=False)
        self._publish("observation", self._m_obs, stamp, buffer=not again)
        if again:
            self.observations_republished += 1
        else:
            self.observations_published += 1
        self._last_obs_time = time.monotonic()

    def _publish_joint_state(self, stamp: int) -> None:
        if self.pub_joint.get_subscription_count() == 0:
            return
        conv.joint_state_msg(self.task.joint_state(), stamp_ns=stamp, frame_id=self.frame_id,
                             msg=self._m_js)
        self._publish("joint_states", self._m_js, stamp)

    def _publish_event(self, event: int, steps: int, ret: float, stamp: int) -> None:
        conv.episode_event_msg(event, self.episode_id, steps, episode_return=ret,
                               seed=self.episode_seed, stamp_ns=stamp, frame_id=self.frame_id,
                               msg=self._m_ev)
        self._publish("episode_event", self._m_ev, stamp)

    # ------------------------------------------------------------------ stepping
    def _step(self, action: Any, values: np.ndarray) -> None:
        state = self.obs
        t = self.t
        next_obs, reward, _info = self.task.step(action)
        stamp = self.now_ns()
        self.obs = next_obs
        self.t = t + 1
        self.steps += 1
        self.episode_return += reward
        last = self.t >= self.episode_length
        if self.observation_first and not last:
            self._publish_observation(stamp)  # the consumer computes while we publish the rest
        conv.transition_msg(self.episode_id, t, state, values, next_obs,
                            reward=reward if self.evaluation else math.nan, done=False,
                            truncated=last, stamp_ns=stamp, frame_id=self.frame_id,
                            msg=self._m_tr, validate=False)
        self._publish("transition", self._m_tr, stamp)
        self.transitions_published += 1
        conv.reward_estimate_msg(self.episode_id, t, reward, "ground_truth", stamp_ns=stamp,
                                 frame_id=self.frame_id, msg=self._m_rw)
        self._publish("evaluation/true_reward", self._m_rw, stamp)
        if last:
            self._publish_joint_state(stamp)
            self._episode_done(stamp)
        else:
            if not self.observation_first:
                self._publish_observation(stamp)
            self._publish_joint_state(stamp)

    def _on_action(self, msg: Any) -> None:
        self.actions_received += 1
        try:
            a = conv.action_from_msg(msg, n_actions=self.task.n_actions,
                                     action_dim=self.action_dim)
        except conv.ConversionError as exc:
            self.drops.drop(exc.reason, f"{exc} (episode {msg.episode_id}, step {msg.step})")
            return
        if not self.in_episode:
            self.drops.drop("not_running", f"action for episode {a.episode_id} step {a.step} "
                            "while no episode is running")
            return
        if a.episode_id != self.episode_id:
            self.drops.drop("stale_episode", f"action for episode {a.episode_id} step {a.step}, "
                            f"current episode {self.episode_id} step {self.t}")
            return
        if a.stamp_ns < self._last_action_stamp:
            self.drops.drop("out_of_order", f"action for episode {a.episode_id} step {a.step} "
                            f"stamped {a.stamp_ns} ns, older than the last accepted action of "
                            f"this episode ({self._last_action_stamp} ns)")
            return
        if self.mode == "lockstep":
            if a.step != self.t or self._held is not None:
                self.drops.drop("stale_step", f"action for step {a.step} of episode "
                                f"{a.episode_id}, waiting for step {self.t}"
                                + (" (paused)" if self._held is not None else ""))
                return
            self._last_action_stamp = a.stamp_ns
            self._buffer_action(msg, a.stamp_ns)
            if self.pause_when_unmatched and self._unmet():
                self._pause(a)
                return
            self.actions_used += 1
            self._step(a.action, a.values)
        else:
            if a.step > self.t:
                self.drops.drop("stale_step", f"action for future step {a.step} of episode "
                                f"{a.episode_id}, current step {self.t}")
                return
            self._last_action_stamp = a.stamp_ns
            self._buffer_action(msg, a.stamp_ns)
            self._latest_action = (a.action, a.values, time.monotonic())

    def _buffer_action(self, msg: Any, stamp: int) -> None:
        """Keep an accepted action for a re-sending to a restarted recorder (the recorder
        records the controller's actions too; the simulator is the one that saw them)."""
        if self.resend.active:
            self._keep(self._topic["action"], stamp, self._trim[type(msg)](self._ser(msg)))

    # ------------------------------------------------------------------ recorder ack / resend
    def _on_ack(self, msg: Any) -> None:
        try:
            a = conv.recorder_ack_from_msg(msg)
        except conv.ConversionError as exc:
            self.ack_drops.drop(exc.reason, str(exc))
            return
        what = self.resend.on_ack(a, time.monotonic())
        if what == "closed":
            self.get_logger().info(f"recorder session {a.session} closed {a.bag}")
        elif what in ("new", "request"):
            self.get_logger().info(f"recorder session {a.session} records {a.bag}"
                                   + (" (asks for a resend)" if what == "request" else ""))
            if what == "request" and self._resend_timer is None:
                self._resend_timer = self.create_timer(0.02, self._on_resend_timer)

    def _session_lost(self) -> bool:
        """A known recorder session whose recorder/ack publisher is no longer matched."""
        return self.resend.lost(self.sub_ack.get_publisher_count())

    def _on_resend_timer(self) -> None:
        """Answer due resend requests once the session's recorder/resend subscription is
        matched (ResendBuffer.due: the gap is known, or resend_wait_s passed)."""
        ready, expired = self.resend.due(time.monotonic(), self._topic.values(),
                                         self.resend_wait_s)
        matched = self.pub_resend.get_subscription_count()
        if matched >= 1 and matched >= self.count_subscribers("recorder/resend"):
            for a in ready:
                self._resend(a)
        for session in expired:
            if session in self.resend.pending:
                self.get_logger().warning(f"recorder session {session} asked for a resend but "
                                          "no recorder/resend subscriber matched; not "
                                          "re-sending")
                self.resend.answered(session, 0)
        if not self.resend.pending and self._resend_timer is not None:
            self._resend_timer.cancel()
            self.destroy_timer(self._resend_timer)
            self._resend_timer = None

    def _resend(self, a: Any) -> None:
        items = self.resend.items_for(a)
        batch = 2000
        for i in range(0, len(items), batch):
            self.pub_resend.publish(conv.resend_batch_msg(a.session, items[i:i + batch],
                                                          stamp_ns=self.now_ns()))
        self.resend.answered(a.session, len(items))
        per_topic: dict = {}
        for t, _ in items:
            per_topic[t] = per_topic.get(t, 0) + 1
        self.get_logger().info(f"re-sent {len(items)} buffered messages to recorder session "
                               f"{a.session}: {json.dumps(per_topic, sort_keys=True)}")

    # ------------------------------------------------------------------ pausing (lockstep)
    def _unmet(self) -> list[str]:
        return [f"{t}: {self._matched(t)}/{n}" for t, n in self._wait_targets
                if self._matched(t) < n]

    def _pause(self, a: Any) -> None:
        self._held = a
        self._paused_since = time.monotonic()
        self.pauses += 1
        self.get_logger().warning(f"pausing before step {self.t} of episode {self.episode_id}: "
                                  f"{', '.join(self._unmet())} matched")
        self._soft_since = None
        self._pause_timer = self.create_timer(0.01, self._check_resume)

    def _check_resume(self) -> None:
        if self._held is None:
            return
        if self._unmet():
            self._soft_since = None
            return
        _hard, soft = self._missing()
        now = time.monotonic()
        if soft:
            if self._soft_since is None:
                self._soft_since = now
            if now - self._soft_since < self.match_timeout_s:
                return
        if self._session_lost():
            # a recorder we buffer for is gone (its ack publisher unmatched): give its
            # restarted session a moment to appear, so its resend request reaches us
            if self._await_since is None:
                self._await_since = now
            if now - self._await_since < self.resend_wait_s:
                return
            self.get_logger().warning(
                f"resuming without a new recorder session after {self.resend_wait_s:g} s "
                f"({len(self.resend.sessions)} session(s) known, "
                f"{self.sub_ack.get_publisher_count()} recorder/ack publisher(s) matched)")
        self._await_since = None
        a, self._held = self._held, None
        self._pause_timer.cancel()
        self.destroy_timer(self._pause_timer)
        dt = now - (self._paused_since or now)
        self.paused_s += dt
        self._paused_since = None
        self.get_logger().info(f"resuming at step {self.t} of episode {self.episode_id} after "
                               f"{dt:.2f} s")
        self.actions_used += 1
        self._step(a.action, a.values)

    def _on_realtime_tick(self) -> None:
        if not self.started or not self.in_episode:
            return
        la = self._latest_action
        if la is not None and (self.action_timeout_s <= 0
                               or time.monotonic() - la[2] <= self.action_timeout_s):
            action, values = la[0], la[1]
            self.actions_used += 1
        else:
            action, values = self._idle_action
            self.idle_steps += 1
        self._step(action, values)

    def _on_timeout_check(self) -> None:
        if not (self.started and self.in_episode) or self._held is not None:
            return
        if time.monotonic() - self._last_obs_time > self.action_timeout_s:
            self.action_timeouts += 1
            self.get_logger().warning(
                f"no valid action for episode {self.episode_id} step {self.t} within "
                f"{self.action_timeout_s:g} s ({self.sub_action.get_publisher_count()} action "
                "publisher(s)); re-publishing the observation", throttle_duration_sec=5.0)
            self._publish_observation(self.now_ns(), again=True)

    # ------------------------------------------------------------------ reset service
    def _on_reset(self, request: Any, response: Any) -> Any:
        stamp = self.now_ns()
        if self.in_episode:
            self._end_episode(conv.EVENT_TRUNCATED, stamp)
        if not self.started:
            self.started = True
            self._run_t0 = time.monotonic()
        self.finished = False
        self._start_episode(int(request.seed) if request.use_seed else None)
        response.success = True
        response.episode_id = self.episode_id
        response.observation = conv.to_float_array(self.obs)
        response.message = f"episode {self.episode_id} started with seed {self.episode_seed}"
        return response

    # ------------------------------------------------------------------ summary / shutdown
    def _rate(self) -> float:
        if self._run_t0 is None or not self.steps:
            return 0.0
        t1 = self._run_t1 if self._run_t1 is not None else time.monotonic()
        return self.steps / max(t1 - self._run_t0, 1e-9)

    def summary(self) -> dict:
        return {
            "node": "simulator", "mode": self.mode, "episodes_ended": self.episodes_ended,
            "episodes_truncated": self.episodes_truncated, "steps": self.steps,
            "transitions_published": self.transitions_published,
            "observations_published": self.observations_published,
            "observations_republished": self.observations_republished,
            "first_episode_id": self.first_episode_id, "last_episode_id": self.episode_id,
            "pauses": self.pauses, "paused_s": round(self.paused_s, 3),
            "actions_received": self.actions_received, "actions_used": self.actions_used,
            "idle_steps": self.idle_steps,
            "actions_dropped": self.drops.total, "dropped": self.drops.as_dict(),
            "action_timeouts": self.action_timeouts, "ack_timeouts": self.ack_timeouts,
            **self.resend.summary(),
            "steps_per_s": round(self._rate(), 1),
        }

    def on_shutdown(self, reason: str) -> None:
        if self.resend.pending:
            try:  # answer pending resend requests now: what the recorder lacks goes with us
                if self.pub_resend.get_subscription_count():
                    for session in list(self.resend.pending):
                        a = self.resend.sessions.get(session)
                        if a is not None and a.resend is not None:
                            self._resend(a)
                    if self.ack_timeout_s > 0:
                        wait_acked(self, {"recorder/resend": self.pub_resend},
                                   min(self.ack_timeout_s, 2.0))
            except Exception:  # the context may be gone already
                pass
        if self._session_lost() and len(self.resend):
            self.get_logger().warning(
                f"{len(self.resend)} buffered messages were never re-sent: a recorder session "
                "died and no new session of its bag asked for them (restart the recorder with "
                "append:=true while the simulator runs)")
        if self.in_episode and self.started and not self.finished:
            try:  # tell listeners the running episode was cut, and let them have it
                self._end_episode(conv.EVENT_TRUNCATED, self.now_ns())
                if self.ack_timeout_s > 0:
                    wait_acked(self, self._outputs, min(self.ack_timeout_s, 1.0))
            except Exception:  # the context may be gone already
                pass
        if self._run_t1 is None:
            self._run_t1 = time.monotonic()
        self.log_summary()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``simulator [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Simulator(context=ctx), args, prog="simulator")


if __name__ == "__main__":
    raise SystemExit(main())
