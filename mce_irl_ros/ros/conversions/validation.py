"""Validation helpers of the message conversions: :class:`ConversionError`, the size limits,
float-array checks (:func:`as_vector`), integer / string checks, and header stamps.

Float arrays are handed to the messages as ``array.array('d')`` (what the generated classes
store; no per-element checks) and read back with ``np.frombuffer`` (no copy; the checks here
return copies so the message can be reused). Only ``numpy`` and ``array`` are imported;
``builtin_interfaces`` lazily.
"""
from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "ConversionError", "REASONS", "MAX_ARRAY_LEN", "MAX_ABS_VALUE", "MAX_STRING_LEN",
    "MAX_METADATA_LEN", "as_vector", "to_float_array", "ns_to_time", "time_to_ns", "set_stamp",
    "header_ns",
]

#: Reasons a ConversionError can give (used as counter keys by the nodes).
REASONS = ("wrong_length", "non_finite", "too_large", "out_of_range", "not_integer",
           "wrong_type", "inconsistent", "duplicate", "out_of_order", "unknown_episode")

#: Longest float array accepted from the wire unless a caller says otherwise.
MAX_ARRAY_LEN = 4096
#: Largest magnitude accepted in observations / states (positions of a few metres, speeds of a
#: few m/s; anything this big is garbage, not physics).
MAX_ABS_VALUE = 1.0e6
#: Longest string accepted in a header.frame_id, a reward_model_id, an algorithm / task name or
#: a joint name (a frame id is copied into every reply: no unbounded amplification).
MAX_STRING_LEN = 256
#: Longest RewardModel.metadata_json accepted (as reward_model_io.MAX_METADATA_BYTES).
MAX_METADATA_LEN = 256 * 1024

_U32 = 2 ** 32 - 1
_U64 = 2 ** 64 - 1


class ConversionError(ValueError):
    """A message (or a value for one) is malformed.

    ``field`` names the offending field (``"transition.state"``, ``"action[1]"``),
    ``reason`` is one of :data:`REASONS`, ``str(exc)`` is ``"<field>: <what was wrong>"``.
    """

    def __init__(self, field: str, reason: str, detail: str):
        super().__init__(f"{field}: {detail}")
        self.field = field
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- arrays


def _buffer_view(values: Any) -> np.ndarray:
    """A float64 numpy view of an array.array('d') / ndarray / sequence (copy if needed)."""
    if isinstance(values, array.array):
        if values.typecode == "d":
            return np.frombuffer(values, dtype=np.float64) if len(values) else np.empty(0)
        return np.asarray(values, dtype=np.float64)
    if isinstance(values, np.ndarray):
        return values
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(str(exc)) from None



def _check_count(field: str, n: int, max_len, length, lengths) -> None:
    """The element-count checks of :func:`as_vector` and its short-array fast path, in order."""
    if max_len is not None and n > max_len:
        raise ConversionError(field, "too_large", f"too large ({n} elements, at most {max_len})")
    if length is not None and n != length:
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {length}")
    if lengths is not None and n not in lengths:
        exp = " or ".join(str(k) for k in lengths)
        raise ConversionError(field, "wrong_length", f"wrong length {n}, expected {exp}")

def as_vector(values: Any, field: str, *, length: int | None = None,
              lengths: Sequence[int] | None = None, max_len: int = MAX_ARRAY_LEN,
              max_abs: float | None = MAX_ABS_VALUE, low: float | None = None,
              high: float | None = None, allow_nan: bool = False,
              copy: bool = True) -> np.ndarray:
    """Validate ``values`` as a 1-D float vector and return it as float64 ndarray.

    Checks, in order: a 1-D numeric array (``wrong_type``), at most ``max_len`` elements
    (``too_large``), length ``length`` / one of ``lengths`` (``wrong_length``), every
    element finite (``non_finite``; NaN tolerated with ``allow_nan``), ``|x| <= max_abs``
    (``too_large``) and ``low <= x <= high`` (``out_of_range``).
    """
    if type(values) is array.array and values.typecode == "d" and len(values) <= _SMALL:
        return _as_small_vector(values, field, length, lengths, max_len, max_abs, low, high,
                                allow_nan)
    try:
        v = _buffer_view(values)
    except TypeError as exc:
        raise ConversionError(field, "wrong_type", f"not a float array ({exc})") from None
    if v.dtype.kind not in "fiub":
        raise ConversionError(field, "wrong_type", f"not a float array (dtype {v.dtype})")
    if v.ndim != 1:
        raise ConversionError(field, "wrong_type", f"expected a 1-D array, got shape {v.shape}")
    n = v.shape[0]
    _check_count(field, n, max_len, length, lengths)
    if v.dtype != np.float64:
        v = v.astype(np.float64)
        copy = False
    if n:
        finite = np.isfinite(v)
        if not finite.all():
            bad = ~finite
            if allow_nan:
                bad &= ~np.isnan(v)
            if bad.any():
                i = int(np.argmax(bad))
                raise ConversionError(f"{field}[{i}]", "non_finite",
                                      f"{float(v[i])!r} is not finite")
            vv = np.where(finite, v, 0.0)
        else:
            vv = v
        if max_abs is not None:
            big = np.abs(vv) > max_abs
            if big.any():
                i = int(np.argmax(big))
                raise ConversionError(f"{field}[{i}]", "too_large",
                                      f"{float(v[i])!r} is too large (|x| > {max_abs:g})")
        if low is not None or high is not None:
            lo = -np.inf if low is None else low
            hi = np.inf if high is None else high
            out = (vv < lo) | (vv > hi)
            if out.any():
                i = int(np.argmax(out))
                raise ConversionError(f"{field}[{i}]", "out_of_range",
                                      f"{float(v[i])!r} is out of range [{lo:g}, {hi:g}]")
    return v.copy() if copy else v


