"""DDS-level settings and waits: the Fast DDS profile the node processes use
(:func:`configure_dds`), and waiting for publishers to match (:func:`wait_matched`) or for
subscribers to acknowledge (:func:`wait_acked`)."""
from __future__ import annotations

import os
import tempfile
import time
from typing import Any

from rclpy.node import Node

from mce_irl_ros.io.files import atomic_write_text

__all__ = ["FASTDDS_PROFILE_XML", "configure_dds", "wait_matched", "wait_acked"]


#: Fast DDS writer profile for the node processes: a 50 ms heartbeat instead of the default
#: 3 s. A reliable writer learns that a reader has everything (and a reader that matched the
#: writer a moment after the writer matched it asks for what it missed) only on a heartbeat:
#: with 3 s, ``wait_for_all_acked`` took ~2.5 s and a recorder that was matched late by a
#: second got the first samples only after seconds, or never if the simulator had exited.
#: Participants announce themselves every 0.5 s with a 3 s lease (Fast DDS defaults: 3 s /
#: 20 s), so the peers of a killed process (kill -9: no goodbye) unmatch it after ~3 s, not
#: 20 s: a lockstep simulator with ``pause_when_unmatched`` stops publishing to a dead
#: recorder that much sooner (see docs/reliability.md).
FASTDDS_PROFILE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by mce_irl_ros.ros.dds (set FASTRTPS_DEFAULT_PROFILES_FILE to override) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="mce_irl_ros_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="mce_irl_ros_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def configure_dds() -> str | None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE_XML` unless the user set a profile file, another
    RMW is selected, or ``MCE_IRL_ROS_FASTDDS_PROFILE=0``. Call before ``rclpy.init``.
    Returns the profile path used (None if untouched)."""
    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps") or os.environ.get("MCE_IRL_ROS_FASTDDS_PROFILE") == "0":
        return None
    if os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return None
    path = os.path.join(tempfile.gettempdir(), f"mce_irl_ros_fastdds_{os.getuid()}_v2.xml")
    try:
        with open(path, encoding="utf-8") as fh:
            current = fh.read()
    except OSError:
        current = None
    if current != FASTDDS_PROFILE_XML:
        try:
            atomic_write_text(path, FASTDDS_PROFILE_XML)
        except OSError:
            return None
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    return path


def wait_matched(node: Node, publisher: Any, timeout_s: float) -> bool:
    """Block (polling, up to ``timeout_s``) until ``publisher`` has matched every subscription
    the graph knows on its topic. A VOLATILE writer never sends a reader what it wrote before
    matching it, so call this before the first publish that a late-matched subscriber (e.g. a
    recorder) must not miss. True if all matched."""
    topic = publisher.topic_name
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < node.count_subscribers(topic):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.002)
    return True


def wait_acked(node: Node, publishers: dict[str, Any], timeout_s: float) -> list[str]:
    """Wait (up to ``timeout_s`` in all) until every matched subscriber of each publisher has
    acknowledged all samples; returns the topics that timed out."""
    from rclpy.duration import Duration

    late = []
    deadline = time.monotonic() + timeout_s
    for name, pub in publishers.items():
        if not pub.get_subscription_count():
            continue
        left = max(deadline - time.monotonic(), 0.001)
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(name)
    return late
