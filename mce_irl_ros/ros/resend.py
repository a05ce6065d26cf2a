"""The simulator's resend buffer, ROS-free: what the recorders have not acknowledged yet, kept
so that a restarted recorder session gets what its bag lacks (docs/reliability.md, "Recorder:
nothing is lost").

The node (nodes/simulator.py) feeds it each published message as serialised bytes and each
``recorder/ack`` as :class:`~mce_irl_ros.ros.conversions.RecorderAckData`; it asks which resend
requests are due and which messages answer one, and publishes those on ``recorder/resend``.

* A session is one recorder process. A new session of the same bag replaces its (killed)
  predecessor; a closing ack removes it. While any session is known, messages are kept.
* Trimming: a message is forgotten once every known session has acknowledged its topic up to
  its stamp (a session's ``stamps``); a session with a pending resend request holds what it
  asked for instead (its ``resend`` lower bounds). A dead session (killed, not replaced) thus
  holds everything after its last ack -- bounded by ``capacity``, past which the oldest
  messages are forgotten and counted in ``overflow``.
* A request ``{topic: (after, before)}`` is answered once, with the buffered messages of those
  topics with ``after < stamp`` and (``before < 0`` or ``stamp < before``). It is due once the
  session reports a first live stamp (``before >= 0``) on each of our topics it asks about --
  then the gap is known exactly -- or after ``wait_s``.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from typing import Any

__all__ = ["ResendBuffer"]


class ResendBuffer:
    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.sessions: dict[str, Any] = {}       # session -> latest RecorderAckData
        self.pending: dict[str, float] = {}      # session -> when its request was first seen
        self._buf: deque = deque()               # (topic, stamp_ns, bytes), oldest first
        self.overflow = 0
        self.peak = 0
        self.requests = 0
        self.resent = 0

    # ---- state
    @property
    def active(self) -> bool:
        """Messages are kept (a session is known and the buffer is on)."""
        return self.capacity > 0 and bool(self.sessions)

    def __len__(self) -> int:
        return len(self._buf)

    def stamps(self) -> list[int]:
        return [st for _, st, _ in self._buf]

    # ---- messages
    def add(self, topic: str, stamp: int, data: bytes) -> bool:
        """Keep one published message; True the first time the capacity forced the oldest
        out (the node warns once)."""
        buf = self._buf
        buf.append((topic, stamp, data))
        if len(buf) > self.capacity:
            buf.popleft()
            self.overflow += 1
            return self.overflow == 1
        if len(buf) > self.peak:
            self.peak = len(buf)
        return False

    def items_for(self, ack: Any) -> list[tuple[str, bytes]]:
        """The buffered ``(topic, bytes)`` that answer ``ack``'s resend request, oldest first."""
        req = ack.resend or {}
        out = []
        for t, st, d in self._buf:
            ab = req.get(t)
            if ab is not None and st > ab[0] and (ab[1] < 0 or st < ab[1]):
                out.append((t, d))
        return out

    # ---- acknowledgements
    def on_ack(self, ack: Any, now: float) -> str:
        """Take one RecorderAckData; returns what happened: 'closed', 'new', 'request' (a new
        session asking for a resend), 'update' or '' (a closing ack of an unknown session)."""
        if ack.closing:
            what = "closed" if self.sessions.pop(ack.session, None) is not None else ""
            self.pending.pop(ack.session, None)
        elif ack.session not in self.sessions:
            for old in [k for k, d in self.sessions.items() if d.bag == ack.bag]:
                del self.sessions[old]              # its killed predecessor
                self.pending.pop(old, None)
            what = "new"
            if ack.resend is not None and self.capacity > 0:
                self.requests += 1
                self.pending[ack.session] = now
                what = "request"
            self.sessions[ack.session] = ack
        else:
            self.sessions[ack.session] = ack
            what = "update"
        self.trim()
        return what

    def trim(self) -> None:
        """Forget what every known session has acknowledged (everything if none)."""
        buf = self._buf
        if not self.active:
            buf.clear()
            return
        floor: dict[str, int] = {}
        for d in self.sessions.values():
            held = {t: ab[0] for t, ab in d.resend.items()} \
                if d.session in self.pending and d.resend is not None else d.stamps
            for t, v in held.items():
                floor[t] = min(v, floor.get(t, v))
        inf = math.inf
        while buf and buf[0][1] <= floor.get(buf[0][0], inf):
            buf.popleft()

    # ---- requests
    def due(self, now: float, ours: Iterable[str], wait_s: float,
            give_up_s: float = 5.0) -> tuple[list[Any], list[str]]:
        """(acks whose request is due now, sessions given up on): due once the session's
        gap is known on each of ``ours`` it asks about, or after ``wait_s``; given up
        ``give_up_s`` after that (the node could not send: nothing matched)."""
        ours = set(ours)
        ready, expired = [], []
        for session, since in list(self.pending.items()):
            a = self.sessions.get(session)
            if a is None or a.resend is None:
                del self.pending[session]
                continue
            known = all(b >= 0 for t, (_, b) in a.resend.items() if t in ours)
            waited = now - since
            if known or waited > wait_s:
                ready.append(a)
            if waited > wait_s + give_up_s:
                expired.append(session)
        return ready, expired

    def answered(self, session: str, n: int) -> None:
        """A request was answered with ``n`` messages (or given up: ``n`` = 0)."""
        if self.pending.pop(session, None) is not None:
            self.resent += n
            self.trim()

    def lost(self, ack_publishers: int) -> bool:
        """A known session whose ``recorder/ack`` publisher is gone (``ack_publishers`` are
        the matched ones): a killed recorder not replaced yet."""
        return self.capacity > 0 and len(self.sessions) > ack_publishers

    def unheard(self, action_topic: str) -> str:
        """'' once a known session reports hearing a publisher on ``action_topic`` (or does
        not record it); else what is missing."""
        if not self.sessions:
            return "recorder/ack: no recorder session heard yet"
        for d in self.sessions.values():
            if action_topic not in d.stamps or not d.publishers or \
                    d.publishers.get(action_topic, 0) >= 1:
                return ""
        return f"recorder/ack: the recorder hears no publisher on {action_topic} yet"

    def summary(self) -> dict[str, int]:
        return {"resend_requests": self.requests, "messages_resent": self.resent,
                "resend_buffer_peak": self.peak, "resend_buffer_overflow": self.overflow}
