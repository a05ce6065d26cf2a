"""repair(): rebuild a readable bag from a truncated / killed / damaged one (every intact chunk
kept, the complete records of a cut-off chunk salvaged, metadata.yaml rewritten with true
counts). The console entry is mce_irl_ros.cli.bag_tools."""

from __future__ import annotations

import os
import shutil
import struct
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mce_irl_ros.io.bag.errors import (
    BagCorruptError,
    BagError,
    BagExistsError,
    BagMetadataError,
    BagNotFoundError,
    MessageDefinitionError,
)
from mce_irl_ros.io.bag.format import (
    DEFAULT_CHUNK_SIZE,
    MAX_METADATA_BYTES,
    METADATA_FILE,
    REPAIRED_KEY,
    STATUS_KEY,
    _FileMeta,
    _metadata_doc,
    _qos_yaml,
    _TopicMeta,
    _write_metadata,
    salvage_custom_data,
)
from mce_irl_ros.io.bag.mcap_file import _McapFile
from mce_irl_ros.io.bag.msgtypes import message_definition, type_description_hash
from mce_irl_ros.io.bag.reader import BagReader
from mce_irl_ros.io.bag.safe_open import read_regular
from mce_irl_ros.io.bag.scan import _ChunkRef, _FileScan
from mce_irl_ros.io.files import atomic_path, atomic_write_bytes


@dataclass
class FileRepair:
    path: str
    action: str                    # kept | rewritten | missing
    messages_salvaged: int = 0
    partial_chunk_messages: int = 0   # complete records recovered from a cut-off chunk
    chunks_intact: int = 0
    chunks_corrupt: int = 0
    messages_lost_known: int = 0      # from message indexes of corrupt chunks
    bytes_after_last_good_chunk: int = 0
    last_good_chunk_offset: int | None = None
    problems: list[str] = field(default_factory=list)
    backup: str | None = None


@dataclass
class RepairReport:
    path: str
    output: str
    files: list[FileRepair]
    message_count: int
    topics: dict
    metadata_message_count_before: int | None
    metadata_rewritten: bool
    metadata_backup: str | None = None        # in place: the old metadata.yaml kept here
    custom_data_salvaged: list[str] = field(default_factory=list)  # keys of a damaged one
    custom_data_lost: list[str] = field(default_factory=list)      # what could not be read

    @property
    def changed(self) -> bool:
        return self.metadata_rewritten or any(f.action != "kept" for f in self.files)

    def summary(self) -> str:
        lines = [f"repair {self.path} -> {self.output}"]
        for f in self.files:
            s = (f"  {Path(f.path).name}: {f.action}; {f.messages_salvaged} messages salvaged "
                 f"({f.chunks_intact} intact chunks")
            if f.partial_chunk_messages:
                s += f", {f.partial_chunk_messages} from a cut-off chunk"
            s += ")"
            if f.chunks_corrupt:
                s += f"; {f.chunks_corrupt} corrupt chunk(s) dropped"
                if f.messages_lost_known:
                    s += f" ({f.messages_lost_known} messages lost)"
            if f.bytes_after_last_good_chunk and f.action == "rewritten":
                s += (f"; {f.bytes_after_last_good_chunk} bytes after the last intact chunk"
                      + (f" (at byte offset {f.last_good_chunk_offset})"
                         if f.last_good_chunk_offset is not None else ""))
            if f.backup:
                s += f"; original kept as {Path(f.backup).name}"
            lines.append(s)
            for p in f.problems:
                lines.append(f"      ! {p}")
        lines.append(f"  total {self.message_count} messages in {len(self.topics)} topics")
        if self.metadata_message_count_before is not None:
            lost = self.metadata_message_count_before - self.message_count
            lines.append(f"  metadata.yaml said {self.metadata_message_count_before} messages"
                         + (f" (at least {lost} lost)" if lost > 0 else ""))
        if self.metadata_rewritten:
            lines.append("  metadata.yaml rewritten with true counts"
                         + (f"; the old one kept as {Path(self.metadata_backup).name}"
                            if self.metadata_backup else ""))
        if self.custom_data_salvaged:
            lines.append("  custom_data salvaged line by line from the damaged metadata.yaml: "
                         + ", ".join(self.custom_data_salvaged))
        for what in self.custom_data_lost:
            lines.append(f"      ! custom_data lost: {what}")
        return "\n".join(lines)


