"""Tests for mce_irl_ros.io.bag on damaged bags: crash safety (kill mid-write, append after a
kill), truncation, corruption."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


from mce_irl_ros.io import bag
from mce_irl_ros.io.bag import (  # noqa: E402
    BagCorruptError,
    BagFormatError,
    BagReader,
    BagTruncatedError,
    BagWarning,
    BagWriter,
)
from tests.io._bag_helpers import (  # noqa: E402
    REPO,
    T0,
    chunk_indexes,
    js,
    load_meta,
    mcap_file,
    positions,
    write_js_bag,
)

# --------------------------------------------------------------------------- crash safety

_KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {repo!r})
    from mce_irl_ros.io.bag import BagWriter
    from sensor_msgs.msg import JointState
    w = BagWriter({path!r}, chunk_size=16 * 1024, flush_interval_s=0.02)
    w.add_topic("/joint_states", JointState)
    i = 0
    while True:
        m = JointState()
        m.name = ["j%d" % i]
        m.position = [float(i)]
        w.write("/joint_states", m, {t0} + i * 1000)
        i += 1
        if i % 200 == 0:
            time.sleep(0.001)
""")


def _record_and_kill(path: Path, min_messages: int = 3000) -> int:
    script = _KILL_SCRIPT.format(repo=str(REPO), path=str(path), t0=T0)
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    proc = subprocess.Popen([sys.executable, "-c", script], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    try:
        while True:
            if proc.poll() is not None:
                raise AssertionError(f"writer exited early: {proc.stderr.read().decode()}")
            try:
                if load_meta(path)["message_count"] >= min_messages:
                    break
            except (OSError, TypeError, KeyError, yaml.YAMLError):
                pass
            if time.monotonic() > deadline:
                raise AssertionError("writer made no progress")
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return load_meta(path)["message_count"]


def test_sigkill_mid_write_info_and_repair(tmp_path):
    from rosbags.highlevel import AnyReader

    p = tmp_path / "killed"
    meta_count = _record_and_kill(p)
    meta = load_meta(p)
    assert meta["custom_data"][bag.STATUS_KEY] == "incomplete"

    bi = bag.info(p)
    assert not bi.complete and bi.status == "incomplete"
    (fi,) = bi.files
    assert not fi.complete and fi.truncated_at is not None
    assert fi.message_count >= meta_count
    assert fi.last_good_chunk_offset is not None

    # non-strict reader: warns, yields the contiguous salvaged prefix
    with pytest.warns(BagWarning, match="truncated"):
        r = BagReader(p)
    with r:
        got = positions(r)
    assert got == list(range(len(got))) and len(got) >= meta_count
    with pytest.raises(BagTruncatedError) as ei:
        BagReader(p, strict=True)
    assert ei.value.file.endswith("killed_0.mcap")
    assert ei.value.last_good_chunk_offset == fi.last_good_chunk_offset

    rep = bag.repair(p)
    (fr,) = rep.files
    assert fr.action == "rewritten" and fr.backup and Path(fr.backup).exists()
    assert fr.messages_salvaged == len(got) == rep.message_count
    assert "salvaged" in rep.summary()

    bi2 = bag.info(p, verify=True)
    assert bi2.complete and bi2.message_count == len(got)
    assert load_meta(p)["message_count"] == len(got)
    with BagReader(p, strict=True) as r2:
        assert positions(r2) == got
    with AnyReader([p]) as ar:
        assert ar.message_count == len(got)
        assert sum(1 for _ in ar.messages()) == len(got)
    # a second repair has nothing to do
    assert not bag.repair(p).changed


def test_append_after_kill_creates_next_file(tmp_path):
    p = tmp_path / "restart"
    _record_and_kill(p, min_messages=500)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(p) as r:
            salvaged = positions(r)
    n0 = len(salvaged)
    with BagWriter(p, mode="a") as w:
        assert w.current_file.name == "restart_1.mcap"
        for i in range(n0, n0 + 100):
            w.write("/joint_states", js(i), T0 + i * 1000)
    m = load_meta(p)
    assert m["relative_file_paths"] == ["restart_0.mcap", "restart_1.mcap"]
    assert m["message_count"] == n0 + 100
    assert [f["message_count"] for f in m["files"]] == [n0, 100]
    assert m["topics_with_message_count"][0]["message_count"] == n0 + 100
    with pytest.warns(BagWarning):
        r = BagReader(p)  # the killed first file is still truncated
    with r:
        assert positions(r) == list(range(n0 + 100))


def test_append_with_repair_existing_gives_clean_bag(tmp_path):
    p = tmp_path / "restart2"
    _record_and_kill(p, min_messages=500)
    with BagWriter(p, mode="a", repair_existing=True) as w:
        n0 = w.message_count
        assert n0 >= 500 and w.current_file.name == "restart2_1.mcap"
        for i in range(n0, n0 + 10):
            w.write("/joint_states", js(i), T0 + i * 1000)
    assert (p / "restart2_0.mcap.broken").is_file()
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        with BagReader(p, strict=True, verify=True) as r:
            assert r.complete
            assert positions(r) == list(range(n0 + 10))
    assert bag.info(p).complete


def _chunked_bag(tmp_path: Path, n: int = 600, **kw) -> tuple[Path, list]:
    p = write_js_bag(tmp_path / "src", n, chunk_size=2048, **kw)
    idx = chunk_indexes(mcap_file(p))
    assert len(idx) >= 8
    return p, idx


def _msgs_in_chunks(idx, k: int) -> int:
    """Messages in chunks 0..k-1 (log times are T0 + i*1000, one per message)."""
    if k == 0:
        return 0
    return (idx[k - 1].message_end_time - T0) // 1000 + 1


def test_truncated_bytes_info_reader_repair(tmp_path):
    from rosbags.highlevel import AnyReader

    src, idx = _chunked_bag(tmp_path)
    k = len(idx) // 2
    cut = idx[k].chunk_start_offset + idx[k].chunk_length // 2
    p = tmp_path / "trunc"
    shutil.copytree(src, p, copy_function=shutil.copy)
    os.rename(p / "src_0.mcap", p / "trunc_0.mcap")
    meta = (src / "metadata.yaml").read_text().replace("src_0.mcap", "trunc_0.mcap")
    (p / "metadata.yaml").write_text(meta)
    with open(mcap_file(p), "r+b") as fh:
        fh.truncate(cut)

    bi = bag.info(p)
    assert not bi.complete
    (fi,) = bi.files
    assert fi.truncated_at == idx[k].chunk_start_offset
    assert fi.last_good_chunk_offset == idx[k - 1].chunk_start_offset
    intact = _msgs_in_chunks(idx, k)
    assert fi.message_count >= intact
    assert any("metadata.yaml says 600" in x for x in bi.problems)

    with pytest.raises(BagTruncatedError) as ei:
        BagReader(p, strict=True)
    msg = str(ei.value)
    assert "trunc_0.mcap" in msg and f"byte offset {idx[k - 1].chunk_start_offset}" in msg

    out = tmp_path / "fixed"
    rep = bag.repair(p, out)
    assert rep.files[0].messages_salvaged == fi.message_count
    assert rep.files[0].partial_chunk_messages == fi.message_count - intact
    assert rep.metadata_message_count_before == 600
    assert (p / "trunc_0.mcap").stat().st_size == cut  # input untouched
    with BagReader(out, strict=True) as r:
        assert positions(r) == list(range(fi.message_count))
    assert bag.info(out, verify=True).complete
    with AnyReader([out]) as ar:
        assert ar.message_count == fi.message_count


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(min_value=0.0, max_value=1.0))
def test_any_truncation_point_salvages_complete_chunks(tmp_path_factory, frac):
    base = tmp_path_factory.getbasetemp() / "hyp_src"
    if not base.exists():
        write_js_bag(base, 300, chunk_size=2048)
    src_file = mcap_file(base)
    idx = chunk_indexes(src_file)
    size = src_file.stat().st_size
    cut = int(frac * size)
    work = tmp_path_factory.mktemp("hyp")
    f = work / "t.mcap"
    f.write_bytes(src_file.read_bytes()[:cut])
    intact = sum(1 for c in idx if c.chunk_start_offset + c.chunk_length <= cut)
    expect_min = _msgs_in_chunks(idx, intact)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        try:
            r = BagReader(f)
        except BagFormatError:
            assert cut < 8 or cut < 8  # only a file shorter than the magic can be refused
            return
        with r:
            got = positions(r, "/joint_states") if r.message_count else []
    assert got == list(range(len(got)))
    assert len(got) >= expect_min
    if cut == size:
        assert len(got) == 300
    out = work / "fixed.mcap"
    bag.repair(f, out)
    with BagReader(out, strict=True) as r2:
        assert r2.message_count == len(got)


