"""bag_check: the check command (table, --json, --strict, errors), no traceback on bad input."""
import json

import pytest
import yaml

from mce_irl_ros.cli.bag_check import main
from mce_irl_ros.cli.bag_tools import info_main
from tests.io.sources._bags import spec, write_robot_bag


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_robot_bag(tmp_path_factory.mktemp("chk") / "robot", "mcap")


def _spec_file(tmp_path, **changes):
    p = tmp_path / "spec.yaml"
    p.write_text(yaml.safe_dump(spec(**changes)))
    return str(p)


def test_table_and_json(bag, tmp_path, capsys):
    s = _spec_file(tmp_path, tabular={"bins": [4, 4], "low": [0, 0], "high": [0.5, 0.5]})
    assert main(["--source", s, str(bag), "--horizon", "12"]) == 0
    out = capsys.readouterr().out
    assert "3 episodes, 30 transitions" in out and "episode lengths: min 10, max 10" in out
    assert "episodes shorter than the horizon 12: 3" in out and "/joint_states:position[a]" in out
    assert "states outside: " in out and "problems: 2" in out
    assert main(["--source", s, str(bag), "--json", "--horizon", "12"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_episodes"] == 3 and d["episode_lengths"] == {"min": 10, "max": 10, "mean": 10.0}
    assert d["grid"]["outside"] > 0 and d["shorter_than_horizon"] == 3
    assert d["state"][1]["max"] == pytest.approx(1.8) and len(d["problems"]) == 2
    assert main(["--source", s, str(bag), "--strict", "--horizon", "12"]) == 2
    capsys.readouterr()
    assert main(["--source", _spec_file(tmp_path), str(bag), "--strict"]) == 0


def test_topic_listing_without_a_spec(bag, capsys):
    assert main([str(bag)]) == 0
    out = capsys.readouterr().out
    assert "/joint_states" in out and "sensor_msgs/msg/JointState" in out and "stored" in out
    assert main([str(bag), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["topics"][0]["topic"] == "/cmd_vel"


def test_errors_are_one_line(bag, tmp_path, capsys):
    assert main(["--source", _spec_file(tmp_path, action=[{"topic": "/cmd", "fields": ["x"]}]),
                 str(bag)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("bag_check: error: ") and "topics: /cmd_vel" in err
    assert "Traceback" not in err
    assert main(["--source", _spec_file(tmp_path, timing={"clock": "wall"}), str(bag)]) == 1
    assert "timing.clock" in capsys.readouterr().err
    assert main(["--source", str(tmp_path / "none.yaml"), str(bag)]) == 1
    assert main(["--source", _spec_file(tmp_path), str(tmp_path / "nobag")]) == 1
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("storage", ["sqlite3", "ros1"])
def test_bag_info_lists_the_topics_of_other_tools_bags(tmp_path, storage, capsys):
    """bag_info accepts a bag the project did not write: rosbags' SQLite3 and ROS 1 bags are
    summarised by their topics (types, counts, rates), as text and as JSON."""
    name = "robot.bag" if storage == "ros1" else "robot_sqlite3"
    path = write_robot_bag(tmp_path / name, storage=storage)
    assert info_main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "/joint_states" in out and "sensor_msgs/msg/JointState" in out and "/cmd_vel" in out
    assert info_main([str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    counts = {t["topic"]: t["count"] for t in d["topics"]}
    assert counts["/joint_states"] > 4 * counts["/cmd_vel"] > 0   # 100 Hz against 20 Hz
