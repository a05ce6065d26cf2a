"""Reward nets of the dynamics-free algorithms (core/reward_nets.py): values, the
AIRL shaping f = g + gamma (1 - done) h' - h (eq. 129), and the mean net's file round trip
(the file format itself: tests/io/test_reward_nets.py)."""

import numpy as np
import pytest
import torch

from mce_irl_ros.core.reward_nets import (
    BasicRewardNet,
    MeanRewardNet,
    MLPStateActionFn,
    MLPStateFn,
    RunningNorm,
    ShapedRewardNet,
    TabularStateActionFn,
    TabularStateFn,
    numpy_shaped_reward,
    standardised_mean_reward,
)
from mce_irl_ros.io.reward_nets import load_reward_net, save_reward_net

torch.set_num_threads(1)


def _ids(*xs):
    return [torch.as_tensor(x, dtype=torch.long) for x in xs]


def test_tabular_functions_are_table_lookups():
    g = TabularStateFn(4)
    ga = TabularStateActionFn(4, 3)
    with torch.no_grad():
        g.table.copy_(torch.tensor([0.0, 1.0, 2.0, 3.0]))
        ga.table.copy_(torch.arange(12, dtype=torch.float64).reshape(4, 3))
    s, a = _ids([3, 0, 1], [2, 1, 0])
    assert g.table.dtype == torch.float64
    assert torch.equal(g(s), torch.tensor([3.0, 0.0, 1.0], dtype=torch.float64))
    assert torch.equal(g(s, a), g(s))                     # state functions ignore actions
    assert torch.equal(ga(s, a), torch.tensor([11.0, 1.0, 3.0], dtype=torch.float64))
    assert not g.uses_actions and ga.uses_actions


def test_tabular_input_validation():
    g = TabularStateFn(4)
    with pytest.raises(TypeError, match="integer ids"):
        g(torch.zeros(2))
    with pytest.raises(IndexError, match=r"\[0, 4\)"):
        g(torch.tensor([4]))
    with pytest.raises(ValueError, match="needs actions"):
        TabularStateActionFn(4, 2)(torch.tensor([0]))


def test_mlp_functions_shapes_and_action_encodings():
    torch.manual_seed(0)
    obs = torch.randn(5, 3, dtype=torch.float64)
    assert MLPStateFn(3, (8,))(obs).shape == (5,)
    disc = MLPStateActionFn(3, n_actions=4, hidden=(8,))
    out = disc(obs, torch.tensor([0, 1, 2, 3, 0]))
    assert out.shape == (5,) and out.dtype == torch.float64
    # one-hot: same observation, different discrete actions -> generally different values
    assert not torch.allclose(disc(obs[:1].repeat(4, 1), torch.arange(4)), out[:1].repeat(4))
    cont = MLPStateActionFn(3, act_dim=2, hidden=(8,))
    assert cont(obs, torch.randn(5, 2, dtype=torch.float64)).shape == (5,)
    with pytest.raises(ValueError, match="exactly one"):
        MLPStateActionFn(3)
    with pytest.raises(ValueError, match="activation"):
        MLPStateFn(3, activation="nope")


def test_shaped_net_f_g_h():
    gamma = 0.9
    net = ShapedRewardNet(TabularStateFn(3), TabularStateFn(3), gamma)
    with torch.no_grad():
        net.g.table.copy_(torch.tensor([1.0, 2.0, 3.0]))
        net.h.table.copy_(torch.tensor([10.0, 20.0, 30.0]))
    s, a, s2 = _ids([0, 1, 2], [0, 0, 0], [1, 2, 2])
    done = torch.tensor([False, False, True])
    f = net(s, a, s2, done)
    expected = torch.tensor([1 + gamma * 20 - 10, 2 + gamma * 30 - 20, 3 + 0.0 - 30], dtype=torch.float64)
    assert torch.allclose(f, expected)
    assert torch.allclose(net.f(s, a, s2), torch.tensor([1 + gamma * 20 - 10, 2 + gamma * 30 - 20,
                                                          3 + gamma * 30 - 30], dtype=torch.float64))
    assert torch.equal(net.reward_test(s), net.g(s))      # reward_test = g alone
    assert torch.equal(net.potential(s), net.h(s))
    assert net.state_only
    assert not ShapedRewardNet(TabularStateActionFn(3, 2), TabularStateFn(3), gamma).state_only
    with pytest.raises(ValueError, match="state only"):
        ShapedRewardNet(TabularStateFn(3), TabularStateActionFn(3, 2), gamma)
    basic = BasicRewardNet(TabularStateActionFn(3, 2))
    assert not basic.state_only and torch.equal(basic(s, a, s2, done), basic.reward_test(s, a))


