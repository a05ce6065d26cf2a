"""Runs the launch_testing tests of tests/launch/ (launch_*.py) with the `launch_test` command.

launch_testing's pytest plugin is switched off in the project's pytest (pytest.ini), so the
launch_testing files run in their own process, each in its own ROS_DOMAIN_ID-isolated
environment inherited from `make test`, and this test asserts that they passed.
"""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
LAUNCH_TEST = Path(sys.executable).parent / "launch_test"
FILES = sorted(HERE.glob("launch_*.py"))


@pytest.mark.skipif(not LAUNCH_TEST.exists(), reason="launch_testing is not installed (make venv)")
@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_launch_testing_file_passes(path, tmp_path):
    env = dict(os.environ, MCE_LAUNCH_TEST_DIR=str(tmp_path), PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.executable).parent.parent))
    env.setdefault("ROS_LOG_DIR", str(HERE.parents[1] / "log" / "ros"))
    log = tmp_path / "launch_test.log"
    with open(log, "w") as f:   # its own session: on a timeout the nodes it started go too
        p = subprocess.Popen([str(LAUNCH_TEST), str(path), "--junit-xml",
                              str(tmp_path / "junit.xml")], stdout=f, stderr=subprocess.STDOUT,
                             env=env, cwd=tmp_path, start_new_session=True)
    try:
        rc = p.wait(timeout=150)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        rc = "timeout (150 s)"
    text = log.read_text()
    assert rc == 0, f"launch_test {path.name}: {rc}\n{text[-8000:]}"
    assert "FAILED" not in text and "Ran 2 tests" in text, text[-8000:]
