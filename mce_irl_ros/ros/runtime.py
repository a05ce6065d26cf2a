"""Helpers shared by the node shells: QoS from the topic contract, parameter declaration,
drop counters and the run loop (context, executor, clean SIGINT/SIGTERM shutdown).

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
* Fast DDS gets a 50 ms writer heartbeat (:func:`configure_dds`), so acknowledgements and
  the repair of samples a late-matching reader missed take milliseconds, not seconds, and a
  3 s participant lease, so a killed peer is unmatched after ~3 s (default 20 s).
* Shutdown: ``node.on_shutdown(reason)`` (close bags, log the summary line), then the node
  is destroyed and the context shut down and destroyed, bounded by :class:`TeardownWatchdog`
  (:data:`TEARDOWN_TIMEOUT_S`; a stuck teardown is logged with its stage and thread stacks,
  and the process exits with the node's code).  Run as a console script the process then
  leaves through ``os._exit``: interpreter finalization is skipped.  Exit codes: 0
  normal/signal, 1 a callback raised, 2 a start-up error (bad parameter, bad model path: one
  line on stderr).
"""
from __future__ import annotations

import faulthandler
import importlib
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from mce_irl_ros.ros.params import Param, ParamError, ParamSpec

__all__ = [
    "QOS_DATA", "QOS_LATCHED", "QOS_RECORD", "TOPIC_TYPES", "LATCHED_TOPICS", "DATA_TOPICS",
    "TASK_KEY",
    "qos_for_topic", "import_message_type", "ConfigError", "NodeBase", "DropCounter", "run",
    "make_executor", "SUMMARY_PREFIX", "parse_summary", "configure_dds", "wait_acked",
    "wait_matched",
    "ros_cli_args", "FASTDDS_PROFILE_XML", "MAX_MODEL_BYTES", "check_model_file",
]

# --------------------------------------------------------------------------- contract

#: docs/ros_interfaces.md: RELIABLE, KEEP_LAST 1000 for data topics unless noted.
QOS_DATA = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: reward_model: TRANSIENT_LOCAL, depth 1 (latched).
QOS_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Recorder subscriptions: RELIABLE + KEEP_ALL (history is not a request/offered policy, so
#: this matches the KEEP_LAST 1000 publishers and never overwrites unread samples).
QOS_RECORD = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

#: Topic (relative name) -> message type, from docs/ros_interfaces.md.
TOPIC_TYPES: dict[str, str] = {
    "joint_states": "sensor_msgs/msg/JointState",
    "observation": "mce_irl_interfaces/msg/Observation",
    "action": "mce_irl_interfaces/msg/Action",
    "transition": "mce_irl_interfaces/msg/Transition",
    "episode_event": "mce_irl_interfaces/msg/EpisodeEvent",
    "evaluation/true_reward": "mce_irl_interfaces/msg/RewardEstimate",
    "learned_reward": "mce_irl_interfaces/msg/RewardEstimate",
    "reward_model": "mce_irl_interfaces/msg/RewardModel",
}
LATCHED_TOPICS = frozenset({"reward_model"})
#: metadata.yaml custom_data key naming the task a bag was recorded for (recorder writes it,
#: the learner refuses a bag of another task).
TASK_KEY = "mce_irl_ros.task"
#: What the recorder records by default: the simulator's data topics + the action.
DATA_TOPICS = ("joint_states", "observation", "action", "transition", "episode_event",
               "evaluation/true_reward")


def qos_for_topic(name: str) -> QoSProfile:
    """Contract QoS for a relative or absolute topic name (matched on its last segments)."""
    base = name.lstrip("/")
    for t in LATCHED_TOPICS:
        if base == t or base.endswith("/" + t):
            return QOS_LATCHED
    return QOS_DATA


_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$")


def import_message_type(msgtype: str) -> type:
    """Import the class of ``pkg/msg/Type`` (validated name, only ``<pkg>.msg`` modules)."""
    m = _TYPE_RE.match(str(msgtype).strip())
    if not m:
        raise ConfigError(f"invalid message type {msgtype!r} (expected pkg/msg/Type)")
    try:
        cls = getattr(importlib.import_module(f"{m.group(1)}.msg"), m.group(2))
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"message type {msgtype!r} is not installed ({exc})") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise ConfigError(f"{msgtype!r} is not a ROS message type")
    return cls


