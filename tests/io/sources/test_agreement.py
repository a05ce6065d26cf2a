"""The required agreement (issue #32): the point mass expert's demonstrations, written once as
the project's own Transition bag (io.bag.BagWriter) and once as standard types (JointState +
Twist, rosbags' writer), learned with MCE IRL on the same grid, give rewards whose EPIC
distance is <= 0.01, at the same rate (10 Hz) and with JointState at 100 Hz / Twist at 20 Hz."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from mce_irl_ros.core import soft_value_iteration  # noqa: E402
from mce_irl_ros.core.metrics import epic_distance  # noqa: E402
from mce_irl_ros.io.bag import BagWriter, read_transitions  # noqa: E402
from mce_irl_ros.io.sources import read_source  # noqa: E402
from mce_irl_ros.learning import pipeline as pl  # noqa: E402
from mce_irl_ros.tasks import default_task, true_reward_on_grid  # noqa: E402
from tests.io.sources._bags import msb  # noqa: E402

pytest.importorskip("mce_irl_interfaces.msg")
SPEC = "config/sources/point_mass_joint_state.yaml"
N_EPISODES = 20


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from mce_irl_ros.ros.conversions import transition_msg

    d = tmp_path_factory.mktemp("agree")
    prob = pl.make_problem(default_task(seed=0), samples_per_pair=8, seed=0)
    policy = soft_value_iteration(prob.mdp, true_reward_on_grid(prob.task, prob.discretiser)).policy
    tr = pl.rollout_policy(default_task(), prob.discretiser, policy, N_EPISODES, seed=3)
    H = prob.task.episode_length
    with BagWriter(d / "project") as w:
        for i in range(len(tr["step"])):
            t_ns = 1_000_000_000 + i * 100_000_000
            w.write("/transition", transition_msg(
                int(tr["episode_id"][i]), int(tr["step"][i]), tr["state"][i], tr["action"][i],
                tr["next_state"][i], truncated=bool(tr["step"][i] == H - 1), stamp_ns=t_ns), t_ns)
    msb.write_expert_bag(d / "same_rate", tr, "mcap", state_hz=10, action_hz=10)
    msb.write_expert_bag(d / "mixed_rate", tr, "sqlite3", state_hz=100, action_hz=20)
    return prob, tr, d


def _learn(prob, cols):
    demos = pl.build_demonstrations(cols.state, cols.action, cols.next_state, cols.episode_id,
                                    cols.step, prob.discretiser, prob.task.episode_length)
    assert demos.n == N_EPISODES and demos.n_malformed == 0
    return pl.learn_reward(prob, demos, algorithm="mce").model, demos


def test_builtin_transition_spec_is_read_transitions(setup):
    _, tr, d = setup
    res = read_source("builtin:transition", d / "project", horizon=50)
    ref = read_transitions(d / "project")
    for k in ("state", "action", "next_state", "episode_id", "step", "stamp_ns"):
        np.testing.assert_array_equal(getattr(res.columns, k), getattr(ref, k))
    assert res.report.n_episodes == N_EPISODES and res.report.lengths() == [50] * N_EPISODES
    assert res.report.shorter_than_horizon == 0 and res.report.grid is None


@pytest.mark.parametrize("bag", ["same_rate", "mixed_rate"])
def test_epic_to_the_project_bag_reward(setup, bag):
    prob, tr, d = setup
    project = read_source("builtin:transition", d / "project").columns
    standard = read_source(SPEC, d / bag, horizon=50)
    cols = standard.columns
    assert standard.report.lengths() == [50] * N_EPISODES and standard.report.grid["outside"] == 0
    np.testing.assert_allclose(cols.state, project.state, atol=1e-12)
    np.testing.assert_allclose(cols.next_state, project.next_state, atol=1e-12)
    m_project, demos_p = _learn(prob, project)
    m_standard, demos_s = _learn(prob, cols)
    assert np.array_equal(demos_p.trajectories.states, demos_s.trajectories.states)
    assert np.array_equal(demos_p.trajectories.actions, demos_s.trajectories.actions)
    valid = prob.valid_states.astype(np.float64)
    epic = epic_distance(m_standard.reward, m_project.reward, prob.mdp,
                         coverage_states=valid / valid.sum(), discount=m_project.discount)
    print(f"\nEPIC(standard {bag}, project bag) = {epic:.3g}")
    assert epic <= 0.01


def test_iter_source_records_are_transitions_to_the_learner(setup):
    from mce_irl_ros.io.bag import iter_transitions
    from mce_irl_ros.io.sources import iter_source
    from mce_irl_ros.ros.conversions import transition_from_msg

    _, tr, d = setup
    reports, check = [], []
    recs = list(iter_source(SPEC, [d / "mixed_rate", d / "same_rate"], reports=reports,
                            check=check, horizon=50))
    assert [r.bag for r in reports] == [str(d / "mixed_rate"), str(d / "same_rate")]
    assert check[0].n_episodes == 2 * N_EPISODES and check[0].problems() == []
    decoded = [transition_from_msg(r.msg) for r in recs]     # the learner's validation
    own = [transition_from_msg(r.msg) for r in iter_source("", d / "project")]
    assert len(decoded) == 2 * len(own) == 2 * len(tr["step"])
    for a, b in zip(decoded[:len(own)], own):
        np.testing.assert_allclose(a.state, b.state, atol=1e-12)
        assert (a.episode_id, a.step) == (b.episode_id, b.step)
    assert recs[0].topic == "point_mass_joint_state" and recs[0].index == 1
    ref = list(iter_transitions(d / "project"))
    assert [r.index for r in iter_source("builtin:transition", d / "project")] == \
        [r.index for r in ref]
