"""Fuzz targets (docs/reliability.md "Fuzzing"): each ``target(data: bytes)`` feeds untrusted
bytes to one input surface and may only fail with that surface's documented error types
(:data:`ALLOWED`); anything else is a bug (a crash: it becomes a regression test in
tests/fuzz/regressions/).

* ``bag_reader``   - the bytes as the ``.mcap`` file of a bag (with the seed bag's valid
  metadata.yaml): open, ``info``, read every raw and decoded message -> ``io.bag.BagError``.
* ``metadata``     - the bytes as ``metadata.yaml`` of a bag (its .mcap file a valid one) ->
  ``io.bag.BagError``.
* ``conversion``   - message -> array conversion (``ros.conversions``): the first byte picks a
  message type; the rest is either CDR (decoded with the bag's rclpy-free codec; bytes that
  are not CDR of the type are out of scope: every subscriber drops them as 'undecodable') or
  drawn field values (lengths, floats incl. NaN/inf, stamps, ids, text) -> ``ConversionError``.
* ``params``       - the bytes as a ROS 2 params file checked against every node's ParamSpec,
  and the decoded YAML document and the values in its mappings checked by one parameter per
  distinct way of checking (kind, element kind, choices, bounds) -> ``ros.params.ParamError``.
"""
from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import struct
import tempfile
from collections import OrderedDict
from pathlib import Path

CORPUS = Path(__file__).with_name("corpus")
SEED_BAG = CORPUS / "seed_bag"   # a real bag written by io.bag.BagWriter (make_corpus.py)
#: scratch files on a tmpfs where there is one (a write + open costs ~2 ms on the disk here);
#: run_fuzz names a folder it removes afterwards (libFuzzer's exit skips atexit handlers)
_SCRATCH = os.environ.get("MCE_FUZZ_SCRATCH") or (
    "/dev/shm" if os.access("/dev/shm", os.W_OK) else None)


def _documented():
    from mce_irl_ros.io.bag import BagError
    from mce_irl_ros.ros.conversions import ConversionError
    from mce_irl_ros.ros.params import ParamError
    return BagError, ConversionError, ParamError


class _Workdir:
    """One scratch bag directory per process, rewritten for every input."""

    def __init__(self):
        self.root = Path(tempfile.mkdtemp(prefix="mce_fuzz_", dir=_SCRATCH))
        atexit.register(shutil.rmtree, self.root, True)
        self.bag = self.root / "bag"
        shutil.copytree(SEED_BAG, self.bag)
        self.mcap = next(p for p in sorted(self.bag.iterdir()) if p.suffix == ".mcap")
        self.mcap_bytes = self.mcap.read_bytes()
        self.meta_bytes = (self.bag / "metadata.yaml").read_bytes()

    def write(self, mcap: bytes, meta: bytes) -> Path:
        for name in os.listdir(self.bag):   # a reader may not leave extra files behind
            if name not in (self.mcap.name, "metadata.yaml"):
                p = self.bag / name
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        self.mcap.write_bytes(mcap)
        (self.bag / "metadata.yaml").write_bytes(meta)
        return self.bag


_WORK: _Workdir | None = None


def _work() -> _Workdir:
    global _WORK
    if _WORK is None:
        _WORK = _Workdir()
    return _WORK


# ------------------------------------------------------------------ YAML memo
# Parsing YAML is ~95% of a bag target's execution (pure-Python PyYAML, ~20 ms for the seed's
# 3 KB metadata.yaml, and every open parses it again: info + two readers = 3 parses of the same
# text). The parser is deterministic, so while a target runs the project's own parse functions
# (io.bag.format.safe_yaml_load, yaml.safe_load for params files) are wrapped by a memo keyed
# on the exact text: each distinct text is still parsed by the real parser once (its errors
# included, re-raised as the same type and message), and every caller gets a fresh copy.
# bag_reader's metadata.yaml never changes (parsed once per process); metadata and params
# parse each fuzzed text once instead of three / two times.
_MEMO: OrderedDict = OrderedDict()
_MEMO_SIZE = 32


def _fresh(v):
    """A deep copy of a YAML value (dict / list / set nested; scalars are immutable)."""
    t = type(v)
    if t is dict:
        return {k: _fresh(x) for k, x in v.items()}
    if t is list:
        return [_fresh(x) for x in v]
    if t is set:
        return set(v)
    return v


