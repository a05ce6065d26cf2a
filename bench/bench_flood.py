#!/usr/bin/env python
"""Flood: do the recorder and the live learner keep bounded memory under a flood of large
messages (issue #33)?

    .venv/bin/python -m bench.bench_flood                 # 400 Transitions of 10^6 floats
    .venv/bin/python -m bench.bench_flood --count 50 --after 10   # a quick look

recorder (topics: transition) + learner (live) as real processes on an isolated ROS domain;
this process publishes ``--count`` Transitions whose state and next_state hold ``--floats``
float64 values together (8 MB per message at 10^6: every one over both nodes' limits), RELIABLE,
KEEP_LAST ``--pub-depth``, then a valid Transition. The resident set size (VmRSS) of each node
is sampled every 0.05 s: idle (before the flood), peak (max sample and the kernel's VmHWM),
and ``--after`` seconds after the last message was published. Goal (issue #33): peak <= 1.5 x
idle + the configured limits, after within 10 % of idle. Nothing is asserted (a benchmark);
the figures go to bench/results/flood.json (flood_quick.json with --count < 400).
``--recorder-params '{"qos_history": "keep_all", "max_message_bytes": 16777216}'`` measures
the old recorder defaults.

``--modes`` runs the same flood against differently configured nodes, interleaved, ``--repeats``
times each (medians reported, with the load average before and after each run):

* ``xml``: the nodes' own ``configure_dds`` (the default package profile: the bounded one for
  the learner, the unbounded one for the recorder, + ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``: data
  readers with DYNAMIC history memory);
* ``rmw``: ``RMW_FASTRTPS_USE_QOS_FROM_XML=0``, rmw_fastrtps's own overrides (readers
  PREALLOCATED_WITH_REALLOC: the behaviour before);
* ``xml:<POLICY>``: the package profile with the readers' historyMemoryPolicy replaced by
  POLICY (e.g. ``xml:DYNAMIC_REUSABLE``), written to the run's private temp directory;
* ``bounded``: the bounded profile named (``MCE_IRL_ROS_FASTDDS_PROFILE=bounded``, the
  default of every node but the recorder: the data topics' readers hold at most 8 samples);
* ``unbounded``: the profile without that limit (``MCE_IRL_ROS_FASTDDS_PROFILE=unbounded``);
* ``xml:max_samples=<N>``: the bounded profile with that reader sample limit (resourceLimitsQos
  max_samples / max_samples_per_instance, 8) set to N; ``N = 0`` removes it (the ROS depth alone
  bounds the history, as in the unbounded profile).

After ``--after`` seconds the flooding publisher is destroyed and, ``--gone`` seconds later, the
RSS is read again (``gone_MiB``): with the reader sample limit the flood is still being sent
then (the writer holds what the readers refused), and it ends only when the writer does.

The flooding publisher (this process) is an outside one: rmw_fastrtps and Fast DDS defaults
(no profile, 3 s heartbeat) in every mode.
"""
from __future__ import annotations

import argparse
import array
import json
import os
import random
import re
import shutil
import signal
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from mce_irl_ros.cli.launcher import kill_process_groups, node_executable, ros_args, ros_env
from mce_irl_ros.io.files import atomic_write_text, json_dumps

REPO = Path(__file__).resolve().parents[1]


def _status(pid: int, key: str) -> float:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


_DDS_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
             "RMW_FASTRTPS_USE_QOS_FROM_XML", "RMW_FASTRTPS_PUBLICATION_MODE",
             "MCE_IRL_ROS_FASTDDS_PROFILE")


