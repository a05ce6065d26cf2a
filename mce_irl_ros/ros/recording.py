"""The recorder's ROS-free core: which messages go into the bag, and when the recording stops.

The node (nodes/recorder.py) owns the subscriptions, the ``recorder/ack`` publisher and the
timers; it hands every received serialised message to a callback from
:meth:`Recording.live_callback` and every ``recorder/resend`` batch to
:meth:`Recording.record_resent`.  What is decided here:

* validation (:func:`make_validator`): Transition / Action / Observation / JointState are
  decoded and checked (:mod:`mce_irl_ros.ros.conversions`), EpisodeEvent / RewardEstimate are
  decoded for the episode bookkeeping; malformed, duplicate and out-of-order messages are
  dropped by reason (each topic's ``conversions.SequenceGuard``), never recorded;
* the gap of a restarted recorder (:class:`GapLedger`): what the bag already has (``tail``),
  the newest stamp written per topic, the first stamp heard live; a re-sent message is written
  only if it lies between the bag's old end and the first live one, and each message once
  (DDS orders nothing across the live and the re-sent subscription);
* ``stop_after_episodes`` (:class:`EpisodeStop`): stop once the last episode's END came and
  every topic has that episode's steps (or ``drain_timeout_s`` passed).
"""
from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import datetime
from typing import Any

from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.qos import bound_malloc, release_memory
from mce_irl_ros.tasks import registry

__all__ = ["make_validator", "default_output", "parse_topics", "task_dims", "read_bag_tail",
           "open_bag",
           "GapLedger", "EpisodeStop", "Recording", "JOINT_STATE_TYPE", "EVENT_TYPE"]

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
EVENT_TYPE = "mce_irl_interfaces/msg/EpisodeEvent"

Validator = Callable[[Any], tuple[Any, Any]]


def make_validator(msgtype: str, *, state_dim: int | None = None, n_actions: int | None = None,
                   validate: bool = True, action_dim: int | None = None) -> Validator | None:
    """The recorder's check of one decoded message of ``msgtype``: a function returning
    ``(record, (episode_id, step, stamp_ns) or None)`` or raising ConversionError; None for
    types that are recorded unchecked. Dimensions left None: the default task's. (Used by the
    node and by the fuzz tests.)"""
    d = registry.default()
    state_dim = d.state_dim if state_dim is None else state_dim
    n_actions = d.n_actions if n_actions is None else n_actions
    action_dim = d.action_dim if action_dim is None else action_dim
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
    if msgtype == EVENT_TYPE:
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
    """``bags/rec_<YYYYmmdd_HHMMSS>`` (with ``_k`` appended until the path is new)."""
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    path = os.path.join(base, f"rec_{stamp}")
    k = 1
    while os.path.exists(path):
        path = os.path.join(base, f"rec_{stamp}_{k}")
        k += 1
    return path


def parse_topics(topics: Sequence[Any], known_types: Mapping[str, str],
                 resolve: Callable[[str], str],
                 import_type: Callable[[str], type]) -> list[tuple[str, str, str, type]]:
    """The ``topics`` parameter as ``[(relative, absolute, pkg/msg/Type, class)]``: contract
    names take their type from ``known_types`` (also matched on their last segments), others
    need ``'name:pkg/msg/Type'``; repeated topics are recorded once."""
    out = []
    seen = set()
    for item in topics:
        if not isinstance(item, str) or not item.strip():
            raise ConfigError(f"parameter 'topics': bad entry {item!r}")
        name, _, msgtype = item.strip().partition(":")
        rel = name.strip()
        key = rel.lstrip("/")
        if not msgtype:
            msgtype = known_types.get(key, "") or next(
                (mt for t, mt in known_types.items() if key.endswith("/" + t)), "")
            if not msgtype:
                raise ConfigError(f"parameter 'topics': {rel!r} is not a contract topic; "
                                  "give its type as 'name:pkg/msg/Type'")
        cls = import_type(msgtype)
        msgtype = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        try:
            abs_name = resolve(rel)
        except Exception as exc:
            raise ConfigError(f"parameter 'topics': invalid topic name {rel!r}: {exc}") \
                from None
        if abs_name in seen:
            continue
        seen.add(abs_name)
        out.append((rel, abs_name, msgtype, cls))
    return out


