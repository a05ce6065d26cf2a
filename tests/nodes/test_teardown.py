"""ros/teardown.TeardownWatchdog: the rclpy/DDS teardown after a node's ``on_shutdown`` is
bounded.  A stuck stage is reported by name with the thread stacks and the process exits with
the node's own code; a hang that holds the GIL (the watchdog thread cannot run) is ended by
the C-level faulthandler backstop with code 1.  Real processes for the exits, since
``os._exit`` is the point."""
from __future__ import annotations

import io
import subprocess
import sys
import textwrap
import threading
import time

from mce_irl_ros.ros.teardown import TeardownWatchdog


def test_watchdog_reports_the_stuck_stage_and_exits_with_the_nodes_code():
    exits, out, release = [], io.StringIO(), threading.Event()
    with TeardownWatchdog("recorder", code_of=lambda: 3, timeout_s=0.2, stream=out,
                          exit_fn=lambda c: (exits.append(c), release.set())) as wd:
        wd.stage = "executor.shutdown"
        assert release.wait(10), "the watchdog never fired"
    assert wd.fired and exits == [3]
    text = out.getvalue()
    assert "teardown stuck for 0.2 s in executor.shutdown" in text, text
    assert "exiting with code 3" in text and "Thread stacks" in text, text
    assert "test_watchdog_reports_the_stuck_stage" in text, text   # this thread's stack


def test_watchdog_stays_quiet_when_the_teardown_finishes():
    exits, out = [], io.StringIO()
    with TeardownWatchdog("recorder", timeout_s=0.3, stream=out, exit_fn=exits.append) as wd:
        wd.stage = "node.destroy_node"
    time.sleep(0.6)
    assert not wd.fired and exits == [] and out.getvalue() == ""


def _run(body: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    code = "from mce_irl_ros.ros.teardown import TeardownWatchdog\n" + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout)


def test_stuck_teardown_process_exits_with_the_nodes_code():
    t0 = time.monotonic()
    p = _run("""
        import time
        with TeardownWatchdog("simulator", code_of=lambda: 7, timeout_s=0.5) as wd:
            wd.stage = "rclpy.try_shutdown"
            time.sleep(60)      # releases the GIL, like a wait in DDS
        """)
    assert p.returncode == 7, (p.returncode, p.stderr)
    assert time.monotonic() - t0 < 20
    assert "stuck for 0.5 s in rclpy.try_shutdown" in p.stderr, p.stderr
    assert "time.sleep(60)" in p.stderr or "<string>" in p.stderr, p.stderr   # the main stack


def test_a_hang_holding_the_gil_is_ended_by_the_faulthandler_backstop():
    # catastrophic backtracking: re holds the GIL for minutes, so only a C thread can act
    p = _run("""
        import re
        with TeardownWatchdog("learner", code_of=lambda: 0, timeout_s=0.3, backstop=True,
                              backstop_s=0.7) as wd:
            wd.stage = "context.destroy"
            re.match(r"(a+)+$", "a" * 64 + "b")
        """)
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert "Timeout (0:00:01)!" in p.stderr, p.stderr     # faulthandler's dump_traceback_later
