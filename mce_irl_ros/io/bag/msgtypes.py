"""Message types: ``pkg/msg/Type`` names, the full ``ros2msg`` definition (the .msg text plus
every dependency, rosbag2-style) and ``RIHS01`` type hash found under the ament prefixes, and
the validated import of a generated message class (no arbitrary module imports)."""

from __future__ import annotations

import json
import os
import re
import sys
from functools import cache
from pathlib import Path

from mce_irl_ros.io.bag.errors import MessageDefinitionError, UnknownMessageTypeError

_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")
_SEP = "=" * 80
_BUILTIN_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)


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


def is_interface_package(pkg: str) -> bool:
    """Whether ``pkg`` is an installed package with a ``msg`` sub-package (a ROS interface
    package), found WITHOUT importing it: importing ``<pkg>.msg`` runs ``<pkg>/__init__.py``
    first, so a bag naming its schema ``this/msg/X`` printed the Zen of Python and
    ``antigravity/msg/X`` opened a web browser (any installed package's import side effects,
    chosen by the bag)."""
    import importlib.util

    if not pkg.isidentifier():
        return False
    mod = sys.modules.get(pkg)
    try:
        locations = (getattr(mod, "__path__", None) if mod is not None else
                     getattr(importlib.util.find_spec(pkg), "submodule_search_locations", None))
    except (ImportError, ValueError):
        return False
    return any((Path(d) / "msg" / "__init__.py").is_file() for d in locations or ())


def import_message(msgtype: str, hint: str = "") -> type:
    """Import the class for ``pkg/msg/Type`` (or ``pkg/Type``): a validated name, imported only
    from a ROS interface package (:func:`is_interface_package`), so a name from a bag or the
    graph runs no arbitrary module's import. Raises :class:`UnknownMessageTypeError` naming the
    type; ``hint`` is appended to its message (what the caller can do instead)."""
    import importlib

    tail = f"; {hint}" if hint else ""
    m = _TYPE_RE.match(str(msgtype).strip())
    if not m or m.group(2) not in (None, "msg"):
        raise UnknownMessageTypeError(f"invalid message type {msgtype!r} (expected "
                                      f"pkg/msg/Type){tail}")
    if not is_interface_package(m.group(1)):
        raise UnknownMessageTypeError(
            f"message type {msgtype!r} cannot be imported: {m.group(1)!r} is not an installed "
            f"ROS interface package (nothing imported){tail}")
    try:
        cls = getattr(importlib.import_module(f"{m.group(1)}.msg"), m.group(3))
    except (ImportError, AttributeError) as exc:
        raise UnknownMessageTypeError(f"message type {msgtype!r} is not installed "
                                      f"({exc}){tail}") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise UnknownMessageTypeError(f"{msgtype!r} is not a ROS message type{tail}")
    return cls


_BAG_HINT = ("build/install its interface package into the environment, or read raw messages "
             "with raw_messages()")


@cache
def _import_message(msgtype: str) -> type:
    """:func:`import_message` for the bag code (cached; the hint names ``raw_messages()``)."""
    return import_message(msgtype, _BAG_HINT)
