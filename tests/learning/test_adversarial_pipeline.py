"""adversarial_pipeline.learn_adversarial on a gymnasium task (no grid): every algorithm gives
a NetRewardModel whose id hashes the net, and writes the net and the generator's policy."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("seals")
pytest.importorskip("stable_baselines3")

ENV, H = "seals/Swimmer-v1", 20


def _random_transitions(n_episodes=3):
    from mce_irl_ros.tasks.gym_task import GymTaskEnv

    env = GymTaskEnv(ENV, episode_length=H)
    rng = np.random.default_rng(0)
    rows = {k: [] for k in ("state", "raw_action", "next_state", "episode_id", "step")}
    for e in range(n_episodes):
        o, _ = env.reset(seed=e)
        for t in range(H):
            a = rng.uniform(-1, 1, 2)
            o2, *_ = env.step(a)
            for k, v in zip(rows, (o, a, o2, e, t)):
                rows[k].append(v)
            o = o2
    return {k: np.asarray(v) for k, v in rows.items()}


@pytest.mark.parametrize("algorithm", ["airl", "gcl", "gan_gcl"])
def test_gym_task_learn_gives_the_net_as_the_reward(algorithm, tmp_path):
    import torch

    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap
    from mce_irl_ros.learning.sb3.generator import load_policy

    cfg = ap.AdversarialConfig(iterations=2, gen_episodes=2, n_envs=2, disc_batch_size=32, seed=0,
                               normalize_obs=True)
    net_file, pol_file = tmp_path / "r.net.safetensors", tmp_path / "r.policy.safetensors"
    res = ap.learn_adversarial(algorithm, _random_transitions(), horizon=H,
                               env_fn=ap.gym_task_env_factory(ENV, H), config=cfg, task_name=ENV,
                               net_output=str(net_file), policy_output=str(pol_file))
    m = res.model
    assert isinstance(m, ap.NetRewardModel)
    assert (m.algorithm, m.task, m.obs_dim, m.horizon, m.net_file) == (algorithm, ENV, 10, H, str(net_file))
    assert m.metadata["iterations"] == 2 and m.metadata["env_steps"] == 2 * 2 * H
    # the id's hash part is the net's parameters: the same net gives it again, a changed one not
    again = ap.NetRewardModel.from_net(res.run.net, algorithm=algorithm, task=ENV, obs_dim=10, horizon=H)
    assert again.reward_model_id.rsplit("-", 1)[1] == m.reward_model_id.rsplit("-", 1)[1]
    with torch.no_grad():
        next(res.run.net.parameters()).add_(1.0)
    changed = ap.NetRewardModel.from_net(res.run.net, algorithm=algorithm, task=ENV, obs_dim=10, horizon=H)
    assert changed.reward_model_id.rsplit("-", 1)[1] != m.reward_model_id.rsplit("-", 1)[1]
    net = load_reward_net(net_file)
    x = torch.as_tensor(np.random.default_rng(1).normal(size=(4, 10)))
    with torch.no_grad():
        assert net.reward_test(x).shape == (4,)
    actor = load_policy(pol_file, seed=0)
    assert actor.act(np.zeros((3, 10))).shape == (3, 2)
    assert actor.cfg["metadata"]["reward_model_id"] == m.reward_model_id


def test_reward_obs_exclude_hides_columns_from_g_not_from_h(tmp_path):
    import torch

    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap

    cfg = ap.AdversarialConfig(iterations=1, gen_episodes=2, n_envs=2, disc_batch_size=32, seed=0,
                               normalize_obs=True, reward_obs_exclude=[1, 0, 0])
    assert cfg.reward_obs_exclude == (0, 1)
    assert ap.reward_columns(cfg, 10) == tuple(range(2, 10))
    assert ap.reward_columns(ap.AdversarialConfig(), 10) is None
    assert ap.reward_columns(ap.AdversarialConfig(reward_obs_indices=[0, 1]), 10) == (0, 1)
    with pytest.raises(ValueError, match=r"column\(s\) \[10, 12\] are not in \[0, 10\)"):
        ap.reward_columns(ap.AdversarialConfig(reward_obs_exclude=[12, 3, 10]), 10)
    with pytest.raises(ValueError, match="excludes all 2 observation columns"):
        ap.reward_columns(ap.AdversarialConfig(reward_obs_exclude=[0, 1]), 2)
    with pytest.raises(ValueError, match="indices >= 0"):
        ap.AdversarialConfig(reward_obs_exclude=[-1])
    with pytest.raises(ValueError, match="not both"):
        ap.AdversarialConfig(reward_obs_exclude=[0], reward_obs_indices=[1, 2])
    net_file = tmp_path / "r.net.safetensors"
    ap.learn_adversarial("airl", _random_transitions(), horizon=H, env_fn=ap.gym_task_env_factory(ENV, H),
                         config=cfg, task_name=ENV, net_output=str(net_file),
                         policy_output=str(tmp_path / "r.policy.safetensors"))
    net = load_reward_net(net_file)          # the saved net keeps its columns
    s = torch.as_tensor(np.random.default_rng(1).normal(size=(8, 10)))
    moved = s.clone()
    moved[:, :2] += 3.0
    with torch.no_grad():
        assert torch.allclose(net.g(s), net.g(moved))
        assert not torch.allclose(net.h(s), net.h(moved))
    # an exclusion outside the task's observations is refused when the run is built
    with pytest.raises(ValueError, match=r"column\(s\) \[10\]"):
        ap.learn_adversarial("airl", _random_transitions(), horizon=H, env_fn=ap.gym_task_env_factory(ENV, H),
                             config=ap.AdversarialConfig(iterations=1, gen_episodes=2, n_envs=2,
                                                         reward_obs_exclude=[10]), task_name=ENV)


def _assert_published_mean(res, net_file, members, states, x):
    """``res.net`` and the file ``net_file`` are the mean of ``members`` standardised on ``states``
    (checked at ``x``); returns that mean."""
    import torch

    from mce_irl_ros.core.reward_nets import MeanRewardNet
    from mce_irl_ros.io.reward_nets import load_reward_net

    want = MeanRewardNet.standardised(members, states)
    published = load_reward_net(net_file)
    assert isinstance(res.net, MeanRewardNet) and isinstance(published, MeanRewardNet)
    with torch.no_grad():
        np.testing.assert_allclose(published.reward_test(x).numpy(), want.reward_test(x).numpy(), rtol=1e-10)
        np.testing.assert_allclose(res.net.reward_test(x).numpy(), want.reward_test(x).numpy(), rtol=1e-10)
    return want


def test_snapshots_and_their_standardised_mean_become_the_published_reward(tmp_path):
    import torch

    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap

    def learn(iterations, **kw):
        cfg = ap.AdversarialConfig(iterations=iterations, gen_episodes=2, n_envs=2, disc_batch_size=32,
                                   seed=0, normalize_obs=True)
        return ap.learn_adversarial("airl", kw.pop("arrays", demos), horizon=H,
                                    env_fn=ap.gym_task_env_factory(ENV, H), config=cfg, task_name=ENV, **kw)

    demos = _random_transitions()
    net_file, ck = tmp_path / "r.net.safetensors", tmp_path / "ck.safetensors"
    res = learn(3, net_output=str(net_file), snapshot_at=[2, 1], reward_mean=True, checkpoint=str(ck))
    snaps = [str(tmp_path / f"r.net.it{i}.safetensors") for i in (1, 2, 3)]
    assert res.snapshot_paths == snaps and res.model.metadata["snapshots"]["iterations"] == [1, 2, 3]
    members = [load_reward_net(p) for p in snaps]
    x = torch.as_tensor(np.random.default_rng(1).normal(size=(5, 10)))
    with torch.no_grad():
        np.testing.assert_array_equal(members[-1].reward_test(x).numpy(), res.run.net.reward_test(x).numpy())
        assert not torch.allclose(members[0].reward_test(x), members[1].reward_test(x))   # snapshots differ
    # the published net (res.net, and the file net_output) is their mean, standardised on the
    # demonstrations' states
    want = _assert_published_mean(res, net_file, members, demos["state"], x)
    assert res.model.metadata["snapshots"]["scale"] == pytest.approx(want.scale.tolist(), rel=1e-10)
    again = ap.NetRewardModel.from_net(load_reward_net(net_file), algorithm="airl", task=ENV, obs_dim=10, horizon=H)
    assert again.reward_model_id.rsplit("-", 1)[1] == res.model.reward_model_id.rsplit("-", 1)[1]

    # resumed past its snapshots: they come from the files the first run wrote
    longer = learn(4, net_output=str(net_file), snapshot_at=[1, 2, 3], reward_mean=True, checkpoint=str(ck),
                   resume=True)
    assert longer.resumed_from == 3 and len(longer.net.members) == 4
    # ... and a snapshot the run never saved, or one of other demonstrations, is refused by name
    (tmp_path / "r.net.it2.safetensors").unlink()
    with pytest.raises(ValueError, match=r"r\.net\.it2\.safetensors is missing"):
        learn(4, net_output=str(net_file), snapshot_at=[1, 2], reward_mean=True, checkpoint=str(ck), resume=True)
    other = {k: v.copy() for k, v in demos.items()}
    other["state"] = other["state"] + 1.0
    learn(2, arrays=other, net_output=str(tmp_path / "o.net.safetensors"), snapshot_at=[1])
    (tmp_path / "o.net.it1.safetensors").replace(tmp_path / "r.net.it1.safetensors")
    with pytest.raises(ValueError, match=r"r\.net\.it1\.safetensors is of another run"):
        learn(4, net_output=str(net_file), snapshot_at=[1], reward_mean=True, checkpoint=str(ck), resume=True)
    # bad points are refused before anything runs
    for bad, msg in (([3], r"3 is not an iteration in \[1, 3\)"), ([1, 1], "repeated"), ([], "needs snapshot_at"),
                     ([True], "True is not an iteration")):
        with pytest.raises(ValueError, match=msg):
            learn(3, net_output=str(net_file), snapshot_at=bad, reward_mean=True)
    with pytest.raises(ValueError, match="needs net_output"):
        learn(3, snapshot_at=[1])


def test_the_mean_of_several_seeds_runs_becomes_the_published_reward(tmp_path):
    import torch

    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap

    demos = _random_transitions()
    cfg = ap.AdversarialConfig(iterations=2, gen_episodes=2, n_envs=2, disc_batch_size=32, seed=0,
                               normalize_obs=True)
    kw = dict(horizon=H, env_fn=ap.gym_task_env_factory(ENV, H), config=cfg, task_name=ENV)
    net_file, ck = tmp_path / "r.net.safetensors", tmp_path / "ck.safetensors"
    seen = []
    res = ap.learn_adversarial_seeds("airl", demos, seeds=[3, 5], net_output=str(net_file), checkpoint=str(ck),
                                     policy_output=str(tmp_path / "r.policy.safetensors"),
                                     progress=lambda s, it, last: seen.append((s, it)), **kw)
    files = [str(tmp_path / f"r.net.seed{s}.safetensors") for s in (3, 5)]
    assert res.member_paths == files and seen == [(3, 1), (3, 2), (5, 1), (5, 2)]
    for s in (3, 5):   # each run keeps its own policy and checkpoint
        assert (tmp_path / f"r.policy.seed{s}.safetensors").exists() and (tmp_path / f"ck.seed{s}.safetensors").exists()
    assert not (tmp_path / "r.policy.safetensors").exists() and not ck.exists()
    # a member is the run of its seed alone, bit for bit; the two seeds' rewards differ
    alone = ap.learn_adversarial("airl", demos, **dict(kw, config=dataclasses.replace(cfg, seed=5)))
    members = [load_reward_net(f) for f in files]
    x = torch.as_tensor(np.random.default_rng(1).normal(size=(6, 10)))
    with torch.no_grad():
        np.testing.assert_array_equal(members[1].reward_test(x).numpy(), alone.run.net.reward_test(x).numpy())
        assert not torch.allclose(members[0].reward_test(x), members[1].reward_test(x))
    # the published net (res.net and net_output) is their mean, standardised on the demonstrations' states
    want = _assert_published_mean(res, net_file, members, demos["state"], x)
    md = res.model.metadata
    assert md["seeds"] == [3, 5] and [m["net_file"] for m in md["members"]] == files
    assert md["env_steps"] == 2 * (2 * 2 * H) and md["scale"] == pytest.approx(want.scale.tolist(), rel=1e-10)

    # resumed: each run continues from its own checkpoint (finished: not trained again), same mean
    seen.clear()
    again = ap.learn_adversarial_seeds("airl", demos, seeds=[3, 5], net_output=str(net_file), checkpoint=str(ck),
                                       resume=True, progress=lambda s, it, last: seen.append((s, it)), **kw)
    assert again.resumed_from == 2 and seen == []
    with torch.no_grad():
        np.testing.assert_allclose(again.net.reward_test(x).numpy(), want.reward_test(x).numpy(), rtol=1e-10)
    # stopped during the first run: that run's result, no mean, net_output untouched
    other = tmp_path / "stopped.net.safetensors"
    cut = ap.learn_adversarial_seeds("airl", demos, seeds=[7, 8], net_output=str(other),
                                     should_stop=lambda: True, **kw)
    assert cut.net is None and cut.run.iteration < 2 and not other.exists()
    for bad, msg in (([4], "needs two or more"), ([4, 4], "repeated"), ([-1, 2], "-1 is not a seed"),
                     ([True, 2], "True is not a seed")):
        with pytest.raises(ValueError, match=msg):
            ap.learn_adversarial_seeds("airl", demos, seeds=bad, **kw)
    assert ap.seed_path("a/r.net.safetensors", 4) == "a/r.net.seed4.safetensors"
    assert ap.seed_path("c.png", 4) == "c.seed4.png" and ap.seed_path("", 4) == ""


def test_set_torch_threads_sets_the_count_and_refuses_a_negative_one():
    import torch

    from mce_irl_ros.learning import adversarial_pipeline as ap

    before = torch.get_num_threads()
    try:
        assert ap.set_torch_threads(1) == 1 == torch.get_num_threads()
        assert ap.set_torch_threads(0) == 1            # 0: torch's own setting, left as it is
        with pytest.raises(ValueError, match="torch threads must be >= 0"):
            ap.set_torch_threads(-1)
    finally:
        torch.set_num_threads(before)
