"""Regression tests for findings of the fuzzing work that replaying an input cannot show (the
inputs themselves are in tests/fuzz/regressions/<target>/, replayed by test_fuzz_short.py)."""
from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from mce_irl_ros.io import bag

REGRESSIONS = Path(__file__).with_name("regressions")


def _mcap_with_schema(name: str) -> bytes:
    """A valid one-message MCAP file whose channel's schema is called ``name``."""
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="ros2", library="test")
    sid = w.register_schema(name, "ros2msg", b"int32 x\n")
    cid = w.register_channel("/t", "cdr", sid)
    w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x07\x00\x00\x00")
    w.finish()
    return buf.getvalue()


@pytest.mark.parametrize("pkg", ["this", "antigravity"])
def test_bag_schema_name_imports_nothing(tmp_path, pkg):
    """A bag naming its schema ``this/msg/X`` made the reader ``import this`` (and
    ``antigravity/msg/X`` opened a web browser): importing ``<pkg>.msg`` runs the package's
    ``__init__`` first. Now only ROS interface packages are imported."""
    data = _mcap_with_schema(f"{pkg}/msg/X")
    assert data == (REGRESSIONS / "bag_reader" / f"schema_{pkg}_msg").read_bytes()
    f = tmp_path / "b.mcap"
    f.write_bytes(data)
    sys.modules.pop(pkg, None)
    with bag.BagReader(f, warn=False) as r:
        assert [m.msgtype for m in r.raw_messages()] == [f"{pkg}/msg/X"]
        with pytest.raises(bag.UnknownMessageTypeError, match="not an installed ROS interface"):
            list(r.messages())
    assert pkg not in sys.modules


def test_metadata_topic_type_differs_from_file():
    """Found by the metadata target: a metadata.yaml calling /action an EpisodeEvent (a
    duplicated ``type:`` key) made ``bag.info`` decode the file's Actions and read ``.event``
    from them (AttributeError). The file's type is used now, and the difference is reported."""
    from tests.fuzz import targets

    w = targets._work()
    data = (REGRESSIONS / "metadata" / "topic_type_differs_from_file").read_bytes()
    bi = bag.info(w.write(w.mcap_bytes, data))
    assert {t.name: t.type for t in bi.topics}["/action"] == "mce_irl_interfaces/msg/Action"
    assert bi.episodes == 1 and bi.status == "incomplete"
    assert any("topic /action is mce_irl_interfaces/msg/Action in this file, not "
               "mce_irl_interfaces/msg/EpisodeEvent" in p for p in bi.problems)
