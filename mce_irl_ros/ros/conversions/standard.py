"""Standard ROS messages: sensor_msgs/JointState (a task's joint state)."""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from mce_irl_ros.ros.conversions.validation import (
    MAX_ARRAY_LEN,
    ConversionError,
    _check_str,
    as_vector,
    header_ns,
    set_stamp,
    to_float_array,
)

__all__ = ["JointStateData", "joint_state_msg", "joint_state_from_msg"]


class JointStateData(NamedTuple):
    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    stamp_ns: int



def joint_state_msg(name: Any, position: Any = (), velocity: Any = (), effort: Any = (), *,
                    stamp_ns: int | None = None, frame_id: str = "", msg: Any = None) -> Any:
    """sensor_msgs/JointState. Also accepts a ``tasks.definition.JointStateData`` as ``name``
    (``joint_state_msg(task.joint_state(), stamp_ns=...)``)."""
    if msg is None:
        from sensor_msgs.msg import JointState

        msg = JointState()
    if hasattr(name, "_fields") and hasattr(name, "position"):
        name, position, velocity, effort = name.name, name.position, name.velocity, name.effort
    names = [str(n) for n in name]
    k = len(names)
    for fld, vals in (("position", position), ("velocity", velocity), ("effort", effort)):
        n = len(vals)
        if n not in (0, k):
            raise ConversionError(f"joint_state.{fld}", "wrong_length",
                                  f"wrong length {n}, expected {k} (one per joint) or 0")
    set_stamp(msg, stamp_ns, frame_id)
    msg.name = names
    msg.position = to_float_array(position)
    msg.velocity = to_float_array(velocity)
    msg.effort = to_float_array(effort)
    return msg


def joint_state_from_msg(msg: Any) -> JointStateData:
    if len(msg.name) > MAX_ARRAY_LEN:
        raise ConversionError("joint_state.name", "too_large",
                              f"too large ({len(msg.name)} names, at most {MAX_ARRAY_LEN})")
    names = tuple(_check_str(n, f"joint_state.name[{i}]") for i, n in enumerate(msg.name))
    k = len(names)
    stamp = header_ns(msg, "joint_state")
    out = []
    for fld in ("position", "velocity", "effort"):
        v = as_vector(getattr(msg, fld), f"joint_state.{fld}", max_abs=None)
        if v.shape[0] not in (0, k):
            raise ConversionError(f"joint_state.{fld}", "wrong_length",
                                  f"wrong length {v.shape[0]}, expected {k} (one per joint) or 0")
        out.append(v)
    return JointStateData(names, out[0], out[1], out[2], stamp)
