"""The demonstration source spec: how to make (state, action, next state) transitions out of
the topics of bags recorded by any tool (a YAML file, or the same mapping as learner parameters).

A spec (every key but ``state`` / ``action`` optional; unknown keys are errors naming the key)::

    name: my_robot
    state:                              # entries concatenated in this order
      - topic: /joint_states
        type: sensor_msgs/msg/JointState  # optional: checked against the bag
        field: position                 # JointState: position | velocity | effort
        joints: [shoulder, elbow]       # in this order, whatever order the messages use
      - topic: /odom
        fields: [x, y, yaw, twist.twist.linear.x]   # paths or the type's aliases
        clock: log                      # per-topic override of timing.clock
    action:
      - topic: /cmd_vel
        fields: [linear.x, angular.z]
        scale: [1.0, 0.5]               # value * scale + offset (a number or one per field)
        offset: 0.0
    timing:
      clock: header                     # header (falls back to log time) | log
      rate_hz: 10.0                     # resample at this rate; 0 = the first state topic's messages
      pairing: hold                     # hold (latest value) | nearest (within tolerance_s)
      tolerance_s: 0.0                  # hold: max age (0 = any); nearest: max |dt| (required)
    episodes:
      by: gap                           # gap | marker | bag
      gap_s: 0.5                        # by: gap
      marker_topic: /episode            # by: marker (EpisodeEvent, std_msgs Bool or Empty)
      window_steps: 0                   # > 0: cut every episode into windows of this many steps
      min_steps: 1                      # shorter episodes are dropped (counted)
    tabular:                            # for tabular learners (grid over state dims)
      dims: [0, 1]
      bins: [6, 6]
      low: [-1, -1]                     # omitted: taken from the data
      high: [1, 1]
      actions: king_moves               # king_moves ([-1,1]^2 commands) | index ([a])

``kind: transition`` (optional ``topic``) is the built-in spec of the project's own Transition
bags: it reads them through :func:`mce_irl_ros.io.bag.read_transitions`.
"""
from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml

from mce_irl_ros.io.bag import BagError
from mce_irl_ros.io.safe_yaml import safe_yaml_load

__all__ = ["SourceError", "SpecError", "FieldEntry", "Timing", "Episodes", "TabularSpec", "SourceSpec",
           "load_spec", "spec_from_dict", "TRANSITION_SPEC", "JOINT_FIELDS", "CLOCKS",
           "PAIRINGS", "EPISODE_RULES", "ACTION_KINDS"]

JOINT_FIELDS = ("position", "velocity", "effort")
CLOCKS = ("header", "log")
PAIRINGS = ("hold", "nearest")
EPISODE_RULES = ("gap", "marker", "bag")
ACTION_KINDS = ("king_moves", "index", "none")


class SourceError(BagError):
    """A bag that does not fit a spec (a topic or field it lacks, a type without definition);
    the message names the bag and lists what it has."""


