"""YAML from untrusted files, safely: no anchors or aliases, bounded nesting, every failure a
``yaml.YAMLError`` (bag ``metadata.yaml``, source specs), and the 64-bit integer check that params
files share. Imports only PyYAML, so every layer above ``io`` may use it at start-up."""
from __future__ import annotations

from typing import Any

import yaml

__all__ = ["MAX_YAML_DEPTH", "safe_yaml_load", "int_over_64_bits"]

MAX_YAML_DEPTH = 64                     # nesting of YAML collections (rosbag2 uses ~6)


def int_over_64_bits(doc: Any) -> int:
    """The bit length of the first integer of ``doc`` (keys included) outside int64 / uint64,
    else 0: ``0x`` and 3,600 hex digits parse to an int that has no decimal text (Python's
    4300-digit limit), so each message or ``str()`` naming it raised ValueError (found while
    fuzzing)."""
    stack = [doc]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            stack.extend(v.keys())
            stack.extend(v.values())
        elif isinstance(v, (list, tuple, set, frozenset)):
            stack.extend(v)
        elif isinstance(v, int) and not isinstance(v, bool) and not -2 ** 63 <= v < 2 ** 64:
            return v.bit_length()
    return 0


class _NoAliasLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses anchors and aliases: a few hundred bytes of nested
    aliases ("billion laughs") expand to gigabytes once a value is walked or str()-ed. It also
    refuses collections nested deeper than :data:`MAX_YAML_DEPTH` (PyYAML's composer recurses
    per level: ``[[[[...`` of a few thousand bytes raised RecursionError; found by the fuzzer,
    tests/fuzz/regressions/metadata/)."""

    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
            what = "alias" if isinstance(event, yaml.AliasEvent) else "anchor"
            raise yaml.composer.ComposerError(
                None, None, f"YAML {what} '{event.anchor}' refused (anchors and aliases are "
                "not allowed)", event.start_mark)
        if self._depth >= MAX_YAML_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"YAML nested deeper than {MAX_YAML_DEPTH} levels (refused)",
                event.start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def safe_yaml_load(text: str) -> Any:
    """``yaml.safe_load`` without anchors / aliases (:class:`_NoAliasLoader`). Every failure is
    a ``yaml.YAMLError``: PyYAML's constructors raise ValueError / OverflowError for scalars
    that look like a type but are not one (``2001-02-30``, ``!!int 1a``, an integer of over
    4300 digits); those are re-raised as ``yaml.constructor.ConstructorError``."""
    loader = _NoAliasLoader(text)
    try:
        doc = loader.get_single_data()
    except (ValueError, OverflowError) as exc:
        raise yaml.constructor.ConstructorError(
            None, None, f"a value cannot be constructed ({str(exc)[:120]})", None) from None
    finally:
        loader.dispose()
    bits = int_over_64_bits(doc)
    if bits:
        raise yaml.constructor.ConstructorError(
            None, None, f"an integer of {bits} bits, over 64 (refused)", None)
    return doc
