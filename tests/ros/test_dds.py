"""ros/dds.py: the Fast DDS profile is written once, atomically, and only where it applies."""
from __future__ import annotations

import tempfile

import pytest

pytest.importorskip("rclpy")

from mce_irl_ros.ros import dds  # noqa: E402


@pytest.fixture
def env(monkeypatch, tmp_path):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for k in ("RMW_IMPLEMENTATION", "MCE_IRL_ROS_FASTDDS_PROFILE",
              "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(k, raising=False)
    return monkeypatch


def test_profile_written_and_reused(env, tmp_path):
    path = dds.configure_dds()
    assert path is not None and path.startswith(str(tmp_path))
    with open(path, encoding="utf-8") as fh:
        assert fh.read() == dds.FASTDDS_PROFILE_XML
    import os

    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == path
    assert [p.name for p in tmp_path.iterdir()] == [os.path.basename(path)]  # no temp left
    env.delenv("FASTRTPS_DEFAULT_PROFILES_FILE")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("stale")
    assert dds.configure_dds() == path
    with open(path, encoding="utf-8") as fh:
        assert fh.read() == dds.FASTDDS_PROFILE_XML


@pytest.mark.parametrize("var,value", [("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp"),
                                       ("MCE_IRL_ROS_FASTDDS_PROFILE", "0"),
                                       ("FASTDDS_DEFAULT_PROFILES_FILE", "/x.xml")])
def test_profile_left_alone(env, tmp_path, var, value):
    env.setenv(var, value)
    assert dds.configure_dds() is None and not list(tmp_path.iterdir())
