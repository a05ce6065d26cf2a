"""info(): a bag's summary from the files themselves (true counts, times, episodes, problems),
and format_info(), its text table (the console entry is mce_irl_ros.cli.bag_tools)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mce_irl_ros.io.bag.errors import BagError
from mce_irl_ros.io.bag.format import DEFAULT_MAX_MESSAGE_SIZE
from mce_irl_ros.io.bag.msgtypes import _import_message
from mce_irl_ros.io.bag.reader import BagReader, TopicInfo


@dataclass
class FileInfo:
    path: str
    size_bytes: int
    message_count: int
    start_time_ns: int | None
    end_time_ns: int | None
    complete: bool
    chunks: int
    problems: list[str] = field(default_factory=list)
    last_good_chunk_offset: int | None = None
    truncated_at: int | None = None
    partial_chunk_messages: int = 0


@dataclass
class BagInfo:
    path: str
    files: list[FileInfo]
    topics: list[TopicInfo]
    message_count: int
    start_time_ns: int | None
    end_time_ns: int | None
    duration_ns: int
    episodes: int | None
    complete: bool
    status: str
    problems: list[str] = field(default_factory=list)
    metadata_message_count: int | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


EPISODE_EVENT_TYPE = "mce_irl_interfaces/msg/EpisodeEvent"


def info(path: str | Path, *, verify: bool = False, count_episodes: bool = True,
         max_message_size: int = DEFAULT_MAX_MESSAGE_SIZE) -> BagInfo:
    """Summarise a bag (true counts from the files, not just metadata.yaml)."""
    with BagReader(path, strict=False, skip_corrupt=True, verify=verify, warn=False,
                   missing_ok=True, max_message_size=max_message_size) as r:
        problems: list[str] = list(r.notes)
        if r.metadata_problem and r.metadata_problem not in " ".join(problems):
            problems.append(r.metadata_problem)
        files = []
        for s in r._scans:
            lg = s.last_good_chunk
            files.append(FileInfo(
                path=str(s.path), size_bytes=s.size, message_count=s.message_count,
                start_time_ns=s.start_time, end_time_ns=s.end_time,
                complete=s.complete and not s.corrupt,
                chunks=len([c for c in s.chunks if not c.loose]),
                problems=list(s.problems),
                last_good_chunk_offset=lg.offset if lg else None,
                truncated_at=s.truncated_at, partial_chunk_messages=s.partial_messages))
        starts = [f.start_time_ns for f in files if f.start_time_ns is not None]
        ends = [f.end_time_ns for f in files if f.end_time_ns is not None]
        t0 = min(starts) if starts else None
        t1 = max(ends) if ends else None
        meta_count = None
        if r.metadata is not None:
            try:
                meta_count = int(r.metadata.get("message_count"))
            except (TypeError, ValueError, OverflowError):   # OverflowError: .inf
                meta_count = None
        total = r.message_count
        if meta_count is not None and meta_count != total and r.metadata_problem is None:
            problems.append(f"metadata.yaml says {meta_count} messages, files hold {total}")
        episodes: int | None = None
        ep_topics = [t.name for t in r.topics.values() if t.type == EPISODE_EVENT_TYPE]
        if ep_topics and count_episodes:
            try:
                cls = _import_message(EPISODE_EVENT_TYPE)
                ends_codes = {int(cls.END), int(cls.TRUNCATED)}
                episodes = sum(1 for m in r.messages(ep_topics)   # a topic's files may differ
                               if m.msgtype == EPISODE_EVENT_TYPE
                               and int(m.msg.event) in ends_codes)
            except BagError as exc:
                problems.append(f"episodes not counted: {exc}")
        complete = r.complete and not problems
        status = "complete" if complete else "incomplete"
        if any(s.corrupt for s in r._scans):
            status = "corrupt"
        return BagInfo(
            path=str(r.path), files=files,
            topics=sorted(r.topics.values(), key=lambda t: t.name), message_count=total,
            start_time_ns=t0, end_time_ns=t1, duration_ns=(t1 - t0) if t0 is not None else 0,
            episodes=episodes, complete=complete, status=status, problems=problems,
            metadata_message_count=meta_count)


def _fmt_time(ns: int | None) -> str:
    if ns is None:
        return "-"
    dt = datetime.fromtimestamp(ns / 1e9, tz=UTC)
    return f"{dt:%Y-%m-%d %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns / 1e9:.9f})"


def _fmt_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return str(n)


def format_info(bi: BagInfo) -> str:
    lines = [
        f"Bag:        {bi.path}",
        f"Status:     {bi.status}",
        f"Messages:   {bi.message_count}"
        + (f" (metadata.yaml says {bi.metadata_message_count})"
           if bi.metadata_message_count not in (None, bi.message_count) else ""),
        f"Start:      {_fmt_time(bi.start_time_ns)}",
        f"End:        {_fmt_time(bi.end_time_ns)}",
        f"Duration:   {bi.duration_ns / 1e9:.3f} s",
        f"Episodes:   {'-' if bi.episodes is None else bi.episodes}",
        f"Files:      {len(bi.files)}",
    ]
    for f in bi.files:
        state = "complete" if f.complete else "INCOMPLETE"
        lines.append(f"  {Path(f.path).name:<32} {_fmt_size(f.size_bytes):>10} "
                     f"{f.message_count:>9} msgs  {f.chunks:>5} chunks  {state}")
        for p in f.problems:
            lines.append(f"      ! {p}")
    rows = [(t.name, t.type, str(t.message_count)) for t in bi.topics]
    w0 = max([len("Topic")] + [len(r[0]) for r in rows])
    w1 = max([len("Type")] + [len(r[1]) for r in rows])
    lines.append(f"Topics:     {len(rows)}")
    lines.append(f"  {'Topic':<{w0}}  {'Type':<{w1}}  {'Count':>9}")
    for r in rows:
        lines.append(f"  {r[0]:<{w0}}  {r[1]:<{w1}}  {r[2]:>9}")
    for p in bi.problems:
        lines.append(f"! {p}")
    return "\n".join(lines)
