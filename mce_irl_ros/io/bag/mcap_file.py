"""One MCAP file written with the ``mcap`` library (ros2 profile): the low-level writer that
:class:`~mce_irl_ros.io.bag.writer.BagWriter` and :func:`~mce_irl_ros.io.bag.repair.repair`
stream records into (a streaming append, not an atomic file)."""

from __future__ import annotations

import os
from pathlib import Path

from mce_irl_ros.io.bag.format import _LIBRARY, ROS_DISTRO


class _McapFile:
    """One MCAP file written with the ``mcap`` library (ros2 profile)."""

    def __init__(self, path: Path, *, chunk_size: int, compression: str | None):
        from mcap.writer import CompressionType, Writer

        comp = {None: CompressionType.NONE, "": CompressionType.NONE, "none": CompressionType.NONE,
                "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
        if compression not in comp:
            raise ValueError(f"compression must be None, 'zstd' or 'lz4', not {compression!r}")
        self.path = path
        self.stream = open(path, "xb")
        try:
            self.writer = Writer(self.stream, chunk_size=chunk_size,
                                 compression=comp[compression], enable_crcs=True)
            self.writer.start(profile="ros2", library=_LIBRARY)
            self.writer.add_metadata("rosbag2", {"ros_distro": ROS_DISTRO})
            self.stream.flush()
        except BaseException:
            self.stream.close()
            raise
        self.schema_ids: dict[str, int] = {}
        self.closed = False

    def add_channel(self, topic: str, msgtype: str, msgdef: str, metadata: dict) -> int:
        from mcap.data_stream import RecordBuilder
        from mcap.records import Channel, Schema

        rb = RecordBuilder()
        sid = self.schema_ids.get(msgtype)
        if sid is None:
            data = msgdef.encode("utf-8")
            sid = self.writer.register_schema(msgtype, "ros2msg", data)
            self.schema_ids[msgtype] = sid
            Schema(id=sid, name=msgtype, encoding="ros2msg", data=data).write(rb)
        cid = self.writer.register_channel(topic, "cdr", sid, metadata)
        Channel(id=cid, topic=topic, message_encoding="cdr", metadata=metadata,
                schema_id=sid).write(rb)
        # Top-level copies (identical records are allowed by the spec) so the definitions are
        # on disk now and do not depend on the integrity of one chunk.
        self.stream.write(rb.end())
        self.stream.flush()
        return cid

    def flush(self, fsync: bool = False) -> None:
        self.writer.flush()
        if fsync:
            os.fsync(self.stream.fileno())

    def tell(self) -> int:
        return self.stream.tell()

    def close(self, fsync: bool = False) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.finish()
            self.stream.flush()
            if fsync:
                os.fsync(self.stream.fileno())
        finally:
            self.stream.close()
