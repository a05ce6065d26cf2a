"""ros/sim_session.py: the simulator's bookkeeping and episodes without rclpy (a recording
sink and a tiny task stand in for the graph and MuJoCo)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mce_irl_ros.ros.conversions import EVENT_END, EVENT_START, EVENT_TRUNCATED
from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.sim_session import (
    Episodes,
    GraceTimer,
    SimSession,
    SimStats,
    check_action,
    parse_wait_spec,
    unmet,
)


def test_parse_wait_spec():
    assert parse_wait_spec(1, "lockstep", False) == [("action", 1), ("observation", 1)]
    assert parse_wait_spec(2, "realtime", False) == []
    assert parse_wait_spec(0, "lockstep", True) == [("transition", 1)]
    assert parse_wait_spec(["/transition:2", "action"], "realtime", True) == [
        ("transition", 2), ("action", 1)]
    assert parse_wait_spec("observation, joint_states:3", "lockstep", False) == [
        ("observation", 1), ("joint_states", 3)]
    assert parse_wait_spec("", "lockstep", False) == []
    for bad, words in [(True, "must be an int"), (-2, ">= 0"), ([3], "topic names"),
                       (["nope"], "unknown topic 'nope'"), (["action:x"], "bad count")]:
        with pytest.raises(ConfigError, match="wait_for_subscribers") as ei:
            parse_wait_spec(bad, "lockstep", False)
        assert words in str(ei.value)


def test_unmet():
    have = {"action": 1, "observation": 0}
    assert unmet([("action", 1), ("observation", 2)], have.get) == ["observation: 0/2"]


def _a(ep, step, stamp=10):
    return SimpleNamespace(episode_id=ep, step=step, stamp_ns=stamp)


def test_check_action():
    kw = dict(running=True, episode_id=3, step=5, last_stamp=10, lockstep=True, paused=False)
    assert check_action(_a(3, 5), **kw) is None
    assert check_action(_a(3, 5), **{**kw, "running": False})[0] == "not_running"
    assert check_action(_a(4, 5), **kw)[0] == "stale_episode"
    assert check_action(_a(3, 5, 9), **kw)[0] == "out_of_order"
    assert check_action(_a(3, 4), **kw)[0] == "stale_step"
    reason, detail = check_action(_a(3, 5), **{**kw, "paused": True})
    assert reason == "stale_step" and detail.endswith("(paused)")
    rt = {**kw, "lockstep": False}
    assert check_action(_a(3, 2), **rt) is None                # realtime: any step so far
    assert check_action(_a(3, 6), **rt)[0] == "stale_step"


def test_episodes_and_seeds():
    e = Episodes(seed=7, first_episode_id=100)
    assert e.start() == 7 and e.id == 100 and e.t == 0 and e.running
    assert e.stepped(1.5) == 0 and e.stepped(2.0) == 1 and e.t == 2 and e.ret == 3.5
    assert e.start() == 8 and e.id == 101 and e.ret == 0.0 and e.last_stamp == -1
    assert e.start(seed=42) == 42 and e.start() == 10       # the sequence counts resets
    r = Episodes(seed=-1, first_episode_id=0, rng=np.random.default_rng(0))
    assert r.start() != r.start()


def test_grace_timer():
    g = GraceTimer(1.0)
    assert not g.expired(10.0) and not g.expired(10.5) and g.expired(11.0)
    g.clear()
    assert not g.expired(11.2)


class _Task:
    episode_length = 3
    observation = np.zeros(2)

    def reset(self, seed):
        self.seed, self.k = seed, 0
        return np.zeros(2)

    def step(self, action):
        self.k += 1
        return np.full(2, float(self.k)), 1.0, {}

    def joint_state(self):
        return None


class _Sink:
    def __init__(self):
        self.log, self.clock = [], 0

    def now_ns(self):
        self.clock += 1
        return self.clock

    def observation(self, obs, ep, t, stamp, again=False):
        self.log.append(("obs", ep, t, again))

    def joint_state(self, task, stamp):
        self.log.append(("js",))

    def event(self, event, ep, steps, ret, seed, stamp):
        self.log.append(("event", event, ep, steps, None if math.isnan(ret) else ret, seed))

    def transition(self, ep, t, state, values, next_state, reward, truncated, stamp):
        self.log.append(("tr", ep, t, truncated, None if math.isnan(reward) else reward))

    def true_reward(self, ep, t, reward, stamp):
        self.log.append(("rw", ep, t))

    def wait_acked(self, timeout_s):
        self.log.append(("acked",))
        return True

    def info(self, text):
        self.log.append(("info", text))


def _session(**kw):
    done = []
    sink = _Sink()
    s = SimSession(_Task(), sink, Episodes(5, 0), on_done=lambda: done.append(1), **kw)
    return s, sink, done


def test_session_lockstep_episode_order():
    s, sink, done = _session(num_episodes=1, ack_timeout_s=1.0)
    s.begin()
    assert sink.log == [("event", EVENT_START, 0, 0, None, 5), ("obs", 0, 0, False), ("js",)]
    sink.log.clear()
    s.use(SimpleNamespace(action=0, values=np.zeros(1)))
    assert sink.log == [("tr", 0, 0, False, None), ("rw", 0, 0), ("obs", 0, 1, False), ("js",)]
    for _ in range(2):
        s.use(SimpleNamespace(action=0, values=np.zeros(1)))
    tail = sink.log[-6:]                         # the last step: no next observation
    assert tail[:3] == [("tr", 0, 2, True, None), ("rw", 0, 2), ("js",)]
    assert tail[3] == ("event", EVENT_END, 0, 3, 3.0, 5) and tail[4] == ("acked",)
    assert tail[5][1].startswith("done: 1 episodes, 3 steps")
    assert s.finished and done == [1]
    st = s.stats.summary()
    assert st["steps"] == 3 and st["episodes_ended"] == 1 and st["actions_used"] == 3
    assert st["observations_published"] == 3 and st["transitions_published"] == 3


def test_session_observation_first_evaluation_reset_pause():
    s, sink, done = _session(observation_first=True, evaluation=True)
    s.begin()
    sink.log.clear()
    s.step(0, np.zeros(1))
    assert sink.log[:2] == [("obs", 0, 1, False), ("tr", 0, 0, False, 1.0)]
    s.pause(SimpleNamespace(action=0, values=np.zeros(1)))
    assert s.held is not None and s.stats.pauses == 1
    s.reset(seed=99)                                   # a reset while paused: held is void
    assert s.held is None and s.ep.id == 1 and s.ep.episode_seed == 99
    assert ("event", EVENT_TRUNCATED, 0, 1, 1.0, 5) in sink.log
    assert s.stats.episodes_truncated == 1 and not done
    s.publish_observation(7, again=True)
    assert s.stats.observations_republished == 1


def test_session_realtime_tick():
    s, sink, _ = _session()
    s.realtime_tick((0, np.zeros(1)), 1.0)             # not started: nothing
    assert s.stats.steps == 0
    s.begin()
    s.realtime_tick((0, np.zeros(1)), 1.0)
    assert s.stats.idle_steps == 1
    import time
    s.latest_action = (1, np.ones(1), time.monotonic())
    s.realtime_tick((0, np.zeros(1)), 1.0)
    assert s.stats.actions_used == 1 and s.stats.steps == 2


def test_stats_rate():
    st = SimStats()
    assert st.rate() == 0.0
    st.run_t0, st.run_t1, st.steps = 1.0, 3.0, 10
    assert st.rate() == 5.0 and st.summary()["steps_per_s"] == 5.0
    assert "run_t0" not in st.summary()
