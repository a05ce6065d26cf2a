"""Bags of other tools, read through ``rosbags``: rosbag2 directories (MCAP or SQLite3 storage,
or one ``.mcap`` / ``.db3`` file) and ROS 1 ``.bag`` files.

Message types come from the definitions stored in the bag, so custom types work when the bag
carries them. A standard type whose definition the bag lacks (older SQLite3 bags store none)
is decoded with the ROS 2 Jazzy definition (a note says so); any other type without a
definition is a :class:`~mce_irl_ros.io.sources.spec.SourceError` once a spec needs it.

Reading streams (one message at a time; :meth:`ForeignBag.raw_messages` gives the raw bytes,
which the reader decodes only as far as the spec needs: :mod:`~mce_irl_ros.io.sources.
cdr_fields`). Bags are only ever opened read-only (rosbags opens SQLite3 with ``immutable=1``
and ``SQLITE_OPEN_READONLY``, files ``rb``). A bag that fails part-way (a damaged chunk, a
truncated file) stops there: what was read is kept and :attr:`ForeignBag.damage` says where
it stopped (the reader reports it; nothing is guessed past it).
"""
from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from mce_irl_ros.io.bag import BagError, BagNotFoundError
from mce_irl_ros.io.sources.spec import SourceError

__all__ = ["ForeignBag", "foreign_bag_info", "storage_of"]


def storage_of(path: str | os.PathLike) -> str:
    """``mcap`` / ``sqlite3`` / ``ros1`` (from the files; ``unknown`` if none fits)."""
    p = Path(path)
    if p.is_file():
        return {".bag": "ros1", ".mcap": "mcap", ".db3": "sqlite3"}.get(p.suffix, "unknown")
    names = [f.suffix for f in p.iterdir()] if p.is_dir() else []
    return "mcap" if ".mcap" in names else "sqlite3" if ".db3" in names else "unknown"


def _jazzy() -> Any:
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


