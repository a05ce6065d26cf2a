"""Demonstrations to / from a LeRobot v3.0 dataset, checked against the layout of lerobot's
datasets/utils.py (CODEBASE_VERSION v3.0): lerobot itself is not installed."""
from __future__ import annotations

import json

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
import pyarrow.parquet as pq  # noqa: E402

from mce_irl_ros.io.export import (  # noqa: E402
    DatasetError,
    dataset_format,
    read_dataset,
    read_lerobot,
    write_lerobot,
)
from tests.io.export.helpers import assert_same, columns  # noqa: E402

#: lerobot's DEFAULT_FEATURES (every frame has them) and the v3.0 info.json keys
DEFAULT_FEATURES = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
                    "index": "int64", "task_index": "int64"}
INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
             "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
             "data_path", "video_path", "features"}
EPISODE_COLUMNS = {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                   "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                   "meta/episodes/file_index"}


def test_round_trip(tmp_path):
    cols = columns()
    rep = write_lerobot(cols, tmp_path / "ds", task="reach the goal")
    assert (rep.episodes, rep.frames, rep.notes) == (2, 7, [])
    assert dataset_format(tmp_path / "ds") == "lerobot"
    back = read_dataset(tmp_path / "ds")
    assert_same(cols, back, ("state", "action", "next_state", "step", "reward", "done",
                             "truncated"))
    assert back.episode_id.tolist() == [0] * 3 + [1] * 4          # episode_index 0..E-1
    assert back.stamp_ns.tolist() == [round(i / 20 * 1e9) for i in (0, 1, 2, 0, 1, 2, 3)]


def test_layout_matches_the_v3_schema(tmp_path):
    write_lerobot(columns(dim=3), tmp_path / "ds", robot_type="sim", state_names=["x", "y", "z"])
    ds = tmp_path / "ds"
    info = json.loads((ds / "meta" / "info.json").read_text())
    assert set(info) == INFO_KEYS and info["codebase_version"] == "v3.0"
    assert (info["fps"], info["total_episodes"], info["total_frames"]) == (20, 2, 7)
    assert info["splits"] == {"train": "0:2"} and info["robot_type"] == "sim"
    path = info["data_path"].format(chunk_index=0, file_index=0)
    assert path == "data/chunk-000/file-000.parquet"
    feats = info["features"]
    for key, dtype in DEFAULT_FEATURES.items():
        assert feats[key] == {"dtype": dtype, "shape": [1], "names": None}
    assert feats["observation.state"] == {"dtype": "float64", "shape": [3], "names": ["x", "y", "z"]}
    assert feats["action"]["shape"] == [1] and feats["next.done"]["dtype"] == "bool"
    data = pq.read_table(ds / path)
    assert set(data.column_names) == set(feats)
    state_type = data.schema.field("observation.state").type     # parquet names the child
    assert pa.types.is_fixed_size_list(state_type) and state_type.list_size == 3   # "element"
    assert state_type.value_type == pa.float64()
    for key, dtype in DEFAULT_FEATURES.items():
        assert str(data.schema.field(key).type) == {"float32": "float", "int64": "int64"}[dtype]
    assert data.column("index").to_pylist() == list(range(7))
    assert data.column("frame_index").to_pylist() == [0, 1, 2, 0, 1, 2, 3]
    ep = pq.read_table(ds / "meta/episodes/chunk-000/file-000.parquet")
    assert set(ep.column_names) == EPISODE_COLUMNS
    assert ep.column("dataset_from_index").to_pylist() == [0, 3]
    assert ep.column("dataset_to_index").to_pylist() == [3, 7]
    assert ep.column("tasks").to_pylist() == [["demonstration"]] * 2
    tasks = pq.read_table(ds / "meta/tasks.parquet")
    assert tasks.column("task_index").to_pylist() == [0]
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]   # pandas: index = task text
    assert tasks.column("__index_level_0__").to_pylist() == ["demonstration"]
    stats = json.loads((ds / "meta" / "stats.json").read_text())
    assert set(stats) == set(feats)
    assert set(stats["observation.state"]) == {"min", "max", "mean", "std", "count"}
    assert len(stats["observation.state"]["mean"]) == 3 and stats["index"]["count"] == [7]


def test_dataset_made_without_next_state_pairs_frames(tmp_path):
    """A lerobot-made dataset has no next.observation.state: frames are paired in episodes."""
    cols = columns(rewards=False)
    rep = write_lerobot(cols, tmp_path / "ds", fps=30)
    assert any("next.reward" in n for n in rep.notes)
    data_file = tmp_path / "ds" / "data/chunk-000/file-000.parquet"
    t = pq.read_table(data_file)
    t = t.drop_columns(["next.observation.state", "next.truncated"])
    pq.write_table(t, data_file)
    back = read_lerobot(tmp_path / "ds")
    assert len(back) == 7 - 2 and back.reports[0].dropped == 2
    assert np.array_equal(back.state, cols.state[[0, 1, 3, 4, 5]])
    assert np.array_equal(back.next_state, cols.next_state[[0, 1, 3, 4, 5]])
    assert back.truncated.tolist() == [False, True, False, False, True]
    assert np.isnan(back.reward).all()


def test_refusals(tmp_path):
    with pytest.raises(DatasetError, match="names"):
        write_lerobot(columns(), tmp_path / "a", state_names=["x"])
    with pytest.raises(DatasetError, match="fps"):
        write_lerobot(columns(), tmp_path / "a", fps=0)
    (tmp_path / "b" / "meta").mkdir(parents=True)
    (tmp_path / "b" / "meta" / "info.json").write_text('{"codebase_version": "v1.6"}')
    with pytest.raises(DatasetError, match="v1.6"):
        read_lerobot(tmp_path / "b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
