"""Demonstrations as a LeRobot dataset (``LeRobotDataset`` v3.0 layout), written and read with
pyarrow alone (``lerobot`` is not a dependency). The layout (lerobot ``datasets/utils.py``,
``CODEBASE_VERSION = "v3.0"``)::

    data/chunk-000/file-000.parquet           one row per frame (several episodes per file)
    meta/info.json                            codebase_version, fps, features, totals, splits,
                                              data_path "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    meta/episodes/chunk-000/file-000.parquet  one row per episode: episode_index, tasks, length,
                                              data/chunk_index, data/file_index,
                                              dataset_from_index, dataset_to_index,
                                              meta/episodes/chunk_index, meta/episodes/file_index
    meta/tasks.parquet                        task_index, indexed by the task text (pandas index)
    meta/stats.json                           per feature: min, max, mean, std, count

Frame columns: ``observation.state`` (d,) and ``action`` (k,) float64, the LeRobot defaults
``timestamp`` (float32, frame_index / fps), ``frame_index``, ``episode_index``, ``index``,
``task_index`` (int64), ``next.done`` (bool), ``next.reward`` (float64, only when every reward is
known) and two extra features that make the transitions exact: ``next.observation.state``
(the recorded next_state) and ``next.truncated``. A dataset without ``next.observation.state``
(one made by lerobot) is read by pairing each frame with the next frame of its episode.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from mce_irl_ros.io.bag import TransitionColumns
from mce_irl_ros.io.export.common import (
    DatasetError,
    ExportReport,
    arrow,
    atomic_dir,
    make_columns,
    trajectories,
)
from mce_irl_ros.io.files import atomic_path, atomic_write_text, json_dumps

__all__ = ["FORMAT", "CODEBASE_VERSION", "DATA_PATH", "EPISODES_PATH", "write_lerobot",
           "read_lerobot", "is_lerobot_dir", "estimate_fps"]

FORMAT = "lerobot"
CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
STATE, ACTION, NEXT_STATE = "observation.state", "action", "next.observation.state"


def estimate_fps(cols: TransitionColumns, segs: list[np.ndarray]) -> int | None:
    """Frames per second from the median header-stamp step inside trajectories (None if none)."""
    steps = [np.diff(cols.stamp_ns[s]) for s in segs if len(s) > 1]
    d = np.concatenate(steps) if steps else np.zeros(0)
    d = d[d > 0]
    return max(1, round(1e9 / float(np.median(d)))) if d.size else None


def _hf_feature(dtype: str, shape: tuple[int, ...]) -> dict:
    value = {"dtype": dtype, "_type": "Value"}
    return value if shape == (1,) else {"feature": value, "length": shape[0], "_type": "Sequence"}


def _stats(v: np.ndarray) -> dict:
    v = np.asarray(v, dtype=np.float64).reshape(v.shape[0], -1)
    return {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": v.std(0),
            "count": [int(v.shape[0])]}


def _vector(pa: Any, v: np.ndarray) -> Any:
    values = pa.array(np.ascontiguousarray(v).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(values, type=pa.list_(values.type, v.shape[1]))


def _tasks_table(pa: Any, task: str) -> Any:
    """meta/tasks.parquet as pandas writes ``DataFrame({"task_index": [0]}, index=[task])``."""
    pandas_meta = {"index_columns": ["__index_level_0__"], "column_indexes": [],
                   "columns": [{"name": "task_index", "field_name": "task_index",
                                "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                               {"name": None, "field_name": "__index_level_0__",
                                "pandas_type": "unicode", "numpy_type": "object",
                                "metadata": None}],
                   "creator": {"library": "pyarrow", "version": pa.__version__},
                   "pandas_version": "2.2.3"}
    t = pa.table({"task_index": pa.array([0], pa.int64()),
                  "__index_level_0__": pa.array([task], pa.string())})
    return t.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})


def write_lerobot(cols: TransitionColumns, out: str | os.PathLike, *, fps: int | None = None,
                  task: str = "demonstration", robot_type: str | None = None,
                  state_names: list[str] | None = None, action_names: list[str] | None = None,
                  split_gaps: bool = True, overwrite: bool = False) -> ExportReport:
    """Write ``cols`` to the directory ``out`` as a LeRobot v3.0 dataset, one episode per
    trajectory (see :func:`~mce_irl_ros.io.export.common.trajectories`), all of one ``task``.
    ``fps``: the frame rate info.json states and timestamps follow (None: estimated from the
    header stamps, 10 when they say nothing)."""
    pa, pq, _ = arrow()
    segs, cuts = trajectories(cols, split_gaps=split_gaps)
    if not segs:
        raise DatasetError("no transitions to export")
    notes = [f"{cuts} episode(s) cut where a step or state was missing"] if cuts else []
    if fps is None:
        fps = estimate_fps(cols, segs)
        if fps is None:
            fps, _ = 10, notes.append("no header stamps to estimate fps from: fps 10")
    if int(fps) < 1:
        raise DatasetError(f"fps must be a positive integer, not {fps}")
    fps = int(fps)
    d, k = cols.state.shape[1], cols.action.shape[1]
    for names, width, what in ((state_names, d, "state_names"), (action_names, k, "action_names")):
        if names is not None and len(names) != width:
            raise DatasetError(f"{what}: {len(names)} names for {width} elements")
    order = np.concatenate(segs)
    lengths = np.array([len(s) for s in segs], dtype=np.int64)
    n, n_ep = int(lengths.sum()), len(segs)
    episode = np.repeat(np.arange(n_ep, dtype=np.int64), lengths)
    frame = np.arange(n, dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    reward = cols.reward[order]
    with_rew = bool(np.all(np.isfinite(reward)))
    columns: dict[str, tuple[np.ndarray, str, tuple[int, ...]]] = {
        STATE: (cols.state[order], "float64", (d,)),
        ACTION: (cols.action[order], "float64", (k,)),
        NEXT_STATE: (cols.next_state[order], "float64", (d,)),
        "timestamp": ((frame / fps).astype(np.float32), "float32", (1,)),
        "frame_index": (frame, "int64", (1,)), "episode_index": (episode, "int64", (1,)),
        "index": (np.arange(n, dtype=np.int64), "int64", (1,)),
        "task_index": (np.zeros(n, dtype=np.int64), "int64", (1,)),
        "next.done": (cols.done[order], "bool", (1,)),
        "next.truncated": (cols.truncated[order], "bool", (1,)),
    }
    if with_rew:
        columns["next.reward"] = (reward, "float64", (1,))
    else:
        notes.append("rewards unknown: no next.reward column")
    names = {STATE: state_names, ACTION: action_names, NEXT_STATE: state_names}
    features = {key: {"dtype": dt, "shape": list(shape), "names": names.get(key)}
                for key, (_, dt, shape) in columns.items()}
    hf = {"huggingface": json_dumps({"info": {"features": {
        key: _hf_feature(dt, shape) for key, (_, dt, shape) in columns.items()}}})}

    def table(rows: slice) -> Any:
        arrays = {key: (_vector(pa, v[rows]) if len(shape) == 1 and shape != (1,)
                        else pa.array(np.asarray(v[rows]).reshape(-1)))
                  for key, (v, _, shape) in columns.items()}
        return pa.table(arrays).replace_schema_metadata(hf)

    # whole episodes per data file, a new file when one would pass DATA_FILE_MB
    per_frame = 8 * (2 * d + k) + 64
    file_of = np.zeros(n_ep, dtype=np.int64)
    size = 0
    for e, m in enumerate(lengths):
        if size and size + m * per_frame > DATA_FILE_MB * 2**20:
            file_of[e:], size = file_of[e - 1] + 1, 0
        size += int(m) * per_frame
    start = np.cumsum(lengths) - lengths
    with atomic_dir(out, overwrite=overwrite) as tmp:
        for f in range(int(file_of[-1]) + 1):
            eps = np.flatnonzero(file_of == f)
            rows = slice(int(start[eps[0]]), int(start[eps[-1]] + lengths[eps[-1]]))
            rel = DATA_PATH.format(chunk_index=f // CHUNKS_SIZE, file_index=f % CHUNKS_SIZE)
            with atomic_path(tmp / rel, suffix=".parquet") as p:
                pq.write_table(table(rows), str(p))
        episodes = pa.table({
            "episode_index": pa.array(np.arange(n_ep, dtype=np.int64)),
            "tasks": pa.array([[task]] * n_ep, pa.list_(pa.string())),
            "length": pa.array(lengths),
            "data/chunk_index": pa.array(file_of // CHUNKS_SIZE),
            "data/file_index": pa.array(file_of % CHUNKS_SIZE),
            "dataset_from_index": pa.array(start), "dataset_to_index": pa.array(start + lengths),
            "meta/episodes/chunk_index": pa.array(np.zeros(n_ep, dtype=np.int64)),
            "meta/episodes/file_index": pa.array(np.zeros(n_ep, dtype=np.int64)),
        })
        with atomic_path(tmp / EPISODES_PATH.format(chunk_index=0, file_index=0),
                         suffix=".parquet") as p:
            pq.write_table(episodes, str(p))
        with atomic_path(tmp / "meta" / "tasks.parquet", suffix=".parquet") as p:
            pq.write_table(_tasks_table(pa, task), str(p))
        atomic_write_text(tmp / "meta" / "stats.json", json_dumps(
            {key: _stats(v) for key, (v, _, _) in columns.items()}, indent=2))
        atomic_write_text(tmp / "meta" / "info.json", json_dumps({
            "codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
            "total_episodes": n_ep, "total_frames": n, "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{n_ep}"},
            "data_path": DATA_PATH, "video_path": None, "features": features}, indent=2))
    return ExportReport(os.fspath(out), FORMAT, n_ep, n, notes)


def is_lerobot_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / "meta" / "info.json").is_file()


def _column(table: Any, key: str) -> np.ndarray:
    """A frame column as a numpy array: (n, w) for vector features, (n,) for scalars."""
    col = table.column(key).combine_chunks()
    if hasattr(col, "flatten"):
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)
    return col.to_numpy(zero_copy_only=False)


def read_lerobot(path: str | os.PathLike, *, state_key: str = STATE,
                 action_key: str = ACTION) -> TransitionColumns:
    """The transitions of a LeRobot dataset directory (v3.0; v2.x data files are found too):
    state = ``state_key``, action = ``action_key``, next_state = ``next.observation.state``
    where present, else the next frame's state in the same episode (each episode's last frame,
    having no successor, is then dropped and the one before it marked truncated unless done);
    episode_id = episode_index, step = frame_index, stamp_ns from timestamp (to the
    microsecond), reward from
    next.reward (NaN without it), done from next.done."""
    pa, pq, _ = arrow()
    p = Path(path)
    if not is_lerobot_dir(p):
        raise DatasetError(f"{p}: not a LeRobot dataset (no meta/info.json)")
    info = json.loads((p / "meta" / "info.json").read_text(encoding="utf-8"))
    version = str(info.get("codebase_version", ""))
    if not version.startswith(("v3", "v2")):
        raise DatasetError(f"{p}: LeRobot codebase_version {version!r} (v3.0 / v2.x are read)")
    files = sorted((p / "data").glob("**/*.parquet"))
    if not files:
        raise DatasetError(f"{p}: no data/**/*.parquet files")
    table = pa.concat_tables([pq.read_table(str(f)) for f in files], promote_options="default")
    missing = {state_key, action_key, "episode_index", "frame_index"} - set(table.column_names)
    if missing:
        raise DatasetError(f"{p}: frames lack {sorted(missing)} (columns: {table.column_names})")
    has = set(table.column_names)
    ep, fr = _column(table, "episode_index"), _column(table, "frame_index")
    order = np.lexsort((_column(table, "index") if "index" in has else np.arange(len(ep)), fr, ep))
    ep, fr = ep[order].astype(np.int64), fr[order].astype(np.int64)
    state = _column(table, state_key).reshape(len(ep), -1)[order]
    action = _column(table, action_key).reshape(len(ep), -1)[order]
    get = {k: _column(table, k)[order] for k in ("next.done", "next.truncated", "next.reward",
                                                 "timestamp", NEXT_STATE) if k in has}
    done = get.get("next.done", np.zeros(len(ep), bool)).astype(bool).reshape(-1)
    trunc = get.get("next.truncated", np.zeros(len(ep), bool)).astype(bool).reshape(-1)
    notes: list[str] = []
    if NEXT_STATE in get:
        keep = np.ones(len(ep), bool)
        next_state = get[NEXT_STATE].reshape(len(ep), -1)
    else:
        same = np.append(ep[1:] == ep[:-1], False)
        keep = same
        next_state = np.concatenate([state[1:], state[-1:]])
        last_kept = same & ~np.append(same[1:], False)
        trunc = trunc | (last_kept & ~done)
        notes.append(f"no {NEXT_STATE}: next frames paired, {int((~keep).sum())} last "
                     "frame(s) without a successor dropped")
    stamp = None
    if "timestamp" in get:
        # float32 seconds: rounded to the microsecond (0.05 s reads 50 ms, not 50.000001)
        t = get["timestamp"].astype(np.float64).reshape(-1)[keep]
        stamp = np.round(t * 1e6).astype(np.int64) * 1000
    reward = get["next.reward"].reshape(-1)[keep] if "next.reward" in get else None
    return make_columns(os.fspath(path), FORMAT, state=state[keep], action=action[keep],
                        next_state=next_state[keep], episode_id=ep[keep], step=fr[keep],
                        reward=reward, done=done[keep], truncated=trunc[keep], stamp_ns=stamp,
                        messages=len(ep), notes=notes)
