"""executor node: the soft-optimal policy of a learned reward drives the real simulator node.

* ROS-free: the executor's policy (pipeline.problem_for_model + GridPolicy on a model loaded
  from a file) on the MuJoCo physics earns the return the estimated MDP predicts.
* ROS: learner (from a bag) -> reward_model topic -> executor -> simulator, and executor from
  a reward model file; the reported returns are the simulator's EpisodeEvent END returns.
"""
import json
import math

import numpy as np
import pytest

from mce_irl_ros.cli.launcher import NodeProcess
from mce_irl_ros.core.metrics import policy_return
from mce_irl_ros.io.reward_model import load_reward_model, save_reward_model
from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.tasks import default_task, true_reward_on_grid
from tests.nodes._irl_util import client_node, ros_env, spin_until, write_expert_bag  # noqa: F401


@pytest.fixture(scope="module")
def true_model_file(tmp_path_factory):
    """A reward model file holding the true grid reward (so the expected return is known)."""
    task = default_task()
    prob = pl.make_problem(task, samples_per_pair=32, seed=0)
    r = true_reward_on_grid(prob.task, prob.discretiser)
    m = pl.RewardModel(r, prob.discretiser.low, prob.discretiser.high, prob.discretiser.bins,
                       task.n_actions, 1.0, task.episode_length, task.name, "ground_truth")
    path = save_reward_model(m, tmp_path_factory.mktemp("model") / "true.safetensors")
    return path, prob


def test_policy_from_a_model_file_earns_the_predicted_return(true_model_file):
    path, prob = true_model_file
    model = load_reward_model(path)
    problem = pl.problem_for_model(model, default_task(), samples_per_pair=32, seed=0)
    for greedy in (False, True):
        policy = pl.GridPolicy(model, problem, deterministic=greedy, seed=0)
        pi = policy.policy if not greedy else np.eye(9)[policy.policy.argmax(-1)]
        predicted = policy_return(problem.mdp, pi, true_reward_on_grid(problem.task, problem.discretiser))
        task = default_task(seed=5)
        returns = []
        for e in range(40):
            obs = task.reset(1000 + e)
            total = 0.0
            for t in range(task.episode_length):
                obs, r, _ = task.step(policy.action(obs, t))
                total += r
            returns.append(total)
        mean, se = np.mean(returns), np.std(returns) / np.sqrt(len(returns))
        print(f"\ngreedy={greedy}: physics mean return {mean:.2f} +- {se:.2f}, "
              f"estimated-MDP prediction {predicted:.2f}")
        assert abs(mean - predicted) <= 4 * se + 1.5


def test_reward_model_message_round_trip(true_model_file):
    from mce_irl_ros.ros.conversions import msg_to_reward_model as reward_model_from_msg
    from mce_irl_ros.ros.conversions import reward_model_to_msg

    m = load_reward_model(true_model_file[0])
    m2 = reward_model_from_msg(reward_model_to_msg(m, stamp_ns=123))
    assert np.array_equal(m2.reward, m.reward) and m2.same_layout(m)
    assert (m2.reward_model_id, m2.algorithm, m2.task, m2.horizon, m2.discount) == \
        (m.reward_model_id, m.algorithm, m.task, m.horizon, m.discount)
    sa = pl.RewardModel(np.arange(144 * 9.0).reshape(144, 9), m.grid_low, m.grid_high, m.grid_bins,
                        9, 0.9, 0, "t", "mce_irl")
    sa2 = reward_model_from_msg(reward_model_to_msg(sa))
    assert np.array_equal(sa2.reward, sa.reward) and sa2.horizon == 0 and sa2.discount == 0.9


