"""MCAP bags in rosbag2 layout: the only module that reads or writes bags.

A bag is a directory ``<path>/`` holding ``<name>_0.mcap``, ``<name>_1.mcap``, ... and a
``metadata.yaml`` in the rosbag2 (Jazzy, metadata version 9) format, so that real rosbag2,
``rosbags`` and the ``mcap`` tools can read what we write.

MCAP files use the ``ros2`` profile: one schema per message type (encoding ``ros2msg``, the
full concatenated ``.msg`` definition), channels with message encoding ``cdr`` and the
``offered_qos_profiles`` / ``topic_type_hash`` channel metadata rosbag2 writes.

Public API
----------
``BagWriter(path, mode="w"|"a", ...)``  ``add_topic``, ``write``, ``flush``, ``new_file``
                                         (alias ``split``), ``close``; context manager.
``BagReader(path, ...)``                 ``raw_messages()`` / ``__iter__`` yield
                                         ``RawMessage(topic, msgtype, log_time_ns, data)``;
                                         ``messages()`` yields ``Message(topic, msgtype,
                                         log_time_ns, msg)``; both in log-time order across
                                         files, with topic / time filters.
``info(path) -> BagInfo``                summary (files, topics, counts, times, episodes,
                                         complete/incomplete); ``info_main()`` console entry.
``repair(path) -> RepairReport``         rebuild a readable bag from a killed/truncated one;
                                         ``repair_main()`` console entry.

Crash safety: ``metadata.yaml`` is written (atomically) when the bag is opened, marked
``incomplete`` in ``custom_data``, rewritten on every periodic flush and at ``close()``.
Chunks are small (256 KiB) and also closed every ``flush_interval_s`` seconds, so after a
SIGKILL everything but the last second is in complete, CRC-checked chunks. Schemas and
channels are additionally written as top-level records before any chunk that uses them, so a
damaged chunk never hides the channel definitions other chunks need.

rclpy's ``serialize_message`` returns the CDR payload followed by a few bytes of uninitialised
buffer; the writer cuts it to the exact CDR length (strict readers such as rosbags reject the
longer buffers, and the bag should not carry stray memory).

Nothing here unpickles or evaluates data: metadata is read with ``yaml.safe_load`` and message
types are only imported when they look like ``pkg/msg/Type``.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import mmap
import os
import re
import shutil
import struct
import sys
import threading
import time
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import yaml

__all__ = [
    "DEFAULT_MAX_MESSAGE_SIZE",
    "DEFAULT_CHUNK_SIZE",
    "BagError",
    "BagNotFoundError",
    "BagExistsError",
    "BagMetadataError",
    "BagFormatError",
    "BagTruncatedError",
    "BagCorruptError",
    "BagFileMissingError",
    "UnknownMessageTypeError",
    "MessageDefinitionError",
    "MessageTooLargeError",
    "BagWarning",
    "BagWriter",
    "cdr_trimmer",
    "BagReader",
    "RawMessage",
    "Message",
    "TopicInfo",
    "FileInfo",
    "BagInfo",
    "FileRepair",
    "RepairReport",
    "info",
    "repair",
    "info_main",
    "repair_main",
    "message_definition",
    "type_description_hash",
    "normalize_type",
]

DEFAULT_MAX_MESSAGE_SIZE = 64 * 1024 * 1024
DEFAULT_MAX_CHUNK_SIZE = 1024 * 1024 * 1024  # decompressed; guards against bombs / bad sizes
DEFAULT_CHUNK_SIZE = 256 * 1024
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
METADATA_FILE = "metadata.yaml"
STATUS_KEY = "mce_irl_ros.status"
WRITER_KEY = "mce_irl_ros.writer"
REPAIRED_KEY = "mce_irl_ros.repaired"
_LIBRARY = "mce_irl_ros.io.bag"

MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_DATA_END = 0x0F
_FOOTER_LEN = 9 + 20  # opcode + length + summary_start + summary_offset_start + crc

_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")
_FILE_RE = re.compile(r"^(?P<name>.+)_(?P<idx>\d+)\.mcap$")
_SEP = "=" * 80
_BUILTIN_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_BYTES_TYPES = (bytes, bytearray, memoryview)


# --------------------------------------------------------------------------- errors


class BagError(Exception):
    """Base class of every error this module raises about a bag."""

    def __init__(self, message: str, *, file: str | Path | None = None,
                 offset: int | None = None):
        super().__init__(message)
        self.file = str(file) if file is not None else None
        self.offset = offset


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag directory / file does not exist."""


