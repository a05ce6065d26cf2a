#!/usr/bin/env python
"""Reading a foreign bag through a source spec (issue #32): messages per second read and
paired by :func:`mce_irl_ros.io.sources.read_source` against rosbags' plain deserialisation
loop over the same bag (goal: at most 1.5x its time), and the reader's peak memory for a bag
and one ``--mem-factor`` (10) times longer (goal: at most 1.2x apart), for both ways of
reading: ``source_report`` (the streaming consumer: every episode read, paired, counted in
the report and dropped -- what bag_check does) and ``read_source`` (every transition kept as
float64 columns: its output grows with the bag, so its peak is printed next to the output's
own size).

    .venv/bin/python -m bench.bench_sources --repeats 3          # 1M messages; memory 1M vs 10M
    .venv/bin/python -m bench.bench_sources --quick              # 100k; memory 100k vs 1M
    .venv/bin/python -m bench.bench_sources --messages 300000 --mem-base 100000 --repeats 3

The bag (rosbag2, MCAP storage) is written with rosbags' own writer: ``sensor_msgs/JointState``
(joints x, y: position, velocity) at 100 Hz on /joint_states and ``geometry_msgs/Twist`` at
20 Hz on /cmd_vel, episodes of ``--episode-s`` seconds separated by 1 s pauses (no markers),
the layout of config/sources/point_mass_joint_state.yaml, which is the spec read. Messages are
serialised by rosbags once per type and the values then written into copies of those bytes
(checked by deserialising some back), so making a 10M-message bag takes a minute, not an hour.

Each measurement runs in a fresh child process, so its time and peak RSS (VmHWM) are its own:
``rosbags`` = ``AnyReader`` over the bag, ``reader.deserialize(raw, msgtype)`` of every
message (nothing kept); ``read_source`` = the spec reader, bag to TransitionColumns;
``source_report`` = the same reading, report only. The timed runs are interleaved (rosbags,
read_source, source_report, rosbags, ...) so load changes hit all alike; times are medians of
``--repeats``, wall clock and CPU (process) time, and the ratio is the median of the per-round
ratios. The load average (os.getloadavg) before and after is recorded. Results go to
bench/results/sources.json (sources_quick.json with --quick); nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SPEC = REPO / "config" / "sources" / "point_mass_joint_state.yaml"
JS, TWIST = "sensor_msgs/msg/JointState", "geometry_msgs/msg/Twist"
JS_HZ, TW_HZ, GAP_S = 100, 20, 1.0
S = 1_000_000_000
_MARK = (1.0e300, 2.0e300, 3.0e300, 4.0e300)   # sentinel values located in the template bytes


def _vm_hwm_kib() -> int:
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith("VmHWM:"):
                return int(ln.split()[1])
    return 0


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _offsets(data: bytes, values) -> list[int]:
    out = [data.find(struct.pack("<d", v)) for v in values]
    if min(out) < 0:
        raise RuntimeError("template value not found in the serialised message")
    return out


def _templates(ts):
    T = ts.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0x1234567,
                                                                           nanosec=0x7654321),
                                   frame_id="")
    import numpy as np
    js = T[JS](header=hdr, name=["x", "y"], position=np.array(_MARK[:2]),
               velocity=np.array(_MARK[2:]), effort=np.zeros(0))
    js_bytes = bytes(ts.serialize_cdr(js, JS))
    sec_at = js_bytes.find(struct.pack("<i", 0x1234567))
    vec = T["geometry_msgs/msg/Vector3"]
    tw = T[TWIST](linear=vec(x=_MARK[0], y=_MARK[1], z=0.0), angular=vec(x=0.0, y=0.0, z=0.0))
    tw_bytes = bytes(ts.serialize_cdr(tw, TWIST))
    return (js_bytes, sec_at, _offsets(js_bytes, _MARK)), (tw_bytes, _offsets(tw_bytes, _MARK[:2]))


def write_bench_bag(path: Path, n_messages: int, episode_s: float = 4.0) -> dict:
    """A rosbag2 MCAP bag of about ``n_messages`` messages (see the module docstring)."""
    import math

    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    (js_b, sec_at, js_off), (tw_b, tw_off) = _templates(ts)
    per_ep = int(episode_s * JS_HZ) + int(episode_s * TW_HZ)
    n_ep = max(1, math.ceil(n_messages / per_ep))
    pack_d, pack_t = struct.Struct("<d").pack_into, struct.Struct("<iI").pack_into
    written = 0
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/joint_states", JS, typestore=ts)
        ct = w.add_connection("/cmd_vel", TWIST, typestore=ts)
        t0 = S
        for e in range(n_ep):
            vx, vy = math.cos(e), math.sin(e)
            n_js, n_tw = int(episode_s * JS_HZ), int(episode_s * TW_HZ)
            i_tw = 0
            for i in range(n_js):
                t = t0 + i * (S // JS_HZ)
                while i_tw < n_tw and t0 + i_tw * (S // TW_HZ) <= t:
                    b = bytearray(tw_b)
                    pack_d(b, tw_off[0], vx * 0.5)
                    pack_d(b, tw_off[1], vy * 0.5)
                    w.write(ct, t0 + i_tw * (S // TW_HZ), bytes(b))
                    i_tw += 1
                    written += 1
                s = i / JS_HZ
                b = bytearray(js_b)
                pack_t(b, sec_at, t // S, t % S)
                for off, v in zip(js_off, (vx * s * 0.1, vy * s * 0.1, vx * 0.1, vy * 0.1),
                                  strict=True):
                    pack_d(b, off, v)
                w.write(cj, t, bytes(b))
                written += 1
            t0 += int((episode_s + GAP_S) * S)
    return {"messages": written, "episodes": n_ep, "bytes": _du(path)}


def _git(*cmd: str) -> str:
    try:
        return subprocess.run(["git", *cmd], cwd=REPO, capture_output=True, text=True,
                              timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _du(path: Path) -> int:
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


# ----------------------------------------------------------------------------- child processes
def child_rosbags(path: str) -> dict:
    from rosbags.highlevel import AnyReader

    t, c = time.perf_counter(), time.process_time()
    n = 0
    with AnyReader([Path(path)], default_typestore=_typestore()) as reader:
        for conn, _, raw in reader.messages(connections=reader.connections):
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return {"seconds": time.perf_counter() - t, "cpu_seconds": time.process_time() - c,
            "messages": n}


def child_read_source(path: str) -> dict:
    import numpy as np

    from mce_irl_ros.io.sources import read_source

    t, c = time.perf_counter(), time.process_time()
    res = read_source(SPEC, path)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    cols = res.columns
    arrays = [cols.state, cols.action, cols.next_state, cols.episode_id, cols.step, cols.reward,
              cols.done, cols.truncated, cols.stamp_ns, cols.log_time_ns, cols.bag, cols.topic]
    names = {id(x): x for x in cols.topic}          # the str objects the topic column holds
    return {"seconds": dt, "cpu_seconds": dc, "transitions": len(cols),
            "episodes": int(np.unique(cols.episode_id).shape[0]),
            # the columns' own bytes, and the str objects of the topic column
            "output_mib": (sum(a.nbytes for a in arrays)
                           + sum(sys.getsizeof(x) for x in names.values())) / 2**20,
            "topic_objects": len(names),
            # messages as the reader's reports count them (per spec entry: a topic read for two
            # entries counts twice)
            "report_messages": int(sum(getattr(b, "messages", 0) for b in cols.reports))}


def child_source_report(path: str) -> dict:
    from mce_irl_ros.io.sources import source_report

    t, c = time.perf_counter(), time.process_time()
    rep = source_report(SPEC, path)
    return {"seconds": time.perf_counter() - t, "cpu_seconds": time.process_time() - c,
            "transitions": rep.n_transitions, "episodes": rep.n_episodes,
            "peak_buffered_samples": max(b.peak_buffered for b in rep.bags)}


CHILDREN = {"rosbags": child_rosbags, "read_source": child_read_source,
            "source_report": child_source_report}


def _run_child(kind: str, path: Path) -> dict:
    out = subprocess.run([sys.executable, "-m", "bench.bench_sources", "--child", kind, str(path)],
                         cwd=REPO, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{kind} child failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _median(xs: list[float]) -> float:
    import statistics
    return float(statistics.median(xs))


def _summary(runs: list[dict]) -> dict:
    out = dict(runs[0])
    for key in ("seconds", "cpu_seconds"):
        out[f"{key}_all"] = [r[key] for r in runs]
        out[key] = _median(out[f"{key}_all"])
    out["peak_rss_mib"] = max(r["peak_rss_kib"] for r in runs) / 1024
    out.pop("peak_rss_kib", None)
    return out


def _check_bag(path: Path) -> None:
    """Deserialise the first messages back: the patched bytes hold what was meant."""
    from rosbags.highlevel import AnyReader

    with AnyReader([path], default_typestore=_typestore()) as reader:
        for k, (conn, t, raw) in enumerate(reader.messages(connections=reader.connections)):
            m = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == JS:
                ok = (m.header.stamp.sec * S + m.header.stamp.nanosec == t
                      and list(m.name) == ["x", "y"] and len(m.position) == 2)
            else:
                ok = m.linear.z == 0.0 and abs(m.linear.x) <= 0.5
            if not ok:
                raise RuntimeError(f"bench bag message {k} on {conn.topic} is not as written")
            if k > 500:
                return


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=1_000_000, help="messages of the timed bag")
    ap.add_argument("--mem-base", type=int, default=None,
                    help="messages of the 1x memory bag (default: --messages)")
    ap.add_argument("--mem-factor", type=int, default=10)
    ap.add_argument("--episode-s", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="100k messages, memory 100k vs 1M")
    ap.add_argument("--memory-only", action="store_true", help="skip the timed comparison")
    ap.add_argument("--no-baseline-memory", action="store_true",
                    help="memory bags: the reader only (not the rosbags loop too)")
    ap.add_argument("--workdir", default=None,
                    help="where the bags go, kept and reused by later runs (default: a temp "
                         "dir, removed)")
    ap.add_argument("--out", default=None, help="results JSON")
    ap.add_argument("--child", nargs=2, metavar=("KIND", "BAG"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, bag = args.child
        res = CHILDREN[kind](bag)
        res["peak_rss_kib"] = _vm_hwm_kib()
        print(json.dumps(res))
        return 0
    if args.quick:
        args.messages = 100_000
    base = args.mem_base or args.messages
    from mce_irl_ros.io.files import atomic_write_text, json_dumps

    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_sources_"))
    work.mkdir(parents=True, exist_ok=True)
    results: dict = {"config": {"messages": args.messages, "mem_base": base,
                                "mem_factor": args.mem_factor, "episode_s": args.episode_s,
                                "repeats": args.repeats, "spec": str(SPEC.relative_to(REPO)),
                                # the reader measured: its last commit, and whether the tree
                                # had uncommitted changes there
                                "sources_commit": _git("log", "-1", "--format=%h %ci", "--",
                                                       "mce_irl_ros/io/sources"),
                                "sources_dirty": bool(_git("status", "--porcelain", "--",
                                                           "mce_irl_ros/io/sources")),
                                "head": _git("log", "-1", "--format=%h"),
                                "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())},
                     "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                 "platform": platform.platform()}}
    bags: dict[int, Path] = {}

    def bag_of(n: int) -> Path:
        if n not in bags:
            p, meta = work / f"bag_{n}", work / f"bag_{n}.json"
            if args.workdir and meta.exists() and p.exists():     # written by an earlier run
                info = json.loads(meta.read_text())
            else:
                if p.exists():
                    shutil.rmtree(p)
                t = time.perf_counter()
                info = write_bench_bag(p, n, args.episode_s)
                _check_bag(p)
                info["write_seconds"] = time.perf_counter() - t
                meta.write_text(json.dumps(info))
            results.setdefault("bags", {})[str(n)] = info
            print(f"bag {p.name}: {info['messages']} messages, {info['episodes']} episodes, "
                  f"{info['bytes'] / 2**20:.1f} MiB, written in {info['write_seconds']:.1f} s",
                  flush=True)
            bags[n] = p
        return bags[n]

    results["load_average_before"] = list(os.getloadavg())
    try:
        if not args.memory_only:
            _speed(args, bag_of, results)
        mem = {}
        for n_msgs in (base, base * args.mem_factor):
            p = bag_of(n_msgs)
            kinds = ["source_report", "read_source"] + ([] if args.no_baseline_memory
                                                        else ["rosbags"])
            row = {}
            for kind in kinds:
                r = _run_child(kind, p)
                r["peak_rss_mib"] = r.pop("peak_rss_kib") / 1024
                row[kind] = r
            mem[str(results["bags"][str(n_msgs)]["messages"])] = row
            rs = row["read_source"]
            print(f"memory, {results['bags'][str(n_msgs)]['messages']} messages: "
                  f"source_report peak {row['source_report']['peak_rss_mib']:.0f} MiB, "
                  f"read_source peak {rs['peak_rss_mib']:.0f} MiB (output "
                  f"{rs['output_mib']:.1f} MiB, {rs['transitions']} transitions), rosbags "
                  f"loop peak " + (f"{row['rosbags']['peak_rss_mib']:.0f} MiB"
                                   if "rosbags" in row else "-"), flush=True)
        lo, hi = (mem[k] for k in list(mem)[:2])
        ratios = {k: hi[k]["peak_rss_mib"] / lo[k]["peak_rss_mib"] for k in lo}
        results["memory"] = {"runs": mem, "goal_ratio": 1.2, "ratios": ratios,
                             "read_source_overhead_mib": {
                                 k: v["read_source"]["peak_rss_mib"]
                                 - v["read_source"]["output_mib"] for k, v in mem.items()}}
        print(f"peak memory {args.mem_factor}x / 1x: "
              + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()) + " (goal <= 1.2)",
              flush=True)
    finally:
        if not args.workdir:
            shutil.rmtree(work, ignore_errors=True)
    results["load_average_after"] = list(os.getloadavg())
    out = Path(args.out or REPO / "bench" / "results"
               / ("sources_quick.json" if args.quick else "sources.json"))
    atomic_write_text(out, json_dumps(results, indent=2))
    print(f"load average before {results['load_average_before']}, after "
          f"{results['load_average_after']}")
    print(f"results: {out}")
    return 0


def _speed(args, bag_of, results: dict) -> None:
    """The timed comparison on the --messages bag, runs interleaved round by round."""
    timed = bag_of(args.messages)
    kinds = ("rosbags", "read_source", "source_report")
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    for _ in range(args.repeats):
        for k in kinds:
            runs[k].append(_run_child(k, timed))
    n = results["bags"][str(args.messages)]["messages"]
    speed: dict = {k: _summary(v) for k, v in runs.items()}
    for k in kinds[1:]:
        for key in ("seconds", "cpu_seconds"):
            per_round = [a[key] / b[key] for a, b in zip(runs[k], runs["rosbags"])]
            speed[k][f"ratio_{key}_all"] = per_round
            speed[k][f"ratio_{key}"] = _median(per_round)
    for k in kinds:
        speed[k]["msgs_per_s"] = n / speed[k]["seconds"]
        speed[k]["msgs_per_s_cpu"] = n / speed[k]["cpu_seconds"]
    speed["goal_ratio"] = 1.5
    speed["load_average_after"] = list(os.getloadavg())
    results["speed"] = speed
    rb = speed["rosbags"]
    print(f"rosbags deserialise: {rb['seconds']:.2f} s wall, {rb['cpu_seconds']:.2f} s CPU "
          f"({rb['msgs_per_s']:,.0f} msg/s)", flush=True)
    for k in kinds[1:]:
        r = speed[k]
        print(f"{k}: {r['seconds']:.2f} s wall, {r['cpu_seconds']:.2f} s CPU "
              f"({r['msgs_per_s']:,.0f} msg/s, {r['transitions']} transitions): ratio "
              f"{r['ratio_seconds']:.2f} wall, {r['ratio_cpu_seconds']:.2f} CPU (goal <= 1.5)",
              flush=True)


if __name__ == "__main__":
    sys.exit(main())