def task_dims(task: str, state_dim: int, action_dim: int,
              make_task: Callable[[str, str, int], Any]) -> tuple[int, int]:
    """state_dim / action_dim left at 0: the recorded task's (tasks.registry; a gymnasium env
    is made once with ``make_task`` to read its spaces)."""
    if state_dim and action_dim:
        return state_dim, action_dim
    d = registry.get(task)
    if d.is_gym:
        env = make_task(task, "", 0)
        dims = (env.obs_dim, env.action_dim)
        env.close()
    else:
        dims = (d.state_dim, d.action_dim)
    return state_dim or dims[0], action_dim or dims[1]


def read_bag_tail(path: str, classes: Mapping[str, type], deser: Callable[[bytes, type], Any],
                  warn: Callable[[str], Any]) -> dict[str, int]:
    """Header stamp of the newest message of each topic of ``classes`` already in the bag at
    ``path`` (append mode): what a re-sending publisher need not send again."""
    from mce_irl_ros.io.bag import BagError, BagReader

    out: dict[str, int] = {}
    try:
        with BagReader(path, skip_corrupt=True, warn=False, missing_ok=True) as reader:
            last = reader.last_messages(list(classes))
    except (BagError, OSError) as exc:
        warn(f"cannot read the tail of {path} ({exc}); a re-sending publisher will not fill "
             "the gap")
        return out
    for topic, m in last.items():
        try:
            out[topic] = conv.header_ns(deser(m.data, classes[topic]), topic)
        except Exception as exc:  # noqa: BLE001 - a bad last message: report, go on
            warn(f"{path}: last message on {topic} is not readable ({exc}); not acknowledged")
    return out


def open_bag(output: str, topics: Sequence[tuple[str, str, str, type]], *, append: bool,
             repair: bool, flush_interval_s: float, max_file_bytes: int, custom: dict,
             qos: Callable[[str], Any]) -> tuple[Any, bool]:
    """(the io.bag.BagWriter of ``output`` with every topic added, whether it continues a bag
    that has files already: a predecessor, maybe killed, wrote it); ConfigError if not."""
    from mce_irl_ros.io.bag import BagError, BagWriter

    continues = append and os.path.isdir(output) and \
        any(f.endswith(".mcap") for f in os.listdir(output))
    try:
        writer = BagWriter(output, mode="a" if append else "w", custom_data=custom,
                           flush_interval_s=flush_interval_s, repair_existing=append and repair,
                           max_file_size=max_file_bytes or None)
    except (BagError, OSError) as exc:
        raise ConfigError(f"cannot create bag {output!r}: {exc}") from None
    for rel, abs_name, msgtype, _cls in topics:
        try:
            writer.add_topic(abs_name, msgtype, qos(rel))
        except Exception as exc:
            writer.close()
            raise ConfigError(f"cannot record {abs_name} ({msgtype}): {exc}") from None
    return writer, continues


