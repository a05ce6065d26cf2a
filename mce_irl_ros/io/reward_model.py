"""Save and load :class:`~mce_irl_ros.io.reward_model_types.RewardModel` files (safetensors + JSON, no pickle).

File layout (a plain `safetensors <https://github.com/huggingface/safetensors>`_ file):

* tensors ``reward`` (float64, ``(S,)`` or ``(S, A)``), ``grid_low`` / ``grid_high``
  (float64, ``(d,)``) and ``grid_bins`` (int64, ``(d,)``);
* string metadata ``format = "mce_irl_ros/reward_model"``, ``format_version``, and
  ``model``: a JSON object with ``reward_model_id``, ``algorithm``, ``task``,
  ``num_actions``, ``discount``, ``horizon`` and ``metadata`` (free-form JSON).

Loading never unpickles or evaluates anything. Files are read whole after a size check
(``max_bytes``); the safetensors header is parsed here with explicit limits before the
tensors are handed to ``safetensors.numpy.load``, and every problem -- a pickle or
``torch.save`` file, a truncated file, a foreign safetensors file, wrong dtypes or shapes --
raises :class:`RewardModelFileError` naming the file and what is wrong.

Learner checkpoints (:func:`save_learner_checkpoint` / :func:`load_learner_checkpoint`) use
the same machinery: one safetensors file with the live transitions as plain numeric columns,
the last model as the bytes of a reward model file (parsed with the checks above), and the
learner's configuration and counters as JSON metadata.
"""
from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mce_irl_ros.io.files import atomic_write_bytes, json_dumps
from mce_irl_ros.io.reward_model_types import RewardModel

__all__ = ["FORMAT", "FORMAT_VERSION", "MAX_FILE_BYTES", "RewardModelFileError",
           "save_reward_model", "load_reward_model", "reward_model_to_bytes",
           "reward_model_from_bytes", "LearnerCheckpoint", "save_learner_checkpoint",
           "load_learner_checkpoint", "empty_live_columns", "CHECKPOINT_FORMAT",
           "MAX_CHECKPOINT_BYTES"]

FORMAT = "mce_irl_ros/reward_model"
FORMAT_VERSION = 1
#: Default cap on the file size (a 12x12 grid reward is ~1.5 KiB; 1e6 cells x 9 actions ~72 MiB).
MAX_FILE_BYTES = 128 * 1024 * 1024
MAX_HEADER_BYTES = 1024 * 1024
MAX_METADATA_BYTES = 256 * 1024

_TENSORS = {"reward": ("F64", "F32"), "grid_low": ("F64",), "grid_high": ("F64",),
            "grid_bins": ("I64", "U32", "I32")}


class RewardModelFileError(ValueError):
    """A reward model file is missing, too large, truncated, not ours, or inconsistent."""


PathLike = str | os.PathLike


