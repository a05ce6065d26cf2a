"""YAML from untrusted files, safely: no anchors or aliases, bounded nesting, every failure a
``yaml.YAMLError`` (bag ``metadata.yaml``, source specs), and the 64-bit integer check that params
files share. Imports only PyYAML, so every layer above ``io`` may use it at start-up.

Two paths, one result. Where PyYAML has libyaml (``yaml.CSafeLoader`` exists), the text is
scanned and parsed by libyaml (C) and composed by the same refusing composer as the pure-Python
loader (:class:`_Refusals`), then constructed by the same ``SafeConstructor`` / ``Resolver``
code. Whatever that path does not accept (a refusal, a syntax error, a value that cannot be
constructed, anything) is handed to the pure-Python loader, which decides it: every error
raised is the pure loader's, same type and message. An integer over 64 bits in a value the C
path constructed is refused there with the pure loader's error (the two construct the same
value: compared in tests/io/test_safe_yaml.py). libyaml reads a few
corner cases of the syntax differently from PyYAML's scanner (tabs, lone CR / NEL / LS line
breaks, a BOM inside the text, a block-scalar header followed by ``#``, an empty ``!`` tag, ``?``
inside a plain scalar; found by comparing the two on random and mutated texts); texts with
those go to the pure path directly (:data:`_PURE_ONLY`), so both paths give the same result on
every text tried (tests/io/test_safe_yaml.py). Real metadata.yaml files take the C path: the
YAML part of reading one is ~5x faster. Without libyaml the pure path is the only one."""
from __future__ import annotations

import re
from typing import Any

import yaml

__all__ = ["MAX_YAML_DEPTH", "CONSTRUCT_ERRORS", "safe_yaml_load", "int_over_64_bits",
           "construct_error_text", "HAVE_LIBYAML"]

MAX_YAML_DEPTH = 64                     # nesting of YAML collections (rosbag2 uses ~6)
#: what PyYAML's SafeConstructor raises, besides YAMLError, for a scalar that looks like a type
#: but is not one: ValueError / OverflowError (``2001-02-30``, ``!!int 1a``, 4300+ digits),
#: IndexError (``!!int`` / ``!!float`` on an empty or ``_`` / ``+`` scalar: ``!!int`` alone was
#: found by the params fuzz target), KeyError (``!!bool x``), AttributeError
#: (``!!timestamp abc``), TypeError (kept for safety)
CONSTRUCT_ERRORS = (ValueError, OverflowError, IndexError, KeyError, AttributeError, TypeError)
try:                                    # libyaml (PyYAML's C extension), where it was built
    from yaml.cyaml import CParser as _CParser
except ImportError:                     # pragma: no cover - PyYAML without libyaml
    _CParser = None
#: libyaml is there (``yaml.CSafeLoader`` exists): the fast path of :func:`safe_yaml_load` is used
HAVE_LIBYAML = _CParser is not None and hasattr(yaml, "CSafeLoader")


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


class _Refusals:
    """A composer that refuses anchors and aliases: a few hundred bytes of nested aliases
    ("billion laughs") expand to gigabytes once a value is walked or str()-ed. It also refuses
    collections nested deeper than :data:`MAX_YAML_DEPTH` (PyYAML's composer recurses per level:
    ``[[[[...`` of a few thousand bytes raised RecursionError; found by the fuzzer,
    tests/fuzz/regressions/metadata/). Mixed into both loaders, before PyYAML's Composer."""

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


class _NoAliasLoader(_Refusals, yaml.SafeLoader):
    """``yaml.SafeLoader`` (pure Python) with :class:`_Refusals`: the reference path."""


if HAVE_LIBYAML:
    class _CNoAliasLoader(_Refusals, yaml.composer.Composer, _CParser,
                          yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
        """libyaml's scanner and parser (``yaml.cyaml.CParser``: its events) under PyYAML's Python
        Composer with :class:`_Refusals`, then ``SafeConstructor`` / ``Resolver``: what
        ``yaml.CSafeLoader`` is, except that nodes are composed in Python (the C composer
        accepts aliases and recurses per level in C) so the refusals are the pure path's."""

        def __init__(self, stream: str):
            _CParser.__init__(self, stream)
            yaml.composer.Composer.__init__(self)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)


#: what libyaml reads differently from PyYAML's scanner (module docstring): a tab, CR, NEL, LS,
#: PS or BOM anywhere; ``|`` / ``>`` with its indicators and then ``#``; a ``!`` tag with no
#: name; ``?`` not followed by a space. A text with any of these is read by the pure path only.
_PURE_ONLY = re.compile(r"[\t\r\x85\u2028\u2029\ufeff]|[|>][-+0-9]*#|!(?![^\s,\[\]{}])|\?(?! )")


def construct_error_text(exc: BaseException) -> str:
    """A :data:`CONSTRUCT_ERRORS` error in at most 120 characters: ValueError's own text (it
    names the value), the type name first for the others (``'x'`` alone says nothing)."""
    text = str(exc) if isinstance(exc, (ValueError, OverflowError)) else \
        f"{type(exc).__name__}: {exc}"
    return text[:120]


def _load(loader_cls: type, text: str) -> Any:
    loader = loader_cls(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _load_pure(text: str) -> Any:
    """The pure-Python path: every error a ``yaml.YAMLError`` (PyYAML's constructors raise
    :data:`CONSTRUCT_ERRORS` for scalars that look like a type but are not one, re-raised as
    ``ConstructorError``), integers outside 64 bits refused."""
    try:
        doc = _load(_NoAliasLoader, text)
    except CONSTRUCT_ERRORS as exc:
        raise yaml.constructor.ConstructorError(
            None, None, f"a value cannot be constructed ({construct_error_text(exc)})",
            None) from None
    _refuse_big_ints(doc)
    return doc


def _refuse_big_ints(doc: Any) -> None:
    bits = int_over_64_bits(doc)
    if bits:
        raise yaml.constructor.ConstructorError(
            None, None, f"an integer of {bits} bits, over 64 (refused)", None)


def safe_yaml_load(text: str) -> Any:
    """``yaml.safe_load`` without anchors / aliases, nested at most :data:`MAX_YAML_DEPTH`
    levels, integers within 64 bits. Every failure is a ``yaml.YAMLError``: PyYAML's
    constructors raise :data:`CONSTRUCT_ERRORS` for scalars that look like a type but are not
    one (``2001-02-30``, ``!!int 1a``, ``!!int`` alone, an integer of over 4300 digits); those
    are re-raised as ``yaml.constructor.ConstructorError``. With libyaml the text is parsed in C
    first; whatever that path does not accept is decided by the pure-Python loader, so values
    and errors are the same with and without libyaml (module docstring). An integer over 64 bits
    in a value the C path constructed is refused there, with the pure path's error."""
    if HAVE_LIBYAML and type(text) is str and not _PURE_ONLY.search(text):
        try:
            doc = _load(_CNoAliasLoader, text)
        except Exception:  # noqa: BLE001 - not accepted by the C path: the pure path decides
            pass
        else:   # the value the pure path constructs too: its refusal, without a second parse
            _refuse_big_ints(doc)
            return doc
    return _load_pure(text)
