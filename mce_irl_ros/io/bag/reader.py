"""BagReader: read a bag directory (or a lone .mcap) in log-time order across files, with topic
and time filters, salvaging truncated files and (optionally) skipping damaged chunks."""

from __future__ import annotations

import heapq
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from mce_irl_ros.io.bag.cdr import deserializer_for
from mce_irl_ros.io.bag.errors import (
    BagCorruptError,
    BagFileMissingError,
    BagMetadataError,
    BagNotFoundError,
    BagTruncatedError,
    BagWarning,
    MessageDefinitionError,
    MessageTooLargeError,
    UnknownMessageTypeError,
)
from mce_irl_ros.io.bag.format import (
    DEFAULT_MAX_CHUNK_SIZE,
    DEFAULT_MAX_MESSAGE_SIZE,
    METADATA_FILE,
    STATUS_KEY,
    _file_sort_key,
    _load_metadata,
    _parse_qos_field,
)
from mce_irl_ros.io.bag.msgtypes import _import_message, normalize_type
from mce_irl_ros.io.bag.safe_open import NotRegularFileError, fingerprint
from mce_irl_ros.io.bag.scan import _Chan, _ChunkRef, _FileScan


class RawMessage(NamedTuple):
    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


class Message(NamedTuple):
    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


# --------------------------------------------------------------------------- BagReader


@dataclass
class TopicInfo:
    name: str
    type: str
    message_count: int
    qos: list = field(default_factory=list)
    type_description_hash: str = ""


def _same_type(msgtype: str) -> str:
    """``pkg/msg/Type`` for a metadata.yaml type (``pkg/Type`` allowed), as
    ``_FileScan.channel_type`` spells the files' types."""
    try:
        return normalize_type(msgtype)
    except ValueError:
        return msgtype


