#!/usr/bin/env python
"""Start-up cost of `ros2 launch mce_irl_ros pipeline.launch.py` (issue #31 item 7).

    .venv/bin/python -m bench.bench_launch [--quick] [--repeats N] [--episodes N]
    .venv/bin/python -m bench.bench_launch --nodes [--base DIR ...] [--repeats N]

For each run, from the moment the command is started: the time until each node is discoverable
(its name in this process's ROS graph), until the first RewardEstimate on learned_reward, until
the RewardModel on reward_model and until the command exited. Two ways of starting the same
four nodes with the same parameters are compared:
  launch  `ros2 launch mce_irl_ros pipeline.launch.py` (exits by itself once the model is out);
  direct  the four console scripts as separate processes (launch's node_overrides written into
          one params file), the demonstrator and recorder stopped with SIGINT after the learner.
The difference is the cost of the launch stack. It also times `import` of each node module (a
fresh interpreter), which is most of the time a node needs to become discoverable. Default task,
default configs (--quick: 2 episodes and tests/launch/fast_params.yaml). Prints a table; asserts
nothing about time. Needs the venv's ros2 (make venv) and a free ROS_DOMAIN_ID.

--nodes: each node's console entry started alone (python -c, the package from this tree; with
--base DIR [DIR ...] also from each DIR, e.g. an older commit's `git archive` -- interleaved, so
the trees are compared side by side under the same load): seconds from the start until its name is discoverable
("name"), until the node's own topic endpoint is ("ready"), and its import of torch / mujoco /
scipy (from the node's own log line); then SIGINT, and the exit code.
"""
from __future__ import annotations

import argparse
import importlib.util
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent
LAUNCH = ROOT / "launch" / "pipeline.launch.py"
FAST = ROOT / "tests" / "launch" / "fast_params.yaml"
EVENTS = ("simulator", "demonstrator", "recorder", "learner", "first RewardEstimate",
          "RewardModel", "exit")


def _launch_module():
    spec = importlib.util.spec_from_file_location("pipeline_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", str(VENV))
    env.setdefault("ROS_LOG_DIR", str(ROOT / "log" / "ros"))
    return env


def _direct(mod, a: dict, fast: bool, work: Path) -> list[list[str]]:
    extra = yaml.safe_load(FAST.read_text()) if fast else {}
    cmds = []
    for name, overrides in mod.node_overrides(a).items():
        params = dict(extra.get(name, {}).get("ros__parameters", {}), **overrides)
        pfile = work / f"{name}.params.yaml"
        pfile.write_text(yaml.safe_dump({name: {"ros__parameters": params}}))
        cmds.append([str(VENV / "lib" / "mce_irl_ros" / name), "--ros-args", "-r",
                     f"__node:={name}", "--params-file", str(ROOT / "config" / f"{name}.yaml"),
                     "--params-file", str(pfile)])
    return cmds


