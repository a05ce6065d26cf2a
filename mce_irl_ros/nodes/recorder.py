"""recorder: writes what it hears into an MCAP bag in rosbag2 layout (mce_irl_ros.io.bag).

Subscribes raw (CDR bytes, written as is), RELIABLE + KEEP_LAST qos_depth; a message over
max_message_bytes is refused before decoding; malformed / duplicate / out-of-order ones too.

``append: true`` continues an existing bag in its next ``.mcap`` file (a restarted recorder
uses the same command line); a bag left by a killed recorder is first repaired and the
simulator asked (``recorder/ack``) to re-send the gap (``recorder/resend``). SIGINT/SIGTERM
close the bag (a SIGKILLed one: ``bag_repair``); the exit ``summary {...}`` has the counts.

    recorder --ros-args -p output:=bags/run1 -p stop_after_episodes:=10
"""
from __future__ import annotations

import os
import socket
import time
from collections.abc import Sequence
from typing import Any

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.qos import (
    DATA_TOPICS,
    MAX_MESSAGE_BYTES,
    QOS_DATA,
    QOS_LATCHED,
    RECORD_DEPTH,
    TASK_KEY,
    TOPIC_TYPES,
    import_message_type,
    qos_for_topic,
    record_qos,
)
from mce_irl_ros.ros.recording import (
    EpisodeStop,
    GapLedger,
    Recording,
    default_output,
    make_validator,
    open_bag,
    parse_topics,
    read_bag_tail,
    task_dims,
)
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, NodeBase, make_task, run
from mce_irl_ros.tasks import registry

__all__ = ["PARAMS", "Recorder", "main"]

_GiB = 1024 ** 3
PARAMS = ParamSpec("recorder", [
    Param("output", "", "Bag directory to create (must not exist or be empty); '' = "
          "bags/rec_<YYYYmmdd_HHMMSS>."),
    Param("topics", list(DATA_TOPICS), "Topics to record: names from the contract (relative, "
          "resolved in the node namespace) or 'name:pkg/msg/Type' for others."),
    Param("validate", True, "Deserialise and validate Transition / Action / Observation "
          "messages; malformed ones are dropped, not recorded."),
    Param("state_dim", 0, "Expected length of observations and transition states (0 = the "
          "task's: the point mass 4, a gymnasium task its observation's, e.g. "
          "seals/Hopper-v1 12).", minimum=0, maximum=conv.MAX_ARRAY_LEN),
    Param("num_actions", registry.default().n_actions, "Number of discrete actions (valid "
          "indices 0..num_actions-1).", minimum=1, maximum=1_000_000),
    Param("action_dim", 0, "Length of a continuous action (values in [-1, 1]; 0 = the task's: "
          "the point mass 2, a gymnasium task its action's, e.g. seals/Hopper-v1 3; 1 is not "
          "allowed: a length-1 action is a discrete index).", minimum=0, maximum=16),
    Param("stop_after_episodes", 0, "Exit after this many EpisodeEvent END messages, once the "
          "last episode's messages are in (0 = record until stopped).", minimum=0,
          maximum=2 ** 31 - 1),
    Param("drain_timeout_s", 2.0, "With stop_after_episodes: longest wait after the last END "
          "for that episode's remaining messages.", minimum=0.0, maximum=3600.0),
    Param("stop_grace_s", 0.05, "With stop_after_episodes: keep recording this long after the "
          "last episode is complete (stragglers on topics without episode ids, e.g. "
          "joint_states).", minimum=0.0, maximum=3600.0),
    Param("qos_history", "keep_last", "Subscription history: 'keep_last' with qos_depth (bounded "
          "memory) or 'keep_all' (unbounded).", choices=("keep_all", "keep_last")),
    Param("qos_depth", RECORD_DEPTH, "Subscription depth for keep_last.", minimum=1, maximum=100000),
    Param("flush_interval_s", 1.0, "Close the current chunk and rewrite metadata.yaml at least "
          "this often (bounds what a SIGKILL loses).", minimum=0.0, exclusive_minimum=True,
          maximum=3600.0),
    Param("append", False, "Continue an existing bag in a new .mcap file instead of refusing "
          "to overwrite it (a new bag is created if there is none)."),
    Param("repair_on_append", True, "With append: first repair a bag whose previous recorder "
          "did not close it (killed), so every file ends with a proper summary."),
    Param("max_message_bytes", MAX_MESSAGE_BYTES, "Largest serialised message recorded; larger "
          "ones are counted and dropped before they are decoded.", minimum=1, maximum=_GiB),
    Param("max_file_bytes", 0, "Start the bag's next .mcap file when the current one reaches "
          "this size (bounds the writer's index memory in long runs); 0 = one file per "
          "recorder run.", minimum=0, maximum=1024 * _GiB),
    Param("acknowledge", True, "Publish recorder/ack (what of each topic is safely in the bag: "
          "at start, after every flush, at close) and write what a publisher re-sends on "
          "recorder/resend for this session (the lockstep simulator fills the gap a killed "
          "recorder left; docs/reliability.md)."),
    Param("task", registry.default().bag_name, "Task the bag is recorded for (stored as custom_data "
          f"{TASK_KEY!r} in metadata.yaml; the learner refuses bags of another task). '' = do "
          "not record it."),
])


