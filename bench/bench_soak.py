#!/usr/bin/env python
"""Soak: the lockstep recording pipeline at full rate for minutes, with bounded memory?

    .venv/bin/python -m bench.bench_soak                  # 10 minutes
    .venv/bin/python -m bench.bench_soak --minutes 0.5    # a quick check (= --quick)

simulator (lockstep, episodes forever, wait_for_recorder) + demonstrator (expert) + recorder
as real processes on an isolated ROS domain, unpaced. Every ``--interval`` seconds the
resident set size (VmRSS) of each node process is sampled. Reported per node: RSS after the
warm-up (the first 20 % of the run, at least one sample), at the end, the growth in MiB and
the slope of a least-squares line through the post-warm-up samples (MiB per minute); plus the
lockstep rate and whether the bag holds every transition the simulator published. Nothing is
asserted (a benchmark); the figures go to bench/results/soak.json (soak_quick.json for runs
under a minute). Every process started here is stopped (SIGINT, then SIGKILL) at the end.
"""
from __future__ import annotations

import argparse
import os
import platform
import random
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from mce_irl_ros.cli.launcher import kill_process_groups, node_executable, ros_args, ros_env
from mce_irl_ros.io.files import atomic_write_text, json_dumps

REPO = Path(__file__).resolve().parents[1]



def rss_mib(pid: int) -> float:
    """VmRSS of a process in MiB (nan if it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _slope(ts, ys) -> float:
    n = len(ts)
    if n < 2:
        return float("nan")
    mt, my = sum(ts) / n, sum(ys) / n
    den = sum((t - mt) ** 2 for t in ts)
    return sum((t - mt) * (y - my) for t, y in zip(ts, ys)) / den if den else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="same as --minutes 0.5")
    ap.add_argument("--interval", type=float, default=None,
                    help="seconds between RSS samples (default: duration / 60, 1..10 s)")
    ap.add_argument("--episode-length", type=int, default=50)
    ap.add_argument("--policy", choices=("expert", "random"), default="expert")
    ap.add_argument("--max-file-mb", type=float, default=0.0,
                    help="recorder max_file_bytes in MiB (0 = one file)")
    ap.add_argument("--keep", action="store_true", help="keep the bag and the logs")
    args, _unknown = ap.parse_known_args(argv)   # run_all.py passes its arguments to all
    minutes = 0.5 if args.quick else args.minutes
    duration = minutes * 60.0
    interval = args.interval or min(max(duration / 60.0, 1.0), 10.0)

    work = Path(tempfile.mkdtemp(prefix="mce_irl_soak_"))
    env = ros_env(random.randint(150, 230), str(work / "log"))
    out = work / "bag"
    nodes = {
        "recorder": {"output": str(out), "max_file_bytes": int(args.max_file_mb * 2 ** 20)},
        "demonstrator": {"policy": args.policy, "episode_length": args.episode_length,
                         "samples_per_pair": 8, "seed": 1},
        "simulator": {"num_episodes": 0, "episode_length": args.episode_length, "seed": 2,
                      "wait_for_recorder": True},
    }
    procs = {}
    logs = {}
    try:
        for name, params in nodes.items():
            logs[name] = open(work / f"{name}.log", "w")
            procs[name] = subprocess.Popen(node_executable(name) + (ros_args(params) or ["--ros-args"]), env=env,
                                           stdout=logs[name], stderr=subprocess.STDOUT,
                                           start_new_session=True)
        # the run starts when the simulator has matched its consumers
        t_wait = time.monotonic() + 120
        while "starting" not in (work / "simulator.log").read_text():
            if time.monotonic() > t_wait or any(p.poll() is not None for p in procs.values()):
                raise RuntimeError("the pipeline did not start:\n" + "".join(
                    (work / f"{n}.log").read_text()[-2000:] for n in procs))
            time.sleep(0.1)
        print(f"soak: {minutes:g} min, RSS every {interval:g} s, H={args.episode_length}, "
              f"policy {args.policy}, bag {out}", flush=True)
        t0 = time.monotonic()
        samples = []   # (t, {node: rss})
        while True:
            t = time.monotonic() - t0
            samples.append((t, {n: rss_mib(p.pid) for n, p in procs.items()}))
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise RuntimeError(f"{dead} exited during the soak")
            if t >= duration:
                break
            time.sleep(min(interval, max(duration - t, 0.05)))
        # stop: simulator first (its summary has the published counts), then the recorder
        for name in ("simulator", "recorder", "demonstrator"):
            procs[name].send_signal(signal.SIGINT)
            try:
                procs[name].wait(30)
            except subprocess.TimeoutExpired:
                pass
    finally:
        kill_process_groups(procs.values())
        for fh in logs.values():
            fh.close()

    from mce_irl_ros.io import bag
    from mce_irl_ros.ros.runtime import parse_summary

    summ = {n: parse_summary((work / f"{n}.log").read_text(), n) or {} for n in procs}
    sim, rec = summ["simulator"], summ["recorder"]
    bi = bag.info(out, count_episodes=False)
    recorded = {t.name: t.message_count for t in bi.topics}.get("/transition", 0)
    warm = max(1, int(0.2 * len(samples)))
    result = {"minutes": minutes, "interval_s": interval, "episode_length": args.episode_length,
              "policy": args.policy, "recorder_max_file_mb": args.max_file_mb,
              "machine": {"cores": os.cpu_count(),
                                                 "node": platform.node()},
              "steps": sim.get("steps"), "steps_per_s": sim.get("steps_per_s"),
              "episodes": sim.get("episodes_ended"),
              "transitions_published": sim.get("transitions_published"),
              "transitions_in_bag": recorded, "bag_complete": bi.complete,
              "bag_mib": round(sum(f.size_bytes for f in bi.files) / 2 ** 20, 1),
              "recorder_dropped": rec.get("dropped_total"), "rss": {}}
    print(f"\n{'node':<14}{'RSS start':>11}{'after warm-up':>15}{'end':>9}{'growth':>9}"
          f"{'slope':>14}")
    for n in procs:
        ts = [t / 60.0 for t, _ in samples[warm - 1:]]
        ys = [r[n] for _, r in samples[warm - 1:]]
        first, w, last = samples[0][1][n], samples[warm - 1][1][n], samples[-1][1][n]
        slope = _slope(ts, ys)
        result["rss"][n] = {"start_mib": round(first, 1), "after_warmup_mib": round(w, 1),
                            "end_mib": round(last, 1), "growth_mib": round(last - w, 1),
                            "slope_mib_per_min": round(slope, 2),
                            "samples": [round(r[n], 1) for _, r in samples]}
        print(f"{n:<14}{first:>9.1f} M{w:>13.1f} M{last:>7.1f} M{last - w:>+7.1f} M"
              f"{slope:>+9.2f} M/min")
    print(f"\nlockstep {sim.get('steps')} steps ({sim.get('steps_per_s')} steps/s), "
          f"{sim.get('episodes_ended')} episodes; bag {result['bag_mib']} MiB, "
          f"{recorded}/{sim.get('transitions_published')} transitions recorded "
          f"({'complete' if bi.complete else 'INCOMPLETE'})")
    outdir = REPO / "bench" / "results"
    outdir.mkdir(parents=True, exist_ok=True)
    name = "soak_quick.json" if minutes < 1 else "soak.json"
    atomic_write_text(outdir / name, json_dumps(result, indent=2) + "\n")
    print(f"wrote bench/results/{name}")
    if args.keep:
        print(f"kept {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
