"""Helpers of bench/bench_airl.py, airl_rescore.py and airl_ppo.py that a number in docs/benchmarks.md
rests on (the tables and figures: tests/bench/test_airl_report.py).

* _airl_common's exported MLP rewards (how imitation's learned g(s) reaches the project's
  venv for `bench_airl.py rescore`): the reloaded net computes what torch computes with the
  same weights, and a file whose probe outputs disagree, or that names an unknown layer or
  misses an array, is refused with its name in the error.
* The retrain's PPO schedules (`lin_X`, the `vecnorm-lin` protocol) and the random policy's
  returns under a learned reward.
* `rescore --reuse`: earlier retrains of the same rewards and protocol are taken, only the
  missing ones run, and a file of another protocol or other rewards is refused.
* `--eval-at` snapshots: ours' reward saved as it was at each point, and `rescore --reward-at`
  retrains that snapshot, carries the generator's return measured there, and writes its own file.
* `rescore --retrain-reward shaped`: the retrain gets each step's real next state, and ours'
  checkpoints give AIRL's whole f; a reward without a potential is refused before any retrain.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench import _airl_common as common
from bench import airl_ppo, airl_report, airl_rescore
from tests.bench.airl_helpers import IM, OURS, _results

torch = pytest.importorskip("torch")


def _net_and_export(tmp_path, rng):
    """A torch (x - mean) / sqrt(var + eps) -> Linear -> Tanh -> Linear -> ReLU -> Linear net and its export."""
    mean, var, eps = rng.normal(size=5), rng.uniform(0.5, 2.0, size=5), 1e-5
    lin = [torch.nn.Linear(5, 8), torch.nn.Linear(8, 4), torch.nn.Linear(4, 1)]
    torch_net = torch.nn.Sequential(lin[0], torch.nn.Tanh(), lin[1], torch.nn.ReLU(), lin[2]).double()

    def torch_fn(x):
        x = (torch.as_tensor(x) - torch.as_tensor(mean)) / torch.sqrt(torch.as_tensor(var) + eps)
        with torch.no_grad():
            return torch_net(x).squeeze(1).numpy()

    layers = [{"kind": "norm", "eps": eps}, {"kind": "linear"}, {"kind": "tanh"}, {"kind": "linear"},
              {"kind": "relu"}, {"kind": "linear"}, {"kind": "squeeze"}]
    arrays = {"0.mean": mean, "0.var": var}
    for i, m in zip((1, 3, 5), lin):
        arrays[f"{i}.weight"] = m.weight.detach().double().numpy()
        arrays[f"{i}.bias"] = m.bias.detach().double().numpy()
    probe = rng.normal(size=(40, 5))
    path = tmp_path / "reward.npz"
    common.save_mlp_reward(path, layers, arrays, probe, torch_fn(probe), {"library": "test"})
    return path, layers, arrays, probe, torch_fn


def test_reloaded_reward_is_the_torch_net(tmp_path):
    rng = np.random.default_rng(0)
    path, *_, torch_fn = _net_and_export(tmp_path, rng)
    fn, meta = common.load_mlp_reward(path)
    assert meta["library"] == "test" and meta["probe_rel_err"] < 1e-12
    x = rng.normal(size=(100, 5)) * 3.0
    np.testing.assert_allclose(fn(x), torch_fn(x), rtol=1e-12, atol=1e-12)
    assert np.load(path, allow_pickle=False)["probe_x"].shape == (40, 5)   # no pickle needed to read it


def test_wrong_probe_outputs_unknown_layers_and_missing_arrays_are_refused(tmp_path):
    rng = np.random.default_rng(1)
    path, layers, arrays, probe, torch_fn = _net_and_export(tmp_path, rng)
    bad = tmp_path / "bad.npz"
    common.save_mlp_reward(bad, layers, arrays, probe, torch_fn(probe) + 0.01, {})
    with pytest.raises(ValueError, match=r"bad\.npz.*differs from the source library"):
        common.load_mlp_reward(bad)
    with pytest.raises(ValueError, match="kind 'softplus'"):
        common.save_mlp_reward(bad, layers + [{"kind": "softplus"}], arrays, probe, torch_fn(probe), {})
    del arrays["3.bias"]
    common.save_mlp_reward(bad, layers, arrays, probe, torch_fn(probe), {})
    with pytest.raises(ValueError, match=r"bad\.npz: layer 3 \(linear\) has no array 'bias'"):
        common.load_mlp_reward(bad)
    np.savez(bad, x=np.zeros(2))
    with pytest.raises(ValueError, match="not an exported reward"):
        common.load_mlp_reward(bad)









def test_rescore_reuse_takes_earlier_retrains_and_runs_only_the_missing_ones(tmp_path, monkeypatch):
    import json

    from bench import bench_airl

    results = tmp_path / "bench" / "results"
    results.mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "REPO", tmp_path)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    src = {"env": "seals/Hopper-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0, 1], "n_demos": 3,
           "demo_source": "test", "expert_return": 100.0, "random_return": 0.0, "config": {"n_eval": 50},
           "variants": {}}
    (results / "airl_seals_Hopper-v1_t.json").write_text(json.dumps(src))
    ref = "reference: PPO on the true reward (same retrain protocol)"
    calls = []

    def fake_unit(unit, args):
        _, seed, _, j = unit
        calls.append((seed, j))
        return {"true_return": 10.0 * seed + j, "true_return_std": 1.0, "wall_s": 2.0, "steps": 1000}

    monkeypatch.setattr(airl_rescore, "_retrain_unit", fake_unit)
    base = ["rescore", "--env", "seals/Hopper-v1", "--tag", "t", "--seeds", "0", "1", "--skip", "ours_state",
            "imitation", "--retrain-recipe", "vecnorm", "--retrain-steps", "1000"]
    k1 = tmp_path / "k1.json"
    assert bench_airl.main(base + ["--out", str(k1)]) == 0                 # K = 1: j = 0 of both seeds
    assert calls == [(0, 0), (1, 0)]
    # an older K = 2 file that kept only the returns; its j = 0 of seed 1 loses to k1.json's (first file)
    old = json.loads(k1.read_text())
    old["variants"][ref] = [{"seed": 1, "retrain": {"true_return": 0.0, "per_retrain": [-5.0, 5.0], "steps": 1000,
                                                    "n_retrains": 2}}]
    k2 = tmp_path / "k2_old.json"
    k2.write_text(json.dumps(old))
    calls.clear()
    k3 = tmp_path / "k3.json"
    assert bench_airl.main(base + ["--retrain-seeds", "3", "--reuse", str(k1), str(k2), "--out", str(k3)]) == 0
    assert sorted(calls) == [(0, 1), (0, 2), (1, 2)]                       # only what neither file had
    res = json.loads(k3.read_text())
    per = {r["seed"]: r["retrain"]["per_retrain"] for r in res["variants"][ref]}
    assert per == {0: [0.0, 1.0, 2.0], 1: [10.0, 5.0, 12.0]}
    seed1 = res["variants"][ref][1]["retrain"]
    assert [r.get("reused_from") for r in seed1["retrains"]] == [str(k1), str(k2), None]
    assert seed1["wall_s"] == 2.0 and res["reused_from"] == [str(k1), str(k2)]
    # all three now in one file: a K = 3 rescore reusing it runs nothing
    calls.clear()
    again = ["--retrain-seeds", "3", "--reuse", str(k3), "--out", str(tmp_path / "again.json")]
    assert bench_airl.main(base + again) == 0
    assert calls == []
    assert json.loads((tmp_path / "again.json").read_text())["variants"][ref][0]["retrain"]["per_retrain"] == [
        0.0, 1.0, 2.0]
    # K = 1 from the old-format file alone: its j = 0 record has the return only, and the table still prints
    calls.clear()
    assert bench_airl.main(base + ["--seeds", "1", "--reuse", str(k2), "--out", str(tmp_path / "k1_of_old.json")]) == 0
    assert calls == []
    one = json.loads((tmp_path / "k1_of_old.json").read_text())["variants"][ref][0]["retrain"]
    assert one["true_return"] == -5.0 and one["wall_s"] is None
    # another protocol, or other saved rewards, is refused with the file and the key
    with pytest.raises(SystemExit, match=r"k1.json: config retrain_recipe is 'vecnorm', this rescore's 'default'"):
        bench_airl.main([a if a != "vecnorm" else "default" for a in base] + ["--reuse", str(k1)])
    other = dict(old, rescored_from="bench/results/airl_seals_Hopper-v1_u.json")
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(SystemExit, match=r"other.json: it rescored 'bench/results/airl_seals_Hopper-v1_u.json'"):
        bench_airl.main(base + ["--reuse", str(tmp_path / "other.json")])


def test_rescore_keeps_what_the_airl_run_measured_beside_the_new_retrains(tmp_path, monkeypatch, capsys):
    import json

    from bench import bench_airl

    results = tmp_path / "bench" / "results"
    (results / "airl_seals_Swimmer-v1_t").mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "REPO", tmp_path)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    runs = [{"seed": s, "airl_wall_s": 1800.0 + s, "airl_env_steps": 1000, "generator_true_return": 90.0 + s,
             "retrain": None} for s in (0, 1)]
    src = {"env": "seals/Swimmer-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0, 1], "n_demos": 3,
           "demo_source": "test", "expert_return": 100.0, "random_return": 0.0, "config": {"n_eval": 50},
           "variants": {OURS: runs}}
    (results / "airl_seals_Swimmer-v1_t.json").write_text(json.dumps(src))
    for s in (0, 1):
        (results / "airl_seals_Swimmer-v1_t" / f"ours_airl_seed{s}.safetensors").write_bytes(b"")
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, *_: None)
    monkeypatch.setattr(airl_rescore, "_retrain_unit", lambda unit, args: {
        "true_return": 50.0, "true_return_std": 1.0, "wall_s": 600.0, "steps": 1000})
    out = tmp_path / "r.json"
    assert bench_airl.main(["rescore", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "1", "--skip", "true",
                            "imitation", "--retrain-steps", "1000", "--out", str(out)]) == 0
    (run,) = json.loads(out.read_text())["variants"][OURS]
    assert (run["seed"], run["airl_wall_s"], run["airl_env_steps"], run["generator_true_return"]) == (
        1, 1801.0, 1000, 91.0)
    assert run["retrain"]["true_return"] == 50.0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {OURS} |"))
    assert row.rstrip(" |").endswith("| 1801 | 600")       # the AIRL wall column is the run's, not n/a


def test_rescore_file_name_names_a_discount_other_than_the_recipes():
    from argparse import Namespace


    def suffix(recipe="vecnorm-lin", ppo=(), gamma=None, k=1):
        args = Namespace(env="seals/Swimmer-v1", retrain_recipe=recipe, retrain_ppo=list(ppo), retrain_gamma=gamma,
                         retrain_seeds=k)
        args.retrain_gamma = airl_ppo._retrain_ppo(args)["gamma"]     # as main() resolves it
        return airl_rescore.rescore_suffix(args)

    assert suffix() == "vecnorm-lin"                                    # the recipe's own 0.99
    assert suffix(gamma=0.99) == "vecnorm-lin"
    assert suffix(gamma=0.999, k=2) == "vecnorm-lin_g0.999_x2"          # not the 0.99 file's name
    assert suffix(ppo=["gamma=0.999"]) == "vecnorm-lin_gamma0.999"      # named once, by the override
    assert suffix(recipe="zoo") == "zoo"                                # the zoo recipe's own 0.9999
    assert suffix(recipe="zoo", gamma=0.99) == "zoo_g0.99"



def test_retrain_curve_evaluates_along_the_way_without_changing_the_run():
    """`rescore --retrain-eval-at`: the policy is evaluated at the asked step counts (true and
    learned return), and the run itself is the one without the curve (same final score), so a
    curve can be added to a retrain whose score is already in a table.  Point mass: 800 steps
    per PPO update, so 1500 and 3000 are taken at 1600 and 3200."""
    pytest.importorskip("stable_baselines3")
    reward = lambda obs: -np.linalg.norm(obs[:, :2] - 0.5, axis=1)  # noqa: E731
    kw = dict(n_eval=4, recipe=None)
    plain = common.retrain("point_mass", reward, 4000, 3, **kw)
    curved = common.retrain("point_mass", reward, 4000, 3, curve_at=[1500, 3000, 9000], n_curve=3, **kw)
    assert "curve" not in plain and "learned_return" not in plain
    assert curved["true_return"] == plain["true_return"] and curved["steps"] == plain["steps"] == 4000
    assert curved["learned_return"] < 0
    assert [c["steps"] for c in curved["curve"]] == [1600, 3200]   # 9000 is past the run's end
    for c in curved["curve"]:
        assert np.isfinite(c["true_return"]) and c["learned_return"] < 0   # the reward is negative everywhere
    true_curve = common.retrain("point_mass", None, 1600, 3, curve_at=[800], n_curve=2, **kw)["curve"]
    assert [c["steps"] for c in true_curve] == [800] and true_curve[0]["learned_return"] is None
    # progress: a line per tenth of the run passed (at the next update boundary) and per curve
    # point as it is taken; the run is still the same
    said = []
    told = common.retrain("point_mass", reward, 4000, 3, curve_at=[1500, 3000], n_curve=3, progress=said.append, **kw)
    assert told["true_return"] == plain["true_return"]
    assert [(p["steps"], "true_return" in p) for p in said] == [
        (800, False), (1600, False), (1600, True), (2400, False), (3200, False), (3200, True)]
    assert all(p["wall_s"] >= 0 for p in said)
    said.clear()
    again = common.retrain("point_mass", reward, 4000, 3, progress=said.append, **kw)
    assert again["true_return"] == plain["true_return"]
    assert [p["steps"] for p in said] == [800, 1600, 2400, 3200]


def test_retrain_measures_how_far_its_policy_is_from_the_demonstrations_states_without_changing_the_run():
    """`demo_states`: the retrained policy's evaluation states are compared with the
    demonstrations' (energy distance, no reward used), at the end and at each curve point,
    and the run is the one without it.  The point mass policy stays near the origin's box, so
    states shifted far away are farther than the policy's own states."""
    pytest.importorskip("stable_baselines3")
    reward = lambda obs: -np.linalg.norm(obs[:, :2] - 0.5, axis=1)  # noqa: E731
    kw = dict(n_eval=4, recipe=None, curve_at=[1500], n_curve=3)
    plain = common.retrain("point_mass", reward, 3200, 3, **kw)
    visited = []
    env_fn = common.make_env_fn("point_mass")
    common.rollout_returns(lambda o: np.zeros((len(o), 2)), env_fn, 4, 0, 50, states_out=visited)
    own = np.concatenate(visited)
    assert own.shape == (4 * 50, env_fn().observation_space.shape[0])
    near = common.retrain("point_mass", reward, 3200, 3, demo_states=own, **kw)
    far = common.retrain("point_mass", reward, 3200, 3, demo_states=own + 10.0, **kw)
    assert near["true_return"] == far["true_return"] == plain["true_return"]
    assert "demo_energy_distance" not in plain
    assert 0 <= near["demo_energy_distance"] < far["demo_energy_distance"]
    assert [c["steps"] for c in near["curve"]] == [1600]
    assert 0 <= near["curve"][0]["demo_energy_distance"] < far["curve"][0]["demo_energy_distance"]