# --------------------------------------------------------------------------- MJCF files

#: Largest MJCF file (and each file it includes) a node accepts; the packaged model is ~3 KiB.
MAX_MODEL_BYTES = 4 * 1024 * 1024
_MAX_INCLUDES = 64
_ASSET_TAGS = ("mesh", "texture", "hfield", "skin", "model")
_DIR_ATTRS = {"mesh": "meshdir", "skin": "meshdir", "texture": "texturedir",
              "hfield": "assetdir", "model": "assetdir"}


def check_model_file(path: str, *, max_bytes: int = MAX_MODEL_BYTES) -> None:
    """Refuse (ConfigError, one line) an MJCF path before MuJoCo sees it.

    Policy (docs/reliability.md): a regular file of at most ``max_bytes``; well-formed XML
    without a DTD or entity declarations; root element ``<mujoco>``; every ``<include
    file=...>`` and every asset file (``mesh``/``texture``/``hfield``/``skin`` ``file=``,
    ``compiler`` ``meshdir``/``texturedir``/``assetdir``) resolves -- symlinks followed --
    inside the directory of the top-level model; included files obey the same rules (at
    most 64 files in all).
    """
    import xml.etree.ElementTree as ET

    top = os.path.realpath(os.fspath(path))
    root_dir = os.path.dirname(top)
    seen: set = set()

    def inside(p: str) -> bool:
        return os.path.commonpath([root_dir, p]) == root_dir

    def check(fpath: str, shown: str, depth: int) -> None:
        if fpath in seen:
            raise ConfigError(f"MJCF model {shown!r} is included twice (include cycle?)")
        seen.add(fpath)
        if len(seen) > _MAX_INCLUDES:
            raise ConfigError(f"MJCF model {path!r} includes more than {_MAX_INCLUDES} files")
        if not os.path.exists(fpath):
            raise ConfigError(f"MJCF model file not found: {shown!r}")
        if os.path.isdir(fpath):
            raise ConfigError(f"MJCF model path {shown!r} is a directory, not a file")
        if not os.path.isfile(fpath):
            raise ConfigError(f"MJCF model path {shown!r} is not a regular file")
        size = os.path.getsize(fpath)
        if size > max_bytes:
            raise ConfigError(f"MJCF model file {shown!r} is {size} bytes, over the limit of "
                              f"{max_bytes} bytes")
        try:
            with open(fpath, "rb") as fh:
                data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise ConfigError(f"cannot read MJCF model file {shown!r}: {exc}") from None
        if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
            raise ConfigError(f"MJCF model file {shown!r} has a DTD / entity declarations "
                              "(not allowed)")
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise ConfigError(f"{shown!r} is not an MJCF file: not well-formed XML ({exc})") \
                from None
        if depth == 0 and root.tag != "mujoco":
            raise ConfigError(f"{shown!r} is XML but not an MJCF file (root element "
                              f"<{root.tag}>, expected <mujoco>)")
        dirs = {"meshdir": "", "texturedir": "", "assetdir": ""}
        for el in root.iter("compiler"):
            for k in dirs:
                v = el.get(k)
                if v is not None:
                    d = os.path.realpath(os.path.join(root_dir, v))
                    if os.path.isabs(v) or not inside(d):
                        raise ConfigError(f"MJCF model {shown!r}: compiler {k}={v!r} points "
                                          "outside the model's directory (not allowed)")
                    dirs[k] = v
        for el in root.iter():
            tag = el.tag if isinstance(el.tag, str) else ""
            f = el.get("file")
            if f is None or tag not in ("include",) + _ASSET_TAGS:
                continue
            base = root_dir if tag == "include" else os.path.join(
                root_dir, dirs.get(_DIR_ATTRS.get(tag, "assetdir"), "") or
                dirs.get("assetdir", ""))
            target = os.path.realpath(os.path.join(base, f))
            if os.path.isabs(f) or not inside(target):
                raise ConfigError(f"MJCF model {shown!r}: <{tag} file={f!r}> points outside "
                                  "the model's directory (not allowed)")
            if tag == "include":
                check(target, f, depth + 1)
            elif os.path.isfile(target) and os.path.getsize(target) > 64 * max_bytes:
                raise ConfigError(f"MJCF model {shown!r}: asset {f!r} is "
                                  f"{os.path.getsize(target)} bytes, over the limit of "
                                  f"{64 * max_bytes} bytes")

    check(top, os.fspath(path), 0)