class BagExistsError(BagError, FileExistsError):
    """Refusing to overwrite an existing bag."""


class BagMetadataError(BagError):
    """metadata.yaml is missing a field, malformed, or describes something unsupported."""


class BagFileMissingError(BagError):
    """metadata.yaml lists a storage file that is not there."""


class BagFormatError(BagError):
    """A file is not a readable MCAP file."""


class BagTruncatedError(BagFormatError):
    """A file ends before its MCAP footer (the writer was killed or the copy is partial)."""

    def __init__(self, message: str, *, file=None, offset=None,
                 last_good_chunk_offset: int | None = None,
                 last_good_chunk_end: int | None = None):
        super().__init__(message, file=file, offset=offset)
        self.last_good_chunk_offset = last_good_chunk_offset
        self.last_good_chunk_end = last_good_chunk_end


class BagCorruptError(BagFormatError):
    """A record is damaged (CRC mismatch, impossible length, undecodable chunk)."""


class UnknownMessageTypeError(BagError):
    """A message type cannot be imported (interface package not built / not sourced)."""


class MessageDefinitionError(BagError):
    """A .msg definition needed for the schema could not be found or parsed."""


class MessageTooLargeError(BagError):
    """A message is larger than the configured ``max_message_size``."""


class BagWarning(UserWarning):
    """Recoverable problem: fell back to scanning, truncated file salvaged, ..."""


# --------------------------------------------------------------------------- lazy ROS imports

_ser: Callable[[Any], bytes] | None = None
_deser: Callable[[bytes, type], Any] | None = None


def _serializer() -> Callable[[Any], bytes]:
    global _ser
    if _ser is None:
        from rclpy.serialization import serialize_message

        _ser = serialize_message
    return _ser


def _deserializer() -> Callable[[bytes, type], Any]:
    global _deser
    if _deser is None:
        from rclpy.serialization import deserialize_message

        _deser = deserialize_message
    return _deser


# --------------------------------------------------------------------------- types / schemas


def normalize_type(msg_type: str | type) -> str:
    """Return ``pkg/msg/Type`` for a message class or a ``pkg/Type`` / ``pkg/msg/Type`` string."""
    if isinstance(msg_type, type):
        parts = msg_type.__module__.split(".")
        if len(parts) < 2 or not hasattr(msg_type, "get_fields_and_field_types"):
            raise TypeError(f"{msg_type!r} is not a generated ROS 2 message class")
        if parts[1] != "msg":
            raise TypeError(f"{msg_type!r} is a {parts[1]} type; only msg types can be recorded")
        return f"{parts[0]}/msg/{msg_type.__name__}"
    if not isinstance(msg_type, str):
        raise TypeError(f"message type must be a class or 'pkg/msg/Type' string, got {msg_type!r}")
    m = _TYPE_RE.match(msg_type.strip())
    if not m:
        raise ValueError(f"invalid message type {msg_type!r}; expected 'pkg/msg/Type'")
    return f"{m.group(1)}/msg/{m.group(3)}"


def _share_dirs() -> tuple[Path, ...]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    out: list[Path] = []
    for p in prefixes:
        d = Path(p) / "share"
        if d not in out:
            out.append(d)
    return tuple(out)


