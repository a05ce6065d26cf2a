"""mce_irl_ros.learning.pipeline on synthetic transitions generated from the MuJoCo task (no ROS)."""
import time

import numpy as np
import pytest

from mce_irl_ros.core import soft_value_iteration
from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.tasks import default_task, true_reward_on_grid

N_DEMOS = 50


@pytest.fixture(scope="module")
def problem():
    return pl.make_problem(default_task(seed=0), samples_per_pair=32, seed=0)


@pytest.fixture(scope="module")
def expert(problem):
    """The MCE expert (soft-optimal for the true reward) and its transitions on the physics."""
    r = true_reward_on_grid(problem.task, problem.discretiser)
    policy = soft_value_iteration(problem.mdp, r).policy
    arrays = pl.rollout_policy(default_task(seed=1), problem.discretiser, policy, N_DEMOS, seed=1)
    return policy, arrays


def _demos(problem, arrays, **kw):
    return pl.build_demonstrations(arrays["state"], arrays["action"], arrays["next_state"],
                                   arrays["episode_id"], arrays["step"], problem.discretiser,
                                   problem.task.episode_length, **kw)


def test_mce_recovers_a_reward_whose_policy_matches_the_expert(problem, expert):
    policy, arrays = expert
    demos = _demos(problem, arrays)
    assert demos.n == N_DEMOS and demos.n_malformed == 0
    t0 = time.perf_counter()
    res = pl.learn_reward(problem, demos, algorithm="mce")
    learn_s = time.perf_counter() - t0
    ev = pl.evaluate_model(res.model, problem, policy)
    print(f"\nMCE IRL from {N_DEMOS} physics demonstrations: learn {learn_s:.2f}s, "
          f"{res.irl.iterations} iterations ({res.irl.message}); {ev.as_dict()}")
    assert res.irl.converged
    assert ev.normalised_return >= 0.9
    assert ev.epic_expert <= 0.3
    assert 0.0 <= ev.epic_uniform <= 1.0
    m = res.model
    assert m.algorithm == "mce_irl" and m.task == problem.task.name
    assert m.reward.shape == (problem.mdp.n_states,) and m.horizon == problem.task.episode_length
    assert m.grid_bins == problem.discretiser.bins and m.num_actions == 9
    assert m.metadata["n_demonstrations"] == N_DEMOS and m.metadata["converged"]
    assert m.reward_model_id.startswith("mce_irl-")
    # the learned reward can be read at continuous states (the learner's per-transition path)
    r = m.reward_at(arrays["state"][:5])
    assert np.array_equal(r, m.reward[problem.discretiser.index(arrays["state"][:5, :2])])


def test_me_irl_runs_for_comparison(problem, expert):
    policy, arrays = expert
    res = pl.learn_reward(problem, _demos(problem, arrays), algorithm="me")
    ev = pl.evaluate_model(res.model, problem, policy)
    print(f"\nME IRL (naive eq. 56): {res.irl.iterations} iterations, {res.seconds:.2f}s; {ev.as_dict()}")
    assert res.model.algorithm == "me_irl"
    assert np.isfinite(ev.learned_return) and 0.0 <= ev.epic_expert <= 1.0


def test_state_action_features(problem, expert):
    _, arrays = expert
    res = pl.learn_reward(problem, _demos(problem, arrays), features="state_action", max_iter=5)
    m = res.model
    S, A = problem.mdp.n_states, problem.mdp.n_actions
    assert m.reward.shape == (S, A) and not m.state_only
    a = arrays["action"][:4, 0].astype(int)
    s = problem.discretiser.index(arrays["state"][:4, :2])
    assert np.array_equal(m.reward_at(arrays["state"][:4], a), m.reward[s, a])
    with pytest.raises(ValueError, match="action"):
        m.reward_at(arrays["state"][:4])


def test_unknown_algorithm_is_a_clear_error(problem, expert):
    with pytest.raises(ValueError, match=r"unknown IRL algorithm 'airl'.*'mce'.*'me'"):
        pl.check_algorithm("airl")
    assert pl.check_algorithm("MCE") == "mce" and pl.check_algorithm("me_irl") == "me"
    with pytest.raises(ValueError, match="unknown IRL algorithm"):
        pl.learn_reward(problem, _demos(problem, expert[1]), algorithm="gail")


def test_action_indices():
    a = pl.action_indices(np.array([[0.0], [8.0], [9.0], [1.5], [np.nan], [-1.0]]))
    assert a.tolist() == [0, 8, -1, -1, -1, -1]
    assert pl.action_indices(np.array([3, 4])).tolist() == [3, 4]
    # continuous commands -> nearest king move; NaN is malformed
    c = pl.action_indices(np.array([[0.9, 0.1], [0.6, 0.7], [-0.2, -0.8], [0.0, 0.0], [5.0, -5.0],
                                    [np.inf, 0.0]]))
    assert c.tolist() == [1, 2, 7, 0, 8, -1]
    # ragged rows (as read from messages): length 1 = index, 2 = command, else malformed
    assert pl.action_indices([[2.0], [1.0, 0.0], [], [1.0, 2.0, 3.0], "x"]).tolist() == [2, 1, -1, -1, -1]


