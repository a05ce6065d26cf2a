"""Hostile bag files (issue #33): every case used to hang, crash with a traceback, or read
wrong data silently; now each is refused (a BagError naming the file) or handled and reported.

* finding 3: a YAML alias bomb in metadata.yaml's custom_data (under 1 KB) hung bag_repair -o
  and the recorder's append (str() of each value); metadata.yaml over 1 MiB, anchors/aliases
  and custom_data that is not short scalars are refused now.
* finding 4: a FIFO (or a device, or a symlink loop) named *.mcap in a bag directory hung
  bag_info, bag_repair, the learner and replay in open(); only regular files are opened now.
* finding 6: an unlisted copy of a listed .mcap was read as well (every message twice); a bag
  without any Transition gave an empty dataset instead of "no transitions in bag X".
* finding 8: an in-place bag_repair rewrote metadata.yaml with no backup and lost the
  custom_data (incl. mce_irl_ros.task) of one that did not parse.
* finding 9: metadata.yaml writers do not collide (io.files.atomic_write_text); demo's bag
  reading closes its files.
"""
from __future__ import annotations

import os
import re
import shutil
import sys
import threading
import warnings
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from std_msgs.msg import String  # noqa: E402

from mce_irl_ros.cli.bag_tools import info_main, repair_main  # noqa: E402
from mce_irl_ros.io.bag import (  # noqa: E402
    BagError,
    BagMetadataError,
    BagReader,
    BagWarning,
    BagWriter,
    NoTransitionsError,
    NotRegularFileError,
    info,
    read_transitions,
    repair,
)
from mce_irl_ros.io.bag.format import _load_metadata, _write_metadata  # noqa: E402

ifaces = pytest.importorskip("mce_irl_interfaces.msg")

TASK_KEY = "mce_irl_ros.task"

# 9 levels of 9 aliases: 9**9 (387 M) strings once expanded; 420 bytes of YAML
_BOMB = "".join(
    f"    {c}: &{c} [" + ",".join([f"*{p}"] * 9 if p else ['"lol"'] * 9) + "]\n"
    for p, c in zip([None, *"abcdefgh"], "abcdefghi", strict=True))


def _bag(path: Path, n: int = 20, custom: dict | None = None, transitions: bool = True) -> Path:
    with BagWriter(path, custom_data=custom or {TASK_KEY: "point_mass"}) as w:
        w.add_topic("/transition", ifaces.Transition)
        w.add_topic("/chatter", String)
        w.add_topic("/episode_event", ifaces.EpisodeEvent)
        for i in range(n):
            if transitions:
                m = ifaces.Transition()
                m.episode_id, m.step = 0, i
                m.state, m.action, m.next_state = [float(i)] * 4, [0.0, 0.0], [i + 1.0] * 4
                w.write("/transition", m, 1000 + 10 * i)
            w.write("/chatter", String(data="x"), 1001 + 10 * i)
        ev = ifaces.EpisodeEvent()
        ev.event, ev.episode_id, ev.steps, ev.episode_return = 1, 0, n, 2.5
        w.write("/episode_event", ev, 1000 + 10 * n)
    return path