def test_zero_filled_tail_is_truncation(tmp_path):
    src, idx = _chunked_bag(tmp_path)
    f = tmp_path / "zeros.mcap"
    data = mcap_file(src).read_bytes()
    end = idx[4].chunk_start_offset
    f.write_bytes(data[:end] + bytes(5000))
    bi = bag.info(f)
    (fi,) = bi.files
    assert fi.truncated_at == end and fi.message_count == _msgs_in_chunks(idx, 4)
    assert "zero-filled" in " ".join(fi.problems)


def test_partial_zstd_chunk_salvage(tmp_path):
    src = write_js_bag(tmp_path / "z", 200, compression="zstd", chunk_size=64 * 1024)
    idx = chunk_indexes(mcap_file(src))
    f = tmp_path / "z.mcap"
    data = mcap_file(src).read_bytes()
    last = idx[-1]
    f.write_bytes(data[:last.chunk_start_offset + last.chunk_length * 3 // 4])
    with pytest.warns(BagWarning, match="truncated"):
        r = BagReader(f)
    with r:
        got = positions(r)
    assert got == list(range(len(got)))
    assert len(got) >= _msgs_in_chunks(idx, len(idx) - 1)


# --------------------------------------------------------------------------- corruption


def test_flipped_bytes_in_chunk_clear_error(tmp_path):
    src, idx = _chunked_bag(tmp_path)
    k = 3
    f = mcap_file(src)
    buf = bytearray(f.read_bytes())
    mid = idx[k].chunk_start_offset + idx[k].chunk_length // 2
    for j in range(mid, mid + 4):
        buf[j] ^= 0xFF
    f.write_bytes(bytes(buf))

    with BagReader(src) as r:
        with pytest.raises(BagCorruptError) as ei:
            for _ in r:
                pass
    err = ei.value
    assert err.file == str(f) and err.offset == idx[k].chunk_start_offset
    assert "src_0.mcap" in str(err) and f"byte offset {idx[k].chunk_start_offset}" in str(err)
    assert "CRC" in str(err)

    bi = bag.info(src, verify=True)
    assert bi.status == "corrupt" and not bi.complete
    with pytest.raises(BagCorruptError):
        BagReader(src, verify=True)

    lost = _msgs_in_chunks(idx, k + 1) - _msgs_in_chunks(idx, k)
    out = tmp_path / "fixed"
    rep = bag.repair(src, out)
    (fr,) = rep.files
    assert fr.chunks_corrupt == 1 and fr.messages_lost_known == lost
    assert fr.messages_salvaged == 600 - lost
    with BagReader(out, strict=True) as r:
        got = positions(r)
    assert len(got) == 600 - lost
    assert got == sorted(set(range(600)) - set(range(_msgs_in_chunks(idx, k),
                                                      _msgs_in_chunks(idx, k + 1))))


def test_damaged_chunk_length_recovered_through_summary(tmp_path):
    src, idx = _chunked_bag(tmp_path)
    k = 2
    f = mcap_file(src)
    buf = bytearray(f.read_bytes())
    off = idx[k].chunk_start_offset
    buf[off + 8] ^= 0x7F  # top byte of the record length: points far past EOF
    f.write_bytes(bytes(buf))
    with pytest.raises(BagCorruptError) as ei:
        BagReader(src)
    assert f"byte offset {off}" in str(ei.value) and "src_0.mcap" in str(ei.value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(src, skip_corrupt=True) as r:
            got = positions(r)
    lo, hi = _msgs_in_chunks(idx, k), _msgs_in_chunks(idx, k + 1)
    assert got == [i for i in range(600) if not lo <= i < hi]


