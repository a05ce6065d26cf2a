#!/usr/bin/env python3
"""Write a bag of *standard* ROS message types, the way another tool would record a robot:
the point-mass expert's demonstrations as ``sensor_msgs/msg/JointState`` (joints ``x``, ``y``:
position and velocity) and ``geometry_msgs/msg/Twist`` commands on separate topics, at their
own rates, without episode markers (episodes are separated by a pause).

Written with rosbags' own writer (not the project's): rosbag2 MCAP or SQLite3, or ROS 1.

    .venv/bin/python scripts/make_standard_bag.py /tmp/demo_bag --storage mcap \\
        --episodes 20 --state-hz 100 --action-hz 20

States between two control steps (the task steps every 0.1 s) are interpolated linearly;
the sample at each control step is the simulated one. The commands are held for the whole
step (``Twist.linear.x/y`` = direction * max speed, in m/s). Header stamps are the sample
times; log times are 2 ms later (a recorder's latency). The functions are used by the tests
(tests/io/sources) to make their bags.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

LATENCY_NS = 2_000_000


def typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def write_bag(path, storage: str, connections: dict[str, str],
              messages: Iterable[tuple[str, int, object]], ts=None) -> None:
    """Write ``messages`` (topic, log time ns, message) to a new bag at ``path``:
    ``storage`` ``mcap`` / ``sqlite3`` (rosbag2 directory) or ``ros1`` (a ``.bag`` file)."""
    ts = ts or typestore()
    path = Path(path)
    if storage == "ros1":
        from rosbags.rosbag1 import Writer as Writer1
        writer, ser = Writer1(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
        writer, ser = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer:
        conns = {t: writer.add_connection(t, m, typestore=ts) for t, m in connections.items()}
        for topic, t_ns, msg in messages:
            writer.write(conns[topic], int(t_ns), ser(msg, connections[topic]))


def header(ts, t_ns: int, frame: str = ""):
    T = ts.types
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)), frame_id=frame)


def joint_state(ts, t_ns: int, names, position, velocity, effort=()):
    return ts.types["sensor_msgs/msg/JointState"](
        header=header(ts, t_ns), name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64))


def vector3(ts, x=0.0, y=0.0, z=0.0):
    return ts.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def twist(ts, vx=0.0, vy=0.0, wz=0.0):
    return ts.types["geometry_msgs/msg/Twist"](linear=vector3(ts, vx, vy),
                                               angular=vector3(ts, 0.0, 0.0, wz))


def odometry(ts, t_ns: int, x, y, yaw, vx=0.0, vy=0.0, wz=0.0):
    T = ts.types
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)),
                                          w=float(np.cos(yaw / 2)))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y),
                                                                            z=0.0), orientation=q)
    return T["nav_msgs/msg/Odometry"](
        header=header(ts, t_ns, "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=twist(ts, vx, vy, wz), covariance=np.zeros(36)))


def expert_arrays(n_episodes: int, seed: int = 3) -> dict:
    """The point mass's soft-optimal expert on the physics (``pipeline.rollout_policy``)."""
    from mce_irl_ros.core import soft_value_iteration
    from mce_irl_ros.learning import pipeline as pl
    from mce_irl_ros.tasks import default_task, true_reward_on_grid

    prob = pl.make_problem(default_task(seed=0), samples_per_pair=8, seed=0)
    policy = soft_value_iteration(prob.mdp, true_reward_on_grid(prob.task, prob.discretiser)).policy
    return pl.rollout_policy(default_task(), prob.discretiser, policy, n_episodes, seed=seed)


def expert_messages(ts, arrays: dict, *, state_hz: float = 10.0, action_hz: float = 10.0,
                    control_dt: float = 0.1, max_speed: float = 1.0 / 6.0 / 0.1,
                    joint_order=("y", "x"), gap_s: float = 1.0, start_ns: int = 10**9,
                    state_topic: str = "/joint_states", action_topic: str = "/cmd_vel"):
    """(topic, log time, message) of the expert's episodes (see the module docstring);
    ``joint_order``: the order the JointState messages name the joints in."""
    from mce_irl_ros.tasks.point_mass import ACTION_DIRECTIONS

    H = int(arrays["step"].max()) + 1
    order = [("x", "y").index(j) for j in joint_order]
    out = []
    dt_ns = int(round(control_dt * 1e9))
    per_state = int(round(state_hz * control_dt))
    per_action = int(round(action_hz * control_dt))
    t0 = start_ns
    for e in np.unique(arrays["episode_id"]):
        rows = np.flatnonzero(arrays["episode_id"] == e)
        rows = rows[np.argsort(arrays["step"][rows])]
        obs = np.vstack([arrays["state"][rows], arrays["next_state"][rows[-1:]]])   # (H+1, 4)
        for k in range(H + 1):
            subs = range(per_state) if k < H else range(1)
            for j in subs:
                f = j / per_state
                o = obs[k] if j == 0 else (1 - f) * obs[k] + f * obs[k + 1]
                t = t0 + k * dt_ns + int(round(j * dt_ns / per_state))
                out.append((state_topic, t + LATENCY_NS,
                            joint_state(ts, t, joint_order, o[:2][order], o[2:4][order])))
            if k < H:
                a = int(arrays["action"][rows[k]][0])
                v = ACTION_DIRECTIONS[a] * max_speed
                for j in range(per_action):
                    t = t0 + k * dt_ns + int(round(j * dt_ns / per_action))
                    out.append((action_topic, t + LATENCY_NS, twist(ts, v[0], v[1])))
        t0 += H * dt_ns + int(round(gap_s * 1e9))
    out.sort(key=lambda m: m[1])
    return out


def write_expert_bag(path, arrays: dict, storage: str = "mcap", **kw) -> None:
    """The expert's demonstrations as JointState + Twist in a new bag (see expert_messages)."""
    ts = typestore()
    msgs = expert_messages(ts, arrays, **kw)
    write_bag(path, storage, {kw.get("state_topic", "/joint_states"): "sensor_msgs/msg/JointState",
                              kw.get("action_topic", "/cmd_vel"): "geometry_msgs/msg/Twist"},
              msgs, ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the bag to write (a directory; a .bag file for --storage ros1)")
    ap.add_argument("--storage", choices=("mcap", "sqlite3", "ros1"), default="mcap")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--state-hz", type=float, default=100.0)
    ap.add_argument("--action-hz", type=float, default=20.0)
    ap.add_argument("--gap-s", type=float, default=1.0)
    args = ap.parse_args(argv)
    if Path(args.out).exists():
        print(f"make_standard_bag: {args.out} exists", file=sys.stderr)
        return 1
    arrays = expert_arrays(args.episodes, args.seed)
    write_expert_bag(args.out, arrays, args.storage, state_hz=args.state_hz,
                     action_hz=args.action_hz, gap_s=args.gap_s)
    print(f"wrote {args.out} ({args.storage}): {args.episodes} episodes, JointState "
          f"{args.state_hz:g} Hz on /joint_states, Twist {args.action_hz:g} Hz on /cmd_vel")
    return 0


if __name__ == "__main__":
    sys.exit(main())
