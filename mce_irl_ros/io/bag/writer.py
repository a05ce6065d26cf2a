"""BagWriter: write (or append to) a rosbag2-layout MCAP bag, crash-safe (metadata.yaml marked
incomplete until close, small chunks closed every flush interval)."""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mce_irl_ros.io.bag.cdr import serializer_for
from mce_irl_ros.io.bag.errors import (
    BagError,
    BagExistsError,
    BagFileMissingError,
    BagMetadataError,
    BagWarning,
    MessageTooLargeError,
)
from mce_irl_ros.io.bag.format import (
    _FILE_RE,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_MAX_MESSAGE_SIZE,
    METADATA_FILE,
    STATUS_KEY,
    _bag_marked_complete,
    _file_sort_key,
    _FileMeta,
    _load_metadata,
    _metadata_doc,
    _parse_qos_field,
    _qos_list,
    _qos_yaml,
    _TopicMeta,
    _write_metadata,
)
from mce_irl_ros.io.bag.mcap_file import _McapFile
from mce_irl_ros.io.bag.msgtypes import (
    _import_message,
    message_definition,
    normalize_type,
    type_description_hash,
)
from mce_irl_ros.io.bag.reader import BagReader
from mce_irl_ros.io.bag.repair import repair

_BYTES_TYPES = (bytes, bytearray, memoryview)


class _WTopic:
    __slots__ = ("name", "type", "cls", "encode", "qos", "qos_str", "type_hash", "msgdef",
                 "count", "channel_id", "seq")

    def __init__(self, name: str, msgtype: str, cls: type | None, qos: list,
                 type_hash: str, msgdef: str | None, count: int = 0):
        self.name = name
        self.type = msgtype
        self.cls = cls
        self.encode: Callable[[Any], bytes] | None = None
        self.qos = qos
        self.qos_str = _qos_yaml(qos)
        self.type_hash = type_hash
        self.msgdef = msgdef
        self.count = count
        self.channel_id: int | None = None
        self.seq = 0