class GapLedger:
    """Per topic: what the bag had at start (``tail``), the newest stamp written, the first
    stamp recorded live, and the stamps written from re-sent batches."""

    def __init__(self, acknowledged: Iterable[str], tail: Mapping[str, int] | None = None,
                 continues: bool = False):
        self.acknowledged = list(acknowledged)
        self.tail: dict[str, int] = dict(tail or {})
        self.written: dict[str, int] = {}       # topic -> newest header stamp written
        self.first_live: dict[str, int] = {}    # topic -> first stamp recorded live
        # topic -> stamps written from re-sent batches / live ones older than the first live
        self.resent: dict[str, set] = {}
        self.early_live: dict[str, set] = {}
        self.live_after_resend = 0
        self.resent_recorded = 0
        self.resent_skipped = 0
        # continuing a bag: ask (on every ack) for what is newer than the bag's end
        self.resend_after = ({t: self.tail.get(t, -1) for t in self.durable()}
                             if continues else None)

    def live(self, topic: str, stamp: int) -> bool:
        """A live message passed the checks: write it? (no if its re-sent copy came first)"""
        if self.resent and stamp in self.resent.get(topic, ()):
            self.live_after_resend += 1
            return False
        if stamp > self.written.get(topic, -1):
            self.written[topic] = stamp
        first = self.first_live.get(topic)
        if first is None:
            self.first_live[topic] = stamp
        elif stamp < first:  # a late live message below the first one
            self.early_live.setdefault(topic, set()).add(stamp)
        return True

    def resent_wanted(self, topic: str, stamp: int) -> bool:
        """A re-sent message passed the checks: write it? (only what lies between the bag's old
        end and what this session got live, once)"""
        hi = self.first_live.get(topic)
        done = self.resent.setdefault(topic, set())
        if stamp <= self.tail.get(topic, -1) or (hi is not None and stamp >= hi) or \
                stamp in done or stamp in self.early_live.get(topic, ()):
            self.resent_skipped += 1
            return False
        done.add(stamp)
        self.resent_recorded += 1
        if stamp > self.written.get(topic, -1):
            self.written[topic] = stamp
        return True

    def durable(self) -> dict[str, int]:
        """Per acknowledged topic: the newest stamp written (call right after a flush)."""
        out = {t: -1 for t in self.acknowledged}
        out.update(self.tail)
        for t, v in self.written.items():
            if v > out.get(t, -1):
                out[t] = v
        return out

    def request(self) -> dict[str, tuple[int, int]] | None:
        """The resend request of an ack: ``{topic: (after, first live or -1)}``, or None."""
        if self.resend_after is None:
            return None
        return {t: (a, self.first_live.get(t, -1)) for t, a in self.resend_after.items()}


class EpisodeStop:
    """``stop_after_episodes``: counts ENDs and, per recent episode, the messages per topic."""

    def __init__(self, episodes: int, drain_timeout_s: float):
        self.episodes = int(episodes)
        self.drain_timeout_s = float(drain_timeout_s)
        self.episodes_ended = 0
        self.per_episode: dict[int, dict[str, int]] = {}
        self.target: tuple[int, int] | None = None   # (episode_id, steps) of the last episode
        self.deadline = 0.0

    def count(self, episode_id: int, topic: str) -> None:
        d = self.per_episode.setdefault(int(episode_id), {})
        d[topic] = d.get(topic, 0) + 1

    def on_end(self, episode_id: int, steps: int, now: float) -> bool:
        """An END event: True when it makes the stop target (the node starts its timer)."""
        self.episodes_ended += 1
        for old in [e for e in self.per_episode if e < episode_id - 4]:
            del self.per_episode[old]    # keep the bookkeeping small
        if self.episodes and self.target is None and self.episodes_ended >= self.episodes:
            self.target = (episode_id, steps)
            self.deadline = now + self.drain_timeout_s
            return True
        return False

    def status(self, now: float) -> tuple[bool, bool]:
        """(stop now?, is the last episode complete?) once a target is set."""
        if self.target is None:
            return False, False
        ep, steps = self.target
        counts = self.per_episode.get(ep, {})
        complete = all(n >= steps for t, n in counts.items() if not t.endswith("/episode_event"))
        return complete or now >= self.deadline, complete

    def incomplete(self) -> str:
        ep, steps = self.target
        return (f"episode {ep}: still incomplete after drain_timeout_s={self.drain_timeout_s:g} "
                f"(counts {self.per_episode.get(ep, {})}, expected {steps} per topic)")


