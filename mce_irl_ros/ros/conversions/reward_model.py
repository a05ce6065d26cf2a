"""mce_irl_interfaces/RewardModel <-> numpy (:class:`RewardModelData`) and <-> the io layer's
:class:`~mce_irl_ros.io.reward_model_types.RewardModel` (:func:`reward_model_to_msg`,
:func:`msg_to_reward_model`)."""
from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.io.reward_model_types import RewardModel
from mce_irl_ros.ros.conversions.validation import (
    _U32,
    MAX_METADATA_LEN,
    ConversionError,
    _check_str,
    _check_uint,
    _u32_array,
    as_vector,
    header_ns,
    set_stamp,
    to_float_array,
)
from mce_irl_ros.tasks import registry

__all__ = ["RewardModelData", "reward_model_msg", "reward_model_from_msg", "reward_model_to_msg",
           "msg_to_reward_model"]


class RewardModelData(NamedTuple):
    """A decoded RewardModel; ``reward`` is reshaped to ``shape``."""

    reward: np.ndarray
    reward_model_id: str
    algorithm: str
    task: str
    num_states: int
    num_actions: int
    grid_low: np.ndarray
    grid_high: np.ndarray
    grid_bins: tuple[int, ...]
    num_action_bins: int
    discount: float
    horizon: int
    metadata: dict
    stamp_ns: int



