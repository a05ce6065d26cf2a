#!/usr/bin/env python
"""Reader limit: what the Fast DDS reader sample limit costs a subscriber of a data topic.

    .venv/bin/python -m bench.bench_reader_limit --profile mce_irl_ros/ros/fastdds_profile_bounded.xml \\
        --small 800 --sleep 0.01 --duration 25          # a burst of small Transitions, slow reader
    .venv/bin/python -m bench.bench_reader_limit --profile <profile> --small 0 --big 100 \\
        --floats 60000 --duration 30                    # a burst of fragmented 480 KB Transitions
    ... --no-limit                                      # the same, the profile without the limit

The bounded profile (``mce_irl_ros/ros/fastdds_profile_bounded.xml``, the default;
``MCE_IRL_ROS_FASTDDS_PROFILE=unbounded`` selects the one without the limit) gives the
readers of the contract's data topics (``mce_irl_ros.ros.dds.LIMITED_TOPICS``, ``/transition`` among them) a
``resourceLimitsQos`` of ``READER_MAX_SAMPLES`` (8) samples held at once, whatever the ROS depth: a
sample that arrives while 8 wait is neither stored nor acknowledged, and the reliable writer sends
it again later. This bench measures what that does to a burst.

Two (or three) processes on ROS domain ``--domain``, discovery limited to localhost:

* the subscriber (a child process): a raw (serialized, never deserialized for big ones)
  ``Transition`` subscription on ``transition``, RELIABLE, ``--history`` / ``--depth``, that
  sleeps ``--sleep`` s per message; Fast DDS reads ``--profile`` (with
  ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``), or, with ``--no-limit``, a copy of it written to a temp
  directory with the ``<topic>`` blocks of its data readers removed (Fast DDS's defaults: the ROS
  depth alone bounds the history). Without ``--profile``: rmw_fastrtps defaults. It counts the
  messages that arrive (small / big, > 100 kB serialized), the time from the first to the last
  one (span), and samples its resident set size (VmRSS) every 0.02 s: idle, peak, after;
* the publisher (this process): KEEP_LAST 1000 RELIABLE, the package profile
  (``configure_dds``; rmw defaults with ``--pubdefault``). Once matched (+ 1 s) it publishes
  ``--small`` small Transitions at once, then ``--big`` Transitions whose state and next_state
  hold ``--floats`` float64 values together, each followed by 10 small ones;
* with ``--legit R``: a third process publishing small Transitions at R msg/s for ``--legit_s``
  s on the same topic (a well-behaved writer next to the burst; its arrivals are counted apart).

The subscriber runs ``--duration`` s in all; then the result is printed, a JSON line and a table.
Nothing is asserted and nothing is written (a benchmark; docs/reliability.md "Bounded memory under
floods" cites its figures).
"""
from __future__ import annotations

import argparse
import array
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: serialized size above which a received message counts as big
BIG_BYTES = 100_000
#: episode ids from here on are the --legit writer's
LEGIT_EPISODE = 10 ** 6
#: small Transitions published after the big ones
TAIL_SMALL = 10
#: the Fast DDS variables a child's environment is cleared of before the profile is set
DDS_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
            "RMW_FASTRTPS_USE_QOS_FROM_XML")
TOPIC = "transition"


