"""The launch files (launch/pipeline.launch.py, launch/pipeline.launch.xml) under `ros2 launch`.

The structural checks always run; the rest needs `launch` / `launch_ros` and the venv's `ros2`
(installed by `make venv`, scripts/install_ros_tools.sh) and is skipped where they are missing.
The pipeline's run-to-completion (exit 0 by itself, a finite RewardEstimate, the reward grid,
every process exited 0) is the launch_testing test tests/launch/launch_pipeline.py.
"""
import ast
import importlib.util
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "pipeline.launch.py"
LAUNCH_XML = ROOT / "launch" / "pipeline.launch.xml"
VENV = Path(sys.executable).parent.parent
ROS2 = VENV / "bin" / "ros2"
#: T(s'|s,a) from 4 samples per (cell, action) instead of 32: the nodes start in seconds
FAST_PARAMS = ROOT / "tests" / "launch" / "fast_params.yaml"

needs_launch = pytest.mark.skipif(
    importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None
    or not ROS2.exists(), reason="ROS 2 'launch' / 'launch_ros' / ros2 not installed (make venv)")


def _console_scripts():
    import re
    text = (ROOT / "setup.py").read_text()
    return set(re.findall(r'"([a-z_]+)\s*=\s*mce_irl_ros\.', text))


