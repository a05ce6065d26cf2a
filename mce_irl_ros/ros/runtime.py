"""The node base class and the run loop shared by the node shells: typed parameters
(:mod:`mce_irl_ros.ros.params`), drop counters, the summary line, the 1 Hz status on
``/diagnostics`` (:mod:`mce_irl_ros.ros.diagnostics`), and the process life
(context, executor, clean SIGINT/SIGTERM shutdown, bounded teardown).  The topic contract is
in :mod:`mce_irl_ros.ros.qos`, the DDS profile and waits in :mod:`mce_irl_ros.ros.dds`.

The run loop (:func:`run`)
--------------------------
* ``rclpy.init`` on a private Context with rclpy's own signal handlers off; Python
  handlers for SIGINT and SIGTERM set a flag.  (rclpy.experimental.EventsExecutor's
  ``spin()`` blocks in C++ so Python handlers never run, it ignored SIGTERM, and its
  ``spin()`` also never fired timers here; so we never call ``spin()``.)
* The executor is spun from the main thread in slices:
  ``spin_until_future_complete(node.exit_future, timeout_sec=0.1)``; between slices the
  signal flag and ``node.exit_future`` are checked, so shutdown takes at most ~0.1 s.
  Everything ROS happens on that one thread: the EventsExecutor deadlocked when another
  thread used a client (``call_async``) or called ``rclpy.shutdown``.
* Fast DDS gets a 50 ms writer heartbeat (:func:`mce_irl_ros.ros.dds.configure_dds`), so
  acknowledgements and the repair of samples a late-matching reader missed take milliseconds,
  not seconds, and a 3 s participant lease, so a killed peer is unmatched after ~3 s (default 20 s).
* Shutdown: ``node.on_shutdown(reason)`` (close bags, log the summary line), then the node
  is destroyed and the context shut down and destroyed, bounded by :class:`~mce_irl_ros.ros.teardown.TeardownWatchdog`
  (:data:`~mce_irl_ros.ros.teardown.TEARDOWN_TIMEOUT_S`; a stuck teardown is logged with its stage and thread stacks,
  and the process exits with the node's code).  Run as a console script the process then
  leaves through ``os._exit``: interpreter finalization is skipped.  Exit codes: 0
  normal/signal, 1 a callback raised, 2 a start-up error (bad parameter, bad model path: one
  line on stderr).
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.ros import diagnostics as diag
from mce_irl_ros.ros.dds import configure_dds, unlimited_data_readers
from mce_irl_ros.ros.model_files import check_model_file
from mce_irl_ros.ros.params import ConfigError, Param, ParamError, ParamSpec
from mce_irl_ros.ros.teardown import TeardownWatchdog, flush_and_exit, teardown

#: While :func:`run`'s factory builds the node (else None): the NodeBase instances constructed.
#: A subclass that refuses its configuration raises out of ``__init__`` with its rclpy node (DDS
#: participant, rosout publisher) already built; ``run`` destroys it before the context shuts
#: down. Nodes built outside ``run`` (in-process callers, tests) are not recorded (nor kept).
_building: list[NodeBase] | None = None

__all__ = ["ConfigError", "NodeBase", "DropCounter", "run", "make_executor", "make_task",
           "SUMMARY_PREFIX", "parse_summary", "ros_cli_args"]


def make_task(task: str, model_path: str, episode_length: int):
    """The task a simulator / demonstrator steps or acts in (tasks.registry: ``model_path``
    '' = packaged, ``episode_length`` 0 = the task's own), or a ConfigError naming the
    parameter. A model file is checked (:func:`~mce_irl_ros.ros.model_files.check_model_file`)
    before MuJoCo sees it."""
    from mce_irl_ros.tasks import registry

    try:
        d = registry.get(task)
        if model_path and d.uses_model_file:
            check_model_file(model_path)
        return registry.make_task(task, model_path, episode_length)
    except registry.TaskError as exc:
        raise ConfigError(f"parameter {exc.param!r}: {exc}" if exc.param else str(exc)) \
            from None


class NodeBase(Node):
    """rclpy Node with typed parameters (:mod:`mce_irl_ros.ros.params`), an exit future and
    a summary line."""

    #: parameters every node has (declared by ``NodeBase.__init__``).
    BASE_PARAMS = ParamSpec("node", [
        Param("executor", "events", "Executor that spins this node: 'events' "
              "(rclpy.experimental.EventsExecutor, faster) or 'single' "
              "(SingleThreadedExecutor).", choices=("events", "single")),
        Param("diagnostics_period_s", 1.0, "Period in seconds of the node's status on "
              "/diagnostics (diagnostic_msgs/DiagnosticArray: its summary as key/values, WARN "
              "when messages were dropped in the period); 0 = off.", minimum=0.0,
              maximum=60.0, constraints="0 = off, else >= 0.1"),
    ])

    def __init__(self, node_name: str, **kwargs: Any):
        super().__init__(node_name, **kwargs)
        if _building is not None:   # run() is building it: destroyed if its __init__ raises
            _building.append(self)
        self.exit_future = Future()
        self.exit_code = 0
        self.exit_reason = ""
        self.started_at = time.monotonic()
        self._specs: list[ParamSpec] = []
        self._drop_counters: list[DropCounter] = []
        base = self.declare_params(self.BASE_PARAMS)
        self.executor_kind = base.executor
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._start_diagnostics(base.diagnostics_period_s)

    # ---- parameters
    def declare_params(self, spec: ParamSpec) -> Any:
        """Declare the parameters of ``spec`` (descriptions, ranges, read-only flags) and
        return their checked values as attributes.  A bad value raises :class:`ConfigError`
        naming the parameter (exit 2 from :func:`run`)."""
        try:
            values = spec.declare(self)
        except ParamError as exc:
            raise ConfigError(str(exc)) from None
        self._specs.append(spec)
        return values

    def _on_set_parameters(self, parameters: list) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        for spec in self._specs:
            reason = spec.check_update(parameters)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # ---- lifecycle
    def request_exit(self, code: int = 0, reason: str = "") -> None:
        """Ask the run loop to stop after the current callback."""
        if not self.exit_future.done():
            self.exit_code = code
            self.exit_reason = reason
            self.exit_future.set_result(code)

    @property
    def exit_requested(self) -> bool:
        return self.exit_future.done()

    def on_shutdown(self, reason: str) -> None:
        """Called once by :func:`run` before the node is destroyed (override; the context is
        still valid). The default logs the summary line."""
        self.log_summary()

    def summary(self) -> dict[str, Any]:
        return {"node": self.get_name()}

    def log_summary(self) -> None:
        self.get_logger().info(SUMMARY_PREFIX + json_dumps(self.summary(), lenient=True,
                                                             sort_keys=True))

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ---- /diagnostics (mce_irl_ros.ros.diagnostics)
    def diagnostic_level(self) -> tuple[int, str] | None:
        """Override: ``(level, message)`` of this node's /diagnostics status (levels in
        :mod:`mce_irl_ros.ros.diagnostics`), or None for the default (WARN when messages were
        dropped in the last period, else OK)."""
        return None

    def drop_counts(self) -> dict[str, int]:
        """Every :class:`DropCounter` of this node: ``{"<what>: <reason>": count}``."""
        out: dict[str, int] = {}
        for c in self._drop_counters:
            for reason, n in c.counts.items():
                key = f"{c.what}: {reason}"
                out[key] = out.get(key, 0) + n
        return out

    def diagnostic_status(self) -> Any:
        """This node's :class:`~mce_irl_ros.ros.diagnostics.Status` now; the drop counts of
        the previous call are the baseline of "dropped in the last period"."""
        name = self.get_fully_qualified_name().lstrip("/")
        try:
            drops = self.drop_counts()
            status = diag.build_status(
                name, self.summary(), drops_before=self._diag_drops, drops_now=drops,
                period_s=self._diag_period, uptime_s=time.monotonic() - self.started_at,
                override=self.diagnostic_level())
            self._diag_drops = drops
            return status
        except Exception as exc:  # noqa: BLE001 - a status, never a crash of the node
            return diag.error_status(name, exc)

    def publish_diagnostics(self) -> None:
        self._diag_pub.publish(diag.to_message([self.diagnostic_status()],
                                               self.get_clock().now().to_msg()))

    def create_subscription(self, *args: Any, **kwargs: Any) -> Any:
        """rclpy's, plus a warning when the subscription reads a data topic that the bounded
        Fast DDS profile in use gives no sample limit: a namespaced node with the package
        profile (:func:`mce_irl_ros.ros.dds.unlimited_data_readers`). Those made while
        :func:`run` builds the node are said in one line once it is built, later ones (a
        lifecycle node's configure) as they are made."""
        sub = super().create_subscription(*args, **kwargs)
        st = self._unlimited_state()
        topic = sub.topic_name
        if topic not in st["said"] and unlimited_data_readers([topic]):
            st["said"].add(topic)
            st["pending"].append(topic)
            if st["built"]:
                self.say_unlimited_readers()
        return sub

    def say_unlimited_readers(self) -> None:
        """Log the data topics found by :meth:`create_subscription` so far (one warning), and
        say later ones as they are made."""
        st = self._unlimited_state()
        st["built"] = True
        if not st["pending"]:
            return
        topics, st["pending"] = st["pending"], []
        self.get_logger().warning(
            f"no reader sample limit on {', '.join(topics)}: the Fast DDS profile in use names "
            "the data topics absolutely, so a flood of large messages can fill this node's "
            "memory up to the topics' depth. Write a profile that names them with 'dds_profile "
            f"--namespace {self.get_namespace()} -o FILE' and start the nodes with "
            "MCE_IRL_ROS_FASTDDS_PROFILE=FILE (docs/reliability.md)")

    def _unlimited_state(self) -> dict:
        """What :meth:`create_subscription` found and said; made on first use (rclpy may
        subscribe inside ``Node.__init__``, before ours runs)."""
        return self.__dict__.setdefault("_unlimited",
                                        {"said": set(), "pending": [], "built": False})

    def _start_diagnostics(self, period_s: float) -> None:
        self._diag_period = period_s
        self._diag_drops: dict[str, int] = {}
        self._diag_pub = self._diag_timer = None
        if period_s == 0:
            return
        if period_s < 0.1:
            raise ConfigError(f"parameter 'diagnostics_period_s' must be 0 (off) or >= 0.1, "
                              f"got {period_s!r}")
        from diagnostic_msgs.msg import DiagnosticArray

        self._diag_pub = self.create_publisher(DiagnosticArray, diag.TOPIC,
                                               diag.qos_diagnostics())
        self._diag_timer = self.create_timer(period_s, self.publish_diagnostics)


SUMMARY_PREFIX = "summary "


def parse_summary(text: str, node: str | None = None) -> dict | None:
    """The last ``summary {...}`` JSON object logged in ``text`` (optionally for ``node``)."""
    found = None
    for line in text.splitlines():
        i = line.find(": " + SUMMARY_PREFIX + "{")
        if i < 0:
            continue
        try:
            d = json.loads(line[i + 2 + len(SUMMARY_PREFIX):])
        except ValueError:
            continue
        if node is None or d.get("node") == node:
            found = d
    return found


class DropCounter:
    """Counts dropped (malformed) messages by reason and logs one clear throttled line."""

    def __init__(self, node: Node, what: str, *, throttle_s: float = 1.0):
        self._logger = node.get_logger()
        registry = getattr(node, "_drop_counters", None)
        if registry is not None:    # a NodeBase: its /diagnostics status counts these drops
            registry.append(self)
        self.what = what
        self.counts: dict[str, int] = {}
        self.total = 0
        self._throttle = throttle_s
        self._last_log = -math.inf
        self._suppressed = 0

    def drop(self, reason: str, detail: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.total += 1
        now = time.monotonic()
        if now - self._last_log >= self._throttle:
            extra = f" (+{self._suppressed} more since last report)" if self._suppressed else ""
            self._logger.warning(
                f"dropped {self.what}: {detail}{extra}; totals {self.total} "
                f"{json_dumps(self.counts, sort_keys=True)}")
            self._last_log = now
            self._suppressed = 0
        else:
            self._suppressed += 1

    def as_dict(self) -> dict[str, int]:
        return dict(sorted(self.counts.items()))


# --------------------------------------------------------------------------- run loop


def make_executor(kind: str, context: Context):
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # pragma: no cover - older rclpy
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class _Signals:
    """SIGINT / SIGTERM set a flag.  Once shutdown has begun (:meth:`shutting_down`), one more
    signal is tolerated (``ros2 launch`` without a terminal forwards a second SIGINT, which
    must not interrupt the closing of a bag); a third one kills the process the default way."""

    #: signals tolerated after shutdown began before the default action is restored.
    TOLERATED = 1

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}
        self._late = -1  # signals seen since shutdown began; -1: not shutting down

    def _handler(self, signum: int, frame: Any) -> None:
        if self._late < 0:
            self.signum = signum
            return
        self._late += 1
        if self._late > self.TOLERATED:
            self.restore()
            os.kill(os.getpid(), signum)

    def shutting_down(self) -> None:
        self._late = 0

    def install(self) -> None:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._previous[s] = signal.signal(s, self._handler)

    def restore(self) -> None:
        for s, h in self._previous.items():
            try:
                signal.signal(s, h)
            except (TypeError, ValueError):
                pass
        self._previous.clear()


def _config_exceptions() -> tuple:
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterException,
    )

    return (ConfigError, InvalidParameterTypeException, InvalidParameterValueException,
            ParameterException)