def _memo(fn, tag: str):
    def wrapped(text, *args, **kw):
        if args or kw or type(text) is not str:
            return fn(text, *args, **kw)
        key = (tag, text)
        hit = _MEMO.get(key)
        if hit is None:
            try:
                hit = (True, fn(text))
            except Exception as exc:  # noqa: BLE001 - replayed to the next caller as is
                hit = (False, exc)
            _MEMO[key] = hit
            if len(_MEMO) > _MEMO_SIZE:
                _MEMO.popitem(last=False)
        else:
            _MEMO.move_to_end(key)
        ok, v = hit
        if not ok:
            raise v.with_traceback(None)
        return _fresh(v)
    wrapped.__wrapped__ = fn
    return wrapped


@contextlib.contextmanager
def _yaml_memo():
    """Wrap the parse functions for the duration of one target call (not longer: the pytest
    process of test_fuzz_short shares these modules with every other test)."""
    import yaml

    from mce_irl_ros.io.bag import format as fmt

    saved = [(fmt, "safe_yaml_load", fmt.safe_yaml_load), (yaml, "safe_load", yaml.safe_load)]
    fmt.safe_yaml_load = _memo(fmt.safe_yaml_load, "bag")
    yaml.safe_load = _memo(yaml.safe_load, "safe_load")
    try:
        yield
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)


def _read_bag(path: Path) -> None:
    from mce_irl_ros.io import bag

    bag.info(path)
    with bag.BagReader(path, warn=False) as r:
        for _ in r.raw_messages():
            pass
    with bag.BagReader(path, warn=False, skip_corrupt=True) as r:
        for _ in r.messages():
            pass


def bag_reader(data: bytes) -> None:
    w = _work()
    with _yaml_memo():
        _read_bag(w.write(data, w.meta_bytes))


def metadata(data: bytes) -> None:
    w = _work()
    with _yaml_memo():
        _read_bag(w.write(w.mcap_bytes, data))


# ------------------------------------------------------------------ conversion
_TYPES = ("Transition", "Action", "Observation", "JointState", "EpisodeEvent", "RewardEstimate",
          "RewardModel", "ResendBatch")


class _Bytes:
    """A tiny FuzzedDataProvider (same on atheris and hypothesis)."""

    def __init__(self, data: bytes):
        self.d, self.i = data, 0

    def take(self, n: int) -> bytes:
        out = self.d[self.i:self.i + n]
        self.i += n
        return out.ljust(n, b"\0")

    def u8(self) -> int:
        return self.take(1)[0]

    def int(self, fmt: str = "<q") -> int:
        return struct.unpack(fmt, self.take(struct.calcsize(fmt)))[0]

    def f64(self) -> float:
        return struct.unpack("<d", self.take(8))[0]

    def floats(self) -> list[float]:
        n = self.u8()
        if n == 255:   # now and then a long array (the length limits)
            n = self.int("<H")
        small = self.u8() & 1
        return [(self.u8() - 128) / 100.0 if small else self.f64() for _ in range(n)]

    def text(self) -> str:
        n = self.u8()
        if n == 255:
            n = self.int("<H")
        return self.take(n).decode("utf-8", "replace")


def _classes():
    import mce_irl_interfaces.msg as m
    from sensor_msgs.msg import JointState
    return {t: (JointState if t == "JointState" else getattr(m, t)) for t in _TYPES}


def _stamp(msg, b: _Bytes) -> None:
    if hasattr(msg, "header"):
        msg.header.stamp.sec = b.int("<i")
        msg.header.stamp.nanosec = b.int("<I")
        msg.header.frame_id = b.text()


def _fill(t: str, msg, b: _Bytes) -> None:
    _stamp(msg, b)
    for name, ftype in msg.get_fields_and_field_types().items():
        if name == "header":
            continue
        try:
            if ftype.startswith("sequence<double") or ftype.startswith("sequence<float"):
                setattr(msg, name, b.floats())
            elif ftype in ("double", "float"):
                setattr(msg, name, b.f64())
            elif ftype == "boolean":
                setattr(msg, name, bool(b.u8() & 1))
            elif ftype in ("uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64",
                           "int64", "octet"):
                v = b.int("<q")
                setattr(msg, name, v if b.u8() & 1 else v % 256)
            elif ftype == "string":
                setattr(msg, name, b.text())
            elif ftype.startswith("sequence<string"):
                setattr(msg, name, [b.text() for _ in range(b.u8() % 8)])
            elif ftype.startswith("sequence<uint8") or ftype.startswith("sequence<octet"):
                setattr(msg, name, b.take(b.int("<H") % 4096))
        except (AssertionError, TypeError, ValueError, OverflowError):
            pass   # rclpy's own setter checks refuse it: no such message can be sent