class Recording:
    """Writes checked messages into ``writer`` (an io.bag.BagWriter).  ``topics``: ``[(abs,
    msgtype, cls)]``; ``drops`` / ``resend_drops``: objects with ``drop(reason, detail)``
    (runtime.DropCounter); ``deser(data, cls)``: CDR decoder; ``now_ns()``: the log time;
    ``trim(cls)``: a function that trims a re-sent CDR buffer; ``on_event(rec)``: called for
    every recorded EpisodeEvent (the node's stop bookkeeping)."""

    def __init__(self, writer: Any, topics: Sequence[tuple[str, str, type]], *,
                 ledger: GapLedger, stop: EpisodeStop, drops: Mapping[str, Any],
                 resend_drops: Any, deser: Callable[[bytes, type], Any],
                 now_ns: Callable[[], int], trim: Callable[[type], Callable[[bytes], bytes]],
                 max_message_bytes: int, validators: Callable[[str], Validator | None],
                 on_event: Callable[[Any], None], on_message: Callable[[], None]):
        self.writer, self.ledger, self.stop, self.drops = writer, ledger, stop, drops
        self.resend_drops, self._deser, self._now, self._trim = resend_drops, deser, now_ns, trim
        self.limit = int(max_message_bytes)
        self._validators = validators
        self._on_event, self._on_message = on_event, on_message
        self.recorded: dict[str, int] = {t: 0 for t, _, _ in topics}
        self.guards = {t: conv.SequenceGuard(t.lstrip("/")) for t, _, _ in topics}
        # the resend path's own validator: a checker with state (joint_states' last stamp)
        # must not see re-sent, older messages as the live stream's
        self.classes = {t: (mt, cls, validators(mt)) for t, mt, cls in topics}
        self.closed = False
        self.resend_batches = 0
        self.refused_pending = False   # too_large drops since the last release()
        bound_malloc()   # large buffers mmapped: a refused flood goes back to the system

    def live_callback(self, topic: str, msgtype: str, cls: type) -> Callable[[bytes], None]:
        """The subscription callback of ``topic`` (raw CDR bytes)."""
        write, now, recorded, drops = self.writer.write, self._now, self.recorded, self.drops[topic]
        limit, deser, ledger, stop = self.limit, self._deser, self.ledger, self.stop
        guard, validator = self.guards[topic], self._validators(msgtype)
        is_event = msgtype == EVENT_TYPE

        def refused(data: bytes) -> bool:
            """Drop a message over ``max_message_bytes`` before it is decoded."""
            if len(data) <= limit:
                return False
            drops.drop("too_large", f"{len(data)} bytes, over max_message_bytes={limit}")
            self.refused_pending = True
            return True

        if validator is None:
            def unchecked(data: bytes) -> None:
                if self.closed or refused(data):
                    return
                write(topic, data, now())
                recorded[topic] += 1
            return unchecked

        def callback(data: bytes) -> None:
            if self.closed or refused(data):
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
            if not ledger.live(topic, rec.stamp_ns):
                return  # the re-sent copy came first: written already
            write(topic, data, now())
            recorded[topic] += 1
            ep = getattr(msg, "episode_id", None)
            if ep is not None and stop.episodes:
                stop.count(ep, topic)
                if is_event:
                    self._on_event(rec)
                elif stop.target is not None:
                    self._on_message()
            elif is_event:
                self._on_event(rec)
        return callback

    def release(self) -> bool:
        """After refused (too_large) messages: return the freed heap to the system
        (qos.release_memory; the node calls this from its flush timer). True if it trimmed."""
        if not self.refused_pending:
            return False
        self.refused_pending = False
        return release_memory()

    def record_resent(self, items: Sequence[tuple[str, bytes]]) -> None:
        """Write the wanted messages of one ``recorder/resend`` batch of this session."""
        self.resend_batches += 1
        drop = self.resend_drops.drop
        for topic, data in items:
            entry = self.classes.get(topic)
            if entry is None:
                drop("unknown_topic", f"{topic} is not recorded here")
                continue
            msgtype, cls, validator = entry
            if validator is None:
                drop("not_validated", f"{topic} ({msgtype}) has no stamp check; re-sent "
                     "messages of it are not recorded")
                continue
            if len(data) > self.limit:
                drop("too_large", f"{topic}: {len(data)} bytes, over "
                     f"max_message_bytes={self.limit}")
                self.refused_pending = True
                continue
            try:
                rec, _key = validator(self._deser(data, cls))
            except conv.ConversionError as exc:
                drop(exc.reason, f"{topic}: {exc}")
                continue
            except Exception as exc:  # noqa: BLE001 - not decodable as this type
                drop("undecodable", f"{topic}: cannot deserialise as {msgtype}: {exc}")
                continue
            if not self.ledger.resent_wanted(topic, rec.stamp_ns):
                continue
            self.writer.write(topic, self._trim(cls)(data), self._now())
            self.recorded[topic] += 1
            if isinstance(rec, conv.EpisodeEventData):
                self._on_event(rec)