class Recorder(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("recorder", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        prm = self.prm = self.declare_params(PARAMS)
        if prm.action_dim == 1:
            raise ConfigError("parameter 'action_dim' must be 0 (the task's) or 2..16, got 1 "
                              "(a length-1 action is a discrete index)")
        self.task_name = prm.task
        self.state_dim, self.action_dim = task_dims(self.task_name, prm.state_dim,
                                                    prm.action_dim, make_task)
        self.output = prm.output or default_output()
        self.topics = parse_topics(prm.topics, TOPIC_TYPES, self.resolve_topic_name,
                                   import_message_type)
        if not self.topics:
            raise ConfigError("parameter 'topics' is empty: nothing to record")

        from rclpy.serialization import deserialize_message

        from mce_irl_ros.io.bag import cdr_trimmer

        custom = {"mce_irl_ros.recorder": "recorder node",
                  **({TASK_KEY: self.task_name} if self.task_name else {})}
        self.writer, continues = open_bag(
            self.output, self.topics, append=prm.append, repair=prm.repair_on_append,
            flush_interval_s=prm.flush_interval_s, max_file_bytes=prm.max_file_bytes,
            custom=custom, qos=qos_for_topic)

        def validator(msgtype: str) -> Any:
            return make_validator(msgtype, state_dim=self.state_dim, n_actions=prm.num_actions,
                                  validate=prm.validate, action_dim=self.action_dim)

        trimmers: dict[type, Any] = {}
        entries = [(a, mt, cls) for _, a, mt, cls in self.topics]
        acked = [a for a, mt, _ in entries if validator(mt) is not None]
        tail = read_bag_tail(self.output, {a: cls for a, _, cls in entries},
                             deserialize_message, self.get_logger().warning) \
            if prm.acknowledge and continues else {}
        if tail:
            self.get_logger().info("bag already has: " + ", ".join(
                f"{t} up to stamp {v}" for t, v in sorted(tail.items())))
        self.ledger = GapLedger(acked, tail, continues)
        self.stop = EpisodeStop(prm.stop_after_episodes, prm.drain_timeout_s)
        self.drops = {a: DropCounter(self, f"message on {a}") for a, _, _ in entries}
        self.resend_drops = DropCounter(self, "re-sent message")
        clock = self.get_clock()
        self.recording = Recording(
            self.writer, entries, ledger=self.ledger, stop=self.stop, drops=self.drops,
            resend_drops=self.resend_drops, deser=deserialize_message,
            now_ns=lambda: clock.now().nanoseconds,
            trim=lambda cls: trimmers.get(cls) or trimmers.setdefault(
                cls, cdr_trimmer(cls) or (lambda b: b)),
            max_message_bytes=prm.max_message_bytes, validators=validator,
            on_event=self._on_episode_event, on_message=self._check_stop)
        self.recorded = self.recording.recorded
        self.subs = [self.create_subscription(
            cls, rel, self.recording.live_callback(a, mt, cls),
            record_qos(rel, prm.qos_history, prm.qos_depth), raw=True)
            for rel, a, mt, cls in self.topics]

        # ---- acknowledgements (recorder/ack) and re-sent messages (recorder/resend)
        self.session = f"{socket.gethostname()}:{os.getpid()}:{time.time_ns()}"
        self.bag_id = f"{socket.gethostname()}:{os.path.abspath(self.output)}"
        self._stopping = False
        self._bag_messages = 0
        self._flush_timer = self.create_timer(prm.flush_interval_s, self._on_flush)
        self._stop_timer = None
        self.pub_ack = None
        self._acked: dict[str, int] = {}        # topic -> newest stamp safe at the last flush
        if prm.acknowledge:
            from mce_irl_interfaces.msg import RecorderAck, ResendBatch

            self.sub_resend = self.create_subscription(ResendBatch, "recorder/resend",
                                                       self._on_resend, QOS_DATA)
            self.pub_ack = self.create_publisher(RecorderAck, "recorder/ack", QOS_LATCHED)
            self._last_pub_counts: dict[str, int] = {}
            self._ack_flushed()
            self._match_timer = self.create_timer(0.05, self._on_match_check)
        self.get_logger().info(f"recording {len(self.topics)} topics into {self.output}"
                               + (f" (appending: file {self.writer.current_file.name})"
                                  if prm.append else "")
                               + f" (task {self.task_name or '(none)'}: states {self.state_dim}, "
                               f"actions {self.action_dim}): "
                               + ", ".join(a for _, a, _, _ in self.topics))

    # ------------------------------------------------------------------ ack / resend
    def _publish_ack(self, *, closing: bool = False) -> None:
        """recorder/ack with the stamps safe at the last flush (``self._acked``), the resend
        request (if continuing a bag) and the matched publisher counts."""
        if self.pub_ack is None:
            return
        self._last_pub_counts = self._pub_counts()
        self.pub_ack.publish(conv.recorder_ack_msg(
            self.bag_id, self.session, self._acked, closing=closing,
            resend=None if closing else self.ledger.request(),
            publishers=self._last_pub_counts, stamp_ns=self.now_ns()))

    def _ack_flushed(self, *, closing: bool = False) -> None:
        """Acknowledge everything written so far (call right after a flush or the close)."""
        if self.pub_ack is not None:
            self._acked = self.ledger.durable()
            self._publish_ack(closing=closing)

    def _pub_counts(self) -> dict[str, int]:
        return {s.topic_name: s.get_publisher_count() for s in self.subs
                if s.topic_name in self._acked}

    def _on_match_check(self) -> None:
        """Acknowledge at once when the recorder starts or stops hearing a publisher (a
        simulator with wait_for_recorder waits for the recorder to hear the controller)."""
        if not self.recording.closed and self._pub_counts() != self._last_pub_counts:
            self._publish_ack()

    def _on_resend(self, msg: Any) -> None:
        if self.recording.closed:
            return
        try:
            session, items = conv.resend_items_from_msg(msg)
        except conv.ConversionError as exc:
            self.resend_drops.drop(exc.reason, str(exc))
            return
        if session != self.session:
            return  # another recorder's batch
        self.recording.record_resent(items)
        led = self.ledger
        self.get_logger().info(f"re-sent batch {self.recording.resend_batches}: {len(items)} "
                               f"messages, {led.resent_recorded} recorded so far, "
                               f"{led.resent_skipped} already in the bag")

    # ------------------------------------------------------------------ stopping
    def _on_episode_event(self, ev: conv.EpisodeEventData) -> None:
        if ev.event == conv.EVENT_END and self.stop.on_end(ev.episode_id, ev.steps,
                                                            time.monotonic()):
            self._stop_timer = self.create_timer(0.02, self._check_stop)
            self._check_stop()

    def _check_stop(self) -> None:
        if self._stopping:
            return
        stop_now, complete = self.stop.status(time.monotonic())
        if not stop_now:
            return
        if not complete:
            self.get_logger().warning(self.stop.incomplete() + "; stopping anyway")
        self._stopping = True
        if self._stop_timer is not None:
            self._stop_timer.cancel()
        if self.prm.stop_grace_s > 0:
            self._stop_timer = self.create_timer(self.prm.stop_grace_s, self._finish_stop)
        else:
            self._finish_stop()

    def _finish_stop(self) -> None:
        if self._stop_timer is not None:
            self._stop_timer.cancel()
        self.request_exit(0, f"{self.stop.episodes_ended} episodes recorded")

    # ------------------------------------------------------------------ flush / close
    def _on_flush(self) -> None:
        if not self.recording.closed:
            self.writer.flush()
            self._ack_flushed()
            self.recording.release()

    def close(self) -> None:
        if not self.recording.closed:
            self.recording.closed = True
            self._bag_messages = self.writer.message_count  # read before close()
            self.writer.close()
            try:
                self._ack_flushed(closing=True)
            except Exception:  # noqa: BLE001 - the context may be shutting down
                pass

    def summary(self) -> dict:
        led = self.ledger
        return {"node": "recorder", "output": str(self.output),
                "recorded": dict(self.recorded), "recorded_total": sum(self.recorded.values()),
                "dropped": {t: d.as_dict() for t, d in self.drops.items() if d.total},
                "dropped_total": sum(d.total for d in self.drops.values()),
                "episodes_ended": self.stop.episodes_ended,
                "resent_recorded": led.resent_recorded, "resent_skipped": led.resent_skipped,
                "resend_batches": self.recording.resend_batches,
                "live_after_resend": led.live_after_resend,
                "bag_messages": (self._bag_messages if self.recording.closed
                                 else self.writer.message_count)}

    def on_shutdown(self, reason: str) -> None:
        try:
            self.close()
        finally:
            self.log_summary()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry: ``recorder [--ros-args -p output:=DIR -p topics:="[...]" ...]``."""
    return run(lambda ctx, argv: Recorder(context=ctx), args, prog="recorder")


if __name__ == "__main__":
    raise SystemExit(main())