class SpecError(ValueError):
    """A spec that cannot be used; the message names the key (``state[1].joints``)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"source spec: {key}: {message}")
        self.key = key


@dataclass(frozen=True)
class FieldEntry:
    """One state or action entry: a topic and the values taken from each of its messages."""

    topic: str
    fields: tuple[str, ...] = ()        # paths (or aliases) into the message
    joint_field: str = ""               # JointState: position | velocity | effort
    joints: tuple[str, ...] = ()        # JointState joint names, in spec order
    type: str = ""                      # expected message type ('' = whatever the bag has)
    clock: str = ""                     # '' = timing.clock
    scale: tuple[float, ...] = ()       # per value (empty = 1)
    offset: tuple[float, ...] = ()      # per value (empty = 0)
    key: str = ""                       # where in the spec ("state[0]")

    @property
    def width(self) -> int:
        return len(self.joints) if self.joint_field else len(self.fields)

    def labels(self) -> list[str]:
        if self.joint_field:
            return [f"{self.topic}:{self.joint_field}[{j}]" for j in self.joints]
        return [f"{self.topic}:{f}" for f in self.fields]


@dataclass(frozen=True)
class Timing:
    clock: str = "header"
    rate_hz: float = 0.0
    pairing: str = "hold"
    tolerance_s: float = 0.0


@dataclass(frozen=True)
class Episodes:
    by: str = "gap"
    gap_s: float = 0.5
    marker_topic: str = ""
    window_steps: int = 0
    min_steps: int = 1


@dataclass(frozen=True)
class TabularSpec:
    dims: tuple[int, ...] = (0, 1)
    bins: tuple[int, ...] = ()
    low: tuple[float, ...] | None = None
    high: tuple[float, ...] | None = None
    actions: str = "king_moves"


@dataclass(frozen=True)
class SourceSpec:
    """A parsed, checked spec (see the module docstring)."""

    name: str = "source"
    kind: str = "topics"                # topics | transition (the project's own bags)
    topic: str = ""                     # kind transition: the Transition topic ('' = every one)
    state: tuple[FieldEntry, ...] = ()
    action: tuple[FieldEntry, ...] = ()
    timing: Timing = field(default_factory=Timing)
    episodes: Episodes = field(default_factory=Episodes)
    tabular: TabularSpec | None = None
    path: str = ""                      # the file it came from

    @property
    def state_dim(self) -> int:
        return sum(e.width for e in self.state)

    @property
    def action_dim(self) -> int:
        return sum(e.width for e in self.action)

    def state_labels(self) -> list[str]:
        return [lab for e in self.state for lab in e.labels()]

    def action_labels(self) -> list[str]:
        return [lab for e in self.action for lab in e.labels()]

    def topics(self) -> list[str]:
        """Every topic the spec reads (state, action, marker), each once, in spec order."""
        names = [e.topic for e in self.state + self.action]
        if self.episodes.by == "marker":
            names.append(self.episodes.marker_topic)
        return list(dict.fromkeys(names))


#: The built-in spec of the project's own Transition bags.
TRANSITION_SPEC = SourceSpec(name="transition", kind="transition")


# ----------------------------------------------------------------------------- parsing
def _keys(d: Any, key: str, allowed: Sequence[str]) -> Mapping:
    if not isinstance(d, Mapping):
        raise SpecError(key, f"must be a mapping, got {type(d).__name__}")
    unknown = [k for k in d if k not in allowed]
    if unknown:
        raise SpecError(f"{key}.{unknown[0]}" if key else str(unknown[0]),
                        f"unknown key (allowed: {', '.join(allowed)})")
    return d


def _str(v: Any, key: str, *, empty: bool = False) -> str:
    if not isinstance(v, str) or (not empty and not v.strip()):
        raise SpecError(key, f"must be a{'' if empty else ' non-empty'} string, got {v!r}")
    return v.strip()


def _num(v: Any, key: str, *, lo: float | None = 0.0, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v in (float("inf"),
                                                                                   float("-inf")):
        raise SpecError(key, f"must be a finite number, got {v!r}")
    if integer and int(v) != v:
        raise SpecError(key, f"must be an integer, got {v!r}")
    if lo is not None and v < lo:
        raise SpecError(key, f"must be >= {lo:g}, got {v!r}")
    return int(v) if integer else float(v)


def _choice(v: Any, key: str, choices: Sequence[str]) -> str:
    if v not in choices:
        raise SpecError(key, f"must be one of {', '.join(choices)}, got {v!r}")
    return str(v)


def _list(v: Any, key: str) -> list:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise SpecError(key, f"must be a list, got {v!r}")
    return list(v)


def _per_value(v: Any, key: str, width: int, default: float) -> tuple[float, ...]:
    if v is None:
        return ()
    vals = [v] * width if not isinstance(v, Sequence) or isinstance(v, str) else list(v)
    if len(vals) != width:
        raise SpecError(key, f"needs one number or {width} (one per value), got {len(vals)}")
    out = tuple(_num(x, f"{key}[{i}]", lo=None) for i, x in enumerate(vals))
    return () if all(x == default for x in out) else out


_SLICE = re.compile(r"^(?P<head>.*)\[(?P<a>\d+):(?P<b>\d+)\](?P<tail>.*)$")


def _expand_slice(path: str, key: str) -> list[str]:
    """``data[0:3]`` -> ``data[0], data[1], data[2]`` (explicit bounds, one slice per path)."""
    m = _SLICE.match(path)
    if not m:
        if ":" in path:
            raise SpecError(key, f"a slice needs explicit bounds, e.g. data[0:3], got {path!r}")
        return [path]
    a, b = int(m["a"]), int(m["b"])
    if b <= a:
        raise SpecError(key, f"empty slice in {path!r}")
    return [f"{m['head']}[{i}]{m['tail']}" for i in range(a, b)]


_ENTRY_KEYS = ("topic", "type", "field", "joints", "fields", "clock", "scale", "offset")


def _entry(d: Any, key: str) -> FieldEntry:
    d = _keys(d, key, _ENTRY_KEYS)
    if "topic" not in d:
        raise SpecError(f"{key}.topic", "missing")
    topic = _str(d["topic"], f"{key}.topic")
    if not topic.startswith("/"):
        topic = "/" + topic
    joint_field, joints, fields = "", (), ()
    if "joints" in d or "field" in d:
        if "fields" in d:
            raise SpecError(f"{key}.fields", "give either field + joints (JointState) or fields")
        joint_field = _choice(d.get("field", "position"), f"{key}.field", JOINT_FIELDS)
        if "joints" not in d:
            raise SpecError(f"{key}.joints", "missing (the joint names, in the order wanted)")
        joints = tuple(_str(j, f"{key}.joints[{i}]") for i, j in enumerate(_list(d["joints"],
                                                                                   f"{key}.joints")))
        if not joints:
            raise SpecError(f"{key}.joints", "must name at least one joint")
        if len(set(joints)) != len(joints):
            raise SpecError(f"{key}.joints", f"names a joint twice: {list(joints)}")
    elif "fields" in d:
        fields = tuple(x for i, f in enumerate(_list(d["fields"], f"{key}.fields"))
                       for x in _expand_slice(_str(f, f"{key}.fields[{i}]"), f"{key}.fields[{i}]"))
        if not fields:
            raise SpecError(f"{key}.fields", "must name at least one field")
    else:
        raise SpecError(f"{key}.fields", "missing (or field + joints for a JointState)")
    clock = _choice(d["clock"], f"{key}.clock", CLOCKS) if "clock" in d else ""
    width = len(joints) or len(fields)
    typ = _str(d["type"], f"{key}.type") if "type" in d else ""
    return FieldEntry(topic=topic, fields=fields, joint_field=joint_field, joints=joints,
                      type=typ, clock=clock,
                      scale=_per_value(d.get("scale"), f"{key}.scale", width, 1.0),
                      offset=_per_value(d.get("offset"), f"{key}.offset", width, 0.0), key=key)


def _timing(d: Any) -> Timing:
    d = _keys(d or {}, "timing", ("clock", "rate_hz", "pairing", "tolerance_s"))
    t = Timing(clock=_choice(d.get("clock", "header"), "timing.clock", CLOCKS),
               rate_hz=_num(d.get("rate_hz", 0.0), "timing.rate_hz"),
               pairing=_choice(d.get("pairing", "hold"), "timing.pairing", PAIRINGS),
               tolerance_s=_num(d.get("tolerance_s", 0.0), "timing.tolerance_s"))
    if t.pairing == "nearest" and t.tolerance_s <= 0:
        raise SpecError("timing.tolerance_s", "pairing 'nearest' needs a tolerance > 0 (seconds)")
    return t


def _episodes(d: Any) -> Episodes:
    d = _keys(d or {}, "episodes", ("by", "gap_s", "marker_topic", "window_steps", "min_steps"))
    e = Episodes(by=_choice(d.get("by", "gap"), "episodes.by", EPISODE_RULES),
                 gap_s=_num(d.get("gap_s", 0.5), "episodes.gap_s"),
                 marker_topic=_str(d.get("marker_topic", ""), "episodes.marker_topic", empty=True),
                 window_steps=_num(d.get("window_steps", 0), "episodes.window_steps",
                                   integer=True),
                 min_steps=_num(d.get("min_steps", 1), "episodes.min_steps", lo=1, integer=True))
    if e.by == "marker" and not e.marker_topic:
        raise SpecError("episodes.marker_topic", "missing (episodes.by is 'marker')")
    if e.by == "gap" and e.gap_s <= 0:
        raise SpecError("episodes.gap_s", "must be > 0 (seconds) when episodes.by is 'gap'")
    if e.marker_topic and not e.marker_topic.startswith("/"):
        e = Episodes(e.by, e.gap_s, "/" + e.marker_topic, e.window_steps, e.min_steps)
    return e


def _tabular(d: Any, state_dim: int) -> TabularSpec | None:
    if d is None:
        return None
    d = _keys(d, "tabular", ("dims", "bins", "low", "high", "actions"))
    dims = tuple(_num(x, f"tabular.dims[{i}]", integer=True)
                 for i, x in enumerate(_list(d.get("dims", [0, 1]), "tabular.dims")))
    for i, x in enumerate(dims):
        if state_dim and x >= state_dim:
            raise SpecError(f"tabular.dims[{i}]", f"{x} is not a state dimension (the state has "
                                                  f"{state_dim})")
    if "bins" not in d:
        raise SpecError("tabular.bins", "missing (cells per grid dimension)")
    bins = tuple(_num(x, f"tabular.bins[{i}]", lo=1, integer=True)
                 for i, x in enumerate(_list(d["bins"], "tabular.bins")))
    if len(bins) != len(dims):
        raise SpecError("tabular.bins", f"needs one count per grid dimension ({len(dims)})")
    bounds = {}
    for k in ("low", "high"):
        if d.get(k) is not None:
            vals = tuple(_num(x, f"tabular.{k}[{i}]", lo=None)
                         for i, x in enumerate(_list(d[k], f"tabular.{k}")))
            if len(vals) != len(dims):
                raise SpecError(f"tabular.{k}", f"needs one bound per grid dimension ({len(dims)})")
            bounds[k] = vals
    if ("low" in bounds) != ("high" in bounds):
        raise SpecError("tabular.low" if "low" not in bounds else "tabular.high",
                        "give both low and high, or neither (taken from the data)")
    if bounds and any(h <= lo for lo, h in zip(bounds["low"], bounds["high"])):
        raise SpecError("tabular.high", "must be > low in every dimension")
    return TabularSpec(dims=dims, bins=bins, low=bounds.get("low"), high=bounds.get("high"),
                       actions=_choice(d.get("actions", "king_moves"), "tabular.actions",
                                       ACTION_KINDS))


_TOP_KEYS = ("name", "kind", "topic", "state", "action", "timing", "episodes", "tabular")


def spec_from_dict(d: Any, *, path: str = "") -> SourceSpec:
    """A :class:`SourceSpec` from a mapping (a parsed YAML file or learner parameters);
    :class:`SpecError` naming the key for anything wrong."""
    d = _keys(d, "", _TOP_KEYS)
    name = _str(d.get("name", "source"), "name")
    kind = _choice(d.get("kind", "topics"), "kind", ("topics", "transition"))
    if kind == "transition":
        extra = [k for k in d if k not in ("name", "kind", "topic", "tabular")]
        if extra:
            raise SpecError(extra[0], "not used by kind 'transition' (the project's own bags)")
        topic = _str(d.get("topic", ""), "topic", empty=True)
        return SourceSpec(name=name, kind=kind, topic=topic,
                          tabular=_tabular(d.get("tabular"), 0), path=path)
    if "topic" in d:
        raise SpecError("topic", "only for kind 'transition'; give state / action entries")
    entries = {}
    for part in ("state", "action"):
        if part not in d:
            raise SpecError(part, "missing (a list of topic entries)")
        items = _list(d[part], part)
        if not items:
            raise SpecError(part, "must have at least one entry")
        entries[part] = tuple(_entry(x, f"{part}[{i}]") for i, x in enumerate(items))
    spec = SourceSpec(name=name, kind=kind, state=entries["state"], action=entries["action"],
                      timing=_timing(d.get("timing")), episodes=_episodes(d.get("episodes")),
                      path=path)
    tab = _tabular(d.get("tabular"), spec.state_dim)
    return SourceSpec(**{**spec.__dict__, "tabular": tab})


#: A spec file is read up to this size (a spec is a few hundred bytes; a larger file is not one).
_MAX_SPEC_BYTES = 1 << 20


def _short(exc: BaseException) -> str:
    return str(exc)[:300] if not isinstance(exc, RecursionError) else "nested too deeply"


def load_spec(source: str | os.PathLike | Mapping | SourceSpec) -> SourceSpec:
    """A spec from a YAML file path, ``"builtin:transition"`` (or ``"transition"``, or ``""``),
    an inline YAML / JSON mapping (``"{state: [...], action: [...]}"``), a mapping or a
    :class:`SourceSpec` (returned as is)."""
    if isinstance(source, SourceSpec):
        return source
    if isinstance(source, Mapping):
        return spec_from_dict(source)
    text = os.fspath(source)
    if text in ("builtin:transition", "transition", ""):
        return TRANSITION_SPEC
    if text.lstrip().startswith("{"):       # an inline mapping (a learner string parameter)
        try:
            data = safe_yaml_load(text)
        except (yaml.YAMLError, RecursionError) as exc:
            raise SpecError("source", f"inline spec is not valid YAML: {_short(exc)}") from None
        return spec_from_dict(data)
    if os.path.exists(text) and not os.path.isfile(text):   # a FIFO would hang the open
        raise SpecError("file", f"{text} is not a regular file")
    try:
        with open(text, encoding="utf-8") as f:
            raw = f.read(_MAX_SPEC_BYTES + 1)
        if len(raw) > _MAX_SPEC_BYTES:
            raise SpecError("file", f"{text} is over {_MAX_SPEC_BYTES} bytes: not a source spec")
        data = safe_yaml_load(raw)
    except OSError as exc:
        raise SpecError("file", f"cannot read {text}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SpecError("file", f"{text} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise SpecError("file", f"{text} is not valid YAML: {_short(exc)}") from None
    if data is None:
        raise SpecError("file", f"{text} is empty")
    return spec_from_dict(data, path=text)