def _backup_name(p: Path) -> Path:
    cand = p.with_name(p.name + ".broken")
    k = 1
    while cand.exists():
        cand = p.with_name(f"{p.name}.broken.{k}")
        k += 1
    return cand


def repair(path: str | Path, output: str | Path | None = None, *,
           backup: bool = True, chunk_size: int = DEFAULT_CHUNK_SIZE,
           dry_run: bool = False) -> RepairReport:
    """Rebuild a readable bag from a truncated / killed / damaged one.

    Every message of every intact chunk is kept, plus the complete records at the start of a
    cut-off last chunk; damaged chunks are dropped. Broken files are rewritten with a proper
    summary and footer (the original is kept as ``<file>.broken`` unless ``backup=False``),
    and metadata.yaml is rewritten with the true counts. With ``output`` the repaired bag is
    written to a new directory and the input is left untouched.
    """
    src = Path(path)
    if not src.exists():
        raise BagNotFoundError(f"bag not found: {src}", file=src)
    lone = src.is_file()
    dst = Path(output) if output is not None else src
    in_place = output is None
    if not in_place:
        if dst.exists() and (not dst.is_dir() or any(dst.iterdir())):
            raise BagExistsError(f"output {dst} already exists", file=dst)
    reports: list[FileRepair] = []
    with BagReader(src, strict=False, skip_corrupt=True, warn=False, missing_ok=True,
                   verify=True) as r:
        meta_before = None
        if r.metadata is not None:
            try:
                meta_before = int(r.metadata.get("message_count"))
            except (TypeError, ValueError, OverflowError):   # OverflowError: .inf
                pass
        for name in r.missing_files:
            reports.append(FileRepair(str(src / name), "missing",
                                      problems=["listed in metadata.yaml but missing"]))
        if not in_place and not dry_run:
            if lone:
                dst.parent.mkdir(parents=True, exist_ok=True)
            else:
                dst.mkdir(parents=True, exist_ok=True)
        file_metas: list[_FileMeta] = []
        topic_counts: dict[str, int] = {}
        for scan in r._scans:
            good = [c for c in scan.chunks if c.status != "corrupt"]
            corrupt = [c for c in scan.chunks if c.status == "corrupt"]
            fr = FileRepair(
                str(scan.path), "kept",
                messages_salvaged=scan.message_count,
                partial_chunk_messages=scan.partial_messages,
                chunks_intact=len([c for c in good if not c.partial and not c.loose]),
                chunks_corrupt=len(corrupt),
                messages_lost_known=sum(c.indexed_count for c in corrupt),
                problems=list(scan.problems))
            lg = scan.last_good_chunk
            fr.last_good_chunk_offset = lg.offset if lg else None
            if scan.truncated_at is not None or scan.corrupt:
                fr.bytes_after_last_good_chunk = scan.size - (lg.end if lg else min(8, scan.size))
            broken = not scan.complete or bool(scan.corrupt)
            target = dst if lone else dst / scan.path.name
            if broken:
                fr.action = "rewritten"
            for cid, n in scan.count_by_channel().items():
                ch = scan.channels.get(cid)
                if ch is not None:
                    topic_counts[ch.topic] = topic_counts.get(ch.topic, 0) + n
            file_metas.append(_FileMeta(scan.path.name, scan.message_count, scan.start_time,
                                        scan.end_time))
            reports.append(fr)
            if dry_run:
                continue
            if broken:
                with atomic_path(target) as tmp:  # renamed over target once fully written
                    _rewrite_file(scan, good, tmp, chunk_size, r)
                    if in_place and backup:
                        b = _backup_name(scan.path)
                        os.replace(scan.path, b)  # keep the original under another name
                        fr.backup = str(b)
            elif not in_place:
                with atomic_path(target) as tmp, open(tmp, "wb") as out:
                    scan.fh.seek(0)  # the descriptor checked when scanning, not the path again
                    shutil.copyfileobj(scan.fh, out)
                shutil.copystat(scan.path, target, follow_symlinks=False)
        topics = []
        for name, t in r.topics.items():
            topics.append(_TopicMeta(name, t.type, list(t.qos), t.type_description_hash
                                     or _safe_hash(t.type), topic_counts.get(name, 0)))
        rewrite_meta = False
        meta_backup = None
        salvaged: list[str] = []
        lost: list[str] = []
        if not lone:
            custom = {}
            if r.metadata is not None:
                custom = {k: v for k, v in (r.metadata.get("custom_data") or {}).items()
                          if k != STATUS_KEY}
            elif os.path.lexists(src / METADATA_FILE):  # there but unreadable: salvage
                custom, lost = salvage_custom_data(src)
                custom.pop(STATUS_KEY, None)
                salvaged = sorted(custom)
            changed = [f for f in reports if f.action != "kept"]
            if changed or r.metadata_problem or r.metadata is None or meta_before != sum(
                    topic_counts.values()) or r.notes or not in_place:
                rewrite_meta = True
                if changed:
                    custom[REPAIRED_KEY] = (
                        f"{datetime.now(UTC):%Y-%m-%dT%H:%M:%SZ}: rewrote "
                        + ", ".join(Path(f.path).name for f in changed))
                if not dry_run:
                    if in_place:
                        meta_backup = _backup_metadata(src)
                    _write_metadata(dst, _metadata_doc(file_metas, topics, complete=True,
                                                       custom=custom))
    return RepairReport(str(src), str(dst), reports, sum(topic_counts.values()),
                        topic_counts, meta_before, rewrite_meta, meta_backup, salvaged, lost)