def run(factory: Callable[[Context, list[str]], NodeBase], args: Sequence[str] | None = None,
        *, prog: str, console: bool | None = None) -> int:
    """Create the node with ``factory(context, argv)`` and spin it until it asks to exit or a
    SIGINT/SIGTERM arrives. Returns the process exit code (see the module docstring).
    ``console`` (default: ``args is None``, a console script's ``main()``): the process is
    ours to end, so it leaves through ``os._exit`` after the teardown."""
    global _building
    console = args is None if console is None else bool(console)
    dds_problem = configure_dds(node=prog)  # why the package's Fast DDS profile is not used
    argv = list(sys.argv if args is None else args)
    if args is not None and (not argv or argv[0].startswith("-")):
        argv = [prog] + argv
    sigs = _Signals()
    sigs.install()
    ctx = Context()
    try:
        rclpy.init(args=argv, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy raises RCLError for malformed --ros-args
        print(f"{prog}: error: invalid ROS arguments: {str(exc).splitlines()[0]}",
              file=sys.stderr)
        sigs.restore()
        return 2
    node: NodeBase | None = None
    half_built: list[NodeBase] = []
    executor = None
    reason = "exit requested"
    code = 0
    _building = []
    try:
        try:
            node = factory(ctx, argv)
        except _config_exceptions() as exc:
            msg = " ".join(str(exc).split())
            print(f"{prog}: error: {msg}", file=sys.stderr)
            code = 2
            return code
        finally:
            half_built = [n for n in _building if n is not node]
            _building = None
        if dds_problem:
            node.get_logger().warning(dds_problem)
        node.say_unlimited_readers()
        if sigs.signum is not None:
            reason = f"signal {signal.Signals(sigs.signum).name} during start-up"
            return 0
        executor = make_executor(node.executor_kind, ctx)
        executor.add_node(node)
        while sigs.signum is None and not node.exit_requested:
            try:
                executor.spin_until_future_complete(node.exit_future, timeout_sec=0.1)
            except (ExternalShutdownException, KeyboardInterrupt):
                reason = "context shut down"
                break
        if sigs.signum is not None:
            reason = f"signal {signal.Signals(sigs.signum).name}"
        elif node.exit_requested:
            reason = node.exit_reason or "done"
        code = node.exit_code
        return code
    except Exception:  # a callback raised: log it, exit 1
        tb = traceback.format_exc()
        if node is not None:
            node.get_logger().error(f"unhandled exception, shutting down:\n{tb}")
        else:
            print(f"{prog}: error:\n{tb}", file=sys.stderr)
        reason = "unhandled exception"
        code = 1
        return 1
    except BaseException as exc:  # SystemExit / KeyboardInterrupt outside the spin loop
        reason = type(exc).__name__
        code = exc.code if isinstance(exc, SystemExit) and isinstance(exc.code, int) else 1
        raise
    finally:
        sigs.shutting_down()  # a repeated signal no longer interrupts the bag's close
        if node is not None:
            try:
                node.get_logger().info(f"shutting down ({reason})")
                node.on_shutdown(reason)
            except Exception:
                print(f"{prog}: error during shutdown:\n{traceback.format_exc()}",
                      file=sys.stderr)
        # A console script refused at start-up (exit 2) has nothing of its own open and
        # leaves at once: destroying its DDS participant is what can hang (Fast DDS 2.14's
        # open deadlock between PDP::check_remote_participant_liveliness and
        # ResourceEvent::unregister_timer when a peer leaves meanwhile, Fast-DDS issue 6502;
        # seen with many nodes refused together: a 30 s backstop exit with rc 1).
        if console and code == 2 and node is None:
            sigs.restore()
            flush_and_exit(code)
        # The node's own work is closed now (bags, summary line); what follows is rclpy and
        # DDS teardown, bounded by a watchdog (a hang there once kept a finished recorder
        # alive past its test's 30 s).  As a console script (``console``) the process then
        # leaves through os._exit with the node's code, skipping interpreter finalization
        # (the garbage collection of the DDS participant); in-process callers just return.
        with TeardownWatchdog(prog, code_of=lambda: code, backstop=console) as wd:
            teardown(node, executor, ctx, wd, half_built=half_built)
        sigs.restore()
        if console:
            flush_and_exit(code)


def ros_cli_args(argv: Iterable[str]) -> list[str]:
    """The non-ROS arguments of ``argv`` (``--ros-args ... [--]`` removed), without argv[0]."""
    from rclpy.utilities import remove_ros_args

    return list(remove_ros_args(list(argv)))[1:]
