"""The on-disk format: constants (MCAP opcodes, rosbag2 metadata version, custom_data keys), the
file naming ``<name>_<k>.mcap``, QoS profiles as rosbag2 writes them, and metadata.yaml
(build the document, write it atomically, parse and validate it)."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mce_irl_ros.io.bag.errors import BagError, BagMetadataError
from mce_irl_ros.io.bag.safe_open import read_regular
from mce_irl_ros.io.files import atomic_write_text
from mce_irl_ros.io.safe_yaml import MAX_YAML_DEPTH, safe_yaml_load  # noqa: F401 (re-exported)

DEFAULT_MAX_MESSAGE_SIZE = 64 * 1024 * 1024
DEFAULT_MAX_CHUNK_SIZE = 1024 * 1024 * 1024  # decompressed; guards against bombs / bad sizes
DEFAULT_CHUNK_SIZE = 256 * 1024
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
METADATA_FILE = "metadata.yaml"
STATUS_KEY = "mce_irl_ros.status"
WRITER_KEY = "mce_irl_ros.writer"
REPAIRED_KEY = "mce_irl_ros.repaired"
MAX_METADATA_BYTES = 1024 * 1024        # metadata.yaml larger than this is refused
MAX_CUSTOM_VALUE_CHARS = 4096           # custom_data values: short scalars only
MAX_CUSTOM_KEY_CHARS = 256
MAX_QOS_FIELD_CHARS = 64 * 1024         # offered_qos_profiles string (metadata / channel)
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

_FILE_RE = re.compile(r"^(?P<name>.+)_(?P<idx>\d+)\.mcap$")


def _file_sort_key(p: Path) -> tuple:
    m = _FILE_RE.match(p.name)
    return (m.group("name"), int(m.group("idx"))) if m else (p.name, -1)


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
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, allow_unicode=True)
    atomic_write_text(bagdir / METADATA_FILE, text)


def _check_custom_data(value: Any) -> list[str]:
    """What is wrong with a custom_data mapping (short scalars only), one line per key."""
    if value is None:
        return []
    if not isinstance(value, dict):
        return [f"custom_data is a {type(value).__name__}, not a mapping"]
    bad = []
    for k, v in value.items():
        if not isinstance(k, str) or len(k) > MAX_CUSTOM_KEY_CHARS:
            bad.append(f"custom_data key {str(k)[:60]!r} is not a short string")
        elif v is not None and not isinstance(v, (str, int, float, bool)):
            bad.append(f"custom_data {k!r} is a {type(v).__name__}, not a scalar")
        elif isinstance(v, str) and len(v) > MAX_CUSTOM_VALUE_CHARS:
            bad.append(f"custom_data {k!r} is {len(v)} characters, over "
                       f"{MAX_CUSTOM_VALUE_CHARS}")
    return bad


def _parse_qos_field(value: Any) -> list:
    if value is None or value == "":
        return []
    if isinstance(value, str):
        if len(value) > MAX_QOS_FIELD_CHARS:
            raise ValueError(f"offered_qos_profiles is over {MAX_QOS_FIELD_CHARS} characters")
        value = safe_yaml_load(value)
    if not isinstance(value, list):
        raise ValueError("offered_qos_profiles is not a list")
    return value


def _load_metadata(bagdir: Path) -> dict:
    """Parse and validate metadata.yaml; returns the ``rosbag2_bagfile_information`` mapping."""
    path = bagdir / METADATA_FILE
    if not path.is_file():
        kind = "missing"
        if os.path.lexists(path):
            kind = "not a regular file (refused)"
        raise BagMetadataError(f"{path}: {kind}", file=path)
    try:
        data = read_regular(path, MAX_METADATA_BYTES, what="metadata.yaml")
    except BagError as exc:
        raise BagMetadataError(str(exc), file=path) from None
    except OSError as exc:
        raise BagMetadataError(f"{path}: cannot read ({exc.strerror or exc})", file=path) from None
    try:
        doc = safe_yaml_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        mark = getattr(exc, "problem_mark", None)
        what = getattr(exc, "problem", None) or " ".join(str(exc).split())
        if mark is not None:
            what += f" at line {mark.line + 1}, column {mark.column + 1}"
        raise BagMetadataError(f"{path}: not valid YAML ({what})", file=path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise BagMetadataError(f"{path}: no 'rosbag2_bagfile_information' mapping", file=path)
    meta = doc["rosbag2_bagfile_information"]
    bad = _check_custom_data(meta.get("custom_data"))
    if bad:
        raise BagMetadataError(f"{path}: " + "; ".join(bad[:3])
                               + (f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""),
                               file=path)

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


_CUSTOM_RE = re.compile(r"^(?P<indent>\s*)custom_data:\s*(?P<rest>.*?)\s*$")
_ITEM_RE = re.compile(r"^(?P<key>[^:#\s][^:#]*?)\s*:\s*(?P<value>.*?)\s*$")


def salvage_custom_data(bagdir: Path) -> tuple[dict, list[str]]:
    """The custom_data of a metadata.yaml that does not parse (or is refused), line by line:
    ``(recovered {key: str}, what was lost)``. Each ``key: value`` line of the block is read on
    its own (a plain or quoted scalar, same limits as a parsed custom_data: short strings,
    numbers, bools; no aliases); anything else is reported as lost."""
    path = bagdir / METADATA_FILE
    try:
        data = read_regular(path, MAX_METADATA_BYTES, what="metadata.yaml")
    except (BagError, OSError) as exc:
        return {}, [f"custom_data not salvaged: {exc}"]
    lines = data.decode("utf-8", "replace").splitlines()
    start = next((i for i, ln in enumerate(lines) if _CUSTOM_RE.match(ln)), None)
    if start is None:
        return {}, ["no custom_data block found in the damaged metadata.yaml"]
    m = _CUSTOM_RE.match(lines[start])
    base, rest = len(m.group("indent")), m.group("rest")
    out: dict[str, str] = {}
    lost: list[str] = []
    if rest and rest not in ("{}", "null", "~"):
        return {}, [f"custom_data on one line not salvaged: {rest[:80]!r}"]
    for ln in lines[start + 1:]:
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        if len(ln) - len(ln.lstrip()) <= base:
            break
        item = _ITEM_RE.match(ln.strip())
        if item is None:
            lost.append(f"line {ln.strip()[:80]!r}")
            continue
        key, raw = item.group("key"), item.group("value")
        try:
            value = safe_yaml_load(raw) if raw else ""
        except yaml.YAMLError as exc:
            lost.append(f"{key} ({getattr(exc, 'problem', None) or 'not a scalar'})")
            continue
        problem = _check_custom_data({key: value})
        if problem:
            lost.append(problem[0])
            continue
        out[key] = "" if value is None else str(value)   # as _metadata_doc writes values
    return out, lost
