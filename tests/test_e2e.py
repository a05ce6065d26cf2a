"""End to end over real DDS: simulator, demonstrator, recorder, learner (MCE and ME), executor —
each its own OS process, as `mce_demo` (the README's main job) runs them."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e") / "run"
    env = dict(os.environ)
    env["ROS_LOG_DIR"] = str(out.parent / "log")
    domain = 30 + os.getpid() % 60
    cmd = [str(Path(sys.prefix) / "bin" / "mce_demo"), "--episodes", "12", "--eval-episodes", "6",
           "--out", str(out), "--domain-id", str(domain)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, proc.stdout


def test_learned_policy_reaches_90_percent_of_expert(demo_run):
    out, stdout = demo_run
    s = json.loads((out / "summary.json").read_text())
    assert s["normalised_return"]["mce"] >= 0.9, s
    assert "summary (" in stdout and "[4/4]" in stdout        # progress output while it runs
    for p in s["plots"]:
        assert Path(p).stat().st_size > 10_000


def test_zero_recorded_message_loss(demo_run):
    out, _ = demo_run
    s = json.loads((out / "summary.json").read_text())
    assert s["transitions_published"] == s["transitions_recorded"] == 12 * 50
    # the only drops: observations the simulator re-published after an action timeout (a
    # loaded machine), not recorded twice (duplicates; docs/reliability.md)
    resent = s["simulator"].get("observations_republished", 0)
    assert s["recorder"]["dropped_total"] == resent, s["recorder"]
    if resent:
        assert s["recorder"]["dropped"] == {"/observation": {"duplicate": resent}}
    assert s["simulator"]["transitions_published"] == 12 * 50


def test_independent_reader_decodes_custom_types(demo_run):
    out, _ = demo_run
    from rosbags.highlevel import AnyReader
    with AnyReader([out / "demonstrations"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/transition"]
        assert conns and conns[0].msgtype == "mce_irl_interfaces/msg/Transition"
        n = 0
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            assert len(msg.state) == 4 and len(msg.next_state) == 4 and len(msg.action) == 1
            n += 1
        assert n == 12 * 50
        ends = [c for c in reader.connections if c.topic == "/episode_event"]
        events = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=ends)]
        assert sum(e.event == 1 for e in events) == 12
