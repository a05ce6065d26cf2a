"""tasks.gym_task.GymTask: a gymnasium env behind the simulator's task interface."""
import gymnasium as gym
import numpy as np
import pytest

from mce_irl_ros.tasks.gym_task import GymTask, GymTaskError, is_gym_task

pytest.importorskip("seals")


def test_seals_task_matches_the_env_step_for_step():
    task = GymTask("seals/Swimmer-v1")
    assert (task.obs_dim, task.action_dim, task.episode_length, task.n_actions) == (10, 2, 1000, 0)
    env = gym.make("seals/Swimmer-v1")
    o_env, _ = env.reset(seed=7)
    o_task = task.reset(7)
    np.testing.assert_array_equal(o_task, o_env)
    rng = np.random.default_rng(0)
    for _ in range(25):
        a = rng.uniform(-1, 1, 2)
        o_env, r_env, *_ = env.step(a.astype(np.float32))
        o_task, r_task, info = task.step(a)
        np.testing.assert_array_equal(o_task, o_env)
        assert r_task == r_env and not info["absorbing"]
    assert task.t == 25 and not task.done


def test_joint_state_names_the_mujoco_joints():
    task = GymTask("seals/Hopper-v1")
    task.reset(0)
    js = task.joint_state()
    assert js.name == ("rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint")
    d = task.env.unwrapped.data
    np.testing.assert_array_equal(js.position, d.qpos)   # Hopper: six one-dof joints, qpos in order
    np.testing.assert_array_equal(js.velocity, d.qvel)


def test_fixed_length_and_explicit_horizon():
    task = GymTask("seals/Swimmer-v1", episode_length=3)
    task.reset(0)
    for _ in range(3):
        task.step(np.zeros(2))
    assert task.done
    with pytest.raises(RuntimeError, match="episode is over after 3 steps"):
        task.step(np.zeros(2))
    task.reset(1)
    assert task.t == 0 and not task.done


def test_actions_are_normalised_to_the_box():
    task = GymTask("Pusher-v5")   # Box([-2, 2]^7)
    np.testing.assert_allclose(task.env_action(np.full(7, 1.0)), 2.0)
    np.testing.assert_allclose(task.env_action(np.full(7, -0.5)), -1.0)
    np.testing.assert_allclose(task.env_action(np.full(7, 3.0)), 2.0)   # clipped to [-1, 1] first
    with pytest.raises(ValueError, match="length 2"):
        task.env_action(np.zeros(2))


def test_early_termination_is_absorbed_until_the_horizon():
    task = GymTask("Hopper-v5", episode_length=400)   # not the seals variant: it falls and terminates
    task.reset(0)
    rng = np.random.default_rng(0)
    rewards, absorbing = [], []
    while not task.done:
        o, r, info = task.step(rng.uniform(-1, 1, 3))
        rewards.append(r)
        absorbing.append(info["absorbing"])
    first = absorbing.index(True)   # a random policy falls long before 400 steps
    assert 0 < first < 400 and all(absorbing[first:]) and task.absorbed_steps == 400 - first
    assert all(r == 0.0 for r in rewards[first:])
    assert np.array_equal(task.observation, o)


@pytest.mark.parametrize("env_id, words", [
    ("CartPole-v1", "1-D Box action space"),
    ("Pendulum-v1", "1 action dimensions"),
    ("NoSuch-v0", "gymnasium.make failed"),
])
def test_unusable_envs_are_refused_with_the_reason(env_id, words):
    with pytest.raises(GymTaskError, match=words):
        GymTask(env_id)


def test_is_gym_task():
    assert not is_gym_task("point_mass") and not is_gym_task("")
    assert is_gym_task("seals/Hopper-v1")
