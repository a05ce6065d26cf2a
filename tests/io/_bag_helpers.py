"""Shared helpers of the bag tests (tests/io/test_bag*.py)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from sensor_msgs.msg import JointState  # noqa: E402

from mce_irl_ros.io.bag import BagReader, BagWriter  # noqa: E402

try:
    from mce_irl_interfaces.msg import EpisodeEvent, Transition  # noqa: F401 (for the tests)

    HAVE_IFACES = True
except ImportError:  # pragma: no cover - the package is built into the venv
    EpisodeEvent = Transition = None
    HAVE_IFACES = False

needs_ifaces = pytest.mark.skipif(
    not HAVE_IFACES,
    reason="mce_irl_interfaces is not importable "
           "(build msg_specs/mce_irl_interfaces into the venv)",
)

T0 = 1_700_000_000_000_000_000
REPO = Path(__file__).resolve().parents[2]


def js(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec = i
    m.header.frame_id = "base"
    m.name = [f"j{i}", "k"]
    m.position = [float(i), -1.5]
    m.velocity = [0.25 * i]
    return m


def write_js_bag(path: Path, n: int, **kw) -> Path:
    with BagWriter(path, **kw) as w:
        w.add_topic("/joint_states", JointState)
        for i in range(n):
            w.write("/joint_states", js(i), T0 + i * 1000)
    return path


def mcap_file(bagdir: Path, idx: int = 0) -> Path:
    return bagdir / f"{bagdir.name}_{idx}.mcap"


def chunk_indexes(path: Path):
    """Chunk layout from the independent `mcap` library (sorted by offset)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def load_meta(bagdir: Path) -> dict:
    return yaml.safe_load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def positions(reader: BagReader, topic: str = "/joint_states") -> list[int]:
    return [int(m.msg.position[0]) for m in reader.messages([topic])]
