"""Demonstrations as `imitation`'s trajectory dataset (``imitation.data.serialize.save`` /
``load`` of imitation 1.0: a HuggingFace ``datasets.Dataset`` saved to disk), written and read
with pyarrow alone, so neither ``imitation`` nor ``datasets`` has to be installed.

The directory ``datasets.Dataset.save_to_disk`` makes::

    data-00000-of-00001.arrow   Arrow IPC stream, one row per trajectory
    dataset_info.json           {"features": ..., "citation": "", ...}
    state.json                  {"_data_files": [{"filename": ...}], "_fingerprint": ..., ...}

Row fields (imitation.data.huggingface_utils.trajectories_to_dict): ``obs`` (T+1, d) float64,
``acts`` (T, k) float64 or (T,) int64 for discrete actions, ``infos`` T jsonpickle strings
(here plain JSON objects ``{"episode_id", "step", "stamp_ns"}``: what the reader restores),
``terminal`` bool, and ``rews`` (T,) float64 only when every reward is known
(TrajectoryWithRew); otherwise the rows are plain Trajectory.

Features are written in the ``Sequence`` form that datasets 2.x (imitation 1.0.1's) and newer
(which write ``List``) both read.
"""
from __future__ import annotations

import json
import os
import secrets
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

__all__ = ["FORMAT", "write_imitation", "read_imitation", "is_imitation_dir", "integral_actions"]

FORMAT = "imitation"
DATA_FILE = "data-00000-of-00001.arrow"


def _value(dtype: str) -> dict:
    return {"dtype": dtype, "_type": "Value"}


def _seq(feature: dict) -> dict:
    return {"feature": feature, "_type": "Sequence"}


def integral_actions(action: np.ndarray) -> bool:
    """True when every action is one integer-valued element (a discrete action index)."""
    return action.ndim == 2 and action.shape[1] == 1 and bool(
        np.all(np.isfinite(action)) and np.all(action == np.round(action)))


def _nested(pa: Any, values: np.ndarray, outer: np.ndarray) -> Any:
    """list<list<double>> (or list<scalar> for 1-D ``values``) with row lengths ``outer``."""
    offsets = np.concatenate([[0], np.cumsum(outer)]).astype(np.int32)
    if values.ndim == 1:
        return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values))
    d = values.shape[1]
    inner = pa.ListArray.from_arrays(pa.array(np.arange(values.shape[0] + 1, dtype=np.int32) * d),
                                     pa.array(values.reshape(-1)))
    return pa.ListArray.from_arrays(pa.array(offsets), inner)


def write_imitation(cols: TransitionColumns, out: str | os.PathLike, *,
                    discrete: bool | None = None, split_gaps: bool = True,
                    overwrite: bool = False) -> ExportReport:
    """Write ``cols`` to the directory ``out`` as imitation's trajectory dataset (one trajectory
    per episode, cut at gaps: see :func:`~mce_irl_ros.io.export.common.trajectories`).
    ``discrete``: actions as int64 indices (None: when every action is one integer value)."""
    pa, _, ipc = arrow()
    segs, cuts = trajectories(cols, split_gaps=split_gaps)
    if not segs:
        raise DatasetError("no transitions to export")
    if discrete is None:
        discrete = integral_actions(cols.action)
    elif discrete and cols.action.shape[1] != 1:
        raise DatasetError(f"discrete actions need one element, these have {cols.action.shape[1]}")
    order = np.concatenate(segs)
    lengths = np.array([len(s) for s in segs], dtype=np.int64)
    last = np.array([s[-1] for s in segs], dtype=np.int64)
    # obs: each trajectory's states then its last next_state
    obs = np.concatenate([np.concatenate([cols.state[s], cols.next_state[s[-1:]]]) for s in segs])
    acts = cols.action[order]
    acts = acts[:, 0].astype(np.int64) if discrete else acts
    infos = [json_dumps({"episode_id": int(cols.episode_id[i]), "step": int(cols.step[i]),
                         "stamp_ns": int(cols.stamp_ns[i])}) for i in order]
    info_off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    reward = cols.reward[order]
    with_rews = bool(np.all(np.isfinite(reward)))
    arrays = {"obs": _nested(pa, obs, lengths + 1), "acts": _nested(pa, acts, lengths),
              "infos": pa.ListArray.from_arrays(pa.array(info_off), pa.array(infos, pa.string())),
              "terminal": pa.array(cols.done[last], pa.bool_())}
    features = {"obs": _seq(_seq(_value("float64"))),
                "acts": _seq(_value("int64")) if discrete else _seq(_seq(_value("float64"))),
                "infos": _seq(_value("string")), "terminal": _value("bool")}
    if with_rews:
        arrays["rews"] = _nested(pa, reward, lengths)
        features["rews"] = _seq(_value("float64"))
    meta = {"huggingface": json_dumps({"info": {"features": features}})}
    table = pa.table(arrays).replace_schema_metadata(meta)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        with atomic_path(tmp / DATA_FILE) as p, ipc.new_stream(str(p), table.schema) as w:
            w.write_table(table)
        atomic_write_text(tmp / "dataset_info.json", json_dumps(
            {"citation": "", "description": "", "features": features, "homepage": "",
             "license": ""}, indent=2))
        atomic_write_text(tmp / "state.json", json_dumps(
            {"_data_files": [{"filename": DATA_FILE}], "_fingerprint": secrets.token_hex(8),
             "_format_columns": None, "_format_kwargs": {}, "_format_type": None,
             "_output_all_columns": False, "_split": None}, indent=2))
    notes = [f"{cuts} episode(s) cut where a step or state was missing"] if cuts else []
    if not with_rews:
        notes.append("rewards unknown: written as Trajectory (no rews)")
    return ExportReport(os.fspath(out), FORMAT, len(segs), int(lengths.sum()), notes)


