"""CDR without rclpy: the exact CDR length of an rclpy-serialised message (:func:`cdr_trimmer`),
and (de)serialisation of generated ROS 2 message classes through ``rosbags``' CDR codec
(:func:`serializer_for`, :func:`deserializer_for`, :func:`plain_deserializer`)."""

from __future__ import annotations

import array
import re
import struct
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

from mce_irl_ros.io.bag.errors import BagError, MessageDefinitionError
from mce_irl_ros.io.bag.msgtypes import _import_message, message_definition, normalize_type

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


# --------------------------------------------------------------------------- rclpy-free codec
#
# Generated message classes are converted field by field to and from rosbags' dataclasses, which
# rosbags (de)serialises as little-endian CDR (XCDR1, what rmw_fastrtps and rosbag2 use). The
# bytes are those of rclpy's serialize_message cut to the exact CDR length (tests/io/test_cdr.py
# checks this for every message type the project records). Types are registered in a typestore
# of their own, from the installed .msg definition (message_definition), so that two types with
# different versions of a dependency never conflict.

_SCALAR, _ARRAY, _NDARRAY, _MSG, _MSGLIST, _LIST, _BYTES = range(7)


@cache
def _typestore(msgtype: str):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    try:
        text = message_definition(msgtype)
    except MessageDefinitionError:
        store = get_typestore(Stores.ROS2_JAZZY)  # rosbags' own copy of the standard types
        if msgtype in store.types:
            return store
        raise
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, msgtype))
    return store


def _element_type(ftype: str) -> str:
    m = _SEQ_RE.match(ftype)
    if m:
        return m.group(1).strip()
    m = _ARR_RE.match(ftype)
    return m.group(1).strip() if m else ftype


@cache
def _plan(cls: type) -> tuple:
    """(field, kind, extra) for each field of a generated message class, from a default instance."""
    proto = cls()
    out = []
    for name, ftype in cls.get_fields_and_field_types().items():
        v = getattr(proto, name)
        if hasattr(type(v), "get_fields_and_field_types"):
            out.append((name, _MSG, type(v)))
        elif isinstance(v, array.array):
            out.append((name, _ARRAY, v.typecode))
        elif isinstance(v, np.ndarray):
            out.append((name, _NDARRAY, v.dtype))
        elif isinstance(v, list):
            inner = _element_type(ftype)
            if "/" in inner:
                out.append((name, _MSGLIST, _import_message(normalize_type(inner))))
            else:
                out.append((name, _LIST, None))
        elif isinstance(v, bytes):
            out.append((name, _BYTES, None))
        else:
            out.append((name, _SCALAR, type(v)))
    return tuple(out)


def _encoder(cls: type, store) -> Callable[[Any], Any]:
    """ROS message instance -> rosbags dataclass instance."""
    plan = _plan(cls)
    scls = store.types[normalize_type(cls)]
    subs = {name: _encoder(x, store) for name, kind, x in plan if kind in (_MSG, _MSGLIST)}
    frombuffer = np.frombuffer

    def enc(m: Any) -> Any:
        args = []
        for name, kind, x in plan:
            v = getattr(m, name)
            if kind == _SCALAR or kind == _NDARRAY:
                args.append(v)
            elif kind == _ARRAY:
                args.append(frombuffer(v, dtype=x))
            elif kind == _MSG:
                args.append(subs[name](v))
            elif kind == _MSGLIST:
                sub = subs[name]
                args.append([sub(e) for e in v])
            elif kind == _LIST:
                args.append(list(v))
            else:
                args.append(frombuffer(bytes(v), dtype=np.uint8))
        return scls(*args)

    return enc


def _decoder(cls: type) -> Callable[[Any], Any]:
    """rosbags dataclass instance -> ROS message instance."""
    plan = _plan(cls)
    subs = {name: _decoder(x) for name, kind, x in plan if kind in (_MSG, _MSGLIST)}

    def dec(o: Any) -> Any:
        m = cls()
        for name, kind, x in plan:
            v = getattr(o, name)
            if kind == _SCALAR:
                v = x(v)
            elif kind == _ARRAY:
                v = array.array(x, np.ascontiguousarray(v, dtype=x).tobytes())
            elif kind == _NDARRAY:
                v = np.array(v, dtype=x)
            elif kind == _MSG:
                v = subs[name](v)
            elif kind == _MSGLIST:
                sub = subs[name]
                v = [sub(e) for e in v]
            elif kind == _LIST:
                v = v.tolist() if isinstance(v, np.ndarray) else list(v)
            else:
                v = bytes(np.asarray(v, dtype=np.uint8).tobytes())
            setattr(m, name, v)
        return m

    return dec


@cache
def serializer_for(cls: type) -> Callable[[Any], bytes]:
    """``f(msg) -> bytes``: the exact-length CDR of a ``cls`` message (no rclpy)."""
    msgtype = normalize_type(cls)
    store = _typestore(msgtype)
    enc = _encoder(cls, store)
    ser = store.serialize_cdr

    def serialize(msg: Any) -> bytes:
        return bytes(ser(enc(msg), msgtype))

    return serialize


@cache
def deserializer_for(cls: type) -> Callable[[bytes], Any]:
    """``f(data) -> cls instance`` from CDR bytes (no rclpy)."""
    msgtype = normalize_type(cls)
    plain = plain_deserializer(msgtype)
    dec = _decoder(cls)
    return lambda data: dec(plain(data))


@cache
def plain_deserializer(msgtype: str) -> Callable[[bytes], Any]:
    """``f(data) -> object`` with the message's fields as attributes (numpy arrays for numeric
    sequences; nested messages likewise), without building the generated class: the fast path
    of :func:`~mce_irl_ros.io.bag.transitions.iter_transitions`."""
    from rosbags.serde import SerdeError

    msgtype = normalize_type(msgtype)
    store = _typestore(msgtype)
    msgdef = store.get_msgdef(msgtype)

    def des(data: bytes) -> Any:
        # rosbags' own deserialize_cdr allows at most 3 bytes after the message; rclpy pads an
        # empty trailing float64 sequence to 8 bytes (JointState with no efforts: 4 more), and
        # rclpy itself accepts such bytes, so up to 7 bytes of alignment padding are allowed.
        if len(data) < 4 or bytes(data[:2]) not in (b"\x00\x00", b"\x00\x01"):
            raise SerdeError("Invalid or unsupported CDR encapsulation.")
        func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
        try:
            message, pos = func(data[4:], 0, msgdef.cls, store)
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            raise SerdeError(f"Could not deserialize {msgtype!r}: {exc}") from exc
        if pos + 4 + 7 < len(data):
            raise SerdeError(f"CDR message size mismatch for {msgtype!r}.")
        return message

    return des