def test_lin_schedules_decay_to_zero_and_bad_spellings_are_refused():
    assert common.schedule(3e-4) == 3e-4
    lin = common.schedule("lin_1e-3")
    assert lin(1.0) == pytest.approx(1e-3) and lin(0.25) == pytest.approx(2.5e-4) and lin(0.0) == 0.0
    assert lin(-0.2) == 0.0   # a run past its budget: never a negative learning rate
    for bad in ("lin_", "lin_x", "lin_-1", "exp_1e-3", "1e-3"):
        with pytest.raises(ValueError, match=r"clip_range .*expected a number or 'lin_X'"):
            common.schedule(bad, "clip_range")


def test_vecnorm_lin_retrain_decays_its_learning_rate_over_the_run():
    """`--retrain-recipe vecnorm-lin` is vecnorm with lr lin_1e-3: the last PPO update of the
    run uses learning rate 0 (SB3 counts the run's remaining fraction after each rollout; with
    vecnorm it stays 1e-3)."""
    pytest.importorskip("stable_baselines3")
    import argparse

    reward = lambda obs: -np.linalg.norm(obs[:, :2] - 0.5, axis=1)  # noqa: E731
    runs = {}
    for name in ("vecnorm", "vecnorm-lin"):
        args = argparse.Namespace(env="point_mass", retrain_recipe=name, retrain_ppo=[], retrain_gamma=None)
        recipe = airl_ppo._retrain_recipe(args)
        runs[name] = common.retrain("point_mass", reward, 4800, 3, n_eval=4, recipe=recipe,
                                    ppo_kwargs=airl_ppo._retrain_ppo(args))
    assert airl_ppo._retrain_recipe(args)["learning_rate"] == "lin_1e-3"
    assert runs["vecnorm"]["last_learning_rate"] == pytest.approx(1e-3)
    assert runs["vecnorm-lin"]["last_learning_rate"] == 0.0


