"""Helpers for the simulator / demonstrator / recorder / replay tests.

* ``ros_domain`` fixture: a fresh ROS_DOMAIN_ID per test (held with a lock file while in use),
  LOCALHOST discovery, logs under tmp_path; applied to this process and to every node process.
* :class:`Procs`: node processes started from the venv console scripts, output to a file
  (no pipe to fill up), always killed at the end of the test.
* :func:`ros_client`: an rclpy node of this process on its own context, spun by hand.
* :func:`spin_until`: spin until a predicate holds (waits on counts, never fixed sleeps).
"""
from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import pytest

from mce_irl_ros.ros.dds import configure_dds
from mce_irl_ros.ros.runtime import parse_summary

# The nodes' Fast DDS profile (50 ms writer heartbeat) for this process's test nodes too: a
# reader that matches a writer a moment late gets the samples it missed on the next heartbeat
# (3 s by default). Fast DDS reads the profile once per process, so this runs at import.
configure_dds()

_counter = itertools.count()
_LOCK_DIR = Path(tempfile.gettempdir()) / f"mce_irl_ros_domains_{os.getuid()}"
_held: dict[int, object] = {}


def _domain_id() -> int:
    """A ROS_DOMAIN_ID in [20, 232] no other test process of this user holds right now
    (flock'ed lock files; several suites may run on one machine at the same time)."""
    _LOCK_DIR.mkdir(exist_ok=True)
    start = (os.getpid() * 7 + 13 * next(_counter)) % 213
    for k in range(213):
        dom = 20 + (start + k) % 213
        if dom in _held:
            continue
        fh = open(_LOCK_DIR / f"{dom}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _held[dom] = fh
        return dom
    return 20 + start


def _release_domain(dom: int) -> None:
    fh = _held.pop(dom, None)
    if fh is not None:
        fh.close()


@pytest.fixture
def ros_domain(tmp_path, monkeypatch) -> dict[str, str]:
    """Environment (dict) of an isolated ROS graph; also set in this process."""
    dom = _domain_id()
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(dom),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(tmp_path / "ros_log"),
        "AMENT_PREFIX_PATH": os.environ.get("AMENT_PREFIX_PATH") or sys.prefix,
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    env.setdefault("HOME", str(tmp_path))
    env.pop("ROS_LOCALHOST_ONLY", None)
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR",
              "AMENT_PREFIX_PATH"):
        monkeypatch.setenv(k, env[k])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    try:
        yield env
    finally:
        _release_domain(dom)


# The command line of a node process is built exactly as the demo builds it.
from mce_irl_ros.cli.launcher import node_executable as console_script  # noqa: E402
from mce_irl_ros.cli.launcher import ros_args  # noqa: E402


class Proc:
    def __init__(self, name: str, cmd: Sequence[str], env: dict[str, str], log: Path):
        self.name = name
        self.cmd = list(cmd)
        self.log = log
        self._fh = open(log, "w")
        self.popen = subprocess.Popen(self.cmd, env=env, stdout=self._fh,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def output(self) -> str:
        self._fh.flush()
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout)

    def send(self, sig: int) -> None:
        if self.alive():
            self.popen.send_signal(sig)

    def wait_output(self, pattern: str, timeout: float) -> re.Match | None:
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            m = rx.search(self.output)
            if m:
                return m
            if not self.alive():
                return rx.search(self.output)
            time.sleep(0.02)
        return None

    def summary(self) -> dict | None:
        return parse_summary(self.output)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 5.0) -> int | None:
        if self.alive():
            self.send(sig)
            try:
                return self.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5)
                return None
        return self.popen.returncode

    def close(self) -> None:
        if self.alive():
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except OSError:
                self.popen.kill()
            self.popen.wait(5)
        self._fh.close()

    def __repr__(self) -> str:
        return f"<{self.name} rc={self.popen.poll()}>"


