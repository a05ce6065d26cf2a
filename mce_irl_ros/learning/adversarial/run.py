"""One adversarial run (AIRL / GCL / GAN-GCL): build, train, checkpoint (no rclpy).

:class:`AdversarialRun` puts together the reward net and the algorithm of the registry's
trainer (:mod:`mce_irl_ros.learning.adversarial.algorithms`), an
:class:`~mce_irl_ros.learning.sb3.generator.SB3Generator` (stable-baselines3 PPO or SAC) on
the task's gymnasium environment and the demonstrations.  ``train`` runs iterations with a
progress callback and periodic checkpoints; :meth:`AdversarialRun.save_checkpoint` /
:meth:`AdversarialRun.load_checkpoint` write / read one safetensors file (reward net,
discriminator optimiser, generator with its optimisers / replay buffer, RNG states, iteration,
history; no pickle; written atomically) so a resumed run continues where it stopped.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np

from mce_irl_ros.io.files import atomic_path
from mce_irl_ros.learning import registry
from mce_irl_ros.learning.adversarial.config import AdversarialConfig, reward_columns
from mce_irl_ros.learning.adversarial.data import demonstrations_fingerprint

__all__ = ["AdversarialRun", "CHECKPOINT_FORMAT", "reward_test_fn"]

CHECKPOINT_FORMAT = "mce_irl_ros/adversarial_checkpoint"


class AdversarialRun:
    """One AIRL / GCL / GAN-GCL run on fixed-length continuous demonstrations."""

    def __init__(self, algorithm: str, demonstrations, env_fn: Callable[[], object],
                 config: AdversarialConfig | None = None, *, env_name: str = ""):
        import torch

        from mce_irl_ros.core.reward_nets import MLPStateFn
        from mce_irl_ros.learning.sb3.generator import SB3Generator

        try:
            spec = registry.get(algorithm, registry.ADVERSARIAL)
        except registry.UnknownAlgorithm:
            raise ValueError(f"unknown adversarial algorithm {algorithm!r}: supported are "
                             f"{sorted(registry.names(registry.ADVERSARIAL))}") from None
        algo = spec.name
        self.algorithm = algo
        self.spec = spec
        self.cfg = cfg = config or AdversarialConfig()
        self.demos = demonstrations
        self.env_name = env_name
        self.fingerprint = demonstrations_fingerprint(demonstrations)
        torch.manual_seed(cfg.seed)
        L = demonstrations.length
        kw = dict(learning_rate=cfg.gen_lr, batch_size=cfg.gen_batch_size,
                  policy_kwargs={"net_arch": list(cfg.gen_hidden)})
        if cfg.generator == "ppo":
            kw.update(n_epochs=cfg.gen_epochs, gae_lambda=cfg.gae_lambda)
        self.generator = SB3Generator(env_fn, algo=cfg.generator, length=L, discount=cfg.discount,
                                      n_envs=cfg.n_envs, algo_kwargs=kw, seed=cfg.seed,
                                      episodes_per_improve=cfg.gen_episodes,
                                      normalize_obs=cfg.normalize_obs,
                                      normalize_reward=cfg.normalize_reward and cfg.generator == "ppo")
        obs_dim = int(np.prod(demonstrations.obs.shape[2:]))
        if obs_dim != int(np.prod(self.generator.obs_shape)):
            raise ValueError(f"demonstrations have {obs_dim}-dimensional observations, the "
                             f"environment {self.generator.obs_shape}")
        if demonstrations.acts.shape[2:] != (self.generator.act_dim,):
            raise ValueError(f"demonstrations have actions of shape "
                             f"{tuple(demonstrations.acts.shape[2:])}, the environment "
                             f"({self.generator.act_dim},)")
        torch.manual_seed(cfg.seed)
        if cfg.reward_input_norm and not spec.accepts("reward_input_norm"):
            raise ValueError(f"reward_input_norm is an AIRL option (its discriminator steps update the "
                             f"statistics), not {algo}'s")
        norm = bool(cfg.reward_input_norm)
        g = MLPStateFn(obs_dim, cfg.hidden, obs_indices=reward_columns(cfg, obs_dim), input_norm=norm)
        common = dict(lr=cfg.disc_lr, n_gen_episodes=cfg.gen_episodes, weight_decay=cfg.weight_decay,
                      seed=cfg.seed)
        self.net = self.trainer = self.bc = None
        spec.trainer.build(self, g, obs_dim, common)
        self.started = time.time()
        self.seconds = 0.0          # training wall time, accumulated over resumes

    # -------------------------------------------------------------- properties
    @property
    def iteration(self) -> int:
        return int(self.trainer.iteration)

    @property
    def history(self) -> dict[str, list[float]]:
        return self.trainer.history

    @property
    def env_steps(self) -> int:
        return int(self.generator.env_steps)

    # -------------------------------------------------------------- training
    def train(self, n_iterations: int | None = None, *, progress: Callable[[int, dict], None] | None = None,
              checkpoint_path: str | None = None, checkpoint_every: int = 0,
              should_stop: Callable[[], bool] | None = None) -> int:
        """Run until ``config.iterations`` in total (or ``n_iterations`` more); ``progress(it,
        last_stats)`` after each iteration; a checkpoint every ``checkpoint_every`` iterations
        and at the end.  Returns the iteration reached."""
        target = self.cfg.iterations if n_iterations is None else self.iteration + int(n_iterations)
        left = target - self.iteration
        if left <= 0:
            return self.iteration
        t0 = time.perf_counter()

        def cb(it, algo, hist):
            hist.setdefault("env_steps", []).append(float(self.generator.env_steps))
            last = {k: v[-1] for k, v in hist.items() if v}
            if progress is not None:
                progress(it, last)
            if checkpoint_path and checkpoint_every and it % checkpoint_every == 0 and it < target:
                self.seconds += time.perf_counter() - cb.t
                cb.t = time.perf_counter()
                self.save_checkpoint(checkpoint_path)
            return bool(should_stop and should_stop())
        cb.t = t0
        self.trainer.train(left, callback=cb)
        self.seconds += time.perf_counter() - cb.t
        if checkpoint_path:
            self.save_checkpoint(checkpoint_path)
        return self.iteration

    # -------------------------------------------------------------- checkpoints
    def save_checkpoint(self, path) -> None:
        """Everything needed to continue (safetensors; written atomically)."""
        from safetensors.torch import save_file

        from mce_irl_ros.learning.sb3.generator import optimizer_tensors

        tensors = {f"net.{k}": v.detach().cpu().contiguous().clone()
                   for k, v in self.net.state_dict().items()}
        t_opt, m_opt = optimizer_tensors(self.trainer.optimizer, "disc_opt.")
        tensors.update(t_opt)
        g_t, g_m = self.generator.state_tensors("gen.")
        tensors.update(g_t)
        tensors["trainer_rng"] = self.trainer.torch_gen.get_state().clone()
        extra_t, extra_state = self.spec.trainer.save_extra(self)
        tensors.update(extra_t)
        state = {"algorithm": self.algorithm, "config": self.cfg.to_json(), "iteration": self.iteration,
                 "history": self.history, "disc_opt": m_opt, "generator": g_m,
                 "net_config": self.net.config(), "demos": self.fingerprint,
                 "n_demonstrations": self.demos.n_episodes, "seconds": self.seconds, "env": self.env_name,
                 "saved_at": time.time(), **extra_state}
        with atomic_path(path) as tmp:
            save_file(tensors, str(tmp), metadata={"format": CHECKPOINT_FORMAT,
                                                   "state": json.dumps(state)})

    @staticmethod
    def read_checkpoint_state(path) -> dict:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            md = fh.metadata() or {}
        if md.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not an adversarial checkpoint (format {md.get('format')!r})")
        return json.loads(md["state"])

    @staticmethod
    def reward_net_from_checkpoint(path):
        """The trained reward net of a :meth:`save_checkpoint` file alone (no environment, no
        generator: e.g. to score the reward again), in eval mode."""
        from safetensors.torch import load_file

        from mce_irl_ros.core.reward_nets import build_module

        state = AdversarialRun.read_checkpoint_state(path)
        net = build_module(state["net_config"])
        net.load_state_dict({k[4:]: v for k, v in load_file(str(path)).items() if k.startswith("net.")})
        return net.eval()

    def load_checkpoint(self, path, *, require_same_demonstrations: bool = True) -> dict:
        """Restore a :meth:`save_checkpoint` file into this run (same algorithm and config)."""
        from safetensors.torch import load_file

        from mce_irl_ros.learning.sb3.generator import load_optimizer_tensors

        state = self.read_checkpoint_state(path)
        if state["algorithm"] != self.algorithm:
            raise ValueError(f"{path}: checkpoint of {state['algorithm']!r}, this run is {self.algorithm!r}")
        if json.dumps(state["net_config"], sort_keys=True) != json.dumps(self.net.config(), sort_keys=True):
            raise ValueError(f"{path}: checkpointed reward net {state['net_config']} differs from {self.net.config()}")
        if require_same_demonstrations and state["demos"] != self.fingerprint:
            raise ValueError(f"{path}: the checkpoint was trained on other demonstrations "
                             f"({state['n_demonstrations']} episodes, fingerprint {state['demos']}; now "
                             f"{self.demos.n_episodes}, {self.fingerprint})")
        tensors = load_file(str(path))
        self.net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
        load_optimizer_tensors(self.trainer.optimizer, tensors, state["disc_opt"], "disc_opt.")
        self.generator.load_state_tensors(tensors, state["generator"], "gen.")
        self.trainer.torch_gen.set_state(tensors["trainer_rng"].clone())
        self.spec.trainer.load_extra(self, tensors)
        self.trainer.iteration = int(state["iteration"])
        self.trainer.history.clear()
        self.trainer.history.update({k: [float(x) for x in v] for k, v in state["history"].items()})
        self.seconds = float(state.get("seconds", 0.0))
        return state

    # -------------------------------------------------------------- outputs
    def reward_test_fn(self):
        """``reward_test(obs) -> (B,)`` (AIRL's ``g``; GCL / GAN-GCL's ``r_theta``), numpy in / out."""
        return reward_test_fn(self.net)


def reward_test_fn(net):
    """``obs (B, ...) -> net.reward_test (B,)``, numpy in / out, no gradients
    (:func:`~mce_irl_ros.core.reward_nets.numpy_reward_test`: the numpy snapshot of an MLP's
    weights where the net has one, the torch net otherwise)."""
    from mce_irl_ros.core.reward_nets import numpy_reward_test

    return numpy_reward_test(net)