def test_build_demonstrations_groups_sorts_and_drops(problem, expert):
    _, arrays = expert
    H = problem.task.episode_length
    take = np.isin(arrays["episode_id"], [0, 1, 2, 3, 4])
    cols = {k: arrays[k][take] for k in ("state", "action", "next_state", "episode_id", "step")}
    ref = _demos(problem, cols)
    # shuffle, give episodes arbitrary keys, duplicate a step
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(cols["step"]))
    sh = {k: v[perm] for k, v in cols.items()}
    sh["episode_id"] = sh["episode_id"] * 1000 + 7
    dup = {k: np.concatenate([v, v[:1]]) for k, v in sh.items()}
    d = _demos(problem, dup)
    order = np.argsort(d.episode_ids)
    assert np.array_equal(d.trajectories.states[order], ref.trajectories.states)
    assert np.array_equal(d.trajectories.actions[order], ref.trajectories.actions)
    assert d.trajectories.states.shape == (5, H + 1)
    # final state = cell of the last next_state
    last = cols["next_state"][(cols["episode_id"] == 0) & (cols["step"] == H - 1)][0]
    assert ref.trajectories.states[0, -1] == problem.discretiser.index(last[:2])

    # episode 1 loses a step, episode 2 gets a NaN state, episode 3 a bad action, 4 runs long
    bad = {k: v.copy() for k, v in cols.items()}
    keep = ~((bad["episode_id"] == 1) & (bad["step"] == 10))
    bad = {k: v[keep] for k, v in bad.items()}
    bad["state"][(bad["episode_id"] == 2) & (bad["step"] == 3)] = np.nan
    bad["action"][(bad["episode_id"] == 3) & (bad["step"] == 4)] = 42.0
    extra = {k: v[(bad["episode_id"] == 4) & (bad["step"] == 0)] for k, v in bad.items()}
    extra["step"] = extra["step"] + H
    bad = {k: np.concatenate([bad[k], extra[k]]) for k in bad}
    d = _demos(problem, bad)
    assert d.episode_ids.tolist() == [0, 4]
    assert d.dropped_episodes == {"incomplete": 1, "malformed": 2}
    assert d.n_malformed == 2 and d.n_cut_to_horizon == 1
    assert "2 episodes of 50 steps" in d.summary()


def test_build_demonstrations_without_complete_episode_explains(problem, expert):
    _, arrays = expert
    sel = arrays["step"] < 20
    with pytest.raises(ValueError, match=r"no complete episode of 50 steps.*lengths seen: \[20\]"):
        pl.build_demonstrations(arrays["state"][sel], arrays["action"][sel], arrays["next_state"][sel],
                                arrays["episode_id"][sel], arrays["step"][sel], problem.discretiser, 50)
    d = pl.build_demonstrations(arrays["state"][sel], arrays["action"][sel], arrays["next_state"][sel],
                                arrays["episode_id"][sel], arrays["step"][sel], problem.discretiser, 20)
    assert d.n == N_DEMOS and d.horizon == 20
    # a different horizon from the task's is learned on the same MDP with that horizon
    res = pl.learn_reward(problem, d, max_iter=3)
    assert res.model.horizon == 20
    with pytest.raises(ValueError, match="no transitions"):
        pl.build_demonstrations(np.zeros((0, 4)), np.zeros((0, 1)), np.zeros((0, 4)), [], [],
                                problem.discretiser, 50)


def test_reward_model_validation():
    kw = dict(grid_low=[-1, -1], grid_high=[1, 1], grid_bins=(3, 4), num_actions=9, discount=1.0,
              horizon=10, task="t", algorithm="mce_irl")
    m = pl.RewardModel(np.zeros(12), **kw)
    assert m.n_states == 12 and m.reward_sa().shape == (12, 9) and m.reward_model_id
    with pytest.raises(ValueError, match=r"reward has shape \(11,\); expected \(12,\) or \(12, 9\)"):
        pl.RewardModel(np.zeros(11), **kw)
    with pytest.raises(ValueError, match="NaN"):
        pl.RewardModel(np.full(12, np.nan), **kw)
    with pytest.raises(ValueError, match="grid_bins"):
        pl.RewardModel(np.zeros(12), **{**kw, "grid_bins": (3, 0)})
    with pytest.raises(ValueError, match="grid_low < grid_high"):
        pl.RewardModel(np.zeros(12), **{**kw, "grid_high": [1, -1]})
    with pytest.raises(ValueError, match="infinite-horizon"):
        pl.RewardModel(np.zeros(12), **{**kw, "horizon": 0})


def test_problem_for_model_checks_task_and_layout(problem):
    m = pl.RewardModel(np.zeros(problem.mdp.n_states), problem.discretiser.low, problem.discretiser.high,
                       problem.discretiser.bins, 9, 1.0, 50, "other_task", "mce_irl")
    with pytest.raises(ValueError, match="for task 'other_task'"):
        pl.problem_for_model(m, problem.task)
    m6 = pl.RewardModel(np.zeros(36), [-1, -1], [1, 1], (6, 6), 9, 1.0, 50, problem.task.name, "mce_irl")
    with pytest.raises(ValueError, match="does not match"):
        pl.evaluate_model(m6, problem)
    p6 = pl.problem_for_model(m6, problem.task, samples_per_pair=4)
    assert p6.mdp.n_states == 36 and p6.mdp.horizon == 50
    assert pl.soft_policy(m6, p6.mdp).shape == (50, 36, 9)
