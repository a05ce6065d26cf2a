"""RecorderAck and ResendBatch messages (the recorder's acknowledgements and the resend
protocol of :mod:`mce_irl_ros.ros.resend`)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from mce_irl_ros.ros.conversions.validation import (
    ConversionError,
    _check_str,
    header_ns,
    set_stamp,
)

__all__ = ["RecorderAckData", "recorder_ack_msg", "recorder_ack_from_msg", "resend_batch_msg",
           "resend_items_from_msg", "MAX_ACK_TOPICS", "MAX_RESEND_MESSAGES"]


#: Most topics one RecorderAck may list, and most messages one ResendBatch may carry.
MAX_ACK_TOPICS = 256
MAX_RESEND_MESSAGES = 65536


class RecorderAckData(NamedTuple):
    bag: str
    session: str
    closing: bool
    stamps: dict[str, int]     # absolute topic -> newest header stamp safely in the bag (-1)
    resend: dict[str, tuple[int, int]] | None   # a resend request: topic -> (after, before)
    publishers: dict[str, int]  # topic -> publishers the recorder has matched (may be empty)
    stamp_ns: int


def recorder_ack_msg(bag: str, session: str, stamps: dict[str, int], *, closing: bool = False,
                     resend: dict[str, tuple[int, int]] | None = None,
                     publishers: dict[str, int] | None = None,
                     stamp_ns: int | None = None, msg: Any = None) -> Any:
    """A RecorderAck: ``stamps`` maps absolute topic names to the header stamp of the newest
    message of that topic safely in the bag (-1 = none yet); ``resend`` (same topics) is a
    resend request: per topic ``(after, before)``, what is newer than ``after`` and older than
    ``before`` (-1 = no bound)."""
    if msg is None:
        from mce_irl_interfaces.msg import RecorderAck

        msg = RecorderAck()
    set_stamp(msg, stamp_ns)
    msg.bag = str(bag)
    msg.session = _check_str(session, "recorder_ack.session")
    msg.closing = bool(closing)
    msg.topics = [str(t) for t in stamps]
    msg.stamps_ns = [int(v) for v in stamps.values()]
    req = [] if resend is None else [resend.get(t, (-1, -1)) for t in stamps]
    msg.resend_after_ns = [int(a) for a, _ in req]
    msg.resend_before_ns = [int(b) for _, b in req]
    msg.publishers = [] if publishers is None else \
        [max(0, min(int(publishers.get(t, 0)), 2 ** 32 - 1)) for t in stamps]
    return msg


def recorder_ack_from_msg(msg: Any) -> RecorderAckData:
    stamp = header_ns(msg, "recorder_ack")
    session = _check_str(msg.session, "recorder_ack.session")
    if not session:
        raise ConversionError("recorder_ack.session", "wrong_length", "empty session id")
    bag = _check_str(msg.bag, "recorder_ack.bag", 4096)
    topics, stamps = list(msg.topics), list(msg.stamps_ns)
    after, before = list(msg.resend_after_ns), list(msg.resend_before_ns)
    if len(topics) != len(stamps):
        raise ConversionError("recorder_ack.stamps_ns", "inconsistent",
                              f"{len(stamps)} stamps for {len(topics)} topics")
    pubs = list(msg.publishers)
    if pubs and len(pubs) != len(topics):
        raise ConversionError("recorder_ack.publishers", "inconsistent",
                              f"{len(pubs)} publisher counts for {len(topics)} topics")
    if (after or before) and not (len(after) == len(before) == len(topics)):
        raise ConversionError("recorder_ack.resend_after_ns", "inconsistent",
                              f"{len(after)} / {len(before)} resend stamps for {len(topics)} "
                              "topics")
    if len(topics) > MAX_ACK_TOPICS:
        raise ConversionError("recorder_ack.topics", "too_large",
                              f"{len(topics)} topics, at most {MAX_ACK_TOPICS}")
    out: dict[str, int] = {}
    req: dict[str, tuple[int, int]] | None = {} if after else None
    for i, (t, v) in enumerate(zip(topics, stamps)):
        t = _check_str(t, "recorder_ack.topics")
        if not t.startswith("/"):
            raise ConversionError("recorder_ack.topics", "out_of_range",
                                  f"{t!r} is not an absolute topic name")
        if int(v) < -1:
            raise ConversionError("recorder_ack.stamps_ns", "out_of_range",
                                  f"{t}: stamp {int(v)} is below -1")
        out[t] = int(v)
        if req is not None:
            if min(int(after[i]), int(before[i])) < -1:
                raise ConversionError("recorder_ack.resend_after_ns", "out_of_range",
                                      f"{t}: resend stamps ({int(after[i])}, "
                                      f"{int(before[i])}) below -1")
            req[t] = (int(after[i]), int(before[i]))
    return RecorderAckData(bag, session, bool(msg.closing), out, req,
                           {t: int(p) for t, p in zip(out, pubs)}, stamp)


def resend_batch_msg(session: str, items: Sequence[tuple[str, bytes]], *,
                     stamp_ns: int | None = None) -> Any:
    """A ResendBatch for ``session`` carrying ``(absolute topic, CDR bytes)`` items."""
    from mce_irl_interfaces.msg import RecordedMessage, ResendBatch

    if len(items) > MAX_RESEND_MESSAGES:
        raise ConversionError("resend_batch.messages", "too_large",
                              f"{len(items)} messages, at most {MAX_RESEND_MESSAGES}")
    msg = ResendBatch()
    set_stamp(msg, stamp_ns)
    msg.session = _check_str(session, "resend_batch.session")
    out = []
    for topic, data in items:
        m = RecordedMessage()
        m.topic = topic
        m.data = bytes(data)
        out.append(m)
    msg.messages = out
    return msg


def resend_items_from_msg(msg: Any) -> tuple[str, list[tuple[str, bytes]]]:
    """``(session, [(topic, bytes)])`` of a ResendBatch (sizes checked; contents are decoded by
    the receiver as the topic's own type, never executed)."""
    header_ns(msg, "resend_batch")
    session = _check_str(msg.session, "resend_batch.session")
    if len(msg.messages) > MAX_RESEND_MESSAGES:
        raise ConversionError("resend_batch.messages", "too_large",
                              f"{len(msg.messages)} messages, at most {MAX_RESEND_MESSAGES}")
    return session, [(_check_str(m.topic, "resend_batch.messages.topic"), bytes(m.data))
                     for m in msg.messages]
