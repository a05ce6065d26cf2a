"""simulator: MuJoCo physics of a task (the built-in point mass, or a gymnasium env) on the
ROS graph (docs/ros_interfaces.md).

Publishes ``joint_states``, ``observation``, ``transition``, ``episode_event`` and
``evaluation/true_reward``; subscribes ``action``; serves ``simulator/reset``.  Lockstep
(default): publish the observation of step t, wait for the action of (episode, t), step,
publish transition, true reward, next observation; after ``episode_length`` steps END, reset,
START.  Realtime: a timer steps at ``control_rate * real_time_factor`` Hz with the latest
action.  Malformed or stale actions are counted by reason and dropped (summary line at exit).
Faults (docs/reliability.md): a dead controller is replaced without a manual step, a killed
recorder gets what it missed re-sent (ros/sim_io.py).

    simulator --ros-args -p num_episodes:=10 -p seed:=3 --params-file config/simulator.yaml
    simulator --ros-args -p task:=seals/Hopper-v1 -p num_episodes:=30 -p seed:=10000
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.runtime import DropCounter, NodeBase, make_task, run

__all__ = ["PARAMS", "Simulator", "main"]


def _import_logic() -> None:
    """The simulator's logic (conversions, sim_io, sim_session: scipy through the task code),
    imported once the rclpy node exists, so that it is discoverable first (issue #31); MuJoCo
    comes later still, with the task, after the topics and the service exist."""
    global conv, SimulatorIO, Episodes, GraceTimer, SimSession, check_action, parse_wait_spec
    global unmet
    from mce_irl_ros.ros import conversions as conv
    from mce_irl_ros.ros.sim_io import SimulatorIO
    from mce_irl_ros.ros.sim_session import (
        Episodes,
        GraceTimer,
        SimSession,
        check_action,
        parse_wait_spec,
        unmet,
    )

_HOUR = 3600.0
PARAMS = ParamSpec("simulator", [
    Param("task", "point_mass", "'point_mass' (the built-in task) or a gymnasium env id with a "
          "Box action space, e.g. seals/Hopper-v1 (fixed-horizon seals variants)."),
    Param("model_path", "", "MJCF model file of the point-mass task; '' = the packaged "
          "mce_irl_ros/tasks/assets/point_mass.xml."),
    Param("episode_length", 50, "Control steps per episode (fixed length; the last transition "
          "has truncated=true); 0 = the task's own (a gymnasium env's TimeLimit).",
          minimum=0, maximum=2 ** 32 - 1),
    Param("seed", 0, "Seed of the first episode; episode k is reset with seed + k. -1 = draw "
          "seeds from OS entropy.", minimum=-1, maximum=2 ** 62),
    Param("num_episodes", 0, "Episodes to run to their END (0 = forever).", minimum=0,
          maximum=2 ** 62),
    Param("first_episode_id", 0, "episode_id of the first episode (then +1 per episode). -1 = "
          "microseconds since the epoch at start-up, so a restarted simulator never reuses an "
          "id (docs/reliability.md).", minimum=-1, maximum=2 ** 63 - 1),
    Param("mode", "lockstep", "'lockstep': step when the action for the current (episode, "
          "step) arrives, as fast as possible; 'realtime': step on a timer with the latest "
          "action.", choices=("lockstep", "realtime")),
    Param("control_rate", 0.0, "Realtime mode: control steps per simulated second; 0 = 1 / "
          "control_dt of the model (10 Hz).", minimum=0.0, maximum=100000.0),
    Param("real_time_factor", 1.0, "Realtime mode: wall-clock speed-up (the timer runs at "
          "control_rate * real_time_factor Hz).", minimum=1e-3, maximum=1000.0),
    Param("exit_when_done", True, "Exit after num_episodes episodes (else stay up, idle, and "
          "keep serving simulator/reset)."),
    Param("action_timeout_s", 1.0, "Lockstep: if no valid action arrives within this time, "
          "warn and re-publish the current observation. Realtime: the latest action expires "
          "after this time (then 'stay'). 0 = never.", minimum=0.0, maximum=_HOUR),
    Param("wait_for_subscribers", 1, "Lockstep start condition. An int N: wait until >= N "
          "publishers are matched on 'action' and >= N subscribers on 'observation'. A list "
          "of topics ('action', 'observation', 'transition', ... optionally 'name:N'): wait "
          "until each has >= N (default 1) matched peers. Realtime mode waits only for listed "
          "topics.", dynamic_typing=True, constraints="an int >= 0 or a list of topics"),
    Param("match_timeout_s", 3.0, "Before the first step, also wait up to this long until "
          "every endpoint already discovered on the simulator's topics is matched.",
          minimum=0.0, maximum=_HOUR),
    Param("wait_for_recorder", False, "Also wait until >= 1 subscriber is matched on "
          "'transition' (a recorder) before stepping, and (up to match_timeout_s) until the "
          "recorder acknowledges (recorder/ack) that it hears the controller's 'action'."),
    Param("pause_when_unmatched", False, "Lockstep: check the start conditions before every "
          "step too; while one is unmet (e.g. the recorder was killed and DDS unmatched it, "
          "~3 s) hold the step and resume once it is met again."),
    Param("evaluation", False, "Evaluation run: fill Transition.reward with the true reward "
          "(else NaN). evaluation/true_reward and EpisodeEvent.episode_return are always "
          "published."),
    Param("ack_timeout_s", 5.0, "Before exiting, wait up to this long until every matched "
          "subscriber has acknowledged everything published; 0 = do not wait.", minimum=0.0,
          maximum=_HOUR),
    Param("ack_every_episode", False, "Also wait for the acknowledgements at each episode end "
          "(bounds a slow subscriber's backlog to one episode; ~50 ms per episode)."),
    Param("observation_first", False, "Lockstep: publish the next observation before "
          "transition / evaluation/true_reward (DDS orders nothing across topics; this lets "
          "the controller work while the simulator publishes the rest)."),
    Param("frame_id", "world", "header.frame_id of the published messages."),
    Param("resend_buffer", 50000, "Keep what was published (and the actions used) since the "
          "oldest acknowledgement of a live recorder (recorder/ack), at most this many "
          "messages, and re-send it on recorder/resend to a restarted recorder that asks. "
          "0 = off.", minimum=0, maximum=100_000_000),
    Param("resend_wait_s", 3.0, "Answer a restarted recorder's resend request once it records "
          "live data on every topic it asks about, or after this long.", minimum=0.0,
          maximum=_HOUR),
])


class Simulator(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("simulator", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        prm = self.prm = self.declare_params(PARAMS)
        self.mode, self.action_timeout_s = prm.mode, prm.action_timeout_s
        _import_logic()
        self._wait_targets = parse_wait_spec(prm.wait_for_subscribers, self.mode,
                                             prm.wait_for_recorder)
        first_id = time.time_ns() // 1000 if prm.first_episode_id < 0 else prm.first_episode_id
        self.drops = DropCounter(self, "action")
        self._grace = GraceTimer(prm.match_timeout_s)
        self._last_wait_log = time.monotonic()
        self._pause_timer: Any = None

        from mce_irl_interfaces.srv import Reset

        # the topics and the service first (no callback runs before the node is spun), then
        # the task (MuJoCo)
        self.io = SimulatorIO(self, self._on_action, frame_id=prm.frame_id,
                              resend_buffer=prm.resend_buffer, resend_wait_s=prm.resend_wait_s)
        self.resend = self.io.resend
        self.srv_reset = self.create_service(Reset, "simulator/reset", self._on_reset)
        self.task = make_task(prm.task, prm.model_path, prm.episode_length)
        self.action_dim = self.task.action_dim
        # the action of a realtime step without a fresh one: 'stay' (index 0) or a zero vector
        self._idle_action = ((0, np.array([0.0])) if self.task.n_actions else
                             (np.zeros(self.action_dim), np.zeros(self.action_dim)))
        self.control_rate = prm.control_rate or 1.0 / self.task.control_dt
        self.session = SimSession(
            self.task, self.io, Episodes(prm.seed, first_id), num_episodes=prm.num_episodes,
            evaluation=prm.evaluation, observation_first=prm.observation_first,
            ack_timeout_s=prm.ack_timeout_s, ack_every_episode=prm.ack_every_episode,
            on_done=self._on_done)
        self.ep, self.stats = self.session.ep, self.session.stats
        if self.mode == "realtime":
            self._step_timer = self.create_timer(
                1.0 / (self.control_rate * prm.real_time_factor), self._on_realtime_tick)
        elif self.action_timeout_s > 0:
            self._timeout_timer = self.create_timer(min(0.1, self.action_timeout_s / 2),
                                                    self._on_timeout_check)
        self._wait_timer = self.create_timer(0.01, self._check_start)
        self.get_logger().info(
            f"{self.task!r} from {self.task.model_path}; mode={self.mode}, "
            f"episode_length={self.task.episode_length}, "
            f"num_episodes={prm.num_episodes or 'inf'}, seed={prm.seed}, first episode id "
            f"{first_id}" + (f", rate={self.control_rate * prm.real_time_factor:g} Hz"
                             if self.mode == "realtime" else ""))

    # ------------------------------------------------------------------ start / pause
    def _check_start(self) -> None:
        if self.session.started:
            self._wait_timer.cancel()
            return
        hard, soft = self.io.missing(self._wait_targets, self.prm.wait_for_recorder)
        now = time.monotonic()
        if hard:
            self._grace.clear()
        elif soft and self._grace.expired(now):
            self.get_logger().warning(f"starting although {', '.join(soft)} after "
                                      f"{self._grace.timeout_s:g} s (incompatible QoS?)")
            soft = []
        if hard or soft:
            if now - self._last_wait_log >= 3.0:
                self.get_logger().info("waiting for " + ", ".join(hard + soft))
                self._last_wait_log = now
            return
        self._wait_timer.cancel()
        self._begin()

    def _begin(self) -> None:
        if self._wait_targets:
            self.get_logger().info("consumers matched (" + ", ".join(
                f"{t}: {self.io.matched(t)}" for t, _ in self._wait_targets) + "); starting")
        self.session.begin()

    def _pause(self, a: Any) -> None:
        self.session.pause(a)
        self.get_logger().warning(f"pausing before step {self.ep.t} of episode {self.ep.id}: "
                                  f"{', '.join(unmet(self._wait_targets, self.io.matched))} "
                                  "matched")
        self._grace.clear()
        if self._pause_timer is not None:   # one left by a reset while paused
            self.destroy_timer(self._pause_timer)
        self._pause_timer = self.create_timer(0.01, self._check_resume)

    def _check_resume(self) -> None:
        s = self.session
        if s.held is None:  # the held action was void (a reset)
            self.destroy_timer(self._pause_timer)
            self._pause_timer = None
            return
        if unmet(self._wait_targets, self.io.matched):
            self._grace.clear()
            return
        now = time.monotonic()
        soft = self.io.missing(self._wait_targets, self.prm.wait_for_recorder)[1]
        if (soft and not self._grace.expired(now)) or not self.io.resume_held(now):
            return
        self.destroy_timer(self._pause_timer)
        self._pause_timer, a = None, s.held
        dt = s.unpause()
        self.get_logger().info(f"resuming at step {self.ep.t} of episode {self.ep.id} after "
                               f"{dt:.2f} s")
        s.use(a)

    def _on_done(self) -> None:
        if self.prm.exit_when_done:
            self.request_exit(0, "all episodes done")

    # ------------------------------------------------------------------ callbacks
    def _on_action(self, msg: Any) -> None:
        s = self.session
        s.stats.actions_received += 1
        try:
            a = conv.action_from_msg(msg, n_actions=self.task.n_actions,
                                     action_dim=self.action_dim)
        except conv.ConversionError as exc:
            self.drops.drop(exc.reason, f"{exc} (episode {msg.episode_id}, step {msg.step})")
            return
        lockstep, ep = self.mode == "lockstep", self.ep
        bad = check_action(a, running=ep.running, episode_id=ep.id, step=ep.t,
                           last_stamp=ep.last_stamp, lockstep=lockstep,
                           paused=s.held is not None)
        if bad is not None:
            self.drops.drop(*bad)
            return
        ep.last_stamp = a.stamp_ns
        self.io.keep_action(msg, a.stamp_ns)
        if not lockstep:
            s.latest_action = (a.action, a.values, time.monotonic())
        elif self.prm.pause_when_unmatched and unmet(self._wait_targets, self.io.matched):
            self._pause(a)
        else:
            s.use(a)

    def _on_realtime_tick(self) -> None:
        self.session.realtime_tick(self._idle_action, self.action_timeout_s)

    def _on_timeout_check(self) -> None:
        s = self.session
        if not (s.started and self.ep.running) or s.held is not None:
            return
        if time.monotonic() - s.last_obs_time > self.action_timeout_s:
            self.stats.action_timeouts += 1
            self.get_logger().warning(
                f"no valid action for episode {self.ep.id} step {self.ep.t} within "
                f"{self.action_timeout_s:g} s ({self.io.sub_action.get_publisher_count()} "
                "action publisher(s)); re-publishing the observation", throttle_duration_sec=5.0)
            s.publish_observation(self.now_ns(), again=True)

    def _on_reset(self, request: Any, response: Any) -> Any:
        self.session.reset(int(request.seed) if request.use_seed else None)
        response.success, response.episode_id = True, self.ep.id
        response.observation = conv.to_float_array(self.session.obs)
        response.message = f"episode {self.ep.id} started with seed {self.ep.episode_seed}"
        return response

    # ------------------------------------------------------------------ summary / shutdown
    def summary(self) -> dict:
        return {"node": "simulator", "mode": self.mode, **self.stats.summary(),
                "first_episode_id": self.ep.first_id, "last_episode_id": self.ep.id,
                "actions_dropped": self.drops.total, "dropped": self.drops.as_dict(),
                **self.resend.summary()}

    def on_shutdown(self, reason: str) -> None:
        s = self.session
        self.io.answer_pending(self.prm.ack_timeout_s)
        try:
            if self.ep.running and s.started and not s.finished:
                s.end_episode(conv.EVENT_TRUNCATED, self.now_ns())  # tell listeners it was cut
            # let every matched subscriber have what was published: a reader that refuses
            # samples while it is full (the bounded profile) leaves them in our writers
            if self.prm.ack_timeout_s > 0:
                self.io.wait_acked(self.prm.ack_timeout_s)
        except Exception:  # noqa: BLE001 - the context may be gone already
            pass
        if self.stats.run_t1 is None:
            self.stats.run_t1 = time.monotonic()
        self.log_summary()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``simulator [--ros-args -p name:=value --params-file FILE]``."""
    return run(lambda ctx, argv: Simulator(context=ctx), args, prog="simulator")


if __name__ == "__main__":
    raise SystemExit(main())