class BagWriter:
    """Write a rosbag2-layout MCAP bag.

    ``mode="w"`` creates a new bag (the directory must not exist or be empty);
    ``mode="a"`` continues an existing bag in the next ``<name>_<k>.mcap`` file (used when a
    recorder restarts) and keeps every earlier file listed in metadata.yaml.

    ``mode="a"`` with ``repair_existing=True`` first runs ``repair()`` on a bag whose previous
    writer did not close it.

    ``write()`` accepts a message instance (serialised without rclpy, at its exact CDR length
    with zero padding; ``trim_cdr`` is accepted for compatibility and changes nothing) or
    already-serialised CDR bytes (stored as given).
    Chunks are closed when they reach ``chunk_size`` bytes or ``flush_interval_s``
    seconds after the last flush (checked on each write; call ``flush()`` from a timer when
    traffic may stop). metadata.yaml is rewritten on each such flush.
    """

    def __init__(self, path: str | Path, *, mode: str = "w", name: str | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str | None = None,
                 flush_interval_s: float | None = 1.0, fsync: bool = False,
                 max_message_size: int = DEFAULT_MAX_MESSAGE_SIZE,
                 max_file_size: int | None = None, custom_data: dict | None = None,
                 trim_cdr: bool = True, repair_existing: bool = False):
        if mode not in ("w", "a"):
            raise ValueError("mode must be 'w' or 'a'")
        self.path = Path(path)
        self._chunk_size = int(chunk_size)
        self._compression = compression
        self._flush_interval = float(flush_interval_s) if flush_interval_s else None
        self._fsync = fsync
        self.max_message_size = int(max_message_size)
        self._max_file_size = max_file_size
        self._custom = dict(custom_data or {})
        self._trim_cdr = trim_cdr
        self._lock = threading.Lock()
        self._topics: dict[str, _WTopic] = {}
        self._files: list[_FileMeta] = []  # finished files (+ appended history)
        self._closed = False
        self._file: _McapFile | None = None

        if self.path.exists() and not self.path.is_dir():
            raise BagExistsError(f"{self.path} exists and is not a bag directory", file=self.path)
        existing = self.path.is_dir() and any(self.path.iterdir())
        if existing and mode == "w":
            raise BagExistsError(
                f"{self.path} already exists and is not empty; use mode='a' to append to it",
                file=self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        next_index = 0
        if existing:
            if repair_existing and not _bag_marked_complete(self.path):
                repair(self.path)  # rewrite the killed writer's files before continuing
            next_index = self._load_existing(name)
        else:
            self.name = name or self.path.resolve().name
        if not self.name or "/" in self.name:
            raise ValueError(f"invalid bag file name {self.name!r}")
        self._open_file(next_index)

    # ---- setup helpers

    def _load_existing(self, name: str | None) -> int:
        """Append mode: learn files/topics of the existing bag; returns the next file index."""
        mcaps = sorted(self.path.glob("*.mcap"), key=_file_sort_key)
        meta = None
        try:
            meta = _load_metadata(self.path)
        except BagMetadataError as exc:
            if mcaps:
                warnings.warn(f"{exc}; rebuilding it from the .mcap files", BagWarning,
                              stacklevel=3)
        complete = meta is not None and \
            (meta.get("custom_data") or {}).get(STATUS_KEY, "complete") == "complete"
        if meta is not None and complete:
            listed = [Path(r).name for r in meta["relative_file_paths"]]
            missing = [r for r in listed if not (self.path / r).is_file()]
            if missing:
                raise BagFileMissingError(
                    f"{self.path / METADATA_FILE} lists missing files {missing}", file=self.path)
            per_file = {f.get("path"): f for f in meta.get("files") or [] if isinstance(f, dict)}
            for r in listed:
                f = per_file.get(r, {})
                cnt = int(f.get("message_count", 0) or 0)
                st = int((f.get("starting_time") or {}).get("nanoseconds_since_epoch", 0) or 0)
                du = int((f.get("duration") or {}).get("nanoseconds", 0) or 0)
                self._files.append(_FileMeta(r, cnt, st if cnt else None,
                                             st + du if cnt else None))
            for t in meta.get("topics_with_message_count") or []:
                tm = t["topic_metadata"]
                self._topics[tm["name"]] = _WTopic(
                    tm["name"], tm["type"], None, _parse_qos_field(tm.get("offered_qos_profiles")),
                    str(tm.get("type_description_hash", "") or ""), None,
                    int(t.get("message_count", 0) or 0))
            unlisted = [p for p in mcaps if p.name not in listed]
            if unlisted:
                warnings.warn(f"{self.path}: files not listed in metadata.yaml are ignored: "
                              f"{[p.name for p in unlisted]}", BagWarning, stacklevel=3)
            self._custom = {**{k: v for k, v in (meta.get("custom_data") or {}).items()
                               if k != STATUS_KEY}, **self._custom}
        else:
            # Incomplete or missing metadata (the previous writer was killed): true counts.
            if meta is not None:
                self._custom = {**{k: v for k, v in (meta.get("custom_data") or {}).items()
                                   if k != STATUS_KEY}, **self._custom}
            with BagReader(self.path, strict=False, skip_corrupt=True, warn=False,
                           missing_ok=True) as reader:
                for fs in reader._scans:
                    fs_counts = fs.count_by_channel()
                    self._files.append(_FileMeta(fs.path.name, fs.message_count,
                                                 fs.start_time, fs.end_time))
                    for cid, n in fs_counts.items():
                        ch = fs.channels.get(cid)
                        if ch is None:
                            continue
                        t = self._topics.get(ch.topic)
                        if t is None:
                            tinfo = reader.topics.get(ch.topic)
                            t = self._topics[ch.topic] = _WTopic(
                                ch.topic, fs.channel_type(cid), None,
                                list(tinfo.qos) if tinfo and tinfo.qos else [],
                                tinfo.type_description_hash if tinfo else "", None, 0)
                        t.count += n
                for tname, tinfo in reader.topics.items():
                    if tname not in self._topics:
                        self._topics[tname] = _WTopic(tname, tinfo.type, None, list(tinfo.qos),
                                                      tinfo.type_description_hash, None, 0)
        names = [m.group("name") for p in mcaps if (m := _FILE_RE.match(p.name))]
        names += [m.group("name") for f in self._files if (m := _FILE_RE.match(f.name))]
        self.name = name or (names[0] if names else self.path.resolve().name)
        idxs = [int(m.group("idx")) for p in list(mcaps) + [Path(f.name) for f in self._files]
                if (m := _FILE_RE.match(p.name)) and m.group("name") == self.name]
        return max(idxs) + 1 if idxs else 0

    def _open_file(self, index: int) -> None:
        fname = f"{self.name}_{index}.mcap"
        fpath = self.path / fname
        if fpath.exists():
            raise BagExistsError(f"{fpath} already exists", file=fpath)
        self._file = _McapFile(fpath, chunk_size=self._chunk_size, compression=self._compression)
        self._add_message = self._file.writer.add_message
        self._index = index
        self._cur = _FileMeta(fname)
        self._cur_start = None
        self._cur_end = None
        self._cur_count = 0
        self._cur_finished = False
        for t in self._topics.values():
            t.channel_id = None
            t.seq = 0
        self._next_flush = (time.monotonic() + self._flush_interval
                            if self._flush_interval else float("inf"))
        self._write_metadata(complete=False)

    def _register_channel(self, t: _WTopic) -> int:
        if t.msgdef is None:
            t.msgdef = message_definition(t.type)
        metadata = {"offered_qos_profiles": t.qos_str, "topic_type_hash": t.type_hash}
        assert self._file is not None
        t.channel_id = self._file.add_channel(t.name, t.type, t.msgdef, metadata)
        return t.channel_id

    # ---- public API

    @property
    def current_file(self) -> Path:
        assert self._file is not None
        return self._file.path

    @property
    def message_count(self) -> int:
        return sum(f.count for f in self._files) + (0 if self._cur_finished else self._cur_count)

    @property
    def files(self) -> list[Path]:
        return [self.path / f.name for f in self._files] + [self.current_file]

    def add_topic(self, name: str, msg_type: str | type, qos: Any = None, *,
                  msgdef: str | None = None) -> str:
        """Declare a topic. ``qos``: rclpy QoSProfile, a dict of rosbag2 QoS keys, a list of
        those (one per publisher), or None (reliable, keep_last 10, volatile). Returns the
        normalised type string. ``msgdef`` overrides the definition found under the prefix."""
        if not isinstance(name, str) or not name.startswith("/"):
            raise ValueError(f"topic name must be an absolute ROS name, got {name!r}")
        msgtype = normalize_type(msg_type)
        cls = msg_type if isinstance(msg_type, type) else None
        with self._lock:
            self._check_open()
            t = self._topics.get(name)
            if t is not None:
                if t.type != msgtype:
                    raise BagError(f"topic {name} already recorded with type {t.type}, "
                                   f"not {msgtype}", file=self.path)
                if cls is not None and t.cls is None:
                    self._set_class(t, cls)
                if msgdef is not None:
                    t.msgdef = msgdef
                if qos is not None and t.channel_id is None:
                    t.qos = _qos_list(qos)
                    t.qos_str = _qos_yaml(t.qos)
            else:
                if msgdef is None:
                    msgdef = message_definition(msgtype)  # fail early on unknown types
                t = _WTopic(name, msgtype, None, _qos_list(qos), type_description_hash(msgtype),
                            msgdef)
                if cls is not None:
                    self._set_class(t, cls)
                self._topics[name] = t
            if t.channel_id is None:
                self._register_channel(t)
        return msgtype

    def write(self, topic: str, msg: Any, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one message (instance or serialised CDR bytes) at ``log_time_ns``.

        A message instance on an undeclared topic declares it (default QoS)."""
        t = self._topics.get(topic)
        if t is None or t.channel_id is None:
            t = self._prepare(topic, msg)
        tm = type(msg)
        if tm is t.cls:
            data = t.encode(msg)  # type: ignore[misc]
        elif tm is bytes:
            data = msg
        else:
            data = self._coerce(t, msg)
        if len(data) > self.max_message_size:
            raise MessageTooLargeError(
                f"message on {topic} is {len(data)} bytes, over max_message_size="
                f"{self.max_message_size}", file=self.path)
        if type(log_time_ns) is not int:
            log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError("log_time_ns must be >= 0")
        with self._lock:
            if self._closed:
                self._check_open()
            cid = t.channel_id
            if cid is None:  # a concurrent new_file() reset the channels
                cid = self._register_channel(t)
            self._add_message(cid, log_time_ns, data,
                              log_time_ns if publish_time_ns is None else int(publish_time_ns),
                              t.seq)
            t.seq += 1
            t.count += 1
            self._cur_count += 1
            if self._cur_start is None or log_time_ns < self._cur_start:
                self._cur_start = log_time_ns
            if self._cur_end is None or log_time_ns > self._cur_end:
                self._cur_end = log_time_ns
            if time.monotonic() >= self._next_flush:
                self._flush_locked()

    def _prepare(self, topic: str, msg: Any) -> _WTopic:
        """Slow path of write(): closed check, implicit add_topic, channel registration."""
        self._check_open()
        t = self._topics.get(topic)
        if t is None:
            if isinstance(msg, _BYTES_TYPES):
                raise BagError(f"topic {topic} was not added; call add_topic() before writing "
                               "serialised bytes", file=self.path)
            self.add_topic(topic, type(msg))
        else:
            self.add_topic(topic, t.cls or t.type)  # registers the channel in this file
        return self._topics[topic]

    def _coerce(self, t: _WTopic, msg: Any) -> bytes:
        if isinstance(msg, (bytearray, memoryview)):
            return bytes(msg)
        if t.cls is None:
            self._set_class(t, _import_message(t.type))
        if type(msg) is not t.cls:
            raise TypeError(f"topic {t.name} has type {t.type}, got {type(msg)!r}")
        return t.encode(msg)  # type: ignore[misc]

    def _set_class(self, t: _WTopic, cls: type) -> None:
        t.encode = serializer_for(cls)  # exact CDR length already (trim_cdr: kept for the API)
        t.cls = cls

    def flush(self) -> None:
        """Close the current chunk, flush it to disk and rewrite metadata.yaml."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        assert self._file is not None
        self._file.flush(self._fsync)
        self._write_metadata(complete=False)
        if self._flush_interval:
            self._next_flush = time.monotonic() + self._flush_interval
        if self._max_file_size and self._file.tell() >= self._max_file_size:
            self._new_file_locked()

    def new_file(self) -> Path:
        """Finish the current .mcap and continue in ``<name>_<k+1>.mcap`` (same bag)."""
        with self._lock:
            self._check_open()
            self._new_file_locked()
            return self.current_file

    split = new_file

    def _new_file_locked(self) -> None:
        self._finish_current()
        self._open_file(self._index + 1)

    def _finish_current(self) -> None:
        assert self._file is not None
        try:
            self._file.close(self._fsync)
        finally:
            self._files.append(self._snapshot())
            self._cur_finished = True

    def _snapshot(self) -> _FileMeta:
        return _FileMeta(self._cur.name, self._cur_count, self._cur_start, self._cur_end)

    def _write_metadata(self, *, complete: bool) -> None:
        files = list(self._files)
        if not self._cur_finished:
            files.append(self._snapshot())
        topics = [_TopicMeta(t.name, t.type, t.qos, t.type_hash, t.count)
                  for t in self._topics.values()]
        _write_metadata(self.path, _metadata_doc(files, topics, complete=complete,
                                                 custom=self._custom))

    def close(self) -> None:
        """Finish the MCAP (summary + footer) and write the final metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            ok = False
            try:
                self._finish_current()
                ok = True
            finally:
                self._write_metadata(complete=ok)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self.path} is closed", file=self.path)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
