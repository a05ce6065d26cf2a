"""MuJoCo tasks (no rclpy): the point-mass RiskyPath task, its position grid and a
simulated estimate of T(s' | s, a).

The gymnasium wrapper lives in :mod:`mce_irl_ros.tasks.gym_env`; importing this
package does not touch gymnasium's registry (call ``register_envs()``).
"""
from mce_irl_ros.tasks.grid import (
    GridDiscretiser,
    TransitionEstimate,
    default_discretiser,
    estimate_transitions,
    task_spec,
    true_reward_on_grid,
)
from mce_irl_ros.tasks.point_mass import (
    ACTION_DIRECTIONS,
    ACTION_NAMES,
    DEFAULT_MODEL_PATH,
    Box2D,
    JointStateData,
    ModelFileError,
    PointMassRiskyTask,
    default_task,
)

__all__ = [
    "PointMassRiskyTask", "default_task", "ModelFileError", "Box2D", "JointStateData",
    "ACTION_NAMES", "ACTION_DIRECTIONS", "DEFAULT_MODEL_PATH",
    "GridDiscretiser", "default_discretiser", "estimate_transitions", "true_reward_on_grid",
    "task_spec", "TransitionEstimate", "register_envs",
]


def register_envs():
    """Register the gymnasium ids (idempotent); see :mod:`mce_irl_ros.tasks.gym_env`."""
    from mce_irl_ros.tasks.gym_env import register_envs as _register

    return _register()
