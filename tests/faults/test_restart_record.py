"""Kill -9 and restart, during one lockstep run: the simulator, the demonstrator, the recorder.

simulator (pause_when_unmatched, first_episode_id=-1) + demonstrator + recorder (append) as
real processes; the test only listens to ``episode_event`` to see the run progress.

* simulator killed mid-episode: the restarted one (same command line, first_episode_id=-1)
  starts fresh episode ids; the bag has the killed run's episodes without a hole (the cut
  episode from step 0 up to where it died) and the new run;
* demonstrator killed: the simulator re-publishes the observation every action_timeout_s,
  the restarted demonstrator answers it, nothing is lost;
* recorder killed: DDS unmatches it after the 3 s lease, the simulator pauses; the recorder,
  restarted with the same command line (append), repairs the killed file, continues in the
  next file of the same bag, and the simulator resumes. What the killed recorder never got
  into its bag (its unflushed chunk, and what was sent to it before the lease expired) the
  simulator re-sends from its buffer: the new recorder session asks for it on recorder/ack
  with the stamps the bag ended at. Counted against the simulator's published transitions,
  nothing is lost on transition, observation, action or evaluation/true_reward, and nothing
  is recorded twice; the figures are printed (and written to $MCE_IRL_ROS_FAULT_REPORT if
  set).
"""
from __future__ import annotations

import json
import os
import re
import signal
from collections import Counter
from pathlib import Path

from mce_irl_ros.io import bag
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

H = 20
SIM = {"num_episodes": 0, "episode_length": H, "seed": 1, "wait_for_recorder": True,
       "pause_when_unmatched": True, "action_timeout_s": 0.3, "first_episode_id": -1}
DEMO = {"policy": "random", "seed": 2}


def _kill(p) -> None:
    os.killpg(p.popen.pid, signal.SIGKILL)
    p.popen.wait(10)


def report(name: str, values: dict) -> None:
    print(f"FAULT REPORT {name}: {json.dumps(values, sort_keys=True)}")
    path = os.environ.get("MCE_IRL_ROS_FAULT_REPORT")
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps({"test": name, **values}, sort_keys=True) + "\n")


