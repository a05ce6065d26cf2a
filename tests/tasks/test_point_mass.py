"""The point-mass MJCF and PointMassRiskyTask: loading, physics, noise, pit, API."""
import os

import mujoco
import numpy as np
import pytest

from mce_irl_ros.tasks import DEFAULT_MODEL_PATH, ModelFileError, PointMassRiskyTask, default_task
from mce_irl_ros.tasks.point_mass import ACTION_DIRECTIONS, ACTION_NAMES

CELL = 1.0 / 6.0
OPEN = np.array([-0.6, 0.5])          # open floor, far from walls / regions
LEDGE = np.array([0.0, -0.11])        # inside the noisy region, below the divider


def test_packaged_mjcf_loads():
    assert os.path.isfile(DEFAULT_MODEL_PATH)
    m = mujoco.MjModel.from_xml_path(DEFAULT_MODEL_PATH)
    assert (m.nq, m.nv, m.nu) == (2, 2, 2)
    assert m.opt.timestep == pytest.approx(0.005)
    for site in ("start", "goal", "pit", "noisy"):
        sid = m.site(site).id
        assert m.site_type[sid] == mujoco.mjtGeom.mjGEOM_BOX
    # regions are visual only: every geom except the mass and walls is non-colliding,
    # and the contacts that exist are the explicit mass-wall pairs
    for g in range(m.ngeom):
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
    assert m.npair == 5


def test_task_reads_layout_from_mjcf(task):
    assert set(task.regions) == {"start", "goal", "pit", "noisy"}
    np.testing.assert_allclose(task.regions["pit"].low, [-1 / 3, -1.0])
    np.testing.assert_allclose(task.regions["pit"].high, [1 / 3, -1 / 6])
    np.testing.assert_allclose(task.regions["noisy"].low, [-1 / 3, -1 / 6])
    np.testing.assert_allclose(task.regions["noisy"].high, [1 / 3, 0.0])
    assert "wall_divider" in task.walls and len(task.walls) == 5
    assert task.control_dt == pytest.approx(0.1)
    assert task.episode_length == 50
    assert task.max_speed == pytest.approx(CELL / 0.1)
    assert task.n_actions == 9 and task.action_names == ACTION_NAMES