#: Environment of a node process that must meet no other participant: start-up refusal tests
#: start a dozen nodes at once, and a Fast DDS 2.14 participant can deadlock (PDP mutex vs.
#: its timer thread, Fast-DDS issue 6502, open) when peers leave while it checks their
#: liveliness; seen as ~1 hung refusal in 15 runs of these tests.
ALONE = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}


class Procs:
    """Node processes of one test; ``close()`` (in a finally / fixture) kills them all."""

    def __init__(self, env: dict[str, str], logdir: Path):
        self.env = env
        self.logdir = logdir
        self.procs: list[Proc] = []

    def start(self, node: str, params: dict[str, object] | None = None,
              args: Sequence[str] = (), name: str | None = None,
              env: dict[str, str] | None = None) -> Proc:
        name = name or node
        cmd = console_script(node) + list(args) + ros_args(params or {})
        p = Proc(name, cmd, env or self.env, self.logdir / f"{name}.log")
        self.procs.append(p)
        return p

    def outputs(self) -> str:
        return "\n".join(f"----- {p.name} {p.cmd} rc={p.popen.poll()}\n{p.output}"
                         for p in self.procs)

    def close(self) -> None:
        for p in self.procs:
            p.close()


@pytest.fixture
def ros_ctx(ros_domain):
    """An initialised rclpy Context of this process for node objects built in the test
    (their callbacks called directly), on the test's isolated ROS graph."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def node_in_process(cls, ctx, **params):
    """A node object of class ``cls`` on ``ctx`` with parameter overrides."""
    from rclpy.parameter import Parameter

    return cls(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in params.items()])


@pytest.fixture
def procs(ros_domain, tmp_path):
    ps = Procs(ros_domain, tmp_path)
    try:
        yield ps
    finally:
        ps.close()


@contextlib.contextmanager
def ros_client(name: str = "test_client"):
    """An rclpy node on its own context (ROS_DOMAIN_ID of the test) and its executor."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def learner_endpoints(node):
    """What a user of the learner sees, on a test client ``node``: lists that fill with the
    RewardModels (latched) and RewardEstimates heard, and a Transition publisher to it."""
    from mce_irl_interfaces.msg import RewardEstimate, RewardModel, Transition
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    data = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    models, estimates = [], []
    node.create_subscription(RewardModel, "reward_model", models.append, latched)
    node.create_subscription(RewardEstimate, "learned_reward", estimates.append, data)
    return models, estimates, node.create_publisher(Transition, "transition", data)


def spin_until(ex, predicate: Callable[[], bool], timeout: float,
               procs: Iterable[Proc] = ()) -> bool:
    """Spin ``ex`` until ``predicate()``; False on timeout or when a process in ``procs`` has
    exited (after draining what is left)."""
    deadline = time.monotonic() + timeout
    procs = list(procs)
    while time.monotonic() < deadline:
        if predicate():
            return True
        ex.spin_once(timeout_sec=0.02)
        if any(not p.alive() for p in procs):
            for _ in range(20):
                ex.spin_once(timeout_sec=0.02)
            return predicate()
    return predicate()


def probe_round_trip(ex, pub, probe_msg: Callable[[int], object], answered: Callable[[], bool],
                     procs: Iterable[Proc] = (), max_probes: int = 50) -> int:
    """Publish ``probe_msg(k)`` (k = 0, 1, ...) one at a time until ``answered()``; returns how
    many were sent.  Both sides' matched counts do not say that the node's *writer* has matched
    this process's reader: a VOLATILE answer sent before that is lost, so a test that counts
    answers first waits for one to come back.  Fails after ``max_probes``."""
    procs = list(procs)
    k = 0
    while not answered():
        assert k < max_probes, f"no answer to {k} probes:\n" + "\n".join(p.output for p in procs)
        pub.publish(probe_msg(k))
        k += 1
        spin_until(ex, answered, 0.2, procs)
    return k


def wait_exit(proc: Proc, timeout: float) -> int:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{proc.name} did not exit within {timeout} s:\n{proc.output}")
