"""cli/dds_profile.py: the bounded Fast DDS profile with a namespace's data topics named, written
atomically; names that are not absolute ROS names refused with exit 2 and the name."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from mce_irl_ros.cli.dds_profile import main  # noqa: E402
from mce_irl_ros.ros import dds  # noqa: E402


def test_writes_a_profile_for_two_namespaces_and_a_topic(tmp_path, capsys):
    out = tmp_path / "cfg" / "mce_dds.xml"
    assert main(["--namespace", "/robot1", "--namespace", "/fleet/robot2/", "--topic",
                 "/remapped/transition", "-o", str(out)]) == 0
    limited = dds.limited_readers(str(out))
    assert limited == {*dds.LIMITED_TOPICS, *dds.namespaced_topics("/robot1"),
                       *dds.namespaced_topics("/fleet/robot2"), "/remapped/transition"}
    assert "/fleet/robot2/transition" in limited
    err = capsys.readouterr().err
    assert f"MCE_IRL_ROS_FASTDDS_PROFILE={out}" in err and "5 + 11 topics" in err
    assert [p.name for p in out.parent.iterdir()] == ["mce_dds.xml"]   # no temp file left


def test_prints_to_stdout_without_output(capsys):
    assert main(["--namespace", "/r"]) == 0
    text = capsys.readouterr().out
    assert text == dds.bounded_profile_xml(dds.namespaced_topics("/r"))


@pytest.mark.parametrize("args,what", [
    (["--namespace", "robot1"], "--namespace 'robot1': not absolute"),
    (["--namespace", "/ro bot"], "--namespace '/ro bot': not an absolute ROS topic name"),
    (["--topic", "transition"], "not an absolute ROS topic name: 'transition'"),
])
def test_refuses_bad_names(args, what, tmp_path, capsys):
    assert main([*args, "-o", str(tmp_path / "p.xml")]) == 2
    assert what in capsys.readouterr().err
    assert not (tmp_path / "p.xml").exists()


def test_needs_a_name_and_a_writable_output(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2
    assert "give at least one --namespace or --topic" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["--namespace", "/r", "-o", str(blocker / "p.xml")]) == 2
    assert f"cannot write {blocker / 'p.xml'}" in capsys.readouterr().err