def _bounded(fn, timeout_s: float = 10.0):
    """fn() in a thread; fails (instead of hanging the suite) if it does not return in time."""
    out: dict = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: B036 - handed to the test thread
            out["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout_s)
    assert not th.is_alive(), f"{fn} hung (> {timeout_s} s)"
    if "error" in out:
        raise out["error"]
    return out.get("value")


def _meta_text(bag: Path) -> str:
    return (bag / "metadata.yaml").read_text(encoding="utf-8")


# ---------------------------------------------------------------- finding 3: metadata.yaml


def _bomb_bag(tmp_path: Path) -> Path:
    bag = _bag(tmp_path / "bomb")
    text = _meta_text(bag).replace("  custom_data:\n", "  custom_data:\n" + _BOMB)
    (bag / "metadata.yaml").write_text(text, encoding="utf-8")
    assert len(_BOMB) < 1024
    return bag


def test_alias_bomb_is_refused_naming_the_file(tmp_path):
    bag = _bomb_bag(tmp_path)
    with pytest.raises(BagMetadataError, match=r"metadata\.yaml.*(anchor|alias).*refused"):
        _bounded(lambda: _load_metadata(bag))


def test_alias_bomb_does_not_hang_repair_or_append(tmp_path, capsys):
    bag = _bomb_bag(tmp_path)
    # bag_repair -o: salvages the custom_data it can read, reports the bomb's lines as lost
    assert _bounded(lambda: repair_main([str(bag), "-o", str(tmp_path / "out")])) == 0
    out = capsys.readouterr().out
    assert "custom_data lost" in out
    meta = _load_metadata(tmp_path / "out")
    assert meta["custom_data"][TASK_KEY] == "point_mass"
    assert not any(k in meta["custom_data"] for k in "abcdefghi")
    assert len(read_transitions(tmp_path / "out")) == 20
    # the recorder's append:=true (BagWriter mode "a"): rebuilds from the files, warns
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        w = _bounded(lambda: BagWriter(bag, mode="a", custom_data={TASK_KEY: "point_mass"}))
        w.close()
    assert any("alias" in str(g.message) for g in got)
    assert len(read_transitions(bag)) == 20


def test_metadata_over_1_mib_is_refused(tmp_path):
    bag = _bag(tmp_path / "big")
    with open(bag / "metadata.yaml", "a", encoding="utf-8") as fh:
        fh.write("#" * (1024 * 1024) + "\n")
    with pytest.raises(BagMetadataError, match=r"metadata\.yaml.*over the limit of 1048576"):
        _load_metadata(bag)
    assert info(bag).message_count == 41  # read from the files, the refusal noted


@pytest.mark.parametrize("value,why", [("[1, 2, 3]", "is a list, not a scalar"),
                                       ("{a: 1}", "is a dict, not a scalar"),
                                       ("x" * 5000, "is 5000 characters, over 4096")])
def test_custom_data_must_be_short_scalars(tmp_path, value, why):
    bag = _bag(tmp_path / "cd")
    text = _meta_text(bag).replace("  custom_data:\n", f"  custom_data:\n    bad: {value}\n")
    (bag / "metadata.yaml").write_text(text, encoding="utf-8")
    with pytest.raises(BagMetadataError, match=f"custom_data 'bad' {why}"):
        _load_metadata(bag)


# ---------------------------------------------------------------- finding 4: only regular files


def _plant(kind: str, where: Path) -> None:
    if kind == "fifo":
        os.mkfifo(where)
    elif kind == "device":
        os.symlink("/dev/zero", where)
    elif kind == "loop":
        os.symlink(where.name, where)  # points at itself: ELOOP
    else:
        raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["fifo", "device", "loop"])
@pytest.mark.parametrize("listed", [False, True])
def test_non_regular_mcap_is_refused_not_opened(tmp_path, kind, listed):
    bag = _bag(tmp_path / "b")
    if listed:  # replace the listed file itself
        target = bag / "b_0.mcap"
        target.unlink()
    else:       # an unlisted extra file (found by glob)
        target = bag / "zz_9.mcap"
    _plant(kind, target)
    for call in (lambda: BagReader(bag, warn=False).close(),
                 lambda: info(bag),
                 lambda: repair(bag, tmp_path / "out", dry_run=True),
                 lambda: read_transitions(bag)):
        with pytest.raises(BagError, match=re.escape(str(target))):
            _bounded(call)
    assert _bounded(lambda: info_main([str(bag)])) == 1
    assert _bounded(lambda: repair_main([str(bag)])) == 1


@pytest.mark.parametrize("kind", ["fifo", "device", "loop"])
def test_non_regular_lone_mcap_and_metadata(tmp_path, kind):
    lone = tmp_path / "lone.mcap"
    _plant(kind, lone)
    with pytest.raises(NotRegularFileError, match=re.escape(str(lone))):
        _bounded(lambda: BagReader(lone))
    bag = _bag(tmp_path / "m")
    (bag / "metadata.yaml").unlink()
    _plant(kind, bag / "metadata.yaml")
    with pytest.raises(BagMetadataError, match="metadata.yaml: not a regular file"):
        _bounded(lambda: _load_metadata(bag))
    assert _bounded(lambda: info(bag)).message_count == 41  # scanned, the refusal noted


# ---------------------------------------------------------------- finding 6: copies, no data


