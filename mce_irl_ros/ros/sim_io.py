"""The simulator's endpoints on the ROS graph (rclpy): its five output publishers, the
``action`` subscription, ``recorder/ack`` and ``recorder/resend``, and what it asks of the
graph (matched and discovered endpoint counts).

While a recorder session is known (``recorder/ack``), every output message is serialised once,
published as bytes and kept in the :class:`~mce_irl_ros.ros.resend.ResendBuffer` together with
the accepted actions; a restarted recorder's resend request is answered on ``recorder/resend``
once it is due (docs/reliability.md, "Recorder: nothing is lost").
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.dds import wait_acked
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED
from mce_irl_ros.ros.resend import ResendBuffer
from mce_irl_ros.ros.runtime import DropCounter, NodeBase
from mce_irl_ros.ros.sim_session import OUTPUT_TOPICS

__all__ = ["SimulatorIO"]

_RESEND_BATCH = 2000


class SimulatorIO:
    """Publishes what a :class:`~mce_irl_ros.ros.sim_session.SimSession` produces (it is the
    session's sink) and answers the recorders."""

    def __init__(self, node: NodeBase, on_action: Callable[[Any], None], *, frame_id: str,
                 resend_buffer: int, resend_wait_s: float):
        from mce_irl_interfaces.msg import (
            Action,
            EpisodeEvent,
            Observation,
            RecorderAck,
            ResendBatch,
            RewardEstimate,
            Transition,
        )
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState

        from mce_irl_ros.io.bag import cdr_trimmer

        self.node, self.log, self.frame_id = node, node.get_logger(), frame_id
        types = (JointState, Observation, Transition, EpisodeEvent, RewardEstimate)
        self.outputs = {name: node.create_publisher(cls, name, QOS_DATA)
                        for name, cls in zip(OUTPUT_TOPICS, types, strict=True)}
        self.sub_action = node.create_subscription(Action, "action", on_action, QOS_DATA)
        self.sub_ack = node.create_subscription(RecorderAck, "recorder/ack", self.on_ack,
                                                QOS_LATCHED)
        self.pub_resend = node.create_publisher(ResendBatch, "recorder/resend", QOS_DATA)
        # reused message objects (serialised at publish; saves constructor time)
        self.m_js, self.m_obs, self.m_tr, self.m_ev, self.m_rw = (cls() for cls in types)
        self._ser = serialize_message
        self._trim = {cls: (cdr_trimmer(cls) or (lambda b: b)) for cls in types + (Action,)}
        self.topics = {name: pub.topic_name for name, pub in self.outputs.items()}
        self.topics["action"] = self.sub_action.topic_name
        self.resend = ResendBuffer(resend_buffer)
        self.resend_wait_s = float(resend_wait_s)
        self.resend_timer = None
        self.ack_drops = DropCounter(node, "recorder ack")
        self._await_since: float | None = None

    # ------------------------------------------------------------------ publishing
    def publish(self, name: str, msg: Any, stamp: int, buffer: bool = True) -> None:
        """Publish ``msg`` on output ``name``; while a recorder session is known, serialise it
        once, publish the bytes and keep them in the resend buffer."""
        pub = self.outputs[name]
        if not (buffer and self.resend.active):
            pub.publish(msg)
            return
        data = self._trim[type(msg)](self._ser(msg))
        pub.publish(data)
        self._keep(self.topics[name], stamp, data)

    def keep_action(self, msg: Any, stamp: int) -> None:
        """Keep an accepted action for a re-sending to a restarted recorder (the recorder
        records the controller's actions too; the simulator is the one that saw them)."""
        if self.resend.active:
            self._keep(self.topics["action"], stamp, self._trim[type(msg)](self._ser(msg)))

    def _keep(self, topic: str, stamp: int, data: bytes) -> None:
        if self.resend.add(topic, stamp, data):
            self.log.warning(
                f"resend buffer full ({self.resend.capacity} messages): a recorder has not "
                "acknowledged for a while (killed and not restarted?); the oldest messages "
                "are forgotten from now on (counted in resend_buffer_overflow)")

    def wait_acked(self, timeout_s: float, warn: bool = True) -> bool:
        """Wait until every matched subscriber acknowledged everything; False (and a warning)
        if one did not within ``timeout_s``."""
        late = wait_acked(self.node, self.outputs, timeout_s)
        if late and warn:
            self.log.warning(f"subscribers of {late} did not acknowledge within {timeout_s:g} "
                             "s (a subscriber died or is stuck?)", throttle_duration_sec=5.0)
        return not late

    # ------------------------------------------------------------------ the session's sink
    def now_ns(self) -> int:
        return self.node.now_ns()

    def info(self, text: str) -> None:
        self.log.info(text)

    def observation(self, obs: Any, episode_id: int, step: int, stamp: int,
                    again: bool = False) -> None:
        """A re-publish (``again``) is not kept for re-sending."""
        conv.observation_msg(obs, episode_id, step, stamp_ns=stamp, frame_id=self.frame_id,
                             msg=self.m_obs, validate=False)
        self.publish("observation", self.m_obs, stamp, buffer=not again)

    def joint_state(self, task: Any, stamp: int) -> None:
        if self.outputs["joint_states"].get_subscription_count():
            conv.joint_state_msg(task.joint_state(), stamp_ns=stamp, frame_id=self.frame_id,
                                 msg=self.m_js)
            self.publish("joint_states", self.m_js, stamp)

    def event(self, event: int, episode_id: int, steps: int, episode_return: float, seed: int,
              stamp: int) -> None:
        conv.episode_event_msg(event, episode_id, steps, episode_return=episode_return,
                               seed=seed, stamp_ns=stamp, frame_id=self.frame_id, msg=self.m_ev)
        self.publish("episode_event", self.m_ev, stamp)

    def transition(self, episode_id: int, step: int, state: Any, values: Any, next_state: Any,
                   reward: float, truncated: bool, stamp: int) -> None:
        conv.transition_msg(episode_id, step, state, values, next_state, reward=reward,
                            done=False, truncated=truncated, stamp_ns=stamp,
                            frame_id=self.frame_id, msg=self.m_tr, validate=False)
        self.publish("transition", self.m_tr, stamp)

    def true_reward(self, episode_id: int, step: int, reward: float, stamp: int) -> None:
        conv.reward_estimate_msg(episode_id, step, reward, "ground_truth", stamp_ns=stamp,
                                 frame_id=self.frame_id, msg=self.m_rw)
        self.publish("evaluation/true_reward", self.m_rw, stamp)

    # ------------------------------------------------------------------ recorder ack / resend
    def on_ack(self, msg: Any) -> None:
        try:
            a = conv.recorder_ack_from_msg(msg)
        except conv.ConversionError as exc:
            self.ack_drops.drop(exc.reason, str(exc))
            return
        what = self.resend.on_ack(a, time.monotonic())
        if what == "closed":
            self.log.info(f"recorder session {a.session} closed {a.bag}")
        elif what in ("new", "request"):
            self.log.info(f"recorder session {a.session} records {a.bag}"
                          + (" (asks for a resend)" if what == "request" else ""))
            if what == "request" and self.resend_timer is None:
                self.resend_timer = self.node.create_timer(0.02, self._on_resend_timer)

    def session_lost(self) -> bool:
        """A known recorder session whose recorder/ack publisher is no longer matched."""
        return self.resend.lost(self.sub_ack.get_publisher_count())

    def _on_resend_timer(self) -> None:
        """Answer due resend requests once the session's recorder/resend subscription is
        matched (ResendBuffer.due: the gap is known, or resend_wait_s passed)."""
        ready, expired = self.resend.due(time.monotonic(), self.topics.values(),
                                         self.resend_wait_s)
        matched = self.pub_resend.get_subscription_count()
        if matched >= 1 and matched >= self.node.count_subscribers("recorder/resend"):
            for a in ready:
                self.resend_to(a)
        for session in expired:
            if session in self.resend.pending:
                self.log.warning(f"recorder session {session} asked for a resend but no "
                                 "recorder/resend subscriber matched; not re-sending")
                self.resend.answered(session, 0)
        if not self.resend.pending and self.resend_timer is not None:
            self.resend_timer.cancel()
            self.node.destroy_timer(self.resend_timer)
            self.resend_timer = None

    def resend_to(self, a: Any) -> None:
        items = self.resend.items_for(a)
        for i in range(0, len(items), _RESEND_BATCH):
            self.pub_resend.publish(conv.resend_batch_msg(
                a.session, items[i:i + _RESEND_BATCH], stamp_ns=self.node.now_ns()))
        self.resend.answered(a.session, len(items))
        per_topic: dict = {}
        for t, _ in items:
            per_topic[t] = per_topic.get(t, 0) + 1
        self.log.info(f"re-sent {len(items)} buffered messages to recorder session "
                      f"{a.session}: {json_dumps(per_topic, sort_keys=True)}")

    def resume_held(self, now: float) -> bool:
        """Whether a paused run may resume as far as the recorder sessions go: a recorder we
        buffer for is gone (its ack publisher unmatched): give its restarted session up to
        resend_wait_s to appear, so its resend request reaches us."""
        if not self.session_lost():
            self._await_since = None
            return True
        if self._await_since is None:
            self._await_since = now
        if now - self._await_since < self.resend_wait_s:
            return False
        self.log.warning(f"resuming without a new recorder session after "
                         f"{self.resend_wait_s:g} s ({len(self.resend.sessions)} session(s) "
                         f"known, {self.sub_ack.get_publisher_count()} recorder/ack "
                         "publisher(s) matched)")
        self._await_since = None
        return True

    def answer_pending(self, ack_timeout_s: float) -> None:
        """At shutdown: answer pending resend requests now (what the recorder lacks goes with
        us) and warn about buffered messages that no recorder session asked for."""
        if self.resend.pending:
            try:
                if self.pub_resend.get_subscription_count():
                    for session in list(self.resend.pending):
                        a = self.resend.sessions.get(session)
                        if a is not None and a.resend is not None:
                            self.resend_to(a)
                    if ack_timeout_s > 0:
                        wait_acked(self.node, {"recorder/resend": self.pub_resend},
                                   min(ack_timeout_s, 2.0))
            except Exception:  # noqa: BLE001 - the context may be gone already
                pass
        if self.session_lost() and len(self.resend):
            self.log.warning(
                f"{len(self.resend)} buffered messages were never re-sent: a recorder session "
                "died and no new session of its bag asked for them (restart the recorder with "
                "append:=true while the simulator runs)")

    # ------------------------------------------------------------------ graph
    def matched(self, topic: str) -> int:
        if topic == "action":
            return self.sub_action.get_publisher_count()
        return self.outputs[topic].get_subscription_count()

    def known(self, topic: str) -> int:
        """Endpoints on ``topic`` in the ROS graph (discovered, matched or not)."""
        if topic == "action":
            return self.node.count_publishers("action")
        return self.node.count_subscribers(topic)

    def unheard(self) -> str:
        """'' once a known recorder session reports (recorder/ack) that it hears the
        controller's 'action' (or records no action); else what is missing. Our own topics'
        matches we see ourselves; who the recorder hears on 'action' only it knows."""
        return self.resend.unheard(self.topics["action"])

    def missing(self, targets: list[tuple[str, int]],
                wait_for_recorder: bool) -> tuple[list[str], list[str]]:
        """(unmet start conditions, discovered endpoints that are not matched yet)."""
        hard = []
        for topic, n in targets:
            have = self.matched(topic)
            if have < n:
                kind = "publisher(s)" if topic == "action" else "subscriber(s)"
                hard.append(f"{topic}: {have}/{n} {kind}")
        # Every subscriber already in the graph must be matched before the first sample: a
        # VOLATILE writer never sends a reader what it wrote before matching it (a recorder
        # seen on 'transition' but not yet on 'observation' would miss step 0).
        soft = []
        for topic in ("action",) + OUTPUT_TOPICS:
            known, have = self.known(topic), self.matched(topic)
            if have < known:
                soft.append(f"{topic}: {have}/{known} discovered endpoint(s) matched")
        if wait_for_recorder:
            unheard = self.unheard()
            if unheard:
                soft.append(unheard)
        return hard, soft
