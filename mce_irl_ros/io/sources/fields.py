"""Taking numbers out of messages: a spec entry's field paths checked against the message
definitions stored in the bag (rosbags typestore) and compiled to extractors.

A path is attribute names separated by dots, each optionally indexed (``axes[1]``,
``pose.pose.position.x``); ``<quaternion>.yaw`` is the yaw (rotation about z) of a
``geometry_msgs/msg/Quaternion``. Short aliases exist for the common types
(:data:`ALIASES`: Odometry / PoseStamped / Pose ``x y z yaw``, Odometry / Twist /
TwistStamped ``vx vy vz wx wy wz``). A JointState entry takes ``position`` / ``velocity`` /
``effort`` of the named joints, looked up by name in every message.

An extractor returns the entry's values as a float64 array, or None when a message lacks them
(a joint missing, a sequence shorter than an index): such messages are skipped and counted.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from mce_irl_ros.io.sources.spec import FieldEntry, SourceError

__all__ = ["ALIASES", "JOINT_STATE", "HEADER", "resolve_path", "compile_entry", "has_header",
           "stamp_ns", "field_names", "yaw_of"]

JOINT_STATE = "sensor_msgs/msg/JointState"
HEADER = "std_msgs/msg/Header"
QUATERNION = "geometry_msgs/msg/Quaternion"
_NUMERIC = {"bool", "byte", "char", "octet", "int8", "uint8", "int16", "uint16", "int32",
            "uint32", "int64", "uint64", "float32", "float64"}
# rosbags' Nodetype values
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4

_POSE = {"x": "position.x", "y": "position.y", "z": "position.z", "yaw": "orientation.yaw"}
_TWIST = {"vx": "linear.x", "vy": "linear.y", "vz": "linear.z",
          "wx": "angular.x", "wy": "angular.y", "wz": "angular.z"}
#: Short names per message type -> full paths.
ALIASES: dict[str, dict[str, str]] = {
    "geometry_msgs/msg/Pose": dict(_POSE),
    "geometry_msgs/msg/PoseStamped": {k: "pose." + v for k, v in _POSE.items()},
    "geometry_msgs/msg/PoseWithCovarianceStamped": {k: "pose.pose." + v for k, v in _POSE.items()},
    "geometry_msgs/msg/Twist": dict(_TWIST),
    "geometry_msgs/msg/TwistStamped": {k: "twist." + v for k, v in _TWIST.items()},
    "nav_msgs/msg/Odometry": {**{k: "pose.pose." + v for k, v in _POSE.items()},
                              **{k: "twist.twist." + v for k, v in _TWIST.items()}},
}

_TOKEN = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>\d+)\])?$")


def field_names(typestore: Any, msgtype: str) -> list[str]:
    """The field names of ``msgtype`` (empty if the typestore does not know it)."""
    defs = typestore.fielddefs.get(msgtype)
    return [name for name, _ in defs[1]] if defs else []


def _describe(typestore: Any, msgtype: str) -> str:
    names = field_names(typestore, msgtype)
    alias = sorted(ALIASES.get(msgtype, {}))
    return (f"fields of {msgtype}: {', '.join(names) or 'none'}"
            + (f"; aliases: {', '.join(alias)}" if alias else ""))


def yaw_of(q: Any) -> float:
    """Yaw (rotation about z, radians) of a quaternion with attributes x, y, z, w."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def resolve_path(typestore: Any, msgtype: str, path: str, where: str) -> list[tuple]:
    """The steps of ``path`` into ``msgtype`` (``("attr", name)``, ``("index", i)``,
    ``("yaw",)``), checked against the definitions; SourceError naming the fields there are."""
    full = ALIASES.get(msgtype, {}).get(path, path)
    steps: list[tuple] = []
    current = msgtype      # the message type we are in, or None at a numeric leaf
    tokens = full.split(".")
    for n, tok in enumerate(tokens):
        if current == QUATERNION and tok == "yaw" and n == len(tokens) - 1:
            steps.append(("yaw",))
            return steps
        m = _TOKEN.match(tok)
        if current is None or not m:
            raise SourceError(f"{where}: bad field path {path!r} at {tok!r} "
                              f"({_describe(typestore, msgtype)})")
        defs = typestore.fielddefs.get(current)
        fdesc = dict(defs[1]).get(m["name"]) if defs else None
        if fdesc is None:
            raise SourceError(f"{where}: {current} has no field {m['name']!r} (in {path!r}; "
                              f"{_describe(typestore, current)})")
        steps.append(("attr", m["name"]))
        node, desc = fdesc
        if node in (_ARRAY, _SEQUENCE):
            if m["index"] is None:
                raise SourceError(f"{where}: {current}.{m['name']} is an array: index it, e.g. "
                                  f"{m['name']}[0] or a slice {m['name']}[0:3]")
            steps.append(("index", int(m["index"])))
            (node, desc), _length = desc
        elif m["index"] is not None:
            raise SourceError(f"{where}: {current}.{m['name']} is not an array (in {path!r})")
        if node == _NAME:
            current = desc
        elif node == _BASE:
            if desc[0] not in _NUMERIC:
                raise SourceError(f"{where}: {m['name']} in {path!r} is a {desc[0]}, not a number")
            current = None
        else:
            raise SourceError(f"{where}: unsupported field {m['name']!r} in {path!r}")
    if current is not None:
        what = (f"a {current}: name one of its fields or aliases"
                + (" (or .yaw)" if current == QUATERNION else ""))
        raise SourceError(f"{where}: {path!r} is {what} ({_describe(typestore, current)})")
    return steps