def run_once(observer, mode: str, episodes: int, fast: bool, timeout_s: float) -> dict:
    import rclpy
    from mce_irl_interfaces.msg import RewardEstimate, RewardModel

    from mce_irl_ros.ros.qos import qos_for_topic
    mod = _launch_module()
    work = Path(tempfile.mkdtemp(prefix=f"bench_launch_{mode}_"))
    bag = work / "bag"
    seen: dict[str, float] = {}
    t0 = time.monotonic()

    def mark(key):
        seen.setdefault(key, time.monotonic() - t0)

    subs = [observer.create_subscription(RewardEstimate, "learned_reward",
                                         lambda m: mark("first RewardEstimate"),
                                         qos_for_topic("learned_reward")),
            observer.create_subscription(RewardModel, "reward_model",
                                         lambda m: mark("RewardModel"),
                                         qos_for_topic("reward_model"))]
    log = open(work / "out.log", "w")
    if mode == "launch":
        args = [f"episodes:={episodes}", f"output:={bag}"]
        if fast:
            args.append(f"params_file:={FAST}")
        t0 = time.monotonic()
        procs = {"launch": subprocess.Popen([str(VENV / "bin" / "ros2"), "launch", "mce_irl_ros",
                                             "pipeline.launch.py", *args], stdout=log,
                                            stderr=subprocess.STDOUT, env=_env(), cwd=work)}
    else:
        values = {name: default for name, default, _t in mod.ARGUMENTS}
        values.update(episodes=str(episodes), output=str(bag))
        cmds = _direct(mod, mod.check_arguments(values), fast, work)
        t0 = time.monotonic()
        procs = {c[3].split(":=")[1]: subprocess.Popen(c, stdout=log, stderr=subprocess.STDOUT,
                                                        env=_env(), cwd=work) for c in cmds}
    deadline = t0 + timeout_s
    try:
        while time.monotonic() < deadline:
            rclpy.spin_once(observer, timeout_sec=0.02)
            for name in set(observer.get_node_names()) & set(mod.NODES):
                mark(name)
            if mode == "launch" and procs["launch"].poll() is not None:
                break
            if mode == "direct" and procs["learner"].poll() is not None:
                for name in ("simulator", "recorder", "demonstrator"):
                    if name == "simulator":
                        procs[name].wait(timeout=30)
                    elif procs[name].poll() is None:
                        procs[name].send_signal(signal.SIGINT)
                for p in procs.values():
                    p.wait(timeout=30)
                break
        mark("exit")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        log.close()
        for s in subs:
            observer.destroy_subscription(s)
    rcs = {n: p.returncode for n, p in procs.items()}
    return {"mode": mode, "rc": rcs, "t": seen, "ok": all(rc == 0 for rc in rcs.values())
            and "RewardModel" in seen and seen.get("exit", math.inf) < timeout_s,
            "log": str(work / "out.log")}


def import_times(repeats: int) -> dict[str, float]:
    out = {}
    for name in ("simulator", "demonstrator", "recorder", "learner"):
        ts = []
        for _ in range(repeats):
            t = time.monotonic()
            subprocess.run([sys.executable, "-c", f"import mce_irl_ros.nodes.{name}"], check=True,
                           cwd=tempfile.gettempdir())   # the package of PYTHONPATH / the venv
            ts.append(time.monotonic() - t)
        out[name] = statistics.median(ts)
    t = time.monotonic()
    subprocess.run([sys.executable, "-c", "import rclpy"], check=True)
    out["(rclpy alone)"] = time.monotonic() - t
    return out


#: node -> (arguments, ROS arguments, a topic of its own, 'pub' / 'sub'): that topic's
#: endpoint marks "ready"
NODE_CASES = {
    "simulator": ([], [], "observation", "pub"),
    "demonstrator": ([], ["-p", "samples_per_pair:=4"], "action", "pub"),
    "recorder": ([], ["-p", "output:={work}/rec"], "transition", "sub"),
    "learner": ([], ["-p", "live:=true", "-p", "output:={work}/model.safetensors"],
                "learned_reward", "pub"),
    "executor": ([], ["-p", "samples_per_pair:=4"], "observation", "sub"),
    "replay": (["{work}/bag", "--wait-for-subscribers", "1"], [], "/bench_chatter", "pub"),
    "foxglove_bridge": ([], ["-p", "port:=0"], "visualization/reward_grid", "sub"),
}
#: shared objects that show a heavy module was imported (read from /proc/<pid>/maps)
_LIBS = {"torch": "libtorch", "mujoco": "libmujoco", "scipy": "/scipy/", "sb3": "/stable_baselines3/"}


def _loaded(pid: int) -> str:
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return "?"
    return " ".join(m for m, lib in _LIBS.items() if lib in maps)


#: prints when the process's first rclpy Node exists (wall clock, CPU s): the moment the node can
#: be discovered, without the observer's discovery delay (rclpy.node is imported first, which
#: moves that import earlier but does not change the total)
_CREATED = """import os, sys, time
import rclpy.node as _n
_init = _n.Node.__init__
def _created(self, *a, **k):
    _init(self, *a, **k)
    if not getattr(_n, "_bench_seen", False):
        _n._bench_seen = True
        c = os.times()
        sys.stderr.write(f"bench_node_created {time.time():.6f} {c.user + c.system:.3f}\\n")
        sys.stderr.flush()
_n.Node.__init__ = _created
"""