class BagReader:
    """Read a bag directory (or a lone .mcap file).

    ``strict=False`` (default): a truncated file gives a ``BagWarning`` and its intact chunks
    (plus complete records of a cut-off last chunk) are read; ``strict=True`` raises
    ``BagTruncatedError`` instead. A damaged chunk (CRC mismatch, ...) raises
    ``BagCorruptError`` naming the file and byte offset, unless ``skip_corrupt=True`` (then it
    is skipped with a warning). ``verify=True`` checks every chunk when opening.
    """

    def __init__(self, path: str | Path, *, strict: bool = False,
                 skip_corrupt: bool = False, verify: bool = False,
                 max_message_size: int = DEFAULT_MAX_MESSAGE_SIZE,
                 max_chunk_size: int = DEFAULT_MAX_CHUNK_SIZE, warn: bool = True,
                 missing_ok: bool = False):
        self.path = Path(path)
        self.strict = strict
        self.skip_corrupt = skip_corrupt
        self.max_message_size = int(max_message_size)
        self.warn = warn
        self.metadata: dict | None = None
        self.metadata_problem: str | None = None
        self.missing_files: list[str] = []
        self.notes: list[str] = []
        self.duplicates: list[tuple[str, str]] = []   # (skipped copy, the file it copies)
        #: damaged chunks skipped (skip_corrupt=True): (file, byte offset) -> messages the
        #: chunk's index says it held (0 where unknown); found when opening or while reading
        self.skipped_chunks: dict[tuple[str, int], int] = {}
        self._scans: list[_FileScan] = []
        try:
            self._open(missing_ok=missing_ok, max_chunk_size=max_chunk_size, verify=verify)
        except BaseException:
            self.close()
            raise

    def _note(self, msg: str) -> None:
        self.notes.append(msg)
        if self.warn:
            warnings.warn(msg, BagWarning, stacklevel=4)

    def _drop_copies(self, kept: list[Path], candidates: list[Path]) -> list[Path]:
        """``candidates`` less the copies (same size and same first / last 64 KiB, see
        :func:`fingerprint`) of a file in ``kept`` or of an earlier candidate; each copy
        skipped is noted naming both files. A candidate that is not a regular file (FIFO,
        device, symlink loop) raises :class:`NotRegularFileError` naming it."""
        if not candidates:
            return []
        seen: dict[tuple[int, str], Path] = {}
        for f in kept:
            seen.setdefault(fingerprint(f), f)
        out = []
        for f in candidates:
            try:
                fp = fingerprint(f)
            except FileNotFoundError:  # a dangling symlink, or removed since the listing
                self._note(f"{f}: cannot be opened (dangling symlink?): skipped")
                continue
            if fp in seen:
                self.duplicates.append((f.name, seen[fp].name))
                self._note(f"{f}: a copy of {seen[fp]} (same size and content hash), not listed "
                           f"in {METADATA_FILE}: skipped")
                continue
            seen[fp] = f
            out.append(f)
        return out

    def _open(self, *, missing_ok: bool, max_chunk_size: int, verify: bool) -> None:
        p = self.path
        if not p.exists() and os.path.lexists(p):
            raise NotRegularFileError(f"{p}: a symlink loop or dangling symlink (refused)",
                                      file=p)
        if not p.exists():
            raise BagNotFoundError(f"bag not found: {p}", file=p)
        if p.is_dir():
            mcaps = sorted(p.glob("*.mcap"), key=_file_sort_key)
            try:
                self.metadata = _load_metadata(p)
            except BagMetadataError as exc:
                self.metadata_problem = str(exc)
                if not mcaps:
                    raise BagMetadataError(f"{exc}; and no .mcap files in {p}", file=p) from None
                self._note(f"{exc}; falling back to scanning {len(mcaps)} .mcap file(s)")
                files = self._drop_copies([], mcaps)
            else:
                names = [Path(r).name for r in self.metadata["relative_file_paths"]]
                files = []
                for n in names:
                    f = p / n
                    if f.is_file():
                        files.append(f)
                    elif os.path.lexists(f):  # a FIFO, device, directory or symlink loop
                        raise NotRegularFileError(f"{f}: listed in {METADATA_FILE} but not a "
                                                  "regular file (refused)", file=f)
                    else:
                        self.missing_files.append(n)
                if self.missing_files:
                    msg = f"{p / METADATA_FILE} lists files that are missing: {self.missing_files}"
                    if not missing_ok:
                        raise BagFileMissingError(msg, file=p)
                    self._note(msg)
                extra = self._drop_copies(files, [f for f in mcaps if f.name not in names])
                if extra:
                    self._note(f"{p}: .mcap files not listed in metadata.yaml are read too: "
                               f"{[f.name for f in extra]}")
                    files += extra
                status = (self.metadata.get("custom_data") or {}).get(STATUS_KEY)
                if status == "incomplete":
                    self.metadata_problem = (f"{p / METADATA_FILE} is marked incomplete (the "
                                             "writer did not close the bag)")
        else:
            files = [p]
        for f in files:
            scan = _FileScan(f, max_chunk_size=max_chunk_size)
            self._scans.append(scan)
            need_parse = verify or not scan.complete or scan.stats_counts is None \
                or bool(scan.corrupt)
            if need_parse:
                scan.parse_all(skip_corrupt=True)
            if scan.truncated_at is not None:
                lg = scan.last_good_chunk
                msg = (f"{f}: truncated at byte {scan.size} (no MCAP footer; "
                       + (f"last intact chunk at byte offset {lg.offset}..{lg.end}"
                          if lg else "no intact chunk")
                       + f"); {scan.message_count} messages recoverable"
                       + (f" ({scan.partial_messages} from the cut-off last chunk)"
                          if scan.partial_messages else "")
                       + "; run bag_repair to rewrite it")
                if self.strict:
                    raise BagTruncatedError(msg, file=f, offset=scan.truncated_at,
                                            last_good_chunk_offset=lg.offset if lg else None,
                                            last_good_chunk_end=lg.end if lg else None)
                self._note(msg)
            if scan.corrupt:
                off, what = scan.corrupt[0]
                msg = f"{f}: corrupt at byte offset {off}: {what}"
                if len(scan.corrupt) > 1:
                    msg += f" (and {len(scan.corrupt) - 1} more damaged record(s))"
                if not self.skip_corrupt:
                    raise BagCorruptError(msg, file=f, offset=off)
                for c in scan.chunks:
                    if c.status == "corrupt":
                        self.skipped_chunks[(str(f), c.offset)] = c.indexed_count
                self._note(msg + "; skipping the damaged data")
        # topics
        self.topics: dict[str, TopicInfo] = {}
        meta_topics = {}
        if self.metadata:
            for t in self.metadata.get("topics_with_message_count") or []:
                tm = t["topic_metadata"]
                meta_topics[tm["name"]] = tm
        for name, tm in meta_topics.items():
            self.topics[name] = TopicInfo(name, tm["type"], 0,
                                          _parse_qos_field(tm.get("offered_qos_profiles")),
                                          str(tm.get("type_description_hash") or ""))
        for scan in self._scans:
            for cid, n in scan.count_by_channel().items():
                ch = scan.channels.get(cid)
                if ch is None:
                    continue
                self._topic_for(scan, cid, ch).message_count += n
            for cid, ch in scan.channels.items():
                self._topic_for(scan, cid, ch)

    def _topic_for(self, scan: _FileScan, cid: int, ch: _Chan) -> TopicInfo:
        t = self.topics.get(ch.topic)
        ctype = scan.channel_type(cid)
        if t is not None and ctype and _same_type(t.type) != ctype:
            # metadata.yaml (or another file) says otherwise: the messages are decoded by
            # their file's schema, so the topic's type is that one (found by the fuzzer: a
            # metadata.yaml calling /action an EpisodeEvent made bag.info read Actions as
            # EpisodeEvents: AttributeError)
            self._note(f"{scan.path}: topic {ch.topic} is {ctype} in this file, not {t.type} "
                       "(the file's type is used)")
            t.type = ctype
        if t is None:
            qos: list = []
            try:
                qos = _parse_qos_field(ch.metadata.get("offered_qos_profiles"))
            except (ValueError, yaml.YAMLError):
                pass
            t = self.topics[ch.topic] = TopicInfo(ch.topic, scan.channel_type(cid), 0, qos,
                                                  ch.metadata.get("topic_type_hash", ""))
        return t

    # ---- properties
    @property
    def files(self) -> list[Path]:
        return [s.path for s in self._scans]

    @property
    def message_count(self) -> int:
        return sum(s.message_count for s in self._scans)

    @property
    def complete(self) -> bool:
        return (all(s.complete and not s.corrupt for s in self._scans)
                and not self.missing_files and (self.path.is_file() or (
                    self.metadata is not None and self.metadata_problem is None)))

    # ---- iteration
    def __iter__(self) -> Iterator[RawMessage]:
        return self.raw_messages()

    def _chunk(self, scan: _FileScan, c: _ChunkRef) -> tuple[bytes, list] | None:
        """One chunk's ``(data, records)``; a damaged one raises, or with ``skip_corrupt`` is
        marked, noted and skipped (None)."""
        try:
            return scan.chunk_records(c)
        except BagCorruptError as exc:
            c.status = "corrupt"
            if not self.skip_corrupt:
                raise
            self.skipped_chunks[(str(scan.path), c.offset)] = c.indexed_count
            self._note(f"{exc}; skipping it")
            return None

    def raw_messages(self, topics: Iterable[str] | None = None, *,
                     start_ns: int | None = None,
                     end_ns: int | None = None) -> Iterator[RawMessage]:
        """Yield ``RawMessage(topic, msgtype, log_time_ns, data)`` in log-time order across all
        files (ties: file order, then write order). ``start_ns`` inclusive, ``end_ns``
        exclusive."""
        want = set(topics) if topics is not None else None
        if isinstance(topics, str):
            want = {topics}
        order: list[tuple[int, int, int, _FileScan, _ChunkRef]] = []
        for fi, scan in enumerate(self._scans):
            for c in scan.chunks:
                if c.status == "corrupt" or (c.counts is not None and not c.counts):
                    continue
                if end_ns is not None and c.start_time >= end_ns and not c.partial:
                    continue
                if start_ns is not None and c.end_time < start_ns and not c.partial:
                    continue
                order.append((c.start_time, fi, c.offset, scan, c))
        order.sort(key=lambda x: (x[0], x[1], x[2]))
        maxsize = self.max_message_size
        heap: list[tuple[int, int, int]] = []
        loaded: dict[int, tuple[_FileScan, bytes, list, dict]] = {}
        ci = 0
        seq = 0
        type_cache: dict[tuple[int, int], tuple[str, str] | None] = {}
        while heap or ci < len(order):
            if ci < len(order) and (not heap or order[ci][0] <= heap[0][0]):
                _, fi, _, scan, c = order[ci]
                ci += 1
                got = self._chunk(scan, c)
                if got is None:
                    continue
                data, msgs = got
                msgs.sort(key=lambda m: m[0])
                if msgs:
                    loaded[seq] = (scan, data, msgs, {"fi": fi, "chunk": c})
                    heapq.heappush(heap, (msgs[0][0], seq, 0))
                    seq += 1
                continue
            lt, key, i = heap[0]
            scan, data, msgs, extra = loaded[key]
            if i + 1 < len(msgs):
                heapq.heapreplace(heap, (msgs[i + 1][0], key, i + 1))
            else:
                heapq.heappop(heap)
                del loaded[key]
            if start_ns is not None and lt < start_ns:
                continue
            if end_ns is not None and lt >= end_ns:
                continue
            _, cid, s, e = msgs[i]
            tkey = (extra["fi"], cid)
            tt = type_cache.get(tkey, False)
            if tt is False:
                ch = scan.channels.get(cid)
                if ch is None:
                    tt = None
                    self._note(f"{scan.path}: message for unknown channel id {cid} skipped")
                else:
                    mt = scan.channel_type(cid) or (
                        self.topics[ch.topic].type if ch.topic in self.topics else "")
                    tt = (ch.topic, mt)
                type_cache[tkey] = tt
            if tt is None or (want is not None and tt[0] not in want):
                continue
            if e - s > maxsize:
                c = extra["chunk"]
                raise MessageTooLargeError(
                    f"{scan.path}: message on {tt[0]} in chunk at byte offset {c.offset} is "
                    f"{e - s} bytes, over max_message_size={maxsize}", file=scan.path,
                    offset=c.offset)
            yield RawMessage(tt[0], tt[1], lt, data[s:e])

    def messages(self, topics: Iterable[str] | None = None, *,
                 start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[Message]:
        """Like ``raw_messages`` but deserialised (without rclpy) into the generated message
        classes (``Message(..., msg)``). Raises
        ``UnknownMessageTypeError`` up front if a selected topic's type cannot be imported."""
        want = {topics} if isinstance(topics, str) else (set(topics) if topics is not None
                                                         else None)
        classes: dict[str, type] = {}
        for name, t in self.topics.items():
            if want is not None and name not in want:
                continue
            if not t.message_count:
                continue
            try:
                classes[t.type] = _import_message(t.type)
            except UnknownMessageTypeError as exc:
                raise UnknownMessageTypeError(f"{self.path}: topic {name}: {exc}",
                                              file=self.path) from None
        decoders: dict[type, Any] = {}
        for m in self.raw_messages(want, start_ns=start_ns, end_ns=end_ns):
            cls = classes.get(m.msgtype)
            if cls is None:
                try:
                    cls = classes[m.msgtype] = _import_message(m.msgtype)
                except UnknownMessageTypeError as exc:
                    raise UnknownMessageTypeError(f"{self.path}: topic {m.topic}: {exc}",
                                                  file=self.path) from None
            dec = decoders.get(cls)
            if dec is None:
                try:
                    dec = decoders[cls] = deserializer_for(cls)
                except MessageDefinitionError as exc:
                    raise UnknownMessageTypeError(f"{self.path}: topic {m.topic}: {exc}",
                                                  file=self.path) from None
            try:
                msg = dec(m.data)
            except Exception as exc:
                raise BagCorruptError(f"{self.path}: cannot deserialise {m.msgtype} message on "
                                      f"{m.topic} at log time {m.log_time_ns}: {exc}",
                                      file=self.path) from None
            yield Message(m.topic, m.msgtype, m.log_time_ns, msg)

    def last_messages(self, topics: Iterable[str] | None = None) -> dict[str, RawMessage]:
        """The newest message (by log time; ties: the later one written) of each topic, as
        ``{topic: RawMessage}``; topics without messages are left out. Reads chunks from
        the end of the bag backwards and stops once no older chunk can hold a newer message,
        so on a long bag it touches only the last chunks (a restarted recorder asks this of
        the bag it appends to)."""
        want = {topics} if isinstance(topics, str) else (set(topics) if topics is not None
                                                         else None)
        refs = []
        for fi, scan in enumerate(self._scans):
            for c in scan.chunks:
                if c.status == "corrupt" or (c.counts is not None and not c.counts):
                    continue
                refs.append((c.end_time, fi, c.offset, scan, c))
        refs.sort(key=lambda x: (x[0], x[1], x[2]), reverse=True)
        best: dict[str, tuple[tuple[int, int, int, int], RawMessage]] = {}
        present = {n for n, t in self.topics.items() if t.message_count} or None
        if want is not None and present is not None:
            present &= want
        for end_time, fi, off, scan, c in refs:
            if best and (present is None or present <= set(best)) and \
                    end_time < min(k[0] for k, _ in best.values()) and not c.partial:
                break
            got = self._chunk(scan, c)
            if got is None:
                continue
            data, msgs = got
            for i, (lt, cid, s, e) in enumerate(msgs):
                ch = scan.channels.get(cid)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                key = (lt, fi, off, i)
                old = best.get(ch.topic)
                if old is None or key > old[0]:
                    mt = scan.channel_type(cid) or (
                        self.topics[ch.topic].type if ch.topic in self.topics else "")
                    best[ch.topic] = (key, RawMessage(ch.topic, mt, lt, data[s:e]))
        return {t: m for t, (_, m) in best.items()}

    def close(self) -> None:
        for s in self._scans:
            s.close()
        self._scans_closed = True

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
