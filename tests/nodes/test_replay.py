"""replay republishes a bag (types from the bag) with its timing; a test subscriber gets all."""
from __future__ import annotations

import signal

import numpy as np

from mce_irl_ros.io.bag import BagWriter
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

N_TR, DT_NS = 30, 40_000_000        # 30 transitions, 40 ms apart (1.16 s)
N_STR = 10


def _write_bag(path):
    from std_msgs.msg import String

    t0 = 1_700_000_000_000_000_000
    times = []
    with BagWriter(path) as w:
        w.add_topic("/transition", "mce_irl_interfaces/msg/Transition", QOS_DATA)
        w.add_topic("/chatter", String)
        for k in range(N_TR):
            # uneven gaps (one pause of 200 ms) to see that the timing is the bag's
            lt = t0 + k * DT_NS + (200_000_000 if k >= 20 else 0)
            times.append(lt)
            w.write("/transition", conv.transition_msg(0, k, [k / 10, 0.0, 0.0, 0.0], [1.0],
                                                       [k / 10 + 0.1, 0.0, 0.0, 0.0],
                                                       stamp_ns=lt), lt)
            if k % 3 == 0 and k // 3 < N_STR:
                w.write("/chatter", String(data=f"hello {k}"), lt + 1)
    return np.array(times)


def test_replay_rate_and_topic_filter(procs, tmp_path):
    from mce_irl_interfaces.msg import Transition
    from std_msgs.msg import String

    path = tmp_path / "bag"
    times = _write_bag(path)
    with ros_client() as (node, ex):
        got, chatter = [], []
        # timed by the DDS source timestamp (when replay published), not by when this loaded
        # test process got to run the callback
        node.create_subscription(Transition, "/transition",
                                 lambda m, info: got.append((info["source_timestamp"] / 1e9, m)),
                                 QOS_DATA)
        node.create_subscription(String, "/chatter", chatter.append, QOS_DATA)
        rp = procs.start("replay", args=[str(path), "--rate", "2", "--topics", "/transition"])
        assert spin_until(ex, lambda: len(got) >= N_TR, 30, [rp]), procs.outputs()
        assert wait_exit(rp, 10) == 0, procs.outputs()
        for _ in range(10):
            ex.spin_once(timeout_sec=0.01)
    assert [m.step for _, m in got] == list(range(N_TR)), [m.step for _, m in got]
    assert chatter == []  # filtered out
    assert got[5][1].state[0] == 0.5 and conv.time_to_ns(got[5][1].header.stamp) == times[5]
    rx = np.array([t for t, _ in got])
    want = (times - times[0]) / 1e9 / 2.0          # rate 2: 0.68 s
    span = rx[-1] - rx[0]
    gaps = np.round(np.diff(rx), 4).tolist()
    # roughly preserved: the span within 35 % (replay's own timing on a shared machine) ...
    assert abs(span - want[-1]) < 0.35 * want[-1], (span, want[-1], gaps, rp.summary())
    # ... and the 200 ms pause (100 ms at rate 2) between messages 19 and 20 is the longest gap
    assert gaps[19] > 0.05 and gaps[19] == max(gaps), (gaps, rp.summary())
    s = rp.summary()
    assert s["published"] == {"/transition": N_TR} and s["loops"] == 0, s


def test_replay_loop_ros_params_and_sigint(procs, tmp_path):
    from mce_irl_interfaces.msg import Transition
    from std_msgs.msg import String

    path = tmp_path / "bag"
    _write_bag(path)
    with ros_client() as (node, ex):
        got, chatter = [], []
        node.create_subscription(Transition, "/transition", got.append, QOS_DATA)
        node.create_subscription(String, "/chatter", chatter.append, QOS_DATA)
        rp = procs.start("replay", {"bag": str(path), "rate": 4.0, "loop": True})
        assert spin_until(ex, lambda: len(got) >= 2 * N_TR + 1, 30, [rp]), procs.outputs()
        rp.send(signal.SIGINT)
        assert wait_exit(rp, 10) == 0, procs.outputs()
    steps = [m.step for m in got]
    assert steps[:2 * N_TR] == list(range(N_TR)) * 2  # nothing lost, in order, twice
    assert len(chatter) >= 2 * N_STR
    s = rp.summary()
    assert s["loops"] >= 2 and s["published"]["/transition"] >= 2 * N_TR + 1, s


def _damaged_bag(path) -> tuple[str, int, int]:
    """A bag of N_TR transitions in 3-message chunks with bytes flipped inside one chunk:
    (file, the chunk's byte offset, messages left readable)."""
    from mce_irl_ros.io.bag import BagReader

    t0 = 1_700_000_000_000_000_000
    with BagWriter(path, chunk_size=1) as w:
        w.add_topic("/transition", "mce_irl_interfaces/msg/Transition", QOS_DATA)
        for k in range(N_TR):
            w.write("/transition", conv.transition_msg(0, k, [k / 10, 0.0, 0.0, 0.0], [1.0],
                                                       [k / 10 + 0.1, 0.0, 0.0, 0.0]),
                    t0 + k * 1_000_000)
    with BagReader(path) as r:
        scan = r._scans[0]
        c = scan.chunks[len(scan.chunks) // 2]
        f, off, lost = str(scan.path), c.offset, c.indexed_count
    with open(f, "r+b") as fh:
        fh.seek(c.data_off + c.data_len // 2)
        fh.write(b"\xff\x00\xff\x00")
    return f, off, N_TR - lost


def test_replay_reports_damaged_chunks_and_exits_1(procs, tmp_path):
    """Issue #33 finding 5: a damaged chunk used to be skipped silently (exit 0, fewer
    messages, no warning). Now each is a warning naming file and offset, the summary counts
    it, and the exit code is 1 unless allow_skip_corrupt:=true."""
    f, off, left = _damaged_bag(tmp_path / "bag")
    strict = procs.start("replay", {"bag": str(tmp_path / "bag"), "rate": 50.0,
                                    "wait_for_subscribers": 0}, name="strict")
    lax = procs.start("replay", {"bag": str(tmp_path / "bag"), "rate": 50.0,
                                 "wait_for_subscribers": 0, "allow_skip_corrupt": True},
                      name="lax")
    assert wait_exit(strict, 30) == 1, procs.outputs()
    assert wait_exit(lax, 30) == 0, procs.outputs()
    for p in (strict, lax):
        assert f"{f}: chunk at byte offset {off}" in p.output, p.output
        assert "WARN" in p.output and "skipping it" in p.output, p.output
        s = p.summary()
        assert s["published_total"] == left < N_TR, s
        assert s["skipped_chunks"] == 1 and s["skipped_messages"] == N_TR - left, s
    assert "skipped 1 damaged chunk(s)" in strict.output and "exit 1" in strict.output
