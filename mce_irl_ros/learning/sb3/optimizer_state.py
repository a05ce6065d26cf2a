"""A torch optimiser's state as flat tensors plus JSON, for safetensors checkpoints (no pickle).

:func:`optimizer_tensors` splits ``opt.state_dict()`` into its per-parameter tensors (keys
``<prefix><param id>.<name>``) and a JSON part (``param_groups``, non-tensor entries);
:func:`load_optimizer_tensors` puts them back.  Used by the generator checkpoints
(:mod:`mce_irl_ros.learning.sb3.checkpoint`) and the adversarial runs' discriminator optimiser.
"""
from __future__ import annotations

from collections.abc import Mapping

import torch

__all__ = ["optimizer_tensors", "load_optimizer_tensors"]


def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
    """An optimiser's ``state_dict`` as flat tensors plus JSON (``param_groups`` and the
    non-tensor per-parameter entries)."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"{prefix}{pid}.{k}"] = v.detach().cpu().contiguous().clone()
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars,
                     "state_ids": sorted(int(p) for p in sd["state"])}


def load_optimizer_tensors(opt: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: dict,
                           prefix: str) -> None:
    """Inverse of :func:`optimizer_tensors` (in place)."""
    state: dict[int, dict] = {int(p): {} for p in meta["state_ids"]}
    for key, v in tensors.items():
        if key.startswith(prefix):
            pid, _, name = key[len(prefix):].partition(".")
            state.setdefault(int(pid), {})[name] = v.clone()
    for key, v in meta["scalars"].items():
        pid, _, name = key.partition(".")
        state.setdefault(int(pid), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