def test_random_returns_under_a_learned_reward_are_the_plain_ones_plus_the_learned_sum():
    env_fn = common.make_env_fn("point_mass")
    reward = lambda obs: obs[:, 0] - 2.0 * obs[:, 1]  # noqa: E731
    plain = common.random_returns(env_fn, 3, 11, 20)
    true, learned = common.random_returns(env_fn, 3, 11, 20, state_reward=reward)
    np.testing.assert_array_equal(true, plain)
    assert learned.shape == (3,) and np.all(np.isfinite(learned)) and np.any(learned != 0)



def test_reward_obs_exclude_reaches_our_config_and_names_the_variant(tmp_path, monkeypatch):
    import argparse

    from bench import bench_airl

    monkeypatch.setattr(bench_airl, "RESULTS", tmp_path)

    args = argparse.Namespace(gen_episodes=4, n_envs=8, disc_steps=4, demo_batch_size=512, disc_lr=1e-3,
                              gen_lr=3e-4, hidden=[32, 32], discount=0.99, replay_episodes=0,
                              replay_fraction=None, potential_penalty=0.0, generator_reward="f",
                              reward_input_norm=True, reward_obs_exclude=[0])
    cfg = bench_airl.ours_config("seals/Swimmer-v1", args, 10, 3)
    assert (cfg.reward_obs_exclude, cfg.reward_obs_indices, cfg.seed) == ((0,), None, 3)
    one = _results([0], {OURS: [0.5]})
    one["config"]["reward_obs_exclude"] = [0]
    assert list(airl_report.label_variants(one)["variants"]) == [OURS + ", g without column 0"]
    both = _results([0], {OURS: [0.5]})
    both["config"].update(reward_input_norm=True, reward_obs_exclude=[0, 1])
    assert list(airl_report.label_variants(both)["variants"]) == [OURS + ", input norm, g without columns 0 1"]
    with pytest.raises(SystemExit, match=r"--reward-obs-exclude: reward_obs_exclude: column\(s\) \[10\]"):
        bench_airl.main(["--env", "seals/Swimmer-v1", "--reward-obs-exclude", "10", "--tag", "x", "--seeds", "0",
                         "--airl-steps", "4000", "--retrain-steps", "0", "--skip", "imitation"])
    assert list(tmp_path.iterdir()) == []          # refused before any work


