"""The end of a node process: the rclpy / DDS teardown after a node's ``on_shutdown``, bounded
by :class:`TeardownWatchdog`, and :func:`flush_and_exit` (``os._exit`` after flushing the
standard streams and logging)."""
from __future__ import annotations

import faulthandler
import os
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import rclpy

__all__ = ["TEARDOWN_TIMEOUT_S", "TeardownWatchdog", "teardown", "flush_and_exit"]


#: Seconds the rclpy/DDS teardown of a finished node may take before the watchdog ends the
#: process with the node's exit code (it normally takes milliseconds).
TEARDOWN_TIMEOUT_S = 10.0


class TeardownWatchdog:
    """Bounds the teardown after a node's ``on_shutdown``: a daemon thread waits
    ``timeout_s``; if the teardown has not finished by then it prints which ``stage`` hung and
    every thread's Python stack to stderr, and calls ``exit_fn(code_of())`` (``os._exit``).
    That thread needs the GIL, so with ``backstop`` a C-level faulthandler timer also dumps the
    stacks and exits (code 1) ``backstop_s`` later, for a hang that holds the GIL; it stays
    armed through interpreter exit and is only used where the process is ours to end."""

    def __init__(self, prog: str, *, code_of: Callable[[], int] = lambda: 0,
                 timeout_s: float | None = None, backstop: bool = False,
                 backstop_s: float = 20.0, exit_fn: Callable[[int], Any] | None = None,
                 stream=None) -> None:
        self.prog = prog
        self.code_of = code_of
        self.timeout_s = TEARDOWN_TIMEOUT_S if timeout_s is None else float(timeout_s)
        self.backstop = backstop
        self.backstop_s = float(backstop_s)
        self.exit_fn = exit_fn or flush_and_exit
        self.stream = stream
        self.stage = "start"
        self.fired = False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="teardown-watchdog", daemon=True)

    def __enter__(self) -> TeardownWatchdog:
        if self.backstop:
            faulthandler.dump_traceback_later(self.timeout_s + self.backstop_s, exit=True,
                                              file=self.stream or sys.__stderr__)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._done.set()   # the faulthandler backstop stays armed until the process exits

    def _watch(self) -> None:
        if self._done.wait(self.timeout_s):
            return
        self.fired = True
        out = self.stream or sys.__stderr__
        code = self.code_of()
        try:
            names = {t.ident: t.name for t in threading.enumerate()}
            stacks = "".join(f"--- thread {names.get(ident, ident)}\n" + "".join(traceback.format_stack(frame))
                             for ident, frame in sys._current_frames().items()
                             if ident != threading.get_ident())
            print(f"[WARN] {self.prog}: rclpy/DDS teardown stuck for {self.timeout_s:g} s in "
                  f"{self.stage}; on_shutdown had returned, exiting with code {code}. "
                  f"Thread stacks:\n{stacks}", file=out, flush=True)
        finally:
            self.exit_fn(code)


def teardown(node: Any, executor: Any, ctx: Any, wd: TeardownWatchdog, *,
             half_built: Sequence[Any] = ()) -> None:
    """Destroy the node, the executor and the context, each step named in ``wd.stage``.
    ``half_built``: nodes whose constructor raised (a refused configuration); destroyed first,
    so that no node of ``ctx`` is left alive when it shuts down."""
    steps = [("half_built.destroy_node", n.destroy_node) for n in half_built]
    if node is not None:
        if executor is not None:
            steps.append(("executor.remove_node", lambda: executor.remove_node(node)))
        steps.append(("node.destroy_node", node.destroy_node))
    if executor is not None:
        steps.append(("executor.shutdown", executor.shutdown))
    steps.append(("rclpy.try_shutdown", lambda: rclpy.try_shutdown(context=ctx)))
    steps.append(("context.destroy", ctx.destroy))
    for stage, step in steps:
        wd.stage = stage
        try:
            step()
        except Exception:  # noqa: BLE001 - teardown of a finished node: nothing left to save
            pass
    wd.stage = "done"


def flush_and_exit(code: int) -> None:
    """Leave the process now with ``code``, after flushing Python's standard streams and
    logging handlers (the node's files are closed before this is called)."""
    import logging

    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        try:
            if stream is not None:
                stream.flush()
        except Exception:  # noqa: BLE001
            pass
    try:
        logging.shutdown()
    except Exception:  # noqa: BLE001
        pass
    os._exit(int(code))
