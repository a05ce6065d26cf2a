"""Scanning one MCAP file by walking its records (never trusting one index): schemas, channels,
chunks (CRC-checked, decompressed with size limits), a truncated tail or a damaged record
located by byte offset, the summary used to find chunks after damage."""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mce_irl_ros.io.bag.errors import BagCorruptError, BagError, BagFormatError
from mce_irl_ros.io.bag.format import (
    _FOOTER_LEN,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
)
from mce_irl_ros.io.bag.msgtypes import normalize_type
from mce_irl_ros.io.bag.safe_open import open_regular


@dataclass
class _Chan:
    topic: str
    encoding: str
    schema_id: int
    metadata: dict


@dataclass
class _ChunkRef:
    offset: int          # record start (opcode byte)
    end: int             # one past the record (or EOF for a partial chunk)
    start_time: int
    end_time: int
    usize: int
    crc: int
    compression: str
    data_off: int
    data_len: int
    partial: bool = False
    loose: bool = False  # top-level (unchunked) message records
    indexed_count: int = 0
    status: str = "unchecked"   # unchecked | ok | corrupt | partial
    problem: str | None = None
    counts: dict | None = None  # channel id -> messages (after parsing)


def _rd_str(buf: Any, pos: int, limit: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    if pos + n > limit:
        raise ValueError("string runs past record end")
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def _rd_map(buf: Any, pos: int, limit: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    end = pos + n
    if end > limit:
        raise ValueError("map runs past record end")
    out = {}
    while pos < end:
        k, pos = _rd_str(buf, pos, end)
        v, pos = _rd_str(buf, pos, end)
        out[k] = v
    return out, end


def _parse_schema(buf: Any, body: int, end: int) -> tuple[int, tuple[str, str, bytes]]:
    (sid,) = struct.unpack_from("<H", buf, body)
    name, p = _rd_str(buf, body + 2, end)
    enc, p = _rd_str(buf, p, end)
    (n,) = struct.unpack_from("<I", buf, p)
    if p + 4 + n > end:
        raise ValueError("schema data runs past record end")
    return sid, (name, enc, bytes(buf[p + 4:p + 4 + n]))


def _parse_channel(buf: Any, body: int, end: int) -> tuple[int, _Chan]:
    cid, sid = struct.unpack_from("<HH", buf, body)
    topic, p = _rd_str(buf, body + 4, end)
    enc, p = _rd_str(buf, p, end)
    md, p = _rd_map(buf, p, end)
    return cid, _Chan(topic, enc, sid, md)


class _FileScan:
    """Structure of one MCAP file found by walking its records (never trusting one index)."""

    def __init__(self, path: Path, *, max_chunk_size: int):
        self.path = path
        self.max_chunk_size = max_chunk_size
        self.fh = os.fdopen(open_regular(path), "rb")  # FIFOs, devices, loops refused
        self.size = os.fstat(self.fh.fileno()).st_size
        self.mm: Any = (mmap.mmap(self.fh.fileno(), 0, access=mmap.ACCESS_READ)
                        if self.size else b"")
        self.profile = ""
        self.library = ""
        self.has_footer = False
        self.complete = False
        self.chunks: list[_ChunkRef] = []
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, _Chan] = {}
        self.stats_counts: dict[int, int] | None = None
        self.stats_total: int | None = None
        self.truncated_at: int | None = None
        self.problems: list[str] = []
        self.corrupt: list[tuple[int, str]] = []
        self.parsed = False
        try:
            self._walk()
        except BaseException:
            self.close()
            raise

    # -- helpers
    def close(self) -> None:
        if hasattr(self.mm, "close"):
            self.mm.close()
        self.fh.close()

    def _corrupt(self, offset: int, what: str) -> None:
        self.corrupt.append((offset, what))
        self.problems.append(f"corrupt at byte offset {offset}: {what}")

    @property
    def last_good_chunk(self) -> _ChunkRef | None:
        good = [c for c in self.chunks if not c.partial and not c.loose
                and c.status in ("ok", "unchecked")]
        return good[-1] if good else None

    def _footer(self) -> tuple[int, int, int] | None:
        s = self.size
        if s < 8 + _FOOTER_LEN + 8 or self.mm[s - 8:s] != MAGIC:
            return None
        fo = s - 8 - _FOOTER_LEN
        op, ln = struct.unpack_from("<BQ", self.mm, fo)
        if op != OP_FOOTER or ln != 20:
            return None
        return struct.unpack_from("<QQI", self.mm, fo + 9)

    # -- walk
    def _walk(self) -> None:
        mm, size = self.mm, self.size
        if size < 8:
            if bytes(mm[:size]) == MAGIC[:size]:
                self.truncated_at = size
                self.problems.append(f"truncated: only {size} bytes, no MCAP header")
                return
            raise BagFormatError(f"{self.path}: not an MCAP file (bad magic)", file=self.path,
                                 offset=0)
        if mm[:8] != MAGIC:
            raise BagFormatError(f"{self.path}: not an MCAP file (bad magic)", file=self.path,
                                 offset=0)
        footer = self._footer()
        self.has_footer = footer is not None
        loose: _ChunkRef | None = None
        pos = 8
        unpack = struct.unpack_from
        while True:
            if pos >= size:
                self._truncated(pos, "file ends without MCAP footer")
                break
            if size - pos < 9:
                self._truncated(pos, f"partial record header at byte offset {pos}")
                break
            op, ln = unpack("<BQ", mm, pos)
            body = pos + 9
            end = body + ln
            if op == 0 or end > size:
                if not self.has_footer:
                    if op == 0:
                        self._truncated(pos, f"unreadable data (opcode 0x00, e.g. a zero-filled "
                                             f"tail) from byte offset {pos}")
                        break
                    if op == OP_CHUNK:
                        self._partial_chunk(pos, body, end)
                    self._truncated(pos, f"record (opcode 0x{op:02x}) at byte offset {pos} "
                                         f"needs {ln} bytes, only {size - body} present")
                else:
                    what = ("invalid opcode 0x00" if op == 0 else
                            f"record (opcode 0x{op:02x}) claims length {ln}, past end of file")
                    self._corrupt(pos, what)
                    self._recover_from_summary(pos, footer)
                break
            if op != OP_MESSAGE and loose is not None:
                loose = None
            try:
                if op == OP_CHUNK:
                    st, en, usize, crc = unpack("<QQQI", mm, body)
                    comp, p = _rd_str(mm, body + 28, end)
                    (rlen,) = unpack("<Q", mm, p)
                    if p + 8 + rlen != end:
                        raise ValueError("chunk records length does not match record length")
                    self.chunks.append(_ChunkRef(pos, end, st, en, usize, crc, comp, p + 8, rlen))
                elif op == OP_MESSAGE:
                    (lt,) = unpack("<Q", mm, body + 6)
                    if loose is None:
                        loose = _ChunkRef(pos, end, lt, lt, 0, 0, "", pos, 0, loose=True)
                        self.chunks.append(loose)
                    loose.end = end
                    loose.data_len = end - loose.data_off
                    loose.usize = loose.data_len
                    loose.start_time = min(loose.start_time, lt)
                    loose.end_time = max(loose.end_time, lt)
                elif op == OP_MESSAGE_INDEX:
                    if self.chunks and not self.chunks[-1].loose:
                        (alen,) = unpack("<I", mm, body + 2)
                        self.chunks[-1].indexed_count += alen // 16
                elif op == OP_SCHEMA:
                    sid, sch = _parse_schema(mm, body, end)
                    self.schemas[sid] = sch
                elif op == OP_CHANNEL:
                    cid, ch = _parse_channel(mm, body, end)
                    self.channels[cid] = ch
                elif op == OP_HEADER:
                    self.profile, p = _rd_str(mm, body, end)
                    self.library, _ = _rd_str(mm, p, end)
                elif op == OP_STATISTICS:
                    (total,) = unpack("<Q", mm, body)
                    cm, _ = _rd_map_u16_u64(mm, body + 42, end)
                    self.stats_total, self.stats_counts = total, cm
                elif op == OP_FOOTER:
                    if end + 8 == size and mm[end:end + 8] == MAGIC:
                        self.complete = True
                    elif end + 8 > size and bytes(mm[end:size]) == MAGIC[:size - end]:
                        self._truncated(size, "file ends inside the closing MCAP magic")
                    else:
                        self._corrupt(pos, "footer is not at the end of the file")
                    break
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                self._corrupt(pos, f"malformed record (opcode 0x{op:02x}): {exc}")
                if self.has_footer:
                    self._recover_from_summary(pos, footer)
                    break
                # no footer: the record is complete but garbled; skip it by its length
            pos = end

    def _truncated(self, pos: int, what: str) -> None:
        self.truncated_at = pos
        self.problems.append(f"truncated: {what}")

    def _partial_chunk(self, pos: int, body: int, end: int) -> None:
        """Header of the last chunk is on disk but its records are cut off."""
        mm, size = self.mm, self.size
        try:
            st, en, usize, crc = struct.unpack_from("<QQQI", mm, body)
            comp, p = _rd_str(mm, body + 28, size)
            if p + 8 > size:
                return
            (rlen,) = struct.unpack_from("<Q", mm, p)
            if p + 8 + rlen != end:
                return
        except (ValueError, struct.error, UnicodeDecodeError):
            return
        self.chunks.append(_ChunkRef(pos, size, st, en, usize, crc, comp, p + 8,
                                     size - (p + 8), partial=True))

    def _recover_from_summary(self, bad_pos: int, footer: tuple | None) -> None:
        """The data section is damaged at ``bad_pos`` but the footer is intact: locate the
        remaining chunks through the summary's chunk indexes."""
        if footer is None:
            return
        summary_start, _, summary_crc = footer
        fo = self.size - 8 - _FOOTER_LEN
        if not summary_start or summary_start >= fo:
            return
        mm = self.mm
        if summary_crc and zlib.crc32(mm[summary_start:fo + 9 + 16]) != summary_crc:
            self.problems.append("summary section CRC mismatch; cannot locate later chunks")
            return
        pos = summary_start
        found = []
        try:
            while pos < fo:
                op, ln = struct.unpack_from("<BQ", mm, pos)
                body, end = pos + 9, pos + 9 + ln
                if end > fo:
                    break
                if op == OP_CHUNK_INDEX:
                    (off, length) = struct.unpack_from("<QQ", mm, body + 16)
                    found.append((off, length))
                elif op == OP_SCHEMA:
                    sid, sch = _parse_schema(mm, body, end)
                    self.schemas.setdefault(sid, sch)
                elif op == OP_CHANNEL:
                    cid, ch = _parse_channel(mm, body, end)
                    self.channels.setdefault(cid, ch)
                elif op == OP_STATISTICS:
                    (total,) = struct.unpack_from("<Q", mm, body)
                    cm, _ = _rd_map_u16_u64(mm, body + 42, end)
                    self.stats_total, self.stats_counts = total, cm
                pos = end
        except (ValueError, struct.error, UnicodeDecodeError):
            pass
        known = {c.offset for c in self.chunks}
        for off, length in found:
            if off <= bad_pos or off in known or off + length > self.size:
                continue
            try:
                op, ln = struct.unpack_from("<BQ", mm, off)
                if op != OP_CHUNK or ln + 9 != length:
                    self._corrupt(off, "chunk index points at a damaged chunk header")
                    continue
                body = off + 9
                st, en, usize, crc = struct.unpack_from("<QQQI", mm, body)
                comp, p = _rd_str(mm, body + 28, off + length)
                (rlen,) = struct.unpack_from("<Q", mm, p)
                if p + 8 + rlen != off + length:
                    raise ValueError("bad records length")
                self.chunks.append(_ChunkRef(off, off + length, st, en, usize, crc, comp, p + 8,
                                             rlen))
            except (ValueError, struct.error, UnicodeDecodeError):
                self._corrupt(off, "damaged chunk header")
        self.chunks.sort(key=lambda c: c.offset)

    # -- chunk contents
    def chunk_data(self, c: _ChunkRef) -> bytes:
        """Decompressed records of a chunk; raises BagCorruptError on any damage."""
        where = f"{self.path}: chunk at byte offset {c.offset}"
        if not c.partial and c.usize > self.max_chunk_size:
            raise BagCorruptError(f"{where} claims {c.usize} uncompressed bytes, over the limit "
                                  f"of {self.max_chunk_size}", file=self.path, offset=c.offset)
        raw = self.mm[c.data_off:c.data_off + c.data_len]
        try:
            if c.compression == "":
                data = raw
            elif c.compression == "zstd":
                import zstandard

                if c.partial:
                    data = zstandard.ZstdDecompressor().decompressobj().decompress(raw)
                else:
                    data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=c.usize)
            elif c.compression == "lz4":
                import lz4.frame

                d = lz4.frame.LZ4FrameDecompressor()
                data = d.decompress(raw, max_length=-1 if c.partial else c.usize)
            else:
                raise BagFormatError(f"{where}: unsupported chunk compression {c.compression!r}",
                                     file=self.path, offset=c.offset)
        except BagError:
            raise
        except Exception as exc:  # zstd / lz4 errors on damaged data
            raise BagCorruptError(f"{where}: cannot decompress {c.compression} data ({exc})",
                                  file=self.path, offset=c.offset) from None
        if not c.partial and not c.loose:
            if len(data) != c.usize:
                raise BagCorruptError(f"{where}: decompressed to {len(data)} bytes, header says "
                                      f"{c.usize}", file=self.path, offset=c.offset)
            if c.crc:
                actual = zlib.crc32(data)
                if actual != c.crc:
                    raise BagCorruptError(
                        f"{where}: CRC mismatch (stored 0x{c.crc:08x}, computed 0x{actual:08x}); "
                        f"the chunk's {c.indexed_count or 'unknown number of'} messages are "
                        "damaged", file=self.path, offset=c.offset)
        return data

    def chunk_records(self, c: _ChunkRef) -> tuple[bytes, list[tuple[int, int, int, int]]]:
        """(data, [(log_time, channel_id, payload_start, payload_end)]) in file order."""
        data = self.chunk_data(c)
        msgs: list[tuple[int, int, int, int]] = []
        unpack = struct.unpack_from
        n = len(data)
        pos = 0
        tolerant = c.partial
        while pos < n:
            if n - pos < 9:
                if tolerant:
                    break
                raise BagCorruptError(f"{self.path}: chunk at byte offset {c.offset}: trailing "
                                      f"garbage", file=self.path, offset=c.offset)
            op, ln = unpack("<BQ", data, pos)
            body = pos + 9
            end = body + ln
            if end > n or op == 0:
                if tolerant:
                    break
                raise BagCorruptError(
                    f"{self.path}: chunk at byte offset {c.offset}: inner record at +{pos} "
                    f"is malformed", file=self.path, offset=c.offset)
            try:
                if op == OP_MESSAGE:
                    if ln < 22:
                        raise ValueError("message record too short")
                    cid, _seq, lt = unpack("<HIQ", data, body)
                    msgs.append((lt, cid, body + 22, end))
                elif op == OP_SCHEMA:
                    sid, sch = _parse_schema(data, body, end)
                    self.schemas.setdefault(sid, sch)
                elif op == OP_CHANNEL:
                    cid, ch = _parse_channel(data, body, end)
                    self.channels.setdefault(cid, ch)
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                if tolerant:
                    break
                raise BagCorruptError(f"{self.path}: chunk at byte offset {c.offset}: {exc}",
                                      file=self.path, offset=c.offset) from None
            pos = end
        return data, msgs

    def parse_all(self, skip_corrupt: bool) -> None:
        """Verify every chunk and count its messages per channel."""
        for c in self.chunks:
            if c.status == "corrupt" or c.counts is not None:
                continue
            try:
                _, msgs = self.chunk_records(c)
            except BagCorruptError as exc:
                c.status, c.problem = "corrupt", str(exc)
                self._corrupt(c.offset, str(exc).split(": ", 1)[-1])
                if not skip_corrupt:
                    raise
                continue
            counts: dict[int, int] = {}
            for _, cid, _, _ in msgs:
                counts[cid] = counts.get(cid, 0) + 1
            c.counts = counts
            if msgs:
                c.start_time = min(m[0] for m in msgs)
                c.end_time = max(m[0] for m in msgs)
            c.status = "partial" if c.partial else "ok"
        self.parsed = True

    # -- summaries
    def count_by_channel(self) -> dict[int, int]:
        if self.parsed or self.stats_counts is None:
            out: dict[int, int] = {}
            for c in self.chunks:
                for cid, n in (c.counts or {}).items():
                    out[cid] = out.get(cid, 0) + n
            return out
        return dict(self.stats_counts)

    @property
    def message_count(self) -> int:
        return sum(self.count_by_channel().values())

    def _good_chunks(self) -> list[_ChunkRef]:
        return [c for c in self.chunks if c.status != "corrupt"
                and (c.counts is None or sum(c.counts.values()))]

    @property
    def start_time(self) -> int | None:
        g = self._good_chunks()
        return min(c.start_time for c in g) if g and self.message_count else None

    @property
    def end_time(self) -> int | None:
        g = self._good_chunks()
        return max(c.end_time for c in g) if g and self.message_count else None

    @property
    def partial_messages(self) -> int:
        return sum(sum((c.counts or {}).values()) for c in self.chunks if c.partial)

    def channel_type(self, cid: int) -> str:
        ch = self.channels.get(cid)
        if ch is None:
            return ""
        sch = self.schemas.get(ch.schema_id)
        if sch is None:
            return ""
        try:
            return normalize_type(sch[0])
        except ValueError:
            return sch[0]


def _rd_map_u16_u64(buf: Any, pos: int, limit: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    end = pos + n
    if end > limit or n % 10:
        raise ValueError("statistics channel map is malformed")
    out = {}
    while pos < end:
        cid, cnt = struct.unpack_from("<HQ", buf, pos)
        out[cid] = cnt
        pos += 10
    return out, end