# ----------------------------------------------------------------------------- save
def reward_model_to_bytes(model: RewardModel) -> bytes:
    """The safetensors bytes of ``model``."""
    from safetensors.numpy import save

    info = {
        "reward_model_id": model.reward_model_id, "algorithm": model.algorithm,
        "task": model.task, "num_actions": model.num_actions, "discount": model.discount,
        "horizon": model.horizon, "metadata": model.metadata,
    }
    try:
        text = json_dumps(info, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reward model metadata is not plain JSON: {exc}") from exc
    if len(text.encode()) > MAX_METADATA_BYTES:
        raise ValueError(f"reward model metadata is {len(text)} bytes of JSON, over "
                         f"{MAX_METADATA_BYTES}")
    tensors = {
        "reward": np.ascontiguousarray(model.reward, dtype=np.float64),
        "grid_low": np.ascontiguousarray(model.grid_low, dtype=np.float64),
        "grid_high": np.ascontiguousarray(model.grid_high, dtype=np.float64),
        "grid_bins": np.asarray(model.grid_bins, dtype=np.int64),
    }
    return save(tensors, metadata={"format": FORMAT, "format_version": str(FORMAT_VERSION),
                                   "model": text})


def save_reward_model(model: RewardModel, path: PathLike) -> Path:
    """Write ``model`` to ``path`` atomically; returns the path.

    Atomic: io.files.atomic_write_bytes (temporary file, fsync, rename)."""
    return atomic_write_bytes(path, reward_model_to_bytes(model))


# ----------------------------------------------------------------------------- load
def load_reward_model(path: PathLike, *, max_bytes: int = MAX_FILE_BYTES) -> RewardModel:
    """Read a reward model file written by :func:`save_reward_model`."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RewardModelFileError(f"reward model file not found: {str(path)!r}") from None
    except OSError as exc:
        raise RewardModelFileError(f"cannot access reward model file {str(path)!r}: {exc}") from None
    if not path.is_file():
        raise RewardModelFileError(f"{str(path)!r} is not a regular file")
    if st.st_size > max_bytes:
        raise RewardModelFileError(f"{str(path)!r} is {st.st_size} bytes, over the limit of "
                                   f"{max_bytes} bytes for a reward model file")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise RewardModelFileError(f"cannot read reward model file {str(path)!r}: {exc}") from None
    if len(data) > max_bytes:
        raise RewardModelFileError(f"{str(path)!r} grew beyond {max_bytes} bytes while reading")
    return reward_model_from_bytes(data, source=str(path))


def _sniff_foreign(data: bytes) -> str:
    """What a non-safetensors file looks like (``""`` if it may be safetensors)."""
    if len(data) >= 9 and data[8:9] == b"{":
        # safetensors: u64 header length, then a JSON object. The length's low byte may be
        # 0x80 followed by 2..5, which would otherwise look like a pickle protocol marker.
        return ""
    if data[:1] == b"\x80" and len(data) > 1 and 2 <= data[1] <= 5:
        return ("a Python pickle (refusing to load it: unpickling can run arbitrary code); "
                "reward models are safetensors files written by save_reward_model")
    if data[:4] == b"PK\x03\x04":
        return "a zip archive (e.g. torch.save output, which contains pickles); refusing to load it"
    if data[:6] == b"\x93NUMPY":
        return "a NumPy .npy file, not a reward model"
    return ""


def _read_safetensors(data: bytes, fail, *, fmt: str, version: int, spec: dict,
                      kind: str, writer: str) -> tuple:
    """Check a safetensors blob (header length and JSON, our ``format`` / version metadata,
    exactly the tensors of ``spec`` with allowed dtypes and sane shapes, data complete) and
    load it; returns ``(metadata, tensors)``. Never unpickles anything."""
    foreign = _sniff_foreign(data)
    if foreign:
        fail(f"is {foreign}".replace("not a reward model", f"not a {kind}"))
    if len(data) < 8:
        fail(f"is only {len(data)} bytes: truncated or not a safetensors {kind} file")
    (n,) = struct.unpack("<Q", data[:8])
    if n > MAX_HEADER_BYTES:
        fail(f"is not a safetensors {kind} (header length {n} is over {MAX_HEADER_BYTES})")
    if 8 + n > len(data):
        fail(f"truncated: the safetensors header says {n} bytes but the file has "
             f"{len(data) - 8} after the length prefix")
    if n < 2 or data[8:9] != b"{":
        fail("is not a safetensors file (its header is not a JSON object); "
             f"{kind}s are written by {writer}")
    try:
        header = json.loads(data[8:8 + n].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        fail(f"safetensors header is not valid JSON: {exc}")
    if not isinstance(header, dict):
        fail("safetensors header is not a JSON object")
    meta = header.get("__metadata__")
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        fail(f"is a safetensors file but not an mce_irl_ros {kind} (metadata format "
             f"{(meta or {}).get('format') if isinstance(meta, dict) else None!r}, expected {fmt!r})")
    if meta.get("format_version") != str(version):
        fail(f"{kind} format version {meta.get('format_version')!r} is not supported "
             f"(this code reads version {version})")

    # Tensors: names, dtypes, ranks, and that the data section is complete.
    names = sorted(k for k in header if k != "__metadata__")
    if names != sorted(spec):
        fail(f"has tensors {names}, expected {sorted(spec)}")
    end = 0
    for name, allowed in spec.items():
        t = header[name]
        if not isinstance(t, dict) or t.get("dtype") not in allowed:
            fail(f"tensor {name!r} has dtype {t.get('dtype') if isinstance(t, dict) else t!r}, "
                 f"expected one of {list(allowed)}")
        shape, offs = t.get("shape"), t.get("data_offsets")
        if (not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape)
                or not isinstance(offs, list) or len(offs) != 2
                or not all(isinstance(o, int) for o in offs)):
            fail(f"tensor {name!r} has a malformed shape {shape!r} or data_offsets {offs!r}")
        end = max(end, offs[1])
    have = len(data) - 8 - n
    if have < end:
        fail(f"truncated: the header declares {end} bytes of tensor data but only {have} are present")
    from safetensors import SafetensorError
    from safetensors.numpy import load
    try:
        tensors = load(data)
    except SafetensorError as exc:
        fail(f"invalid safetensors data: {exc}")
    return meta, tensors


def reward_model_from_bytes(data: bytes, *, source: str = "<bytes>") -> RewardModel:
    """Parse and validate reward model bytes; ``source`` names them in errors."""
    def fail(msg: str):
        raise RewardModelFileError(f"{source}: {msg}")

    meta, tensors = _read_safetensors(data, fail, fmt=FORMAT, version=FORMAT_VERSION,
                                      spec=_TENSORS, kind="reward model",
                                      writer="save_reward_model")

    text = meta.get("model")
    if not isinstance(text, str) or len(text) > MAX_METADATA_BYTES:
        fail(f"model metadata must be a JSON string of at most {MAX_METADATA_BYTES} bytes")
    try:
        info = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"model metadata is not valid JSON: {exc}")
    keys = {"reward_model_id": str, "algorithm": str, "task": str, "num_actions": int,
            "discount": (int, float), "horizon": int, "metadata": dict}
    if not isinstance(info, dict):
        fail("model metadata is not a JSON object")
    for k, typ in keys.items():
        if k not in info:
            fail(f"model metadata lacks {k!r}")
        v = info[k]
        if not isinstance(v, typ) or isinstance(v, bool):
            fail(f"model metadata {k!r} = {v!r} has the wrong type (expected {typ})")
    if not math.isfinite(float(info["discount"])):
        fail(f"discount {info['discount']!r} is not finite")
    for name in ("grid_low", "grid_high", "grid_bins"):
        if tensors[name].ndim != 1:
            fail(f"tensor {name!r} must be 1-D, got shape {list(tensors[name].shape)}")
    if tensors["reward"].ndim not in (1, 2):
        fail(f"tensor 'reward' must be (S,) or (S, A), got shape {list(tensors['reward'].shape)}")
    bins = tensors["grid_bins"]
    if bins.size and (bins.min() < 1 or float(np.prod(bins.astype(np.float64))) > 1e9):
        fail(f"grid_bins {bins.tolist()} must be positive with at most 1e9 cells")
    try:
        return RewardModel(
            reward=tensors["reward"].astype(np.float64), grid_low=tensors["grid_low"],
            grid_high=tensors["grid_high"], grid_bins=tuple(int(b) for b in bins),
            num_actions=info["num_actions"], discount=float(info["discount"]),
            horizon=info["horizon"], task=info["task"], algorithm=info["algorithm"],
            reward_model_id=info["reward_model_id"], metadata=info["metadata"])
    except ValueError as exc:
        fail(f"inconsistent reward model: {exc}")


# ----------------------------------------------------------------------------- learner checkpoints
CHECKPOINT_FORMAT = "mce_irl_ros/learner_checkpoint"
CHECKPOINT_VERSION = 1
#: Default cap on a learner checkpoint file (1 million live transitions are ~90 MB).
MAX_CHECKPOINT_BYTES = 1024 * 1024 * 1024
#: Live transition columns of a checkpoint: name -> (allowed dtypes, rank).
CHECKPOINT_COLUMNS = {"state": (("F64",), 2), "next_state": (("F64",), 2),
                      "action": (("I64",), 1), "episode_id": (("U64",), 1),
                      "step": (("I64",), 1), "stamp_ns": (("I64",), 1)}
_CKPT_TENSORS = {**{k: v[0] for k, v in CHECKPOINT_COLUMNS.items()}, "reward_model": ("U8",)}


@dataclass
class LearnerCheckpoint:
    """What a live learner needs to resume: its configuration (checked on resume), counters,
    the live transitions it has accumulated (columns of :data:`CHECKPOINT_COLUMNS`) and the
    last learned model (or None)."""

    config: dict
    counters: dict
    live: dict[str, np.ndarray]
    model: RewardModel | None = None

    @property
    def n_transitions(self) -> int:
        return int(self.live["step"].shape[0])


def empty_live_columns(state_dim: int = 4) -> dict[str, np.ndarray]:
    return {"state": np.zeros((0, state_dim)), "next_state": np.zeros((0, state_dim)),
            "action": np.zeros(0, np.int64), "episode_id": np.zeros(0, np.uint64),
            "step": np.zeros(0, np.int64), "stamp_ns": np.zeros(0, np.int64)}


def save_learner_checkpoint(ckpt: LearnerCheckpoint, path: PathLike) -> Path:
    """Write ``ckpt`` to ``path`` (safetensors; JSON metadata) atomically."""
    from safetensors.numpy import save

    tensors = {}
    for name, (dtypes, ndim) in CHECKPOINT_COLUMNS.items():
        dt = {"F64": np.float64, "I64": np.int64, "U64": np.uint64}[dtypes[0]]
        a = np.ascontiguousarray(ckpt.live[name], dtype=dt)
        if a.ndim != ndim:
            raise ValueError(f"checkpoint column {name!r} must be {ndim}-D, got {a.shape}")
        tensors[name] = a
    blob = reward_model_to_bytes(ckpt.model) if ckpt.model is not None else b""
    tensors["reward_model"] = np.frombuffer(blob, dtype=np.uint8).copy()
    try:
        meta = {"format": CHECKPOINT_FORMAT, "format_version": str(CHECKPOINT_VERSION),
                "config": json_dumps(ckpt.config, sort_keys=True, allow_nan=False),
                "counters": json_dumps(ckpt.counters, sort_keys=True, allow_nan=False)}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint config / counters are not plain JSON: {exc}") from exc
    return atomic_write_bytes(path, save(tensors, metadata=meta))


def load_learner_checkpoint(path: PathLike, *,
                            max_bytes: int = MAX_CHECKPOINT_BYTES) -> LearnerCheckpoint:
    """Read a checkpoint written by :func:`save_learner_checkpoint` (RewardModelFileError
    naming the file and the problem otherwise; nothing is unpickled or evaluated)."""
    path = Path(path)
    source = str(path)

    def fail(msg: str):
        raise RewardModelFileError(f"learner checkpoint {source!r}: {msg}")

    try:
        st = path.stat()
    except FileNotFoundError:
        raise RewardModelFileError(f"learner checkpoint not found: {source!r}") from None
    except OSError as exc:
        fail(f"cannot access it: {exc}")
    if not path.is_file():
        fail("is not a regular file")
    if st.st_size > max_bytes:
        fail(f"is {st.st_size} bytes, over the limit of {max_bytes} bytes")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        fail(f"cannot read it: {exc}")
    if len(data) > max_bytes:
        fail(f"grew beyond {max_bytes} bytes while reading")
    meta, t = _read_safetensors(data, fail, fmt=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION,
                                spec=_CKPT_TENSORS, kind="learner checkpoint",
                                writer="the learner node")
    out = {}
    for key in ("config", "counters"):
        try:
            v = json.loads(meta.get(key, ""))
        except json.JSONDecodeError as exc:
            fail(f"metadata {key!r} is not valid JSON: {exc}")
        if not isinstance(v, dict):
            fail(f"metadata {key!r} is not a JSON object")
        out[key] = v
    n = t["step"].shape[0]
    for name, (_d, ndim) in CHECKPOINT_COLUMNS.items():
        a = t[name]
        if a.ndim != ndim or a.shape[0] != n:
            fail(f"column {name!r} has shape {list(a.shape)}, expected {ndim}-D with {n} rows")
    if t["state"].shape != t["next_state"].shape:
        fail(f"state {list(t['state'].shape)} and next_state {list(t['next_state'].shape)} differ")
    for name in ("state", "next_state"):
        if n and not np.all(np.isfinite(t[name])):
            fail(f"column {name!r} has non-finite values")
    if n and (t["step"].min() < 0 or t["action"].min() < 0):
        fail("negative steps or actions")
    model = None
    if t["reward_model"].size:
        model = reward_model_from_bytes(t["reward_model"].tobytes(),
                                        source=f"{source} (reward_model)")
    return LearnerCheckpoint(out["config"], out["counters"],
                             {k: t[k] for k in CHECKPOINT_COLUMNS}, model)