class _FakeRun:
    """An AdversarialRun stand-in for run_ours: 250 generator env steps per iteration, a
    checkpoint file that holds the env steps it was saved at."""

    def __init__(self, *a, **k):
        self.env_steps, self.iteration = 0, 0
        self.history = {"disc_acc_expert": [0.6] * 8, "disc_acc_gen": [0.6] * 8}
        self.generator = type("G", (), {"evaluate": lambda g, n: {"mean": float(self.env_steps)}})()

    def train(self, progress):
        for it in range(4):
            self.env_steps += 250
            progress(it, it == 3)

    def save_checkpoint(self, path):
        Path(path).write_text(str(self.env_steps))

    def reward_test_fn(self):
        return lambda x: np.zeros(len(x))


def _fake_snapshot_run(tmp_path, monkeypatch):
    """run_ours with _FakeRun, 1000 steps, snapshots at 400 and 700, in a tmp results folder:
    (the bench module, the results folder, the work folder, ours' run record)."""
    from argparse import Namespace

    from bench import bench_airl
    from mce_irl_ros.learning import adversarial_pipeline

    results = tmp_path / "bench" / "results"
    work = results / "airl_seals_Swimmer-v1_t"
    work.mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "REPO", tmp_path)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    monkeypatch.setattr(bench_airl, "ours_config", lambda *a, **k: None)
    monkeypatch.setattr(adversarial_pipeline, "AdversarialRun", _FakeRun)
    args = Namespace(airl_steps=1000, gen_episodes=1, eval_at=[400, 700], n_eval_curve=1, n_eval=1,
                     save_dir=str(work), retrain_steps=0)
    return bench_airl, results, work, bench_airl.run_ours("seals/Swimmer-v1", None, 0, args, None)


def test_ours_saves_its_reward_at_each_eval_at_point_and_rescore_reward_at_scores_that_snapshot(
        tmp_path, monkeypatch, capsys):
    import json

    bench_airl, results, work, out = _fake_snapshot_run(tmp_path, monkeypatch)
    # each milestone's snapshot is the reward as it was when the generator passed it, not at the end
    assert {p.name: p.read_text() for p in work.iterdir()} == {
        "ours_airl_seed0.safetensors": "1000", "ours_airl_seed0_at400.safetensors": "500",
        "ours_airl_seed0_at700.safetensors": "750"}
    assert [(c["env_steps"], c.get("milestone")) for c in out["generator_curve"]] == [
        (500, 400), (750, 700), (1000, None)]

    src = {"env": "seals/Swimmer-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0], "n_demos": 3,
           "demo_source": "test", "expert_return": 1000.0, "random_return": 0.0, "config": {"n_eval": 1},
           "variants": {OURS: [out], IM: [{"seed": 0, "generator_true_return": 5.0, "retrain": None}]}}
    (results / "airl_seals_Swimmer-v1_t.json").write_text(json.dumps(src))
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, *_: None)
    retrained = []
    def one_file_unit(unit, args):
        (path,) = unit[2]                                   # one saved reward, not a mean
        retrained.append(Path(path).name)
        return {"true_return": 300.0, "true_return_std": 1.0, "wall_s": 60.0, "steps": 1000}
    monkeypatch.setattr(airl_rescore, "_retrain_unit", one_file_unit)
    cmd = ["rescore", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "0", "--skip", "true", "imitation",
           "--retrain-steps", "1000"]
    assert bench_airl.main(cmd + ["--reward-at", "700"]) == 0
    assert retrained == ["ours_airl_seed0_at700.safetensors"]
    res = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_at700_1000.json").read_text())
    assert (res["reward_at"], res["airl_steps"], res["snapshot_of_airl_steps"]) == (700, 700, 1000)
    (run,) = res["variants"][OURS]
    assert (run["generator_true_return"], run["airl_env_steps"]) == (750.0, 750)   # the generator there, not at the end
    assert "snapshot of a 1000-step run" in capsys.readouterr().out
    # the end-of-run rescore is another file, and pooling the two is refused (not the same rewards)
    assert bench_airl.main(cmd) == 0
    assert retrained[-1] == "ours_airl_seed0.safetensors"
    end = results / "airl_seals_Swimmer-v1_t_rescore_default_1000.json"
    assert json.loads(end.read_text())["variants"][OURS][0]["generator_true_return"] == 1000.0
    with pytest.raises(ValueError, match="at700: airl_steps is 700, end has 1000"):
        airl_report.pool_results([json.loads(end.read_text()), res], ["end", "at700"])
    with pytest.raises(SystemExit, match="seed 0 of airl_seals_Swimmer-v1_t.json has no snapshot there"):
        bench_airl.main(cmd + ["--reward-at", "600"])
    with pytest.raises(SystemExit, match="only ours saves mid-run rewards"):
        bench_airl.main([c for c in cmd if c != "imitation"] + ["--reward-at", "700"])


