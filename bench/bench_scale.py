#!/usr/bin/env python
"""Scale-out on one host: N namespaced simulator + demonstrator pairs feeding ONE recorder
(and then one learner on the bag it wrote).

    .venv/bin/python -m bench.bench_scale             # N = 1, 2, 4; about 2 minutes
    .venv/bin/python -m bench.bench_scale --quick     # fewer episodes, one repeat
    .venv/bin/python -m bench.bench_scale -n 1 2 4 8 --episodes 10 --no-learn

For each N, in one run: the pairs run in node namespaces ``/sim1`` .. ``/simN``
(``--ros-args -r __ns:=/simK``, the contract's relative names resolve under it); one
recorder records every data topic of every namespace with absolute names
(``topics:=['/sim1/transition', ...]``, ``stop_after_episodes = N * episodes``); every
simulator waits for the recorder (``wait_for_recorder``). Reported per N:

* aggregate transitions/s recorded = all transitions / (last - first transition log time in
  the bag, over all namespaces): what the one recorder actually absorbed;
* the simulators' own lockstep steps/s (mean per simulator, and the sum);
* loss per namespace: transitions published (simulator summary) - recorded (recorder
  summary), likewise observations and actions; the recorder's drops apart from duplicates
  (a re-sent observation after the simulator's action_timeout_s, and the demonstrator's
  repeated answer, are dropped as duplicates by the recorder: counted, not loss);
* CPU seconds used by all node processes / wall seconds of the run (cores busy; this machine
  has ``os.cpu_count()``: once N pairs need more, the aggregate rate stops growing);
* the learner (``bags:=[bag]``, every Transition topic of the bag) learning from all
  N * episodes episodes: episodes used and learn seconds.

Results also go to bench/results/scale.json (scale_quick.json with --quick).
"""
from __future__ import annotations

import argparse
import os
import platform
import random
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mce_irl_ros.cli.launcher import kill_process_groups, node_executable, ros_args, ros_env
from mce_irl_ros.io.files import atomic_write_text, json_dumps

REPO = Path(__file__).resolve().parents[1]


DATA_TOPICS = ("joint_states", "observation", "action", "transition", "episode_event",
               "evaluation/true_reward")


def _summary(text: str, node: str) -> dict:
    from mce_irl_ros.ros.runtime import parse_summary

    return parse_summary(text, node) or {}


class _Procs:
    def __init__(self, env: dict, logdir: str):
        self.env, self.logdir = env, logdir
        self.procs: dict = {}
        self.logs: dict = {}

    def start(self, key: str, node: str, ns: str, params: dict) -> subprocess.Popen:
        cmd = node_executable(node) + ["--ros-args"] + (["-r", f"__ns:={ns}"] if ns else []) + \
            ros_args(params)[1:]
        fh = open(os.path.join(self.logdir, f"{key}_{time.monotonic_ns()}.log"), "w+")
        self.logs[key] = fh
        self.procs[key] = subprocess.Popen(cmd, env=self.env, stdout=fh,
                                           stderr=subprocess.STDOUT, start_new_session=True)
        return self.procs[key]

    def text(self, key: str) -> str:
        fh = self.logs[key]
        fh.flush()
        fh.seek(0)
        return fh.read()

    def close(self) -> None:
        kill_process_groups(self.procs.values(), wait_s=None)

    def close_logs(self) -> None:
        for fh in self.logs.values():
            fh.close()


_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_of(pids) -> float:
    """utime + stime (s) of the running processes ``pids`` (from /proc)."""
    total = 0.0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
            total += (int(f[11]) + int(f[12])) / _TICK
        except (OSError, IndexError, ValueError):
            pass
    return total


def _cpu_between(samples: list, t0: float, t1: float) -> float:
    """CPU seconds used between wall times t0 and t1, from (time, cumulative cpu) samples
    (per-process counters vanish when a process exits: samples are taken while all run)."""
    before = [c for t, c in samples if t <= t0]
    after = [c for t, c in samples if t >= t1]
    c0 = before[-1] if before else samples[0][1]
    c1 = after[0] if after else samples[-1][1]
    return max(c1 - c0, 0.0)