# --------------------------------------------------------------------------- errors/params


class ConfigError(Exception):
    """A start-up error (bad parameter value, missing file): one line, exit code 2."""


def make_task(task: str, model_path: str, episode_length: int):
    """The task a simulator / demonstrator steps or acts in, or a ConfigError naming the
    parameter: the point mass (``task`` 'point_mass', ``model_path`` its MJCF, '' = packaged;
    ``episode_length`` 0 = 50) or a gymnasium env (tasks.gym_task.GymTask; ``episode_length``
    0 = its TimeLimit)."""
    from mce_irl_ros.tasks.gym_task import GymTask, GymTaskError, is_gym_task
    from mce_irl_ros.tasks.point_mass import ModelFileError, PointMassRiskyTask

    if is_gym_task(task):
        if model_path:
            raise ConfigError(f"parameter 'model_path' is for the point-mass task; task "
                              f"{task!r} brings its own model")
        try:
            return GymTask(task, episode_length=episode_length)
        except GymTaskError as exc:
            raise ConfigError(f"parameter 'task': {exc}") from None
    if model_path:
        check_model_file(model_path)
    try:
        return PointMassRiskyTask(model_path or None, episode_length=episode_length or 50)
    except ModelFileError as exc:
        raise ConfigError(str(exc)) from None
    except (ValueError, OSError) as exc:
        raise ConfigError(f"cannot build the task: {exc}") from None


class NodeBase(Node):
    """rclpy Node with typed parameters (:mod:`mce_irl_ros.ros.params`), an exit future and
    a summary line."""

    #: parameters every node has (declared by ``NodeBase.__init__``).
    BASE_PARAMS = ParamSpec("node", [
        Param("executor", "events", "Executor that spins this node: 'events' "
              "(rclpy.experimental.EventsExecutor, faster) or 'single' "
              "(SingleThreadedExecutor).", choices=("events", "single")),
    ])

    def __init__(self, node_name: str, **kwargs: Any):
        super().__init__(node_name, **kwargs)
        self.exit_future = Future()
        self.exit_code = 0
        self.exit_reason = ""
        self.started_at = time.monotonic()
        self._specs: list[ParamSpec] = []
        self.executor_kind = self.declare_params(self.BASE_PARAMS).executor
        self.add_on_set_parameters_callback(self._on_set_parameters)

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

    def param(self, name: str, default: Any, description: str, **kw: Any) -> Any:
        """Declare one parameter (a one-row :class:`ParamSpec`) and return its value."""
        return getattr(self.declare_params(ParamSpec(self.get_name(),
                                                     [Param(name, default, description, **kw)])),
                       name)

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
        self.get_logger().info(SUMMARY_PREFIX + json.dumps(self.summary(), sort_keys=True,
                                                             default=str))

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds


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
                f"{json.dumps(self.counts, sort_keys=True)}")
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
    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum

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