def test_rescore_reward_mean_of_retrains_the_mean_of_the_snapshots_and_names_it(tmp_path, monkeypatch, capsys):
    import json
    from argparse import Namespace

    bench_airl, results, work, out = _fake_snapshot_run(tmp_path, monkeypatch)
    src = {"env": "seals/Swimmer-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0], "n_demos": 3,
           "demo_source": "test", "expert_return": 1000.0, "random_return": 0.0, "config": {"n_eval": 1},
           "variants": {OURS: [out], IM: [{"seed": 0, "generator_true_return": 5.0, "retrain": None}]}}
    (results / "airl_seals_Swimmer-v1_t.json").write_text(json.dumps(src))
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, *_: None)
    real_unit, units = airl_rescore._retrain_unit, []
    monkeypatch.setattr(airl_rescore, "_retrain_unit", lambda unit, args: units.append(unit) or {
        "true_return": 300.0, "true_return_std": 1.0, "wall_s": 60.0, "steps": 1000})
    cmd = ["rescore", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "0", "--skip", "true", "imitation",
           "--retrain-steps", "1000"]
    assert bench_airl.main(cmd + ["--reward-mean-of", "1000", "700"]) == 0
    # the snapshot at 700 and the run's end (its final reward), in order
    assert [[Path(p).name for p in u[2]] for u in units] == [
        ["ours_airl_seed0_at700.safetensors", "ours_airl_seed0.safetensors"]]
    res = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_mean700-1000_1000.json").read_text())
    assert (res["reward_mean_of"], res["airl_steps"], res["snapshot_of_airl_steps"]) == ([700, 1000], 1000, 1000)
    assert res["variants"][OURS][0]["generator_true_return"] == 1000.0   # the generator at the last point
    assert "standardised mean of its snapshots at [700, 1000]" in capsys.readouterr().out
    assert bench_airl.main(cmd + ["--reward-mean-of", "400", "700"]) == 0
    res2 = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_mean400-700_1000.json").read_text())
    assert (res2["airl_steps"], res2["variants"][OURS][0]["generator_true_return"]) == (700, 750.0)
    assert bench_airl.main(cmd) == 0   # the end-of-run reward alone: the same budget, another reward
    end = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_1000.json").read_text())
    with pytest.raises(ValueError, match="mean: reward_mean_of is \\[700, 1000\\], end has None"):
        airl_report.pool_results([end, res], ["end", "mean"])
    for bad, msg in ((["--reward-mean-of", "700"], "two or more distinct"),
                     (["--reward-mean-of", "700", "700"], "two or more distinct"),
                     (["--reward-mean-of", "700", "2000"], "outside the run"),
                     (["--reward-mean-of", "400", "600"], "--reward-mean-of 600: seed 0 .* has no snapshot there"),
                     (["--reward-mean-of", "600", "700"], "ours_airl_seed0_at600.safetensors"),
                     (["--reward-mean-of", "400", "700", "--reward-at", "700"], "both given")):
        with pytest.raises(SystemExit, match=msg):
            bench_airl.main(cmd + bad)
    with pytest.raises(SystemExit, match="--reward-mean-of: only ours"):
        bench_airl.main([c for c in cmd if c != "imitation"] + ["--reward-mean-of", "400", "700"])
    assert len(units) == 3                                  # nothing ran for the refused ones

    # the worker loads each snapshot and retrains their standardised mean
    demos = tmp_path / "d"
    demos.mkdir()
    obs = np.random.default_rng(0).normal(size=(2, 6, 3))
    common.save_demos(demos / "demos.npz", obs, np.zeros((2, 5, 1)), np.zeros(2), "seals/Swimmer-v1", "test")
    fake = {"a.safetensors": lambda x: x[:, 0], "b.safetensors": lambda x: 10 * x[:, 1]}
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda p, *_: (fake[Path(p).name], None))
    got = {}
    monkeypatch.setattr(common, "retrain", lambda env, fn, *a, **k: got.update(
        fn=fn, demo_states=k["demo_states"], progress=k["progress"]) or {"true_return": 1.0})
    worker = Namespace(env="seals/Swimmer-v1", retrain_steps=10, n_eval=1, retrain_eval_at=[], retrain_ppo=[],
                       retrain_gamma=None, retrain_recipe="default")
    real_unit(("v", 0, (str(demos / "a.safetensors"), str(demos / "b.safetensors")), 0), worker)
    states = obs[:, :-1].reshape(-1, 3)
    assert got["demo_states"] == pytest.approx(states)
    from mce_irl_ros.core.reward_nets import standardised_mean_reward
    want = standardised_mean_reward([fake["a.safetensors"], fake["b.safetensors"]], states)
    assert got["fn"](obs[0]) == pytest.approx(want(obs[0]))
    real_unit(("v", 0, str(demos / "b.safetensors"), 0), worker)   # one file: that reward as it is
    assert got["fn"](obs[0]) == pytest.approx(10 * obs[0][:, 1])
    capsys.readouterr()
    got["progress"]({"steps": 5, "wall_s": 1.25, "true_return": 2.0})   # the worker's progress line
    assert json.loads(capsys.readouterr().out) == {"variant": "v", "seed": 0, "retrain": 0, "progress": "50%",
                                                   "steps": 5, "wall_s": 1.2, "true_return": 2.0}


