"""Console-script entry points of the nodes (setup.py): a quiet Ctrl-C from the first instant.

A node module's imports (rclpy, numpy, scipy, the task code) take a second or more, and a
SIGINT in that time (Ctrl-C right after ``ros2 run`` / ``ros2 launch``) used to end the process
with a KeyboardInterrupt traceback. Each console script enters here instead: SIGINT and SIGTERM
are handled before the node module is imported, and a signal that arrives before the node's
run loop has installed its own handlers (:func:`mce_irl_ros.ros.runtime.run`, which restores
these when it is done) ends the process at once, quietly, with exit code 0 -- the run loop's
code for a signal, so ``ros2 launch`` logs "finished cleanly" for it: nothing is open yet.

The handlers are installed when this module is imported (the console script's first import
after ``re`` / ``sys``), through the interpreter's built-in ``_signal`` (the ``signal`` module's
enum set-up alone takes milliseconds). What is left is the interpreter's own start-up (``site``
and the ``.pth`` files of the environment, ~0.1 s; longer under load): a SIGINT in that time still
ends the process with the interpreter's KeyboardInterrupt, before any code of this package runs.
"""
from __future__ import annotations

import _signal  # built in, already loaded: the handlers go in before any other import
import os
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


def _install() -> None:
    for s in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(s, _quiet_exit)


_install()


def _enter(name: str) -> int:
    """Import ``mce_irl_ros.nodes.<name>`` (the quiet handlers in place) and run its main;
    ``name`` is one of this module's own entries (``__all__``), never outside input."""
    if name not in __all__:
        raise ValueError(f"no node entry {name!r}")
    _install()   # again: a caller may have changed them since this module was imported
    try:
        import importlib

        module = importlib.import_module(f"mce_irl_ros.nodes.{name}")
    except KeyboardInterrupt:  # a SIGINT raised by a handler installed by an import
        _quiet_exit(_signal.SIGINT, None)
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
