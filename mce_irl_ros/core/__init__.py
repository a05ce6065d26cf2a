"""ROS-free core of mce_irl_ros: tabular MDPs, soft value iteration, occupancy
measures, MCE / ME IRL and reward metrics.  Imports numpy, scipy and (lazily)
torch only — never rclpy.
"""
from .mdp import MDPValidationError, TabularMDP
from .soft_vi import SoftVIResult, soft_value_iteration
from .occupancy import Occupancy, occupancy_measures
from .demonstrations import expert_visitation, feature_expectations
from .mce_irl import IRLResult, mce_irl

__all__ = [
    "TabularMDP", "MDPValidationError", "soft_value_iteration", "SoftVIResult",
    "occupancy_measures", "Occupancy", "expert_visitation", "feature_expectations",
    "mce_irl", "IRLResult",
]
