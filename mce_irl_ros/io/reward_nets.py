"""Reward-net files: a net's ``state_dict`` in a safetensors file (no pickle).

:func:`save_reward_net` writes the tensors plus the net's JSON ``config()`` under the
metadata key :data:`CONFIG_KEY`; :func:`load_reward_net` loads them into a given net or
rebuilds the net from that config (:func:`mce_irl_ros.core.reward_nets.build_module`);
:func:`save_state_dict` / :func:`load_state_dict` do the same for any ``nn.Module`` given
by the caller.  Every write is atomic (:func:`mce_irl_ros.io.files.atomic_write_bytes` of
the bytes ``safetensors.torch.save`` returns), so a crash leaves the old file or the new
one.  The bytes are those ``safetensors.torch.save_file`` wrote before (same header, same
metadata), so older files load unchanged.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping

import torch
from torch import nn

from mce_irl_ros.core.reward_nets import build_module
from mce_irl_ros.io.files import atomic_write_bytes

__all__ = ["CONFIG_KEY", "save_reward_net", "load_reward_net", "save_state_dict", "load_state_dict",
           "state_dict_bytes"]

PathLike = str | os.PathLike

#: metadata key of the JSON ``config()`` in a reward-net file
CONFIG_KEY = "mce_irl_ros.reward_net"


def _tensors(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}


def state_dict_bytes(module: nn.Module, metadata: Mapping[str, str] | None = None) -> bytes:
    """The safetensors bytes of ``module.state_dict()`` (string ``metadata`` optional)."""
    from safetensors.torch import save

    meta = None if metadata is None else {str(k): str(v) for k, v in metadata.items()}
    return save(_tensors(module), metadata=meta)


def save_state_dict(path: PathLike, module: nn.Module, metadata: Mapping[str, str] | None = None) -> None:
    """Write ``module.state_dict()`` to a safetensors file atomically (string ``metadata`` optional)."""
    atomic_write_bytes(path, state_dict_bytes(module, metadata))


def load_state_dict(path: PathLike, module: nn.Module, *, strict: bool = True) -> nn.Module:
    """Load a safetensors ``state_dict`` into ``module`` (in place; returns it)."""
    from safetensors.torch import load_file

    module.load_state_dict(load_file(str(path)), strict=strict)
    return module


def _reward_net_metadata(net: nn.Module, metadata: Mapping[str, str] | None) -> dict[str, str]:
    meta = dict(metadata or {})
    if CONFIG_KEY in meta:
        raise ValueError(f"metadata key {CONFIG_KEY!r} is reserved")
    meta[CONFIG_KEY] = json.dumps(net.config(), sort_keys=True)
    return meta


def save_reward_net(path: PathLike, net: nn.Module, metadata: Mapping[str, str] | None = None) -> None:
    """Save a reward net's parameters and its JSON ``config`` (for :func:`load_reward_net`), atomically."""
    save_state_dict(path, net, _reward_net_metadata(net, metadata))


def load_reward_net(path: PathLike, net: nn.Module | None = None, *, strict: bool = True) -> nn.Module:
    """Load a file written by :func:`save_reward_net`.

    With ``net`` the parameters are loaded into it (its config must match the
    file's); without, the net is rebuilt from the stored config first.
    """
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as fh:
        meta = fh.metadata() or {}
    if CONFIG_KEY not in meta:
        raise ValueError(f"{path}: not a reward-net file (no {CONFIG_KEY!r} metadata)")
    cfg = json.loads(meta[CONFIG_KEY])
    if net is None:
        net = build_module(cfg)
    elif json.loads(json.dumps(net.config(), sort_keys=True)) != cfg:
        raise ValueError(f"{path}: stored config {cfg} does not match the given net's {net.config()}")
    return load_state_dict(path, net, strict=strict)