def test_running_norm_pools_batches_exactly_and_forward_never_updates():
    torch.manual_seed(0)
    parts = [torch.randn(n, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 5 for n in (7, 1, 30)]
    norm = RunningNorm(3)
    x0 = torch.randn(4, 3, dtype=torch.float64)
    assert torch.allclose(norm(x0), x0)                     # identity before any update
    for x in parts:
        norm.update(x)
    allx = torch.cat(parts)
    assert float(norm.count) == 38
    torch.testing.assert_close(norm.mean, allx.mean(0), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(norm.var, allx.var(0, unbiased=False), rtol=1e-12, atol=1e-12)
    before = {k: v.clone() for k, v in norm.state_dict().items()}
    y = norm(allx)
    assert all(torch.equal(v, norm.state_dict()[k]) for k, v in before.items())
    torch.testing.assert_close(y.mean(0), torch.zeros(3, dtype=torch.float64), rtol=0, atol=1e-9)


def test_input_norm_makes_g_invariant_to_the_scale_of_each_input():
    """Same weights, inputs rescaled per column (a x + b): after updating each net's statistics
    on its own version of the same states, the two give the same values."""
    torch.manual_seed(2)
    a, b = torch.tensor([100.0, 0.3, 3.0]), torch.tensor([-5.0, 2.0, 0.0])   # var >> eps (1e-5)
    x = torch.randn(64, 3, dtype=torch.float64)
    f1, f2 = MLPStateFn(3, (8, 8), input_norm=True), MLPStateFn(3, (8, 8), input_norm=True)
    f2.net.load_state_dict(f1.net.state_dict())
    f1.update_input_norm(x)
    f2.update_input_norm(a * x + b)
    torch.testing.assert_close(f1(x), f2(a * x + b), rtol=1e-3, atol=1e-4)
    raw1, raw2 = MLPStateFn(3, (8, 8)), MLPStateFn(3, (8, 8))
    raw2.load_state_dict(raw1.state_dict())
    assert not torch.allclose(raw1(x), raw2(a * x + b))     # without it they differ
    assert "input_norm" not in raw1.config() and f1.config()["input_norm"] is True
    assert not ShapedRewardNet(raw1, raw2, 0.9).has_input_norm and ShapedRewardNet(f1, f2, 0.9).has_input_norm


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu", "silu"])
@pytest.mark.parametrize("norm, cols", [(False, None), (True, None), (True, [0, 2])])
def test_numpy_forward_is_the_torch_forward(activation, norm, cols):
    torch.manual_seed(3)
    fn = MLPStateFn(3, (8, 5), activation=activation, input_norm=norm, obs_indices=cols)
    x = torch.randn(40, 3, dtype=torch.float64) * torch.tensor([5.0, 0.1, 2.0], dtype=torch.float64) + 1.0
    fn.update_input_norm(x[:20])
    fast = fn.numpy_forward()
    with torch.no_grad():
        want = fn(x).numpy()
    np.testing.assert_allclose(fast(x.numpy()), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast(x.numpy()[:1]), want[:1], rtol=1e-12, atol=1e-12)   # one state
    # a snapshot: training the module afterwards leaves it as it was
    with torch.no_grad():
        fn.net[0].weight.add_(1.0)
        fn.update_input_norm(x * 3.0)
    np.testing.assert_allclose(fast(x.numpy()), want, rtol=1e-12, atol=1e-12)
    with torch.no_grad():
        assert not np.allclose(fn(x).numpy(), want)
    with pytest.raises(ValueError, match="4 columns, the net takes 3"):
        fast(np.zeros((2, 4)))


def test_numpy_shaped_reward_is_the_nets_whole_f():
    """``numpy_shaped_reward``: AIRL's f = g + gamma (1 - done) h' - h in numpy, what a PPO is
    retrained on with ``rescore --retrain-reward shaped``; the same numbers as the torch net's
    f with and without terminations, on input-normalised g and h."""
    torch.manual_seed(0)
    net = ShapedRewardNet(MLPStateFn(4, (6, 5), input_norm=True), MLPStateFn(4, (7,), input_norm=True), 0.9)
    net.update_input_norm(torch.randn(30, 4, dtype=torch.float64) * 2 + 1)
    rng = np.random.default_rng(1)
    s, s2 = rng.normal(size=(9, 4)), rng.normal(size=(9, 4))
    dones = np.arange(9) % 3 == 0
    fn = numpy_shaped_reward(net)
    assert fn.takes_next_obs
    with torch.no_grad():
        f_done = net.f(torch.as_tensor(s), None, torch.as_tensor(s2), torch.as_tensor(dones)).numpy()
        f_open = net.f(torch.as_tensor(s), None, torch.as_tensor(s2)).numpy()
        g, h, h2 = (m(torch.as_tensor(x)).numpy() for m, x in ((net.g, s), (net.h, s), (net.h, s2)))
    np.testing.assert_allclose(fn(s, s2, dones), f_done, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fn(s, s2), f_open, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fn(s, s2), g + 0.9 * h2 - h, rtol=1e-12, atol=1e-12)   # not g alone
    assert not np.allclose(fn(s, s2), g)
    # along one path the potential terms telescope: sum_t gamma^t (f_t - g_t) = gamma^T h(s_T) - h(s_0)
    path = rng.normal(size=(6, 4))
    disc = 0.9 ** np.arange(5)
    with torch.no_grad():
        h_path, g_path = net.h(torch.as_tensor(path)).numpy(), net.g(torch.as_tensor(path[:-1])).numpy()
    lhs = np.sum(disc * (fn(path[:-1], path[1:]) - g_path))
    assert lhs == pytest.approx(0.9 ** 5 * h_path[-1] - h_path[0], abs=1e-12)


def test_numpy_shaped_reward_refuses_nets_it_cannot_shape():
    with pytest.raises(ValueError, match="ShapedRewardNet.*BasicRewardNet"):
        numpy_shaped_reward(BasicRewardNet(MLPStateFn(4, (6,))))
    with pytest.raises(ValueError, match="g takes actions"):
        numpy_shaped_reward(ShapedRewardNet(MLPStateActionFn(4, act_dim=2), MLPStateFn(4, (6,)), 0.9))
    fn = numpy_shaped_reward(ShapedRewardNet(MLPStateFn(4, (6,)), MLPStateFn(4, (6,)), 0.9))
    with pytest.raises(ValueError, match=r"obs \(3, 4\) and next_obs \(2, 4\)"):
        fn(np.zeros((3, 4)), np.zeros((2, 4)))


def test_reward_test_numpy_of_each_net():
    from mce_irl_ros.learning.adversarial_pipeline import reward_test_fn

    torch.manual_seed(0)
    g, h = MLPStateFn(4, (6,), input_norm=True), MLPStateFn(4, (6,), input_norm=True)
    shaped = ShapedRewardNet(g, h, 0.9)
    shaped.update_input_norm(torch.randn(30, 4, dtype=torch.float64) * 2)
    x = np.random.default_rng(1).normal(size=(7, 4))
    with torch.no_grad():
        want = shaped.reward_test(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(shaped.reward_test_numpy()(x), want, rtol=1e-12, atol=1e-12)   # g, not f or h
    np.testing.assert_allclose(reward_test_fn(shaped)(x), want, rtol=1e-12, atol=1e-12)
    basic = BasicRewardNet(MLPStateFn(4, (6,)))
    with torch.no_grad():
        np.testing.assert_allclose(basic.reward_test_numpy()(x), basic.reward_test(torch.as_tensor(x)).numpy(),
                                   rtol=1e-12, atol=1e-12)
    # no numpy twin: tabular and state-action functions go through torch
    assert BasicRewardNet(TabularStateFn(5)).reward_test_numpy() is None
    sa = ShapedRewardNet(MLPStateActionFn(4, act_dim=2), MLPStateFn(4, (6,)), 0.9)
    assert sa.reward_test_numpy() is None


def test_standardised_mean_reward_weighs_each_reward_the_same_whatever_its_scale():
    rng = np.random.default_rng(3)
    states, probe = rng.normal(size=(200, 3)), rng.normal(size=(7, 3))
    f1 = lambda x: x[:, 0]                                  # noqa: E731
    f2 = lambda x: np.tanh(x[:, 1]) + x[:, 2] ** 2          # noqa: E731
    fn = standardised_mean_reward([f1, f2], states)
    z = lambda f, x: (f(x) - f(states).mean()) / f(states).std()   # noqa: E731
    assert fn(probe) == pytest.approx((z(f1, probe) + z(f2, probe)) / 2)
    # a snapshot 100 times larger (and shifted) weighs the same: the mean does not change
    big = standardised_mean_reward([lambda x: 100 * f1(x) + 5, f2], states)
    assert big(probe) == pytest.approx(fn(probe))
    assert np.mean(fn(states)) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="reward 1 is constant"):
        standardised_mean_reward([f1, lambda x: np.ones(len(x))], states)
    with pytest.raises(ValueError, match="no rewards"):
        standardised_mean_reward([], states)
    with pytest.raises(ValueError, match="states must be"):
        standardised_mean_reward([f1], states[:1])


def test_mean_reward_net_is_the_standardised_mean_of_its_members_and_round_trips(tmp_path):
    torch.manual_seed(0)
    members = [ShapedRewardNet(MLPStateFn(3, (5,)), MLPStateFn(3, (5,)), 0.9) for _ in range(3)]
    with torch.no_grad():                       # members of very different scale
        members[2].g.net[-1].weight.mul_(50.0)
    states, probe = np.random.default_rng(0).normal(size=(100, 3)), np.random.default_rng(1).normal(size=(6, 3))
    mean = MeanRewardNet.standardised(members, states)
    want = standardised_mean_reward([m.reward_test_numpy() for m in members], states)(probe)
    with torch.no_grad():
        got = mean.reward_test(torch.as_tensor(probe)).numpy()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mean.reward_test_numpy()(probe), want, rtol=1e-12, atol=1e-12)
    g_on_states = [m.reward_test_numpy()(states) for m in members]
    np.testing.assert_allclose(mean.scale.numpy(), [g.std() for g in g_on_states], rtol=1e-12)
    np.testing.assert_allclose(mean.shift.numpy(), [g.mean() for g in g_on_states], rtol=1e-12)
    assert mean.scale.numpy()[2] > 10 * mean.scale.numpy()[:2].max()      # the scaled-up member
    assert mean.state_only and torch.equal(mean(torch.as_tensor(probe)), mean.reward_test(torch.as_tensor(probe)))
    with torch.no_grad():                       # on the reference states: mean 0 (each member's is)
        assert abs(float(mean.reward_test(torch.as_tensor(states)).mean())) < 1e-12
    # one file holds the members and their statistics; it loads with no other input
    save_reward_net(tmp_path / "mean.safetensors", mean)
    back = load_reward_net(tmp_path / "mean.safetensors")
    assert isinstance(back, MeanRewardNet) and len(back.members) == 3
    with torch.no_grad():
        np.testing.assert_array_equal(back.reward_test(torch.as_tensor(probe)).numpy(), got)
    # a member without a numpy twin: the mean goes through torch
    tab = MeanRewardNet([BasicRewardNet(TabularStateFn(4))], [0.0], [1.0])
    assert tab.reward_test_numpy() is None
    with pytest.raises(ValueError, match="scales > 0"):
        MeanRewardNet(members[:1], [0.0], [0.0])
    with pytest.raises(ValueError, match="2 members, 1 shifts"):
        MeanRewardNet(members[:2], [0.0], [1.0])
    with pytest.raises(ValueError, match="at least one member"):
        MeanRewardNet([], [], [])
    flat = BasicRewardNet(MLPStateFn(3, (5,)))
    with torch.no_grad():
        flat.base.net[-1].weight.zero_()
    with pytest.raises(ValueError, match="reward 1 is constant"):
        MeanRewardNet.standardised([members[0], flat], states)
