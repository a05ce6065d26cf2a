#!/usr/bin/env python
"""ROS-side throughput of the node shells, against the limits of this machine.

    .venv/bin/python -m bench.bench_ros            # about 1-2 minutes
    .venv/bin/python -m bench.bench_ros --quick    # fewer steps and repeats

Measures, in one run:
  1. raw ``mujoco.mj_step`` rate of the point-mass model, and ``task.step`` (one control
     step = 20 physics steps + the task's python) for reference;
  2. rclpy's raw two-process ping-pong (Observation -> Action -> ..., contract QoS, one
     round trip at a time): the limit any lockstep protocol can reach here; and the same with
     a busy wait as long as one ``task.step`` in the echo callback (the limit with physics);
  3. simulator lockstep steps/s with a demonstrator (real processes, the console scripts);
  4. simulator -> recorder: transitions/s recorded into a bag with simulator + demonstrator
     + recorder running, and whether recorded == published (lossless).
Each item runs with ``EventsExecutor`` and ``SingleThreadedExecutor`` (and the simulator's
``observation_first`` option with the EventsExecutor); the figure is the median of the repeats
(the machine is shared and noisy). Prints a table and the ratio lockstep / ping-pong (target
>= 20 %). Results also go to bench/results/ros.json.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mce_irl_ros.cli.launcher import node_executable, ros_env
from mce_irl_ros.io.files import atomic_write_text, json_dumps

REPO = Path(__file__).resolve().parents[1]



def _summary(text: str, node: str) -> dict:
    from mce_irl_ros.ros.runtime import parse_summary

    return parse_summary(text, node) or {}


# --------------------------------------------------------------------------- 1. physics


def bench_physics(seconds: float) -> dict:
    import mujoco

    from mce_irl_ros.tasks import default_task

    task = default_task(seed=0)
    m, d = task.model, task.data
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            mujoco.mj_step(m, d)
        n += 1000
    mj = n / (time.perf_counter() - t0)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        task.reset()
        for k in range(task.episode_length):
            task.step(k % task.n_actions)
        n += task.episode_length
    st = n / (time.perf_counter() - t0)
    return {"mj_step_per_s": mj, "task_step_per_s": st, "substeps": task.n_substeps}


# --------------------------------------------------------------------------- 2. ping-pong


def _pingpong_role(role: str, kind: str, n: int, out: str, busy_s: float = 0.0) -> None:
    """One side of the ping-pong (run as a subprocess)."""
    import rclpy
    from mce_irl_interfaces.msg import Action, Observation
    from rclpy.task import Future

    from mce_irl_ros.ros.qos import QOS_DATA
    from mce_irl_ros.ros.runtime import make_executor

    rclpy.init()
    node = rclpy.create_node(f"bench_{role}")
    ex = make_executor(kind, node.context)
    state = {"i": 0}
    done = Future()
    if role == "pong":
        pub = node.create_publisher(Action, "bench_pp_b", QOS_DATA)
        m = Action()

        def cb(msg):
            m.step = msg.step
            if busy_s:  # stand-in for the simulator's physics step
                t_end = time.perf_counter() + busy_s
                while time.perf_counter() < t_end:
                    pass
            pub.publish(m)
            state["i"] += 1
            if state["i"] >= n:
                done.set_result(True)
        sub = node.create_subscription(Observation, "bench_pp_a", cb, QOS_DATA)
    else:
        pub = node.create_publisher(Observation, "bench_pp_a", QOS_DATA)
        m = Observation()
        m.observation = [0.0, 0.0, 0.0, 0.0]
        lat = []

        def cb(msg):
            now = time.perf_counter()
            lat.append(now - state["sent"])
            state["i"] += 1
            if state["i"] >= n:
                state["t1"] = now
                done.set_result(True)
                return
            m.step = state["i"]
            state["sent"] = time.perf_counter()
            pub.publish(m)
        sub = node.create_subscription(Action, "bench_pp_b", cb, QOS_DATA)
    ex.add_node(node)
    deadline = time.monotonic() + 30
    while (pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) \
            and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
    if role == "ping":
        for _ in range(20):  # let the peer's side of the match settle
            ex.spin_once(timeout_sec=0.01)
        state["t0"] = state["sent"] = time.perf_counter()
        pub.publish(m)
    while not done.done() and time.monotonic() < deadline + 60:
        ex.spin_until_future_complete(done, timeout_sec=0.1)
    if role == "ping":
        lat.sort()
        res = {"round_trips_per_s": n / (state["t1"] - state["t0"]),
               "median_us": 1e6 * lat[len(lat) // 2], "p99_us": 1e6 * lat[int(len(lat) * 0.99)]}
        atomic_write_text(out, json_dumps(res))
    node.destroy_node()
    rclpy.try_shutdown()


def bench_pingpong(kind: str, n: int, logdir: str, busy_us: float = 0.0) -> dict:
    env = ros_env(random.randint(150, 230), logdir)
    out = os.path.join(logdir, f"pp_{kind}_{time.monotonic_ns()}.json")
    me = [sys.executable, str(Path(__file__).resolve())]
    pong = subprocess.Popen(me + ["--role", "pong", "--kind", kind, "-n", str(n), "--out", out,
                                  "--busy-us", str(busy_us)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        ping = subprocess.run(me + ["--role", "ping", "--kind", kind, "-n", str(n), "--out", out],
                              env=env, capture_output=True, text=True, timeout=120)
        if ping.returncode != 0 or not os.path.exists(out):
            return {"error": ping.stderr[-500:]}
        return json.loads(Path(out).read_text())
    finally:
        pong.kill()
        pong.wait()


# --------------------------------------------------------------------------- 3./4. nodes


def _run_nodes(kind: str, episodes: int, logdir: str, record: bool,
               obs_first: bool = False, sim_args: tuple = ()) -> dict:
    env = ros_env(random.randint(150, 230), logdir)
    ex = ["-p", f"executor:={kind}"]
    bagdir = tempfile.mkdtemp(prefix="bench_bag_", dir=logdir)
    shutil.rmtree(bagdir)
    procs = {}
    logs = {}
    try:
        def start(name, args):
            logs[name] = open(os.path.join(logdir, f"{name}_{kind}_{time.monotonic_ns()}.log"),
                              "w+")
            procs[name] = subprocess.Popen(node_executable(name) + ["--ros-args"] + args + ex, env=env,
                                           stdout=logs[name], stderr=subprocess.STDOUT)
        if record:
            start("recorder", ["-p", f"output:={bagdir}", "-p",
                               f"stop_after_episodes:={episodes}"])
        start("demonstrator", ["-p", "samples_per_pair:=8"])
        start("simulator", ["-p", f"num_episodes:={episodes}",
                            "-p", f"wait_for_recorder:={'true' if record else 'false'}",
                            "-p", f"observation_first:={'true' if obs_first else 'false'}",
                            *sim_args])
        procs["simulator"].wait(300)
        if record:
            procs["recorder"].wait(60)
        procs["demonstrator"].send_signal(2)
        procs["demonstrator"].wait(10)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    text = {k: (f.seek(0), f.read())[1] for k, f in logs.items()}
    for f in logs.values():
        f.close()
    sim = _summary(text["simulator"], "simulator")
    res = {"steps_per_s": sim.get("steps_per_s", 0.0),
           "published": sim.get("transitions_published")}
    if record:
        rec = _summary(text["recorder"], "recorder")
        res["recorded"] = (rec.get("recorded") or {}).get("/transition")
        res["lossless"] = res["recorded"] == res["published"]
        res["bag_messages"] = rec.get("recorded_total")
        shutil.rmtree(bagdir, ignore_errors=True)
    if not sim:
        res["error"] = text["simulator"][-800:]
    return res


def resend_ab(repeats: int, episodes: int, logdir: str) -> list:
    """simulator -> recorder (+ demonstrator), the simulator's resend buffer off
    (resend_buffer 0) and on (the default: every message serialised once, kept until the
    recorder acknowledges it), interleaved so both see the same load."""
    pairs = []
    for _ in range(repeats):
        off = _run_nodes("events", episodes, logdir, True, sim_args=("-p", "resend_buffer:=0"))
        on = _run_nodes("events", episodes, logdir, True)
        pairs.append({"off": off, "on": on})
    return pairs


def profile_ab(repeats: int, episodes: int, logdir: str,
               arms: tuple[str, str] = ("unbounded", "bounded")) -> list:
    """simulator -> recorder (+ demonstrator) with two Fast DDS profile choices, interleaved
    (the order alternates per pair): ``MCE_IRL_ROS_FASTDDS_PROFILE`` = each arm for every node,
    ``default`` = unset (each node's own default: the recorder unbounded, the others bounded).
    The first arm is "off", the second "on" in :func:`ab_rows`."""
    saved = {k: os.environ.get(k) for k in ("MCE_IRL_ROS_FASTDDS_PROFILE",
                                            "FASTRTPS_DEFAULT_PROFILES_FILE",
                                            "RMW_FASTRTPS_USE_QOS_FROM_XML")}
    pairs = []
    try:
        for k in saved:        # each node process chooses its profile itself (configure_dds)
            os.environ.pop(k, None)
        for i in range(repeats):
            pair = {}
            for mode in (arms[::-1] if i % 2 == 0 else arms):
                if mode == "default":
                    os.environ.pop("MCE_IRL_ROS_FASTDDS_PROFILE", None)
                else:
                    os.environ["MCE_IRL_ROS_FASTDDS_PROFILE"] = mode
                pair[mode] = _run_nodes("events", episodes, logdir, True)
            pairs.append({"off": pair[arms[0]], "on": pair[arms[1]]})
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return pairs


def ab_rows(pairs: list, what: str = "resend buffer A/B", off_name: str = "off",
                on_name: str = "on") -> str:
    off = [p["off"].get("steps_per_s") or float("nan") for p in pairs]
    on = [p["on"].get("steps_per_s") or float("nan") for p in pairs]
    ratios = [b / a for a, b in zip(off, on) if a and a == a and b == b]
    lossless = all(p[k].get("lossless") for p in pairs for k in ("off", "on"))
    lo, hi = median_interval(ratios)
    return (f"{what} (simulator -> recorder + demonstrator, {len(pairs)} interleaved "
            f"pairs): {off_name} {statistics.median(off):,.0f} steps/s, {on_name} "
            f"{statistics.median(on):,.0f} steps/s, {on_name}/{off_name} median of paired ratios "
            f"{statistics.median(ratios) if ratios else float('nan'):.3f} "
            f"(95 % bootstrap interval {lo:.3f}-{hi:.3f}; {sum(r < 1 for r in ratios)} of "
            f"{len(ratios)} below 1; per pair {[round(r, 3) for r in ratios]}); "
            + ("recorded == published in every run" if lossless else "LOSS in some run"))


def median_interval(values: list, level: float = 0.95, resamples: int = 4000,
                    seed: int = 0) -> tuple[float, float]:
    """A percentile-bootstrap interval of the median of ``values`` (nan, nan if fewer than 2):
    how far the median of this many noisy pairs can be trusted."""
    if len(values) < 2:
        return float("nan"), float("nan")
    rng = random.Random(seed)
    meds = sorted(statistics.median(rng.choices(values, k=len(values)))
                  for _ in range(resamples))
    cut = (1.0 - level) / 2.0
    return meds[int(cut * resamples)], meds[min(int((1.0 - cut) * resamples), resamples - 1)]


def _median(rows: list, key: str) -> float:
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
    return statistics.median(vals) if vals else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--kind", default="events", help=argparse.SUPPRESS)
    ap.add_argument("-n", type=int, default=3000, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--busy-us", type=float, default=0.0, help=argparse.SUPPRESS)
    ap.add_argument("--resend-only", action="store_true",
                    help="only the A/B of the simulator's resend buffer (off vs default)")
    ap.add_argument("--profile-only", action="store_true",
                    help="only the A/B of the Fast DDS profile (--profile-arms)")
    ap.add_argument("--profile-arms", default="unbounded,bounded", metavar="A,B",
                    help="the two MCE_IRL_ROS_FASTDDS_PROFILE values of --profile-only for "
                         "every node ('default': unset, each node's own); B/A is reported")
    args = ap.parse_args(argv)
    if args.role:
        _pingpong_role(args.role, args.kind, args.n, args.out, args.busy_us * 1e-6)
        return 0
    repeats = args.repeats or (2 if args.quick else 3)
    episodes = 20 if args.quick else 60
    n_pp = 2000 if args.quick else 5000
    logdir = tempfile.mkdtemp(prefix="bench_ros_")
    print(f"bench_ros: {platform.node()}, {os.cpu_count()} cores, python "
          f"{platform.python_version()}, {repeats} repeats (median), episodes of 50 steps")
    results: dict = {"machine": {"cores": os.cpu_count(), "node": platform.node()}}
    if args.resend_only:
        print(ab_rows(resend_ab(repeats, episodes, logdir)))
        shutil.rmtree(logdir, ignore_errors=True)
        return 0
    if args.profile_only:
        arms = tuple(args.profile_arms.split(","))
        if len(arms) != 2 or not all(a in ("default", "bounded", "unbounded") for a in arms):
            ap.error(f"--profile-arms: two of default, bounded, unbounded; got {args.profile_arms!r}")
        print(ab_rows(profile_ab(repeats, episodes, logdir, arms), "Fast DDS profile A/B", *arms))
        shutil.rmtree(logdir, ignore_errors=True)
        return 0
    phys = bench_physics(0.5 if args.quick else 1.5)
    results["physics"] = phys
    configs = (("events", False), ("events", True), ("single", False))
    for kind, obs_first in configs:
        key = kind + ("+obs_first" if obs_first else "")
        pp = ([bench_pingpong(kind, n_pp, logdir) for _ in range(repeats)] if not obs_first
              else results[kind]["pingpong"])
        ls = [_run_nodes(kind, episodes, logdir, False, obs_first) for _ in range(repeats)]
        rc = [_run_nodes(kind, episodes, logdir, True, obs_first) for _ in range(repeats)]
        results[key] = {"pingpong": pp, "lockstep": ls, "record": rc}
        if kind == "events" and not obs_first:
            busy = 1e6 / phys["task_step_per_s"]
            results["events_busy"] = [bench_pingpong(kind, n_pp // 2, logdir, busy)
                                      for _ in range(repeats)]
    results["resend_ab"] = resend_ab(repeats, episodes, logdir)
    shutil.rmtree(logdir, ignore_errors=True)

    rows = [("raw mj_step (point mass), 1 thread", f"{phys['mj_step_per_s']:,.0f} /s", ""),
            (f"task.step (= {phys['substeps']} mj_step + python)",
             f"{phys['task_step_per_s']:,.0f} /s", "upper bound for one simulator")]
    for key, label in (("events", "EventsExecutor"),
                       ("events+obs_first", "EventsExecutor, observation_first"),
                       ("single", "SingleThreadedExecutor")):
        r = results[key]
        pp = _median(r["pingpong"], "round_trips_per_s")
        med = _median(r["pingpong"], "median_us")
        ls = _median(r["lockstep"], "steps_per_s")
        rc = _median(r["record"], "steps_per_s")
        lossless = all(x.get("lossless") for x in r["record"])
        r["summary"] = {"pingpong_per_s": pp, "lockstep_per_s": ls, "record_per_s": rc,
                        "ratio_lockstep_pingpong": ls / pp if pp else None,
                        "lossless": lossless}
        if "obs_first" not in key:
            rows.append((f"[{label}] rclpy 2-process ping-pong", f"{pp:,.0f} /s",
                         f"median round trip {med:.0f} us: the limit"))
        if key == "events":
            bz = _median(results["events_busy"], "round_trips_per_s")
            rows.append((f"[{label}] ping-pong + a task.step-long busy wait", f"{bz:,.0f} /s",
                         f"the limit with the physics on the path ({100 * bz / pp:.0f} %)"
                         if pp else ""))
        rows += [(f"[{label}] simulator lockstep + demonstrator", f"{ls:,.0f} steps/s",
                  f"{100 * ls / pp:.0f} % of ping-pong (target >= 20 %)" if pp else ""),
                 (f"[{label}] simulator -> recorder (+ demonstrator)", f"{rc:,.0f} transitions/s",
                  ("recorded == published in every run" if lossless
                   else "LOSS: recorded != published")
                  + f" ({[x.get('recorded') for x in r['record']]})")]
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in rows)
    print()
    print(f"{'measurement':<{w0}}  {'rate':>{w1}}  note")
    print("-" * (w0 + w1 + 40))
    for a, b, c in rows:
        print(f"{a:<{w0}}  {b:>{w1}}  {c}")
    print()
    print(ab_rows(results["resend_ab"]))
    for key in ("events", "events+obs_first", "single"):
        errs = [x["error"] for k in ("pingpong", "lockstep", "record") for x in results[key][k]
                if "error" in x]
        for e in errs:
            print(f"! {key}: {e}")
    outdir = REPO / "bench" / "results"
    outdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(outdir / ("ros_quick.json" if args.quick else "ros.json"),
                      json_dumps(results, lenient=True, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
