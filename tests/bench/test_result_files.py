"""bench/result_files.py: results JSONs packed into one JSON Lines archive per investigation.

* A packed file reads back equal to the file, by its original path, once the file is gone; a
  file on disk wins over the archive; a name in neither is refused, naming the archives.
* A shell pattern that matched nothing is expanded against the archive's names (sorted), a
  plain path is kept, a pattern matching nothing is refused.
* What a caller edits in a result it read does not change the next read.
* unpack writes the files back; a malformed archive (a name twice) is refused.
* docs/results: every record of the published archive has a unique name and a results body.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import result_files as rf

REPO = Path(__file__).resolve().parents[2]


def _files(folder: Path) -> dict:
    data = {"a_1.json": {"env": "x", "variants": {"v": [{"seed": 0, "r": 0.1}]}, "nan": float("nan")},
            "a_2.json": {"env": "y", "k": [1, 2.5e-17]}, "b.json": {"env": "z"}}
    for name, d in data.items():
        (folder / name).write_text(json.dumps(d, indent=1))
    return data


def test_packed_files_read_back_by_their_original_paths(tmp_path):
    data = _files(tmp_path)
    rf.pack(tmp_path / "inv.jsonl", sorted(tmp_path.glob("*.json")))
    for name in data:
        (tmp_path / name).unlink()
    assert rf.archive_names(tmp_path) == sorted(data)
    for name, d in data.items():
        assert json.dumps(rf.read_result(tmp_path / name)) == json.dumps(d)
    (tmp_path / "b.json").write_text(json.dumps({"env": "on disk"}))
    assert rf.read_result(tmp_path / "b.json") == {"env": "on disk"}
    with pytest.raises(FileNotFoundError, match="no such file, nor a record of that name in .*inv.jsonl"):
        rf.read_result(tmp_path / "c.json")

    got = rf.read_result(str(tmp_path / "a_1.json"))
    got["variants"]["v"].clear()
    assert rf.read_result(tmp_path / "a_1.json")["variants"]["v"] == [{"seed": 0, "r": 0.1}]

    assert rf.expand_paths([str(tmp_path / "a_*.json"), str(tmp_path / "zz.json")]) == [
        str(tmp_path / "a_1.json"), str(tmp_path / "a_2.json"), str(tmp_path / "zz.json")]
    with pytest.raises(FileNotFoundError, match="matches no file"):
        rf.expand_paths([str(tmp_path / "q*.json")])

    out = tmp_path / "out"
    assert [p.name for p in rf.unpack(tmp_path / "inv.jsonl", out, ["a_2.json"])] == ["a_2.json"]
    assert json.loads((out / "a_2.json").read_text()) == data["a_2.json"]
    with pytest.raises(FileNotFoundError, match="not in .*: nope.json"):
        rf.unpack(tmp_path / "inv.jsonl", out, ["nope.json"])


def test_a_malformed_archive_is_refused(tmp_path):
    line = json.dumps({"file": "a.json", "data": {}}) + "\n"
    (tmp_path / "bad.jsonl").write_text(line + line)
    with pytest.raises(ValueError, match="bad.jsonl:2: not a record"):
        rf.read_result(tmp_path / "a.json")


def test_the_published_archive():
    names = rf.archive_names(REPO / "docs" / "results")
    assert len(names) == len(set(names)) == 142
    res = rf.read_result(REPO / "docs" / "results" / "airl_seals_Hopper-v1_mc2_500k_same.json")
    assert res["env"] == "seals/Hopper-v1" and res["variants"]
