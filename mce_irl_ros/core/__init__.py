"""ROS-free core of mce_irl_ros: tabular MDPs, soft value iteration, occupancy
measures, MCE / ME IRL, reward shaping checks and reward metrics.  Imports
numpy, scipy and (lazily: for non-linear rewards, for the compiled kernels) torch and numba
only — never rclpy.
"""
from mce_irl_ros.core.demonstrations import expert_visitation, feature_expectations
from mce_irl_ros.core.mce_irl import IRLResult, mce_irl
from mce_irl_ros.core.mdp import MDPValidationError, TabularMDP
from mce_irl_ros.core.me_irl import me_irl, me_partition
from mce_irl_ros.core.metrics import (
    epic_distance,
    normalised_return,
    optimal_policy_return,
    policy_return,
)
from mce_irl_ros.core.occupancy import Occupancy, occupancy_measures
from mce_irl_ros.core.shaping import is_decomposable, linked_components, potential_shaping
from mce_irl_ros.core.soft_vi import SoftVIResult, soft_value_iteration
from mce_irl_ros.core.trajectories import Trajectories, empirical_occupancy, sample_trajectories

__all__ = [
    "TabularMDP", "MDPValidationError", "soft_value_iteration", "SoftVIResult",
    "occupancy_measures", "Occupancy", "expert_visitation", "feature_expectations",
    "mce_irl", "me_irl", "me_partition", "IRLResult",
    "is_decomposable", "linked_components", "potential_shaping",
    "epic_distance", "normalised_return", "optimal_policy_return", "policy_return",
    "Trajectories", "sample_trajectories", "empirical_occupancy",
]

# Dynamics-free (torch) algorithms load lazily so that importing the tabular core
# never imports torch.
_LAZY = {
    "AIRL": "adversarial", "GCL": "adversarial", "GANGCL": "adversarial",
    "AdversarialResult": "adversarial",
    "ShapedRewardNet": "reward_nets", "BasicRewardNet": "reward_nets",
    "TabularSoftGenerator": "generators", "Rollouts": "generators", "Transitions": "generators",
}
__all__ += list(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

