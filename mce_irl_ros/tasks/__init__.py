"""Tasks (no rclpy): the task registry (:mod:`mce_irl_ros.tasks.registry`), the MuJoCo
point-mass RiskyPath task, its position grid and a simulated estimate of T(s' | s, a), and
gymnasium envs behind the simulator's task interface.

The names below are imported on first use (PEP 562), so ``import mce_irl_ros.tasks.registry``
loads neither MuJoCo nor scipy; importing this package does not touch gymnasium's registry
(call ``register_envs()``).
"""
from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module that defines it
_EXPORTS = {
    "GridDiscretiser": "grid", "TransitionEstimate": "grid", "default_discretiser": "grid",
    "estimate_transitions": "grid", "task_spec": "grid", "true_reward_on_grid": "grid",
    # the built-in task (its constants: mce_irl_ros.tasks.point_mass / the registry)
    "DEFAULT_MODEL_PATH": "point_mass", "Box2D": "point_mass", "PointMassRiskyTask": "point_mass",
    "default_task": "point_mass",
    "JointStateData": "definition", "ModelFileError": "definition", "TaskDefinition": "definition",
    "TaskError": "definition",
}

__all__ = [*_EXPORTS, "register_envs"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


def register_envs():
    """Register the gymnasium ids (idempotent); see :mod:`mce_irl_ros.tasks.gym_env`."""
    from mce_irl_ros.tasks.gym_env import register_envs as _register

    return _register()
