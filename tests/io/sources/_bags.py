"""Bags written by rosbags' own writer (not the project's) for the io.sources tests, through
scripts/make_standard_bag.py (loaded by path: the script is the one place that writes them)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "make_standard_bag.py"
_spec = importlib.util.spec_from_file_location("make_standard_bag", _SCRIPT)
msb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(msb)

JS = "sensor_msgs/msg/JointState"
TWIST = "geometry_msgs/msg/Twist"
S = 1_000_000_000


def robot_messages(ts, *, episodes=3, seconds=1.0, gap_s=1.0, js_hz=100, tw_hz=20,
                   names=("b", "a")):
    """A two-joint arm: JointState at ``js_hz`` naming the joints ``names`` (the spec asks for
    ``a, b``), position a = t, b = 2 t (t = time in the episode), velocity (1, 2); Twist at
    ``tw_hz`` with linear.x = the episode index, linear.y = t. No markers: pauses of ``gap_s``."""
    out = []
    t0 = S
    for e in range(episodes):
        n_js = int(round(seconds * js_hz)) + 1
        for i in range(n_js):
            t = i / js_hz
            vals = {"a": (t, 1.0), "b": (2 * t, 2.0)}
            pos = [vals[n][0] for n in names]
            vel = [vals[n][1] for n in names]
            stamp = t0 + int(round(t * S))
            out.append(("/joint_states", stamp, msb.joint_state(ts, stamp, names, pos, vel)))
        for i in range(int(round(seconds * tw_hz)) + 1):
            t = i / tw_hz
            out.append(("/cmd_vel", t0 + int(round(t * S)), msb.twist(ts, float(e), t)))
        t0 += int(round((seconds + gap_s) * S))
    out.sort(key=lambda m: m[1])
    return out


def write_robot_bag(path, storage="mcap", **kw):
    ts = msb.typestore()
    msb.write_bag(path, storage, {"/joint_states": JS, "/cmd_vel": TWIST},
                  robot_messages(ts, **kw), ts)
    return path


ROBOT_SPEC = {
    "name": "arm",
    "state": [{"topic": "/joint_states", "field": "position", "joints": ["a", "b"]},
              {"topic": "/joint_states", "field": "velocity", "joints": ["a", "b"]}],
    "action": [{"topic": "/cmd_vel", "fields": ["linear.x", "linear.y"]}],
    "timing": {"clock": "header", "rate_hz": 10.0, "pairing": "hold"},
    "episodes": {"by": "gap", "gap_s": 0.5},
}


def spec(**changes):
    d = {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v)
         for k, v in ROBOT_SPEC.items()}
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k].update(v)
        else:
            d[k] = v
    return d


def tree_digest(path) -> dict:
    """{file: (size, mtime_ns, bytes hash)} of a bag (to check it is only read)."""
    import hashlib
    p = Path(path)
    files = [p] if p.is_file() else sorted(x for x in p.rglob("*") if x.is_file())
    return {str(f): (f.stat().st_size, f.stat().st_mtime_ns,
                     hashlib.sha256(f.read_bytes()).hexdigest()) for f in files}


__all__ = ["msb", "write_robot_bag", "robot_messages", "spec", "ROBOT_SPEC", "tree_digest", "np"]