def test_kill_demonstrator_and_recorder(procs, tmp_path):
    from mce_irl_interfaces.msg import EpisodeEvent

    out = tmp_path / "run"
    rec_params = {"output": str(out), "append": True, "flush_interval_s": 0.2}
    rec = procs.start("recorder", rec_params)
    demo = procs.start("demonstrator", DEMO)
    sim = procs.start("simulator", SIM)
    with ros_client() as (node, ex):
        ends = []
        node.create_subscription(EpisodeEvent, "episode_event",
                                 lambda m: ends.append(m.episode_id) if m.event == 1 else None,
                                 QOS_DATA)

        def progress(n, after=-1, timeout=40):
            """n more END events (of episodes after ``after``), spinning meanwhile."""
            target = sum(e > after for e in ends) + n
            assert spin_until(ex, lambda: sum(e > after for e in ends) >= target, timeout,
                              [sim]), procs.outputs()

        def log(p, pattern, timeout=30):  # wait for a log line, listening meanwhile
            rx = re.compile(pattern)
            assert spin_until(ex, lambda: rx.search(p.output), timeout, [p]), procs.outputs()
            return rx.search(p.output)

        progress(2)
        # --- the simulator dies mid-episode; the restarted one (fresh ids) is recorded too
        _kill(sim)
        sim1 = sim
        sim = procs.start("simulator", SIM, name="simulator2")
        first2 = int(log(sim, r"first episode id (\d+)").group(1))
        progress(2, after=first2 - 1)
        # --- the demonstrator dies mid-episode and is restarted
        _kill(demo)
        demo2 = procs.start("demonstrator", DEMO, name="demonstrator2")
        progress(3)
        # --- the recorder dies; the simulator pauses once DDS unmatches it (~3 s lease)
        _kill(rec)
        log(sim, r"pausing before step")
        rec2 = procs.start("recorder", rec_params, name="recorder2")
        log(rec2, r"appending: file run_1\.mcap")
        resumed_in = int(log(sim, r"resuming at step \d+ of episode (\d+)").group(1))
        # the new recorder session asks for what its bag lacks; the simulator answers once
        # the session records live data on every topic (the gap is then known exactly)
        log(sim, r"re-sent \d+ buffered messages to recorder session")
        progress(3, after=resumed_in)
        sim.send(signal.SIGINT)
        assert wait_exit(sim, 20) == 0, procs.outputs()
    rec2.send(signal.SIGINT)
    assert wait_exit(rec2, 20) == 0, procs.outputs()
    demo2.stop()

    s = sim.summary()
    assert s["action_timeouts"] >= 1 and s["observations_republished"] >= 1, s
    assert s["pauses"] >= 1, s
    # the only drops: answers to a re-published observation after the step was taken
    assert set(s["dropped"]) <= {"stale_step"}, s

    # --- the bag: complete (the killed file repaired), two files, readable by rosbags
    bi = bag.info(out, verify=True)
    assert bi.complete and not bi.problems, (bi.status, bi.problems)
    assert [Path(f.path).name for f in bi.files] == ["run_0.mcap", "run_1.mcap"], bi.files
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as reader:
        keys = {t: [] for t in ("/transition", "/observation", "/action",
                                "/evaluation/true_reward")}
        stamps = {}
        for conn, _t, raw in reader.messages():
            if conn.topic in keys:
                m = reader.deserialize(raw, conn.msgtype)
                k = (int(m.episode_id), int(m.step))
                keys[conn.topic].append(k)
                if conn.topic == "/transition":
                    stamps[k] = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
    for topic, ks in keys.items():
        dup = sorted(k for k, n in Counter(ks).items() if n > 1)
        assert not dup, f"{len(dup)} messages on {topic} recorded twice, e.g. {dup[:3]}"
    tkeys = keys["/transition"]

    # --- the killed simulator's run: complete episodes, then the cut one from step 0 on
    assert sim1.summary() is None
    first = s["first_episode_id"]
    assert first == first2
    run1 = sorted(k for k in tkeys if k[0] < first)
    eps1 = sorted({e for e, _ in run1})
    assert eps1 == list(range(eps1[0], eps1[-1] + 1)) and len(eps1) >= 2, eps1
    assert run1 == [(e, t) for e in eps1[:-1] for t in range(H)] + \
        [(eps1[-1], t) for t in range(len(run1) - H * (len(eps1) - 1))], "a hole in run 1"
    report("simulator_kill", {"transitions_recorded": len(run1), "episodes": len(eps1),
                              "cut_episode_steps": len(run1) - H * (len(eps1) - 1)})

    # --- counted: what the simulator published vs what the bag has, topic by topic. The
    # killed recorder's unflushed chunk and what was sent to it before DDS noticed (~3 s
    # lease) are re-sent by the simulator from its buffer (recorder/ack, recorder/resend).
    published = s["transitions_published"]
    expected = [(first + k // H, k % H) for k in range(published)]
    have = {k for k in tkeys if k[0] >= first}
    assert have <= set(expected), sorted(have - set(expected))[:5]
    missing = [i for i, k in enumerate(expected) if k not in have]
    r2 = rec2.summary()
    report("recorder_kill", {"published": published, "recorded": len(have),
                             "lost": len(missing), "resent_by_simulator": s["messages_resent"],
                             "resent_recorded": r2["resent_recorded"],
                             "resent_skipped_already_in_bag": r2["resent_skipped"],
                             "resend_buffer_peak": s["resend_buffer_peak"],
                             "paused_s": s["paused_s"], "steps_per_s": s["steps_per_s"]})
    assert not missing, (f"{len(missing)} transitions lost, e.g. "
                         f"{[expected[i] for i in missing[:3]]}", s, r2)
    assert s["resend_requests"] == 1 and s["resend_buffer_overflow"] == 0, s
    assert r2["resent_recorded"] > 0 and r2["resend_batches"] >= 1, r2
    for topic in ("/evaluation/true_reward", "/observation", "/action"):
        got = {k for k in keys[topic] if k[0] >= first}
        lost = sorted(set(expected) - got)
        assert not lost, f"{topic}: {len(lost)} of {published} lost, e.g. {lost[:3]}"
