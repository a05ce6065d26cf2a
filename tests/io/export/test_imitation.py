"""Demonstrations to / from imitation's trajectory dataset (imitation.data.serialize format)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
import pyarrow.ipc as ipc  # noqa: E402

from mce_irl_ros.io.export import (  # noqa: E402
    DatasetError,
    dataset_format,
    read_dataset,
    read_imitation,
    write_imitation,
)
from tests.io.export.helpers import assert_same, columns  # noqa: E402

DATA = Path(__file__).parent / "data"


def _table(path):
    state = json.loads((path / "state.json").read_text())
    with pa.OSFile(str(path / state["_data_files"][0]["filename"])) as f:
        return ipc.open_stream(f).read_all()


def test_round_trip_is_exact(tmp_path):
    cols = columns()
    rep = write_imitation(cols, tmp_path / "ds")
    assert (rep.episodes, rep.frames, rep.notes) == (2, 7, [])
    assert dataset_format(tmp_path / "ds") == "imitation"
    assert_same(cols, read_dataset(tmp_path / "ds"))


def test_layout_matches_the_published_schema(tmp_path):
    """save_to_disk layout and trajectories_to_dict fields: obs one row more than acts,
    infos one jsonpickle string per step, terminal per trajectory, rews when known."""
    write_imitation(columns(), tmp_path / "ds")
    ds = tmp_path / "ds"
    assert sorted(p.name for p in ds.iterdir()) == ["data-00000-of-00001.arrow",
                                                    "dataset_info.json", "state.json"]
    state = json.loads((ds / "state.json").read_text())
    assert state["_data_files"] == [{"filename": "data-00000-of-00001.arrow"}]
    assert {"_fingerprint", "_format_columns", "_format_kwargs", "_format_type",
            "_output_all_columns", "_split"} <= state.keys()
    info = json.loads((ds / "dataset_info.json").read_text())
    assert set(info["features"]) == {"obs", "acts", "infos", "terminal", "rews"}
    t = _table(ds)
    assert str(t.schema.field("obs").type) == "list<item: list<item: double>>"
    assert str(t.schema.field("acts").type) == "list<item: int64>"   # discrete: indices
    assert str(t.schema.field("infos").type) == "list<item: string>"
    assert str(t.schema.field("terminal").type) == "bool"
    assert str(t.schema.field("rews").type) == "list<item: double>"
    assert json.loads(t.schema.metadata[b"huggingface"])["info"]["features"] == info["features"]
    rows = t.to_pylist()
    assert [len(r["obs"]) for r in rows] == [4, 5] and [len(r["acts"]) for r in rows] == [3, 4]
    assert [r["terminal"] for r in rows] == [True, False]
    assert json.loads(rows[1]["infos"][2]) == {"episode_id": 9, "step": 2,
                                               "stamp_ns": 10**9 + 2 * 50_000_000}


def test_unknown_rewards_continuous_actions_and_gaps(tmp_path):
    cols = columns(discrete=False, rewards=False)
    keep = np.ones(len(cols), bool)
    keep[4] = False                        # episode 9 loses its step 1
    for k in ("state", "action", "next_state", "episode_id", "step", "reward", "done",
              "truncated", "stamp_ns", "log_time_ns", "bag", "topic"):
        setattr(cols, k, getattr(cols, k)[keep])
    rep = write_imitation(cols, tmp_path / "ds")
    assert rep.episodes == 3 and any("cut" in n for n in rep.notes)
    t = _table(tmp_path / "ds")
    assert "rews" not in t.column_names
    assert str(t.schema.field("acts").type) == "list<item: list<item: double>>"
    back = read_imitation(tmp_path / "ds")
    assert np.isnan(back.reward).all()
    assert np.array_equal(back.step, cols.step) and np.array_equal(back.state, cols.state)
    # the cut trajectory ends truncated (not terminal), as does the recorded truncated end
    assert back.truncated.tolist() == [False, False, False, True, False, True]
    assert back.done.tolist() == [False, False, True, False, False, False]


def test_reads_what_imitation_itself_saved():
    """Fixtures saved by imitation 1.0.1's serialize.save (see data/README.md)."""
    c = read_dataset(DATA / "imitation_rew")
    assert c.state.tolist() == [[0, 1], [2, 3], [4, 5], [0, 1], [2, 3]]
    assert c.next_state.tolist() == [[2, 3], [4, 5], [6, 7], [2, 3], [4, 5]]
    assert c.action.tolist() == [[0], [1], [2], [1], [1]]
    assert c.episode_id.tolist() == [0, 0, 0, 1, 1] and c.step.tolist() == [0, 1, 2, 0, 1]
    assert c.reward.tolist() == [1, 2, 3, 1, 2]
    assert c.done.tolist() == [False, False, True, False, False]
    assert c.truncated.tolist() == [False] * 4 + [True]
    n = read_dataset(DATA / "imitation_norew")
    assert n.action.tolist() == [[0, 1], [2, 3]] and np.isnan(n.reward).all()


def test_refusals_leave_nothing_behind(tmp_path):
    write_imitation(columns(), tmp_path / "ds")
    with pytest.raises(DatasetError, match="exists"):
        write_imitation(columns(), tmp_path / "ds")
    write_imitation(columns(seed=1), tmp_path / "ds", overwrite=True)
    assert_same(columns(seed=1), read_imitation(tmp_path / "ds"))
    with pytest.raises(DatasetError, match="one element"):
        write_imitation(columns(discrete=False), tmp_path / "x", discrete=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]   # no temp dirs left
    with pytest.raises(DatasetError, match="not a saved"):
        read_imitation(tmp_path)


def test_loadable_by_imitation_where_installed(tmp_path):
    serialize = pytest.importorskip("imitation.data.serialize")
    cols = columns()
    write_imitation(cols, tmp_path / "ds")
    trajs = serialize.load(tmp_path / "ds")
    assert [type(t).__name__ for t in trajs] == ["TrajectoryWithRew"] * 2
    assert np.array_equal(trajs[0].obs, np.concatenate([cols.state[:3], cols.next_state[2:3]]))
    assert trajs[0].terminal and not trajs[1].terminal
    assert np.array_equal(trajs[1].rews, cols.reward[3:])
