"""AIRL (primer §4.5) on known tabular dynamics, and the generator interface.

Setting (docs/adversarial.md): 4x4 torus (``boundary="wrap"``), gamma = 0.9,
infinite horizon, a state-only N(0, 1) reward, uniform start, episodes of fixed
length L = 10 (truncated, never terminated).  Expert: the soft-optimal policy
(soft VI); 2000 demonstrations; tabular g(s), h(s).  The generator is the exact
TabularSoftGenerator (soft VI on f, half steps).  Decomposable grid: with the stay
action; checkerboard (not decomposable): without it.

Measured (seeds 0-3, 2026-12-12): decomposable -- occupancy-weighted mean
|f - A^soft| 0.022-0.028, Pearson(f, A^soft) on expert-visited (s, a) >= 0.996,
EPIC(g, r) 0.033-0.056, |colour offset of g - r| <= 0.075, normalised return of
soft VI on g 0.98-1.0.  Checkerboard -- f just as good (0.019-0.032, >= 0.996) but
g = r + a colour-dependent offset (black minus white +0.54 to +0.84 from zero init,
EPIC 0.16-0.26; EPIC after removing the per-colour offsets 0.03-0.07).
"""
import functools

import numpy as np
import pytest
import torch

from mce_irl_ros.core import epic_distance, is_decomposable, policy_return, soft_value_iteration
from mce_irl_ros.core.adversarial import AIRL
from mce_irl_ros.core.envs import gridworld
from mce_irl_ros.core.generators import (
    Generator,
    GeneratorReward,
    Rollouts,
    TabularSoftGenerator,
    rollouts_from_trajectories,
)
from mce_irl_ros.core.metrics import hard_value_iteration, optimal_policy_return
from mce_irl_ros.core.reward_nets import (
    ShapedRewardNet,
    TabularStateActionFn,
    TabularStateFn,
)
from mce_irl_ros.core.trajectories import sample_trajectories
from mce_irl_ros.io.reward_nets import load_reward_net, save_reward_net

torch.set_num_threads(1)

