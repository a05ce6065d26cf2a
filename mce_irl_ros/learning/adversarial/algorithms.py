"""The adversarial algorithms' trainers: what differs between AIRL, GCL and GAN-GCL in a run.

Each is a registry trainer (:mod:`mce_irl_ros.learning.registry`) used by
:class:`~mce_irl_ros.learning.adversarial.run.AdversarialRun`:

* ``build(run, g, obs_dim, common)`` makes ``run.net`` (AIRL: a
  :class:`~mce_irl_ros.core.reward_nets.ShapedRewardNet` ``f = g + gamma h' - h``; GCL /
  GAN-GCL: ``r_theta(s)`` = ``g``) and ``run.trainer`` (:mod:`mce_irl_ros.core.adversarial`);
  ``g`` is the state function already built for the run, ``common`` the trainer arguments every
  algorithm takes;
* ``save_extra(run) -> (tensors, state)``: what its checkpoint holds beyond the shared part;
* ``load_extra(run, tensors)``: restores that part.
"""
from __future__ import annotations

__all__ = ["AIRLTrainer", "GCLTrainer", "GANGCLTrainer", "AIRL_SPEC", "GCL_SPEC", "GAN_GCL_SPEC"]


def _per_episode(batch_size, length: int):
    """A per-class minibatch of transitions as whole episodes (None = all)."""
    return None if batch_size is None else max(1, batch_size // length)


class AIRLTrainer:
    """AIRL (Fu et al. 2018), with an optional replay buffer of past generator episodes."""

    def build(self, run, g, obs_dim: int, common: dict) -> None:
        from mce_irl_ros.core.adversarial import AIRL
        from mce_irl_ros.core.reward_nets import MLPStateFn, ShapedRewardNet

        cfg = run.cfg
        h = MLPStateFn(obs_dim, cfg.hidden, input_norm=bool(cfg.reward_input_norm))
        run.net = ShapedRewardNet(g, h, cfg.discount)
        run.trainer = AIRL(run.demos, run.generator, run.net, disc_steps=cfg.disc_steps,
                           batch_size=cfg.disc_batch_size, generator_reward=cfg.generator_reward,
                           replay_episodes=cfg.replay_episodes,
                           replay_fraction=cfg.replay_fraction,
                           potential_penalty=cfg.potential_penalty, **common)

    def save_extra(self, run) -> tuple[dict, dict]:
        return run.trainer.replay_tensors("airl_replay."), {}

    def load_extra(self, run, tensors: dict) -> None:
        run.trainer.load_replay_tensors(tensors, "airl_replay.")


class GCLTrainer:
    """Guided cost learning (Finn et al. 2016); the demonstrations' sampling density is a
    behaviour-cloned Gaussian policy, saved in the checkpoint."""

    def build(self, run, g, obs_dim: int, common: dict) -> None:
        from mce_irl_ros.core.adversarial import GCL
        from mce_irl_ros.core.reward_nets import BasicRewardNet
        from mce_irl_ros.learning.sb3.generator import GaussianBCPolicy

        cfg, gen = run.cfg, run.generator
        run.net = BasicRewardNet(g)
        run.bc = GaussianBCPolicy(obs_dim, gen.act_low, gen.act_high).fit(run.demos, seed=cfg.seed)
        run.trainer = GCL(run.demos, gen, run.net, demo_policy=run.bc, reward_steps=cfg.disc_steps,
                          demo_batch_size=_per_episode(cfg.disc_batch_size, run.demos.length),
                          **common)

    def save_extra(self, run) -> tuple[dict, dict]:
        return {f"bc.{k}": v.detach().clone() for k, v in run.bc.state_dict().items()}, {}

    def load_extra(self, run, tensors: dict) -> None:
        run.bc.load_state_dict({k[3:]: v for k, v in tensors.items() if k.startswith("bc.")})
        run.trainer._demo_log_ptilde = run.bc.log_prob(run.demos).sum(dim=1)


class GANGCLTrainer:
    """GAN-GCL (Finn, Christiano et al. 2016): a discriminator with a learned log Z."""

    def build(self, run, g, obs_dim: int, common: dict) -> None:
        from mce_irl_ros.core.adversarial import GANGCL
        from mce_irl_ros.core.reward_nets import BasicRewardNet

        cfg = run.cfg
        run.net = BasicRewardNet(g)
        run.trainer = GANGCL(run.demos, run.generator, run.net, disc_steps=cfg.disc_steps,
                             batch_size=_per_episode(cfg.disc_batch_size, run.demos.length),
                             **common)

    def save_extra(self, run) -> tuple[dict, dict]:
        return ({"log_z": run.trainer.log_z.detach().clone().reshape(1)},
                {"init_log_z_done": True})

    def load_extra(self, run, tensors: dict) -> None:
        import torch

        with torch.no_grad():
            run.trainer.log_z.fill_(float(tensors["log_z"][0]))
        run.trainer._init_log_z = float(tensors["log_z"][0])   # do not re-initialise on resume


AIRL_SPEC = AIRLTrainer()
GCL_SPEC = GCLTrainer()
GAN_GCL_SPEC = GANGCLTrainer()
