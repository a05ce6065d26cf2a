"""The /diagnostics status builder (mce_irl_ros.ros.diagnostics), without a ROS graph."""
from __future__ import annotations

import numpy as np
import pytest

from mce_irl_ros.ros import diagnostics as diag


def test_flatten_nested_lists_and_scalars():
    summary = {"node": "recorder", "recorded": {"observation": 3, "action": 2},
               "dropped": {}, "ok": True, "none": None, "mean": 0.25, "nan": float("nan"),
               "seconds": [0.1, 0.2], "n": np.int64(7), "path": "/tmp/x",
               "deep": {"a": {"b": 1}}}
    flat = dict(diag.flatten(summary))
    assert flat["recorded.observation"] == "3" and flat["recorded.action"] == "2"
    assert flat["dropped"] == "{}"
    assert flat["ok"] == "true" and flat["none"] == "null"
    assert flat["mean"] == "0.25" and flat["nan"] == "nan"
    assert flat["seconds"] == "[0.1,0.2]" and flat["n"] == "7"
    assert flat["path"] == "/tmp/x" and flat["deep.a.b"] == "1"
    assert all(isinstance(v, str) for v in flat.values())


def test_long_values_are_cut():
    flat = dict(diag.flatten({"learn_seconds": list(range(10_000))}))
    v = flat["learn_seconds"]
    assert len(v) == diag.MAX_VALUE_CHARS and v.endswith("...")


def test_ok_status_key_values():
    s = diag.build_status("simulator", {"node": "simulator", "steps": 12,
                                        "dropped": {}}, uptime_s=3.04)
    assert (s.name, s.level, s.hardware_id, s.message) == ("simulator", diag.OK, "", "running")
    d = s.as_dict()
    assert "node" not in d      # the status name
    assert d["steps"] == "12" and d["uptime_s"] == "3.0"
    assert d["dropped_total"] == "0" and d["dropped_last_period"] == "0"


def test_new_drops_warn_with_counts_by_reason():
    before = {"observation: bad_shape": 2}
    now = {"observation: bad_shape": 5, "message: stale_model": 1}
    s = diag.build_status("executor", {"node": "executor"}, drops_before=before,
                          drops_now=now, period_s=1.0)
    assert s.level == diag.WARN
    assert s.message == ("4 messages dropped in the last 1 s "
                         "(message: stale_model 1, observation: bad_shape 3)")
    d = s.as_dict()
    assert d["dropped_total"] == "6" and d["dropped_last_period"] == "4"
    # the next period without new drops is OK again, the total stays
    s2 = diag.build_status("executor", {}, drops_before=now, drops_now=now)
    assert s2.level == diag.OK and s2.as_dict()["dropped_total"] == "6"


def test_one_drop_singular_and_deltas():
    assert diag.drop_deltas({"a": 1}, {"a": 1, "b": 0}) == {}
    assert diag.drop_deltas({}, {"b": 2, "a": 1}) == {"a": 1, "b": 2}
    s = diag.build_status("n", {}, drops_now={"x: y": 1}, period_s=0.5)
    assert s.message == "1 message dropped in the last 0.5 s (x: y 1)"


def test_override_level_and_bad_level():
    s = diag.build_status("learner", {}, drops_now={"x: y": 1},
                          override=(diag.ERROR, "learning failed"))
    assert (s.level, s.message) == (diag.ERROR, "learning failed")
    with pytest.raises(ValueError, match="diagnostic level"):
        diag.build_status("learner", {}, override=(7, "?"))


def test_error_status():
    s = diag.error_status("recorder", ValueError("writer\nclosed"))
    assert (s.level, s.name) == (diag.ERROR, "recorder")
    assert s.message == "status unavailable: ValueError: writer closed"


def test_to_message():
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticStatus

    s = diag.build_status("replay", {"node": "replay", "published": {"action": 4}},
                          drops_now={"m: r": 1})
    msg = diag.to_message([s], Time(sec=5, nanosec=6))
    assert msg.header.stamp.sec == 5 and len(msg.status) == 1
    st = msg.status[0]
    assert st.level == DiagnosticStatus.WARN and st.name == "replay" and st.hardware_id == ""
    assert {kv.key: kv.value for kv in st.values}["published.action"] == "4"
    qos = diag.qos_diagnostics()
    assert qos.depth == diag.QOS_DEPTH == 10