def reward_model_msg(reward: Any, *, reward_model_id: str, algorithm: str = "", task: str = "",
                     num_states: int | None = None, num_actions: int | None = None,
                     grid_low: Sequence[float] = (), grid_high: Sequence[float] = (),
                     grid_bins: Sequence[int] = (), num_action_bins: int = 0,
                     discount: float = 1.0, horizon: int = 0,
                     metadata: None | str | dict = None, stamp_ns: int | None = None,
                     frame_id: str = "", msg: Any = None) -> Any:
    """mce_irl_interfaces/RewardModel from a reward array of shape (S,), (S, A) or (S, A, S).

    ``num_states`` / ``num_actions`` default to the array's shape (``num_actions`` 0 for a
    state-only reward). ``metadata`` may be a dict (dumped as JSON) or a JSON string.
    """
    if msg is None:
        from mce_irl_interfaces.msg import RewardModel

        msg = RewardModel()
    r = np.asarray(reward, dtype=np.float64)
    if r.ndim not in (1, 2, 3) or r.size == 0:
        raise ConversionError("reward_model.reward", "wrong_type",
                              f"expected a non-empty (S,), (S, A) or (S, A, S) array, "
                              f"got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        i = int(np.argmax(~np.isfinite(r.reshape(-1))))
        raise ConversionError(f"reward_model.reward[{i}]", "non_finite",
                              f"{float(r.reshape(-1)[i])!r} is not finite")
    S = int(r.shape[0]) if num_states is None else int(num_states)
    A = (int(r.shape[1]) if r.ndim >= 2 else 0) if num_actions is None else int(num_actions)
    _check_reward_shape(r.shape, S, A)
    if isinstance(metadata, dict):
        metadata = json_dumps(metadata, sort_keys=True)
    set_stamp(msg, stamp_ns, frame_id)
    msg.reward_model_id = str(reward_model_id)
    msg.algorithm = str(algorithm)
    msg.task = str(task)
    msg.num_states = _check_uint(S, "reward_model.num_states", _U32)
    msg.num_actions = _check_uint(A, "reward_model.num_actions", _U32)
    msg.reward = to_float_array(r)
    msg.shape = _u32_array(r.shape, "reward_model.shape")
    msg.grid_low = to_float_array(as_vector(grid_low, "reward_model.grid_low"))
    msg.grid_high = to_float_array(as_vector(grid_high, "reward_model.grid_high"))
    msg.grid_bins = _u32_array(np.asarray(grid_bins), "reward_model.grid_bins")
    msg.num_action_bins = _check_uint(num_action_bins, "reward_model.num_action_bins", _U32)
    msg.discount = float(discount)
    msg.horizon = _check_uint(horizon, "reward_model.horizon", _U32)
    msg.metadata_json = metadata or ""
    return msg


def _check_reward_shape(shape: tuple[int, ...], S: int, A: int) -> None:
    expected = {1: (S,), 2: (S, A), 3: (S, A, S)}.get(len(shape))
    if expected is None or tuple(shape) != expected:
        raise ConversionError("reward_model.shape", "inconsistent",
                              f"shape {list(shape)} does not match num_states={S}, "
                              f"num_actions={A} (expected [S], [S, A] or [S, A, S])")


def reward_model_from_msg(msg: Any, *, max_elements: int = 64 * 1024 * 1024) -> RewardModelData:
    """Validate and decode a RewardModel (reward reshaped to ``shape``; at most
    ``max_elements`` reward values, strings and metadata size-limited)."""
    if len(msg.shape) > 3:
        raise ConversionError("reward_model.shape", "wrong_length",
                              f"wrong length {len(msg.shape)}, expected 1, 2 or 3")
    shape = tuple(int(x) for x in msg.shape)
    S, A = int(msg.num_states), int(msg.num_actions)
    if not shape:
        raise ConversionError("reward_model.shape", "wrong_length", "empty shape")
    model_id = _check_str(msg.reward_model_id, "reward_model.reward_model_id")
    algorithm = _check_str(msg.algorithm, "reward_model.algorithm")
    task = _check_str(msg.task, "reward_model.task")
    _check_str(msg.metadata_json, "reward_model.metadata_json", MAX_METADATA_LEN)
    stamp = header_ns(msg, "reward_model")
    if len(msg.grid_bins) > 64:
        raise ConversionError("reward_model.grid_bins", "too_large",
                              f"too large ({len(msg.grid_bins)} elements, at most 64)")
    r = as_vector(msg.reward, "reward_model.reward", max_len=max_elements, max_abs=None)
    if int(np.prod(shape)) != r.shape[0]:
        raise ConversionError("reward_model.reward", "wrong_length",
                              f"wrong length {r.shape[0]}, expected {int(np.prod(shape))} "
                              f"(product of shape {list(shape)})")
    _check_reward_shape(shape, S, A)
    low = as_vector(msg.grid_low, "reward_model.grid_low", max_len=64)
    high = as_vector(msg.grid_high, "reward_model.grid_high", max_len=64)
    bins = tuple(int(b) for b in msg.grid_bins)
    if not (len(low) == len(high) == len(bins)):
        raise ConversionError("reward_model.grid_bins", "inconsistent",
                              f"grid_low/grid_high/grid_bins lengths {len(low)}/{len(high)}/"
                              f"{len(bins)} differ")
    if bins and int(np.prod(bins)) != S:
        raise ConversionError("reward_model.grid_bins", "inconsistent",
                              f"grid of {list(bins)} = {int(np.prod(bins))} cells but "
                              f"num_states={S}")
    if np.any(high <= low):
        raise ConversionError("reward_model.grid_high", "out_of_range",
                              "every grid_high must be > grid_low")
    meta: dict = {}
    if msg.metadata_json:
        try:
            meta = json.loads(msg.metadata_json)
        except ValueError as exc:
            raise ConversionError("reward_model.metadata_json", "wrong_type",
                                  f"not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ConversionError("reward_model.metadata_json", "wrong_type",
                                  "must be a JSON object")
    return RewardModelData(r.reshape(shape), model_id, algorithm, task, S, A, low, high, bins,
                           int(msg.num_action_bins), float(msg.discount), int(msg.horizon), meta,
                           stamp)


# --------------------------------------------------------------------------- io RewardModel


def reward_model_to_msg(model: RewardModel, *, stamp_ns: int | None = None, frame_id: str = "",
                        num_action_bins: int | None = None, msg: Any = None) -> Any:
    """mce_irl_interfaces/RewardModel for an io :class:`RewardModel` (a learned grid reward).

    ``num_action_bins`` defaults to the action bins per axis of the model's task in the task
    registry (0 for a task without a discrete grid of commands)."""
    if num_action_bins is None:
        try:
            num_action_bins = registry.get(model.task).action_bins_per_axis
        except registry.TaskError:
            num_action_bins = 0
    return reward_model_msg(
        model.reward, reward_model_id=model.reward_model_id, algorithm=model.algorithm,
        task=model.task, num_states=model.n_states, num_actions=model.num_actions,
        grid_low=model.grid_low, grid_high=model.grid_high, grid_bins=model.grid_bins,
        num_action_bins=num_action_bins, discount=model.discount, horizon=model.horizon,
        metadata=model.metadata, stamp_ns=stamp_ns, frame_id=frame_id, msg=msg)


def msg_to_reward_model(msg: Any, *, max_elements: int = 1 << 20) -> RewardModel:
    """An io :class:`RewardModel` from a RewardModel message: :func:`reward_model_from_msg`'s
    checks, a reward of shape ``[S]`` or ``[S, A]``, and the RewardModel's own (a ValueError --
    ConversionError is one -- if any fails)."""
    d = reward_model_from_msg(msg, max_elements=max_elements)
    if d.reward.ndim not in (1, 2):
        raise ValueError(f"reward of shape {list(d.reward.shape)} is not supported (need [S] or "
                         "[S, A])")
    return RewardModel(reward=d.reward, grid_low=d.grid_low, grid_high=d.grid_high,
                       grid_bins=d.grid_bins, num_actions=d.num_actions, discount=d.discount,
                       horizon=d.horizon, task=d.task, algorithm=d.algorithm,
                       reward_model_id=d.reward_model_id or "unnamed", metadata=d.metadata)