def rss_mib() -> float:
    """This process's VmRSS in MiB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def without_reader_limits(text: str) -> tuple[str, int]:
    """``text`` (a Fast DDS profile) with the ``<topic>`` blocks (resourceLimitsQos) of its
    ``<data_reader>`` profiles removed, and how many were removed (also bench_flood's
    ``xml:max_samples=0`` mode)."""
    removed = 0

    def strip(reader: re.Match) -> str:
        nonlocal removed
        out, n = re.subn(r"\s*<topic>.*?</topic>", "", reader.group(0), flags=re.S)
        removed += n
        return out

    text = re.sub(r"<data_reader\b.*?</data_reader>", strip, text, flags=re.S)
    return text, removed


def _qos(history: str, depth: int):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    kind = HistoryPolicy.KEEP_ALL if history == "keep_all" else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=kind, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _small(episode: int, stamp_ns: int):
    from mce_irl_ros.ros import conversions as conv
    return conv.transition_msg(episode, 0, [0.1] * 4, 1, [0.2] * 4, reward=0.0,
                               stamp_ns=stamp_ns)


def run_sub(args) -> int:
    """The subscriber role: count what arrives for ``--duration`` s, print ``RESULT <json>``."""
    import rclpy
    from mce_irl_interfaces.msg import Transition
    from rclpy.serialization import deserialize_message

    from mce_irl_ros.ros.qos import bound_malloc

    bound_malloc()
    rclpy.init()
    node = rclpy.create_node("reader_limit_sub")
    st: dict = {"small": 0, "big": 0, "peak": 0.0, "idle": rss_mib(),
                "t_first": None, "t_last": None}

    def on_message(data: bytes) -> None:
        now = time.monotonic()
        if st["t_first"] is None:
            st["t_first"] = now
        st["t_last"] = now
        if len(data) > BIG_BYTES:
            st["big"] += 1
        else:
            st["small"] += 1
            episode = deserialize_message(data, Transition).episode_id
            if episode >= LEGIT_EPISODE:
                st["legit"] = st.get("legit", 0) + 1
                st["legit_last_t"] = now
                if episode == LEGIT_EPISODE:
                    st["legit_first_t"] = now
        del data
        if args.sleep:
            time.sleep(args.sleep)

    node.create_subscription(Transition, TOPIC, on_message, _qos(args.history, args.depth),
                             raw=True)
    stop = threading.Event()

    def sample_rss() -> None:
        while not stop.is_set():
            st["peak"] = max(st["peak"], rss_mib())
            time.sleep(0.02)

    threading.Thread(target=sample_rss, daemon=True).start()
    t_end = time.monotonic() + args.duration
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    stop.set()
    st["after"] = rss_mib()
    if "legit_first_t" in st:
        st["legit_span"] = st.pop("legit_last_t") - st.pop("legit_first_t")
    print("RESULT " + json.dumps(st), flush=True)
    return 0


def run_legit(args) -> int:
    """The --legit role: small Transitions at ``--legit`` msg/s for ``--legit_s`` s."""
    import rclpy
    from mce_irl_interfaces.msg import Transition

    from mce_irl_ros.ros.dds import configure_dds

    configure_dds()
    rclpy.init()
    node = rclpy.create_node("reader_limit_legit")
    pub = node.create_publisher(Transition, TOPIC, _qos("keep_last", 1000))
    while pub.get_subscription_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(2.0)
    k, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < args.legit_s:
        pub.publish(_small(LEGIT_EPISODE + k, 1 + k))
        k += 1
        time.sleep(max(0.0, t0 + k / args.legit - time.monotonic()))
    time.sleep(args.duration)   # let the reader take what is still on the way
    return 0


def _child(role: str, *opts: str) -> list[str]:
    return [sys.executable, "-m", "bench.bench_reader_limit", "--role", role, *opts]


def sub_env(profile: str) -> dict[str, str]:
    """The subscriber's environment: this one without Fast DDS variables, then ``profile``."""
    env = {k: v for k, v in os.environ.items() if k not in DDS_VARS}
    if profile:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
        env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    return env


