"""Two simulators in node namespaces (/sim1, /sim2), each with its demonstrator, recorded by
one root-namespace recorder that is killed (-9) and restarted mid-run (docs/deployment.md,
"Several simulators"): every node runs with a ``dds_profile`` file for the two namespaces
(MCE_IRL_ROS_FASTDDS_PROFILE), so their data readers have the sample limit and no node warns
that one has not.

The simulators' ``recorder/ack`` and ``recorder/resend`` are remapped to the recorder's root
names. Each simulator pauses when the recorder is unmatched, buffers its own topics, and answers
the new recorder session's request with what the bag lacks of them. Counted per namespace
against each simulator's published transitions: nothing lost, nothing recorded twice, on
transition, observation, action and evaluation/true_reward.
"""
from __future__ import annotations

import os
import re
import signal
from collections import Counter

from mce_irl_ros.io import bag
from mce_irl_ros.ros import dds
from mce_irl_ros.ros.qos import QOS_DATA
from tests.faults.test_restart_record import report
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

H = 10
NS = ("/sim1", "/sim2")
TOPICS = ("transition", "observation", "action", "episode_event", "evaluation/true_reward")
REMAP = ["--ros-args", "-r", "recorder/ack:=/recorder/ack", "-r",
         "recorder/resend:=/recorder/resend"]


def test_kill_the_recorder_of_two_namespaced_simulators(procs, ros_domain, tmp_path):
    from mce_irl_interfaces.msg import EpisodeEvent

    profile = tmp_path / "mce_dds.xml"
    profile.write_text(dds.bounded_profile_xml(
        [t for ns in NS for t in dds.namespaced_topics(ns)]), encoding="utf-8")
    env = {k: v for k, v in ros_domain.items()
           if k not in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")}
    env["MCE_IRL_ROS_FASTDDS_PROFILE"] = str(profile)

    out = tmp_path / "run"
    rec_params = {"output": str(out), "append": True, "flush_interval_s": 0.2,
                  "topics": [f"{ns}/{t}" for ns in NS for t in TOPICS]}
    rec = procs.start("recorder", rec_params, env=env)
    sims, demos = {}, {}
    for k, ns in enumerate(NS, 1):
        demos[ns] = procs.start("demonstrator", {"policy": "random", "seed": k},
                                args=["--ros-args", "-r", f"__ns:={ns}"],
                                name=f"demonstrator{k}", env=env)
        sims[ns] = procs.start("simulator", {"num_episodes": 0, "episode_length": H,
                                             "seed": 100 * k, "wait_for_recorder": True,
                                             "pause_when_unmatched": True,
                                             "action_timeout_s": 0.3},
                               args=[*REMAP, "-r", f"__ns:={ns}"], name=f"simulator{k}", env=env)
    with ros_client() as (node, ex):
        ends = {ns: [] for ns in NS}
        for ns in NS:
            node.create_subscription(
                EpisodeEvent, f"{ns}/episode_event",
                lambda m, ns=ns: ends[ns].append(m.episode_id) if m.event == 1 else None,
                QOS_DATA)
        alive = list(sims.values())

        def progress(n, timeout=60):
            """n more END events in each namespace."""
            target = {ns: len(ends[ns]) + n for ns in NS}
            assert spin_until(ex, lambda: all(len(ends[ns]) >= target[ns] for ns in NS),
                              timeout, alive), procs.outputs()

        def log(p, pattern, timeout=30):
            rx = re.compile(pattern)
            assert spin_until(ex, lambda: rx.search(p.output), timeout, [p]), procs.outputs()

        progress(2)
        os.killpg(rec.popen.pid, signal.SIGKILL)
        rec.popen.wait(10)
        for s in sims.values():
            log(s, r"pausing before step")
        rec2 = procs.start("recorder", rec_params, name="recorder2", env=env)
        log(rec2, r"appending: file run_1\.mcap")
        for s in sims.values():
            log(s, r"re-sent \d+ buffered messages to recorder session", timeout=40)
        progress(2)
        for s in sims.values():
            s.send(signal.SIGINT)
        for s in sims.values():
            assert wait_exit(s, 20) == 0, procs.outputs()
    rec2.send(signal.SIGINT)
    assert wait_exit(rec2, 20) == 0, procs.outputs()
    for d in demos.values():
        d.stop()

    for p in procs.procs:   # the dds_profile file names every reader's topic
        assert "no reader sample limit" not in p.output, (p.name, p.output)
        assert "Fast DDS profile not used" not in p.output, (p.name, p.output)

    bi = bag.info(out, verify=True)
    assert bi.complete and not bi.problems, (bi.status, bi.problems)
    keys: dict[str, list] = {f"{ns}/{t}": [] for ns in NS for t in TOPICS}
    with bag.BagReader(out) as r:
        for m in r.messages():
            if m.topic in keys and not m.topic.endswith("episode_event"):
                keys[m.topic].append((int(m.msg.episode_id), int(m.msg.step)))
    figures = {}
    for ns, sim in sims.items():
        s = sim.summary()
        assert s["pauses"] >= 1 and s["resend_requests"] == 1, s
        assert s["resend_buffer_overflow"] == 0, s
        first, published = s["first_episode_id"], s["transitions_published"]
        expected = {(first + k // H, k % H) for k in range(published)}
        for t in ("transition", "observation", "action", "evaluation/true_reward"):
            got = keys[f"{ns}/{t}"]
            dup = sorted(k for k, n in Counter(got).items() if n > 1)
            assert not dup, f"{ns}/{t}: {len(dup)} recorded twice, e.g. {dup[:3]}"
            lost = sorted(expected - set(got))
            assert not lost, f"{ns}/{t}: {len(lost)} of {published} lost, e.g. {lost[:3]}"
            # the observation after the last transition, and the demonstrator's answer to it,
            # may be there too (the simulator was stopped before it stepped)
            nxt = {(first + published // H, published % H)} if t in ("observation", "action") \
                else set()
            assert set(got) <= expected | nxt, (f"{ns}/{t}", sorted(set(got) - expected)[:3])
        figures[ns] = {"published": published, "resent": s["messages_resent"],
                       "paused_s": s["paused_s"]}
    r2 = rec2.summary()
    assert r2["resent_recorded"] > 0, r2
    report("namespaced_recorder_kill", {"per_namespace": figures,
                                        "resent_recorded": r2["resent_recorded"],
                                        "resent_skipped": r2["resent_skipped"]})
