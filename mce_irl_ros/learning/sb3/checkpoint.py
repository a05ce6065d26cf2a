"""Checkpoints of an :class:`~mce_irl_ros.learning.sb3.generator.SB3Generator`: everything needed
to continue training as safetensors tensors plus JSON (no pickle; SB3's cloudpickle ``.zip`` is never
used).

:func:`generator_state_tensors` / :func:`load_generator_state_tensors` give / take the state
(policy parameters, optimiser states, the SAC replay buffer and entropy temperature, observation and
return normalisers, counters, the numpy / torch / environment RNG states) under a key prefix, for
callers that put it in a file of their own (the adversarial runs' checkpoints);
:func:`save_generator` / :func:`load_generator` write / read a whole generator file, atomically
(:func:`mce_irl_ros.io.files.atomic_write_bytes`).  The methods ``SB3Generator.state_tensors`` /
``load_state_tensors`` / ``save`` / ``load`` call these.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from mce_irl_ros.io.files import atomic_write_bytes
from mce_irl_ros.learning.sb3.optimizer_state import load_optimizer_tensors, optimizer_tensors
from mce_irl_ros.learning.sb3.support import json_safe

if TYPE_CHECKING:
    from mce_irl_ros.learning.sb3.generator import SB3Generator

__all__ = ["GENERATOR_FORMAT", "generator_state_tensors", "load_generator_state_tensors",
           "save_generator", "load_generator", "env_rng_state", "set_env_rng_state"]

#: the ``format`` metadata of a generator file
GENERATOR_FORMAT = "mce_irl_ros/sb3_generator"


def generator_state_tensors(gen: SB3Generator, prefix: str = "gen.") -> tuple[dict[str, torch.Tensor], dict]:
    """Everything needed to continue training: parameters, optimiser states, the SAC
    replay buffer and entropy temperature, normalisers, counters."""
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {"config": gen.config(), "env_steps": gen.env_steps,
                            "improvements": gen.improvements, "version": gen._version,
                            "n_updates": int(getattr(gen.model, "_n_updates", 0)),
                            "seeded": list(gen._seeded)}
    for k, v in gen.policy.state_dict().items():
        tensors[f"{prefix}policy.{k}"] = v.detach().cpu().contiguous().clone()
    opts = {"policy": gen.policy.optimizer} if gen.algo == "ppo" else \
        {"actor": gen.model.actor.optimizer, "critic": gen.model.critic.optimizer}
    if gen.algo == "sac" and gen.model.ent_coef_optimizer is not None:
        opts["ent_coef"] = gen.model.ent_coef_optimizer
        tensors[f"{prefix}log_ent_coef"] = gen.model.log_ent_coef.detach().clone()
    meta["optimizers"] = {}
    for name, opt in opts.items():
        t, m = optimizer_tensors(opt, f"{prefix}opt.{name}.")
        tensors.update(t)
        meta["optimizers"][name] = m
    if gen.algo == "sac":
        tensors[f"{prefix}ent_coef_tensor"] = torch.as_tensor(gen.model.ent_coef_tensor).reshape(1).float()
        rb = gen.model.replay_buffer
        n = rb.buffer_size if rb.full else rb.pos
        for name in ("observations", "next_observations", "actions"):
            tensors[f"{prefix}replay.{name}"] = torch.as_tensor(getattr(rb, name)[:n, 0].copy())
        meta["replay"] = {"pos": int(rb.pos), "full": bool(rb.full), "size": int(n)}
    if gen.normalizer is not None:
        tensors.update(gen.normalizer.tensors(f"{prefix}obs_norm."))
    if gen._ret_rms is not None:
        tensors.update(gen._ret_rms.tensors(f"{prefix}ret_norm."))
    meta["np_random"] = json_safe(np.random.get_state(legacy=False))
    meta["env_rngs"] = [json_safe(env_rng_state(e)) for e in gen.envs]
    tensors[f"{prefix}torch_rng"] = torch.get_rng_state().clone()
    return tensors, meta

def load_generator_state_tensors(gen: SB3Generator, tensors: Mapping[str, torch.Tensor], meta: dict,
                                 prefix: str = "gen.") -> None:
    """Inverse of :func:`generator_state_tensors`, in place (``gen`` must be built with the same config)."""
    mine, theirs = gen.config(), meta["config"]
    for key in ("algo", "length", "obs_shape", "act_low", "act_high", "normalize_obs", "policy_kwargs"):
        if json.dumps(mine.get(key), sort_keys=True) != json.dumps(theirs.get(key), sort_keys=True):
            raise ValueError(f"checkpointed generator has {key}={theirs.get(key)!r}, this one "
                             f"{mine.get(key)!r}")
    sd = {k[len(prefix) + 7:]: v for k, v in tensors.items() if k.startswith(f"{prefix}policy.")}
    gen.policy.load_state_dict(sd)
    opts = {"policy": gen.policy.optimizer} if gen.algo == "ppo" else \
        {"actor": gen.model.actor.optimizer, "critic": gen.model.critic.optimizer}
    if gen.algo == "sac" and gen.model.ent_coef_optimizer is not None:
        with torch.no_grad():
            gen.model.log_ent_coef.copy_(tensors[f"{prefix}log_ent_coef"])
        opts["ent_coef"] = gen.model.ent_coef_optimizer
    for name, opt in opts.items():
        load_optimizer_tensors(opt, tensors, meta["optimizers"][name], f"{prefix}opt.{name}.")
    if gen.algo == "sac":
        gen.model.ent_coef_tensor = tensors[f"{prefix}ent_coef_tensor"].reshape(()).clone()
        rb = gen.model.replay_buffer
        r = meta["replay"]
        n = r["size"]
        for name in ("observations", "next_observations", "actions"):
            getattr(rb, name)[:n, 0] = tensors[f"{prefix}replay.{name}"].numpy()
        rb.dones[:n] = 0.0
        rb.pos, rb.full = int(r["pos"]), bool(r["full"])
    if gen.normalizer is not None:
        gen.normalizer.load(tensors, f"{prefix}obs_norm.")
    if gen._ret_rms is not None and f"{prefix}ret_norm.mean" in tensors:
        gen._ret_rms.load(tensors, f"{prefix}ret_norm.")
    gen.env_steps = int(meta["env_steps"])
    gen.improvements = int(meta["improvements"])
    gen._version = int(meta["version"])
    gen.model._n_updates = int(meta.get("n_updates", 0))
    gen.model.num_timesteps = gen.env_steps
    gen._pending = None
    gen._norm_pending = []
    gen._since_improve = 0
    gen._seeded = [bool(x) for x in meta.get("seeded", [True] * gen.n_envs)]
    if "np_random" in meta:
        st = meta["np_random"]
        np.random.set_state({"bit_generator": st["bit_generator"], "state": {
            "key": np.asarray(st["state"]["key"], dtype=np.uint32), "pos": int(st["state"]["pos"])},
            "has_gauss": st["has_gauss"], "gauss": st["gauss"]})
    for e, st in zip(gen.envs, meta.get("env_rngs", [])):
        set_env_rng_state(e, st)
    if f"{prefix}torch_rng" in tensors:
        torch.set_rng_state(tensors[f"{prefix}torch_rng"].clone())


def save_generator(gen: SB3Generator, path, metadata: Mapping[str, str] | None = None) -> None:
    """The whole generator state (for :func:`load_generator`) in one safetensors file, written atomically."""
    from safetensors.torch import save

    tensors, meta = generator_state_tensors(gen)
    md = {"format": GENERATOR_FORMAT, "state": json.dumps(meta)}
    md.update({str(k): str(v) for k, v in (metadata or {}).items()})
    atomic_write_bytes(path, save(tensors, metadata=md))


def load_generator(gen: SB3Generator, path) -> SB3Generator:
    """Load a :func:`save_generator` file into ``gen`` (built with the same config); returns it."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as fh:
        md = fh.metadata() or {}
    if md.get("format") != GENERATOR_FORMAT:
        raise ValueError(f"{path}: not an SB3Generator state file")
    load_generator_state_tensors(gen, load_file(str(path)), json.loads(md["state"]))
    return gen


# ----------------------------------------------------------------- environment RNGs
def env_rng_state(env) -> dict | None:
    """The state of ``env.unwrapped.np_random`` (None where the env has none)."""
    try:
        return env.unwrapped.np_random.bit_generator.state
    except Exception:  # pragma: no cover - envs without np_random
        return None


def set_env_rng_state(env, st) -> None:
    """Inverse of :func:`env_rng_state` (the task's RNG, if any, follows the env's)."""
    if st is None:
        return
    try:
        rng = env.unwrapped.np_random
        rng.bit_generator.state = st
        task = getattr(env.unwrapped, "task", None)
        if task is not None:
            task.rng = rng
    except Exception:  # pragma: no cover
        pass
