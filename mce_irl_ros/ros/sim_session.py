"""The simulator's ROS-free bookkeeping: its start condition, which actions it accepts, the
episode ids / seeds / steps, and its counters.

* :func:`parse_wait_spec`: ``wait_for_subscribers`` is an int N (lockstep: >= N publishers on
  ``action`` and >= N subscribers on ``observation``) or a list of topics ``'name'`` /
  ``'name:N'`` (each has >= N matched peers); ``wait_for_recorder`` adds ``transition: 1``.
* :func:`check_action`: the drop reason of an action (``not_running``, ``stale_episode``,
  ``out_of_order``, ``stale_step``) or None (its values are checked by the conversions).
* :class:`Episodes`: episode ``k`` (0-based, counting resets) is reset with ``seed + k``
  (``seed`` -1: seeds from OS entropy); ids count up from ``first_episode_id``.
* :class:`GraceTimer`: how long a soft condition (a discovered endpoint not matched yet) may
  hold the start or a resume.
* :class:`SimStats`: the counters of the summary line.
* :class:`SimSession`: the episodes themselves (reset, step, END, pause), publishing through
  a sink (ros/sim_io.py on the graph).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mce_irl_ros.ros.conversions import EVENT_END, EVENT_START, EVENT_TRUNCATED
from mce_irl_ros.ros.params import ConfigError

__all__ = ["OUTPUT_TOPICS", "parse_wait_spec", "check_action", "unmet", "Episodes",
           "GraceTimer", "SimStats", "SimSession"]

#: The simulator's output topics (relative names).
OUTPUT_TOPICS = ("joint_states", "observation", "transition", "episode_event",
                 "evaluation/true_reward")


def parse_wait_spec(spec: Any, mode: str, wait_for_recorder: bool) -> list[tuple[str, int]]:
    """``[(topic, count)]`` of the start condition, or a ConfigError naming the parameter."""
    targets: list[tuple[str, int]] = []
    if isinstance(spec, bool) or spec is None:
        raise ConfigError("parameter 'wait_for_subscribers' must be an int or a list of "
                          f"topics, got {spec!r}")
    if isinstance(spec, int):
        if spec < 0:
            raise ConfigError(f"parameter 'wait_for_subscribers' must be >= 0, got {spec}")
        if spec and mode == "lockstep":
            targets += [("action", spec), ("observation", spec)]
    elif isinstance(spec, str):
        items = [s for s in spec.replace(",", " ").split() if s]
        return parse_wait_spec(items or 0, mode, wait_for_recorder)
    else:
        for item in spec:
            if not isinstance(item, str):
                raise ConfigError("parameter 'wait_for_subscribers' list entries must be "
                                  f"topic names, got {item!r}")
            name, _, n = item.partition(":")
            name = name.strip().lstrip("/")
            if name not in OUTPUT_TOPICS and name != "action":
                raise ConfigError(f"parameter 'wait_for_subscribers': unknown topic {name!r} "
                                  f"(one of action, {', '.join(OUTPUT_TOPICS)})")
            try:
                k = int(n) if n else 1
            except ValueError:
                raise ConfigError(f"parameter 'wait_for_subscribers': bad count in "
                                  f"{item!r}") from None
            targets.append((name, k))
    if wait_for_recorder and not any(t == "transition" for t, _ in targets):
        targets.append(("transition", 1))
    return targets


def unmet(targets: list[tuple[str, int]], matched: Callable[[str], int]) -> list[str]:
    """The start conditions not met now, as ``'topic: have/want'``."""
    return [f"{t}: {matched(t)}/{n}" for t, n in targets if matched(t) < n]


def check_action(a: Any, *, running: bool, episode_id: int, step: int, last_stamp: int,
                 lockstep: bool, paused: bool) -> tuple[str, str] | None:
    """``(reason, detail)`` to drop the decoded action ``a`` (conversions.ActionData), or None
    to use it: lockstep takes the action of the current step only (none while paused),
    realtime any of the current episode up to the current step."""
    where = f"episode {a.episode_id} step {a.step}"
    if not running:
        return "not_running", f"action for {where} while no episode is running"
    if a.episode_id != episode_id:
        return "stale_episode", (f"action for {where}, current episode {episode_id} "
                                 f"step {step}")
    if a.stamp_ns < last_stamp:
        return "out_of_order", (f"action for {where} stamped {a.stamp_ns} ns, older than the "
                                f"last accepted action of this episode ({last_stamp} ns)")
    if lockstep and (a.step != step or paused):
        return "stale_step", (f"action for step {a.step} of episode {a.episode_id}, waiting "
                              f"for step {step}" + (" (paused)" if paused else ""))
    if not lockstep and a.step > step:
        return "stale_step", (f"action for future step {a.step} of episode {a.episode_id}, "
                              f"current step {step}")
    return None


class Episodes:
    """The running episode: id, seed, step ``t``, return; ``last_stamp`` of its accepted
    actions."""

    def __init__(self, seed: int, first_episode_id: int, rng: Any = None):
        self.seed = int(seed)
        self.first_id = int(first_episode_id)
        self.id = self.first_id - 1
        self.index = 0
        self.episode_seed = 0
        self.t = 0
        self.ret = 0.0
        self.running = False
        self.last_stamp = -1
        self._rng = rng if rng is not None else np.random.default_rng()  # for seed -1 only

    def next_seed(self) -> int:
        if self.seed >= 0:
            return self.seed + self.index
        return int(self._rng.integers(0, 2 ** 63))

    def start(self, seed: int | None = None) -> int:
        """Begin the next episode (``seed`` None: the next of the sequence); its seed."""
        self.episode_seed = self.next_seed() if seed is None else int(seed)
        self.index += 1
        self.id += 1
        self.t = 0
        self.ret = 0.0
        self.running = True
        self.last_stamp = -1
        return self.episode_seed

    def stepped(self, reward: float) -> int:
        """One step done with ``reward``; the step index it had."""
        t = self.t
        self.t = t + 1
        self.ret += reward
        return t


class GraceTimer:
    """``expired(now)``: a condition has held for at least ``timeout_s`` since it was first
    seen (``clear()`` when it no longer holds)."""

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self.since: float | None = None

    def clear(self) -> None:
        self.since = None

    def expired(self, now: float) -> bool:
        if self.since is None:
            self.since = now
        return now - self.since >= self.timeout_s


@dataclass
class SimStats:
    """The simulator's counters (the summary line)."""

    episodes_ended: int = 0
    episodes_truncated: int = 0
    steps: int = 0
    transitions_published: int = 0
    observations_published: int = 0
    observations_republished: int = 0
    pauses: int = 0
    paused_s: float = 0.0
    actions_received: int = 0
    actions_used: int = 0
    idle_steps: int = 0
    action_timeouts: int = 0
    ack_timeouts: int = 0
    run_t0: float | None = None
    run_t1: float | None = None

    def rate(self) -> float:
        """Steps per second of wall time between the first step and the end."""
        if self.run_t0 is None or not self.steps:
            return 0.0
        t1 = self.run_t1 if self.run_t1 is not None else time.monotonic()
        return self.steps / max(t1 - self.run_t0, 1e-9)

    def summary(self) -> dict[str, Any]:
        out = asdict(self)
        del out["run_t0"], out["run_t1"]
        out["paused_s"] = round(self.paused_s, 3)
        out["steps_per_s"] = round(self.rate(), 1)
        return out