_SMALL = 32
_INF = math.inf


def _as_small_vector(values: array.array, field: str, length: int | None,
                     lengths: Sequence[int] | None, max_len: int | None,
                     max_abs: float | None, low: float | None, high: float | None,
                     allow_nan: bool) -> np.ndarray:
    """as_vector for a short array.array('d') (a message field): the same checks in the same
    order with python floats, ~5x faster than the numpy path for a handful of values."""
    n = len(values)
    _check_count(field, n, max_len, length, lengths)
    if not n:
        return np.empty(0)
    for i, x in enumerate(values):
        if x - x != 0.0 and not (allow_nan and x != x):  # inf - inf and nan - nan are nan
            raise ConversionError(f"{field}[{i}]", "non_finite", f"{x!r} is not finite")
    if max_abs is not None:
        for i, x in enumerate(values):
            if x > max_abs or x < -max_abs:
                raise ConversionError(f"{field}[{i}]", "too_large",
                                      f"{x!r} is too large (|x| > {max_abs:g})")
    if low is not None or high is not None:
        lo = -_INF if low is None else low
        hi = _INF if high is None else high
        for i, x in enumerate(values):
            if x < lo or x > hi:
                raise ConversionError(f"{field}[{i}]", "out_of_range",
                                      f"{x!r} is out of range [{lo:g}, {hi:g}]")
    return np.frombuffer(values, dtype=np.float64).copy()


def to_float_array(values: Any) -> array.array:
    """``array.array('d')`` of ``values`` (the storage type of float64[] message fields)."""
    if isinstance(values, array.array) and values.typecode == "d":
        return values
    v = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    return array.array("d", v.tobytes())


def _u32_array(values: Any, field: str = "uint32[]") -> array.array:
    v = np.ascontiguousarray(values).reshape(-1)
    if v.size and (v.dtype.kind not in "iu" and not np.all(v == np.round(v))):
        raise ConversionError(field, "not_integer", f"non-integer values {v.tolist()}")
    if v.size and (v.min() < 0 or v.max() > _U32):
        raise ConversionError(field, "out_of_range", f"values {v.tolist()} not in uint32")
    return array.array("I", v.astype(np.uint32).tobytes())


def _check_uint(value: Any, field: str, maximum: int) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ConversionError(field, "wrong_type", f"expected an integer, got {value!r}")
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value) or not float(value).is_integer():
            raise ConversionError(field, "not_integer", f"expected an integer, got {value!r}")
    try:
        iv = int(value)
    except (TypeError, ValueError):
        raise ConversionError(field, "wrong_type", f"expected an integer, got {value!r}") from None
    if not 0 <= iv <= maximum:
        raise ConversionError(field, "out_of_range", f"{iv} is out of range [0, {maximum}]")
    return iv


# --------------------------------------------------------------------------- time


def ns_to_time(ns: int, out: Any = None) -> Any:
    """builtin_interfaces/Time from integer nanoseconds (``out`` is filled if given)."""
    if out is None:
        from builtin_interfaces.msg import Time

        out = Time()
    ns = int(ns)
    out.sec = ns // 1_000_000_000
    out.nanosec = ns % 1_000_000_000
    return out


def time_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _check_str(value: Any, field: str, max_len: int = MAX_STRING_LEN) -> str:
    v = str(value)
    if len(v) > max_len:
        raise ConversionError(field, "too_large",
                              f"too large ({len(v)} characters, at most {max_len})")
    return v


def header_ns(msg: Any, what: str) -> int:
    """Validate ``msg.header`` (frame_id at most :data:`MAX_STRING_LEN` characters, nanosec
    below 1e9) and return its stamp in integer nanoseconds."""
    h = msg.header
    if len(h.frame_id) > MAX_STRING_LEN:
        raise ConversionError(f"{what}.header.frame_id", "too_large",
                              f"too large ({len(h.frame_id)} characters, at most "
                              f"{MAX_STRING_LEN})")
    st = h.stamp
    if st.nanosec >= 1_000_000_000:
        raise ConversionError(f"{what}.header.stamp.nanosec", "out_of_range",
                              f"{st.nanosec} is not below 1e9")
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def set_stamp(msg: Any, stamp_ns: int | None, frame_id: str | None = None) -> None:
    """Fill ``msg.header`` (stamp from ns, optional frame_id)."""
    if stamp_ns is not None:
        ns_to_time(stamp_ns, msg.header.stamp)
    if frame_id:
        msg.header.frame_id = frame_id