def _launch_nodes() -> tuple:
    tree = ast.parse(LAUNCH.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "NODES":
            return ast.literal_eval(node.value)
    raise AssertionError("no NODES in pipeline.launch.py")


def test_launch_files_name_real_executables_and_configs():
    execs = _launch_nodes()
    xml_execs = tuple(n.get("exec") for n in ET.parse(LAUNCH_XML).getroot().iter("node"))
    assert len(execs) >= 4 and xml_execs == execs, (execs, xml_execs)
    assert set(execs) <= _console_scripts(), set(execs) - _console_scripts()
    for name in execs:
        assert (ROOT / "config" / f"{name}.yaml").exists(), name


def _module():
    spec = importlib.util.spec_from_file_location("pipeline_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _values(**kw):
    mod = _module()
    values = {name: default for name, default, _text in mod.ARGUMENTS}
    values.update(kw)
    return mod, values


@needs_launch
def test_launch_description_builds_and_checks_its_arguments(tmp_path):
    mod, values = _values(output=str(tmp_path / "run"), params_file=str(FAST_PARAMS),
                          serve="True", episodes="3")
    ld = mod.generate_launch_description()
    assert {a.name for a in ld.get_launch_arguments()} == {n for n, _d, _t in mod.ARGUMENTS}
    a = mod.check_arguments(values)
    assert a["serve"] is True and a["episodes"] == 3 and a["algorithm"] == "mce"
    assert a["output"] == str(tmp_path / "run")
    assert mod.check_arguments({**values, "output": ""})["output"].startswith(
        str(Path("bags").resolve() / "pipeline_"))
    (tmp_path / "empty").mkdir()   # an existing empty directory is fine (the recorder's rule)
    mod.check_arguments({**values, "output": str(tmp_path / "empty")})
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("learner: [1,\n")
    no_section = tmp_path / "no_section.yaml"
    no_section.write_text("learner:\n  max_iter: 3\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    (tmp_path / "file").write_text("")
    for key, value, needle in [
            ("task", "nope", "task:='nope' is not a known task"),
            ("algorithm", "xx", "algorithm:='xx' is not a known algorithm"),
            ("episodes", "0", "episodes:=0 must be >= 1"),
            ("episodes", "five", "episodes:='five' is not an integer"),
            ("serve", "maybe", "serve:='maybe' is not a boolean"),
            ("params_file", str(tmp_path / "missing.yaml"), "does not exist"),
            ("params_file", str(bad_yaml), "does not parse as YAML"),
            ("params_file", str(no_section), "node 'learner' has no 'ros__parameters'"),
            ("output", str(tmp_path / "full"), "exists and is not empty"),
            ("output", str(tmp_path / "file"), "exists and is not a directory"),
            ("output", str(tmp_path / "file" / "sub"), "is not a writable directory")]:
        with pytest.raises(mod.LaunchArgumentError) as err:
            mod.check_arguments({**values, key: value})
        assert needle in str(err.value), (key, value, str(err.value))


def _env():
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", str(VENV))
    env.setdefault("ROS_LOG_DIR", str(ROOT / "log" / "ros"))
    env["PYTHONUNBUFFERED"] = "1"
    return env


@needs_launch
@pytest.mark.parametrize("arg,needle", [
    ("task:=nope", "task:='nope' is not a known task (known: point_mass)"),
    ("params_file:={bad}", "does not parse as YAML"),
    ("output:={full}", "exists and is not empty"),
])
def test_ros2_launch_refuses_bad_arguments_before_anything_starts(tmp_path, arg, needle):
    (tmp_path / "bad.yaml").write_text("learner: [1,\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep me")
    out = tmp_path / "out"
    args = [f"output:={out}", arg.format(bad=tmp_path / "bad.yaml", full=tmp_path / "full")]
    p = subprocess.run([str(ROS2), "launch", "mce_irl_ros", "pipeline.launch.py", *args],
                       capture_output=True, text=True, timeout=60, env=_env(), cwd=tmp_path)
    text = p.stdout + p.stderr
    assert p.returncode == 1, text
    assert needle in text, text
    assert "process started" not in text and "Traceback" not in text, text
    assert not out.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.yaml", "full"]
    assert (tmp_path / "full" / "x").read_text() == "keep me"


@needs_launch
@pytest.mark.parametrize("name", ["pipeline.launch.py", "pipeline.launch.xml"])
def test_show_args_documents_every_argument(name):
    p = subprocess.run([str(ROS2), "launch", "mce_irl_ros", name, "--show-args"],
                       capture_output=True, text=True, timeout=60, env=_env())
    assert p.returncode == 0, p.stderr
    arguments = _module().ARGUMENTS
    if name.endswith(".xml"):   # the XML variant has no params_file and a fixed output
        arguments = [(n, d, t) for n, d, t in arguments if n not in ("params_file", "output")]
        assert "'output':" in p.stdout, p.stdout
    for arg, default, _text in arguments:
        assert f"'{arg}':" in p.stdout and f"(default: '{default}')" in p.stdout, arg


@needs_launch
def test_pipeline_exits_0_by_itself_when_the_model_is_published(tmp_path):
    """Without serve:=true: once the simulator ran its episodes and the learner published and
    saved its model, the launch stops the recorder (its bag closed) and the demonstrator and
    exits 0 by itself; every node finished cleanly, no traceback, the bag is readable."""
    from mce_irl_ros.io.bag import iter_transitions

    bag = tmp_path / "run"
    p = subprocess.run([str(ROS2), "launch", "mce_irl_ros", "pipeline.launch.py", "episodes:=2",
                        f"output:={bag}", f"params_file:={FAST_PARAMS}"],
                       capture_output=True, text=True, timeout=150, env=_env(), cwd=tmp_path)
    text = p.stdout + p.stderr
    assert p.returncode == 0, text
    assert "Traceback" not in text, text
    assert "pipeline done" in text, text
    for name, n in (("simulator", 1), ("demonstrator", 2), ("recorder", 3), ("learner", 4)):
        assert f"[{name}-{n}]: process has finished cleanly" in text, (name, text)
    assert sum(1 for _ in iter_transitions(bag)) == 2 * 50
    assert (bag / "reward_model.safetensors").is_file()
    meta = (bag / "metadata.yaml").read_text()
    assert "reward_model" in meta and "visualization/reward_grid" in meta


@needs_launch
def test_ctrl_c_while_recording_stops_every_node_cleanly(tmp_path):
    """Ctrl-C in a terminal while the episodes are being recorded: SIGINT to the whole process
    group, with a terminal as stdin (so launch, being interactive, does not forward a second
    SIGINT to the nodes): launch exits 0, every node finished cleanly, no traceback, the bag is
    closed and readable."""
    import pty

    from mce_irl_ros.io.bag import TRANSITION_TYPE, iter_messages

    bag = tmp_path / "run"
    log = tmp_path / "launch.log"
    tty, tty_child = pty.openpty()
    with open(log, "w") as f:
        p = subprocess.Popen([str(ROS2), "launch", "mce_irl_ros", "pipeline.launch.py",
                              "episodes:=2", f"output:={bag}", f"params_file:={FAST_PARAMS}"],
                             stdin=tty_child, stdout=f, stderr=subprocess.STDOUT, env=_env(),
                             cwd=tmp_path, start_new_session=True)
    os.close(tty_child)
    try:
        deadline = time.monotonic() + 60
        while "consumers matched" not in log.read_text():
            assert p.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        os.close(tty)
    text = log.read_text()
    assert "Traceback" not in text, text
    assert rc == 0, text
    for name, n in (("simulator", 1), ("demonstrator", 2), ("recorder", 3), ("learner", 4)):
        assert f"[{name}-{n}]: process has finished cleanly" in text, (name, text)
    assert sum(1 for _ in iter_messages(bag, TRANSITION_TYPE)) <= 2 * 50   # closed, readable
