"""Start node processes the way `ros2 launch` would, for the demo and the tests.

ROS 2's launch is not installable here, so this is a small stand-in built on
subprocess: every node is its own OS process (the console script installed in
the venv, i.e. what `ros2 run mce_irl_ros <node>` executes), on an isolated ROS
domain, with its output prefixed and optionally echoed.
"""
from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["ros_env", "NodeProcess", "ProcessGroup", "node_executable", "ros_args",
           "kill_process_groups"]


def ros_env(domain_id: int | None = None, log_dir: str | None = None,
            extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for an isolated local ROS graph."""
    env = dict(os.environ)
    prefix = sys.prefix
    env.setdefault("AMENT_PREFIX_PATH", prefix)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(110, 200))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_LOG_DIR"] = log_dir or env.get("ROS_LOG_DIR") or tempfile.mkdtemp(prefix="mce_irl_ros_log_")
    env.setdefault("HOME", tempfile.gettempdir())
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    if extra:
        env.update(extra)
    return env


def node_executable(name: str) -> list[str]:
    """The command that runs node ``name``: the venv console script if present."""
    exe = Path(sys.prefix) / "bin" / name
    if exe.exists():
        return [str(exe)]
    found = shutil.which(name)
    if found:
        return [found]
    return [sys.executable, "-m", f"mce_irl_ros.nodes.{name}"]


def ros_args(params: dict[str, object]) -> list[str]:
    """``--ros-args -p k:=v ...`` for a parameter dict (bools, numbers, strings, lists)."""
    out: list[str] = []
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(f"'{x}'" if isinstance(x, str) else str(x) for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return ["--ros-args"] + out if out else []


class NodeProcess:
    """One node process; its merged stdout/stderr is kept and optionally echoed."""

    def __init__(self, name: str, params: dict[str, object] | None = None, *, env=None,
                 executable: str | None = None, echo=None, cwd=None, extra_args: Sequence[str] = ()):
        self.name = name
        cmd = node_executable(executable or name) + list(extra_args) + ros_args(params or {})
        self.cmd = cmd
        self.lines: list[str] = []
        self._echo = echo
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, start_new_session=True)
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()

    def _pump(self):
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            if self._echo is not None and self._echo(line):
                print(f"[{self.name}] {line}", flush=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for_line(self, needle: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            lines = self.lines
            for line in lines[seen:]:
                if needle in line:
                    return True
            seen = len(lines)
            if self.proc.poll() is not None and not self._reader.is_alive():
                return any(needle in line for line in self.lines)
            time.sleep(0.02)
        return False

    def wait(self, timeout: float | None = None) -> int:
        rc = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=5)
        return rc

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int | None:
        """SIGINT (then SIGTERM, then SIGKILL) the node's process group."""
        if self.proc.poll() is not None:
            self._reader.join(timeout=5)
            return self.proc.returncode
        for s, t in ((sig, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(self.proc.pid, s)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=t)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(timeout=5)
        return self.proc.returncode

    def kill(self) -> None:
        self.stop(signal.SIGKILL, timeout=5.0)


def kill_process_groups(popens, wait_s: float | None = 10.0) -> None:
    """SIGKILL the process group of every ``subprocess.Popen`` still running (each started with
    ``start_new_session=True``) and reap it (``wait_s`` per process; None = no limit)."""
    for p in popens:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except OSError:
                pass
            p.wait(wait_s)


class ProcessGroup:
    """Context manager that ends every node it started, whatever happens."""

    def __init__(self, env: dict[str, str], echo=None, cwd=None):
        self.env, self.echo, self.cwd = env, echo, cwd
        self.nodes: list[NodeProcess] = []

    def start(self, name, params=None, **kw) -> NodeProcess:
        kw.setdefault("echo", self.echo)
        node = NodeProcess(name, params, env=self.env, cwd=self.cwd, **kw)
        self.nodes.append(node)
        return node

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for n in reversed(self.nodes):
            n.stop()
        return False
