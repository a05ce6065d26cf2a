"""GCL (primer §4.2) and GAN-GCL (§4.4) on known tabular dynamics.

Setting (docs/adversarial.md): the 4x4 tori of test_airl.py (with the stay action:
decomposable; without: the checkerboard) and the same kind of N(0, 1) state
reward, but the trajectory models' own assumptions (eq. 55, 66): deterministic
start (cell 0), fixed horizon H = 10, gamma = 1 -- there the finite-horizon
soft-optimal policy induces exactly p(tau) = exp R(tau) / Z.  1000 expert
demonstrations; tabular r_theta(s); the exact TabularSoftGenerator as sampler q.

Check: soft VI on the learned reward, evaluated under the true reward, reaches
>= 90% of the expert's return normalised against the uniform policy.  Measured
(seeds 0-4, 2026-12-12): GCL 0.96-0.99, GAN-GCL 0.99-1.01 on both grids.
"""
import functools

import numpy as np
import pytest
import torch

from mce_irl_ros.core import is_decomposable, policy_return, soft_value_iteration
from mce_irl_ros.core.adversarial import GANGCL, GCL
from mce_irl_ros.core.envs import gridworld
from mce_irl_ros.core.generators import GeneratorReward, TabularBCPolicy, TabularSoftGenerator
from mce_irl_ros.core.metrics import optimal_policy_return
from mce_irl_ros.core.reward_nets import BasicRewardNet, TabularStateActionFn, TabularStateFn
from mce_irl_ros.core.trajectories import sample_trajectories

torch.set_num_threads(1)

W, H, N_DEMO = 4, 10, 1000
S = W * W


def _task(decomposable, seed=0):
    r = np.random.default_rng(seed).standard_normal(S)
    task = gridworld(W, W, stay_action=decomposable, reward=r, start=0, horizon=H, discount=1.0, boundary="wrap")
    assert is_decomposable(task.mdp) == decomposable
    return task


def _setup(decomposable, seed=0):
    task = _task(decomposable, seed)
    expert = soft_value_iteration(task.mdp, task.reward)
    trajs = sample_trajectories(task.mdp, expert.policy, N_DEMO, np.random.default_rng(100 + seed))
    gen = TabularSoftGenerator(task.mdp, seed=seed)
    return task, expert, gen.demonstrations(trajs), gen


