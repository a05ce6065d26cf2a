"""replay: republishes a bag (mce_irl_ros.io.bag) with its original timing.

Publishers are created from the message types embedded in the bag (``pkg/msg/Type`` of each
topic, imported from the environment) with the contract QoS of the topic, and messages are
republished as the recorded serialised bytes (no deserialisation) at
``t0 + (log_time - first_log_time) / rate``. Start is held until the subscribers exist
(``wait_for_subscribers``, matched endpoint counts, never a fixed sleep).

Arguments may be given as ROS parameters or on the command line (the command line wins)::

    replay bags/run1 --rate 2 --loop --topics /transition /episode_event
    replay --ros-args -p bag:=bags/run1 -p rate:=2.0 -p topics:="[/transition]"
"""
from __future__ import annotations

import argparse
import time
from collections.abc import Iterator, Sequence
from typing import Any

from mce_irl_ros.ros.dds import wait_acked
from mce_irl_ros.ros.qos import import_message_type, qos_for_topic
from mce_irl_ros.ros.runtime import ConfigError, NodeBase, ros_cli_args, run

_TICK_S = 0.001


class Replay(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("replay", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.param
        self.bag_path = p("bag", "", "Bag directory (or .mcap file) to replay.")
        self.rate = p("rate", 1.0, "Playback speed factor (2 = twice as fast).", minimum=0.0,
                      exclusive_minimum=True)
        self.loop = p("loop", False, "Start over at the end (forever).")
        topics = p("topics", [], "Topics to replay (absolute names as recorded; [] = all).")
        self.wait_spec = p("wait_for_subscribers", 1, "Hold the start until subscribers exist. "
                           "An int N: until >= N subscriptions on the replayed topics are known "
                           "and every known one is matched to our publishers (0 = start at "
                           "once). A list of topics ('name' or 'name:N'): until each has >= N "
                           "(default 1) matched subscribers.", dynamic_typing=True)
        self.wait_timeout_s = p("wait_timeout_s", 0.0, "Start anyway after waiting this long for "
                                "subscribers (0 = wait forever).", minimum=0.0)
        self.exit_when_done = p("exit_when_done", True, "Exit after the last message (no loop).")
        self.ack_timeout_s = p("ack_timeout_s", 5.0, "After the last message, wait up to this "
                               "long until every subscriber has acknowledged everything "
                               "(0 = exit at once).", minimum=0.0)
        if not self.bag_path:
            raise ConfigError("no bag given: replay BAG or --ros-args -p bag:=BAG")

        from mce_irl_ros.io.bag import BagError, BagReader

        try:
            self.reader = BagReader(self.bag_path, skip_corrupt=True, warn=False)
        except BagError as exc:
            raise ConfigError(f"cannot open bag {self.bag_path!r}: {exc}") from None
        except OSError as exc:
            raise ConfigError(f"cannot open bag {self.bag_path!r}: {exc}") from None
        for note in getattr(self.reader, "notes", []):
            self.get_logger().warning(f"bag: {note}")
        available = {name: t for name, t in self.reader.topics.items() if t.message_count}
        want = ["/" + t.lstrip("/") for t in topics]
        unknown = [t for t in want if t not in self.reader.topics]
        if unknown:
            raise ConfigError(f"topics {unknown} are not in {self.bag_path} (it has "
                              f"{sorted(self.reader.topics)})")
        selected = [t for t in (want or sorted(available)) if t in available]
        self.publishers_by_topic: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        for name in selected:
            msgtype = available[name].type
            try:
                cls = import_message_type(msgtype)
            except ConfigError as exc:
                self.skipped[name] = str(exc)
                self.get_logger().warning(f"not replaying {name}: {exc}")
                continue
            self.publishers_by_topic[name] = self.create_publisher(cls, name, qos_for_topic(name))
        if not self.publishers_by_topic:
            raise ConfigError(f"nothing to replay from {self.bag_path}"
                              + (f" (skipped: {self.skipped})" if self.skipped else ""))
        self.topics = list(self.publishers_by_topic)
        self._wait_targets = self._parse_wait(self.wait_spec)
        self.published: dict[str, int] = {t: 0 for t in self.topics}
        self.loops_done = 0
        self.max_late_s = 0.0
        self._it: Iterator[Any] | None = None
        self._pending: Any | None = None
        self._bag_t0: int | None = None
        self._bag_last: int | None = None
        self._offset_ns = 0
        self._per_loop = 0
        self._wall_t0 = 0.0
        self._started = False
        self._done = False
        self._wait_since = time.monotonic()
        self._last_wait_log = time.monotonic()
        self._play_t0 = self._play_t1 = None
        self._timer = self.create_timer(_TICK_S, self._on_tick)
        n = sum(available[t].message_count for t in self.topics)
        self.get_logger().info(f"replaying {n} messages on {len(self.topics)} topics from "
                               f"{self.bag_path} at rate {self.rate:g}"
                               + (" (loop)" if self.loop else ""))

    # ------------------------------------------------------------------ start condition
    def _parse_wait(self, spec: Any) -> Any:
        if isinstance(spec, bool) or spec is None:
            raise ConfigError(f"parameter 'wait_for_subscribers' must be an int or a list of "
                              f"topics, got {spec!r}")
        if isinstance(spec, int):
            if spec < 0:
                raise ConfigError(f"parameter 'wait_for_subscribers' must be >= 0, got {spec}")
            return spec
        if isinstance(spec, str):
            spec = spec.replace(",", " ").split()
        targets: list[tuple[str, int]] = []
        for item in spec:
            name, _, n = str(item).partition(":")
            name = "/" + name.strip().lstrip("/")
            if name not in self.publishers_by_topic:
                raise ConfigError(f"parameter 'wait_for_subscribers': {name} is not replayed "
                                  f"(replayed: {self.topics})")
            try:
                targets.append((name, int(n) if n else 1))
            except ValueError:
                raise ConfigError(f"parameter 'wait_for_subscribers': bad count in "
                                  f"{item!r}") from None
        return targets

    def _ready(self) -> tuple[bool, str]:
        spec = self._wait_targets
        if isinstance(spec, int):
            if spec == 0:
                return True, ""
            known = {t: self.count_subscribers(t) for t in self.topics}
            matched = {t: self.publishers_by_topic[t].get_subscription_count()
                       for t in self.topics}
            total = sum(known.values())
            unmatched = [t for t in self.topics if matched[t] < known[t]]
            if total >= spec and not unmatched:
                return True, ""
            return False, (f"{total}/{spec} subscriptions known"
                           + (f", not yet matched on {unmatched}" if unmatched else ""))
        missing = [f"{t}: {self.publishers_by_topic[t].get_subscription_count()}/{n}"
                   for t, n in spec if self.publishers_by_topic[t].get_subscription_count() < n]
        return (not missing), ", ".join(missing)

    # ------------------------------------------------------------------ playback
    def _restart(self) -> None:
        self._it = self.reader.raw_messages(self.topics)
        self._pending = next(self._it, None)

    def _on_tick(self) -> None:
        if self._done:
            return
        now = time.monotonic()
        if not self._started:
            ok, why = self._ready()
            if not ok and self.wait_timeout_s and now - self._wait_since >= self.wait_timeout_s:
                self.get_logger().warning(f"starting without all subscribers ({why})")
                ok = True
            if not ok:
                if now - self._last_wait_log >= 3.0:
                    self.get_logger().info(f"waiting for subscribers: {why}")
                    self._last_wait_log = now
                return
            self._started = True
            self._restart()
            if self._pending is None:
                self._finish("the bag has no messages on the selected topics")
                return
            self._bag_t0 = self._pending.log_time_ns
            self._wall_t0 = now
            self._play_t0 = now
        rate = self.rate
        while True:
            m = self._pending
            if m is None:
                if not self.loop:
                    self._play_t1 = time.monotonic()
                    self._finish("end of bag")
                    return
                if self.loops_done == 0:
                    self._per_loop = sum(self.published.values())
                self.loops_done += 1
                span = (self._bag_last or self._bag_t0) - self._bag_t0
                # the next pass starts one mean message interval after the previous end
                self._offset_ns += span + span // max(1, self._per_loop - 1)
                self._restart()
                if self._pending is None:
                    self._finish("end of bag")
                    return
                continue
            due = self._wall_t0 + (m.log_time_ns - self._bag_t0 + self._offset_ns) / 1e9 / rate
            now = time.monotonic()
            if due > now:
                return
            late = now - due
            if late > self.max_late_s:
                self.max_late_s = late
            self.publishers_by_topic[m.topic].publish(m.data)
            self.published[m.topic] += 1
            self._bag_last = m.log_time_ns
            self._pending = next(self._it, None)

    def _finish(self, why: str) -> None:
        self._done = True
        self._timer.cancel()
        self.get_logger().info(f"{why}: published {sum(self.published.values())} messages"
                               + (f" ({self.loops_done} loops)" if self.loops_done else ""))
        if self.exit_when_done:
            if self.ack_timeout_s > 0:
                late = wait_acked(self, self.publishers_by_topic, self.ack_timeout_s)
                if late:
                    self.get_logger().warning(f"subscribers of {late} did not acknowledge "
                                              f"within {self.ack_timeout_s:g} s")
            self.request_exit(0, "replay finished")

    def summary(self) -> dict:
        dur = None
        if self._play_t0 is not None:
            dur = round((self._play_t1 or time.monotonic()) - self._play_t0, 4)
        return {"node": "replay", "bag": self.bag_path, "rate": self.rate,
                "published": dict(self.published),
                "published_total": sum(self.published.values()), "loops": self.loops_done,
                "skipped_topics": self.skipped, "duration_s": dur,
                "max_late_s": round(self.max_late_s, 4)}

    def on_shutdown(self, reason: str) -> None:
        try:
            self.reader.close()
        finally:
            self.log_summary()


def _cli_overrides(argv: Sequence[str]) -> list[Any]:
    from rclpy.parameter import Parameter

    ap = argparse.ArgumentParser(prog="replay", description="Republish a bag with its original "
                                 "timing (ROS parameters: bag, rate, loop, topics, "
                                 "wait_for_subscribers).")
    ap.add_argument("bag", nargs="?", help="bag directory or .mcap file")
    ap.add_argument("-r", "--rate", type=float, help="playback speed factor")
    ap.add_argument("-l", "--loop", action="store_true", default=None, help="loop forever")
    ap.add_argument("--topics", nargs="+", help="topics to replay (default: all)")
    ap.add_argument("--wait-for-subscribers", type=int,
                    help="wait until N subscriptions exist and are matched (0 = no wait)")
    ns = ap.parse_args(list(argv))
    out = []
    if ns.bag is not None:
        out.append(Parameter("bag", value=ns.bag))
    if ns.rate is not None:
        out.append(Parameter("rate", value=float(ns.rate)))
    if ns.loop:
        out.append(Parameter("loop", value=True))
    if ns.topics:
        out.append(Parameter("topics", value=list(ns.topics)))
    if ns.wait_for_subscribers is not None:
        out.append(Parameter("wait_for_subscribers", value=int(ns.wait_for_subscribers)))
    return out


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``replay [BAG] [--rate R] [--loop] [--topics T ...] [--ros-args ...]``."""
    import sys

    argv = list(sys.argv if args is None else args)
    if args is not None and (not argv or argv[0].startswith("-")):
        argv = ["replay"] + argv
    try:
        overrides = _cli_overrides(ros_cli_args(argv))
    except SystemExit as exc:  # --help (0) or an argparse error (2); it printed already
        return int(exc.code or 0)
    return run(lambda ctx, _argv: Replay(context=ctx, parameter_overrides=overrides), argv,
               prog="replay", console=args is None)


if __name__ == "__main__":
    raise SystemExit(main())
