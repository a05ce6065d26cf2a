"""Typed ROS parameter specs: one table per node, declared with descriptions and ranges.

Each node module defines its parameters once, as a :class:`ParamSpec` of :class:`Param` rows
(name, default, description, range or choices, read-only).  The same table

* declares the parameters on the node with a ``ParameterDescriptor`` carrying the description,
  an ``IntegerRange`` / ``FloatingPointRange`` and the read-only flag, so that
  ``ros2 param describe /learner iterations`` shows them (:meth:`ParamSpec.declare`);
* validates values without rclpy (:meth:`Param.check`), which is what the start-up checks, the
  ``ros2 param set`` callback (:meth:`ParamSpec.check_update`) and the YAML file check
  (:func:`validate_params_file`) all call.

Errors are :class:`ParamError` (a ``ValueError``) and always name the parameter.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

__all__ = ["Param", "ParamSpec", "ParamError", "ConfigError", "validate_params_file",
           "load_params_file"]

_INT64_MAX = 2**63 - 1
_INT64_MIN = -(2**63)


class ConfigError(Exception):
    """A start-up error (bad parameter value, missing file): one line, exit code 2 from
    :func:`mce_irl_ros.ros.runtime.run`."""


class ParamError(ValueError):
    """A parameter value (or a params file entry) that the spec refuses; names the parameter."""


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, (list, tuple)):
        return "list"
    raise TypeError(f"unsupported parameter default {default!r}")


_KIND_WORDS = {"bool": "a bool (true/false)", "int": "an integer", "float": "a number",
               "str": "a string"}


def _show(value: Any) -> str:
    """``repr`` for an error message: at most 200 characters, and never failing (an int of
    over 4300 decimal digits, e.g. ``0x`` and 3,600 hex digits in a params file, has none)."""
    try:
        text = repr(value)
    except ValueError:
        return (f"an integer of {value.bit_length()} bits" if isinstance(value, int)
                else f"a {type(value).__name__} holding such an integer")
    return text if len(text) <= 200 else text[:200] + "..."


@dataclass(frozen=True)
class Param:
    """One ROS parameter: its type is the type of ``default``.

    ``minimum``/``maximum`` become the descriptor's range (``exclusive_minimum`` is checked
    here and shown in ``additional_constraints``, since ROS ranges are closed); ``choices``
    restricts a value to a set; ``read_only=False`` lets ``ros2 param set`` change it at run
    time (the node decides what a change does).  ``dynamic_typing`` skips the type check (a
    parameter whose type depends on another).
    """

    name: str
    default: Any
    description: str
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    read_only: bool = True
    dynamic_typing: bool = False
    constraints: str = ""

    @property
    def kind(self) -> str:
        return _kind(self.default)

    def type_words(self) -> str:
        if self.kind == "list":
            if self.default:
                return f"a list of {_KIND_WORDS[_kind(self.default[0])].split(' ', 1)[1]}s"
            return "a list"
        return _KIND_WORDS[self.kind]

    def constraint_text(self) -> str:
        parts = [self.constraints] if self.constraints else []
        if self.choices is not None:
            parts.append("one of " + ", ".join(repr(c) for c in self.choices))
        if self.minimum is not None:
            parts.append(f"{'>' if self.exclusive_minimum else '>='} {self.minimum:g}")
        if self.maximum is not None:
            parts.append(f"<= {self.maximum:g}")
        return "; ".join(parts)

    # ---- validation (no rclpy)
    def check(self, value: Any) -> Any:
        """The value, normalised (tuples to lists, ints to floats for float parameters), or
        :class:`ParamError` naming the parameter and what it must be."""
        name = self.name
        if self.dynamic_typing:
            return value
        kind = self.kind
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"parameter {name!r} must be a bool (true/false), "
                                 f"got {_show(value)}")
        elif kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(f"parameter {name!r} must be a number, got {_show(value)}")
            try:
                value = float(value)
            except OverflowError:   # an integer beyond a double (found while fuzzing)
                raise ParamError(f"parameter {name!r} must be finite, got {_show(value)}") \
                    from None
            if not math.isfinite(value):
                raise ParamError(f"parameter {name!r} must be finite, got {_show(value)}")
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamError(f"parameter {name!r} must be an integer, got {_show(value)}")
        elif kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"parameter {name!r} must be a string, got {_show(value)}")
        else:
            if value is None or (isinstance(value, (bytes, bytearray)) and not value):
                value = []
            if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
                raise ParamError(f"parameter {name!r} must be {self.type_words()}, "
                                 f"got {_show(value)}")
            value = list(value)
            if self.default:   # the element type of a non-empty default
                value = [self._element(i, v) for i, v in enumerate(value)]
        if self.choices is not None and value not in self.choices:
            raise ParamError(f"parameter {name!r} must be one of "
                             f"{', '.join(repr(c) for c in self.choices)}; got {_show(value)}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            lo, hi = self.minimum, self.maximum
            if lo is not None and (value < lo or (self.exclusive_minimum and value == lo)):
                raise ParamError(f"parameter {name!r} must be "
                                 f"{'>' if self.exclusive_minimum else '>='} {lo:g}, "
                                 f"got {_show(value)}")
            if hi is not None and value > hi:
                raise ParamError(f"parameter {name!r} must be <= {hi:g}, got {_show(value)}")
        return value

    def _element(self, i: int, v: Any) -> Any:
        kind = _kind(self.default[0])
        ok = {"bool": isinstance(v, bool), "str": isinstance(v, str),
              "int": isinstance(v, int) and not isinstance(v, bool),
              "float": isinstance(v, (int, float)) and not isinstance(v, bool)}.get(kind, True)
        if not ok:
            raise ParamError(f"parameter {self.name!r} must be {self.type_words()}, got "
                             f"{_show(v)} at index {i}")
        try:
            return float(v) if kind == "float" else v
        except OverflowError:
            raise ParamError(f"parameter {self.name!r} must be {self.type_words()}, got "
                             f"{_show(v)} at index {i}") from None

    # ---- ROS descriptor
    def descriptor(self) -> Any:
        """The ``rcl_interfaces/ParameterDescriptor`` of this parameter (description, range,
        read-only, additional constraints)."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        kind = self.kind
        # float parameters take integer overrides too (-p rate:=2), so their type is dynamic;
        # an empty list default has no element type to fix.
        dyn = self.dynamic_typing or kind == "float" or (kind == "list" and not self.default)
        d = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                additional_constraints=self.constraint_text(),
                                dynamic_typing=dyn)
        if self.minimum is not None or self.maximum is not None:
            if kind == "int":
                lo = _INT64_MIN if self.minimum is None else int(math.ceil(self.minimum))
                hi = _INT64_MAX if self.maximum is None else int(math.floor(self.maximum))
                d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
            elif kind == "float":
                lo = -sys.float_info.max if self.minimum is None else float(self.minimum)
                hi = sys.float_info.max if self.maximum is None else float(self.maximum)
                d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi,
                                                             step=0.0)]
        return d


