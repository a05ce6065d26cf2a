"""recorder: writes what it hears into an MCAP bag in rosbag2 layout (mce_irl_ros.io.bag).

Subscribes with ``raw=True`` (serialised CDR bytes, written as they are) and RELIABLE +
KEEP_ALL QoS, so unread samples are never overwritten on the reader side. A message over
``max_message_bytes`` is dropped before it is decoded. Messages of the data types
``Transition``, ``Action``, ``Observation``, ``EpisodeEvent``, ``RewardEstimate`` and
``JointState`` are deserialised and validated (:mod:`mce_irl_ros.ros.conversions`: expected
lengths, finite values, valid action, size limits) and checked for order
(:class:`~mce_irl_ros.ros.conversions.SequenceGuard` per topic: a repeated (episode_id, step), a
stamp older than the last one of the episode, a step > 0 of a forgotten older episode);
malformed, duplicate and out-of-order ones are counted, logged (throttled) and dropped, never
recorded.

``append: true`` continues an existing bag in its next ``.mcap`` file (a restarted recorder
uses the same command line); a bag left by a killed recorder is first repaired
(``repair_on_append``) so that every file of it ends with a proper summary.

Closes the bag cleanly on SIGINT/SIGTERM (metadata.yaml final); after a SIGKILL the bag is
marked incomplete and ``bag_repair`` rebuilds it. The summary line at exit
(``summary {...}``) has the per-topic recorded / dropped counts.

    recorder --ros-args -p output:=bags/run1 -p stop_after_episodes:=10
"""
from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from typing import Any

from rclpy.qos import HistoryPolicy, QoSProfile

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.qos import (
    DATA_TOPICS,
    LATCHED_TOPICS,
    QOS_DATA,
    QOS_LATCHED,
    QOS_RECORD,
    TASK_KEY,
    TOPIC_TYPES,
    import_message_type,
    qos_for_topic,
)
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, NodeBase, make_task, run

#: Types whose messages are validated (malformed ones dropped).
VALIDATE_TYPES = ("mce_irl_interfaces/msg/Transition", "mce_irl_interfaces/msg/Action",
                  "mce_irl_interfaces/msg/Observation")
#: Types decoded for episode bookkeeping (malformed ones dropped too).
DECODE_TYPES = ("mce_irl_interfaces/msg/EpisodeEvent", "mce_irl_interfaces/msg/RewardEstimate")
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"


def make_validator(msgtype: str, *, state_dim: int = conv.STATE_DIM,
                   n_actions: int = conv.NUM_DISCRETE_ACTIONS,
                   validate: bool = True,
                   action_dim: int = conv.CONTINUOUS_ACTION_DIM) -> Callable[[Any], tuple[Any, Any]] | None:
    """The recorder's check of one decoded message of ``msgtype``: a function returning
    ``(record, (episode_id, step, stamp_ns) or None)`` or raising ConversionError; None for
    types that are recorded unchecked. (Used by the node and by the fuzz tests.)"""
    def seq(m, rec, step=None):
        return rec, (int(m.episode_id), int(m.step if step is None else step), rec.stamp_ns)

    if validate and msgtype == "mce_irl_interfaces/msg/Transition":
        return lambda m: seq(m, conv.transition_from_msg(m, state_dim=state_dim,
                                                         n_actions=n_actions,
                                                         action_dim=action_dim))
    if validate and msgtype == "mce_irl_interfaces/msg/Action":
        return lambda m: seq(m, conv.action_from_msg(m, n_actions=n_actions,
                                                     action_dim=action_dim))
    if validate and msgtype == "mce_irl_interfaces/msg/Observation":
        return lambda m: seq(m, conv.observation_from_msg(m, dim=state_dim))
    if msgtype == "mce_irl_interfaces/msg/EpisodeEvent":
        def event(m):
            rec = conv.episode_event_from_msg(m)
            return rec, (rec.episode_id, rec.event, rec.stamp_ns)
        return event
    if msgtype == "mce_irl_interfaces/msg/RewardEstimate":
        return lambda m: seq(m, conv.reward_estimate_from_msg(m, allow_nan=True))
    if validate and msgtype == JOINT_STATE_TYPE:
        last = [-math.inf]

        def joints(m):  # no episode ids: only the stamps' order is checked
            rec = conv.joint_state_from_msg(m)
            if rec.stamp_ns < last[0]:
                raise conv.ConversionError("joint_state.header.stamp", "out_of_order",
                                           f"stamp {rec.stamp_ns} ns is older than the last "
                                           f"accepted one ({last[0]} ns)")
            last[0] = rec.stamp_ns
            return rec, None
        return joints
    return None


