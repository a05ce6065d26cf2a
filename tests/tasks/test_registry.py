"""The task registry: one place that knows a task's dimensions, names, grid and builders."""
import subprocess
import sys

import numpy as np
import pytest

from mce_irl_ros.tasks import registry
from mce_irl_ros.tasks.definition import ModelFileError, TaskDefinition, TaskError


def test_point_mass_definition_matches_the_built_task():
    d = registry.get("point_mass")
    assert registry.get("") is d and registry.get("point_mass_risky") is d
    assert registry.default() is d and "point_mass" in registry.names()
    assert not d.is_gym and d.has_grid and d.uses_model_file
    task = registry.make_task("point_mass", "", 0)
    assert task.episode_length == d.episode_length and task.name == d.bag_name
    assert task.observation.shape == (d.obs_dim,) == (task.obs_dim,)
    assert (task.n_actions, task.action_dim) == (d.n_actions, d.action_dim)
    assert tuple(task.action_names) == d.action_names
    assert tuple(task.joint_state().name) == d.joint_names
    disc = d.make_discretiser()
    assert disc.bins == d.grid.bins and disc.low.tolist() == list(d.grid.low)
    assert d.make_discretiser(bins=(4, 3)).n_states == 12
    assert registry.make_task("point_mass", "", 7).episode_length == 7


def test_discretise_actions_is_the_nearest_discrete_action():
    d = registry.get("point_mass")
    task = registry.make_task("point_mass", "", 0)
    dirs = task.discrete_velocities / task.max_speed
    assert np.array_equal(d.discretise_actions(dirs), np.arange(d.n_actions))
    assert d.discretise_actions(np.array([[0.9, -0.2], [5.0, 5.0], [-0.6, 0.6]])).tolist() == \
        [d.discretise_actions(dirs[[1]])[0], d.discretise_actions(dirs[[2]])[0],
         d.discretise_actions(dirs[[4]])[0]]


def test_gym_ids_come_from_the_name_factory():
    d = registry.get("Pendulum-v1")
    assert d.is_gym and not d.has_grid and d.obs_dim is None and d.name == "Pendulum-v1"
    assert registry.is_gym_task("seals/Hopper-v1") and not registry.is_gym_task("point_mass_risky")
    task = registry.make_task("seals/Swimmer-v1", "", 0)
    assert (task.obs_dim, task.action_dim, task.n_actions, task.action_names) == (10, 2, 0, ())
    with pytest.raises(TaskError, match="1 action dimensions") as e:
        registry.make_task("Pendulum-v1", "", 0)
    assert e.value.param == "task"
    with pytest.raises(TaskError) as e:
        registry.make_task("Pendulum-v1", "some.xml", 0)
    assert e.value.param == "model_path" and "brings its own model" in str(e.value)
    with pytest.raises(TaskError) as e:
        registry.make_task("NoSuchEnv-v9", "", 0)
    assert e.value.param == "task" and "NoSuchEnv-v9" in str(e.value)
    with pytest.raises(TaskError, match="no position grid"):
        d.make_discretiser()


def test_bad_model_file_is_a_task_error(tmp_path):
    bad = tmp_path / "m.xml"
    bad.write_text("not mjcf")
    with pytest.raises(ModelFileError, match="not an MJCF file") as e:
        registry.make_task("point_mass", str(bad), 0)
    assert isinstance(e.value, TaskError) and e.value.param is None


def test_register_refuses_a_taken_name():
    d = TaskDefinition(name="point_mass_risky", build=lambda m, h: None)
    with pytest.raises(ValueError, match="already registered"):
        registry.register(d)


def test_looking_up_a_task_loads_no_physics_or_gym():
    code = ("import sys; from mce_irl_ros.tasks import registry; d = registry.get('point_mass');"
            "from mce_irl_ros.ros import conversions;"
            "print(d.obs_dim, conversions.OBSERVATION_DIM, "
            "[m for m in ('mujoco', 'gymnasium', 'rclpy') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["4", "4", "[]"], out
