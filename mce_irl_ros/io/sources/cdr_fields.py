"""Taking a spec's numbers straight out of a message's CDR bytes, without deserialising it.

rosbags' ``deserialize`` builds every field of every message as Python objects (a Header, a
Time, lists of names, numpy arrays); a spec needs a few numbers. :func:`compile_topic` walks
the message definition stored in the bag (the rosbags typestore, the same definitions
``deserialize`` uses) once and makes a decoder ``raw bytes -> (header stamp, one row per spec
entry)`` that reads only the needed fields (``struct.unpack_from`` at offsets fixed at compile
time while the layout is fixed, e.g. all of a Twist) and steps over the others, checking
lengths as rosbags does: a string's or sequence's length that runs past the message, a string
without its terminator, a size that does not match the message's length (more than 3 bytes
of padding left) raise :class:`CdrError`, so a damaged message is skipped and counted as with
rosbags. Fields the spec does not use are only stepped over (their bytes are not decoded).

XCDR1 little endian (what rosbag2 records on every platform the project runs on); a message in
another encapsulation returns None (the caller deserialises it with rosbags), and a layout the
walker does not cover (an index into a sequence of messages, a ``wstring``) is
:class:`Unsupported` at compile time (the caller uses rosbags for that topic). Values are the
entry's values as a tuple of floats, ``* scale + offset``, or None when the message lacks them
(a joint missing, a sequence shorter than an index, a JointState field whose length is not
the names'), exactly as :func:`mce_irl_ros.io.sources.fields.compile_entry` gives them for a
deserialised message.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

from mce_irl_ros.io.sources.fields import ALIASES, HEADER, QUATERNION
from mce_irl_ros.io.sources.spec import FieldEntry

__all__ = ["CdrError", "Unsupported", "compile_topic"]

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_FMT = {"bool": "?", "byte": "B", "char": "B", "octet": "B", "int8": "b", "uint8": "B",
        "int16": "h", "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
        "float32": "f", "float64": "d"}
_U32 = struct.Struct("<I").unpack_from
# op codes of the walker
_ALIGN, _STR, _SEQPRIM, _SEQSTR, _READ, _READAT, _SKIP, _SEQMSG = range(8)


def _unpacker(fmt: str) -> Callable:
    return struct.Struct("<" + fmt).unpack_from


class CdrError(ValueError):
    """A message whose bytes do not fit its definition (skipped and counted by the reader)."""


class Unsupported(Exception):
    """A layout the walker does not read (the caller deserialises with rosbags instead)."""


# ----------------------------------------------------------------------------- what is needed
def _need_path(need: dict, typestore: Any, msgtype: str, path: str, slot_of) -> list[int]:
    """Add ``path`` (a spec field path or alias) to the need tree; its value slots."""
    full = ALIASES.get(msgtype, {}).get(path, path)
    tokens = full.split(".")
    node, current = need, msgtype
    for n, tok in enumerate(tokens):
        if current == QUATERNION and tok == "yaw" and n == len(tokens) - 1:
            return [_leaf(node, c, slot_of) for c in ("x", "y", "z", "w")]
        name, _, index = tok.partition("[")
        desc = dict(typestore.fielddefs[current][1])[name]
        last = n == len(tokens) - 1
        if index:
            i = int(index.rstrip("]"))
            sub = desc[1][0]
            if sub[0] != _BASE or not last:
                raise Unsupported(f"index into a sequence of messages ({path})")
            got = node.setdefault(name, ("idx", {}))
            if got[0] != "idx":
                raise Unsupported(f"{name} used both whole and indexed")
            idx = got[1]
            if i not in idx:
                idx[i] = slot_of()
            return [idx[i]]
        if last:
            return [_leaf(node, name, slot_of)]
        got = node.setdefault(name, ("msg", {}))
        if got[0] != "msg":
            raise Unsupported(f"{name} used in two ways")
        node, current = got[1], desc[1]
    raise Unsupported(path)     # resolve_path has refused anything else already


def _leaf(node: dict, name: str, slot_of) -> int:
    got = node.get(name)
    if got is None:
        got = node[name] = ("leaf", slot_of())
    return got[1]


# ----------------------------------------------------------------------------- the walker
class _Compiler:
    """Makes the op list of one message type and need tree. ``pos`` is the offset from the
    start of the data (after the 4-byte encapsulation) while it is known at compile time;
    None once it depends on the message (after a string or a sequence)."""

    def __init__(self, typestore: Any):
        self.ts = typestore
        self.static: list[tuple[int, str, int]] = []    # (offset, format char, slot)
        self.ops: list[tuple] = []
        self.pos: int | None = 0
        self.prefix = 0         # the fixed offset where the first op (if any) starts

    def dynamic(self) -> None:
        """The position depends on the message from here on."""
        if self.pos is not None:
            self.prefix = self.pos
            self.pos = None

    def align(self, a: int) -> None:
        if a <= 1:
            return
        if self.pos is not None:
            self.pos = (self.pos + a - 1) & -a
        else:
            self.ops.append((_ALIGN, a))

    def advance(self, n: int) -> None:
        if self.pos is not None:
            self.pos += n
        elif n:
            self.ops.append((_SKIP, n))

    def message(self, msgtype: str, need: dict, depth: int = 0) -> None:
        if depth > 32:
            raise Unsupported("nesting too deep")
        defs = self.ts.fielddefs.get(msgtype)
        if defs is None:
            raise Unsupported(f"no definition of {msgtype}")
        for name, desc in defs[1]:
            self.field(desc, need.get(name), depth)

    def _base(self, typ: str, slot: int | None) -> None:
        if typ == "string":
            self.string()
            return
        if typ not in _FMT:
            raise Unsupported(f"type {typ}")
        size = struct.calcsize(_FMT[typ])
        self.align(size)
        if slot is not None:
            if self.pos is not None:
                self.static.append((self.pos, _FMT[typ], slot))
            else:
                self.ops.append((_READ, _unpacker(_FMT[typ]), slot, _FMT[typ], size))
        self.advance(size)

    def string(self) -> None:
        self.align(4)
        self.ops.append((_STR,))
        self.dynamic()

    def field(self, desc: tuple, need: tuple | None, depth: int) -> None:
        node, sub = desc
        if node == _BASE:
            self._base(sub[0], None if need is None else need[1])
        elif node == _NAME:
            self.message(sub, {} if need is None else need[1], depth + 1)
        elif node == _ARRAY:
            (enode, edesc), count = sub
            if enode == _BASE and edesc[0] != "string":
                self._prim_array(edesc[0], count, {} if need is None else need[1])
            elif need is not None:
                raise Unsupported("a field inside an array of messages or strings")
            else:
                for _ in range(count):
                    self.field((enode, edesc), None, depth + 1)
        elif node == _SEQUENCE:
            (enode, edesc), _bound = sub
            self.align(4)
            kind = need[0] if need is not None else None
            if enode == _BASE and edesc[0] == "string":
                self.ops.append((_SEQSTR, need[1] if kind == "names" else None))
            elif enode == _BASE:
                if edesc[0] not in _FMT:
                    raise Unsupported(f"type {edesc[0]}")
                fmt = _FMT[edesc[0]]
                idx = need[1] if kind == "idx" else {}
                whole = need[1] if kind == "seq" else None
                self.ops.append((_SEQPRIM, struct.calcsize(fmt), _unpacker(fmt), fmt,
                                 tuple(sorted(idx.items())), whole))
            elif need is not None:
                raise Unsupported("a field inside a sequence of messages")
            else:
                sub_c = _Compiler(self.ts)
                sub_c.pos = None
                sub_c.field((enode, edesc), None, depth + 1)
                self.ops.append((_SEQMSG, tuple(sub_c.ops)))
            self.dynamic()
        else:
            raise Unsupported(f"node type {node}")

    def _prim_array(self, typ: str, count: int, idx: dict) -> None:
        if typ not in _FMT:
            raise Unsupported(f"type {typ}")
        size = struct.calcsize(_FMT[typ])
        self.align(size)
        for i, slot in idx.items():
            if i >= count:          # past a fixed array: the slot stays None (missing)
                continue
            if self.pos is not None:
                self.static.append((self.pos + i * size, _FMT[typ], slot))
            else:
                self.ops.append((_READAT, _unpacker(_FMT[typ]), i * size, slot, _FMT[typ]))
        self.advance(size * count)


def _walk(ops: Sequence[tuple], buf: Any, p: int, end: int, vals: list,
          rec: tuple[list, dict] | None = None) -> int:
    """Run ``ops`` over ``buf`` from data offset ``p`` (the data starts at byte 4); the offset
    after them. ``end`` = the data length. ``rec``: ``(regions, where)`` to note the byte
    ranges of values (whose contents do not change the layout) and each read slot's
    ``(byte offset, format char)``."""
    for op in ops:
        k = op[0]
        if k == _SEQPRIM:
            _, size, unpack, fmt, idx, whole = op
            n = _U32(buf, 4 + p)[0]
            p += 4
            if n:
                p = (p + size - 1) & -size
            if p + n * size > end:
                raise CdrError(f"bad sequence length {n}")
            for i, slot in idx:
                vals[slot] = unpack(buf, 4 + p + i * size)[0] if i < n else None
                if rec is not None and i < n:
                    rec[1][slot] = (4 + p + i * size, fmt)
            if whole is not None:
                vals[whole] = (4 + p, n, fmt)
            if rec is not None and n:
                rec[0].append((4 + p, 4 + p + n * size))
            p += n * size
        elif k == _STR:
            n = _U32(buf, 4 + p)[0]
            p += 4 + n
            if n < 1 or p > end or buf[3 + p] != 0:
                raise CdrError(f"bad string length {n}")
        elif k == _SEQSTR:
            n = _U32(buf, 4 + p)[0]
            p += 4
            if p + 5 * n > end:
                raise CdrError(f"bad sequence length {n}")
            start = p
            for _ in range(n):
                p = (p + 3) & -4
                m = _U32(buf, 4 + p)[0]
                p += 4 + m
                if m < 1 or p > end or buf[3 + p] != 0:
                    raise CdrError(f"bad string length {m}")
            if op[1] is not None:
                vals[op[1]] = (n, bytes(buf[4 + start:4 + p]))
        elif k == _ALIGN:
            a = op[1]
            p = (p + a - 1) & -a
        elif k == _READ:
            vals[op[2]] = op[1](buf, 4 + p)[0]
            if rec is not None:
                rec[1][op[2]] = (4 + p, op[3])
                rec[0].append((4 + p, 4 + p + op[4]))
        elif k == _READAT:
            vals[op[3]] = op[1](buf, 4 + p + op[2])[0]
            if rec is not None:
                rec[1][op[3]] = (4 + p + op[2], op[4])
        elif k == _SKIP:
            p += op[1]
        else:  # _SEQMSG
            n = _U32(buf, 4 + p)[0]
            p += 4
            if p + n > end:
                raise CdrError(f"bad sequence length {n}")
            for _ in range(n):
                p = _walk(op[1], buf, p, end, vals, rec)
    return p


def _struct_of(places: list[tuple[int, str, int]]) -> tuple[Callable, list[int]]:
    """One unpacker of the values at ``(byte offset, format char, slot)`` places (from byte 0)
    and the slots in its order."""
    fmt, at, slots = "<", 0, []
    for off, ch, slot in sorted(places):
        if off < at:
            raise Unsupported("overlapping fields")
        fmt += "x" * (off - at) + ch
        at = off + struct.calcsize(ch)
        slots.append(slot)
    return struct.Struct(fmt).unpack_from, slots


class _Layout:
    """A message's layout, remembered from one walk: the bytes that fix where its fields lie
    (everything but the values: lengths, names, padding) and where the needed values are. A
    message of the same length with the same such bytes has the same layout, so its values
    are read with one unpack, without walking."""

    __slots__ = ("fixed", "unpack", "slots", "template")

    def __init__(self, buf: Any, prefix: int, vals: list, regions: list, where: dict):
        edges, at = [(0, 4)], 4 + prefix
        for a, b in sorted(regions):
            if a > at:
                edges.append((at, a))
            at = max(at, b)
        if at < len(buf):
            edges.append((at, len(buf)))
        self.fixed = [(a, b, bytes(buf[a:b])) for a, b in edges]
        self.unpack, self.slots = _struct_of([(o, ch, s) for s, (o, ch) in where.items()])
        self.template = list(vals)
        for s in where:
            self.template[s] = None

    def read(self, buf: Any) -> list | None:
        for a, b, v in self.fixed:
            if buf[a:b] != v:
                return None
        vals = self.template.copy()
        for s, v in zip(self.slots, self.unpack(buf, 0)):
            vals[s] = v
        return vals


def _names(n: int, raw: bytes) -> tuple[str, ...]:
    out, p = [], 0
    for _ in range(n):
        p = (p + 3) & -4     # raw starts 4-aligned in the data
        m = _U32(raw, p)[0]
        out.append(raw[p + 4:p + 3 + m].decode())
        p += 4 + m
    return tuple(out)


# ----------------------------------------------------------------------------- per topic
def _row_maker(entry: FieldEntry, slots: list[list[int]]) -> Callable[[list], tuple | None]:
    """Values of a ``fields`` entry: each value one slot, or four (x, y, z, w) for a yaw."""
    scale = entry.scale or (1.0,) * entry.width
    offset = entry.offset or (0.0,) * entry.width
    plain = not entry.scale and not entry.offset
    flat = [g[0] for g in slots] if all(len(g) == 1 for g in slots) else None

    def make(vals: list) -> tuple | None:
        if flat is not None:
            out = [vals[s] for s in flat]
            if None in out:
                return None
            out = tuple(map(float, out))
        else:
            out = []
            for g in slots:
                if len(g) == 4:
                    x, y, z, w = (vals[s] for s in g)
                    v = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
                else:
                    v = vals[g[0]]
                    if v is None:
                        return None
                out.append(float(v))
            out = tuple(out)
        if plain:
            return out
        return tuple(v * s + o for v, s, o in zip(out, scale, offset))
    return make


def _joint_maker(entry: FieldEntry, names_slot: int, seq_slot: int, joint_fmt: str
                 ) -> Callable[[list, Any], tuple | None]:
    """Values of the entry's joints: the joints are looked up by name once per distinct list of
    names (cached by its bytes), then read with one ``unpack_from`` of their offsets."""
    cache: dict[bytes, tuple | None] = {}   # by the names' bytes (the field's type is fixed)
    wanted = entry.joints
    floats = joint_fmt in "fd"
    scale = entry.scale or (1.0,) * entry.width
    offset = entry.offset or (0.0,) * entry.width
    plain = not entry.scale and not entry.offset

    def make(vals: list, buf: Any) -> tuple | None:
        n, raw = vals[names_slot]
        start, count, fmt = vals[seq_slot]
        how = cache.get(raw, False)
        if how is False:
            try:
                names = _names(n, raw)
            except UnicodeDecodeError:
                raise CdrError("joint name not UTF-8") from None
            how = _joint_reader(names, wanted, fmt)
            if len(cache) < 64:
                cache[raw] = how
        if how is None or count != n:      # a joint missing; e.g. no velocities in this message
            return None
        out = how[1](buf, start + how[0])
        if plain:
            return out if floats else tuple(map(float, out))
        return tuple(float(v) * s + o for v, s, o in zip(out, scale, offset))
    return make


def _joint_reader(names: tuple[str, ...], wanted: tuple[str, ...], fmt: str
                  ) -> tuple[int, Callable] | None:
    """``(byte offset of the first wanted value, unpacker of the wanted values in spec
    order)`` for a message naming its joints ``names``; None when one is missing."""
    pos = {nm: i for i, nm in enumerate(names)}
    if not all(j in pos for j in wanted):
        return None
    idx = [pos[j] for j in wanted]
    size = struct.calcsize(fmt)
    lo = min(idx)
    if idx == list(range(lo, lo + len(idx))):          # in order and contiguous: one read
        return lo * size, _unpacker(f"{len(idx)}{fmt}")
    readers = [_unpacker(fmt) for _ in idx]
    offs = [(i - lo) * size for i in idx]

    def unpack(buf: Any, at: int) -> tuple:
        return tuple(r(buf, at + o)[0] for r, o in zip(readers, offs))
    return lo * size, unpack


def compile_topic(typestore: Any, msgtype: str, entries: Sequence[FieldEntry],
                  want_stamp: bool) -> Callable[[Any], tuple[int, list] | None]:
    """A decoder ``raw CDR bytes -> (header stamp ns (0 when not wanted or unset), [values of
    each entry, or None])`` for messages of ``msgtype`` (entries already checked by
    :func:`~mce_irl_ros.io.sources.fields.compile_entry`). The decoder raises CdrError (or
    struct.error, for bytes shorter than a fixed field) for a damaged message and returns None
    for one not in little-endian XCDR1. Raises Unsupported for a layout it does not read."""
    count = [0]

    def slot_of() -> int:
        count[0] += 1
        return count[0] - 1

    need: dict = {}
    makers: list = []
    for e in entries:
        if e.joint_field:
            defs = dict(typestore.fielddefs[msgtype][1])
            if defs.get("name") != (_SEQUENCE, ((_BASE, ("string", 0)), 0)):
                raise Unsupported("joint names not a sequence<string>")
            jf = defs.get(e.joint_field)
            if jf is None or jf[0] != _SEQUENCE or jf[1][0][0] != _BASE or \
                    jf[1][0][1][0] not in _FMT:
                raise Unsupported(f"{e.joint_field} not a sequence of numbers")
            names = need.setdefault("name", ("names", slot_of()))
            seq = need.setdefault(e.joint_field, ("seq", slot_of()))
            if names[0] != "names" or seq[0] != "seq":
                raise Unsupported("a field used both whole and indexed")
            makers.append(("joints", _joint_maker(e, names[1], seq[1],
                                                  _FMT.get(jf[1][0][1][0], "d"))))
        else:
            slots = [_need_path(need, typestore, msgtype, p, slot_of) for p in e.fields]
            makers.append(("fields", _row_maker(e, slots)))
    stamp = None
    if want_stamp:
        hdr = need.setdefault("header", ("msg", {}))
        if hdr[0] != "msg" or dict(typestore.fielddefs[msgtype][1]).get("header") != (
                _NAME, HEADER):
            raise Unsupported("no header")
        st = hdr[1].setdefault("stamp", ("msg", {}))[1]
        stamp = (_leaf(st, "sec", slot_of), _leaf(st, "nanosec", slot_of))
    c = _Compiler(typestore)
    c.message(msgtype, need)
    head_unpack, static_slots = _struct_of([(4 + off, ch, slot) for off, ch, slot in c.static])
    static_end = c.pos          # the data length when the whole layout is fixed
    prefix = c.prefix
    static_where = {slot: (4 + off, ch) for off, ch, slot in c.static}
    ops = tuple(c.ops)
    n_slots = count[0]
    n_static = len(static_slots)
    simple = all(kind == "fields" for kind, _ in makers)
    row_makers = [m for _, m in makers]
    layouts: dict[int, _Layout] = {}     # by message length (a few layouts per topic)

    def walk(buf: Any) -> list:
        end = len(buf) - 4
        vals = [None] * n_slots
        if n_static:
            for slot, v in zip(static_slots, head_unpack(buf, 0)):
                vals[slot] = v
        if static_end is not None:
            p = static_end
        else:
            rec = ([], dict(static_where)) if len(layouts) < 8 else None
            p = _walk(ops, buf, prefix, end, vals, rec)
        if p > end or end - p > 3:
            raise CdrError("CDR message size mismatch")
        if static_end is None and rec is not None:
            layouts[len(buf)] = _Layout(buf, prefix, vals, rec[0], rec[1])
        return vals

    def decode(buf: Any) -> tuple[int, list] | None:
        if buf[0] != 0 or buf[1] != 1:
            return None
        lay = layouts.get(len(buf))
        vals = lay.read(buf) if lay is not None else None
        if vals is None:
            vals = walk(buf)
        t = 0
        if stamp is not None:
            t = int(vals[stamp[0]]) * 1_000_000_000 + int(vals[stamp[1]])
        if simple:
            return t, [m(vals) for m in row_makers]
        return t, [m(vals, buf) if kind == "joints" else m(vals) for (kind, _), m
                   in zip(makers, row_makers)]
    return decode