def _find_interface_file(pkg: str, name: str, suffix: str) -> Path | None:
    for share in _share_dirs():
        f = share / pkg / "msg" / f"{name}{suffix}"
        if f.is_file():
            return f
    return None


def _field_deps(text: str, pkg: str) -> list[tuple[str, str]]:
    """Non-builtin field types referenced by a .msg text, as (pkg, Type)."""
    deps: list[tuple[str, str]] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()[0]
        base = tok.split("[", 1)[0].split("<=", 1)[0]
        if base in _BUILTIN_TYPES:
            continue
        parts = base.split("/")
        if len(parts) == 1:
            dep = (pkg, parts[0])
            if parts[0] == "Header" and _find_interface_file(pkg, "Header", ".msg") is None:
                dep = ("std_msgs", "Header")
        elif len(parts) == 2:
            dep = (parts[0], parts[1])
        elif len(parts) == 3 and parts[1] == "msg":
            dep = (parts[0], parts[2])
        else:
            raise MessageDefinitionError(f"cannot parse field type {tok!r} in {pkg} definition")
        if dep not in deps:
            deps.append(dep)
    return deps


@cache
def _message_definition_cached(msgtype: str, _shares: tuple[Path, ...]) -> str:
    pkg, _, name = msgtype.split("/")
    order: list[tuple[str, str]] = []
    texts: dict[tuple[str, str], str] = {}

    def visit(key: tuple[str, str]) -> None:
        if key in texts:
            return
        f = _find_interface_file(key[0], key[1], ".msg")
        if f is None:
            raise MessageDefinitionError(
                f"no {key[0]}/msg/{key[1]}.msg found (needed for the schema of {msgtype}); "
                f"searched {[str(s) for s in _shares]} (set AMENT_PREFIX_PATH or pass msgdef=)"
            )
        text = f.read_text(encoding="utf-8")
        texts[key] = text
        order.append(key)
        for dep in _field_deps(text, key[0]):
            visit(dep)

    visit((pkg, name))
    parts = [texts[order[0]].rstrip("\n")]
    for key in order[1:]:
        parts.append(f"{_SEP}\nMSG: {key[0]}/{key[1]}\n{texts[key].rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def message_definition(msg_type: str | type) -> str:
    """Full ``ros2msg`` definition: the type's .msg text plus every dependency, rosbag2-style."""
    return _message_definition_cached(normalize_type(msg_type), _share_dirs())


def type_description_hash(msg_type: str | type) -> str:
    """``RIHS01_...`` hash from the interface package's generated ``<Type>.json`` ('' if none)."""
    msgtype = normalize_type(msg_type)
    pkg, _, name = msgtype.split("/")
    f = _find_interface_file(pkg, name, ".json")
    if f is None:
        return ""
    try:
        doc = json.loads(f.read_text(encoding="utf-8"))
        for entry in doc.get("type_hashes", []):
            if entry.get("type_name") == msgtype:
                return str(entry.get("hash_string", ""))
    except (OSError, ValueError, AttributeError):
        pass
    return ""


@cache
def _import_message(msgtype: str) -> type:
    """Import the class for ``pkg/msg/Type`` (validated name; no arbitrary module imports)."""
    m = _TYPE_RE.match(msgtype)
    if not m or m.group(2) != "msg":
        raise UnknownMessageTypeError(f"invalid message type name {msgtype!r}")
    try:
        try:
            from rosidl_runtime_py.utilities import get_message
        except ImportError:  # not shipped as a wheel here; same lookup, validated name
            import importlib

            cls = getattr(importlib.import_module(f"{m.group(1)}.msg"), m.group(3))
            if not hasattr(cls, "get_fields_and_field_types"):
                raise AttributeError(f"{msgtype} is not a message class") from None
            return cls
        return get_message(msgtype)
    except (ImportError, AttributeError, ValueError) as exc:
        raise UnknownMessageTypeError(
            f"message type {msgtype!r} cannot be imported ({exc}); build/install its interface "
            f"package into the environment, or read raw messages with raw_messages()"
        ) from None


# --------------------------------------------------------------------------- exact CDR length
#
# rclpy.serialization.serialize_message (rmw_fastrtps' rmw_serialize) returns a buffer sized by an
# estimate: the CDR payload followed by up to several bytes of uninitialised memory. DDS wire
# payloads (what rosbag2 records) end at the data (plus at most 3 bytes of padding), and strict
# readers such as rosbags reject the longer buffers ("CDR message size mismatch"). So the writer
# cuts serialised messages to their exact CDR length, found by walking the payload with a plan
# built once per message class from get_fields_and_field_types().

_PRIM_SIZES = {
    "boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "byte": 1, "bool": 1,
    "int16": 2, "uint16": 2, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "int64": 8, "uint64": 8, "double": 8, "float64": 8,
}
_SEQ_RE = re.compile(r"^sequence<(.+?)(?:,\s*\d+)?>$")
_ARR_RE = re.compile(r"^(.+)\[(\d+)\]$")
(_K_FIXED, _K_STR, _K_SEQ_PRIM, _K_ARR_PRIM, _K_SEQ_STR, _K_ARR_STR, _K_SEQ_MSG,
 _K_ARR_MSG) = range(8)


class _NoPlan(Exception):
    pass


def _field_plan(ftype: str, ops: list, depth: int) -> None:
    if depth > 32:
        raise _NoPlan("nesting too deep")
    m = _SEQ_RE.match(ftype)
    if m:
        inner = m.group(1).strip()
        if inner in _PRIM_SIZES:
            ops.append((_K_SEQ_PRIM, _PRIM_SIZES[inner], 0))
        elif inner == "string" or inner.startswith("string<"):
            ops.append((_K_SEQ_STR, 0, 0))
        else:
            ops.append((_K_SEQ_MSG, _msg_plan(inner, depth + 1), 0))
        return
    m = _ARR_RE.match(ftype)
    if m:
        inner, count = m.group(1).strip(), int(m.group(2))
        if inner in _PRIM_SIZES:
            ops.append((_K_ARR_PRIM, _PRIM_SIZES[inner], count))
        elif inner == "string" or inner.startswith("string<"):
            ops.append((_K_ARR_STR, count, 0))
        else:
            ops.append((_K_ARR_MSG, _msg_plan(inner, depth + 1), count))
        return
    if ftype in _PRIM_SIZES:
        n = _PRIM_SIZES[ftype]
        ops.append((_K_FIXED, n, n))
    elif ftype == "string" or ftype.startswith("string<"):
        ops.append((_K_STR, 0, 0))
    else:  # nested message: inline its fields
        ops.extend(_msg_plan(ftype, depth + 1))


@cache
def _msg_plan(ftype: str, depth: int = 0) -> tuple:
    if "wstring" in ftype or "long double" in ftype:
        raise _NoPlan(ftype)
    try:
        cls = _import_message(normalize_type(ftype))
    except (BagError, ValueError, TypeError) as exc:
        raise _NoPlan(str(exc)) from None
    return _class_plan(cls, depth)


def _class_plan(cls: type, depth: int = 0) -> tuple:
    fields = cls.get_fields_and_field_types()
    ops: list = []
    if not fields:  # empty messages carry one placeholder byte
        ops.append((_K_FIXED, 1, 1))
    for ftype in fields.values():
        if "wstring" in ftype or "long double" in ftype:
            raise _NoPlan(ftype)
        _field_plan(ftype, ops, depth)
    return _merge_fixed(ops)


def _merge_fixed(ops: list) -> tuple:
    """Fuse runs of fixed-size fields whose later alignments are implied by the first
    (e.g. Time's int32 sec + uint32 nanosec -> one 8-byte step)."""
    out: list = []
    for op in ops:
        if out and op[0] == _K_FIXED and out[-1][0] == _K_FIXED:
            _, a1, s1 = out[-1]
            _, a2, s2 = op
            if a2 <= a1 and s1 % a2 == 0:
                out[-1] = (_K_FIXED, a1, s1 + s2)
                continue
        out.append(op)
    return tuple(out)


def _walk_plan(ops: tuple, buf: bytes, pos: int, unpack: Callable = struct.unpack_from) -> int:
    """End of the payload described by ``ops`` starting at ``pos`` (relative to the CDR
    payload start, i.e. buffer offset 4)."""
    for kind, a, b in ops:
        if kind == _K_FIXED:
            pos = ((pos + a - 1) & -a) + b
        elif kind == _K_STR:
            pos = (pos + 3) & -4
            pos += 4 + unpack("<I", buf, 4 + pos)[0]
        elif kind == _K_SEQ_PRIM:
            pos = (pos + 3) & -4
            n = unpack("<I", buf, 4 + pos)[0]
            pos += 4
            if n:
                pos = ((pos + a - 1) & -a) + n * a
        elif kind == _K_ARR_PRIM:
            pos = ((pos + a - 1) & -a) + a * b
        elif kind == _K_SEQ_STR or kind == _K_ARR_STR:
            if kind == _K_SEQ_STR:
                pos = (pos + 3) & -4
                n = unpack("<I", buf, 4 + pos)[0]
                pos += 4
            else:
                n = a
            for _ in range(n):
                pos = (pos + 3) & -4
                pos += 4 + unpack("<I", buf, 4 + pos)[0]
        else:  # sequence / array of messages
            if kind == _K_SEQ_MSG:
                pos = (pos + 3) & -4
                n = unpack("<I", buf, 4 + pos)[0]
                pos += 4
            else:
                n = b
            for _ in range(n):
                pos = _walk_plan(a, buf, pos, unpack)
    return pos


def cdr_trimmer(cls: type) -> Callable[[bytes], bytes] | None:
    """A function cutting rclpy-serialised ``cls`` messages to their exact CDR length, or None
    when the type cannot be planned (wstring fields, ...; bytes are then kept as they are)."""
    try:
        ops = _class_plan(cls)
    except _NoPlan:
        return None
    walk = _walk_plan

    def trim(data: bytes) -> bytes:
        if len(data) < 4 or data[1] != 1:  # only little-endian CDR (what rclpy produces)
            return data
        try:
            end = 4 + walk(ops, data, 0)
        except struct.error:
            return data
        return data[:end] if end < len(data) else data

    return trim


# --------------------------------------------------------------------------- QoS

_QOS_DURATION_KEYS = ("deadline", "lifespan", "liveliness_lease_duration")
_QOS_POLICY_KEYS = ("history", "reliability", "durability", "liveliness")


def _default_qos() -> dict:
    zero = {"sec": 0, "nsec": 0}
    return {
        "history": "keep_last",
        "depth": 10,
        "reliability": "reliable",
        "durability": "volatile",
        "deadline": dict(zero),
        "lifespan": dict(zero),
        "liveliness": "system_default",
        "liveliness_lease_duration": dict(zero),
        "avoid_ros_namespace_conventions": False,
    }


def _qos_one(qos: Any) -> dict:
    d = _default_qos()
    if qos is None:
        return d
    if isinstance(qos, dict):
        unknown = set(qos) - set(d)
        if unknown:
            raise ValueError(f"unknown QoS keys {sorted(unknown)}")
        for k, v in qos.items():
            if k in _QOS_POLICY_KEYS:
                d[k] = (v.name if hasattr(v, "name") else str(v)).lower()
            elif k in _QOS_DURATION_KEYS:
                if isinstance(v, dict):
                    d[k] = {"sec": int(v["sec"]), "nsec": int(v["nsec"])}
                else:
                    ns = int(getattr(v, "nanoseconds", v))
                    d[k] = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
            elif k == "depth":
                d[k] = int(v)
            else:
                d[k] = bool(v)
        return d
    # rclpy.qos.QoSProfile (duck-typed)
    for k in _QOS_POLICY_KEYS:
        d[k] = getattr(qos, k).name.lower()
    d["depth"] = int(qos.depth)
    for k in _QOS_DURATION_KEYS:
        ns = int(getattr(qos, k).nanoseconds)
        d[k] = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    d["avoid_ros_namespace_conventions"] = bool(qos.avoid_ros_namespace_conventions)
    return d


def _qos_list(qos: Any) -> list[dict]:
    if isinstance(qos, (list, tuple)):
        return [_qos_one(q) for q in qos]
    return [_qos_one(qos)]


def _qos_yaml(profiles: list[dict]) -> str:
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).strip()


