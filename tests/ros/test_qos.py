"""ros.qos.import_message_type: a type name from a bag or the graph imports only interface
packages (a bag naming 'this/msg/X' or 'antigravity/msg/X' ran those packages' imports)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from mce_irl_ros.ros.qos import import_message_type
from mce_irl_ros.ros.runtime import ConfigError


def test_standard_and_project_types_import():
    assert import_message_type("sensor_msgs/msg/JointState").__name__ == "JointState"
    assert import_message_type("mce_irl_interfaces/msg/Transition").__name__ == "Transition"


@pytest.mark.parametrize("name", ["this/msg/X", "antigravity/msg/X",
                                  "not_a_package_at_all/msg/X"])
def test_a_package_without_msg_is_refused_and_never_imported(name):
    pkg = name.split("/")[0]
    code = ("import sys\nfrom mce_irl_ros.ros.qos import import_message_type\n"
            "from mce_irl_ros.ros.runtime import ConfigError\n"
            f"try:\n    import_message_type({name!r})\nexcept ConfigError as e:\n    print('refused', e)\n"
            f"print('imported' if {pkg!r} in sys.modules else 'not imported')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={"PYTHONPATH": ":".join(sys.path), "BROWSER": "false"})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[-1] == "not imported", out.stdout
    assert lines[-2].startswith("refused") and "not an installed ROS interface package" in lines[-2]
    assert "Zen of Python" not in out.stdout


def test_bad_names_are_config_errors():
    for bad in ("", "JointState", "sensor_msgs/JointState/x", "sensor_msgs/msg/NoSuchType"):
        with pytest.raises(ConfigError):
            import_message_type(bad)