def _check(t: str, msg) -> None:
    from mce_irl_ros.ros import conversions as conv

    if t == "Transition":
        conv.transition_from_msg(msg)
        conv.transition_from_msg(msg, state_dim=12, n_actions=7, action_dim=3)
    elif t == "Action":
        conv.action_from_msg(msg)
    elif t == "Observation":
        conv.observation_from_msg(msg)
    elif t == "JointState":
        conv.joint_state_from_msg(msg)
    elif t == "EpisodeEvent":
        conv.episode_event_from_msg(msg)
    elif t == "RewardEstimate":
        conv.reward_estimate_from_msg(msg, allow_nan=True)
    elif t == "RewardModel":
        conv.reward_model_from_msg(msg)
    elif t == "ResendBatch":
        conv.resend_items_from_msg(msg)


def conversion(data: bytes) -> None:
    if len(data) < 2:
        return
    t = _TYPES[data[0] % len(_TYPES)]
    cls = _classes()[t]
    if data[1] & 1:   # CDR bytes of the type
        from mce_irl_ros.io.bag import deserializer_for
        try:
            msg = deserializer_for(cls)(data[2:])
        except Exception:  # noqa: BLE001 - not CDR of this type: 'undecodable', out of scope
            return
    else:
        msg = cls()
        _fill(t, msg, _Bytes(data[2:]))
    _check(t, msg)


# ------------------------------------------------------------------ params
_SPECS = None


def _specs():
    global _SPECS
    if _SPECS is None:
        import importlib
        import pkgutil

        import mce_irl_ros.nodes as nodes
        specs = {}
        for mod in pkgutil.iter_modules(nodes.__path__):
            spec = getattr(importlib.import_module(f"mce_irl_ros.nodes.{mod.name}"), "PARAMS",
                           None)
            if spec is not None:
                specs[spec.node] = spec
        _SPECS = specs
    return _SPECS


def _checkers():
    """One parameter of every node per distinct way a value is checked (kind, list element
    kind, choices, bounds, exclusive minimum, dynamic typing): ~30 instead of every one."""
    global _CHECKERS
    if _CHECKERS is None:
        seen = {}
        for spec in _specs().values():
            for p in spec:
                elem = type(p.default[0]).__name__ if p.kind == "list" and p.default else ""
                key = (p.kind, elem, p.choices is not None, p.minimum is not None,
                       p.maximum is not None, p.exclusive_minimum, p.dynamic_typing)
                seen.setdefault(key, p)
        _CHECKERS = list(seen.values())
    return _CHECKERS


_CHECKERS = None


def _values(doc, limit: int = 64) -> list:
    """The document and the values nested in its mappings (node -> ros__parameters -> value),
    breadth first, at most ``limit``."""
    out, queue = [], [doc]
    while queue and len(out) < limit:
        v = queue.pop(0)
        out.append(v)
        if isinstance(v, dict):
            queue.extend(v.values())
    return out


def params(data: bytes) -> None:
    import yaml

    from mce_irl_ros.io.safe_yaml import CONSTRUCT_ERRORS
    from mce_irl_ros.ros.params import ParamError, validate_params_file

    specs = _specs()
    w = _work()
    path = w.root / "params.yaml"
    path.write_bytes(data)
    with _yaml_memo():
        try:
            validate_params_file(path, specs)
        except ParamError:
            pass   # documented; the values are still checked below where the YAML parses
        try:   # the text as load_params_file reads it (universal newlines): one parse for both
            value = yaml.safe_load(data.decode("utf-8", "replace").replace("\r\n", "\n")
                                   .replace("\r", "\n"))
        except (yaml.YAMLError, RecursionError, *CONSTRUCT_ERRORS):
            return   # load_params_file turned it into a ParamError (checked above)
    for v in _values(value):
        for p in _checkers():
            try:
                p.check(v)
            except ParamError:
                pass


TARGETS = {"bag_reader": bag_reader, "metadata": metadata, "conversion": conversion,
           "params": params}


def allowed() -> tuple[type, ...]:
    """The documented error types: every target may raise these, nothing else."""
    return _documented()


#: Crashes found and not fixed yet, per target: the error type to tolerate in the long runs so
#: the fuzzer goes on looking for others (their inputs belong in tests/fuzz/regressions/<target>/
#: once fixed, where test_fuzz_short replays them). None open: those found are fixed - a non-UTF-8
#: params file raising UnicodeDecodeError, and YAML nested a few thousand levels deep raising
#: RecursionError in metadata.yaml and in params files (tests/fuzz/regressions/<target>/).
KNOWN: dict[str, tuple[type, ...]] = {}


def run_one(name: str, data: bytes, *, known_ok: bool = True) -> None:
    """Run target ``name`` on ``data``; re-raise anything not in :func:`allowed` (nor, with
    ``known_ok``, in :data:`KNOWN`)."""
    ok = allowed() + (KNOWN.get(name, ()) if known_ok else ())
    try:
        TARGETS[name](data)
    except ok:
        pass