def run_n(n: int, episodes: int, logdir: str, *, learn: bool, executor: str,
          timeout_s: float, keep_logs: str = "") -> dict:
    from mce_irl_ros.io.bag import BagReader

    env = ros_env(random.randint(150, 230), logdir)
    bag = tempfile.mkdtemp(prefix=f"scale_{n}_", dir=logdir)
    shutil.rmtree(bag)
    nss = [f"/sim{k}" for k in range(1, n + 1)]
    ex = {"executor": executor}
    ps = _Procs(env, logdir)
    samples: list = []
    res: dict = {"n": n, "episodes_per_sim": episodes}
    try:
        ps.start("recorder", "recorder", "", dict(
            ex, output=bag, stop_after_episodes=n * episodes,
            topics=[f"{ns}/{t}" for ns in nss for t in DATA_TOPICS]))
        for k, ns in enumerate(nss, 1):
            ps.start(f"demonstrator{k}", "demonstrator", ns, dict(ex, samples_per_pair=8,
                                                                  seed=k))
        for k, ns in enumerate(nss, 1):
            ps.start(f"simulator{k}", "simulator", ns, dict(
                ex, num_episodes=episodes, seed=1000 * k, wait_for_recorder=True))
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        pids = [p.pid for p in ps.procs.values()]
        sims = [ps.procs[f"simulator{k}"] for k in range(1, n + 1)]
        procs = list(ps.procs.values())
        while any(p.poll() is None for p in sims):
            if all(p.poll() is None for p in procs):  # sample CPU while every node runs
                samples.append((time.time(), _cpu_of(pids)))
            if time.monotonic() > deadline:
                raise subprocess.TimeoutExpired("simulators", timeout_s)
            time.sleep(0.05)
        ps.procs["recorder"].wait(60)
        res["wall_s"] = time.monotonic() - t0  # from the simulators' start to the bag's close
        for k in range(1, n + 1):
            ps.procs[f"demonstrator{k}"].send_signal(signal.SIGINT)
        slow = []
        for k in range(1, n + 1):
            try:
                ps.procs[f"demonstrator{k}"].wait(max(15 - (time.monotonic() - t0 - res["wall_s"]),
                                                      1))
            except subprocess.TimeoutExpired:
                slow.append(f"demonstrator{k}")  # killed below; its counts are not needed
        if slow:
            res["slow_exit"] = slow
    except subprocess.TimeoutExpired as exc:
        res["error"] = f"timeout: {exc}"
    finally:
        ps.close()
    rec = _summary(ps.text("recorder"), "recorder")
    sims = [_summary(ps.text(f"simulator{k}"), "simulator") for k in range(1, n + 1)]
    tails = {k: ps.text(k)[-400:] for k in ps.logs}
    if keep_logs:
        d = Path(keep_logs) / f"n{n}_{time.strftime('%H%M%S')}_{os.getpid()}"
        d.mkdir(parents=True, exist_ok=True)
        for k in ps.logs:
            (d / f"{k}.log").write_text(ps.text(k))
        res["logs"] = str(d)
    ps.close_logs()
    res["per_namespace"] = {}
    for ns, sim in zip(nss, sims):
        r = rec.get("recorded", {})
        pub = sim.get("transitions_published")
        res["per_namespace"][ns] = {
            "sim_summary": sim, "recorded_topics": {t: c for t, c in r.items()
                                                    if t.startswith(ns + "/")},
            "published": pub, "recorded": r.get(f"{ns}/transition"),
            "lost": None if pub is None or r.get(f"{ns}/transition") is None
            else pub - r[f"{ns}/transition"],
            "observations_lost": (sim.get("observations_published", 0)
                                  - r.get(f"{ns}/observation", 0)) if sim else None,
            "actions_lost": (sim.get("actions_used", 0) - r.get(f"{ns}/action", 0))
            if sim else None,
            "steps_per_s": sim.get("steps_per_s"),
        }
    # the recorder drops re-sent samples as duplicates (a simulator re-publishes an observation
    # after action_timeout_s, the demonstrator answers it again): not loss, counted apart
    drops = rec.get("dropped") or {}
    res["recorder_dropped"] = rec.get("dropped_total")
    res["recorder_duplicates"] = sum(d.get("duplicate", 0) for d in drops.values())
    res["recorder_dropped_other"] = (rec.get("dropped_total") or 0) - res["recorder_duplicates"]
    res["recorded_total"] = rec.get("recorded_total")
    if not rec or not all(sims):
        bad = [k for k, s in zip(["recorder"] + nss, [rec] + sims) if not s]
        res["error"] = res.get("error", "") + f" no summary from {bad}: " + \
            " | ".join(f"{k}: {t}" for k, t in tails.items())
        return res
    rates = [s["steps_per_s"] for s in sims]
    res["sim_steps_per_s_mean"] = statistics.mean(rates)
    res["sim_steps_per_s_sum"] = sum(rates)
    # what the recorder absorbed: transitions over the bag's transition time window
    first, last, count = None, None, 0
    with BagReader(bag) as reader:
        for m in reader.raw_messages([f"{ns}/transition" for ns in nss]):
            first = m.log_time_ns if first is None else first
            last = m.log_time_ns
            count += 1
    res["bag_transitions"] = count
    res["recorded_per_s"] = count / ((last - first) * 1e-9) if count > 1 else 0.0
    res["lossless"] = all(v["lost"] == 0 and v["observations_lost"] == 0
                          and v["actions_lost"] == 0 for v in res["per_namespace"].values()) \
        and res["recorder_dropped_other"] == 0
    # CPU of all node processes inside the recorded window (steady state, start-up excluded);
    # the window ends when the first simulator exits (its counters vanish then)
    if count > 1 and len(samples) > 2:
        w0, w1 = first * 1e-9, min(last * 1e-9, samples[-1][0])
        if w1 - w0 > 0.2:
            res["cores_busy"] = _cpu_between(samples, w0, w1) / (w1 - w0)
    if learn:
        res["learn"] = _learn(bag, env, logdir, n * episodes)
    if keep_logs and res.get("logs"):
        shutil.copytree(bag, Path(res["logs"]) / "bag")
    shutil.rmtree(bag, ignore_errors=True)
    return res


