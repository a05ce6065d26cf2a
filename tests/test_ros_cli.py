"""The real ``ros2`` command line (installed into the venv by ``make venv``,
scripts/install_ros_tools.sh) against this package and running nodes (issue #31):

``ros2 pkg prefix / executables``, ``ros2 launch --show-args``, ``ros2 run`` (of a node, which
then serves its service), ``ros2 node info /learner`` (the graph contract of
docs/ros_interfaces.md), ``ros2 topic echo --once`` of the learned reward, ``ros2 param
describe`` (descriptions and ranges from the node's ``PARAMS`` spec), ``ros2 param set`` of a
run-time parameter (it takes effect) and of a read-only or out-of-range value (refused with the
reason), ``ros2 service call`` of each service the nodes serve, ``ros2 interface show`` of each
message and service of mce_irl_interfaces, ``ros2 lifecycle nodes / list / get / set`` of the
executor (issue #33).

Without the CLI the tests skip with the reason ``make venv`` left in <venv>/.ros2_tools_status;
under CI (``MCE_IRL_ROS_REQUIRE_ROS_CLI=1``, set by .ci/run) they fail instead. One learner (live,
tiny horizon) and one simulator serve the whole module; every wait is on the graph or on
output, and every ``ros2`` call that can avoid the daemon does (``--no-daemon``); the daemon of
the test's domain is stopped at the end in case a verb started one.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.nodes._ros_helpers import (
    Proc,
    Procs,
    _domain_id,
    _release_domain,
    ros_client,
    spin_until,
)

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / "bin" / "ros2"
PKG = "mce_irl_ros"
IFACES = ROOT / "msg_specs" / "mce_irl_interfaces"
H = 5                      # the live learner's horizon: an episode is 5 transitions
REQUIRE = os.environ.get("MCE_IRL_ROS_REQUIRE_ROS_CLI") == "1"
# rclpy's own services of every node (parameters, type descriptions): not the project's.
STANDARD_SERVICES = {"describe_parameters", "get_parameter_types", "get_parameters",
                     "get_type_description", "list_parameters", "set_parameters",
                     "set_parameters_atomically"}
STANDARD_TOPICS = {"/parameter_events", "/rosout", "/diagnostics"}   # rclpy + NodeBase
RUNTIME_PARAM = "relearn_every_episodes"   # learner: may change at run time, visible effect
READ_ONLY_PARAM = "task"                    # learner: fixed at start-up


def cli_missing() -> str | None:
    """Why the ``ros2`` command line cannot be tested here (None when it can)."""
    status = VENV / ".ros2_tools_status"
    said = status.read_text().strip() if status.exists() else ""
    if not os.access(ROS2, os.X_OK):
        return f"{ROS2} not installed" + (f": {said}" if said.startswith("missing") else
                                          " (run make venv)")
    for mod in ("ros2cli", "ros2pkg", "ros2node", "ros2param", "ros2topic", "ros2service",
                "ros2interface", "ros2run", "ros2launch", "ros2lifecycle", "launch_ros"):
        if importlib.util.find_spec(mod) is None:
            return f"python package {mod} not installed in {VENV} ({said or 'run make venv'})"
    if not (VENV / "share" / "ament_index" / "resource_index" / "packages" / PKG).exists():
        return f"{PKG} is not registered in {VENV}'s ament index (run make venv)"
    return None


@pytest.fixture(scope="module", autouse=True)
def _require_cli():
    reason = cli_missing()
    if reason:
        if REQUIRE:
            pytest.fail(f"MCE_IRL_ROS_REQUIRE_ROS_CLI=1 (CI) but {reason}", pytrace=False)
        pytest.skip(reason)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """The environment of the module's ROS graph (a free domain, LOCALHOST discovery, the
    venv's ament index and bin/ first), also set in this process for the test client."""
    dom = _domain_id()
    log = tmp_path_factory.mktemp("ros_cli_log")
    e = dict(os.environ)
    e.update({
        "ROS_DOMAIN_ID": str(dom),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(log),
        "AMENT_PREFIX_PATH": os.environ.get("AMENT_PREFIX_PATH") or str(VENV),
        "PATH": f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    e.setdefault("HOME", str(log))
    e.pop("ROS_LOCALHOST_ONLY", None)
    mp = pytest.MonkeyPatch()
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR", "AMENT_PREFIX_PATH"):
        mp.setenv(k, e[k])
    mp.delenv("ROS_LOCALHOST_ONLY", raising=False)
    try:
        yield e
    finally:
        # a verb without --no-daemon may have started the daemon of this domain: stop it
        if _daemons(dom):
            subprocess.run([str(ROS2), "daemon", "stop"], env=e, capture_output=True, timeout=30)
        for pid in _daemons(dom):   # the domain is this module's (locked): its daemon is ours
            os.kill(pid, signal.SIGTERM)
        mp.undo()
        _release_domain(dom)


def _daemons(domain: int) -> list[int]:
    """Pids of ``ros2 daemon`` processes of ``domain`` (this user's)."""
    pids = []
    for d in Path("/proc").glob("[0-9]*"):
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--ros-domain-id" not in argv or b"ros2-daemon" not in argv:
            continue
        i = argv.index(b"--ros-domain-id")
        if argv[i + 1:i + 2] == [str(domain).encode()]:
            pids.append(int(d.name))
    return pids


def _argv(args) -> list[str]:
    """``ros2 <args>``; ``param`` verbs get ``--no-daemon`` and wait up to 20 s for the node
    (their default: 1 s, short on a loaded machine)."""
    args = list(args)
    if args[0] == "param" and args[1] in ("set", "get", "describe"):
        args += ["--no-daemon", "--timeout", "20"]
    return [str(ROS2), *args]


def ros2(env, *args, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(_argv(args), env=env, capture_output=True, text=True, timeout=timeout)


def ros2_all(env, *calls, timeout: float = 60) -> list[subprocess.CompletedProcess]:
    """Several independent ``ros2`` calls at once (each pays its own start-up and discovery)."""
    ps = [subprocess.Popen(_argv(c), env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True) for c in calls]
    out = []
    for c, p in zip(calls, ps, strict=True):
        so, se = p.communicate(timeout=timeout)
        out.append(subprocess.CompletedProcess([str(ROS2), *c], p.returncode, so, se))
    return out


def ros2_until(env, args, done, timeout: float = 40) -> subprocess.CompletedProcess:
    """Repeat a ``--no-daemon`` graph query (``ros2 node list/info``: they look at the graph
    for ``--spin-time`` seconds, then answer) with a longer look each time, until
    ``done(stdout)`` or ``timeout``; the last answer."""
    deadline, spin = time.monotonic() + timeout, 0.5
    while True:
        r = ros2(env, *args, "--no-daemon", "--spin-time", str(spin))
        if done(r.stdout) or time.monotonic() > deadline:
            return r
        spin = min(2 * spin, 8.0)


def ok(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 0, f"{' '.join(r.args)} -> rc {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r.stdout


def console_scripts() -> set[str]:
    return {ep.name for ep in importlib.metadata.distribution(PKG).entry_points
            if ep.group == "console_scripts"}


def _transition(episode: int, step: int, stamp_s: int):
    from mce_irl_interfaces.msg import Transition

    m = Transition()
    m.header.stamp.sec = stamp_s
    m.header.stamp.nanosec = 1000 * step + 7
    m.episode_id, m.step = episode, step
    x = -0.75 + step / 6.0
    m.state = [x, -0.08, 0.0, 0.0]
    m.action = [1.0]                      # "E"
    m.next_state = [x + 1.0 / 6.0, -0.08, 1.6, 0.0]
    m.reward = float("nan")
    m.truncated = step == H - 1
    return m


def learner_spec():
    """The learner's parameter table (mce_irl_ros.nodes.learner.PARAMS)."""
    from mce_irl_ros.nodes import learner

    spec = getattr(learner, "PARAMS", None)
    if spec is None:
        pytest.xfail("mce_irl_ros.nodes.learner has no PARAMS spec yet (issue #30)")
    return spec


class Graph:
    """The module's running nodes and this process's rclpy client on their graph."""

    def __init__(self, procs, learner, simulator, node, ex):
        from mce_irl_interfaces.msg import RewardEstimate, RewardModel, Transition
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.procs, self.learner, self.simulator, self.node, self.ex = \
            procs, learner, simulator, node, ex
        data = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.models, self.estimates = [], []
        node.create_subscription(RewardModel, "reward_model", self.models.append, latched)
        node.create_subscription(RewardEstimate, "learned_reward", self.estimates.append, data)
        self.pub = node.create_publisher(Transition, "transition", data)
        self.next_episode = 1

    def spin_until(self, predicate, timeout: float) -> bool:
        return spin_until(self.ex, predicate, timeout, [self.learner, self.simulator])

    def publish_episode(self) -> int:
        """One complete live episode (H transitions); waits for its H estimates."""
        ep = self.next_episode
        self.next_episode += 1
        for k in range(H):
            self.pub.publish(_transition(ep, k, 100 * ep + k))
        assert self.spin_until(lambda: sum(e.episode_id == ep for e in self.estimates) >= H, 30), \
            self.procs.outputs()
        return ep


@pytest.fixture(scope="module")
def graph(env, tmp_path_factory):
    """A live learner (point mass, horizon 5, re-learning only when told) and a simulator
    started with ``ros2 run``; both discovered before the tests run."""
    logdir = tmp_path_factory.mktemp("ros_cli_nodes")
    procs = Procs(env, logdir)
    try:
        learner = procs.start("learner", {"live": True, "horizon": H, "samples_per_pair": 4,
                                          RUNTIME_PARAM: 1000, "executor": "single"})
        simulator = Proc("simulator", [str(ROS2), "run", PKG, "simulator", "--ros-args",
                                       "-p", "executor:=single"], env, logdir / "simulator.log")
        procs.procs.append(simulator)
        with ros_client("ros_cli_test") as (node, ex):
            g = Graph(procs, learner, simulator, node, ex)
            assert g.spin_until(lambda: g.pub.get_subscription_count() >= 1
                                and {"learner", "simulator"} <= set(node.get_node_names()), 60), \
                procs.outputs()
            # the learner's writer has matched this reader once an estimate comes back
            g.pub.publish(_transition(0, 0, 1))
            assert g.spin_until(lambda: g.estimates, 30), procs.outputs()
            yield g
    finally:
        procs.close()


# ----------------------------------------------------------------------------- no nodes

def test_pkg_prefix_executables_launch_and_run(env):
    prefix, interfaces, exes, launch, run = ros2_all(
        env, ["pkg", "prefix", PKG], ["pkg", "prefix", "mce_irl_interfaces"],
        ["pkg", "executables", PKG], ["launch", "--show-args", PKG, "pipeline.launch.py"],
        ["run", PKG, "bag_info", "--help"])
    where = Path(ok(prefix).strip())
    assert str(where) in env["AMENT_PREFIX_PATH"].split(os.pathsep), where
    xml = (where / "share" / PKG / "package.xml").read_text()
    assert f"<name>{PKG}</name>" in xml
    assert (Path(ok(interfaces).strip()) / "share" / "mce_irl_interfaces" / "package.xml").exists()
    listed = set(ok(exes).splitlines())
    assert listed == {f"{PKG} {e}" for e in console_scripts()}, listed
    assert {f"{PKG} {n}" for n in ("simulator", "demonstrator", "recorder", "learner",
                                   "executor", "replay")} <= listed
    shown = ok(launch)
    assert "'episodes':" in shown and "'output':" in shown, shown
    assert "usage: bag_info" in ok(run)


def _lifecycle(env, *args, want: str, timeout: float = 40) -> str:
    """``ros2 lifecycle <args> --no-daemon``, repeated with a longer look at the graph until
    ``want`` is in its output (the CLI says "Node not found" until discovery has seen the
    node) or ``timeout``; that output."""
    deadline, spin = time.monotonic() + timeout, 0.5
    while True:
        r = ros2(env, "lifecycle", *args, "--no-daemon", "--spin-time", str(spin))
        out = r.stdout + r.stderr
        if want in out or time.monotonic() > deadline:
            return out
        spin = min(2 * spin, 8.0)


def test_lifecycle_set_and_get_of_the_executor(env, tmp_path):
    """issue #33: the executor is a managed node that ``ros2 lifecycle`` drives: unconfigured
    at start with autostart:=false, configure loads the model (inactive), activate, deactivate,
    shutdown (from inactive) ends the process; a bad model leaves it unconfigured and the node
    says why."""
    import numpy as np

    from mce_irl_ros.io.reward_model import save_reward_model
    from mce_irl_ros.learning import pipeline as pl

    model = pl.RewardModel(np.linspace(-1, 1, 16), (-1.0, -1.0), (1.0, 1.0), (4, 4), 9, 1.0, 10,
                           "point_mass_risky", "test", "cli-lifecycle-model")
    good = save_reward_model(model, tmp_path / "m.safetensors")
    procs = Procs(env, tmp_path)

    def executor(name: str, model_file: Path) -> Proc:
        p = Proc(name, [str(ROS2), "run", PKG, "executor", "--ros-args", "-r",
                        f"__node:={name}", "-p", f"reward_model_file:={model_file}", "-p",
                        "autostart:=false", "-p", "samples_per_pair:=2"],
                 env, tmp_path / f"{name}.log")
        procs.procs.append(p)
        return p

    try:
        ex = executor("executor", good)
        bad = executor("executor_bad", tmp_path / "missing.safetensors")
        assert "unconfigured [1]" in _lifecycle(env, "get", "/executor", want="unconfigured"), \
            ex.output
        assert {"/executor", "/executor_bad"} <= set(
            _lifecycle(env, "nodes", want="/executor_bad").split()), procs.outputs()
        listed = _lifecycle(env, "list", "/executor", want="configure")
        assert "configure [1]" in listed and "shutdown [5]" in listed, listed
        for transition, state in (("configure", "inactive [2]"), ("activate", "active [3]"),
                                  ("deactivate", "inactive [2]")):
            said = _lifecycle(env, "set", "/executor", transition, want="Transitioning")
            assert "Transitioning successful" in said, (transition, said, ex.output)
            assert state in _lifecycle(env, "get", "/executor", want="["), (transition, ex.output)
        said = _lifecycle(env, "set", "/executor", "shutdown", want="Transitioning")  # inactive
        assert "Transitioning successful" in said, (said, ex.output)
        assert ex.wait(20) == 0, ex.output
        assert "cli-lifecycle-model" in ex.output and "lifecycle shutdown" in ex.output, ex.output

        said = _lifecycle(env, "set", "/executor_bad", "configure", want="Transitioning")
        assert "Transitioning failed" in said, (said, bad.output)
        assert "unconfigured [1]" in _lifecycle(env, "get", "/executor_bad", want="["), bad.output
        assert bad.wait_output(r"missing\.safetensors", 10), bad.output
        os.killpg(bad.popen.pid, signal.SIGINT)   # Ctrl-C: ros2 run and its child, one group
        assert bad.wait(20) == 0, bad.output
    finally:
        procs.close()


# `ros2 interface show` of each type, in one process: the `ros2` script's own entry point
# (ros2cli.cli.main) once per type, so the test pays one Python start-up instead of eleven.
_SHOW_EACH = """
import sys
from ros2cli.cli import main
for name in sys.argv[1:]:
    print("=== " + name, flush=True)
    sys.argv = ["ros2", "interface", "show", name]
    rc = main(argv=sys.argv[1:])
    print("=== rc %s" % (rc or 0), flush=True)
"""


def test_interface_show_each_message_and_service(env):
    files = sorted(IFACES.glob("msg/*.msg")) + sorted(IFACES.glob("srv/*.srv"))
    names = [f"mce_irl_interfaces/{f.parent.name}/{f.stem}" for f in files]
    listed, one = ros2_all(env, ["interface", "package", "mce_irl_interfaces"],
                           ["interface", "show", names[0]])
    assert set(ok(listed).split()) == set(names)
    r = subprocess.run([str(VENV / "bin" / "python"), "-c", _SHOW_EACH, *names], env=env,
                       capture_output=True, text=True, timeout=120)
    shown = dict(re.findall(r"^=== (\S+)\n(.*?)^=== rc 0$", ok(r), re.S | re.M))
    assert list(shown) == names, r.stdout + r.stderr
    assert ok(one) == shown[names[0]]          # the same as the `ros2` command prints
    for f, name in zip(files, names, strict=True):
        lines = set(shown[name].splitlines())
        # every line of the definition, nested types expanded below their field
        missing = [ln for ln in f.read_text().splitlines() if ln.strip() and ln.rstrip() not in lines]
        assert not missing, f"{name}: {missing}\n{shown[name]}"


# ----------------------------------------------------------------------------- running nodes

def _sections(text: str) -> dict[str, set[str]]:
    out, cur = {}, None
    for ln in text.splitlines():
        if re.match(r"^  [A-Z][A-Za-z ]+:$", ln):
            cur = out.setdefault(ln.strip()[:-1], set())
        elif cur is not None and ln.startswith("    ") and ln.strip():
            cur.add(ln.strip())
    return out


def test_node_info_learner(graph, env):
    nodes = ros2_until(env, ["node", "list"],
                       lambda out: {"/learner", "/simulator"} <= set(out.split()))
    assert {"/learner", "/simulator"} <= set(ok(nodes).split())
    info = ros2_until(env, ["node", "info", "/learner"],
                      lambda out: all(x in out for x in ("/learned_reward", "/reward_model",
                                                         "/transition", "/learner/set_parameters")))
    s = _sections(ok(info))
    own = {k: {x for x in v if x.split(":")[0] not in STANDARD_TOPICS} for k, v in s.items()}
    assert own["Publishers"] == {"/learned_reward: mce_irl_interfaces/msg/RewardEstimate",
                                 "/reward_model: mce_irl_interfaces/msg/RewardModel",
                                 "/visualization/reward_grid: nav_msgs/msg/OccupancyGrid",
                                 "/visualization/expert_visitation: nav_msgs/msg/OccupancyGrid",
                                 "/visualization/policy_visitation: nav_msgs/msg/OccupancyGrid"}, s
    # the learner hears transitions only (never evaluation/true_reward)
    assert own["Subscribers"] == {"/transition: mce_irl_interfaces/msg/Transition"}, s
    assert {x.split(":")[0] for x in s["Service Servers"]} == \
        {f"/learner/{n}" for n in STANDARD_SERVICES}, s
    assert not s.get("Service Clients") and not s.get("Action Servers") \
        and not s.get("Action Clients"), s


def test_topic_echo_once_learned_reward(graph, env):
    echo = subprocess.Popen([str(ROS2), "topic", "echo", "--once", "--no-daemon", "/learned_reward",
                             "mce_irl_interfaces/msg/RewardEstimate"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # one-step episodes 500, 501, ... until echo has heard an estimate of one
        k = 0
        deadline = time.monotonic() + 45
        while echo.poll() is None and time.monotonic() < deadline:
            graph.pub.publish(_transition(500 + k, 0, 7000 + k))
            k += 1
            graph.spin_until(lambda: echo.poll() is not None, 0.25)
        out = echo.communicate(timeout=10)[0]
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.communicate()
    assert echo.returncode == 0, out
    msg = next(d for d in yaml.safe_load_all(out) if isinstance(d, dict))
    assert 500 <= msg["episode_id"] < 500 + k and msg["step"] == 0, out
    # the header stamp is the transition's
    assert msg["header"]["stamp"] == {"sec": 7000 + msg["episode_id"] - 500, "nanosec": 7}, out
    reward = float(msg["reward"])
    # NaN with no model id before the first model, else the model's finite reward
    assert (math.isnan(reward) and msg["reward_model_id"] == "") or \
        (math.isfinite(reward) and msg["reward_model_id"].startswith("mce_irl-")), out


def _describe_block(p) -> list[str]:
    """What ``ros2 param describe`` prints for the spec row ``p`` (its ParameterDescriptor)."""
    d = p.descriptor()
    kind = {"bool": "boolean", "int": "integer", "float": "double", "str": "string",
            "list": None}[p.kind]
    lines = [f"Parameter name: {p.name}"]
    if kind:
        lines.append(f"  Type: {kind}")
    lines += [f"  Description: {d.description}", "  Constraints:"]
    if d.read_only:
        lines.append("    Read only: true")
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        lines += [f"    Min value: {ranges[0].from_value}", f"    Max value: {ranges[0].to_value}"]
    if d.additional_constraints:
        lines.append(f"    Additional constraints: {d.additional_constraints}")
    return lines


def test_param_describe_shows_descriptions_and_ranges(graph, env):
    spec = learner_spec()
    names = [RUNTIME_PARAM, READ_ONLY_PARAM, "gap_tol", "l2", "algorithm"]
    out = ok(ros2(env, "param", "describe", "/learner", *names))
    for name in names:
        p = spec.get(name)
        assert p is not None, f"learner.PARAMS has no {name!r}"
        assert p.description, name
        block = _describe_block(p)
        if p.kind in ("int", "float"):
            assert p.minimum is not None or p.maximum is not None, f"{name}: no range in PARAMS"
            assert any(ln.startswith("    Min value:") for ln in block), block
        start = out.find(block[0] + "\n")
        assert start >= 0, out
        got = out[start:].splitlines()[:len(block) + 2]
        for ln in block:
            if not ln.startswith("  Type:"):   # float parameters are typed dynamically
                assert ln in got, f"{ln!r} not in\n" + "\n".join(got)


def test_param_set_of_a_read_only_parameter_is_refused(graph, env):
    spec = learner_spec()
    assert spec.get(READ_ONLY_PARAM).read_only
    ro, unknown = ros2_all(
        env, ["param", "set", "/learner", READ_ONLY_PARAM, "seals/Hopper-v1"],
        ["param", "set", "/learner", "no_such_parameter", "1"])
    text = ro.stdout + ro.stderr
    assert "Setting parameter failed" in text and "read-only" in text and READ_ONLY_PARAM in text, text
    text = unknown.stdout + unknown.stderr
    assert "Setting parameter failed" in text, text
    got = ok(ros2(env, "param", "get", "/learner", READ_ONLY_PARAM))
    assert "String value is: point_mass" in got, got     # unchanged
    assert graph.learner.alive(), graph.learner.output


def test_param_set_at_run_time_takes_effect(graph, env):
    spec = learner_spec()
    p = spec.get(RUNTIME_PARAM)
    if p.read_only:
        pytest.xfail(f"learner.PARAMS: {RUNTIME_PARAM!r} is read_only=True (issue #31: it should "
                     "be settable at run time and apply from the next complete episode)")
    assert p.minimum is not None, f"{RUNTIME_PARAM}: no minimum in PARAMS"
    # below its range: refused, with the reason
    r = ros2(env, "param", "set", "/learner", RUNTIME_PARAM, str(int(p.minimum) - 1))
    text = r.stdout + r.stderr
    assert "Setting parameter failed" in text and RUNTIME_PARAM in text, text
    assert f">= {int(p.minimum)}" in text or "range" in text.lower(), text
    # started with 1000: one complete episode learns nothing
    graph.publish_episode()
    graph.spin_until(lambda: bool(graph.models), 1.0)
    assert not graph.models, graph.learner.output
    out = ok(ros2(env, "param", "set", "/learner", RUNTIME_PARAM, "1"))
    assert "Set parameter successful" in out, out
    assert "Integer value is: 1" in ok(ros2(env, "param", "get", "/learner", RUNTIME_PARAM))
    # now a complete episode is enough: a model is learned and published
    graph.publish_episode()
    assert graph.spin_until(lambda: bool(graph.models), 60), graph.learner.output
    assert graph.models[-1].reward_model_id.startswith("mce_irl-"), graph.models[-1]
    assert graph.models[-1].horizon == H


def _own_services(env, nodes) -> dict[str, str]:
    """The services ``nodes`` serve beyond rclpy's standard ones: {name: type}."""
    found = {}
    for n in nodes:
        r = ros2_until(env, ["node", "info", f"/{n}"],
                       lambda out, n=n: f"/{n}/set_parameters" in out
                       and (n != "simulator" or "/simulator/reset" in out))
        for entry in _sections(ok(r)).get("Service Servers", ()):
            name, typ = (x.strip() for x in entry.split(":", 1))
            if name.rsplit("/", 1)[-1] not in STANDARD_SERVICES:
                found[name] = typ
    return found


def _reset_response(out: str) -> tuple[int, list[float]]:
    m = re.search(r"Reset_Response\(success=(\w+), episode_id=(\d+), "
                  r"observation=\[([^\]]*)\], message='([^']*)'\)", out)
    assert m, out
    assert m.group(1) == "True" and "seed 7" in m.group(4), out
    return int(m.group(2)), [float(x) for x in m.group(3).split(",")]


def test_service_call_each_service(graph, env):
    # every create_service of the package is in a node this module runs
    served_in = {f.stem for f in (ROOT / PKG).rglob("*.py") if "create_service(" in f.read_text()}
    assert served_in <= {"simulator", "learner"}, f"services in {served_in}: run and call them here"
    services = _own_services(env, ["learner", "simulator"])
    assert services == {"/simulator/reset": "mce_irl_interfaces/srv/Reset"}, \
        f"services served {services}: add a call of each to this test"
    reset = ["service", "call", "/simulator/reset", "mce_irl_interfaces/srv/Reset",
             "{seed: 7, use_seed: true}"]
    got = [_reset_response(ok(r)) for r in ros2_all(env, reset, reset)]
    # two resets: two new episodes, the same seeded start state
    assert got[0][0] != got[1][0] and got[0][1] == got[1][1], got
    assert len(got[0][1]) == 4
    assert graph.simulator.alive(), graph.simulator.output
