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
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.playback import DamageReport, Schedule, parse_wait, wait_status
from mce_irl_ros.ros.qos import import_message_type, qos_for_topic
from mce_irl_ros.ros.runtime import ConfigError, NodeBase, ros_cli_args, run

_TICK_S = 0.001

PARAMS = ParamSpec("replay", [
    Param("bag", "", "Bag directory (or .mcap file) to replay."),
    Param("rate", 1.0, "Playback speed factor (2 = twice as fast).", minimum=0.0,
          exclusive_minimum=True, maximum=1000.0),
    Param("loop", False, "Start over at the end (forever)."),
    Param("topics", [], "Topics to replay (absolute names as recorded; [] = all)."),
    Param("wait_for_subscribers", 1, "Hold the start until subscribers exist. An int N: until "
          ">= N subscriptions on the replayed topics are known and every known one is matched "
          "to our publishers (0 = start at once). A list of topics ('name' or 'name:N'): until "
          "each has >= N (default 1) matched subscribers.", dynamic_typing=True,
          constraints="an int >= 0 or a list of replayed topics"),
    Param("wait_timeout_s", 0.0, "Start anyway after waiting this long for subscribers "
          "(0 = wait forever).", minimum=0.0, maximum=86400.0),
    Param("exit_when_done", True, "Exit after the last message (no loop)."),
    Param("allow_skip_corrupt", False, "Accept a bag with damaged chunks: they are skipped "
          "and reported either way (a warning per chunk naming the file and byte offset, and "
          "counts in the summary); false: exit 1 after replaying the rest."),
    Param("ack_timeout_s", 5.0, "After the last message, wait up to this long until every "
          "subscriber has acknowledged everything (0 = exit at once).", minimum=0.0,
          maximum=3600.0),
])


class Replay(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("replay", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        prm = self.declare_params(PARAMS)
        self.bag_path, self.rate, self.loop = prm.bag, prm.rate, prm.loop
        self.wait_timeout_s, self.exit_when_done = prm.wait_timeout_s, prm.exit_when_done
        self.ack_timeout_s = prm.ack_timeout_s
        if not self.bag_path:
            raise ConfigError("no bag given: replay BAG or --ros-args -p bag:=BAG")

        from mce_irl_ros.io.bag import BagError, BagReader

        try:
            self.reader = BagReader(self.bag_path, skip_corrupt=True, warn=False)
        except (BagError, OSError) as exc:
            raise ConfigError(f"cannot open bag {self.bag_path!r}: {exc}") from None
        self.damage = DamageReport(self.reader, prm.allow_skip_corrupt)
        self._tell_damage()
        available = {name: t for name, t in self.reader.topics.items() if t.message_count}
        want = ["/" + t.lstrip("/") for t in prm.topics]
        unknown = [t for t in want if t not in self.reader.topics]
        if unknown:
            raise ConfigError(f"topics {unknown} are not in {self.bag_path} (it has "
                              f"{sorted(self.reader.topics)})")
        self.publishers_by_topic: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        for name in [t for t in (want or sorted(available)) if t in available]:
            try:
                cls = import_message_type(available[name].type)
            except ConfigError as exc:
                self.skipped[name] = str(exc)
                self.get_logger().warning(f"not replaying {name}: {exc}")
                continue
            self.publishers_by_topic[name] = self.create_publisher(cls, name, qos_for_topic(name))
        if not self.publishers_by_topic:
            raise ConfigError(f"nothing to replay from {self.bag_path}"
                              + (f" (skipped: {self.skipped})" if self.skipped else ""))
        self.topics = list(self.publishers_by_topic)
        self._wait_targets = parse_wait(prm.wait_for_subscribers, self.topics)
        self.published: dict[str, int] = {t: 0 for t in self.topics}
        self.schedule = Schedule(self.rate)
        self._it: Iterator[Any] | None = None
        self._pending: Any | None = None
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

    def _ready(self) -> tuple[bool, str]:
        matched = {t: self.publishers_by_topic[t].get_subscription_count() for t in self.topics}
        known = {t: self.count_subscribers(t) for t in self.topics} \
            if isinstance(self._wait_targets, int) and self._wait_targets else matched
        return wait_status(self._wait_targets, known, matched)

    # ------------------------------------------------------------------ playback
    def _restart(self) -> None:
        self._it = self.reader.raw_messages(self.topics)
        self._pending = next(self._it, None)
        self._tell_damage()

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
            self.schedule.start(self._pending.log_time_ns, now)
            self._play_t0 = now
        sched = self.schedule
        while True:
            m = self._pending
            if m is None:
                if not self.loop:
                    self._play_t1 = time.monotonic()
                    self._finish("end of bag")
                    return
                sched.next_loop(sum(self.published.values()))
                self._restart()
                if self._pending is None:
                    self._finish("end of bag")
                    return
                continue
            due = sched.due(m.log_time_ns)
            now = time.monotonic()
            if due > now:
                return
            self.publishers_by_topic[m.topic].publish(m.data)
            self.published[m.topic] += 1
            sched.sent(m.log_time_ns, now - due)
            self._pending = next(self._it, None)
            self._tell_damage()

    def _tell_damage(self) -> None:
        """Each new note of the reader (a damaged chunk skipped, ...) as a warning, once."""
        for note in self.damage.new_notes():
            self.get_logger().warning(f"bag: {note}")

    def _finish(self, why: str) -> None:
        self._done = True
        self._timer.cancel()
        loops = self.schedule.loops_done
        self.get_logger().info(f"{why}: published {sum(self.published.values())} messages"
                               + (f" ({loops} loops)" if loops else "") + self.damage.summary())
        if self.exit_when_done:
            if self.ack_timeout_s > 0:
                late = wait_acked(self, self.publishers_by_topic, self.ack_timeout_s)
                if late:
                    self.get_logger().warning(f"subscribers of {late} did not acknowledge "
                                              f"within {self.ack_timeout_s:g} s")
            code = self.damage.exit_code()
            self.request_exit(code, "replay finished" + (" with damaged chunks skipped"
                                                         if code else ""))

    def summary(self) -> dict:
        dur = None
        if self._play_t0 is not None:
            dur = round((self._play_t1 or time.monotonic()) - self._play_t0, 4)
        return {"node": "replay", "bag": self.bag_path, "rate": self.rate,
                "published": dict(self.published),
                "published_total": sum(self.published.values()),
                "loops": self.schedule.loops_done,
                "skipped_topics": self.skipped, "skipped_chunks": self.damage.chunks,
                "skipped_messages": self.damage.messages, "duration_s": dur,
                "max_late_s": round(self.schedule.max_late_s, 4)}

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
