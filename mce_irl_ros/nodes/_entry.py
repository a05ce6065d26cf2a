"""Console-script entry points of the nodes (setup.py): a quiet Ctrl-C from the first instant.

A node module's imports (rclpy, numpy, scipy, the task code) take a second or more, and a
SIGINT in that time (Ctrl-C right after ``ros2 run`` / ``ros2 launch``) used to end the process
with a KeyboardInterrupt traceback. Each console script enters here instead: SIGINT and SIGTERM
are handled before the node module is imported, and a signal that arrives before the node's
run loop has installed its own handlers (:func:`mce_irl_ros.ros.runtime.run`, which restores
these when it is done) ends the process at once, quietly, with exit code 0 -- the run loop's
code for a signal, so ``ros2 launch`` logs "finished cleanly" for it: nothing is open yet.

Only the standard library is imported at the top of this module.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys

__all__ = ["demonstrator", "executor", "foxglove_bridge", "learner", "recorder", "replay",
           "simulator"]


def _quiet_exit(signum, frame) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a closed pipe: nothing more to say
            pass
    os._exit(0)


def _enter(name: str) -> int:
    """Install the quiet handlers, then import ``mce_irl_ros.nodes.<name>`` and run its main."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _quiet_exit)
    try:
        module = importlib.import_module(f"mce_irl_ros.nodes.{name}")
    except KeyboardInterrupt:  # a SIGINT raised by a handler installed by an import
        _quiet_exit(signal.SIGINT, None)
    return module.main()


def simulator() -> int:
    return _enter("simulator")


def demonstrator() -> int:
    return _enter("demonstrator")


def recorder() -> int:
    return _enter("recorder")


def learner() -> int:
    return _enter("learner")


def executor() -> int:
    return _enter("executor")


def replay() -> int:
    return _enter("replay")


def foxglove_bridge() -> int:
    return _enter("foxglove_bridge")