def _getter(steps: list[tuple]) -> Callable[[Any], float | None]:
    def get(msg: Any) -> float | None:
        obj = msg
        for step in steps:
            if step[0] == "attr":
                obj = getattr(obj, step[1])
            elif step[0] == "index":
                if step[1] >= len(obj):
                    return None
                obj = obj[step[1]]
            else:
                return yaw_of(obj)
        return float(obj)
    return get


def _joint_getter(entry: FieldEntry) -> Callable[[Any], np.ndarray | None]:
    cache: dict[tuple, np.ndarray | None] = {}
    wanted = entry.joints
    attr = entry.joint_field

    def get(msg: Any) -> np.ndarray | None:
        names = tuple(msg.name)
        idx = cache.get(names, False)
        if idx is False:
            pos = {n: i for i, n in enumerate(names)}
            idx = (np.asarray([pos[j] for j in wanted], dtype=np.int64)
                   if all(j in pos for j in wanted) else None)
            if len(cache) < 64:
                cache[names] = idx
        if idx is None:
            return None
        values = np.asarray(getattr(msg, attr), dtype=np.float64)
        if values.shape[0] != len(names):     # e.g. no velocities in this message
            return None
        return values[idx]
    return get


def compile_entry(typestore: Any, msgtype: str, entry: FieldEntry, bag: str
                  ) -> Callable[[Any], np.ndarray | None]:
    """An extractor ``msg -> (width,) float64 | None`` for ``entry`` on a topic of type
    ``msgtype`` (checked against the stored definitions; SourceError naming what is there)."""
    where = f"bag {bag}: {entry.key} (topic {entry.topic}, type {msgtype})"
    if entry.type and entry.type != msgtype:
        raise SourceError(f"{where}: the spec expects type {entry.type}")
    if entry.joint_field:
        names = field_names(typestore, msgtype)
        if "name" not in names or entry.joint_field not in names:
            raise SourceError(f"{where}: joints need a JointState-like type with 'name' and "
                              f"{entry.joint_field!r} ({_describe(typestore, msgtype)})")
        get_joints = _joint_getter(entry)
        scale = np.asarray(entry.scale or 1.0)
        offset = np.asarray(entry.offset or 0.0)
        if entry.scale or entry.offset:
            return lambda msg: (None if (v := get_joints(msg)) is None else v * scale + offset)
        return get_joints
    getters = [_getter(resolve_path(typestore, msgtype, p, where)) for p in entry.fields]
    scale = np.asarray(entry.scale or 1.0)
    offset = np.asarray(entry.offset or 0.0)

    def get(msg: Any) -> np.ndarray | None:
        vals = [g(msg) for g in getters]
        if any(v is None for v in vals):
            return None
        return np.asarray(vals, dtype=np.float64) * scale + offset
    return get


def has_header(typestore: Any, msgtype: str) -> bool:
    """Whether ``msgtype`` has a ``header`` field of type std_msgs/msg/Header."""
    defs = typestore.fielddefs.get(msgtype)
    return bool(defs) and dict(defs[1]).get("header") == (_NAME, HEADER)


def stamp_ns(msg: Any) -> int:
    """The header stamp of ``msg`` in nanoseconds (0 when unset)."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)