def _entry_code(tree: Path, name: str) -> str:
    """python -c code that starts node ``name`` as its console script does (the tree's entry)."""
    if (tree / "mce_irl_ros" / "nodes" / "_entry.py").exists():
        call = f"from mce_irl_ros.nodes._entry import {name} as main"
    else:
        call = f"from mce_irl_ros.nodes.{name} import main"
    return f"{_CREATED}{call}\nsys.argv[0] = {name!r}\nsys.exit(main())"


def _replay_bag(path: Path) -> None:
    from std_msgs.msg import String

    from mce_irl_ros.io.bag import BagWriter

    with BagWriter(path) as w:
        w.add_topic("/bench_chatter", String)
        for k in range(3):
            w.write("/bench_chatter", String(data=f"{k}"), 1_700_000_000_000_000_000 + k)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (/proc/<pid>/stat)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_once(observer, tree: Path, name: str, work: Path, timeout_s: float) -> dict:
    cli, ros, topic, kind = NODE_CASES[name]
    cmd = [sys.executable, "-c", _entry_code(tree, name), *(a.format(work=work) for a in cli),
           "--ros-args", "-r", f"__node:={name}", *(a.format(work=work) for a in ros)]
    env = dict(_env(), PYTHONPATH=str(tree))
    fq = "/" + topic.lstrip("/")
    count = observer.count_publishers if kind == "pub" else observer.count_subscribers
    gone = time.monotonic() + 15.0   # the previous run's node must have left the graph
    while time.monotonic() < gone and (name in observer.get_node_names() or count(fq) > 0):
        rclpy_spin(observer)
    seen: dict[str, float] = {}
    cpu: dict[str, float] = {}   # the node's CPU seconds at each event: less load-dependent
    err = open(work / f"{name}.log", "w+")
    t0, wall0 = time.monotonic(), time.time()
    proc = subprocess.Popen(cmd, stdout=err, stderr=subprocess.STDOUT, env=env, cwd=work)
    try:
        while time.monotonic() - t0 < timeout_s and len(seen) < 2 and proc.poll() is None:
            rclpy_spin(observer)
            if "name" not in seen and name in observer.get_node_names():
                seen["name"] = time.monotonic() - t0
                cpu["name"] = _cpu_s(proc.pid)
            if "ready" not in seen and count(fq) > 0:
                seen["ready"] = time.monotonic() - t0
                cpu["ready"] = _cpu_s(proc.pid)
        mods = _loaded(proc.pid)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            rc = proc.wait()
    err.seek(0)
    text = err.read()
    err.close()
    for ln in text.splitlines():
        if ln.startswith("bench_node_created "):
            _tag, wall, c = ln.split()
            seen["created"], cpu["created"] = float(wall) - wall0, float(c)
            break
    return {"t": seen, "cpu": cpu, "rc": rc, "modules": mods, "traceback": "Traceback" in text}


def rclpy_spin(observer) -> None:
    import rclpy

    rclpy.spin_once(observer, timeout_sec=0.01)