def _anneal(lr, iterations):
    def callback(it, algo, history):
        if it > iterations // 2:
            for group in algo.optimizer.param_groups:
                group["lr"] = lr * (iterations - it) / (iterations - iterations // 2)
    return callback


def _normalised(task, expert, reward):
    uniform = np.full((S, task.n_actions), 1.0 / task.n_actions)
    ret_e = policy_return(task.mdp, expert.policy, task.reward)
    ret_u = policy_return(task.mdp, uniform, task.reward)
    return (optimal_policy_return(task.mdp, reward, task.reward) - ret_u) / (ret_e - ret_u)


@functools.cache
def _train(kind, decomposable, iterations=100, lr=0.05):
    task, expert, demos, gen = _setup(decomposable)
    net = BasicRewardNet(TabularStateFn(S))
    cls = {"gcl": GCL, "gan_gcl": GANGCL}[kind]
    steps = {"gcl": {"reward_steps": 10}, "gan_gcl": {"disc_steps": 10}}[kind]
    algo = cls(demos, gen, net, lr=lr, seed=0, **steps)
    res = algo.train(iterations, callback=_anneal(lr, iterations))
    return task, expert, gen, net, res


@pytest.mark.parametrize("decomposable", [True, False], ids=["decomposable", "checkerboard"])
@pytest.mark.parametrize("kind", ["gcl", "gan_gcl"])
def test_reoptimised_learned_reward_reaches_90_percent(kind, decomposable):
    task, expert, gen, net, res = _train(kind, decomposable)
    reward = gen.reward_table(net)
    assert reward.shape == (S,)
    score = _normalised(task, expert, reward)
    assert score >= 0.9, score                          # measured 0.96-1.01
    assert _normalised(task, expert, reward + 3.0) == pytest.approx(score, abs=1e-9)   # shift-free (fixed H)
    assert res.iterations == 100


def test_gcl_history():
    *_, res = _train("gcl", True)
    h = res.history
    for key in ("loss", "log_z_estimate", "ess", "gen_objective", "gen_entropy", "gen_policy_change", "wall_time"):
        assert len(h[key]) == 100, key
    assert np.all(np.array(h["ess"]) >= 1.0) and np.all(np.array(h["ess"]) <= 2 * N_DEMO)
    assert h["loss"][-1] < h["loss"][0]                  # NLL estimate decreases


def test_gan_gcl_history_and_log_z():
    task, expert, gen, net, res = _train("gan_gcl", True)
    h = res.history
    for key in ("disc_loss", "disc_acc_expert", "disc_acc_gen", "log_z", "gen_objective"):
        assert len(h[key]) == 100, key
    assert abs(np.mean(h["disc_loss"][-10:]) - 2 * np.log(2)) < 0.02        # D ~ 1/2 at the end
    # the learned log Z is the partition function of the learned reward: V_0(s_0) of soft VI
    v0 = soft_value_iteration(task.mdp, gen.reward_table(net)).V[0, 0]
    assert res.log_z == pytest.approx(v0, abs=0.1)


def _at_truth(decomposable=True):
    """Reward net = true reward, sampler q = its soft-optimal policy (= p_theta exactly)."""
    task, expert, demos, gen = _setup(decomposable)
    net = BasicRewardNet(TabularStateFn(S))
    with torch.no_grad():
        net.base.table.copy_(torch.as_tensor(task.reward))
    gen.improve(GeneratorReward(net, 1.0))
    return task, expert, demos, gen, net


def test_gcl_importance_estimate_is_exact_when_q_is_p_theta():
    """Deterministic dynamics and start, gamma = 1: exp R(tau) / q(tau) = exp V_0(s_0) for every
    trajectory (eq. 54), so the importance estimate of log Z has no variance at all."""
    task, expert, demos, gen, net = _at_truth()
    v0 = soft_value_iteration(task.mdp, task.reward).V[0, 0]
    algo = GCL(demos, gen, net, n_demo_samples=0, n_gen_episodes=50)
    q, pool, log_mu = algo.sample_pool()
    assert pool.n_episodes == 50
    assert float(algo.log_partition_estimate(pool, log_mu).detach()) == pytest.approx(v0, abs=1e-9)
    # demonstrations in the pool: exact again if p~ is the expert's own policy (here = q) ...
    algo = GCL(demos, gen, net, n_gen_episodes=500, demo_policy=gen)
    q, pool, log_mu = algo.sample_pool()
    assert pool.n_episodes == 1000
    assert float(algo.log_partition_estimate(pool, log_mu).detach()) == pytest.approx(v0, abs=1e-9)
    # ... and an approximation with the default stationary behavioural cloning p~ (measured +0.17)
    algo = GCL(demos, gen, net, n_gen_episodes=500)
    q, pool, log_mu = algo.sample_pool()
    assert float(algo.log_partition_estimate(pool, log_mu).detach()) == pytest.approx(v0, abs=0.3)


def test_gan_gcl_discriminator_is_one_half_at_the_optimum():
    task, expert, demos, gen, net = _at_truth()
    v0 = soft_value_iteration(task.mdp, task.reward).V[0, 0]
    algo = GANGCL(demos, gen, net, init_log_z=float(v0))
    q = gen.sample(20)
    for roll in (q, demos[:20]):
        log_q = gen.log_prob(roll).sum(1)
        assert torch.allclose(algo.logits(roll, log_q), torch.zeros(20, dtype=torch.float64), atol=1e-9)
    # the default "importance" initialisation finds the same log Z on the first batch
    algo = GANGCL(demos, gen, net, disc_steps=1, lr=1e-12)
    res = algo.train(1)
    assert res.history["log_z"][0] == pytest.approx(v0, abs=1e-6)


def test_tabular_bc_policy():
    task, expert, demos, gen = _setup(True)
    bc = TabularBCPolicy(S, task.n_actions, smoothing=0.5).fit(demos)
    assert np.allclose(bc.policy.sum(1), 1.0) and (bc.policy > 0).all()
    s = demos.states[:, :-1].numpy().ravel()
    a = demos.acts.numpy().ravel()
    counts = np.zeros((S, task.n_actions))
    np.add.at(counts, (s, a), 1.0)
    busiest = counts.sum(1).argmax()
    assert np.allclose(bc.policy[busiest], (counts[busiest] + 0.5) / (counts[busiest].sum() + 0.5 * task.n_actions))
    expected = np.log(bc.policy[demos.states[:3, :-1], demos.acts[:3]])
    assert torch.allclose(bc.log_prob(demos[:3]), torch.as_tensor(expected))
    with pytest.raises(ValueError, match="smoothing"):
        TabularBCPolicy(S, 5, smoothing=0.0)


def test_argument_checks_and_state_action_reward():
    task, expert, demos, gen = _setup(True)
    with pytest.raises(ValueError, match="init_log_z"):
        GANGCL(demos, gen, BasicRewardNet(TabularStateFn(S)), init_log_z="zero")
    short = TabularSoftGenerator(_task(True).mdp, episode_length=5)
    with pytest.raises(ValueError, match="fixed-length"):
        GCL(demos, short, BasicRewardNet(TabularStateFn(S)))
    net = BasicRewardNet(TabularStateActionFn(S, task.n_actions))
    res = GCL(demos, gen, net, n_gen_episodes=50, demo_batch_size=64, reward_steps=2).train(2)
    assert res.iterations == 2 and gen.reward_table(net).shape == (S, task.n_actions)
    res = GANGCL(demos, gen, BasicRewardNet(TabularStateFn(S)), n_gen_episodes=50, batch_size=32,
                 disc_steps=2).train(2)
    assert np.isfinite(res.log_z)