def test_rescore_ensemble_retrains_the_mean_of_each_group_of_seeds_rewards(tmp_path, monkeypatch, capsys):
    import json

    from bench import bench_airl

    results = tmp_path / "bench" / "results"
    work = results / "airl_seals_Swimmer-v1_t"
    work.mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "REPO", tmp_path)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    runs = [{"seed": s, "airl_wall_s": 100.0 + s, "airl_env_steps": 1000, "generator_true_return": 10.0 * s,
             "generator_curve": [{"env_steps": 750, "milestone": 700, "generator_true_return": 5.0 * s,
                                  "airl_wall_s": 70.0}], "retrain": None} for s in range(4)]
    src = {"env": "seals/Swimmer-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0, 1, 2, 3], "n_demos": 3,
           "demo_source": "test", "expert_return": 100.0, "random_return": 0.0, "config": {"n_eval": 1},
           "variants": {OURS: runs}}
    (results / "airl_seals_Swimmer-v1_t.json").write_text(json.dumps(src))
    for s in range(4):
        for name in (f"ours_airl_seed{s}.safetensors", f"ours_airl_seed{s}_at700.safetensors"):
            (work / name).write_bytes(b"")
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, *_: None)
    units = []
    monkeypatch.setattr(airl_rescore, "_retrain_unit", lambda unit, args: units.append(unit) or {
        "true_return": 10.0 * unit[1] + unit[3], "true_return_std": 1.0, "wall_s": 60.0, "steps": 1000})
    cmd = ["rescore", "--env", "seals/Swimmer-v1", "--tag", "t", "--skip", "true", "imitation",
           "--retrain-steps", "1000"]
    # seeds 3 0 | 2 1: groups in the order given, each named (and its PPO seeded) by its first seed
    assert bench_airl.main(cmd + ["--seeds", "3", "0", "2", "1", "--ensemble", "2", "--reward-at", "700",
                                  "--retrain-seeds", "2"]) == 0
    files = {(u[1], u[3]): [Path(p).name for p in u[2]] for u in units}
    assert files == {(3, 0): ["ours_airl_seed3_at700.safetensors", "ours_airl_seed0_at700.safetensors"],
                     (3, 1): ["ours_airl_seed3_at700.safetensors", "ours_airl_seed0_at700.safetensors"],
                     (2, 0): ["ours_airl_seed2_at700.safetensors", "ours_airl_seed1_at700.safetensors"],
                     (2, 1): ["ours_airl_seed2_at700.safetensors", "ours_airl_seed1_at700.safetensors"]}
    out = results / "airl_seals_Swimmer-v1_t_rescore_default_x2_at700_ens2_1000.json"
    res = json.loads(out.read_text())
    assert (res["ensemble"], res["ensemble_groups"], res["seeds"]) == (2, [[3, 0], [2, 1]], [3, 2])
    by_seed = {r["seed"]: r for r in res["variants"][OURS]}
    assert by_seed[3]["ensemble_seeds"] == [3, 0]
    # the generators at the snapshot, their mean; what the group's reward cost: both runs' steps and wall
    assert by_seed[3]["member_generator_true_return"] == [15.0, 0.0]
    assert (by_seed[3]["generator_true_return"], by_seed[3]["airl_env_steps"], by_seed[3]["airl_wall_s"]) == (
        7.5, 1500, 140.0)
    assert by_seed[2]["retrain"]["per_retrain"] == [20.0, 21.0]
    assert "standardised mean of 2 AIRL seeds' rewards, groups [[3, 0], [2, 1]]" in capsys.readouterr().out
    # the mean of each member's snapshots: members x points, member by member
    units.clear()
    assert bench_airl.main(cmd + ["--seeds", "0", "1", "--ensemble", "2", "--reward-mean-of", "700", "1000"]) == 0
    assert [[Path(p).name for p in u[2]] for u in units] == [[
        "ours_airl_seed0_at700.safetensors", "ours_airl_seed0.safetensors",
        "ours_airl_seed1_at700.safetensors", "ours_airl_seed1.safetensors"]]
    # an ensemble does not pool with single-seed rewards of the same budget
    units.clear()
    assert bench_airl.main(cmd + ["--seeds", "0", "--reward-at", "700", "--out", str(tmp_path / "one.json")]) == 0
    with pytest.raises(ValueError, match="ens: ensemble is 2, one has None"):
        airl_report.pool_results([json.loads((tmp_path / "one.json").read_text()), res], ["one", "ens"])
    other = dict(res, ensemble_groups=[[5, 4]], variants={OURS: [dict(by_seed[3], seed=5)]})
    assert airl_report.pool_results([res, other], ["ens", "other"])["ensemble_groups"] == [[2, 1], [3, 0], [5, 4]]
    for bad, msg in ((["--seeds", "0", "1", "2", "--ensemble", "2"], "not distinct seeds in groups of 2"),
                     (["--seeds", "0", "0", "--ensemble", "2"], "not distinct seeds in groups of 2"),
                     (["--seeds", "0", "1", "--ensemble", "1"], "two or more AIRL seeds"),
                     (["--seeds", "0", "5", "--ensemble", "2"], "seeds \\[5\\] have no run")):
        with pytest.raises(SystemExit, match=msg):
            bench_airl.main(cmd + bad)
    with pytest.raises(SystemExit, match="--ensemble: ours' rewards only; add --skip imitation"):
        bench_airl.main([c for c in cmd if c != "imitation"] + ["--seeds", "0", "1", "--ensemble", "2"])
    assert units == [(OURS, 0, (str(work / "ours_airl_seed0_at700.safetensors"),), 0)]   # nothing ran for the refused