def publish_burst(args, node, pub) -> tuple[float, float]:
    """Publish the burst once the subscriber matched (+ 1 s); returns the seconds publishing
    the small ones took and the seconds for all."""
    import rclpy

    t0 = time.monotonic()
    while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 30:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)
    t1 = time.monotonic()
    for k in range(args.small):
        pub.publish(_small(k, 1 + k))
    t_small = time.monotonic() - t1
    if args.big:
        big = _small(100, 10)
        big.state = big.next_state = array.array("d", bytes(8 * (args.floats // 2)))
        for k in range(args.big):
            big.step = k
            pub.publish(big)
        for k in range(TAIL_SMALL):
            pub.publish(_small(5000 + k, LEGIT_EPISODE + k))
    return t_small, time.monotonic() - t1


def run_pub(args) -> dict:
    """The publisher role (the default): start the subscriber (and the --legit writer), publish,
    collect the subscriber's result. Returns the result dict."""
    profile = str(Path(args.profile).resolve()) if args.profile else ""
    removed = None
    with tempfile.TemporaryDirectory(prefix="mce_irl_reader_limit_") as work:
        if args.no_limit:
            text, removed = without_reader_limits(Path(profile).read_text(encoding="utf-8"))
            profile = str(Path(work) / "profile_no_limit.xml")
            Path(profile).write_text(text, encoding="utf-8")
        sub = subprocess.Popen(
            _child("sub", "--history", args.history, "--depth", str(args.depth),
                   "--sleep", str(args.sleep), "--duration", str(args.duration),
                   "--domain", str(args.domain)),
            env=sub_env(profile), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        legit = None
        if args.legit:
            legit = subprocess.Popen(
                _child("legit", "--legit", str(args.legit), "--legit_s", str(args.legit_s),
                       "--duration", "5", "--domain", str(args.domain)),
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        import rclpy
        from mce_irl_interfaces.msg import Transition

        from mce_irl_ros.ros.dds import configure_dds

        if not args.pubdefault:
            configure_dds()
        rclpy.init()
        try:
            node = rclpy.create_node("reader_limit_pub")
            pub = node.create_publisher(Transition, TOPIC, _qos("keep_last", 1000))
            t_small, t_pub = publish_burst(args, node, pub)
            # the writer stays until the subscriber is done: it sends again what was refused
            out, _ = sub.communicate(timeout=args.duration + 60)
        finally:
            rclpy.try_shutdown()
            for p in (sub, legit):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait()
    lines = out.splitlines()
    res = [line for line in lines if line.startswith("RESULT ")]
    r = json.loads(res[-1][len("RESULT "):]) if res else {"error": out[-3000:]}
    if r.get("t_first") is not None:
        r["span"] = r["t_last"] - r["t_first"]
    r.pop("t_first", None)
    r.pop("t_last", None)
    r.update(publish_s=t_pub, small_publish_s=t_small, profile=args.profile or None,
             no_limit=bool(args.no_limit), topic_blocks_removed=removed,
             sent_small=args.small + (TAIL_SMALL if args.big else 0), sent_big=args.big,
             message_bytes_big=8 * (args.floats // 2) * 2 if args.big else None,
             loadavg=os.getloadavg()[0],
             warnings=[line for line in lines if not line.startswith("RESULT")][:5])
    return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}


def print_table(r: dict) -> None:
    """The result in words (the JSON line before it has every field)."""
    if "error" in r:
        print(f"no result from the subscriber:\n{r['error']}")
        return
    prof = r["profile"] or "none (rmw_fastrtps defaults)"
    if r["no_limit"]:
        prof += f" without its reader limits ({r['topic_blocks_removed']} <topic> blocks removed)"
    span = "-" if r.get("span") is None else f"{r['span']:.2f} s"
    rows = [("subscriber profile", prof),
            ("published", f"{r['sent_small']} small, {r['sent_big']} big"
                          + (f" of {r['message_bytes_big'] / 1e3:.0f} kB" if r["sent_big"] else "")
                          + f" in {r['publish_s']:.2f} s"),
            ("arrived", f"{r['small'] - r.get('legit', 0)} / {r['sent_small']} small, "
                        f"{r['big']} / {r['sent_big']} big"),
            ("span first-last", span),
            ("subscriber RSS", f"idle {r['idle']:.1f} MiB, peak {r['peak']:.1f} MiB, "
                               f"after {r['after']:.1f} MiB"),
            ("load average (1 min)", f"{r['loadavg']:.2f}")]
    if "legit" in r:   # counted in "small" in the JSON line, apart here
        rows.append(("legit writer", f"{r['legit']} arrived, span "
                                     f"{r.get('legit_span', float('nan')):.2f} s"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    for w in r["warnings"]:
        print(f"  subscriber said: {w}")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(__doc__.splitlines()[1:]))
    ap.add_argument("--role", default="pub", choices=("pub", "sub", "legit"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--profile", default="",
                    help="Fast DDS profile of the subscriber (default: none, rmw defaults)")
    ap.add_argument("--no-limit", action="store_true",
                    help="give the subscriber a copy of --profile without the <topic> blocks "
                         "(resourceLimitsQos) of its data readers, written to a temp directory")
    ap.add_argument("--small", type=int, default=2000,
                    help="small Transitions (~150 B) published at once (default 2000)")
    ap.add_argument("--big", type=int, default=0,
                    help="big Transitions published after the small ones (default 0)")
    ap.add_argument("--floats", type=int, default=10 ** 6,
                    help="float64 values in a big Transition's state + next_state (default 10^6)")
    ap.add_argument("--sleep", type=float, default=0.0,
                    help="seconds the subscriber sleeps per message (default 0)")
    ap.add_argument("--duration", type=float, default=20.0,
                    help="seconds the subscriber runs in all (default 20)")
    ap.add_argument("--history", default="keep_last", choices=("keep_last", "keep_all"),
                    help="the subscription's ROS history (default keep_last)")
    ap.add_argument("--depth", type=int, default=1000,
                    help="the subscription's ROS depth (default 1000)")
    ap.add_argument("--pubdefault", action="store_true",
                    help="publisher on rmw_fastrtps defaults instead of the package profile")
    ap.add_argument("--domain", type=int, default=117, help="ROS_DOMAIN_ID (default 117)")
    ap.add_argument("--legit", type=float, default=0.0,
                    help="rate (msg/s) of a well-behaved writer in a third process (0: none)")
    ap.add_argument("--legit_s", type=float, default=20.0,
                    help="seconds the --legit writer publishes (default 20)")
    args = ap.parse_args(argv)
    if args.no_limit and not args.profile:
        ap.error("--no-limit needs --profile (the profile to remove the limits from)")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if args.role == "sub":
        return run_sub(args)
    if args.role == "legit":
        return run_legit(args)
    r = run_pub(args)
    print("RESULT " + json.dumps(r), flush=True)
    print_table(r)
    return 0 if "error" not in r else 1


if __name__ == "__main__":
    raise SystemExit(main())