def test_unlisted_copy_of_a_listed_file_is_skipped(tmp_path):
    bag = _bag(tmp_path / "d")
    shutil.copyfile(bag / "d_0.mcap", bag / "d_0 (copy).mcap")
    with pytest.warns(BagWarning, match=r"d_0 \(copy\)\.mcap: a copy of .*d_0\.mcap"):
        with BagReader(bag) as r:
            assert r.message_count == 41 and [f.name for f in r.files] == ["d_0.mcap"]
            assert r.duplicates == [("d_0 (copy).mcap", "d_0.mcap")]
    assert len(read_transitions(bag)) == 20
    # without metadata.yaml (scan fallback) the copy is dropped too
    (bag / "metadata.yaml").unlink()
    with BagReader(bag, warn=False) as r:
        assert r.message_count == 41 and len(r.files) == 1
    # a different unlisted file is still read (and said)
    (bag / "d_0 (copy).mcap").unlink()


def test_bag_without_transitions_is_refused(tmp_path):
    bag = _bag(tmp_path / "empty", transitions=False)
    with pytest.raises(NoTransitionsError, match=f"^no transitions in bag {re.escape(str(bag))}"):
        read_transitions(bag)
    from mce_irl_ros.learning.learner.bag_dataset import BagRefused, read_bags

    with pytest.raises(BagRefused, match="no transitions in bag"):
        read_bags([str(bag)], decode=lambda m: m, action_index=lambda td: 0, task="point_mass",
                  state_dim=4)


# ---------------------------------------------------------------- finding 8: in-place repair


def test_in_place_repair_keeps_a_backup_and_salvages_custom_data(tmp_path, capsys):
    bag = _bag(tmp_path / "r", custom={TASK_KEY: "point_mass", "operator": "ana"})
    text = _meta_text(bag)
    broken = (text.replace("  custom_data:\n", "  custom_data:\n    worse: *nowhere\n")
              .replace("  ros_distro: jazzy", "  ros_distro: [jazzy"))   # does not parse
    (bag / "metadata.yaml").write_text(broken, encoding="utf-8")
    assert repair_main([str(bag)]) == 0
    out = capsys.readouterr().out
    assert (bag / "metadata.yaml.bak").read_text(encoding="utf-8") == broken
    meta = _load_metadata(bag)
    assert meta["custom_data"][TASK_KEY] == "point_mass"
    assert meta["custom_data"]["operator"] == "ana"
    assert "custom_data salvaged line by line" in out and TASK_KEY in out
    assert "custom_data lost: worse" in out
    assert "the old one kept as metadata.yaml.bak" in out
    # a parsed metadata.yaml rewritten in place is backed up as well
    (bag / "r_0.mcap").write_bytes((bag / "r_0.mcap").read_bytes()[:-40])  # truncate
    before = _meta_text(bag)
    rep = repair(bag)
    assert rep.metadata_backup and Path(rep.metadata_backup).read_text() == before
    assert _load_metadata(bag)["custom_data"]["operator"] == "ana"


# ---------------------------------------------------------------- finding 9


def test_concurrent_metadata_writers_do_not_collide(tmp_path):
    bag = tmp_path / "c"
    bag.mkdir()
    docs = [{"rosbag2_bagfile_information": {"writer": k, "pad": "x" * 20000}}
            for k in range(4)]
    errors: list = []

    def write(k):
        try:
            for _ in range(5):
                _write_metadata(bag, docs[k])
        except BaseException as exc:  # noqa: B036
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert yaml.safe_load((bag / "metadata.yaml").read_text()) in docs  # one whole document
    assert [p.name for p in bag.iterdir()] == ["metadata.yaml"]         # no temp left


def test_demo_bag_reading_closes_its_files(tmp_path):
    pytest.importorskip("matplotlib")
    from mce_irl_ros.cli import demo

    bag = _bag(tmp_path / "demo")

    def open_in_bag():
        fds = Path("/proc/self/fd")
        out = []
        for fd in fds.iterdir():
            try:
                if str(bag) in os.readlink(fd):
                    out.append(fd.name)
            except OSError:
                pass
        return out

    paths, returns = demo.episodes_from_bag(bag)
    assert returns == {0: 2.5} and len(paths[0]) == 21
    assert open_in_bag() == []
