"""The short fuzz run of ``make test`` (a few seconds per target; ``make fuzz`` runs each
target long, coverage-guided, with atheris: tests/fuzz/run_fuzz.py). Here: every seed of the
committed corpus and every saved crash (tests/fuzz/regressions/<target>/) is replayed, then
hypothesis draws mutated seeds and random bytes (property-based, not coverage-guided). A
target may only raise its documented error types (tests/fuzz/targets.py)."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.targets import CORPUS, TARGETS, run_one

pytest.importorskip("mce_irl_interfaces.msg")
REGRESSIONS = Path(__file__).with_name("regressions")
#: examples per target (a bag input costs ~5 ms here, a metadata.yaml ~10-20 ms: PyYAML)
EXAMPLES = {"bag_reader": 100, "metadata": 60, "params": 60, "conversion": 200}


def _files(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.is_file()) if d.is_dir() else []


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_seeds_and_regressions(name):
    files = _files(CORPUS / name) + _files(REGRESSIONS / name)
    assert _files(CORPUS / name), f"no seed corpus for {name}"
    for f in files:
        run_one(name, f.read_bytes())


@st.composite
def _mutated(draw, seeds: list[bytes]):
    data = bytearray(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 8))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "dup"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[i:i + draw(st.integers(1, 64))]
        elif op == "insert":
            data[i:i] = draw(st.binary(max_size=16))
        elif data:
            data[i:i] = data[i:i + draw(st.integers(1, 64))]
    return bytes(data)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_hypothesis_inputs(name):
    seeds = [f.read_bytes() for f in _files(CORPUS / name)]

    @settings(max_examples=EXAMPLES[name], deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.one_of(_mutated(seeds), st.binary(max_size=512)))
    def prop(data):
        run_one(name, data)

    prop()