def test_diagnose_reports_how_far_below_the_experts_states_g_puts_a_random_policys(tmp_path, monkeypatch):
    import json

    from bench import bench_airl

    results = tmp_path / "bench" / "results"
    work = results / "airl_seals_Swimmer-v1_t"
    work.mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    obs = np.random.default_rng(0).normal(loc=3.0, size=(2, 11, 10))
    common.save_demos(work / "demos.npz", obs, np.zeros((2, 10, 2)), np.zeros(2), "seals/Swimmer-v1", "test")
    (work / "ours_airl_seed0.safetensors").write_bytes(b"")
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, *_: ((lambda S: S[:, 5]), None))
    monkeypatch.setitem(common.ENVS["seals/Swimmer-v1"], "length", 20)     # 10 random episodes of 20 steps
    assert bench_airl.main(["diagnose", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "0"]) == 0
    rows = {r["states"]: r for r in json.loads((results / "airl_seals_Swimmer-v1_t_diagnose.json").read_text())}
    expert = obs[:, :-1].reshape(-1, 10)[:, 5]
    assert rows["expert states"]["g_mean"] == pytest.approx(expert.mean())
    assert rows["expert states"]["g_std"] == pytest.approx(expert.std())
    rnd = rows["random-policy states"]
    assert rnd["gap_below_expert_sd"] == pytest.approx((expert.mean() - rnd["g_mean"]) / expert.std())
    assert rnd["gap_below_expert_sd"] > 1.0   # the expert's velocities here are around 3, a random policy's near 0


def test_export_net_writes_the_runs_rewards_as_servable_reward_net_files(tmp_path, monkeypatch):
    import torch
    from safetensors import safe_open

    from bench import bench_airl
    from mce_irl_ros.core.reward_nets import MLPStateFn, ShapedRewardNet
    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap

    results = tmp_path / "bench" / "results"
    work = results / "airl_seals_Swimmer-v1_t"
    work.mkdir(parents=True)
    monkeypatch.setattr(bench_airl, "RESULTS", results)
    nets = {}
    for seed in (3, 4):
        torch.manual_seed(seed)
        nets[f"ours_airl_seed{seed}_at500000.safetensors"] = ShapedRewardNet(MLPStateFn(10, (8,)),
                                                                             MLPStateFn(10, (8,)), 0.99)
        (work / f"ours_airl_seed{seed}_at500000.safetensors").write_bytes(b"")
    monkeypatch.setattr(ap.AdversarialRun, "reward_net_from_checkpoint",
                        staticmethod(lambda p: nets[Path(p).name].eval()))
    assert bench_airl.main(["export-net", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "3", "4",
                            "--reward-at", "500000"]) == 0
    x = torch.as_tensor(np.random.default_rng(0).normal(size=(5, 10)))
    for seed in (3, 4):
        out = work / f"ours_airl_seed{seed}_at500000.net.safetensors"
        with torch.no_grad():
            assert torch.equal(load_reward_net(out).reward_test(x), nets[out.name.replace(".net", "")].reward_test(x))
        with safe_open(str(out), framework="pt") as fh:
            meta = fh.metadata()
        assert meta["task"] == "seals/Swimmer-v1" and meta["horizon"] == "1000" and meta["algorithm"] == "airl"
        assert meta["checkpoint"] == f"ours_airl_seed{seed}_at500000.safetensors"
        served = ap.load_served_net(out, task="seals/Swimmer-v1", obs_dim=10)   # what learner reward_net:= loads
        assert served.reward_model_id == meta["reward_model_id"] and served.reward_model_id.startswith("airl-")
    with pytest.raises(SystemExit, match=r"export-net: no saved run .*ours_airl_seed5\.safetensors"):
        bench_airl.main(["export-net", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "5"])