class ParamSpec(Sequence):
    """The parameters of one node, in declaration order."""

    def __init__(self, node: str, params: Iterable[Param]):
        self.node = node
        self._params = tuple(params)
        self._by_name = {p.name: p for p in self._params}
        if len(self._by_name) != len(self._params):
            raise ValueError(f"{node}: duplicate parameter names")

    def __getitem__(self, i):  # type: ignore[override]
        return self._params[i]

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self) -> Iterator[Param]:
        return iter(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def __add__(self, other: Iterable[Param]) -> ParamSpec:
        return ParamSpec(self.node, [*self._params, *other])

    def defaults(self) -> dict[str, Any]:
        return {p.name: (list(p.default) if isinstance(p.default, tuple) else p.default)
                for p in self._params}

    def check_values(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Every parameter's checked value (defaults for the missing ones); unknown names are
        refused."""
        unknown = sorted(set(values) - set(self._by_name))
        if unknown:
            raise ParamError(f"{self.node}: unknown parameter(s) {', '.join(unknown)} "
                             f"(known: {', '.join(self._by_name)})")
        out = self.defaults()
        for name, v in values.items():
            out[name] = self._by_name[name].check(v)
        return out

    def declare(self, node: Any) -> SimpleNamespace:
        """Declare every parameter on the rclpy ``node`` and return the checked values as
        attributes (``p.iterations``).  Raises :class:`ParamError` with the parameter named."""
        from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

        values = {}
        for p in self._params:
            default = list(p.default) if isinstance(p.default, tuple) else p.default
            try:
                declared = node.declare_parameter(p.name, default, p.descriptor())
            except InvalidParameterTypeException:
                given = node._parameter_overrides.get(p.name)
                got = f"{given.value!r} ({given.type_.name.lower()})" if given is not None else "?"
                raise ParamError(f"parameter {p.name!r} must be {p.type_words()}, "
                                 f"got {got}") from None
            except InvalidParameterValueException as exc:
                given = node._parameter_overrides.get(p.name)
                if given is not None:
                    p.check(given.value)  # our words for what rclpy refused (e.g. a range)
                raise ParamError(f"parameter {p.name!r}: {exc}") from None
            values[p.name] = p.check(declared.value)
        return SimpleNamespace(**values)

    def check_update(self, parameters: Iterable[Any]) -> str | None:
        """For an ``add_on_set_parameters_callback``: the reason to refuse a ``ros2 param set``
        (``None`` to accept).  Unknown names are left to rclpy."""
        for prm in parameters:
            p = self._by_name.get(prm.name)
            if p is None:
                continue
            if p.read_only:
                return f"parameter {p.name!r} is read-only (set it at start-up)"
            try:
                p.check(prm.value)
            except ParamError as exc:
                return str(exc)
        return None


# --------------------------------------------------------------------------- params files

def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node_name: {param: value}}`` from a ROS 2 params file (``node: {ros__parameters:
    {...}}``, with ``/**`` or a namespace path allowed as the node key)."""
    import yaml

    from mce_irl_ros.io.safe_yaml import CONSTRUCT_ERRORS, construct_error_text, int_over_64_bits

    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ParamError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamError(f"{path}: not valid YAML: {exc}") from None
    except RecursionError:   # PyYAML's composer recurses per level ([[[[...: the fuzzer's)
        raise ParamError(f"{path}: not valid YAML: collections nested too deeply") from None
    except CONSTRUCT_ERRORS as exc:   # PyYAML's constructors: 2001-02-30, !!int 1a, !!int
        # alone (IndexError: found by the params fuzz target), an integer of over 4300 digits
        raise ParamError(f"{path}: not valid YAML: a value cannot be constructed "
                         f"({construct_error_text(exc)})") from None
    bits = int_over_64_bits(data)
    if bits:   # ROS integer parameters are int64; such an int has no decimal text at all
        raise ParamError(f"{path}: an integer of {bits} bits (ROS integers are 64-bit)")
    if not isinstance(data, dict):
        raise ParamError(f"{path}: a params file is a mapping of node names")
    out: dict[str, dict[str, Any]] = {}
    for key, body in data.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} or \
                not isinstance(body["ros__parameters"], dict):
            raise ParamError(f"{path}: {_show(key)} must hold exactly one 'ros__parameters' "
                             "mapping")
        out[str(key).rsplit("/", 1)[-1]] = dict(body["ros__parameters"])
    return out


def validate_params_file(path: str | Path, specs: Mapping[str, ParamSpec]) -> list[str]:
    """Check every entry of a params file against the node specs (``{node: spec}``); returns
    the problems, each naming the file, node and key (empty when the file is valid).  A node
    key ``**`` is checked against every spec that has the parameter."""
    problems = []
    for node, values in load_params_file(path).items():
        targets = list(specs.values()) if node == "**" else [specs.get(node)]
        if targets == [None]:
            problems.append(f"{path}: unknown node {node!r} (known: {', '.join(sorted(specs))})")
            continue
        for name, value in values.items():
            owners = [s for s in targets if name in s]
            if not owners:
                problems.append(f"{path}: {node}: unknown parameter {name!r}")
                continue
            for spec in owners:
                try:
                    spec.get(name).check(value)
                except ParamError as exc:
                    problems.append(f"{path}: {node}: {exc}")
    return problems
