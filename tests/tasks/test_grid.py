"""GridDiscretiser, the simulated T(s'|s,a) estimate, the grid reward and task_spec."""
import json

import numpy as np
import pytest
import scipy.sparse as sp

from mce_irl_ros.core.mdp import TabularMDP
from mce_irl_ros.tasks import (
    GridDiscretiser,
    default_discretiser,
    estimate_transitions,
    task_spec,
    true_reward_on_grid,
)


def test_discretiser_index_centre_roundtrip():
    d = GridDiscretiser((-1, -1), (1, 1), (12, 12))
    assert d.n_states == 144
    c = d.centres()
    np.testing.assert_array_equal(d.index(c), np.arange(144))
    np.testing.assert_allclose(d.centre(np.arange(144)), c)
    # flat index s = iy * nx + ix
    assert d.index(np.array([-0.99, -0.99])) == 0
    assert d.index(np.array([0.99, -0.99])) == 11
    assert d.index(np.array([-0.99, 0.99])) == 132
    lo, hi = d.bounds(13)
    np.testing.assert_allclose(hi - lo, [1 / 6, 1 / 6])
    assert np.all((c[13] > lo) & (c[13] < hi))


def test_discretiser_clips_outside_points_and_handles_batches():
    d = GridDiscretiser((-1, -1), (1, 1), (4, 3))
    assert d.index(np.array([-5.0, -5.0])) == 0
    assert d.index(np.array([5.0, 5.0])) == d.n_states - 1
    assert d.index(np.array([1.0, 1.0])) == d.n_states - 1  # upper edge belongs to the last cell
    pts = np.random.default_rng(0).uniform(-1, 1, (7, 5, 2))
    assert d.index(pts).shape == (7, 5)
    ix, iy = d.unravel(d.index(pts))
    assert ix.max() < 4 and iy.max() < 3
    with pytest.raises(ValueError):
        GridDiscretiser((0, 0), (1, 1), 0)
    with pytest.raises(ValueError):
        GridDiscretiser((0, 0), (0, 1), 3)


def test_estimated_T_is_a_valid_sparse_tabular_mdp(estimated):
    task, disc, mdp, info, seconds = estimated
    assert isinstance(mdp, TabularMDP) and mdp.is_sparse
    assert (mdp.n_states, mdp.n_actions) == (144, 9)
    assert mdp.horizon == task.episode_length and mdp.discount == 1.0
    P = mdp.transition_matrix
    assert sp.issparse(P) and P.shape == (144 * 9, 144)
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert P.nnz < 0.03 * P.shape[0] * P.shape[1]           # sparse: a handful of successors
    assert np.diff(P.indptr).max() <= 8                       # worst: leaving the ledge while pushed
    assert seconds < 10.0, f"T estimation took {seconds:.1f}s"
    assert info.n_simulated == (144 - info.pit_cells.sum() - info.blocked_cells.sum()) * 9 * 32


def test_pit_is_absorbing(estimated):
    task, disc, mdp, info, _ = estimated
    pit = np.nonzero(info.pit_cells)[0]
    assert len(pit) == 20  # 4 x 5 cells under the ledge
    assert np.all(task.in_region("pit", disc.centres()[pit]))
    for s in pit:
        for a in range(9):
            nxt, p = mdp.successors(s, a)
            assert list(nxt) == [s] and p[0] == 1.0
    # mass entering the pit never leaves it, and some (s, a) outside do fall in
    P = mdp.transition_matrix.toarray().reshape(144, 9, 144)
    into_pit = P[~info.pit_cells][:, :, info.pit_cells].sum(-1)
    assert into_pit.max() > 0.2


def test_blocked_cells_are_the_divider(estimated):
    task, disc, mdp, info, _ = estimated
    blocked = np.nonzero(info.blocked_cells)[0]
    ix, iy = disc.unravel(blocked)
    assert len(blocked) == 16 and set(ix) == {4, 5, 6, 7} and set(iy) == {6, 7, 8, 9}
    # nothing is ever pushed into the wall cells
    P = mdp.transition_matrix.toarray().reshape(144, 9, 144)
    free = ~(info.blocked_cells | info.pit_cells)
    assert P[free][:, :, info.blocked_cells].max() < 0.05


def test_T_is_near_deterministic_off_the_ledge_and_noisy_on_it(estimated):
    task, disc, mdp, info, _ = estimated
    P = mdp.transition_matrix.toarray().reshape(144, 9, 144)
    s_open = int(disc.index(np.array([-0.6, 0.5])))
    for a in range(9):
        target = disc.index(disc.centre(s_open) + task.discrete_velocities[a] * task.control_dt)
        assert P[s_open, a, target] > 0.85
    ledge = np.nonzero(task.in_region("noisy", disc.centres()))[0]
    assert len(ledge) == 4
    p_fall = P[ledge][:, :, info.pit_cells].sum(-1)  # (4 cells, 9 actions)
    # stay, E, NE, N, NW, W: only a downward push (prob push_prob / 2) drops the mass
    # (4 x 6 x 32 = 768 samples: binomial sd ~ 0.016)
    assert p_fall[:, [0, 1, 2, 3, 4, 5]].mean() == pytest.approx(task.push_prob / 2, abs=0.06)
    # S walks into the pit unless an upward push (net +1.5 max_speed) holds it on the ledge
    assert p_fall[:, 7].mean() == pytest.approx(1 - task.push_prob / 2, abs=0.08)
    assert p_fall[:, 7].min() > 0.5


def test_initial_distribution_is_the_start_cell(estimated):
    task, disc, mdp, info, _ = estimated
    s0 = int(disc.index(task.regions["start"].centre))
    assert mdp.initial[s0] == pytest.approx(1.0)


def test_estimate_is_reproducible_and_params(task):
    small = GridDiscretiser((-1, -1), (1, 1), 6)
    a = estimate_transitions(task, small, samples_per_pair=4, seed=3)
    b = estimate_transitions(task, small, samples_per_pair=4, seed=3, horizon=7, discount=0.9)
    assert (a.transition_matrix != b.transition_matrix).nnz == 0
    assert b.horizon == 7 and b.discount == 0.9
    with pytest.raises(ValueError):
        estimate_transitions(task, small, samples_per_pair=0)
    with pytest.raises(ValueError):
        estimate_transitions(task, small, initial_velocity="bogus")


def test_true_reward_on_grid(estimated):
    task, disc, mdp, info, _ = estimated
    r = true_reward_on_grid(task, disc)
    assert r.shape == (144,)
    img = r.reshape(12, 12)  # [iy, ix]
    assert np.all(img[0:5, 4:8] == task.pit_reward)
    assert np.all(img[4:7, 10] == task.goal_reward)
    assert (r == task.goal_reward).sum() == 3 and (r == task.pit_reward).sum() == 20
    assert (r == task.step_reward).sum() == 144 - 23


def test_task_spec_is_json_and_describes_the_grid():
    spec = task_spec()
    assert json.loads(json.dumps(spec)) == spec
    assert spec["name"] == "point_mass_risky"
    assert spec["bins"] == [12, 12] and spec["low"] == [-1.0, -1.0] and spec["high"] == [1.0, 1.0]
    assert spec["actions"] == ["stay", "E", "NE", "N", "NW", "W", "SW", "S", "SE"]
    assert spec["episode_length"] == 50
    d = default_discretiser()
    assert spec["bins"] == list(d.bins)