class ForeignBag:
    """One bag opened read-only through ``rosbags.highlevel.AnyReader`` (context manager)."""

    def __init__(self, path: str | os.PathLike):
        from rosbags.highlevel import AnyReader

        self.path = os.fspath(path)
        p = Path(self.path)
        if not p.exists():
            raise BagNotFoundError(f"bag {self.path} does not exist", file=self.path)
        self.storage = storage_of(p)
        self.notes: list[str] = []
        self.damage = ""
        self.messages_read = 0
        self.undecodable = 0
        try:
            self._reader = AnyReader([p], default_typestore=_jazzy())
        except Exception as exc:  # rosbags' ReaderError / AnyReaderError / yaml errors
            raise BagError(f"bag {self.path}: cannot open ({self.storage}): {exc}",
                           file=self.path) from None
        self._open = False

    def __enter__(self) -> ForeignBag:
        try:
            self._reader.open()
        except Exception as exc:
            raise BagError(f"bag {self.path}: cannot read ({self.storage}): {exc}",
                           file=self.path) from None
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._open:
            self._open = False
            try:
                self._reader.close()
            except Exception:  # closing a damaged bag: nothing more to say
                pass

    @property
    def typestore(self) -> Any:
        return self._reader.typestore

    @property
    def topics(self) -> dict[str, Any]:
        """``{topic: rosbags TopicInfo}`` (msgtype, msgdef, msgcount, connections)."""
        return self._reader.topics

    def listing(self) -> str:
        return ", ".join(f"{n} ({t.msgtype})" for n, t in sorted(self.topics.items())) or "none"

    def has_definition(self, topic: str) -> bool:
        info = self.topics[topic]
        return any(c.msgdef.format.value != 0 for c in info.connections)

    def msgtype(self, topic: str, where: str) -> str:
        """The type of ``topic`` (SourceError listing the bag's topics if it has none such),
        making sure it can be decoded."""
        info = self.topics.get(topic)
        if info is None:
            raise SourceError(f"bag {self.path}: {where}: no topic {topic!r} (topics: "
                              f"{self.listing()})", file=self.path)
        if info.msgtype is None:
            raise SourceError(f"bag {self.path}: topic {topic} has several types", file=self.path)
        self._ensure_type(info.msgtype, topic)
        return info.msgtype

    def _ensure_type(self, msgtype: str, topic: str) -> None:
        ts = self._reader.typestore
        stored = any(c.msgtype == msgtype and c.msgdef.format.value != 0
                     for info in self.topics.values() for c in info.connections)
        if stored and msgtype in ts.fielddefs:
            return
        std = _jazzy()
        if msgtype not in std.fielddefs:
            raise SourceError(f"bag {self.path}: topic {topic} has type {msgtype}, whose "
                              "definition the bag does not store (and it is not a standard ROS 2 "
                              "type): record with a tool that stores message definitions "
                              "(rosbag2 >= Iron, MCAP)", file=self.path)
        if msgtype not in ts.fielddefs:
            ts.register({k: v for k, v in std.fielddefs.items() if k not in ts.fielddefs})
        note = (f"no definition stored for {msgtype} ({topic}): the standard ROS 2 Jazzy "
                "definition is used")
        if note not in self.notes:
            self.notes.append(note)

    @property
    def is_ros2(self) -> bool:
        """Whether the bag is rosbag2 (its raw messages are CDR), not ROS 1."""
        return bool(self._reader.is2)

    def raw_messages(self, topics: Sequence[str]) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, msgtype, log_time_ns, raw bytes)`` in log-time order, nothing decoded
        (:meth:`decode` deserialises one). A failure part-way stops the iteration and sets
        :attr:`damage` (kept, not raised)."""
        conns = [c for t in topics for c in self.topics[t].connections]
        it = self._reader.messages(connections=conns)
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                return
            except Exception as exc:
                self.damage = (f"reading stopped after {self.messages_read} messages: "
                               f"{type(exc).__name__}: {exc}")
                return
            self.messages_read += 1
            yield conn.topic, conn.msgtype, t_ns, raw

    def decode(self, raw: bytes, msgtype: str) -> Any | None:
        """The message deserialised by rosbags; None (counted in :attr:`undecodable`) when it
        cannot be."""
        try:
            return self._reader.deserialize(raw, msgtype)
        except Exception:
            self.undecodable += 1      # one damaged message: skipped, counted
            return None

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, str, int, Any]]:
        """``(topic, msgtype, log_time_ns, decoded message)`` in log-time order (see
        :meth:`raw_messages`); a message that cannot be deserialised is skipped and counted in
        :attr:`undecodable`."""
        for topic, msgtype, t_ns, raw in self.raw_messages(topics):
            msg = self.decode(raw, msgtype)
            if msg is not None:
                yield topic, msgtype, int(t_ns), msg


def foreign_bag_info(path: str | os.PathLike) -> dict:
    """Summary of any bag rosbags reads (no message is decoded): storage, time span, message
    count and per topic its type, count, mean rate and whether its definition is stored."""
    with ForeignBag(path) as bag:
        r = bag._reader
        start, end, total = ((int(r.start_time), int(r.end_time), int(r.message_count))
                             if _has_messages(r) else (0, 0, 0))
        span = max(end - start, 0) / 1e9
        topics = []
        for name, t in sorted(bag.topics.items()):
            topics.append({"topic": name, "type": t.msgtype, "count": int(t.msgcount),
                           "rate_hz": (round((t.msgcount - 1) / span, 3)
                                       if span > 0 and t.msgcount > 1 else None),
                           "definition_stored": bag.has_definition(name)})
        return {"path": bag.path, "storage": bag.storage, "messages": total,
                "start_ns": start, "end_ns": end, "duration_s": span, "topics": topics,
                "project_bag": False}


def _has_messages(reader: Any) -> bool:
    try:
        return int(reader.message_count) > 0
    except Exception:
        return False
