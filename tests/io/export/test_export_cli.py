"""export_demos: a Transition bag to both formats, and back (a dataset directory as a source,
alone or mixed with bags)."""
from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

pytest.importorskip("pyarrow")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from mce_irl_ros.cli.export_demos import main  # noqa: E402
from mce_irl_ros.io.bag import BagWriter, read_transitions  # noqa: E402
from mce_irl_ros.io.export import read_dataset, read_demonstrations  # noqa: E402
from tests.io.export.helpers import assert_same  # noqa: E402

ifaces = pytest.importorskip("mce_irl_interfaces.msg")


def _bag(path, episodes=(3, 4), steps=4):
    t = 1_000
    with BagWriter(path) as w:
        w.add_topic("/transition", ifaces.Transition)
        for ep in episodes:
            for s in range(steps):
                m = ifaces.Transition()
                m.header.stamp.sec, m.header.stamp.nanosec = 5, s * 100_000_000
                m.episode_id, m.step = ep, s
                m.state = [float(ep * 10 + s), 0.5]
                m.next_state = [float(ep * 10 + s + 1), 0.5]
                m.action = [float(s % 2)]
                m.reward, m.done, m.truncated = -1.0, s == steps - 1, False
                t += 10
                w.write("/transition", m, t)
    return path


@pytest.mark.parametrize("fmt", ["imitation", "lerobot"])
def test_bag_to_dataset_and_back(tmp_path, capsys, fmt):
    bag = _bag(tmp_path / "bag")
    out = tmp_path / fmt
    assert main([str(bag), "--format", fmt, "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert (report["episodes"], report["frames"], report["format"]) == (2, 8, fmt)
    cols, back = read_transitions(bag), read_dataset(out)
    same = ("state", "action", "next_state", "step", "reward", "done", "truncated")
    assert_same(cols, back, same + (("episode_id", "stamp_ns") if fmt == "imitation" else ()))
    if fmt == "lerobot":
        assert json.loads((out / "meta" / "info.json").read_text())["fps"] == 10
    # the reverse: a dataset directory is a demonstration source, beside bags
    mixed = read_demonstrations([out, bag])
    assert len(mixed) == 16 and mixed.bags == [str(out), str(bag)]
    assert mixed.bag.tolist() == [0] * 8 + [1] * 8
    assert np.array_equal(mixed.state, np.concatenate([cols.state, cols.state]))
    assert main([str(out), "-f", fmt, "-o", str(tmp_path / "again")]) == 0   # dataset -> dataset
    assert_same(back, read_dataset(tmp_path / "again"), same)


def test_errors_exit_1(tmp_path, capsys):
    bag = _bag(tmp_path / "bag")
    assert main([str(bag), "-f", "lerobot", "-o", str(tmp_path / "x"), "--fps", "0"]) == 1
    assert main([str(tmp_path / "missing"), "-f", "imitation", "-o", str(tmp_path / "y")]) == 1
    assert main([str(bag), "-f", "imitation", "-o", str(bag)]) == 1          # exists
    err = capsys.readouterr().err
    assert err.count("export_demos: error:") == 3 and "exists" in err


def test_foreign_bag_through_a_source_spec(tmp_path, capsys):
    """Any source (here a JointState + Twist bag written by rosbags, read through io.sources)
    exports as the same TransitionColumns."""
    yaml = pytest.importorskip("yaml")
    from mce_irl_ros.io.sources import read_source
    from tests.io.sources._bags import ROBOT_SPEC, write_robot_bag

    bag = write_robot_bag(tmp_path / "robot", episodes=2)
    spec = tmp_path / "arm.yaml"
    spec.write_text(yaml.safe_dump(ROBOT_SPEC))
    out = tmp_path / "lr"
    assert main([str(bag), "--source", str(spec), "-f", "lerobot", "-o", str(out)]) == 0
    assert "lerobot: 2 episodes" in capsys.readouterr().out
    cols = read_source(spec, bag).columns
    back = read_dataset(out)
    assert_same(cols, back, ("state", "action", "next_state", "step", "done", "truncated"))
    assert json.loads((out / "meta" / "info.json").read_text())["fps"] == 10


@pytest.mark.parametrize("fmt", ["imitation", "lerobot"])
def test_dataset_records_decode_like_bag_records(tmp_path, fmt):
    """iter_dataset_records: what the learner's read_bags decodes (ros.conversions
    transition_from_msg) takes a dataset directory's records as it takes a bag's."""
    from mce_irl_ros.io.bag import iter_transitions
    from mce_irl_ros.io.export import iter_dataset_records
    from mce_irl_ros.ros.conversions import transition_from_msg

    bag = _bag(tmp_path / "bag")
    assert main([str(bag), "-f", fmt, "-o", str(tmp_path / "ds")]) == 0
    reports = []
    ours = [transition_from_msg(r.msg, state_dim=2)
            for r in iter_dataset_records(tmp_path / "ds", reports=reports)]
    theirs = [transition_from_msg(r.msg, state_dim=2) for r in iter_transitions(bag)]
    assert len(ours) == len(theirs) == 8 and reports[0].kept == 8
    for a, b in zip(ours, theirs, strict=True):
        assert np.array_equal(a.state, b.state) and np.array_equal(a.action, b.action)
        assert np.array_equal(a.next_state, b.next_state) and a.step == b.step
        assert (a.reward, a.done, a.truncated) == (b.reward, b.done, b.truncated)