def mode_env(mode: str, work: Path) -> dict[str, str]:
    """The DDS variables the node processes get in ``mode`` (see the module docstring)."""
    if mode == "xml":
        return {}
    if mode == "rmw":
        return {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"}
    if mode in ("bounded", "unbounded"):
        return {"MCE_IRL_ROS_FASTDDS_PROFILE": mode}
    from mce_irl_ros.ros.dds import BOUNDED_PROFILE_PATH, PROFILE_PATH
    n = re.fullmatch(r"xml:max_samples=(\d+)", mode)
    text = (BOUNDED_PROFILE_PATH if n else PROFILE_PATH).read_text(encoding="utf-8")
    reader = text.index("<data_reader")
    head, tail = text[:reader], text[reader:]
    m = re.fullmatch(r"xml:([A-Z_]+)", mode)
    if m:
        tail = re.sub(r"<historyMemoryPolicy>[A-Z_]+</historyMemoryPolicy>",
                      f"<historyMemoryPolicy>{m.group(1)}</historyMemoryPolicy>", tail, count=1)
    elif n and int(n.group(1)) == 0:
        from bench.bench_reader_limit import without_reader_limits

        tail = without_reader_limits(tail)[0]
    elif n:
        for tag in ("max_samples", "max_samples_per_instance", "allocated_samples"):
            tail = re.sub(rf"<{tag}>\d+</{tag}>", f"<{tag}>{n.group(1)}</{tag}>", tail)
    else:
        raise SystemExit(f"unknown mode {mode!r} (xml, bounded, unbounded, rmw, xml:<POLICY>, "
                         "xml:max_samples=<N>)")
    text = head + tail
    alt = work / f"profile_{re.sub(r'[^A-Za-z0-9_]', '_', mode[4:])}.xml"
    alt.write_text(text, encoding="utf-8")
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(alt), "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}


def run_once(args, mode: str) -> dict:
    """One flood against a fresh recorder + learner configured as ``mode``."""
    work = Path(tempfile.mkdtemp(prefix="mce_irl_flood_"))
    env = ros_env(random.randint(150, 230), str(work / "log"))
    for k in _DDS_VARS:
        env.pop(k, None)
    env.update(mode_env(mode, work))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "ROS_LOG_DIR") if k in env})
    nodes = {"recorder": {"output": str(work / "bag"), "topics": ["transition"],
                          **json.loads(args.recorder_params)},
             "learner": {"live": True, "samples_per_pair": 2, "horizon": 3,
                         "relearn_every_episodes": 1000}}
    procs, logs = {}, {}
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from mce_irl_ros.ros import conversions as conv
    from mce_irl_ros.ros.runtime import parse_summary

    load_before = os.getloadavg()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    samples: list[tuple[float, dict]] = []
    stop = threading.Event()
    try:
        for name, params in nodes.items():
            logs[name] = open(work / f"{name}.log", "w")
            procs[name] = subprocess.Popen(node_executable(name) + ros_args(params), env=env,
                                           stdout=logs[name], stderr=subprocess.STDOUT,
                                           start_new_session=True)
        from mce_irl_interfaces.msg import Transition
        node = rclpy.create_node("flood", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=args.pub_depth,
                         reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Transition, "transition", qos)
        t_wait = time.monotonic() + 120
        while pub.get_subscription_count() < 2:
            if time.monotonic() > t_wait or any(p.poll() is not None for p in procs.values()):
                raise RuntimeError("the nodes did not start:\n" + "".join(
                    (work / f"{n}.log").read_text()[-2000:] for n in procs))
            ex.spin_once(timeout_sec=0.1)
        for k in range(5):   # a few valid ones, then let both settle
            pub.publish(conv.transition_msg(k, 0, [0.1] * 4, 1, [0.2] * 4, reward=0.0,
                                            stamp_ns=1 + k))
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        t0 = time.monotonic()

        def sampler():
            while not stop.is_set():
                samples.append((time.monotonic() - t0,
                                {n: _status(p.pid, "VmRSS") for n, p in procs.items()}))
                time.sleep(0.05)
        th = threading.Thread(target=sampler, daemon=True)
        th.start()
        time.sleep(1.0)
        idle = {n: _status(p.pid, "VmRSS") for n, p in procs.items()}
        hwm0 = {n: _status(p.pid, "VmHWM") for n, p in procs.items()}
        big = conv.transition_msg(100, 0, [0.1] * 4, 1, [0.2] * 4, reward=0.0, stamp_ns=10)
        big.state = big.next_state = array.array("d", bytes(8 * (args.floats // 2)))
        t_flood = time.monotonic()
        for k in range(args.count):
            big.step = 1 + k
            conv.ns_to_time(1000 + k, big.header.stamp)
            pub.publish(big)
            ex.spin_once(timeout_sec=0)
        pub.publish(conv.transition_msg(200, 0, [0.1] * 4, 1, [0.2] * 4, reward=0.0,
                                        stamp_ns=10 ** 6))
        flood_s = time.monotonic() - t_flood
        del big
        t_end = time.monotonic() + args.after
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        after = {n: _status(p.pid, "VmRSS") for n, p in procs.items()}
        node.destroy_publisher(pub)   # the flood ends when its writer does
        t_end = time.monotonic() + args.gone
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        gone = {n: _status(p.pid, "VmRSS") for n, p in procs.items()}
        hwm = {n: _status(p.pid, "VmHWM") for n, p in procs.items()}
        stop.set()
        th.join(2)
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                pass
    finally:
        stop.set()
        kill_process_groups(procs.values())
        for fh in logs.values():
            fh.close()
        rclpy.try_shutdown(context=ctx)
    texts = {n: (work / f"{n}.log").read_text() for n in procs}
    summ = {n: parse_summary(texts[n], n) or {} for n in procs}
    shutil.rmtree(work, ignore_errors=True)
    from mce_irl_ros.ros.qos import MAX_MESSAGE_BYTES, transition_limit
    from mce_irl_ros.tasks import registry
    d = registry.default()
    limits_mib = {"recorder": json.loads(args.recorder_params).get(
        "max_message_bytes", MAX_MESSAGE_BYTES) / 2 ** 20,
        "learner": transition_limit(d.state_dim, d.action_dim) / 2 ** 20}
    per = {}
    for n in procs:
        peak = max([s[1][n] for s in samples if s[1][n] == s[1][n]] or [float("nan")])
        goal_peak = 1.5 * idle[n] + limits_mib[n]
        per[n] = {"idle_MiB": round(idle[n], 1), "peak_sampled_MiB": round(peak, 1),
                  "VmHWM_before_MiB": round(hwm0[n], 1), "VmHWM_MiB": round(hwm[n], 1),
                  "after_MiB": round(after[n], 1), "gone_MiB": round(gone[n], 1),
                  "limit_MiB": round(limits_mib[n], 3),
                  "goal_peak_MiB": round(goal_peak, 1), "peak_ok": peak <= goal_peak,
                  "after_ok": after[n] <= 1.1 * idle[n],
                  "dropped": summ[n].get("dropped"),
                  "dds_xml_errors": texts[n].count("XMLPARSER"), "summary": summ[n]}
    return {"mode": mode, "node_env": {k: v for k, v in env.items() if k in _DDS_VARS},
            "flood_publish_s": round(flood_s, 1),
            "loadavg_before": [round(x, 2) for x in load_before],
            "loadavg_after": [round(x, 2) for x in os.getloadavg()], "nodes": per}


def _too_large(per_node: dict) -> int:
    """How many flood messages reached the node's callback (all are dropped ``too_large``)."""
    dropped = per_node.get("dropped") or {}
    if all(isinstance(v, dict) for v in dropped.values()):   # the recorder: per topic
        return sum(v.get("too_large", 0) for v in dropped.values())
    return int(dropped.get("too_large", 0))


def _median(runs: list[dict], node: str, key: str) -> float:
    return round(statistics.median(r["nodes"][node][key] for r in runs), 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=400)
    ap.add_argument("--floats", type=int, default=10 ** 6)
    ap.add_argument("--after", type=float, default=60.0)
    ap.add_argument("--pub-depth", type=int, default=400)
    ap.add_argument("--gone", type=float, default=10.0,
                    help="seconds after the flooding publisher is destroyed (gone_MiB)")
    ap.add_argument("--recorder-params", default="{}")
    ap.add_argument("--modes", default="xml,rmw",
                    help="comma-separated: xml (default nodes), rmw (RMW_FASTRTPS_USE_QOS_FROM_XML"
                         "=0), xml:<reader historyMemoryPolicy>, xml:max_samples=<N> (0: none)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", default="", help="results file (default bench/results/flood.json, "
                                              "flood_quick.json with --count < 400)")
    args, _unknown = ap.parse_known_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    for k in _DDS_VARS:   # this process is the outside publisher: rmw / Fast DDS defaults
        os.environ.pop(k, None)
    runs: dict[str, list] = {m: [] for m in modes}
    for rep in range(args.repeats):
        for mode in modes:   # interleaved, so that load drifts hit every mode alike
            r = run_once(args, mode)
            runs[mode].append(r)
            print(f"[{mode} #{rep + 1}] load {r['loadavg_before'][0]}: " + "; ".join(
                f"{n} {v['idle_MiB']} / {v['peak_sampled_MiB']} / {v['after_MiB']} / "
                f"{v['gone_MiB']} MiB, {_too_large(v)} too_large"
                for n, v in r["nodes"].items()), flush=True)
    medians = {}
    for mode, rs in runs.items():
        medians[mode] = {}
        for n in rs[0]["nodes"]:
            idle, peak, after, gone = (_median(rs, n, k) for k in
                                       ("idle_MiB", "peak_sampled_MiB", "after_MiB", "gone_MiB"))
            goal = round(1.5 * idle + rs[0]["nodes"][n]["limit_MiB"], 1)
            medians[mode][n] = {"idle_MiB": idle, "peak_MiB": peak, "after_MiB": after,
                                "gone_MiB": gone, "gone_ok": gone <= 1.1 * idle,
                                "goal_peak_MiB": goal, "peak_ok": peak <= goal,
                                "after_ok": after <= 1.1 * idle,
                                "reached_callback": [_too_large(r["nodes"][n]) for r in rs]}
    result = {"count": args.count, "floats": args.floats,
              "message_MB": round(8 * args.floats / 1e6, 1), "after_s": args.after,
              "pub_depth": args.pub_depth, "gone_s": args.gone, "recorder_params": json.loads(args.recorder_params),
              "repeats": args.repeats, "machine": {"cores": os.cpu_count()},
              "median": medians, "runs": runs}
    out = Path(args.out) if args.out else REPO / "bench" / "results" / (
        "flood.json" if args.count >= 400 else "flood_quick.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json_dumps(result, indent=2) + "\n")
    for mode, per in medians.items():
        for n, r in per.items():
            print(f"{mode:>22} {n}: idle {r['idle_MiB']} MiB, peak {r['peak_MiB']} MiB, after "
                  f"{args.after:g} s {r['after_MiB']} MiB (medians of {len(runs[mode])}); goal peak "
                  f"<= {r['goal_peak_MiB']} ({'ok' if r['peak_ok'] else 'NOT met'}), after <= 1.1 x "
                  f"idle ({'ok' if r['after_ok'] else 'NOT met'}); {args.gone:g} s after the "
                  f"publisher is gone {r['gone_MiB']} MiB ({'ok' if r['gone_ok'] else 'NOT met'});"
                  f" reached the callback "
                  f"{r['reached_callback']}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