def is_imitation_dir(path: str | os.PathLike) -> bool:
    p = Path(path)
    return (p / "state.json").is_file() and (p / "dataset_info.json").is_file()


def _rows(col: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A list<list<x>> / list<x> column as ``(values (m, w), lengths per row)``."""
    lengths = col.value_lengths().to_numpy(zero_copy_only=False).astype(np.int64)
    flat = col.flatten()
    if hasattr(flat, "value_lengths"):  # list<list<x>>
        widths = np.unique(flat.value_lengths().to_numpy(zero_copy_only=False))
        if widths.size > 1:
            raise DatasetError(f"{what}: rows of different widths {widths.tolist()}")
        w = int(widths[0]) if widths.size else 0
        values = flat.flatten().to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, w)
    else:
        values = flat.to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, 1)
    return values, lengths


def _decode_info(text: str) -> dict:
    try:
        v = json.loads(text)
    except (TypeError, ValueError):
        return {}
    return v if isinstance(v, dict) else {}


def _ids_from_infos(table: Any, traj: np.ndarray, pos: np.ndarray,
                    act_len: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """episode_id / step / stamp_ns of every transition: from the infos when every one carries
    them and trajectories sharing an episode_id have disjoint step ranges (so they cannot be
    mixed up again), else the trajectory's index and the position in it (stamps 0)."""
    n = traj.shape[0]
    fallback = traj.astype(np.int64), pos.astype(np.int64), np.zeros(n, np.int64)
    if "infos" not in table.column_names:
        return fallback
    infos = [_decode_info(t) for t in table.column("infos").chunk(0).flatten().to_pylist()]
    if len(infos) != n or not all({"episode_id", "step"} <= d.keys() for d in infos):
        return fallback
    try:
        eid = np.array([int(d["episode_id"]) for d in infos], dtype=np.int64)
        step = np.array([int(d["step"]) for d in infos], dtype=np.int64)
        stamp = np.array([int(d.get("stamp_ns", 0)) for d in infos], dtype=np.int64)
    except (TypeError, ValueError, OverflowError):
        return fallback
    spans: dict[int, list[tuple[int, int]]] = {}
    start = np.cumsum(act_len) - act_len
    for s0, m in zip(start, act_len, strict=True):
        if m:
            ids = eid[s0:s0 + m]
            if np.any(ids != ids[0]):
                return fallback
            spans.setdefault(int(ids[0]), []).append((int(step[s0:s0 + m].min()),
                                                      int(step[s0:s0 + m].max())))
    for ranges in spans.values():
        ranges.sort()
        if any(b[0] <= a[1] for a, b in zip(ranges, ranges[1:])):
            return fallback
    return eid, step, stamp


def read_imitation(path: str | os.PathLike) -> TransitionColumns:
    """The transitions of an imitation trajectory dataset directory (written here or by
    ``imitation.data.serialize.save``): state = obs[:-1], next_state = obs[1:] per trajectory;
    the last transition done when the trajectory is terminal, else truncated; episode_id /
    step / stamp_ns from the infos where they carry them, else trajectory index / position."""
    pa, _, ipc = arrow()
    p = Path(path)
    if not is_imitation_dir(p):
        raise DatasetError(f"{p}: not a saved datasets.Dataset (no state.json / dataset_info.json)")
    state = json.loads((p / "state.json").read_text(encoding="utf-8"))
    files = [f["filename"] for f in state.get("_data_files", [])]
    if not files or any(os.sep in f or f.startswith(".") for f in files):
        raise DatasetError(f"{p}/state.json: no (or unsafe) _data_files {files}")
    tables = []
    for f in files:
        with pa.OSFile(str(p / f)) as src:
            tables.append(ipc.open_stream(src).read_all())
    table = pa.concat_tables(tables).combine_chunks()
    missing = {"obs", "acts", "terminal"} - set(table.column_names)
    if missing:
        raise DatasetError(f"{p}: not imitation trajectories (missing {sorted(missing)})")
    obs, obs_len = _rows(table.column("obs").chunk(0), "obs")
    acts, act_len = _rows(table.column("acts").chunk(0), "acts")
    if not np.array_equal(obs_len, act_len + 1):
        raise DatasetError(f"{p}: obs must have one row more than acts in every trajectory")
    n, ntraj = int(act_len.sum()), len(act_len)
    traj = np.repeat(np.arange(ntraj), act_len)
    pos = np.arange(n) - np.repeat(np.cumsum(act_len) - act_len, act_len)
    obs_start = np.repeat(np.cumsum(obs_len) - obs_len, act_len) + pos
    last = pos == np.repeat(act_len - 1, act_len)
    terminal = table.column("terminal").to_numpy(zero_copy_only=False).astype(bool)[traj]
    reward = None
    if "rews" in table.column_names:
        reward, _ = _rows(table.column("rews").chunk(0), "rews")
    episode_id, step, stamp = _ids_from_infos(table, traj, pos, act_len)
    return make_columns(os.fspath(path), FORMAT, state=obs[obs_start], action=acts,
                        next_state=obs[obs_start + 1], episode_id=episode_id, step=step,
                        reward=reward, done=last & terminal, truncated=last & ~terminal,
                        stamp_ns=stamp)
