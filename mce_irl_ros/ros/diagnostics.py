"""``/diagnostics``: every node's status as a ``diagnostic_msgs/DiagnosticArray``, the ROS
convention that ``rqt_robot_monitor``, the diagnostic aggregator and Foxglove read.

:class:`~mce_irl_ros.ros.runtime.NodeBase` publishes one :class:`Status` per node at
``diagnostics_period_s`` (1 Hz by default) on the absolute topic :data:`TOPIC` with
:data:`QOS_DIAGNOSTICS` (reliable, volatile, depth 10: the defaults of
``diagnostic_updater``).  The status is built here without rclpy (:func:`build_status`), from

* the node's ``summary()`` dict (the same one its summary line logs): every leaf becomes a
  key/value, nested keys joined with ``.`` (``dropped.bad_shape``), lists and other values as
  compact JSON, long values cut to :data:`MAX_VALUE_CHARS`;
* the drop counters of the node (:class:`~mce_irl_ros.ros.runtime.DropCounter`, by what and
  reason): messages dropped since the previous status make it ``WARN``, with the counts by
  reason in the message;
* an optional override of the node (its ``diagnostic_level()`` hook: ``(level, message)`` or
  None), and ``ERROR`` when ``summary()`` itself raised.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from mce_irl_ros.io.files import json_dumps

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "TOPIC", "QOS_DEPTH",
           "MAX_VALUE_CHARS", "Status", "flatten", "drop_deltas", "build_status",
           "error_status", "to_message", "qos_diagnostics"]

#: ``diagnostic_msgs/DiagnosticStatus`` levels.
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
#: The ROS convention's absolute topic (not remapped by a node's namespace).
TOPIC = "/diagnostics"
#: History depth of the publisher (diagnostic_updater's default).
QOS_DEPTH = 10
#: A key/value longer than this is cut (a summary's growing list must not grow the message).
MAX_VALUE_CHARS = 512


@dataclass
class Status:
    """One ``DiagnosticStatus``, without rclpy."""

    name: str
    level: int = OK
    message: str = ""
    hardware_id: str = ""
    values: list[tuple[str, str]] = field(default_factory=list)

    def as_dict(self) -> dict[str, str]:
        return dict(self.values)


def _text(value: Any) -> str:
    if isinstance(value, str):
        s = value
    elif isinstance(value, bool) or value is None:
        s = json_dumps(value)
    elif isinstance(value, int):
        s = str(value)
    elif isinstance(value, float):
        s = repr(value) if math.isfinite(value) else str(value)
    else:
        try:
            s = json_dumps(value, lenient=True, separators=(",", ":"), sort_keys=True)
        except (TypeError, ValueError):
            s = str(value)
    if len(s) > MAX_VALUE_CHARS:
        s = s[:MAX_VALUE_CHARS - 3] + "..."
    return s


def flatten(summary: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """The leaves of a summary dict as ``(key, text)`` pairs, in order; nested dicts give
    ``outer.inner`` keys (an empty nested dict gives ``outer: {}``)."""
    out: list[tuple[str, str]] = []
    for k, v in summary.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.extend(flatten(v, key + "."))
        else:
            out.append((key, _text(v)))
    return out


def drop_deltas(before: Mapping[str, int], now: Mapping[str, int]) -> dict[str, int]:
    """The counts that grew from ``before`` to ``now`` (``{"<what>: <reason>": n}``)."""
    return {k: n - before.get(k, 0) for k, n in sorted(now.items()) if n > before.get(k, 0)}


def build_status(name: str, summary: Mapping[str, Any], *,
                 drops_before: Mapping[str, int] | None = None,
                 drops_now: Mapping[str, int] | None = None, period_s: float = 1.0,
                 uptime_s: float | None = None,
                 override: tuple[int, str] | None = None) -> Status:
    """The status of node ``name`` from its ``summary()`` and drop counts.

    Level: ``override`` (the node's ``diagnostic_level()``) when given; else WARN when
    messages were dropped since the previous status (``drops_now`` - ``drops_before``, keys
    ``"<what>: <reason>"``), else OK.  Key/values: the flattened summary (its ``node`` key is
    the status name, left out), then ``uptime_s``, ``dropped_total`` (all counters) and
    ``dropped_last_period``."""
    now = dict(drops_now or {})
    new = drop_deltas(drops_before or {}, now)
    n_new = sum(new.values())
    values = [(k, v) for k, v in flatten(summary) if k != "node"]
    if uptime_s is not None:
        values.append(("uptime_s", f"{uptime_s:.1f}"))
    values.append(("dropped_total", str(sum(now.values()))))
    values.append(("dropped_last_period", str(n_new)))
    if n_new:
        detail = ", ".join(f"{k} {n}" for k, n in new.items())
        level, message = WARN, (f"{n_new} message{'s' if n_new != 1 else ''} dropped in the "
                                f"last {period_s:g} s ({detail})")
    else:
        level, message = OK, "running"
    if override is not None:
        level, message = int(override[0]), str(override[1])
    if level not in LEVEL_NAMES:
        raise ValueError(f"diagnostic level must be one of {sorted(LEVEL_NAMES)}, got {level}")
    return Status(name=name, level=level, message=message, values=values)


def error_status(name: str, exc: BaseException) -> Status:
    """ERROR status of a node whose ``summary()`` (or level hook) raised."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return Status(name=name, level=ERROR, message=_text(f"status unavailable: {text}"))


# --------------------------------------------------------------------------- ROS message


def qos_diagnostics() -> Any:
    """``/diagnostics`` QoS: reliable, volatile, keep last :data:`QOS_DEPTH`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def to_message(statuses: Iterable[Status], stamp: Any = None) -> Any:
    """A ``diagnostic_msgs/DiagnosticArray`` of ``statuses`` (``stamp``: a
    ``builtin_interfaces/Time``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.status = [DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message,
                                   hardware_id=s.hardware_id,
                                   values=[KeyValue(key=k, value=v) for k, v in s.values])
                  for s in statuses]
    return msg