# --------------------------------------------------------------------------- metadata.yaml


@dataclass
class _TopicMeta:
    name: str
    type: str
    qos: list = field(default_factory=list)
    type_hash: str = ""
    count: int = 0


@dataclass
class _FileMeta:
    name: str
    count: int = 0
    start: int | None = None
    end: int | None = None


def _metadata_doc(files: Sequence[_FileMeta], topics: Iterable[_TopicMeta], *, complete: bool,
                  custom: dict | None = None) -> dict:
    starts = [f.start for f in files if f.count and f.start is not None]
    ends = [f.end for f in files if f.count and f.end is not None]
    t0 = min(starts) if starts else 0
    t1 = max(ends) if ends else 0
    custom_data = {str(k): str(v) for k, v in (custom or {}).items()}
    custom_data[STATUS_KEY] = "complete" if complete else "incomplete"
    custom_data.setdefault(WRITER_KEY, _LIBRARY)
    return {
        "rosbag2_bagfile_information": {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": max(0, t1 - t0)},
            "starting_time": {"nanoseconds_since_epoch": t0},
            "message_count": sum(f.count for f in files),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": list(t.qos),
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.name for f in files],
            "files": [
                {
                    "path": f.name,
                    "starting_time": {
                        "nanoseconds_since_epoch": (f.start if f.count and f.start is not None
                                                    else 0)
                    },
                    "duration": {
                        "nanoseconds": (f.end - f.start) if f.count and f.start is not None else 0
                    },
                    "message_count": f.count,
                }
                for f in files
            ],
            "custom_data": custom_data,
            "ros_distro": ROS_DISTRO,
        }
    }