def test_retrain_hands_a_reward_over_transitions_each_steps_real_next_state():
    """A reward over transitions (``takes_next_obs``: `rescore --retrain-reward shaped`) is
    called with the state an action was taken in, the state it led to and the termination
    flag, one env at a time: so each env's next state of one step is its state of the next,
    except where an episode ends. Point mass: 8 envs, 50 steps per episode."""
    pytest.importorskip("stable_baselines3")
    from mce_irl_ros.core.reward_nets import TransitionRewardFn

    calls = []

    def fn(obs, next_obs, dones):
        calls.append((obs.copy(), next_obs.copy(), np.asarray(dones).copy()))
        return -np.linalg.norm(next_obs[:, :2] - 0.5, axis=1)
    common.retrain("point_mass", TransitionRewardFn(fn), 800, 3, n_eval=2, recipe=None)
    assert len(calls) == 800 and all(o.shape == (1, 4) == n.shape for o, n, _ in calls)
    assert all(d.tolist() == [0.0] for _, _, d in calls)                   # the point mass never terminates
    follow = [np.array_equal(calls[k][1], calls[k + 8][0]) for k in range(len(calls) - 8)]
    ends = {k for k in range(len(calls) - 8) if (k // 8) % 50 == 49}         # the last step of an episode
    assert all(f for k, f in enumerate(follow) if k not in ends)
    assert not any(follow[k] for k in ends)                                 # a reset state follows those
    assert not np.array_equal(calls[0][0], calls[0][1])


def test_learned_return_of_a_reward_over_transitions_sums_it_along_each_episode():
    """rollout_returns' learned return of ``f(s_t, s_t+1)``: the sum of next states' x minus the
    sum of states' x is x_L - x_0, which the telescoping reward x' - x gives directly."""
    from mce_irl_ros.core.reward_nets import TransitionRewardFn

    env_fn = common.make_env_fn("point_mass")
    nxt_x = TransitionRewardFn(lambda o, o2, d: o2[:, 0])
    step_x = TransitionRewardFn(lambda o, o2, d: o2[:, 0] - o[:, 0])
    true, of_next = common.random_returns(env_fn, 3, 11, 20, state_reward=nxt_x)
    true_b, of_state = common.random_returns(env_fn, 3, 11, 20, state_reward=lambda o: o[:, 0])
    _, telescoped = common.random_returns(env_fn, 3, 11, 20, state_reward=step_x)
    np.testing.assert_array_equal(true, true_b)
    np.testing.assert_allclose(of_next - of_state, telescoped, atol=1e-12)
    assert np.all(np.abs(telescoped) > 0)


def test_rescore_retrain_reward_shaped_retrains_f_names_its_file_and_refuses_what_has_no_h(
        tmp_path, monkeypatch):
    """`rescore --retrain-reward shaped`: ours' checkpoints give AIRL's whole f (g shaped by
    the run's own h), the file and its config say so, pooling it with g retrains is refused,
    and imitation's exported g (no h) or a plain reward net is refused before any retrain."""
    import json

    from bench import bench_airl
    from mce_irl_ros.core.reward_nets import BasicRewardNet, MLPStateFn, ShapedRewardNet
    from mce_irl_ros.learning import adversarial_pipeline as ap

    torch.manual_seed(0)
    nets = {"shaped.safetensors": ShapedRewardNet(MLPStateFn(4, (6,)), MLPStateFn(4, (6,)), 0.99),
            "basic.safetensors": BasicRewardNet(MLPStateFn(4, (6,)))}
    monkeypatch.setattr(ap.AdversarialRun, "reward_net_from_checkpoint",
                        staticmethod(lambda p: nets[Path(p).name].eval()))
    monkeypatch.setattr(ap.AdversarialRun, "read_checkpoint_state", staticmethod(lambda p: {}))
    s, s2 = np.random.default_rng(0).normal(size=(2, 5, 4))
    f, _ = airl_rescore._reward_from_checkpoint(Path("shaped.safetensors"), "shaped")
    g, _ = airl_rescore._reward_from_checkpoint(Path("shaped.safetensors"))
    net = nets["shaped.safetensors"]
    with torch.no_grad():
        want = net.f(torch.as_tensor(s), None, torch.as_tensor(s2)).numpy()
        np.testing.assert_allclose(g(s), net.g(torch.as_tensor(s)).numpy(), rtol=1e-12)
    np.testing.assert_allclose(f(s, s2), want, rtol=1e-12, atol=1e-12)
    assert f.takes_next_obs and not getattr(g, "takes_next_obs", False)
    with pytest.raises(SystemExit, match=r"shaped: basic.safetensors: .*ShapedRewardNet"):
        airl_rescore._reward_from_checkpoint(Path("basic.safetensors"), "shaped")

    bench_airl_, results, work, out = _fake_snapshot_run(tmp_path, monkeypatch)
    src = {"env": "seals/Swimmer-v1", "airl_steps": 1000, "retrain_steps": 0, "seeds": [0], "n_demos": 3,
           "demo_source": "test", "expert_return": 1000.0, "random_return": 0.0, "config": {"n_eval": 1},
           "variants": {OURS: [out], IM: [{"seed": 0, "generator_true_return": 5.0, "retrain": None}]}}
    (results / "airl_seals_Swimmer-v1_t.json").write_text(json.dumps(src))
    asked = []
    monkeypatch.setattr(airl_rescore, "_reward_from_checkpoint", lambda path, which="g": asked.append(which))
    monkeypatch.setattr(airl_rescore, "_retrain_unit", lambda unit, args: {
        "true_return": 300.0, "true_return_std": 1.0, "wall_s": 60.0, "steps": 1000})
    base = ["rescore", "--env", "seals/Swimmer-v1", "--tag", "t", "--seeds", "0", "--retrain-steps", "1000"]
    cmd = base + ["--retrain-reward", "shaped", "--skip", "true"]
    (work / "imitation_reward_seed0.npz").write_bytes(b"")
    with pytest.raises(SystemExit, match=r"imitation_reward_seed0.npz hold\(s\) g alone, no potential h"):
        bench_airl.main(cmd)
    assert asked == []                                                      # refused before loading anything
    with pytest.raises(SystemExit, match="not with --reward-mean-of or --ensemble"):
        bench_airl.main(cmd + ["imitation", "--reward-mean-of", "400", "700"])
    assert bench_airl.main(cmd + ["imitation"]) == 0
    assert asked == ["shaped"]
    shaped = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_shaped_1000.json").read_text())
    assert shaped["config"]["retrain_reward"] == "shaped"
    assert list(airl_report.label_variants(shaped)["variants"])[0] == OURS + ", retrained on f = g + gamma h' - h"
    assert bench_airl.main(base + ["--skip", "true", "imitation"]) == 0    # g: the file name of before
    plain = json.loads((results / "airl_seals_Swimmer-v1_t_rescore_default_1000.json").read_text())
    assert plain["config"]["retrain_reward"] == "g"
    assert list(airl_report.label_variants(plain)["variants"])[0] == OURS           # g: named as before
    with pytest.raises(ValueError, match=r"shaped.json: config retrain_reward is 'shaped'"):
        airl_report.pool_results([plain, shaped], ["g.json", "shaped.json"])
    old = dict(plain, config={k: v for k, v in plain["config"].items() if k != "retrain_reward"})
    assert airl_report.pool_results([old, dict(plain, seeds=[1], variants={
        OURS: [dict(plain["variants"][OURS][0], seed=1)]})], ["old.json", "new.json"])["seeds"] == [0, 1]
    with pytest.raises(SystemExit, match="is a rescore option"):
        bench_airl.main(["--env", "seals/Swimmer-v1", "--retrain-reward", "shaped", "--quick"])
