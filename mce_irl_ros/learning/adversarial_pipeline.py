"""From recorded continuous transitions to a neural reward by AIRL / GCL / GAN-GCL (no rclpy).

The learner node's ``algorithm:=airl|gcl|gan_gcl`` path; the tabular path (MCE / ME IRL)
is :mod:`mce_irl_ros.learning.pipeline`.  This module only gathers the public names of the
modules that implement it, one concern each:

* :mod:`~mce_irl_ros.learning.adversarial.config` -- :class:`AdversarialConfig`, the
  learner's per-task defaults, the ``seeds`` / ``snapshot_at`` checks and file names;
* :mod:`~mce_irl_ros.learning.adversarial.data` -- demonstrations from transitions, the
  generator's environments;
* :mod:`~mce_irl_ros.learning.adversarial.algorithms` -- what AIRL, GCL and GAN-GCL build and
  checkpoint (the registry's trainers, :mod:`~mce_irl_ros.learning.registry`);
* :mod:`~mce_irl_ros.learning.adversarial.run` -- :class:`AdversarialRun`: train, checkpoints;
* :mod:`~mce_irl_ros.learning.adversarial.learn` -- :func:`learn_adversarial`, one learn with
  snapshots and their mean; :mod:`~mce_irl_ros.learning.adversarial.ensembles` -- the mean of K seeds;
* :mod:`~mce_irl_ros.learning.adversarial.net_reward` -- the net as the published model (grid or
  :class:`NetRewardModel`); :mod:`~mce_irl_ros.learning.adversarial.serving` -- serving a saved net;
  :mod:`~mce_irl_ros.learning.adversarial.plots` -- the loss curves.

The true reward is never used for learning; :func:`grid_correlation` (evaluation only)
compares a learned grid reward with it.
"""
from __future__ import annotations

from mce_irl_ros.learning.adversarial.config import (
    ADVERSARIAL_DEFAULTS,
    AdversarialConfig,
    check_seeds,
    check_snapshot_at,
    learner_defaults,
    reward_columns,
    seed_path,
    set_torch_threads,
    snapshot_path,
)
from mce_irl_ros.learning.adversarial.data import (
    demonstrations_fingerprint,
    gym_task_env_factory,
    point_mass_env_factory,
    rollouts_from_transitions,
)
from mce_irl_ros.learning.adversarial.ensembles import learn_adversarial_seeds
from mce_irl_ros.learning.adversarial.learn import AdversarialLearnResult, learn_adversarial
from mce_irl_ros.learning.adversarial.net_reward import (
    NetRewardModel,
    grid_correlation,
    grid_reward,
    learned_model,
    reward_model_from_net,
)
from mce_irl_ros.learning.adversarial.plots import plot_history
from mce_irl_ros.learning.adversarial.run import CHECKPOINT_FORMAT, AdversarialRun, reward_test_fn
from mce_irl_ros.learning.adversarial.serving import ServedNet, load_served_net

__all__ = [
    "ADVERSARIAL_DEFAULTS", "AdversarialConfig", "AdversarialLearnResult",
    "AdversarialRun", "CHECKPOINT_FORMAT", "NetRewardModel", "ServedNet", "check_seeds",
    "check_snapshot_at", "demonstrations_fingerprint", "grid_correlation", "grid_reward",
    "gym_task_env_factory", "learn_adversarial", "learn_adversarial_seeds", "learned_model",
    "learner_defaults", "load_served_net", "plot_history", "point_mass_env_factory",
    "reward_columns", "reward_model_from_net", "reward_test_fn", "rollouts_from_transitions",
    "seed_path", "set_torch_threads", "snapshot_path",
]
