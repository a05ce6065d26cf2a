"""launch/main.launch.py (the main job: record -> learn -> execute) without running the job:
its arguments (checked before any node starts, documented by --show-args). The job itself takes
~30 s even with tests/launch/fast_params.yaml (three phases); it is run by hand (docs/benchmarks.md,
"Launch")."""
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAIN = ROOT / "launch" / "main.launch.py"
VENV = Path(sys.executable).parent.parent
ROS2 = VENV / "bin" / "ros2"

needs_launch = pytest.mark.skipif(
    importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None
    or not ROS2.exists(), reason="ROS 2 'launch' / 'launch_ros' / ros2 not installed (make venv)")


def _module():
    spec = importlib.util.spec_from_file_location("main_launch", MAIN)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_launch
def test_main_launch_checks_its_arguments(tmp_path):
    mod = _module()
    values = {name: default for name, default, _text in mod.ARGUMENTS}
    a = mod.check_arguments({**values, "output": ""})
    assert Path(a["output"]).name.startswith("main_") and a["eval_episodes"] == 20
    out = tmp_path / "out"
    phases = mod._phases(mod.check_arguments({**values, "output": str(out), "seed": "3"}))
    assert phases["record"]["recorder"]["output"] == str(out / "demonstrations")
    model = phases["learn"]["learner"]["output"]
    assert model == phases["execute"]["executor"]["reward_model_file"]
    assert phases["execute"]["simulator"]["seed"] == 1003
    for value, needle in (("0", "eval_episodes:=0 must be >= 1"),
                          ("x", "eval_episodes:='x' is not an integer")):
        with pytest.raises(mod.P.LaunchArgumentError, match=needle):
            mod.check_arguments({**values, "output": str(out), "eval_episodes": value})
    with pytest.raises(mod.P.LaunchArgumentError, match="is not a known task"):
        mod.check_arguments({**values, "output": str(out), "task": "nope"})


@needs_launch
def test_ros2_launch_main_show_args_and_bad_argument(tmp_path):
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log"))
    env.setdefault("AMENT_PREFIX_PATH", str(VENV))
    p = subprocess.run([str(ROS2), "launch", "mce_irl_ros", "main.launch.py", "--show-args"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 0, p.stderr
    for arg, default, _text in _module().ARGUMENTS:
        assert f"'{arg}':" in p.stdout and f"(default: '{default}')" in p.stdout, arg
    out = tmp_path / "out"
    p = subprocess.run([str(ROS2), "launch", "mce_irl_ros", "main.launch.py",
                        f"output:={out}", "eval_episodes:=0"],
                       capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path)
    text = p.stdout + p.stderr
    assert p.returncode == 1 and "eval_episodes:=0 must be >= 1" in text, text
    assert "process started" not in text and "Traceback" not in text, text
    assert not out.exists()