GAMMA, LENGTH, N_DEMO, W = 0.9, 10, 2000, 4
S = W * W
COLOUR = (np.arange(S) % W + np.arange(S) // W) % 2      # checkerboard colour of cell (x, y)


def _task(decomposable: bool, seed: int = 0):
    r = np.random.default_rng(seed).standard_normal(S)
    task = gridworld(W, W, stay_action=decomposable, reward=r, start=None, discount=GAMMA, boundary="wrap")
    assert is_decomposable(task.mdp) == decomposable
    return task


def _lr_anneal(lr, iterations):
    """Constant ``lr`` for the first half, then linearly to 0 (through the callback hook)."""
    def callback(it, algo, history):
        history.setdefault("lr", []).append(algo.optimizer.param_groups[0]["lr"])
        if it > iterations // 2:
            for group in algo.optimizer.param_groups:
                group["lr"] = lr * (iterations - it) / (iterations - iterations // 2)
    return callback


def _train(decomposable, seed=0, iterations=100, h_shift=0.0, generator_reward="f_minus_log_pi",
           entropy_coef=0.0, lr=0.05):
    task = _task(decomposable, seed)
    expert = soft_value_iteration(task.mdp, task.reward)
    trajs = sample_trajectories(task.mdp, expert.policy, N_DEMO, np.random.default_rng(100 + seed), length=LENGTH)
    gen = TabularSoftGenerator(task.mdp, episode_length=LENGTH, step_size=0.5, entropy_coef=entropy_coef,
                               seed=seed)
    net = ShapedRewardNet(TabularStateFn(S), TabularStateFn(S), GAMMA)
    if h_shift:
        # An f-equivalent start on the checkerboard: h += k [black], g += k [black] - gamma k [white]
        # leaves g(s) + gamma h(s') - h(s) unchanged on every transition (colours alternate).
        with torch.no_grad():
            net.h.table += torch.as_tensor(h_shift * COLOUR)
            net.g.table += torch.as_tensor(np.where(COLOUR == 1, h_shift, -GAMMA * h_shift))
    algo = AIRL(gen.demonstrations(trajs), gen, net, disc_steps=30, lr=lr, generator_reward=generator_reward,
                seed=seed)
    res = algo.train(iterations, callback=_lr_anneal(lr, iterations))
    return task, expert, trajs, gen, net, res


@functools.cache
def _run(decomposable, h_shift=0.0):
    return _train(decomposable, h_shift=h_shift)


def _advantage_fit(expert, trajs, gen, net):
    """Occupancy-weighted mean |f - A^soft| and Pearson correlation on expert-visited (s, a)."""
    f = gen.expected_reward(net.f)                        # f(s, a, T(s, a)): deterministic dynamics
    A = expert.advantage
    counts = np.zeros_like(A)
    np.add.at(counts, (trajs.states[:, :-1].ravel(), trajs.actions.ravel()), 1.0)
    vis = counts > 0
    mae = float((counts * np.abs(f - A)).sum() / counts.sum())
    return mae, float(np.corrcoef(f[vis], A[vis])[0, 1]), f


def _colour_offset(g, r):
    d = g - r
    return float(d[COLOUR == 1].mean() - d[COLOUR == 0].mean())


def _minus_colour_means(g, r):
    d = g - r
    return g - np.where(COLOUR == 1, d[COLOUR == 1].mean(), d[COLOUR == 0].mean())


# ----------------------------------------------------------------- check 1: decomposable grid
def test_airl_recovers_soft_advantage_and_state_reward_on_decomposable_grid():
    task, expert, trajs, gen, net, res = _run(True)
    mae, corr, _ = _advantage_fit(expert, trajs, gen, net)
    assert mae < 0.08, mae                                # measured 0.022-0.028
    assert corr > 0.99, corr                              # measured >= 0.996
    g = gen.state_values(net.g)
    epic = epic_distance(g, task.reward, mdp=task.mdp)
    assert epic < 0.1, epic                               # Thm 4.5: g = r + k; measured 0.033-0.056
    assert abs(_colour_offset(g, task.reward)) < 0.25     # no colour-dependent offset
    # the generator imitates the expert and g transfers (re-optimised, true return)
    assert np.abs(gen.policy - expert.policy).max() < 0.15
    uniform = np.full_like(expert.policy, 1.0 / task.n_actions)
    ret_e, ret_u = policy_return(task.mdp, expert.policy, task.reward), policy_return(task.mdp, uniform, task.reward)
    ret_g = optimal_policy_return(task.mdp, g, task.reward)
    assert (ret_g - ret_u) / (ret_e - ret_u) > 0.95


def test_airl_history_and_callback():
    *_, res = _run(True)
    h = res.history
    assert res.iterations == 100 and res.info["generator_reward"] == "f_minus_log_pi"
    for key in ("disc_loss", "disc_acc_expert", "disc_acc_gen", "gen_objective", "gen_entropy",
                "gen_temperature", "gen_policy_change", "wall_time", "lr"):
        assert len(h[key]) == 100, key
    assert h["lr"][0] == 0.05 and h["lr"][-1] < 0.01                   # the callback's schedule ran
    # first the discriminator tells the uniform generator from the expert; at the end it is
    # confused (loss 2 log 2), and f is an advantage: its soft value -- the generator's
    # objective E[sum_t gamma^t (f - log pi)] -- is ~0
    assert h["disc_acc_expert"][0] > 0.9 and h["disc_loss"][0] < 1.3
    assert abs(np.mean(h["disc_loss"][-10:]) - 2 * np.log(2)) < 0.01
    assert abs(np.mean(h["gen_objective"][-10:])) < 0.1
    assert h["gen_objective"][0] > 1.0
    assert np.all(np.array(h["gen_temperature"]) == 1.0)


def test_trained_net_checkpoint_round_trip(tmp_path):
    *_, gen, net, _ = _run(True)
    save_reward_net(tmp_path / "airl.safetensors", net)
    back = load_reward_net(tmp_path / "airl.safetensors")
    assert np.array_equal(gen.state_values(back.reward_test), gen.state_values(net.g))
    assert np.array_equal(gen.expected_reward(back.f), gen.expected_reward(net.f))


# ----------------------------------------------------------------- check 2: checkerboard
def test_f_to_g_h_null_space_is_one_dimensional_only_when_decomposable():
    """Lemma 4.1 in linear algebra: (g, h) -> f on the feasible transitions loses only
    a constant (g + (1 - gamma) c, h + c) on the decomposable grid, and one more
    direction per extra linked class (the two colours) on the checkerboard."""
    for decomposable, null_dim in ((True, 1), (False, 2)):
        gen = TabularSoftGenerator(_task(decomposable).mdp, episode_length=LENGTH)
        rows, s_next, _ = gen._support
        s = rows // gen.n_actions
        J = np.zeros((len(rows), 2 * S))
        J[np.arange(len(rows)), s] += 1.0                  # g(s)
        J[np.arange(len(rows)), S + s_next] += GAMMA       # + gamma h(s')
        J[np.arange(len(rows)), S + s] -= 1.0              # - h(s)
        assert 2 * S - np.linalg.matrix_rank(J) == null_dim


def test_airl_checkerboard_recovers_f_but_g_only_up_to_a_colour_offset():
    task, expert, trajs, gen, net, _ = _run(False)
    mae, corr, f0 = _advantage_fit(expert, trajs, gen, net)
    assert mae < 0.08 and corr > 0.99                     # f is as good as on the decomposable grid
    g = gen.state_values(net.g)
    # g - r is constant on each colour: removing the two colour means recovers r
    assert epic_distance(_minus_colour_means(g, task.reward), task.reward, mdp=task.mdp) < 0.1
    # ... and the offset between the colours is not identified by the data: an f-equivalent
    # start (h shifted by k = 1 on black cells) trains to the same f at every step, but its g
    # is off by k (1 + gamma) = 1.9 between the colours, far from r in EPIC.
    task_s, _, _, gen_s, net_s, _ = _run(False, h_shift=1.0)
    assert np.allclose(gen_s.expected_reward(net_s.f), f0, atol=1e-6)
    g_s = gen_s.state_values(net_s.g)
    assert _colour_offset(g_s, task.reward) - _colour_offset(g, task.reward) == pytest.approx(1 + GAMMA, abs=1e-6)
    assert epic_distance(g_s, task.reward, mdp=task.mdp) > 0.2
    # on the decomposable grid no such freedom exists (its null space is the constant only)


# ----------------------------------------------------------------- generator reward option
def test_generator_reward_f_alone_needs_the_learners_entropy_bonus():
    # "f" with an entropy bonus of weight 1 in the learner is the same algorithm as the default
    *_, gen_a, _, res_a = _train(True, iterations=8, generator_reward="f_minus_log_pi")
    *_, gen_b, _, res_b = _train(True, iterations=8, generator_reward="f", entropy_coef=1.0)
    assert np.allclose(gen_a.policy, gen_b.policy, atol=1e-9)
    assert np.allclose(res_a.history["disc_loss"], res_b.history["disc_loss"], atol=1e-9)
    # "f" with an unregularised learner: the generator is greedy and cannot match the soft expert
    task, expert, trajs, gen_c, net_c, res_c = _train(True, iterations=40, generator_reward="f")
    assert np.all(np.array(res_c.history["gen_temperature"]) == 0.0)      # hard value iteration steps
    assert np.abs(gen_c.policy - expert.policy).max() > 0.3
    mae, _, _ = _advantage_fit(expert, trajs, gen_c, net_c)
    assert mae > 0.2                                      # measured ~0.65 (vs 0.02-0.03 by default)


def test_airl_argument_checks():
    task = _task(True)
    gen = TabularSoftGenerator(task.mdp, episode_length=LENGTH, seed=0)
    demos = gen.sample(3)
    net = ShapedRewardNet(TabularStateFn(S), TabularStateFn(S), GAMMA)
    with pytest.raises(ValueError, match="generator_reward"):
        AIRL(demos, gen, net, generator_reward="log_d")
    with pytest.raises(ValueError, match="discount"):
        AIRL(demos, gen, ShapedRewardNet(TabularStateFn(S), TabularStateFn(S), 0.5))
    with pytest.raises(TypeError, match="ShapedRewardNet"):
        AIRL(demos, gen, TabularStateFn(S))
    with pytest.raises(ValueError, match="fixed-length"):
        AIRL(TabularSoftGenerator(task.mdp, episode_length=5).sample(2), gen, net)
    with pytest.raises(ValueError, match="full batches"):
        AIRL(demos, gen, net, batch_size=8, deduplicate=True)


def test_airl_minibatches_and_state_action_g_run():
    task = _task(True)
    gen = TabularSoftGenerator(task.mdp, episode_length=LENGTH, seed=0)
    demos = gen.sample(50)
    net = ShapedRewardNet(TabularStateActionFn(S, task.n_actions), TabularStateFn(S), GAMMA)
    res = AIRL(demos, gen, net, batch_size=64, disc_steps=3).train(3)
    assert res.iterations == 3 and np.isfinite(res.history["disc_loss"]).all()
    assert gen.reward_table(net).shape == (S, task.n_actions)       # state-action reward_test


def test_callback_can_stop_training():
    task = _task(True)
    gen = TabularSoftGenerator(task.mdp, episode_length=LENGTH, seed=0)
    algo = AIRL(gen.sample(20), gen, ShapedRewardNet(TabularStateFn(S), TabularStateFn(S), GAMMA))
    res = algo.train(50, callback=lambda it, a, h: it >= 4)
    assert res.iterations == 4 and len(res.history["disc_loss"]) == 4


# ----------------------------------------------------------------- the generator interface
def test_tabular_soft_generator_interface():
    task = _task(True)
    mdp = task.mdp
    gen = TabularSoftGenerator(mdp, episode_length=LENGTH, seed=3)
    assert isinstance(gen, Generator)
    roll = gen.sample(7)
    assert roll.acts.shape == (7, LENGTH) and roll.obs.dtype == torch.long and roll.states.shape == (7, LENGTH + 1)
    assert not roll.dones.any()                            # fixed length: truncated, not terminated
    assert torch.equal(roll.next_obs[:, :-1], roll.obs[:, 1:])
    assert np.allclose(roll.log_probs.numpy(), -np.log(task.n_actions))   # uniform start policy
    # improve with log_pi_coef = 1 is soft VI on the reward; the table matches the MDP's reward
    reward = GeneratorReward(lambda o, a, o2, d: torch.as_tensor(task.reward)[o], 1.0)
    assert np.allclose(gen.expected_reward(reward), mdp.expected_reward(task.reward))
    gen.improve(reward)
    assert np.allclose(gen.policy, soft_value_iteration(mdp, task.reward).policy)
    assert torch.allclose(gen.log_prob(roll), torch.as_tensor(np.log(gen.policy[roll.states[:, :-1], roll.acts])))
    # temperature 0 (no entropy anywhere): the greedy policy of hard value iteration
    gen0 = TabularSoftGenerator(mdp, episode_length=LENGTH)
    gen0.improve(GeneratorReward(reward.fn, 0.0))
    assert np.allclose(gen0.policy, hard_value_iteration(mdp, task.reward)[1])
    # temperature 2: soft VI on r / 2; a half step mixes policies
    gen2 = TabularSoftGenerator(mdp, episode_length=LENGTH, entropy_coef=1.0, step_size=0.5)
    gen2.improve(reward)
    soft2 = soft_value_iteration(mdp, task.reward / 2).policy
    assert np.allclose(gen2.policy, 0.5 * soft2 + 0.5 / task.n_actions)


def test_tabular_generator_finite_horizon_and_features():
    task = gridworld(3, 3, reward=np.arange(9.0) / 9, horizon=4, discount=1.0)
    feats = np.eye(9)[:, :5] * 2.0
    gen = TabularSoftGenerator(task.mdp, features=feats, seed=0)
    assert gen.length == 4 and gen.policy.shape == (4, 9, 5)
    gen.improve(GeneratorReward(lambda o, a, o2, d: o.sum(-1), 1.0))
    roll = gen.sample(5)
    assert roll.obs.dtype == torch.float64 and roll.obs.shape == (5, 4, 5)
    t = np.arange(4)[None, :]
    lp = np.log(gen.policy[t, roll.states[:, :-1].numpy(), roll.acts.numpy()])
    assert np.allclose(roll.log_probs.numpy(), lp)         # time-indexed log pi_t(a|s)
    with pytest.raises(ValueError, match="episode_length"):
        TabularSoftGenerator(_task(True).mdp)
    with pytest.raises(ValueError, match="exceeds"):
        TabularSoftGenerator(task.mdp, episode_length=5)


def test_transitions_unique_keeps_weighted_means():
    task = _task(True)
    gen = TabularSoftGenerator(task.mdp, episode_length=LENGTH, seed=0)
    t = gen.sample(200).transitions()
    u = t.unique()
    assert len(u) < len(t) / 10 and float(u.weights.sum()) == len(t)
    x = torch.as_tensor(np.random.default_rng(0).standard_normal(S))
    val = lambda tr: x[tr.obs] + 0.5 * x[tr.next_obs] + tr.acts            # noqa: E731
    assert torch.allclose((val(u) * u.weights).sum() / u.weights.sum(), val(t).mean())
    key = lambda tr: set(zip(tr.obs.tolist(), tr.acts.tolist(), tr.next_obs.tolist()))  # noqa: E731
    assert key(u) == key(t)


def test_rollouts_helpers():
    trajs = sample_trajectories(_task(True).mdp, np.full((S, 5), 0.2), 4, 0, length=3)
    roll = rollouts_from_trajectories(trajs)
    assert roll.log_probs is None and len(roll) == 4 and roll.length == 3
    assert len(roll[[0, 2]]) == 2 and roll[1].states.shape == (1, 4)
    x = torch.ones(4, 3, dtype=torch.float64)
    assert torch.allclose(roll.discounted_sum(x, 0.5), torch.full((4,), 1.75, dtype=torch.float64))
    assert torch.equal(roll.transitions().timesteps, torch.arange(3).repeat(4))
    with pytest.raises(ValueError, match="leading shape"):
        Rollouts(roll.obs, roll.acts, roll.next_obs[:, :2], roll.dones)