def _backup_metadata(bagdir: Path) -> str | None:
    """Keep the metadata.yaml about to be rewritten as ``metadata.yaml.bak`` (an atomic copy
    of a regular file's bytes; replaces an older .bak). None when there is none to keep."""
    path = bagdir / METADATA_FILE
    if not os.path.lexists(path):
        return None
    try:
        data = read_regular(path, MAX_METADATA_BYTES, what="metadata.yaml")
    except BagError as exc:
        raise BagMetadataError(f"{exc}; not rewriting it in place (use -o)", file=path) from None
    bak = path.with_name(METADATA_FILE + ".bak")
    atomic_write_bytes(bak, data)
    return str(bak)


def _safe_hash(msgtype: str) -> str:
    try:
        return type_description_hash(msgtype)
    except (ValueError, TypeError):
        return ""


def _rewrite_file(scan: _FileScan, chunks: list[_ChunkRef], out: Path, chunk_size: int,
                  reader: BagReader) -> None:
    f = _McapFile(out, chunk_size=chunk_size, compression=None)
    try:
        cmap: dict[int, int] = {}

        def channel(cid: int) -> int | None:
            if cid in cmap:
                return cmap[cid]
            ch = scan.channels.get(cid)
            if ch is None:
                return None
            sch = scan.schemas.get(ch.schema_id)
            mtype = scan.channel_type(cid) or (reader.topics[ch.topic].type
                                               if ch.topic in reader.topics else "")
            msgdef = sch[2].decode("utf-8", "replace") if sch else ""
            if not msgdef and mtype:
                try:
                    msgdef = message_definition(mtype)
                except (MessageDefinitionError, ValueError):
                    msgdef = ""
            md = dict(ch.metadata)
            if "offered_qos_profiles" not in md:
                t = reader.topics.get(ch.topic)
                md["offered_qos_profiles"] = _qos_yaml(list(t.qos)) if t else ""
            cmap[cid] = f.add_channel(ch.topic, mtype, msgdef, md)
            return cmap[cid]

        for c in chunks:
            try:
                data, msgs = scan.chunk_records(c)
            except BagCorruptError:
                continue
            for lt, cid, s, e in msgs:
                new = channel(cid)
                if new is None:
                    continue
                (pt,) = struct.unpack_from("<Q", data, s - 8)
                (sq,) = struct.unpack_from("<I", data, s - 20)
                f.writer.add_message(new, lt, data[s:e], pt, sq)
        # keep channels that had no salvaged messages (e.g. declared topics)
        for cid in list(scan.channels):
            channel(cid)
    finally:
        f.close(fsync=True)
