"""io.safe_yaml: the libyaml path and the pure-Python path give the same value, or the same
error (type and message), on every seed and saved crash of the YAML fuzz targets, on hostile
texts, on mutated seeds, and on the texts where libyaml and PyYAML's scanner disagree (those
are read by the pure path)."""
from __future__ import annotations

import random
from pathlib import Path

import pytest
import yaml

from mce_irl_ros.io import safe_yaml as sy

FUZZ = Path(__file__).resolve().parents[1] / "fuzz"
_BOMB = "".join(f"{c}: &{c} [" + ",".join([f"*{p}"] * 9 if p else ['"lol"'] * 9) + "]\n"
                for p, c in zip([None, *"abcdefgh"], "abcdefghi", strict=True))
HOSTILE = [
    "", "a: 1", "{a: &x [1], b: *x}", "*x", "&a a: b", _BOMB, "[" * 1100, "[" * 200, "{a: " + "[" * 70 + "}",
    "[" * 64 + "]" * 64, "[" * 63 + "]" * 63, "a: !!int 1a", "a: !!float abc", "a: 2001-02-30",
    "a: " + "9" * 4400, "a: 0x" + "f" * 3600, "a: [1", "- 1\n---\n- 2\n", "\ud800", "a: \x07",
    "%YAML 2.0\n--- a", "a: b: c", "? [1, 2]\n: x", "a: 18446744073709551615",
    "a: 18446744073709551616", "a: -9223372036854775809", "a: .inf", "a: 2001-02-03 04:05:06",
]
#: tagged scalars PyYAML's constructors fail on with IndexError / KeyError / AttributeError
#: (``!!int`` alone: found by the params fuzz target)
UNCONSTRUCTABLE = ["!!int", "a: !!float _", "a: !!int +", "a: !!bool x", "a: !!timestamp abc"]
#: texts where libyaml reads what PyYAML's scanner refuses, or reads it differently (found by
#: comparing the two on random texts): safe_yaml_load gives the pure path's answer for each
DISAGREE = ["a: s\ttate", "- 1\n-\t 2", "|-#", ">#", "|2#\n  x", "- !\n- 1", "a: !", "\n\ufeff0!a",
            "[29\n?\r]", "[0'?]", "{a: 1?0}"]


def _texts(target: str) -> list[str]:
    files = [p for d in (FUZZ / "corpus" / target, FUZZ / "regressions" / target)
             for p in sorted(d.iterdir()) if p.is_file()]
    return [p.read_bytes().decode("utf-8", "replace") for p in files]


def _result(fn, text):
    try:
        return "ok", fn(text)
    except Exception as exc:  # noqa: BLE001 - compared between the two paths
        return type(exc), str(exc)


def _mutated(seeds: list[str], n: int, seed: int = 0) -> list[str]:
    rng = random.Random(seed)
    alpha = ":-[]{}&*!#|>?,%@` \t\r\n'\"0123456789xe.+~\\\x85"
    out = []
    for _ in range(n):
        s = list(rng.choice(seeds)[:2048])
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(s) + 1)
            op = rng.randrange(3)
            if op == 0:
                s[i:i] = rng.choice(alpha)
            elif op == 1:
                del s[i:i + rng.randint(1, 8)]
            else:
                j = rng.randrange(len(s) + 1)
                s[i:i] = s[j:j + rng.randint(1, 16)]
        out.append("".join(s))
    return out


def test_both_paths_agree():
    """Each text once through each path (larger random comparisons: docs/reliability.md,
    Fuzzing; this sample is the regression check)."""
    seeds = _texts("metadata") + _texts("params")
    texts = seeds + HOSTILE + UNCONSTRUCTABLE + DISAGREE + _mutated([t for t in seeds if len(t) < 2100], 40)
    bad = [t[:200] for t in texts
           if _result(sy._load_pure, t) != _result(sy.safe_yaml_load, t)]
    assert not bad, bad
    for t in HOSTILE[2:7]:   # refusals are YAMLErrors with the pure loader's message
        with pytest.raises(yaml.YAMLError, match="refused"):
            sy.safe_yaml_load(t)
    for t in UNCONSTRUCTABLE:
        with pytest.raises(yaml.constructor.ConstructorError, match="cannot be constructed"):
            sy.safe_yaml_load(t)


@pytest.mark.skipif(not sy.HAVE_LIBYAML, reason="PyYAML without libyaml: pure path only")
def test_libyaml_path_reads_real_files_and_differs_where_routed(monkeypatch):
    seeds = _texts("metadata")[:4] + _texts("params")[:4]
    want = [sy._load_pure(t) for t in seeds]

    def no_pure(text):
        raise AssertionError("pure path used")

    monkeypatch.setattr(sy, "_load_pure", no_pure)   # real files never need the pure path
    assert [sy.safe_yaml_load(t) for t in seeds] == want
    monkeypatch.undo()
    # the routed texts: libyaml alone would answer differently; safe_yaml_load does not use it
    for t in DISAGREE:
        c = _result(lambda s: sy._load(sy._CNoAliasLoader, s), t)
        assert c != _result(sy._load_pure, t) == _result(sy.safe_yaml_load, t), t


def test_without_libyaml_same_results(monkeypatch):
    texts = _texts("metadata")[:2] + HOSTILE + UNCONSTRUCTABLE
    want = [_result(sy.safe_yaml_load, t) for t in texts]
    monkeypatch.setattr(sy, "HAVE_LIBYAML", False)
    assert [_result(sy.safe_yaml_load, t) for t in texts] == want


@pytest.mark.skipif(not sy.HAVE_LIBYAML, reason="PyYAML without libyaml: pure path only")
def test_big_integers_are_refused_by_the_c_path_with_the_pure_paths_error(monkeypatch):
    """An integer over 64 bits in a text libyaml reads: the same ConstructorError as the pure
    path's, without parsing the text a second time in pure Python."""
    texts = ["a: 18446744073709551616", "a: -9223372036854775809", "{k: [1, 0x" + "f" * 40 + "]}",
             "? 99999999999999999999\n: v"]
    want = [_result(sy._load_pure, t) for t in texts]
    assert all(w[0] is yaml.constructor.ConstructorError and "over 64" in w[1] for w in want)

    def no_pure(text):
        raise AssertionError("pure path used")

    monkeypatch.setattr(sy, "_load_pure", no_pure)
    assert [_result(sy.safe_yaml_load, t) for t in texts] == want