def _write_metadata(bagdir: Path, doc: dict) -> None:
    """Atomic write: a reader (or a SIGKILL) never sees a half-written metadata.yaml."""
    tmp = bagdir / (METADATA_FILE + ".tmp")
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, allow_unicode=True)
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
    os.replace(tmp, bagdir / METADATA_FILE)


def _parse_qos_field(value: Any) -> list:
    if value is None or value == "":
        return []
    if isinstance(value, str):
        value = yaml.safe_load(value)
    if not isinstance(value, list):
        raise ValueError("offered_qos_profiles is not a list")
    return value


def _load_metadata(bagdir: Path) -> dict:
    """Parse and validate metadata.yaml; returns the ``rosbag2_bagfile_information`` mapping."""
    path = bagdir / METADATA_FILE
    if not path.is_file():
        raise BagMetadataError(f"{path}: missing", file=path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        mark = getattr(exc, "problem_mark", None)
        what = getattr(exc, "problem", None) or " ".join(str(exc).split())
        if mark is not None:
            what += f" at line {mark.line + 1}, column {mark.column + 1}"
        raise BagMetadataError(f"{path}: not valid YAML ({what})", file=path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise BagMetadataError(f"{path}: no 'rosbag2_bagfile_information' mapping", file=path)
    meta = doc["rosbag2_bagfile_information"]

    def need(key: str, typ: Any) -> Any:
        if key not in meta:
            raise BagMetadataError(f"{path}: missing field {key!r}", file=path)
        if not isinstance(meta[key], typ):
            raise BagMetadataError(f"{path}: field {key!r} has the wrong type", file=path)
        return meta[key]

    version = need("version", int)
    if version > METADATA_VERSION:
        raise BagMetadataError(f"{path}: metadata version {version} is newer than supported "
                               f"({METADATA_VERSION})", file=path)
    storage = need("storage_identifier", str)
    if storage != "mcap":
        raise BagMetadataError(f"{path}: storage_identifier {storage!r} is not supported "
                               "(only 'mcap')", file=path)
    rel = need("relative_file_paths", list)
    for r in rel:
        if not isinstance(r, str) or not r:
            raise BagMetadataError(f"{path}: bad entry {r!r} in relative_file_paths", file=path)
    if meta.get("compression_mode") not in (None, "", "NONE", "none"):
        raise BagMetadataError(f"{path}: file compression {meta.get('compression_format')!r} "
                               "is not supported", file=path)
    topics = meta.get("topics_with_message_count") or []
    if not isinstance(topics, list):
        raise BagMetadataError(f"{path}: topics_with_message_count is not a list", file=path)
    for t in topics:
        try:
            tm = t["topic_metadata"]
            if not isinstance(tm["name"], str) or not isinstance(tm["type"], str):
                raise TypeError
            _parse_qos_field(tm.get("offered_qos_profiles"))
        except (KeyError, TypeError, ValueError, yaml.YAMLError):
            raise BagMetadataError(f"{path}: malformed entry in topics_with_message_count",
                                   file=path) from None
    return meta


# --------------------------------------------------------------------------- low-level writer


def _bag_marked_complete(bagdir: Path) -> bool:
    try:
        meta = _load_metadata(bagdir)
    except BagMetadataError:
        return False
    return (meta.get("custom_data") or {}).get(STATUS_KEY, "complete") == "complete"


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


# --------------------------------------------------------------------------- BagWriter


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

    ``write()`` accepts a message instance (serialised with rclpy, then cut to its exact CDR
    length unless ``trim_cdr=False``) or already-serialised CDR bytes (stored as given).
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
        self._ser = _serializer()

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
        ser = self._ser
        trim = cdr_trimmer(cls) if self._trim_cdr else None
        t.encode = ser if trim is None else (lambda m: trim(ser(m)))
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


# --------------------------------------------------------------------------- scanning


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


def _file_sort_key(p: Path) -> tuple:
    m = _FILE_RE.match(p.name)
    return (m.group("name"), int(m.group("idx"))) if m else (p.name, -1)


class _FileScan:
    """Structure of one MCAP file found by walking its records (never trusting one index)."""

    def __init__(self, path: Path, *, max_chunk_size: int):
        self.path = path
        self.max_chunk_size = max_chunk_size
        self.fh = open(path, "rb")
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


# --------------------------------------------------------------------------- BagReader


@dataclass
class TopicInfo:
    name: str
    type: str
    message_count: int
    qos: list = field(default_factory=list)
    type_description_hash: str = ""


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

    def _open(self, *, missing_ok: bool, max_chunk_size: int, verify: bool) -> None:
        p = self.path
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
                files = mcaps
            else:
                names = [Path(r).name for r in self.metadata["relative_file_paths"]]
                files = []
                for n in names:
                    f = p / n
                    if f.is_file():
                        files.append(f)
                    else:
                        self.missing_files.append(n)
                if self.missing_files:
                    msg = f"{p / METADATA_FILE} lists files that are missing: {self.missing_files}"
                    if not missing_ok:
                        raise BagFileMissingError(msg, file=p)
                    self._note(msg)
                extra = [f for f in mcaps if f.name not in names]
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
        """Like ``raw_messages`` but deserialised with rclpy (``Message(..., msg)``). Raises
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
        deser = _deserializer()
        for m in self.raw_messages(want, start_ns=start_ns, end_ns=end_ns):
            cls = classes.get(m.msgtype)
            if cls is None:
                try:
                    cls = classes[m.msgtype] = _import_message(m.msgtype)
                except UnknownMessageTypeError as exc:
                    raise UnknownMessageTypeError(f"{self.path}: topic {m.topic}: {exc}",
                                                  file=self.path) from None
            try:
                msg = deser(m.data, cls)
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


# --------------------------------------------------------------------------- info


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
            except (TypeError, ValueError):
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
                episodes = sum(1 for m in r.messages(ep_topics) if int(m.msg.event) in ends_codes)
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


def info_main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bag_info",
                                 description="Summarise an MCAP bag in rosbag2 layout.")
    ap.add_argument("path", help="bag directory or .mcap file")
    ap.add_argument("--verify", action="store_true", help="check every chunk's CRC")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--strict", action="store_true", help="exit 2 if the bag is not complete")
    args = ap.parse_args(argv)
    try:
        bi = info(args.path, verify=args.verify)
    except BagError as exc:
        print(f"bag_info: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"bag_info: error: {args.path}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(bi.to_dict(), indent=2) if args.json else format_info(bi))
    if args.strict and not bi.complete:
        return 2
    return 0


# --------------------------------------------------------------------------- repair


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
            lines.append("  metadata.yaml rewritten with true counts")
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
            except (TypeError, ValueError):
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
                tmp = target.with_name(target.name + ".repairing")
                if tmp.exists():
                    tmp.unlink()
                _rewrite_file(scan, good, tmp, chunk_size, r)
                if in_place:
                    if backup:
                        b = _backup_name(scan.path)
                        os.replace(scan.path, b)
                        fr.backup = str(b)
                    os.replace(tmp, target)
                else:
                    os.replace(tmp, target)
            elif not in_place:
                shutil.copy2(scan.path, target)
        topics = []
        for name, t in r.topics.items():
            topics.append(_TopicMeta(name, t.type, list(t.qos), t.type_description_hash
                                     or _safe_hash(t.type), topic_counts.get(name, 0)))
        rewrite_meta = False
        if not lone:
            custom = {}
            if r.metadata is not None:
                custom = {k: v for k, v in (r.metadata.get("custom_data") or {}).items()
                          if k != STATUS_KEY}
            changed = [f for f in reports if f.action != "kept"]
            if changed or r.metadata_problem or r.metadata is None or meta_before != sum(
                    topic_counts.values()) or r.notes or not in_place:
                rewrite_meta = True
                if changed:
                    custom[REPAIRED_KEY] = (
                        f"{datetime.now(UTC):%Y-%m-%dT%H:%M:%SZ}: rewrote "
                        + ", ".join(Path(f.path).name for f in changed))
                if not dry_run:
                    _write_metadata(dst, _metadata_doc(file_metas, topics, complete=True,
                                                       custom=custom))
    return RepairReport(str(src), str(dst), reports, sum(topic_counts.values()),
                        topic_counts, meta_before, rewrite_meta)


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


def repair_main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bag_repair",
                                 description="Rebuild a readable bag from a truncated/killed one.")
    ap.add_argument("path", help="bag directory or .mcap file")
    ap.add_argument("-o", "--output", help="write the repaired bag here (input untouched)")
    ap.add_argument("--no-backup", action="store_true",
                    help="in-place: do not keep the broken originals as *.broken")
    ap.add_argument("--dry-run", action="store_true", help="report only, change nothing")
    args = ap.parse_args(argv)
    try:
        rep = repair(args.path, args.output, backup=not args.no_backup, dry_run=args.dry_run)
    except BagError as exc:
        print(f"bag_repair: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"bag_repair: error: {args.path}: {exc}", file=sys.stderr)
        return 1
    print(rep.summary())
    if not rep.changed:
        print("  nothing to repair")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("info", "repair"):
        return (info_main if argv[0] == "info" else repair_main)(argv[1:])
    print("usage: python -m mce_irl_ros.io.bag {info,repair} PATH ...", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