def _episode_returns(node, ex, procs, n, timeout):
    """(episode_id, return) of EpisodeEvent END messages until ``n`` arrive."""
    from mce_irl_interfaces.msg import EpisodeEvent
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ends = []
    node.create_subscription(
        EpisodeEvent, "episode_event",
        lambda m: ends.append((m.episode_id, m.episode_return)) if m.event == EpisodeEvent.END else None,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    return ends, lambda: spin_until(ex, lambda: len(ends) >= n, timeout, procs)


SIM = {"seed": 11, "executor": "single",
       "wait_for_subscribers": ["action", "observation", "episode_event:2"]}


def test_learned_reward_from_the_topic_drives_the_simulator(ros_env, tmp_path):
    bag = tmp_path / "expert"
    write_expert_bag(bag, 10)
    summary = tmp_path / "out" / "executor.json"
    learner = NodeProcess("learner", {"bags": [str(bag)], "executor": "single"}, env=ros_env)
    executor = NodeProcess("executor", {"num_episodes": 2, "summary_file": str(summary),
                                        "executor": "single"}, env=ros_env)
    sim = None
    try:
        with client_node("executor_test_client") as (node, ex):
            ends, wait_ends = _episode_returns(node, ex, [executor], 2, 60)
            sim = NodeProcess("simulator", {**SIM, "num_episodes": 2}, env=ros_env)
            assert wait_ends(), executor.output + sim.output
            assert executor.wait(timeout=30) == 0, executor.output
    finally:
        for p in (executor, sim, learner):
            if p is not None:
                p.stop()
    res = json.loads(summary.read_text())
    model = load_reward_model(bag / "reward_model.safetensors")
    assert res["reward_model_id"] == model.reward_model_id and res["algorithm"] == "mce_irl"
    # one action per step (a re-sent observation, e.g. while the model was on its way, is
    # answered again with the same action)
    assert res["episodes"] == 2 and res["actions_published"] >= 100
    assert res["episode_returns"] == [r for _, r in ends[:2]]
    assert res["mean_return"] == pytest.approx(np.mean([r for _, r in ends[:2]]))
    assert "from topic 'reward_model'" in executor.output


def test_executor_from_a_model_file(ros_env, tmp_path, true_model_file):
    path, _ = true_model_file
    summary = tmp_path / "executor.json"
    executor = NodeProcess("executor", {"reward_model_file": str(path), "num_episodes": 3,
                                        "greedy": True, "summary_file": str(summary),
                                        "executor": "single"}, env=ros_env)
    sim = None
    try:
        with client_node("executor_test_client") as (node, ex):
            ends, wait_ends = _episode_returns(node, ex, [executor], 3, 60)
            sim = NodeProcess("simulator", {**SIM, "num_episodes": 3}, env=ros_env)
            assert wait_ends(), executor.output + (sim.output if sim else "")
            assert executor.wait(timeout=30) == 0, executor.output
            assert sim.wait(timeout=30) == 0, sim.output
    finally:
        for p in (executor, sim):
            if p is not None:
                p.stop()
    res = json.loads(summary.read_text())
    returns = [r for _, r in ends]
    assert res["episodes"] == 3 and res["episode_returns"] == returns and res["policy"] == "greedy"
    assert all(math.isfinite(r) for r in returns)
    # the greedy policy for the true reward takes the long safe path to the goal every time
    assert min(returns) > 50.0, returns
    assert "mean true return over 3 episodes" in executor.output


def test_bad_model_file_exits_2(ros_env, tmp_path):
    import pickle

    bad = tmp_path / "model.safetensors"
    bad.write_bytes(pickle.dumps({"reward": [1, 2, 3]}))
    p = NodeProcess("executor", {"reward_model_file": str(bad)}, env=ros_env)
    assert p.wait(timeout=30) == 2
    assert "Python pickle" in p.output and "refusing" in p.output


# ------------------------------------------------------------------ ROS-free: the node's logic


def test_reward_model_msg_action_bins_come_from_the_task_registry(true_model_file):
    from mce_irl_ros.ros import conversions as conv
    from mce_irl_ros.tasks import registry

    m = load_reward_model(true_model_file[0])
    msg = conv.reward_model_to_msg(m)
    assert msg.num_action_bins == registry.get(m.task).action_bins_per_axis == 3
    assert conv.reward_model_to_msg(m, num_action_bins=0).num_action_bins == 0


def test_return_tally_counts_each_acted_episode_once():
    from mce_irl_ros.learning import execution as ex

    START, END, TRUNC = 0, 1, 2
    t = ex.ReturnTally(2)
    kw = {"start": START, "truncated": TRUNC}
    assert t.on_event(END, 7, 1.0, restarted=False, **kw) == ex.UNKNOWN_EPISODE
    t.acted(7, "m1")
    t.acted(8, "m2")
    t.acted(9, "m2")
    assert t.on_event(START, 7, math.nan, restarted=False, **kw) == ex.START
    assert t.on_event(END, 7, 1.5, restarted=False, **kw) == ex.COUNTED
    assert t.on_event(END, 7, 1.5, restarted=False, **kw) == ex.DUPLICATE
    assert t.on_event(START, 7, math.nan, restarted=True, **kw) == ex.RESTART
    assert t.on_event(TRUNC, 8, math.nan, restarted=False, **kw) == ex.TRUNCATED
    assert t.on_event(END, 7, 2.5, restarted=False, **kw) == ex.FINISHED and t.done
    t.acted(10, "m3")
    assert t.on_event(END, 10, 9.0, restarted=False, **kw) == ex.IGNORED
    res = t.result(None, greedy=True, actions_published=5)
    assert res["episodes"] == 2 and res["mean_return"] == 2.0 and res["episodes_truncated"] == 1
    assert res["episode_reward_model_ids"] == ["m1"] and res["policy"] == "greedy"
    bounded = ex.ReturnTally(0, kept=3)
    for e in range(10):
        bounded.acted(e, "m")
    assert bounded.on_event(END, 0, 1.0, restarted=False, **kw) == ex.UNKNOWN_EPISODE
    assert bounded.on_event(END, 9, 1.0, restarted=False, **kw) == ex.COUNTED


def test_answer_cache_is_bounded_and_forgets_an_episode():
    from mce_irl_ros.learning.execution import AnswerCache

    c = AnswerCache(3)
    c.put((1, 0), 4)
    c.put((1, 1), 5)
    c.put((2, 0), 6)
    c.forget_episode(1)
    assert c.get((1, 0)) is None and c.get((2, 0)) == 6 and len(c) == 1
    for s in range(3):
        c.put((3, s), s)
    assert len(c) == 1 and c.get((3, 2)) == 2      # cleared when full


def test_write_json_is_atomic_and_allows_nan(tmp_path):
    from mce_irl_ros.learning.execution import write_json

    p = write_json(tmp_path / "d" / "r.json", {"b": math.nan, "a": np.float64(1.0)})
    assert json.loads(p.read_text().replace("NaN", "null")) == {"a": 1.0, "b": None}
    assert [f.name for f in p.parent.iterdir()] == ["r.json"]


@pytest.mark.parametrize("module", ["executor", "demonstrator"])
def test_node_params_have_descriptions_and_ranges(module):
    import importlib

    spec = importlib.import_module(f"mce_irl_ros.nodes.{module}").PARAMS
    assert spec.node == module and len(spec) > 8
    for p in spec:
        assert p.description, p.name
        if p.kind in ("int", "float"):
            assert p.minimum is not None and p.maximum is not None, p.name


def test_executor_refuses_a_task_without_a_grid(ros_env):
    p = NodeProcess("executor", {"task": "Pendulum-v1"}, env=ros_env)
    assert p.wait(timeout=30) == 2
    assert "parameter 'task'" in p.output and "no position grid" in p.output


def test_expert_policy_acts_with_the_soft_optimal_policy():
    from mce_irl_ros.core import soft_value_iteration
    from mce_irl_ros.learning.execution import ExpertPolicy, random_action
    from mce_irl_ros.tasks import estimate_transitions, registry

    d = registry.get("point_mass")
    task, disc = d.make(), d.make_discretiser(bins=(4, 4))
    e = ExpertPolicy(task, disc, horizon=5, samples_per_pair=2, model_seed=0)
    mdp = estimate_transitions(task, disc, samples_per_pair=2, seed=0, horizon=5)
    pol = soft_value_iteration(mdp, true_reward_on_grid(task, disc), store_q=False).policy
    obs = task.reset(3)
    s = int(disc.index(obs[:2]))
    rng = np.random.default_rng(0)
    assert e.H == 5 and e.action(obs, 0, rng, True) == int(np.argmax(pol[0, s]))
    assert e.action(obs, 99, rng, True) == int(np.argmax(pol[4, s]))     # t >= H: the last
    counts = np.bincount([e.action(obs, 0, rng, False) for _ in range(4000)],
                         minlength=d.n_actions) / 4000
    assert np.abs(counts - pol[0, s]).max() < 0.05
    assert 0 <= random_action(rng, d.n_actions, d.action_dim) < d.n_actions
    a = random_action(rng, 0, 3)
    assert a.shape == (3,) and np.all(np.abs(a) <= 1)


def test_demonstrator_grid_parameters_are_checked_against_the_tasks_grid(ros_env):
    p = NodeProcess("demonstrator", {"grid_bins": [4, 4, 4]}, env=ros_env)
    assert p.wait(timeout=60) == 2
    assert "parameter 'grid_bins' must have 2 entries" in p.output
