"""gymnasium wrapper: lazy registration, fixed-length episodes, both action variants."""
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from mce_irl_ros.tasks.gym_env import ENV_IDS, PointMassRiskyEnv, register_envs


def test_import_does_not_register():
    code = ("import gymnasium as gym, mce_irl_ros.tasks, mce_irl_ros.tasks.gym_env as g;"
            "assert not [k for k in gym.registry if k.startswith('mce_irl_ros')];"
            "g.register_envs(); assert all(i in gym.registry for i in g.ENV_IDS.values())")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_register_is_idempotent_and_make_works():
    assert register_envs() == ENV_IDS
    register_envs()
    env = gym.make(ENV_IDS["discrete"])
    assert isinstance(env.unwrapped, PointMassRiskyEnv) and not env.unwrapped.continuous
    env = gym.make(ENV_IDS["continuous"])
    assert env.unwrapped.continuous


@pytest.mark.parametrize("continuous", [False, True])
def test_env_checker_passes(continuous):
    check_env(PointMassRiskyEnv(continuous=continuous), skip_render_check=True)


@pytest.mark.parametrize("continuous", [False, True])
def test_fixed_length_episodes(continuous):
    env = PointMassRiskyEnv(continuous=continuous)
    assert env.action_space == (gym.spaces.Box(-1, 1, (2,), np.float32) if continuous
                                else gym.spaces.Discrete(9))
    for ep in range(3):
        obs, info = env.reset(seed=ep)
        assert env.observation_space.contains(obs)
        for t in range(env.episode_length):
            obs, r, terminated, truncated, info = env.step(env.action_space.sample())
            assert not terminated                       # falling into the pit does not end it
            assert truncated == (t == env.episode_length - 1)
            assert env.observation_space.contains(obs)


def test_seeding_reproduces_noise():
    a, b = PointMassRiskyEnv(), PointMassRiskyEnv()
    a.action_space.seed(0)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    for _ in range(30):
        act = 1  # east along the ledge: pushes happen
        ra = a.step(act)
        rb = b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[4]["pushed"] == rb[4]["pushed"]


def test_task_and_kwargs_are_exclusive():
    from mce_irl_ros.tasks import default_task
    with pytest.raises(ValueError):
        PointMassRiskyEnv(task=default_task(), push_prob=0.1)
    env = PointMassRiskyEnv(push_prob=0.0)
    assert env.task.push_prob == 0.0
