"""/diagnostics (NodeBase): a running node publishes its status as a
diagnostic_msgs/DiagnosticArray; dropped messages make it WARN for one period."""
from __future__ import annotations

from mce_irl_ros.ros import diagnostics as diag
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

PERIOD = 0.2


def test_recorder_status_on_diagnostics_and_warn_on_drops(procs, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from mce_irl_interfaces.msg import Observation

    rec = procs.start("recorder", {"output": str(tmp_path / "bag"),
                                   "diagnostics_period_s": PERIOD})
    with ros_client() as (node, ex):
        got: list = []
        node.create_subscription(DiagnosticArray, diag.TOPIC,
                                 lambda m: got.extend(s for s in m.status
                                                      if s.name == "recorder"),
                                 diag.qos_diagnostics())
        pub_o = node.create_publisher(Observation, "observation", QOS_DATA)
        assert spin_until(ex, lambda: got and pub_o.get_subscription_count() >= 1, 15, [rec]), \
            procs.outputs()
        first = got[-1]
        assert first.level == DiagnosticStatus.OK and first.hardware_id == "", first
        values = {kv.key: kv.value for kv in first.values}
        assert values["recorded_total"] == "0" and values["dropped_total"] == "0", values
        assert values["output"] == str(tmp_path / "bag") and "uptime_s" in values, values

        bad = Observation()
        bad.observation = [1.0, 2.0]       # wrong length: dropped
        pub_o.publish(bad)
        n = len(got)
        assert spin_until(ex, lambda: any(s.level == DiagnosticStatus.WARN for s in got[n:]),
                          10, [rec]), procs.outputs()
        warn = next(s for s in got[n:] if s.level == DiagnosticStatus.WARN)
        assert warn.message.startswith("1 message dropped in the last 0.2 s"), warn.message
        assert "/observation: wrong_length 1" in warn.message, warn.message
        values = {kv.key: kv.value for kv in warn.values}
        assert values["dropped./observation.wrong_length"] == "1", values
        assert values["dropped_total"] == "1" and values["dropped_last_period"] == "1", values
        # the next period has no new drop: OK again, the total stays
        k = got.index(warn) + 1
        assert spin_until(ex, lambda: len(got) > k, 5, [rec]), procs.outputs()
        assert got[k].level == DiagnosticStatus.OK, got[k]
        assert {kv.key: kv.value for kv in got[k].values}["dropped_total"] == "1"
    assert rec.stop() == 0, procs.outputs()


def test_diagnostics_period_is_checked(procs):
    p = procs.start("demonstrator", {"diagnostics_period_s": 0.05})
    assert wait_exit(p, 20) == 2, p.output
    assert "'diagnostics_period_s' must be 0 (off) or >= 0.1, got 0.05" in p.output, p.output