def test_missing_model_file_is_a_clear_error(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        PointMassRiskyTask(str(tmp_path / "nope.xml"))


def test_non_mjcf_file_is_a_clear_error(tmp_path):
    p = tmp_path / "junk.xml"
    p.write_text("<robot name='urdf'/>\n")
    with pytest.raises(ModelFileError, match="not an MJCF"):
        PointMassRiskyTask(str(p))
    p.write_text("<mujoco><worldbody><bogus/></worldbody></mujoco>")
    with pytest.raises(ModelFileError, match="not a valid MJCF"):
        PointMassRiskyTask(str(p))


def test_mjcf_without_required_site_is_rejected(tmp_path):
    src = open(DEFAULT_MODEL_PATH).read()
    start = src.index('<site name="pit"')
    end = src.index("/>", start) + 2
    p = tmp_path / "no_pit.xml"
    p.write_text(src[:start] + src[end:])
    with pytest.raises(ModelFileError, match="'pit'"):
        PointMassRiskyTask(str(p))


@pytest.mark.parametrize("a", range(9))
def test_physics_moves_mass_in_commanded_direction(task, a):
    """One control step moves the mass one cell per axis along the command (velocity servo)."""
    task.reset(seed=0)
    task.set_state(OPEN, task.discrete_velocities[a])  # as a previous identical command leaves it
    obs, _, info = task.step(a)
    disp = obs[:2] - OPEN
    np.testing.assert_allclose(disp, ACTION_DIRECTIONS[a] * CELL, atol=2e-3)
    np.testing.assert_allclose(obs[2:], task.discrete_velocities[a], atol=1e-2)
    assert info["pushed"] == 0 and not info["in_pit"]


def test_velocity_servo_lag_is_small(task):
    """From rest (or a reversal) the position lags the command by < 5 % of a cell."""
    task.reset(seed=0)
    task.set_state(OPEN, -task.discrete_velocities[1])  # moving W, command E
    obs, _, _ = task.step(1)
    assert abs(obs[0] - OPEN[0] - CELL) < 0.05 * CELL
    assert obs[2] == pytest.approx(task.max_speed, rel=1e-2)


def test_continuous_actions_are_clipped_velocity_commands(task):
    np.testing.assert_allclose(task.command_velocity(np.array([0.5, -2.0])), [0.5 * task.max_speed, -task.max_speed])
    task.reset(seed=0)
    task.set_state(OPEN, (0.0, 0.0))
    obs, _, _ = task.step(np.array([0.5, 0.0]))
    assert obs[0] - OPEN[0] == pytest.approx(0.5 * CELL, abs=3e-3)
    with pytest.raises(ValueError):
        task.command_velocity(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError):
        task.command_velocity(9)


def test_no_noise_outside_noisy_region(task):
    """Outside the ledge, the same state and action give the same result whatever the seed."""
    results = []
    for seed in range(20):
        for pos in (OPEN, np.array([-0.5, -0.08]), np.array([0.5, -0.6]), np.array([0.0, 0.8])):
            task.reset(seed=seed)
            task.set_state(pos, (0.0, 0.0))
            obs, _, info = task.step(1)
            assert info["pushed"] == 0 and not info["in_noisy"]
            results.append(obs)
    results = np.array(results).reshape(20, 4, 4)
    assert np.ptp(results, axis=0).max() < 1e-12


def test_noise_inside_noisy_region(task):
    """On the ledge: pushes with prob push_prob, half of them (downwards) drop the mass in the pit."""
    n, pushed, fell, ups, up_ok = 300, 0, 0, 0, 0
    for seed in range(n):
        task.reset(seed=seed)
        task.set_state(LEDGE, (0.0, 0.0))
        obs, _, info = task.step(0)  # "stay": only the noise moves the mass
        assert info["in_noisy"]
        pushed += info["pushed"] != 0
        fell += info["fell"]
        if info["pushed"] > 0:
            ups += 1
            # pressed against the divider, never through it, stays on the ledge
            up_ok += (-1 / 6 < obs[1] < 0.0) and not info["in_pit"]
        if info["pushed"] < 0:
            assert info["in_pit"]
        if info["pushed"] == 0:
            np.testing.assert_allclose(obs[:2], LEDGE, atol=1e-6)
    assert abs(pushed / n - task.push_prob) < 0.1
    assert abs(fell / n - task.push_prob / 2) < 0.08
    assert ups > 0 and up_ok == ups


def test_pit_traps_until_episode_end(task):
    task.reset(seed=0)
    task.set_state((0.0, -0.12), (0.0, 0.0))
    obs, r, info = task.step(7)  # S: straight into the pit
    assert info["fell"] and info["in_pit"] and task.in_pit
    frozen = obs[:2].copy()
    assert task.regions["pit"].contains(frozen)
    np.testing.assert_array_equal(obs[2:], 0.0)
    rewards = []
    while not task.done:
        obs, r, info = task.step(int(task.rng.integers(9)))
        rewards.append(r)
        np.testing.assert_array_equal(obs[:2], frozen)
        np.testing.assert_array_equal(obs[2:], 0.0)
        assert info["in_pit"] and not info["fell"]
    assert task.t == task.episode_length
    assert set(rewards) == {task.pit_reward}
    with pytest.raises(RuntimeError, match="episode is over"):
        task.step(0)
    task.reset(seed=1)
    assert not task.in_pit and task.t == 0


def test_fixed_length_episode_and_reward_convention(task):
    """Reward is r(s_t) of the state the action is taken in; exactly H steps."""
    obs = task.reset(seed=5)
    assert task.regions["start"].contains(obs[:2])
    total, n = 0.0, 0
    while not task.done:
        pos = task.position
        _, r, _ = task.step(1)
        assert r == pytest.approx(float(task.reward_at(pos)))
        total += r
        n += 1
    assert n == task.episode_length


def test_reward_regions(task):
    r = task.reward_at(np.array([[0.75, -0.1], [0.0, -0.5], [-0.75, -0.08], [0.0, 0.8]]))
    np.testing.assert_allclose(r, [task.goal_reward, task.pit_reward, task.step_reward, task.step_reward])
    assert task.goal_reward > 0 > task.step_reward > task.pit_reward


def test_reset_seed_is_reproducible():
    a, b = default_task(), default_task()
    oa, ob = a.reset(seed=42), b.reset(seed=42)
    np.testing.assert_array_equal(oa, ob)
    for _ in range(20):
        act = 1
        oa, ra, _ = a.step(act)
        ob, rb, _ = b.step(act)
    np.testing.assert_array_equal(oa, ob)


def test_joint_state(task):
    task.reset(seed=0)
    task.step(2)
    js = task.joint_state()
    assert js.name == ("x", "y")
    np.testing.assert_allclose(js.position, task.observation[:2])
    np.testing.assert_allclose(js.velocity, task.observation[2:])
    assert js.effort.shape == (2,) and np.all(np.isfinite(js.effort))


def test_simulate_batch_matches_step(task):
    """The batched mujoco.rollout path (used to estimate T) reproduces task.step exactly."""
    rng = np.random.default_rng(0)
    pos = np.concatenate([rng.uniform([-0.9, -0.9], [-0.4, 0.9], (20, 2)),
                          np.tile(LEDGE, (20, 1)) + rng.uniform(-0.05, 0.05, (20, 2)) * [1, 0]])
    vel = task.discrete_velocities[rng.integers(0, 9, len(pos))]
    acts = rng.integers(0, 9, len(pos))
    final, fell, pushed = task.simulate_batch(pos, vel, task.discrete_velocities[acts], np.random.default_rng(7))
    # replay with the same random stream, one sample at a time
    g = np.random.default_rng(7)
    u = g.random((len(pos), 2))
    for i in range(len(pos)):
        class _Replay:
            def random(self, shape, _u=u[i]):
                return _u.reshape(shape)
        task.reset(seed=0)
        task.set_state(pos[i], vel[i])
        task.rng = _Replay()
        obs, _, info = task.step(int(acts[i]))
        assert info["pushed"] == pushed[i]
        assert info["fell"] == fell[i]
        np.testing.assert_allclose(obs[:2], final[i], atol=1e-9)
    assert fell.any() and (pushed != 0).any()
