"""learner node serving a saved reward net (``reward_net:=<file>``), no learning: a gymnasium
task's estimates from one run's net (the file's own id) and from ``reward_mean``'s output (a
``mean-`` id), the point mass's grid RewardModel and estimates from a net, and every unusable
file or combination refused at start-up with a message naming it (exit 2)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

pytest.importorskip("seals")

from mce_irl_ros.core.reward_nets import (
    BasicRewardNet,
    MLPStateActionFn,
    MLPStateFn,
    ShapedRewardNet,
)
from mce_irl_ros.io.bag import BagWriter
from mce_irl_ros.io.reward_nets import load_reward_net, save_reward_net
from mce_irl_ros.ros import conversions as conv
from tests.nodes._ros_helpers import (  # noqa: F401 (procs, ros_domain: fixtures)
    learner_endpoints,
    procs,
    ros_client,
    ros_domain,
    spin_until,
    wait_exit,
)

ENV, OBS = "seals/Swimmer-v1", 10


def _net(seed, dim=OBS):
    torch.manual_seed(seed)
    return ShapedRewardNet(MLPStateFn(dim, (8,)), MLPStateFn(dim, (8,)), 0.99)


def _save(path, net, **meta):
    save_reward_net(path, net, metadata=meta)
    return path


def _estimates_for(learner, states, *, timeout=60):
    """Publish one Transition per state to a running learner; the RewardEstimates (by step) and
    the RewardModels heard."""
    with ros_client("serve_client") as (node, ex):
        models, estimates, pub = learner_endpoints(node)
        assert spin_until(ex, lambda: "serving reward net" in learner.output
                          and pub.get_subscription_count() >= 1, timeout, [learner]), learner.output
        for k, s in enumerate(states):
            pub.publish(conv.transition_msg(3, k, s, [0.25, -0.5], s, stamp_ns=10 ** 9 + k,
                                            state_dim=len(s)))
        assert spin_until(ex, lambda: len(estimates) >= len(states), 30, [learner]), learner.output
        spin_until(ex, lambda: bool(models), 1.0)   # the point mass's latched grid model
    return sorted(estimates, key=lambda e: e.step), models


def _g(path, states):
    with torch.no_grad():
        return load_reward_net(path).reward_test(torch.as_tensor(states)).numpy()


def test_serves_a_runs_net_and_a_reward_mean_on_a_gym_task(procs, tmp_path):
    from mce_irl_ros.cli import reward_mean as rm

    rng = np.random.default_rng(1)
    runs = [_save(tmp_path / f"s{k}.net.safetensors", _net(k), reward_model_id=f"airl-20261218T000000Z-0000000{k}",
                  algorithm="airl", task=ENV, horizon="1000") for k in range(2)]
    bag = tmp_path / "demos"
    with BagWriter(bag) as w:
        w.add_topic("/transition", "mce_irl_interfaces/msg/Transition")
        for t, s in enumerate(rng.normal(size=(30, OBS))):
            w.write("/transition", conv.transition_msg(0, t, s, [0.0, 0.0], s, stamp_ns=t + 1, state_dim=OBS), t + 1)
    mean = tmp_path / "mean.net.safetensors"
    rm.write_mean([str(p) for p in runs], [str(bag)], str(mean), log=lambda *_: None)
    states = rng.normal(size=(4, OBS))

    for name, path in (("one", runs[1]), ("mean", mean)):
        lr = procs.start("learner", {"task": ENV, "reward_net": str(path), "executor": "single"},
                         name=f"serve_{name}")
        try:
            got, models = _estimates_for(lr, states)
        finally:
            lr.stop()
        assert [e.step for e in got] == [0, 1, 2, 3]
        np.testing.assert_allclose([e.reward for e in got], _g(path, states), rtol=1e-9, atol=1e-12)
        assert not models                                   # a gymnasium task: no grid
        s = lr.summary()
        assert s["reward_net"] == str(path) and s["learns"] == 0 and s["estimates_published"] == 4, s
        assert s["algorithm"] == ("airl" if name == "one" else "mean"), s
        ids = {e.reward_model_id for e in got}
        if name == "one":   # the run's own id, so its estimates match those made when it was learned
            assert ids == {"airl-20261218T000000Z-00000001"} == {s["reward_model_id"]}, (ids, s)
        else:               # a mean has no id of its own: mean-<time>-<8 hex of the file's sha256>
            import hashlib
            (rid,) = ids
            assert rid.startswith("mean-") and rid.endswith(hashlib.sha256(mean.read_bytes()).hexdigest()[:8]), rid
        assert "not learning" in lr.output and "learning (" not in lr.output, lr.output


def test_serves_a_net_on_the_point_mass_grid_and_estimates(procs, tmp_path):
    from mce_irl_ros.learning.adversarial_pipeline import grid_reward
    from mce_irl_ros.tasks.grid import default_discretiser

    path = _save(tmp_path / "pm.net.safetensors", _net(4, dim=conv.STATE_DIM), algorithm="airl",
                 task="point_mass_risky", reward_model_id="airl-20261218T000000Z-abcdef01")   # the default task's name
    lr = procs.start("learner", {"reward_net": str(path), "executor": "single"})
    states = np.array([[-0.5, 0.2, 0.0, 0.1], [0.7, -0.3, 0.05, 0.0]])
    try:
        got, models = _estimates_for(lr, states)
    finally:
        lr.stop()
    np.testing.assert_allclose([e.reward for e in got], _g(path, states), rtol=1e-9, atol=1e-12)
    assert len(models) == 1, lr.output
    m = conv.reward_model_from_msg(models[0])
    assert m.reward_model_id == "airl-20261218T000000Z-abcdef01" and m.algorithm == "airl"
    np.testing.assert_allclose(m.reward.reshape(-1), grid_reward(load_reward_net(path), default_discretiser()),
                               rtol=1e-12)
    assert all(math.isfinite(e.reward) for e in got)


def test_unusable_served_nets_are_refused_naming_the_file(procs, tmp_path):
    good = _save(tmp_path / "good.net.safetensors", _net(0), task=ENV)
    pm = _save(tmp_path / "pm.net.safetensors", _net(0, dim=conv.STATE_DIM), task="point_mass")
    small = _save(tmp_path / "small.net.safetensors", _net(0, dim=5))           # no task metadata
    sa = _save(tmp_path / "sa.net.safetensors", BasicRewardNet(MLPStateActionFn(OBS, act_dim=2, hidden=(8,))))
    pickled = tmp_path / "net.pt"
    pickled.write_bytes(b"\x80\x04\x95not a reward net")
    bag = tmp_path / "bag"
    bag.mkdir()
    base = {"task": ENV, "executor": "single"}
    cases = [
        ({"reward_net": str(tmp_path / "missing.safetensors")}, "missing.safetensors: no such file"),
        ({"reward_net": str(pickled)}, f"reward net {pickled}: not a saved reward net"),
        ({"reward_net": str(pm)}, "was learned for task 'point_mass' (its metadata), not 'seals/Swimmer-v1'"),
        ({"reward_net": str(small)}, "not a reward of this task's 10-element states"),
        ({"reward_net": str(sa)}, "its reward depends on the action"),
        ({"reward_net": str(good), "bags": [str(bag)]}, "learns nothing, but bags asked for learning"),
        ({"reward_net": str(good), "checkpoint": str(tmp_path / "ck.safetensors")},
         "learns nothing, but checkpoint asked for learning"),
    ]
    for i, (params, msg) in enumerate(cases):
        p = procs.start("learner", {**base, **params}, name=f"bad{i}")
        assert wait_exit(p, 60) == 2, p.output
        assert msg in p.output, p.output