#: Fast DDS writer profile for the node processes: a 50 ms heartbeat instead of the default
#: 3 s. A reliable writer learns that a reader has everything (and a reader that matched the
#: writer a moment after the writer matched it asks for what it missed) only on a heartbeat:
#: with 3 s, ``wait_for_all_acked`` took ~2.5 s and a recorder that was matched late by a
#: second got the first samples only after seconds, or never if the simulator had exited.
#: Participants announce themselves every 0.5 s with a 3 s lease (Fast DDS defaults: 3 s /
#: 20 s), so the peers of a killed process (kill -9: no goodbye) unmatch it after ~3 s, not
#: 20 s: a lockstep simulator with ``pause_when_unmatched`` stops publishing to a dead
#: recorder that much sooner (see docs/reliability.md).
FASTDDS_PROFILE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by mce_irl_ros.ros.runtime (set FASTRTPS_DEFAULT_PROFILES_FILE to override) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="mce_irl_ros_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="mce_irl_ros_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def configure_dds() -> str | None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE_XML` unless the user set a profile file, another
    RMW is selected, or ``MCE_IRL_ROS_FASTDDS_PROFILE=0``. Call before ``rclpy.init``.
    Returns the profile path used (None if untouched)."""
    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps") or os.environ.get("MCE_IRL_ROS_FASTDDS_PROFILE") == "0":
        return None
    if os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return None
    path = os.path.join(tempfile.gettempdir(), f"mce_irl_ros_fastdds_{os.getuid()}_v2.xml")
    try:
        with open(path, encoding="utf-8") as fh:
            current = fh.read()
    except OSError:
        current = None
    if current != FASTDDS_PROFILE_XML:
        try:
            tmp = f"{path}.{os.getpid()}.tmp"
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(FASTDDS_PROFILE_XML)
            os.replace(tmp, path)
        except OSError:
            return None
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    return path


def wait_matched(node: Node, publisher: Any, timeout_s: float) -> bool:
    """Block (polling, up to ``timeout_s``) until ``publisher`` has matched every subscription
    the graph knows on its topic. A VOLATILE writer never sends a reader what it wrote before
    matching it, so call this before the first publish that a late-matched subscriber (e.g. a
    recorder) must not miss. True if all matched."""
    topic = publisher.topic_name
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < node.count_subscribers(topic):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.002)
    return True


def wait_acked(node: Node, publishers: dict[str, Any], timeout_s: float) -> list[str]:
    """Wait (up to ``timeout_s`` in all) until every matched subscriber of each publisher has
    acknowledged all samples; returns the topics that timed out."""
    from rclpy.duration import Duration

    late = []
    deadline = time.monotonic() + timeout_s
    for name, pub in publishers.items():
        if not pub.get_subscription_count():
            continue
        left = max(deadline - time.monotonic(), 0.001)
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(name)
    return late


def run(factory: Callable[[Context, list[str]], NodeBase], args: Sequence[str] | None = None,
        *, prog: str, console: bool | None = None) -> int:
    """Create the node with ``factory(context, argv)`` and spin it until it asks to exit or a
    SIGINT/SIGTERM arrives. Returns the process exit code (see the module docstring).
    ``console`` (default: ``args is None``, a console script's ``main()``): the process is
    ours to end, so it leaves through ``os._exit`` after the teardown."""
    console = args is None if console is None else bool(console)
    configure_dds()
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
    executor = None
    reason = "exit requested"
    code = 0
    try:
        try:
            node = factory(ctx, argv)
        except _config_exceptions() as exc:
            msg = " ".join(str(exc).split())
            print(f"{prog}: error: {msg}", file=sys.stderr)
            code = 2
            return code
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
        sigs.restore()  # a second Ctrl-C kills the process the default way
        if node is not None:
            try:
                node.get_logger().info(f"shutting down ({reason})")
                node.on_shutdown(reason)
            except Exception:
                print(f"{prog}: error during shutdown:\n{traceback.format_exc()}",
                      file=sys.stderr)
        # The node's own work is closed now (bags, summary line); what follows is rclpy and
        # DDS teardown, bounded by a watchdog (a hang there once kept a finished recorder
        # alive past its test's 30 s).  As a console script (``console``) the process then
        # leaves through os._exit with the node's code, skipping interpreter finalization
        # (the garbage collection of the DDS participant); in-process callers just return.
        with TeardownWatchdog(prog, code_of=lambda: code, backstop=console) as wd:
            _teardown(node, executor, ctx, wd)
        if console:
            _flush_and_exit(code)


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
        self.exit_fn = exit_fn or _flush_and_exit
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


def _teardown(node: NodeBase | None, executor: Any, ctx: Context,
              wd: TeardownWatchdog) -> None:
    """Destroy the node, the executor and the context, each step named in ``wd.stage``."""
    steps = []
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


def _flush_and_exit(code: int) -> None:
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


def ros_cli_args(argv: Iterable[str]) -> list[str]:
    """The non-ROS arguments of ``argv`` (``--ros-args ... [--]`` removed), without argv[0]."""
    from rclpy.utilities import remove_ros_args

    return list(remove_ros_args(list(argv)))[1:]
