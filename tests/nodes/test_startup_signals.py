"""Ctrl-C / SIGTERM while a node is still importing (issue #31): the console scripts enter
through mce_irl_ros.nodes._entry, which handles both signals before the node module's imports;
such a signal ends the process quietly (exit 0, no KeyboardInterrupt traceback)."""
from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from tests.nodes._ros_helpers import procs, ros_domain  # noqa: F401 - fixtures

_SIGTERM_BIT = 1 << (signal.SIGTERM - 1)


def _entry_handlers_installed(pid: int) -> bool:
    """SIGTERM is caught: the entry's handler is in place (Python itself catches only SIGINT),
    and the node module's imports are starting."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) & _SIGTERM_BIT)
    return False


@pytest.mark.parametrize("node, sig", [("recorder", signal.SIGINT), ("learner", signal.SIGTERM)])
def test_signal_during_imports_is_quiet(procs, tmp_path, node, sig):  # noqa: F811
    p = procs.start(node, {"output": str(tmp_path / "out")})
    deadline = time.monotonic() + 20
    while p.alive() and not _entry_handlers_installed(p.popen.pid):
        assert time.monotonic() < deadline, "the entry's handlers were never installed"
        time.sleep(0.001)
    p.send(sig)
    rc = p.wait(20)
    out = p.output
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out
    assert rc == 0, out
    # it ended during its imports: the node never started (its start-up log line is not there)
    assert "recording" not in out and "shutting down" not in out, out
