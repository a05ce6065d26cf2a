"""simulator + demonstrator + recorder as real processes on an isolated DDS domain.

* a few lockstep episodes -> the bag opens with rosbags' AnyReader (custom types decoded from
  the embedded schema) and holds exactly the transitions the simulator published;
* SIGKILL of the recorder mid-run -> bag.info says incomplete, bag.repair makes it readable.
"""
from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np

from mce_irl_ros.io import bag
from tests.nodes._ros_helpers import procs, ros_domain, wait_exit  # noqa: F401

EPISODES = 3
H = 20


def test_lockstep_episodes_recorded_completely(procs, tmp_path):
    out = tmp_path / "run"
    rec = procs.start("recorder", {"output": str(out), "stop_after_episodes": EPISODES})
    demo = procs.start("demonstrator", {"episode_length": H, "seed": 1, "samples_per_pair": 8})
    sim = procs.start("simulator", {"num_episodes": EPISODES, "episode_length": H, "seed": 5,
                                    "wait_for_recorder": True})
    try:
        assert wait_exit(sim, 60) == 0, procs.outputs()
        assert wait_exit(rec, 20) == 0, procs.outputs()
        demo.stop(signal.SIGINT)
    except BaseException:
        print(procs.outputs())
        raise
    s_sim, s_rec, s_demo = sim.summary(), rec.summary(), demo.summary()
    assert s_sim and s_rec and s_demo, procs.outputs()
    n = EPISODES * H
    assert s_sim["transitions_published"] == n
    assert s_sim["episodes_ended"] == EPISODES and s_sim["actions_dropped"] == 0
    assert s_demo["actions_published"] == n and s_demo["observations_dropped"] == 0
    assert s_rec["recorded"]["/transition"] == s_sim["transitions_published"]
    assert s_rec["recorded"]["/observation"] == s_sim["observations_published"]
    assert s_rec["recorded"]["/action"] == n
    assert s_rec["recorded"]["/episode_event"] == 2 * EPISODES  # START + END each
    assert s_rec["dropped_total"] == 0, (s_rec["dropped"], procs.outputs())

    bi = bag.info(out)
    assert bi.complete, bi.problems
    assert bi.episodes == EPISODES
    counts = {t.name: t.message_count for t in bi.topics}
    assert counts["/transition"] == n

    # an independent reader decodes the custom types from the embedded schema
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(out)]) as reader:
        by_topic = {}
        for conn, _ts, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    trs = by_topic["/transition"]
    assert len(trs) == n
    keys = sorted((int(m.episode_id), int(m.step)) for m in trs)
    assert keys == [(e, t) for e in range(EPISODES) for t in range(H)]
    for m in trs:
        assert len(m.state) == 4 and len(m.next_state) == 4 and len(m.action) == 1
        assert np.all(np.isfinite(m.state)) and math.isnan(m.reward)
        assert m.truncated == (m.step == H - 1) and not m.done
    ends = [m for m in by_topic["/episode_event"] if m.event == 1]
    assert [int(m.steps) for m in ends] == [H] * EPISODES
    assert [int(m.seed) for m in ends] == [5, 6, 7]
    # true rewards are published on the evaluation topic, one per step
    assert len(by_topic["/evaluation/true_reward"]) == n
    assert {m.reward_model_id for m in by_topic["/evaluation/true_reward"]} == {"ground_truth"}
    js = by_topic["/joint_states"][0]
    assert list(js.name) == ["x", "y"] and len(js.position) == 2


def test_sigkill_recorder_then_repair(procs, tmp_path):
    out = tmp_path / "killed"
    rec = procs.start("recorder", {"output": str(out), "flush_interval_s": 0.2})
    procs.start("demonstrator", {"policy": "random"})
    sim = procs.start("simulator", {"num_episodes": 0, "wait_for_recorder": True})
    try:
        # wait until data is on disk (the writer flushes every 0.2 s), then kill it mid-episode
        deadline = time.monotonic() + 40
        seen = 0
        while time.monotonic() < deadline:
            if (out / "metadata.yaml").exists():
                try:
                    seen = bag.info(out, count_episodes=False).message_count
                except bag.BagError:
                    seen = 0
                if seen >= 600:
                    break
            assert rec.alive() and sim.alive(), procs.outputs()
            time.sleep(0.05)
        assert seen >= 600, procs.outputs()
        rec.send(signal.SIGKILL)
        rec.wait(5)
    finally:
        procs.close()
    before = bag.info(out)
    assert not before.complete and before.status in ("incomplete", "corrupt"), before
    rep = bag.repair(out)
    assert rep.changed, rep.summary()
    after = bag.info(out)
    assert after.complete, (after.problems, rep.summary())
    assert after.message_count >= seen
    assert after.message_count >= before.message_count
    # readable by an independent reader after the repair
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(out)]) as reader:
        n = sum(1 for c, _t, _r in reader.messages() if c.topic == "/transition")
    assert n == {t.name: t.message_count for t in after.topics}["/transition"] > 0