class SimSession:
    """The episodes of one simulator run, ROS-free: resets, steps and what each publishes,
    through ``sink`` (ros/sim_io.SimulatorIO, or a test double) with the methods ``now_ns()``,
    ``observation(obs, episode_id, step, stamp, again)``, ``joint_state(task, stamp)``,
    ``event(event, episode_id, steps, episode_return, seed, stamp)``, ``transition(episode_id,
    step, state, values, next_state, reward, truncated, stamp)``, ``true_reward(episode_id,
    step, reward, stamp)``, ``wait_acked(timeout_s) -> bool`` and ``info(text)``.

    ``task``: reset(seed) -> observation, step(action) -> (observation, reward, info),
    ``episode_length``, ``joint_state()``.  ``on_done()`` is called once ``num_episodes``
    episodes have ENDed."""

    def __init__(self, task: Any, sink: Any, episodes: Episodes, *, num_episodes: int = 0,
                 evaluation: bool = False, observation_first: bool = False,
                 ack_timeout_s: float = 0.0, ack_every_episode: bool = False,
                 on_done: Callable[[], None] = lambda: None):
        self.task, self.sink, self.ep, self.stats = task, sink, episodes, SimStats()
        self.num_episodes, self.evaluation = int(num_episodes), bool(evaluation)
        self.observation_first = bool(observation_first)
        self.ack_timeout_s, self.ack_every_episode = float(ack_timeout_s), ack_every_episode
        self.on_done = on_done
        self.obs = task.observation
        self.started = self.finished = False
        self.held: Any | None = None              # the action of a paused step
        self.paused_since: float | None = None
        self.latest_action: tuple[Any, Any, float] | None = None   # realtime
        self.last_obs_time = time.monotonic()

    # ---- episodes
    def begin(self) -> None:
        self.started, self.stats.run_t0 = True, time.monotonic()
        self.start_episode()

    def start_episode(self, seed: int | None = None) -> None:
        if self.held is not None:  # a reset while paused: the held action is void
            self.unpause()
        self.obs = self.task.reset(self.ep.start(seed))
        self.latest_action = None
        stamp = self.sink.now_ns()
        self.sink.event(EVENT_START, self.ep.id, 0, math.nan, self.ep.episode_seed, stamp)
        self.publish_observation(stamp)
        self.sink.joint_state(self.task, stamp)

    def end_episode(self, event: int, stamp: int) -> None:
        self.ep.running = False
        self.sink.event(event, self.ep.id, self.ep.t, self.ep.ret, self.ep.episode_seed, stamp)
        if event == EVENT_END:
            self.stats.episodes_ended += 1
        else:
            self.stats.episodes_truncated += 1

    def reset(self, seed: int | None) -> None:
        """simulator/reset: truncate the running episode, start the next one."""
        if self.ep.running:
            self.end_episode(EVENT_TRUNCATED, self.sink.now_ns())
        if not self.started:
            self.started, self.stats.run_t0 = True, time.monotonic()
        self.finished = False
        self.start_episode(seed)

    def _episode_done(self, stamp: int) -> None:
        self.end_episode(EVENT_END, stamp)
        n, stats = self.num_episodes, self.stats
        last = bool(n) and stats.episodes_ended >= n
        if last:
            stats.run_t1 = time.monotonic()
        if self.ack_timeout_s > 0 and (last or self.ack_every_episode) and \
                not self.sink.wait_acked(self.ack_timeout_s):
            stats.ack_timeouts += 1
        if not last:
            self.start_episode()
            return
        self.finished = True
        rate = stats.rate()
        self.sink.info(f"done: {stats.episodes_ended} episodes, {stats.steps} steps"
                       + (f" ({rate:.0f} steps/s)" if rate else ""))
        self.on_done()

    # ---- stepping
    def publish_observation(self, stamp: int, again: bool = False) -> None:
        self.sink.observation(self.obs, self.ep.id, self.ep.t, stamp, again)
        if again:
            self.stats.observations_republished += 1
        else:
            self.stats.observations_published += 1
        self.last_obs_time = time.monotonic()

    def step(self, action: Any, values: Any) -> None:
        """One control step with ``action`` (``values``: the action as sent, for the
        transition) and what it publishes; the episode's last step ends it."""
        state, sink = self.obs, self.sink
        next_obs, reward, _info = self.task.step(action)
        stamp = sink.now_ns()
        self.obs = next_obs
        t = self.ep.stepped(reward)
        self.stats.steps += 1
        last = self.ep.t >= self.task.episode_length
        first = self.observation_first and not last
        if first:
            self.publish_observation(stamp)  # the consumer computes while we publish the rest
        sink.transition(self.ep.id, t, state, values, next_obs,
                        reward if self.evaluation else math.nan, last, stamp)
        self.stats.transitions_published += 1
        sink.true_reward(self.ep.id, t, reward, stamp)
        if not (last or first):
            self.publish_observation(stamp)
        sink.joint_state(self.task, stamp)
        if last:
            self._episode_done(stamp)

    def use(self, a: Any) -> None:
        """Step with the accepted action ``a`` (conversions.ActionData)."""
        self.stats.actions_used += 1
        self.step(a.action, a.values)

    def realtime_tick(self, idle: tuple[Any, Any], timeout_s: float) -> None:
        """A realtime step: the latest action unless older than ``timeout_s`` (0 = never
        expires), else ``idle``."""
        if not self.started or not self.ep.running:
            return
        la = self.latest_action
        if la is not None and (timeout_s <= 0 or time.monotonic() - la[2] <= timeout_s):
            self.stats.actions_used += 1
            self.step(la[0], la[1])
        else:
            self.stats.idle_steps += 1
            self.step(*idle)

    # ---- pausing (lockstep)
    def pause(self, a: Any) -> None:
        self.held, self.paused_since = a, time.monotonic()
        self.stats.pauses += 1

    def unpause(self) -> float:
        """Forget the held action; seconds paused."""
        now = time.monotonic()
        dt = now - (self.paused_since or now)
        self.held = self.paused_since = None
        self.stats.paused_s += dt
        return dt