def default_output(base: str = "bags") -> str:
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    path = os.path.join(base, f"rec_{stamp}")
    k = 1
    while os.path.exists(path):
        path = os.path.join(base, f"rec_{stamp}_{k}")
        k += 1
    return path


class Recorder(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("recorder", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        p = self.param
        output = p("output", "", "Bag directory to create (must not exist or be empty); '' = "
                   "bags/rec_<YYYYmmdd_HHMMSS>.")
        topics = p("topics", list(DATA_TOPICS), "Topics to record: names from the contract "
                   "(relative, resolved in the node namespace) or 'name:pkg/msg/Type' for "
                   "others.")
        self.validate = p("validate", True, "Deserialise and validate Transition / Action / "
                          "Observation messages; malformed ones are dropped, not recorded.")
        self.state_dim = p("state_dim", 0, "Expected length of observations and transition "
                           "states (0 = the task's: the point mass 4, a gymnasium task its "
                           "observation's, e.g. seals/Hopper-v1 12).", minimum=0)
        self.n_actions = p("num_actions", conv.NUM_DISCRETE_ACTIONS, "Number of discrete "
                           "actions (valid indices 0..num_actions-1).", minimum=1)
        self.action_dim = p("action_dim", 0, "Length of a continuous action (values in "
                            "[-1, 1]; 0 = the task's: the point mass 2, a gymnasium task its "
                            "action's, e.g. seals/Hopper-v1 3).", minimum=0, maximum=16)
        if self.action_dim == 1:
            raise ConfigError("parameter 'action_dim' must be 0 (the task's) or 2..16, got 1 "
                              "(a length-1 action is a discrete index)")
        self.stop_after_episodes = p("stop_after_episodes", 0, "Exit after this many "
                                     "EpisodeEvent END messages, once the last episode's "
                                     "messages are in (0 = record until stopped).", minimum=0)
        self.drain_timeout_s = p("drain_timeout_s", 2.0, "With stop_after_episodes: longest wait "
                                 "after the last END for that episode's remaining messages.",
                                 minimum=0.0)
        self.stop_grace_s = p("stop_grace_s", 0.05, "With stop_after_episodes: keep recording "
                              "this long after the last episode is complete (stragglers on "
                              "topics without episode ids, e.g. joint_states).", minimum=0.0)
        history = p("qos_history", "keep_all", "Subscription history: 'keep_all' (never "
                    "overwrite unread samples) or 'keep_last' with qos_depth.",
                    choices=("keep_all", "keep_last"))
        self.qos_depth = p("qos_depth", 10000, "Subscription depth for keep_last.", minimum=1)
        self.flush_interval_s = p("flush_interval_s", 1.0, "Close the current chunk and rewrite "
                                  "metadata.yaml at least this often (bounds what a SIGKILL "
                                  "loses).", minimum=0.0, exclusive_minimum=True)
        self.append = p("append", False, "Continue an existing bag in a new .mcap file instead "
                        "of refusing to overwrite it (a new bag is created if there is none).")
        self.repair_on_append = p("repair_on_append", True, "With append: first repair a bag "
                                  "whose previous recorder did not close it (killed), so "
                                  "every file ends with a proper summary.")
        self.max_message_bytes = p("max_message_bytes", 16 * 1024 * 1024, "Largest serialised "
                                   "message recorded; larger ones are counted and dropped "
                                   "before they are decoded.", minimum=1)
        self.max_file_bytes = p("max_file_bytes", 0, "Start the bag's next .mcap file when the "
                                "current one reaches this size (bounds the writer's index "
                                "memory in long runs); 0 = one file per recorder run.",
                                minimum=0)
        self.acknowledge = p("acknowledge", True, "Publish recorder/ack (what of each topic is "
                             "safely in the bag: at start, after every flush, at close) and "
                             "write what a publisher re-sends on recorder/resend for this "
                             "session (the lockstep simulator fills the gap a killed recorder "
                             "left; docs/reliability.md).")
        self.task_name = p("task", "point_mass_risky", "Task the bag is recorded for (stored as "
                           f"custom_data {TASK_KEY!r} in metadata.yaml; the learner refuses "
                           "bags of another task). '' = do not record it.")
        self._task_dims()

        self.output = output or default_output()
        self.topics = self._parse_topics(topics)
        if not self.topics:
            raise ConfigError("parameter 'topics' is empty: nothing to record")

        from mce_irl_ros.io.bag import BagError, BagWriter

        # appending to a bag that has files already: a predecessor (maybe killed) wrote it
        self._continues = self.append and os.path.isdir(self.output) and \
            any(f.endswith(".mcap") for f in os.listdir(self.output))
        try:
            custom = {"mce_irl_ros.recorder": "recorder node"}
            if self.task_name:
                custom[TASK_KEY] = self.task_name
            self.writer = BagWriter(self.output, mode="a" if self.append else "w",
                                    flush_interval_s=self.flush_interval_s,
                                    custom_data=custom,
                                    repair_existing=self.append and self.repair_on_append,
                                    max_file_size=self.max_file_bytes or None)
        except BagError as exc:
            raise ConfigError(f"cannot create bag {self.output!r}: {exc}") from None
        except OSError as exc:
            raise ConfigError(f"cannot create bag {self.output!r}: {exc}") from None

        from rclpy.serialization import deserialize_message

        self._deser = deserialize_message
        # ---- acknowledgements (recorder/ack) and re-sent messages (recorder/resend)
        self.session = f"{socket.gethostname()}:{os.getpid()}:{time.time_ns()}"
        self.bag_id = f"{socket.gethostname()}:{os.path.abspath(self.output)}"
        self._written: dict[str, int] = {}      # topic -> newest header stamp written
        self._first_live: dict[str, int] = {}   # topic -> first stamp recorded live
        # topic -> stamps written from re-sent batches / live ones older than the first live
        # (DDS orders nothing across the two subscriptions: each copy is written once)
        self._resent_stamps: dict[str, set] = {}
        self._early_live: dict[str, set] = {}
        self.live_after_resend = 0
        self._tail: dict[str, int] = {}         # topic -> newest stamp the bag had at start
        self._classes: dict[str, tuple[str, type, Any]] = {}
        self.resent_recorded = 0
        self.resent_skipped = 0
        self.resend_batches = 0
        self._trimmers: dict[type, Callable[[bytes], bytes]] = {}
        self.recorded: dict[str, int] = {}
        self.drops: dict[str, DropCounter] = {}
        self.seq_guards: dict[str, conv.SequenceGuard] = {}
        self.subs = []
        for rel, abs_name, msgtype, cls in self.topics:
            try:
                self.writer.add_topic(abs_name, msgtype, qos_for_topic(rel))
            except Exception as exc:
                self.writer.close()
                raise ConfigError(f"cannot record {abs_name} ({msgtype}): {exc}") from None
            self.recorded[abs_name] = 0
            self.drops[abs_name] = DropCounter(self, f"message on {abs_name}")
            self.seq_guards[abs_name] = conv.SequenceGuard(abs_name.lstrip("/"))
            qos = self._sub_qos(rel, history)
            self.subs.append(self.create_subscription(
                cls, rel, self._make_callback(abs_name, msgtype, cls), qos, raw=True))
            # the resend path's own validator: a checker with state (joint_states' last stamp)
            # must not see re-sent, older messages as the live stream's
            self._classes[abs_name] = (msgtype, cls, make_validator(
                msgtype, state_dim=self.state_dim, n_actions=self.n_actions,
                validate=self.validate, action_dim=self.action_dim))

        # episode bookkeeping (stop_after_episodes)
        self.episodes_ended = 0
        self._per_episode: dict[int, dict[str, int]] = {}
        self._stop_target: tuple[int, int] | None = None
        self._stop_deadline = 0.0
        self._stopping = False
        self._closed = False
        self._bag_messages = 0
        self._flush_timer = self.create_timer(self.flush_interval_s, self._on_flush)
        self._stop_timer = None
        self.pub_ack = None
        self._acked: dict[str, int] = {}        # topic -> newest stamp safe at the last flush
        self._resend_after: dict[str, int] | None = None
        if self.acknowledge:
            from mce_irl_interfaces.msg import RecorderAck, ResendBatch

            if self._continues:
                self._tail = self._bag_tail()
            self.resend_drops = DropCounter(self, "re-sent message")
            self.sub_resend = self.create_subscription(ResendBatch, "recorder/resend",
                                                       self._on_resend, QOS_DATA)
            self.pub_ack = self.create_publisher(RecorderAck, "recorder/ack", QOS_LATCHED)
            self._last_pub_counts: dict[str, int] = {}
            # continuing a bag: ask (on every ack) for what is newer than the bag's end
            self._resend_after = {t: self._tail.get(t, -1) for t in self._durable()} \
                if self._continues else None
            self._ack_flushed()
            self._match_timer = self.create_timer(0.05, self._on_match_check)
        self.get_logger().info(f"recording {len(self.topics)} topics into {self.output}"
                               + (f" (appending: file {self.writer.current_file.name})"
                                  if self.append else "")
                               + f" (task {self.task_name or '(none)'}: states {self.state_dim}, "
                               f"actions {self.action_dim}): "
                               + ", ".join(a for _, a, _, _ in self.topics))

    # ------------------------------------------------------------------ setup
    def _task_dims(self) -> None:
        """state_dim / action_dim left at 0: the recorded task's (a gymnasium env is made once
        to read its spaces; the point mass for '' or its own name)."""
        if self.state_dim and self.action_dim:
            return
        from mce_irl_ros.tasks.gym_task import is_gym_task

        if is_gym_task(self.task_name):
            task = make_task(self.task_name, "", 0)
            dims = (task.obs_dim, task.action_dim)
            task.close()
        else:
            dims = (conv.STATE_DIM, conv.CONTINUOUS_ACTION_DIM)
        self.state_dim = self.state_dim or dims[0]
        self.action_dim = self.action_dim or dims[1]

    def _parse_topics(self, topics: Sequence[Any]) -> list[tuple[str, str, str, type]]:
        out = []
        seen = set()
        for item in topics:
            if not isinstance(item, str) or not item.strip():
                raise ConfigError(f"parameter 'topics': bad entry {item!r}")
            name, _, msgtype = item.strip().partition(":")
            rel = name.strip()
            key = rel.lstrip("/")
            if not msgtype:
                msgtype = TOPIC_TYPES.get(key, "")
                if not msgtype:
                    for t, mt in TOPIC_TYPES.items():
                        if key.endswith("/" + t):
                            msgtype = mt
                            break
                if not msgtype:
                    raise ConfigError(f"parameter 'topics': {rel!r} is not a contract topic; "
                                      "give its type as 'name:pkg/msg/Type'")
            cls = import_message_type(msgtype)
            msgtype = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
            try:
                abs_name = self.resolve_topic_name(rel)
            except Exception as exc:
                raise ConfigError(f"parameter 'topics': invalid topic name {rel!r}: {exc}") \
                    from None
            if abs_name in seen:
                continue
            seen.add(abs_name)
            out.append((rel, abs_name, msgtype, cls))
        return out

    def _sub_qos(self, rel: str, history: str) -> QoSProfile:
        base = qos_for_topic(rel)
        if base is QOS_LATCHED or rel.lstrip("/") in LATCHED_TOPICS:
            return QOS_LATCHED
        if history == "keep_all":
            return QOS_RECORD
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.qos_depth,
                          reliability=QOS_RECORD.reliability, durability=QOS_RECORD.durability)

    def _make_callback(self, topic: str, msgtype: str, cls: type) -> Callable[[bytes], None]:
        write = self.writer.write
        clock = self.get_clock()
        recorded = self.recorded
        drops = self.drops[topic]
        guard = self.seq_guards[topic]
        limit = self.max_message_bytes
        validator = make_validator(msgtype, state_dim=self.state_dim, n_actions=self.n_actions,
                                   validate=self.validate, action_dim=self.action_dim)
        deser = self._deser
        is_event = msgtype == "mce_irl_interfaces/msg/EpisodeEvent"
        written, first_live = self._written, self._first_live
        resent, early_live = self._resent_stamps, self._early_live

        if validator is None:
            def callback(data: bytes) -> None:
                if self._closed:
                    return
                if len(data) > limit:
                    drops.drop("too_large", f"{len(data)} bytes, over max_message_bytes={limit}")
                    return
                write(topic, data, clock.now().nanoseconds)
                recorded[topic] += 1
            return callback

        def callback(data: bytes) -> None:  # noqa: F811
            if self._closed:
                return
            if len(data) > limit:
                drops.drop("too_large", f"{len(data)} bytes, over max_message_bytes={limit}")
                return
            try:
                msg = deser(data, cls)
            except Exception as exc:  # not decodable as this type
                drops.drop("undecodable", f"cannot deserialise as {msgtype}: {exc}")
                return
            try:
                rec, key = validator(msg)
                if key is not None:
                    guard.accept(*key)
            except conv.ConversionError as exc:
                drops.drop(exc.reason, f"{exc} (episode {getattr(msg, 'episode_id', '?')}, "
                           f"step {getattr(msg, 'step', '?')})")
                return
            stamp = rec.stamp_ns
            if resent and stamp in resent.get(topic, ()):
                self.live_after_resend += 1  # the re-sent copy came first: written already
                return
            write(topic, data, clock.now().nanoseconds)
            recorded[topic] += 1
            if stamp > written.get(topic, -1):
                written[topic] = stamp
            first = first_live.get(topic)
            if first is None:
                first_live[topic] = stamp
            elif stamp < first:  # a late live message below the first one
                early_live.setdefault(topic, set()).add(stamp)
            ep = getattr(msg, "episode_id", None)
            if ep is not None and self.stop_after_episodes:
                d = self._per_episode.setdefault(int(ep), {})
                d[topic] = d.get(topic, 0) + 1
                if is_event:
                    self._on_episode_event(rec)
                elif self._stop_target is not None:
                    self._check_stop()
            elif is_event and rec.event == conv.EVENT_END:
                self.episodes_ended += 1
        return callback

    # ------------------------------------------------------------------ ack / resend
    def _bag_tail(self) -> dict[str, int]:
        """Header stamp of the newest message of each recorded topic already in the bag
        (append mode): what a re-sending publisher need not send again."""
        from mce_irl_ros.io.bag import BagError, BagReader

        out: dict[str, int] = {}
        try:
            with BagReader(self.output, skip_corrupt=True, warn=False,
                           missing_ok=True) as reader:
                last = reader.last_messages(list(self._classes))
        except (BagError, OSError) as exc:
            self.get_logger().warning(f"cannot read the tail of {self.output} ({exc}); a "
                                      "re-sending publisher will not fill the gap")
            return out
        for topic, m in last.items():
            msgtype, cls, _ = self._classes[topic]
            try:
                out[topic] = conv.header_ns(self._deser(m.data, cls), topic)
            except Exception as exc:  # noqa: BLE001 - a bad last message: report, go on
                self.get_logger().warning(f"{self.output}: last message on {topic} is not "
                                          f"readable ({exc}); not acknowledged")
        if out:
            self.get_logger().info("bag already has: " + ", ".join(
                f"{t} up to stamp {v}" for t, v in sorted(out.items())))
        return out

    def _publish_ack(self, *, closing: bool = False) -> None:
        """recorder/ack with the stamps safe at the last flush (``self._acked``), the resend
        request (if continuing a bag) and the matched publisher counts."""
        if self.pub_ack is None:
            return
        self._last_pub_counts = self._pub_counts()
        self.pub_ack.publish(conv.recorder_ack_msg(
            self.bag_id, self.session, self._acked, closing=closing,
            resend=None if closing or self._resend_after is None else
            {t: (a, self._first_live.get(t, -1)) for t, a in self._resend_after.items()},
            publishers=self._last_pub_counts, stamp_ns=self.now_ns()))

    def _ack_flushed(self, *, closing: bool = False) -> None:
        """Acknowledge everything written so far (call right after a flush or the close)."""
        if self.pub_ack is not None:
            self._acked = self._durable()
            self._publish_ack(closing=closing)

    def _pub_counts(self) -> dict[str, int]:
        return {s.topic_name: s.get_publisher_count() for s in self.subs
                if s.topic_name in self._acked}

    def _on_match_check(self) -> None:
        """Acknowledge at once when the recorder starts or stops hearing a publisher (a
        simulator with wait_for_recorder waits for the recorder to hear the controller)."""
        if not self._closed and self._pub_counts() != self._last_pub_counts:
            self._publish_ack()

    def _durable(self) -> dict[str, int]:
        """Per acknowledged topic: the newest stamp written (call right after a flush)."""
        out = {t: -1 for t in self._classes if self._classes[t][2] is not None}
        out.update(self._tail)
        for t, v in self._written.items():
            if v > out.get(t, -1):
                out[t] = v
        return out

    def _on_resend(self, msg: Any) -> None:
        if self._closed:
            return
        try:
            session, items = conv.resend_items_from_msg(msg)
        except conv.ConversionError as exc:
            self.resend_drops.drop(exc.reason, str(exc))
            return
        if session != self.session:
            return  # another recorder's batch
        self.resend_batches += 1
        clock = self.get_clock()
        for topic, data in items:
            entry = self._classes.get(topic)
            if entry is None:
                self.resend_drops.drop("unknown_topic", f"{topic} is not recorded here")
                continue
            msgtype, cls, validator = entry
            if validator is None:
                self.resend_drops.drop("not_validated", f"{topic} ({msgtype}) has no "
                                       "stamp check; re-sent messages of it are not recorded")
                continue
            if len(data) > self.max_message_bytes:
                self.resend_drops.drop("too_large", f"{topic}: {len(data)} bytes, over "
                                       f"max_message_bytes={self.max_message_bytes}")
                continue
            try:
                m = self._deser(data, cls)
                rec, _key = validator(m)
            except conv.ConversionError as exc:
                self.resend_drops.drop(exc.reason, f"{topic}: {exc}")
                continue
            except Exception as exc:  # noqa: BLE001 - not decodable as this type
                self.resend_drops.drop("undecodable", f"{topic}: cannot deserialise as "
                                       f"{msgtype}: {exc}")
                continue
            stamp = rec.stamp_ns
            # only what lies between the bag's old end and what this session got live
            hi = self._first_live.get(topic)
            done = self._resent_stamps.setdefault(topic, set())
            if stamp <= self._tail.get(topic, -1) or (hi is not None and stamp >= hi) or \
                    stamp in done or stamp in self._early_live.get(topic, ()):
                self.resent_skipped += 1
                continue
            done.add(stamp)
            trim = self._trimmers.get(cls)
            if trim is None:
                from mce_irl_ros.io.bag import cdr_trimmer

                trim = self._trimmers[cls] = cdr_trimmer(cls) or (lambda b: b)
            self.writer.write(topic, trim(data), clock.now().nanoseconds)
            self.recorded[topic] += 1
            self.resent_recorded += 1
            if stamp > self._written.get(topic, -1):
                self._written[topic] = stamp
            if isinstance(rec, conv.EpisodeEventData):
                if self.stop_after_episodes:
                    self._on_episode_event(rec)
                elif rec.event == conv.EVENT_END:
                    self.episodes_ended += 1
        self.get_logger().info(f"re-sent batch {self.resend_batches}: {len(items)} messages, "
                               f"{self.resent_recorded} recorded so far, {self.resent_skipped} "
                               "already in the bag")

    # ------------------------------------------------------------------ stopping
    def _on_episode_event(self, ev: conv.EpisodeEventData) -> None:
        if ev.event != conv.EVENT_END:
            return
        self.episodes_ended += 1
        # keep the bookkeeping small
        for old in [e for e in self._per_episode if e < ev.episode_id - 4]:
            del self._per_episode[old]
        if self._stop_target is None and self.episodes_ended >= self.stop_after_episodes:
            self._stop_target = (ev.episode_id, ev.steps)
            self._stop_deadline = time.monotonic() + self.drain_timeout_s
            self._stop_timer = self.create_timer(0.02, self._check_stop)
            self._check_stop()

    def _check_stop(self) -> None:
        if self._stopping or self._stop_target is None:
            return
        ep, steps = self._stop_target
        counts = self._per_episode.get(ep, {})
        complete = all(n >= steps for t, n in counts.items()
                       if not t.endswith("/episode_event"))
        if not complete and time.monotonic() < self._stop_deadline:
            return
        if not complete:
            self.get_logger().warning(
                f"episode {ep}: still incomplete after drain_timeout_s={self.drain_timeout_s:g} "
                f"(counts {counts}, expected {steps} per topic); stopping anyway")
        self._stopping = True
        if self._stop_timer is not None:
            self._stop_timer.cancel()
        if self.stop_grace_s > 0:
            self._stop_timer = self.create_timer(self.stop_grace_s, self._finish_stop)
        else:
            self._finish_stop()

    def _finish_stop(self) -> None:
        if self._stop_timer is not None:
            self._stop_timer.cancel()
        self.request_exit(0, f"{self.episodes_ended} episodes recorded")

    # ------------------------------------------------------------------ flush / close
    def _on_flush(self) -> None:
        if not self._closed:
            self.writer.flush()
            self._ack_flushed()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            # read before close(): bag.BagWriter.message_count counted the last file twice
            # after close() before 1b80941
            self._bag_messages = self.writer.message_count
            self.writer.close()
            try:
                self._ack_flushed(closing=True)
            except Exception:  # noqa: BLE001 - the context may be shutting down
                pass

    def summary(self) -> dict:
        dropped = {t: d.as_dict() for t, d in self.drops.items() if d.total}
        return {"node": "recorder", "output": str(self.output),
                "recorded": dict(self.recorded), "recorded_total": sum(self.recorded.values()),
                "dropped": dropped, "dropped_total": sum(d.total for d in self.drops.values()),
                "episodes_ended": self.episodes_ended,
                "resent_recorded": self.resent_recorded, "resent_skipped": self.resent_skipped,
                "resend_batches": self.resend_batches,
                "live_after_resend": self.live_after_resend,
                "bag_messages": (self._bag_messages if self._closed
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