def _learn(bag: str, env: dict, logdir: str, want_episodes: int) -> dict:
    ps = _Procs(env, logdir)
    t0 = time.monotonic()
    try:
        p = ps.start("learner", "learner", "", {"bags": [bag], "exit_after_learning": True,
                                                "samples_per_pair": 8, "executor": "single",
                                                "output": os.path.join(logdir, "m.safetensors")})
        rc = p.wait(300)
    except subprocess.TimeoutExpired:
        rc = None
    finally:
        ps.close()
    text = ps.text("learner")
    ps.close_logs()
    s = _summary(text, "learner")
    m = re.search(r"(\d+) episodes of (\d+) steps from (\d+) transitions", text)
    out = {"rc": rc, "wall_s": time.monotonic() - t0,
           "learn_s": (s.get("learn_seconds") or [None])[0],
           "episodes_used": int(m.group(1)) if m else None,
           "transitions_read": int(m.group(3)) if m else None}
    out["all_episodes"] = out["episodes_used"] == want_episodes
    if rc != 0:
        out["error"] = text[-600:]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, nargs="+", default=[1, 2, 4], help="pair counts")
    ap.add_argument("--episodes", type=int, default=None,
                    help="episodes (50 steps) per simulator (default 20, quick 6)")
    ap.add_argument("--repeats", type=int, default=None, help="runs per N (default 2, quick 1)")
    ap.add_argument("--executor", default="events", choices=("events", "single"))
    ap.add_argument("--no-learn", action="store_true", help="skip the learner on the bag")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--keep-logs", default="", metavar="DIR",
                    help="keep every node log (and the bag) of each run under DIR")
    args = ap.parse_args(argv)
    episodes = args.episodes or (6 if args.quick else 20)
    repeats = args.repeats or (1 if args.quick else 2)
    logdir = tempfile.mkdtemp(prefix="bench_scale_")
    print(f"bench_scale: {platform.node()}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.2f}, N = {args.n}, {episodes} episodes x 50 steps per "
          f"simulator, {repeats} repeat(s) (median), executor {args.executor}", flush=True)
    results = {"machine": {"cores": os.cpu_count(), "node": platform.node()},
               "episodes_per_sim": episodes, "executor": args.executor, "runs": {}}
    try:
        for n in args.n:
            runs = []
            for r in range(repeats):
                res = run_n(n, episodes, logdir, learn=not args.no_learn and r == 0,
                            executor=args.executor, timeout_s=120 + 30 * n * episodes / 10,
                            keep_logs=args.keep_logs)
                runs.append(res)
                lost = {ns: (v["lost"], v["observations_lost"], v["actions_lost"])
                        for ns, v in res["per_namespace"].items()}
                print(f"  N={n} run {r + 1}: {res.get('recorded_per_s', 0):,.0f} transitions/s "
                      f"recorded, lost (transition, observation, action) per namespace {lost}, "
                      f"cores busy {res.get('cores_busy') or 0:.2f}"
                      + (f" ! {res['error']}" if "error" in res else ""), flush=True)
            results["runs"][str(n)] = runs
    finally:
        shutil.rmtree(logdir, ignore_errors=True)

    rows = []
    base = None
    for n in args.n:
        runs = results["runs"][str(n)]
        ok = [r for r in runs if "recorded_per_s" in r]
        med = statistics.median([r["recorded_per_s"] for r in ok]) if ok else float("nan")
        sim_mean = statistics.median([r["sim_steps_per_s_mean"] for r in ok]) if ok else 0
        busy_l = [r["cores_busy"] for r in ok if r.get("cores_busy")]
        busy = statistics.median(busy_l) if busy_l else float("nan")
        base = base or med
        lossless = bool(ok) and all(r["lossless"] for r in ok) and len(ok) == len(runs)
        lost = sum(v["lost"] or 0 for r in ok for v in r["per_namespace"].values())
        lost_o = sum(v["observations_lost"] or 0 for r in ok for v in r["per_namespace"].values())
        lost_a = sum(v["actions_lost"] or 0 for r in ok for v in r["per_namespace"].values())
        learn = next((r["learn"] for r in runs if "learn" in r), None)
        dups = sum(r.get("recorder_duplicates") or 0 for r in ok)
        results.setdefault("summary", {})[str(n)] = {
            "recorded_per_s": med, "sim_steps_per_s_mean": sim_mean, "cores_busy": busy,
            "lossless": lossless, "transitions_lost": lost, "observations_lost": lost_o,
            "actions_lost": lost_a, "duplicates_dropped": dups,
            "speedup_vs_first": med / base if base else None,
            "load_avg_1min_at_end": os.getloadavg()[0]}
        rows.append((n, f"{med:,.0f}", f"{med / base:.2f}x" if base else "", f"{sim_mean:,.0f}",
                     f"{busy:.2f}", "0 (lossless)" if lossless else
                     f"MISMATCH tr {lost} obs {lost_o} act {lost_a}", str(dups),
                     (f"{learn['episodes_used']} ep. in {learn['learn_s']:.1f} s"
                      if learn and learn.get("learn_s") is not None else
                      ("-" if learn is None else "failed"))))
    head = ("N", "transitions/s recorded", "vs N=first", "per-sim steps/s", "cores busy",
            "lost (all ns)", "dup. re-sends", "learner on the bag")
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    print()
    print("  ".join(f"{h:>{wi}}" for h, wi in zip(head, w)))
    print("-" * (sum(w) + 2 * len(w)))
    for row in rows:
        print("  ".join(f"{str(c):>{wi}}" for c, wi in zip(row, w)))
    outdir = REPO / "bench" / "results"
    outdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(outdir / ("scale_quick.json" if args.quick else "scale.json"),
                      json_dumps(results, lenient=True, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