def main_nodes(observer, trees: dict[str, Path], repeats: int, timeout_s: float) -> int:
    work = Path(tempfile.mkdtemp(prefix="bench_launch_nodes_"))
    _replay_bag(work / "bag")
    res: dict[tuple[str, str], list[dict]] = {}
    for k in range(repeats):
        order = list(trees.items())
        order = order[k % len(order):] + order[:k % len(order)]   # no tree always first
        for name in NODE_CASES:
            for label, tree in order:   # interleaved: the trees see the same load
                for stale in ("rec", "model.safetensors"):
                    p = work / stale
                    if p.is_dir():
                        import shutil
                        shutil.rmtree(p)
                    elif p.exists():
                        p.unlink()
                r = node_once(observer, tree, name, work, timeout_s)
                res.setdefault((name, label), []).append(r)
                print(f"  {name} [{label}]: " + ", ".join(
                    f"{k} {v:.2f}s (cpu {r['cpu'].get(k, math.nan):.2f}s)"
                    for k, v in r["t"].items())
                      + f", rc {r['rc']}, imported: {r['modules'] or '-'}", flush=True)
    labels = list(trees)
    print(f"\nseconds from the start of the node's process (median of {repeats}); "
          f"load now {os.getloadavg()[0]:.1f}")
    print("wall s (CPU s of the node's process by then, less dependent on the load); created: "
          "its rclpy Node exists (reported by the process); name / ready: seen by this observer")
    evs = ("created", "name", "ready")
    head = " | ".join(f"{lab} {ev}" for lab in labels for ev in evs)
    print(f"| node | {head} | imported by then (last) |")
    print("|---|" + "---|" * (len(evs) * len(labels) + 1))
    bad = 0

    def med(rs, key, ev):
        xs = [r[key][ev] for r in rs if ev in r[key]]
        return statistics.median(xs) if xs else math.nan

    for name in NODE_CASES:
        cells = []
        for lab in labels:
            rs = res[(name, lab)]
            for ev in evs:
                cells.append(f"{med(rs, 't', ev):.2f} ({med(rs, 'cpu', ev):.2f})")
            bad += sum(1 for r in rs if r["rc"] not in (0,) or r["traceback"])
        mods = "; ".join(f"{lab}: {res[(name, lab)][-1]['modules'] or '-'}" for lab in labels)
        print(f"| {name} | " + " | ".join(cells) + f" | {mods} |")
    if bad:
        print(f"{bad} node runs exited non-zero or printed a traceback (logs in {work})",
              file=sys.stderr)
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 episodes, fast params, 1 repeat")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--nodes", action="store_true",
                    help="each node started alone: time to its name / its topic discoverable")
    ap.add_argument("--base", type=Path, nargs="+", default=[],
                    help="with --nodes: also start the nodes from these trees (side by side, "
                    "interleaved; labelled by the directory's name)")
    args = ap.parse_args(argv)
    if args.nodes:
        import rclpy
        rclpy.init()
        observer = rclpy.create_node("bench_launch_observer")
        trees = {**{b.resolve().name: b.resolve() for b in args.base}, "this": ROOT}
        print(f"bench_launch --nodes: {args.repeats or 3} repeat(s), trees {trees}, "
              f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}", flush=True)
        try:
            return main_nodes(observer, trees, args.repeats or 3, min(args.timeout, 120.0))
        finally:
            observer.destroy_node()
            rclpy.shutdown()
    repeats = args.repeats or (1 if args.quick else 3)
    episodes = args.episodes or (2 if args.quick else 5)
    if not (VENV / "bin" / "ros2").exists():
        print("bench_launch: skipped (no ros2 in the venv: make venv)")
        return 0
    import rclpy
    rclpy.init()
    observer = rclpy.create_node("bench_launch_observer")
    print(f"bench_launch: {episodes} episodes, {'fast params' if args.quick else 'default configs'}"
          f", {repeats} repeat(s), ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}", flush=True)
    results = {"launch": [], "direct": []}
    try:
        for _ in range(repeats):
            for mode in ("launch", "direct"):
                r = run_once(observer, mode, episodes, args.quick, args.timeout)
                results[mode].append(r)
                print(f"  {mode}: ok={r['ok']} rc={r['rc']} "
                      + ", ".join(f"{k} {v:.2f}s" for k, v in r["t"].items()), flush=True)
    finally:
        observer.destroy_node()
        rclpy.shutdown()
    imports = import_times(repeats)
    print("\nseconds from the start command (median of the runs; launch - direct = launch stack)")
    print("| event | launch | direct | launch - direct |")
    print("|---|---|---|---|")
    for ev in EVENTS:
        med = {}
        for mode in results:
            ts = [r["t"][ev] for r in results[mode] if ev in r["t"]]
            med[mode] = statistics.median(ts) if ts else math.nan
        label = f"{ev} discoverable" if ev in imports else ev
        print(f"| {label} | {med['launch']:.2f} | {med['direct']:.2f} | "
              f"{med['launch'] - med['direct']:+.2f} |")
    print("\nimport of the node module in a fresh interpreter (median, s)")
    print("| module | import s |")
    print("|---|---|")
    for name, t in imports.items():
        print(f"| {name} | {t:.2f} |")
    bad = [r for rs in results.values() for r in rs if not r["ok"]]
    for r in bad:
        print(f"run not ok: {r['mode']} rc={r['rc']} log {r['log']}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
