"""The launch file for real ROS installs.

`launch` / `launch_ros` are not installable from PyPI here, so the full check (building the
LaunchDescription) runs only where they import; the structural check always runs.
"""
import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "pipeline.launch.py"


def _console_scripts():
    import re
    text = (ROOT / "setup.py").read_text()
    return set(re.findall(r'"([a-z_]+)\s*=\s*mce_irl_ros\.', text))


def test_launch_file_names_real_executables_and_configs():
    tree = ast.parse(LAUNCH.read_text())
    execs = [kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             for kw in node.keywords if kw.arg == "executable"]
    assert len(execs) >= 4
    assert set(execs) <= _console_scripts(), set(execs) - _console_scripts()
    for name in execs:
        assert (ROOT / "config" / f"{name}.yaml").exists(), name


def test_launch_description_builds_where_launch_is_installed():
    if importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None:
        pytest.skip("ROS 2 'launch'/'launch_ros' are not installed (not on PyPI); "
                    "only the structural check ran")
    spec = importlib.util.spec_from_file_location("pipeline_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    assert len(ld.entities) >= 6
