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
    assert not is_gym_task("point_mass_risky")   # the name the point mass's bags carry
    assert is_gym_task("seals/Hopper-v1")


def test_gym_task_env_is_the_env_as_the_simulator_steps_it():
    """GymTaskEnv (the learner's generator env) equals gymnasium.make of the seals env step for
    step over a whole episode (a unit action box: the actions pass unchanged), truncates at the
    fixed length and never terminates."""
    from mce_irl_ros.learning.adversarial_pipeline import gym_task_env_factory
    from mce_irl_ros.tasks.gym_task import GymTaskEnv

    ours, ref = gym_task_env_factory("seals/Swimmer-v1")(), gym.make("seals/Swimmer-v1")
    assert isinstance(ours, GymTaskEnv) and ours.episode_length == 1000
    assert ours.action_space.shape == (2,) and float(ours.action_space.low[0]) == -1.0
    o1, _ = ours.reset(seed=4)
    o2, _ = ref.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(1)
    for t in range(1000):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        o1, r1, term1, trunc1, _ = ours.step(a)
        o2, r2, term2, trunc2, _ = ref.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and not term1 and trunc1 == (t == 999) and trunc2 == trunc1


def test_gym_task_env_absorbs_an_early_termination():
    from mce_irl_ros.tasks.gym_task import GymTaskEnv

    env = GymTaskEnv("Hopper-v5", episode_length=300)   # falls under random actions
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    flags = [env.step(rng.uniform(-1, 1, 3))[2:4] for _ in range(300)]
    assert not any(term for term, _ in flags) and [tr for _, tr in flags].index(True) == 299
    assert env.task.absorbed_steps > 0                   # it did terminate early, and was held
