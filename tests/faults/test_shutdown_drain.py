"""A simulator stopped with SIGINT lets a slow subscriber have everything it published.

With the bounded Fast DDS profile (the default; named here, whatever this process chose) a data
reader holds at most 8 samples; what it refuses waits in the simulator's writer, which resends
it as the reader takes its samples. So at SIGINT a slow subscriber's backlog is in the
simulator's process, and it is lost unless the simulator waits for the acknowledgements before
it exits (``ack_timeout_s``; the wait was capped at 1 s before). Here a reader that takes 10 ms
per message (~100/s) listens to a realtime simulator stepping at 200 Hz for ~3 s: it falls
~300 transitions behind, which take ~3 s to drain, within ``ack_timeout_s`` = 15 s.
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

from tests.nodes._ros_helpers import procs, ros_domain, wait_exit  # noqa: F401

SIM = {"mode": "realtime", "control_rate": 200.0, "num_episodes": 0, "episode_length": 100000,
       "seed": 1, "ack_timeout_s": 15.0}


def _count(log) -> int:
    """The reader's last ``COUNT`` line (0 before the first)."""
    counts = re.findall(r"^COUNT (\d+)$", log.read_text(), flags=re.M)
    return int(counts[-1]) if counts else 0


def test_sigint_waits_for_a_slow_reader(procs, ros_domain, tmp_path):
    # the bounded profile for both processes (each decides again what a parent's configure_dds
    # chose: ros/dds), so the test holds under MCE_IRL_ROS_FASTDDS_PROFILE=unbounded too
    env = dict(ros_domain, MCE_IRL_ROS_FASTDDS_PROFILE="bounded")
    log = open(tmp_path / "reader.log", "w+")
    reader = subprocess.Popen([sys.executable, "-m", "tests.faults._slow_reader", "0.01"],
                              env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while "READY" not in (tmp_path / "reader.log").read_text():
            assert reader.poll() is None and time.monotonic() < deadline, \
                (tmp_path / "reader.log").read_text()
            time.sleep(0.05)
        sim = procs.start("simulator", SIM, env=env)
        assert sim.wait_output(r"first episode id", 60), procs.outputs()
        time.sleep(3.0)
        t0 = time.monotonic()
        sim.send(signal.SIGINT)
        assert wait_exit(sim, 40) == 0, procs.outputs()
        waited = time.monotonic() - t0
        published = sim.summary()["transitions_published"]
        # the reader still takes the <= 8 samples it holds; what the simulator's writer had not
        # delivered when it exited never comes
        deadline = time.monotonic() + 10
        while _count(tmp_path / "reader.log") < published and time.monotonic() < deadline:
            time.sleep(0.05)
        reader.send_signal(signal.SIGINT)
        reader.wait(20)
        out = (tmp_path / "reader.log").read_text()
    finally:
        if reader.poll() is None:
            reader.kill()
        log.close()
    received = int(re.search(r"RECEIVED (\d+)", out).group(1))
    print(f"published {published}, received {received}, simulator exit took {waited:.1f} s")
    assert published >= 300, (published, procs.outputs())
    assert received == published, (received, published, out, procs.outputs())
