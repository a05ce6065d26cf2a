"""Helpers of bench/bench_airl.py that a number in docs/benchmarks.md rests on.

* _airl_common's exported MLP rewards (how imitation's learned g(s) reaches the project's
  venv for `bench_airl.py rescore`): the reloaded net computes what torch computes with the
  same weights, and a file whose probe outputs disagree, or that names an unknown layer or
  misses an array, is refused with its name in the error.
* The permutation p-value of the report's ours-vs-imitation line, and its Monte-Carlo
  estimate batched over rows (what bench/power_airl.py tests each bootstrap draw with).
* `--report A.json B.json`: other seeds' runs pooled into one table (and refused when the env,
  budgets, normalisation or retrain protocol differ, or a seed is in both); the line of a
  reward's K retrains.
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


def test_permutation_p_is_the_exact_share_of_relabellings():

    # 3 vs 3 seeds: C(6, 3) = 20 relabellings; a complete separation is the 1 most extreme
    assert airl_report.permutation_p([4.0, 5.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(1 / 20)
    assert airl_report.permutation_p([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == 1.0
    # any other split: the share counted by brute force over the 20 splits
    xs, ys = [4.0, 2.0, 3.0], [5.0, 1.0, 0.5]
    from itertools import combinations
    z = xs + ys
    obs = np.mean(xs) - np.mean(ys)
    want = np.mean([np.mean([z[i] for i in c]) - np.mean([z[i] for i in range(6) if i not in c]) >= obs - 1e-12
                    for c in combinations(range(6), 3)])
    assert airl_report.permutation_p(xs, ys) == pytest.approx(want)
    assert airl_report.permutation_p([1.0, 1.0], [1.0, 1.0]) == 1.0   # ties count
    # 9 vs 9 (48 620) and 10 vs 10 (184 756, counted in two blocks): the complete separation is
    # one relabelling, and a 10 vs 10 split the same share as one brute-force count of its sums
    assert airl_report.permutation_p(list(range(9, 18)), list(range(9))) == pytest.approx(1 / 48620)
    assert airl_report.permutation_p(list(range(10, 20)), list(range(10))) == pytest.approx(1 / 184756)
    z = np.random.default_rng(4).normal(size=20)
    sums = np.array([z[list(c)].sum() for c in combinations(range(20), 10)])
    obs = z[:10].mean() - z[10:].mean()
    exact = np.mean(sums / 10 - (z.sum() - sums) / 10 >= obs - 1e-12)
    assert airl_report.permutation_p(z[:10], z[10:]) == pytest.approx(exact)


def test_permutation_p_estimates_from_random_relabellings_beyond_the_exact_limit():

    rng = np.random.default_rng(3)
    xs, ys = rng.normal(0.3, 1.0, 8), rng.normal(0.0, 1.0, 8)   # C(16, 8) = 12 870 relabellings
    exact = airl_report.permutation_p(xs, ys)
    est = airl_report.permutation_p(xs, ys, exact_limit=1000, samples=50_000)
    assert exact > 0.01 and abs(est - exact) < 0.01   # 50 000 samples: sd of the estimate < 0.0023
    assert est == airl_report.permutation_p(xs, ys, exact_limit=1000, samples=50_000)   # a fixed seed
    # a complete separation of 20 vs 20 seeds: no relabelling of 200 000 reaches it, p = 1/200 001
    p = airl_report.permutation_p(np.arange(20.0) + 100, np.arange(20.0))
    assert p == pytest.approx(1 / 200_001)
    with pytest.raises(ValueError, match="both sides need scores"):
        airl_report.permutation_p([], [1.0])


def test_batched_monte_carlo_p_is_the_exact_permutation_p_of_each_row():

    rng = np.random.default_rng(0)
    xs, ys = rng.normal(0.5, 1.0, (4, 5)), rng.normal(0.0, 1.0, (4, 6))   # C(11, 5) = 462 relabellings
    est = airl_report.mc_permutation_p(xs, ys, 40_000, np.random.default_rng(1))
    exact = [airl_report.permutation_p(x, y) for x, y in zip(xs, ys)]
    assert est.shape == (4,)
    assert np.max(np.abs(est - exact)) < 0.012   # sd of each estimate <= 0.0025
    assert len({round(p, 3) for p in exact}) > 1   # the rows are different tests
    # a complete separation: no relabelling but itself reaches it
    sep = airl_report.mc_permutation_p([[10.0, 11, 12]], [[0.0, 1, 2]], 20_000, np.random.default_rng(2))
    assert sep[0] == pytest.approx(1 / 20, abs=0.006)
    # one row alone: the very estimate permutation_p makes beyond its exact limit (its seed's relabellings)
    assert airl_report.mc_permutation_p(xs[:1], ys[:1], 5000, np.random.default_rng(0))[0] == \
        airl_report.permutation_p(xs[0], ys[0], exact_limit=10, samples=5000, seed=0)
    with pytest.raises(ValueError, match="rows"):
        airl_report.mc_permutation_p(np.zeros((2, 3)), np.zeros((3, 3)), 10, rng)
    with pytest.raises(ValueError, match="both sides need scores"):
        airl_report.mc_permutation_p(np.zeros((2, 0)), np.zeros((2, 3)), 10, rng)


def _results(seeds, scores, **over):
    """A rescore JSON of two variants: normalised scores = true returns (random 0, expert 1)."""
    res = {"env": "seals/Hopper-v1", "airl_steps": 500000, "retrain_steps": 500000, "expert_return": 1.0,
           "random_return": 0.0, "seeds": list(seeds), "n_demos": 30, "demo_source": "test",
           "config": {"retrain_recipe": "vecnorm", "retrain_ppo": [], "retrain_gamma": 0.99}, "variants": {}}
    for name, xs in scores.items():
        res["variants"][name] = [{"seed": s, "retrain": {"true_return": x, "wall_s": 1.0}} for s, x in zip(seeds, xs)]
    res.update(over)
    return res


OURS, IM = "ours: AIRL, g(s)", "imitation 1.0.1: AIRL, g(s), its published config"


def test_pooled_report_has_every_seed_and_refuses_what_differs():

    a = _results([0, 1], {OURS: [0.9, 0.8], IM: [0.1, 0.2]})
    b = _results([2, 3, 4], {OURS: [0.7, 0.6, 0.95], IM: [0.3, 0.4, 0.5]})
    pooled = airl_report.pool_results([a, b], ["a.json", "b.json"])
    assert pooled["seeds"] == [0, 1, 2, 3, 4]
    assert [r["retrain"]["true_return"] for r in pooled["variants"][OURS]] == [0.9, 0.8, 0.7, 0.6, 0.95]
    text = airl_report.report(pooled)
    # 5 vs 5 seeds, every one of ours above every one of imitation's: p = 1 / C(10, 5)
    assert "ours - imitation = +0.490" in text and f"p = {1 / 252:.3f}" in text, text
    with pytest.raises(ValueError, match=r"b.json: retrain_steps is 1000000"):
        airl_report.pool_results([a, dict(b, retrain_steps=1000000)], ["a.json", "b.json"])
    with pytest.raises(ValueError, match=r"b.json: config retrain_recipe is 'default'"):
        airl_report.pool_results([a, dict(b, config=dict(b["config"], retrain_recipe="default"))], ["a.json", "b.json"])
    with pytest.raises(ValueError, match=r"seed 1 of 'ours: AIRL, g\(s\)' is in both a.json and b.json"):
        airl_report.pool_results([a, _results([1], {OURS: [0.5], IM: [0.5]})], ["a.json", "b.json"])
    k3 = _results([2], {OURS: [0.5], IM: [0.5]})
    for runs in k3["variants"].values():
        runs[0]["retrain"].update(per_retrain=[0.5] * 3, n_retrains=3)
    with pytest.raises(ValueError, match=r"b.json: each reward retrained \[3\] times, a.json: \[1\]"):
        airl_report.pool_results([a, k3], ["a.json", "b.json"])


def test_report_shows_each_rewards_retrains_when_there_are_several():

    res = _results([0, 1], {OURS: [0.0, 0.0]})
    for run, per in zip(res["variants"][OURS], ([0.2, 0.4, 0.6], [0.8, 0.8, 0.8])):
        run["retrain"].update(true_return=float(np.mean(per)), per_retrain=per, n_retrains=3)
    text = airl_report.report(res)
    line = next(ln for ln in text.splitlines() if "retrained 3 times" in ln)
    assert "0: 0.20 / 0.40 / 0.60; 1: 0.80 / 0.80 / 0.80" in line, line
    # within: mean of the sds (0.163, 0); across: sd of the means (0.4, 0.8) = 0.2
    assert "retrains 0.08 (mean sd), of the seeds' means 0.20" in line, line


def test_pool_joins_files_of_other_variants_and_keeps_input_norm_runs_apart():

    raw = _results([0, 1], {OURS: [0.5, 0.6], IM: [0.7, 0.8]})
    norm = _results([0, 1], {OURS: [0.9, 1.0]})
    norm["config"]["reward_input_norm"] = True
    im_more = _results([2, 3], {IM: [0.6, 0.7]})
    norm_more = _results([2, 3], {OURS: [0.95, 0.85]})
    norm_more["config"]["reward_input_norm"] = True
    pooled = airl_report.pool_results([raw, norm, im_more, norm_more], ["raw", "norm", "im", "norm2"])
    normed = OURS + ", input norm"
    assert list(pooled["variants"]) == [OURS, IM, normed]
    ret = {n: [(r["seed"], r["retrain"]["true_return"]) for r in runs] for n, runs in pooled["variants"].items()}
    assert ret[OURS] == [(0, 0.5), (1, 0.6)]                      # the raw-input runs alone
    assert ret[normed] == [(0, 0.9), (1, 1.0), (2, 0.95), (3, 0.85)]
    assert ret[IM] == [(0, 0.7), (1, 0.8), (2, 0.6), (3, 0.7)]
    assert pooled["seeds"] == [0, 1, 2, 3]
    text = airl_report.report(pooled)
    # each of ours against imitation: 2 vs 4 seeds, and 4 vs 4 (all of the norm runs above)
    assert "PPO retrained on the learned reward: ours - imitation = -0.150 normalised (2 vs 4 seeds" in text, text
    assert ("PPO retrained on the learned reward: ours (input norm) - imitation = +0.225 normalised "
            f"(4 vs 4 seeds; one-sided permutation p = {1 / 70:.3f})") in text, text
    assert airl_report.label_variants(airl_report.label_variants(norm))["variants"].keys() == {normed}
    # the same seed of the same (labelled) variant in two files is still refused
    with pytest.raises(ValueError, match=r"seed 0 of 'ours: AIRL, g\(s\), input norm' is in both norm and n"):
        airl_report.pool_results([norm, norm], ["norm", "n"])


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


def test_plot_pool_draws_the_pooled_files_in_one_panel_and_refuses_what_does_not_pool(tmp_path):
    import json

    from bench import bench_airl

    pytest.importorskip("matplotlib")
    raw = _results([0, 1], {OURS: [0.5, 0.6], IM: [0.7, 0.8]})
    norm = _results([0, 1], {OURS: [0.9, 1.0]})
    norm["config"]["reward_input_norm"] = True
    files = []
    for name, res in (("raw", raw), ("norm", norm), ("other", dict(raw, retrain_steps=1))):
        files.append(tmp_path / f"{name}.json")
        files[-1].write_text(json.dumps(res))
    out = tmp_path / "f.png"
    assert bench_airl.main(["plot", "--pool", "--report", str(files[0]), str(files[1]), "--out", str(out)]) == 0
    from PIL import Image
    w_pooled = Image.open(out).size[0]
    assert bench_airl.main(["plot", "--report", str(files[0]), str(files[1]), "--out", str(out)]) == 0
    assert Image.open(out).size[0] > w_pooled     # two panels (one per file) are wider than the one pooled
    with pytest.raises(SystemExit, match=r"plot --pool: .*other.json: retrain_steps is 1"):
        bench_airl.main(["plot", "--pool", "--report", str(files[0]), str(files[2]), "--out", str(out)])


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


def test_curves_normalise_true_and_learned_returns_and_refuse_files_without_curves(tmp_path):
    """`curves`: each retrain's true return normalised by random / expert, its learned return by
    the same g's random-policy and demonstration returns (1 = the demonstrations), the final
    score appended; K > 1 retrains each give a line; a file without curves is refused."""
    import json

    from bench import bench_airl

    pytest.importorskip("matplotlib")
    rec = {"true_return": 80.0, "true_return_std": 1.0, "wall_s": 1.0, "steps": 300,
           "curve": [{"steps": 100, "true_return": 20.0, "learned_return": 5.0},
                     {"steps": 200, "true_return": 60.0, "learned_return": 25.0}],
           "demo_learned_return": 15.0, "random_learned_return": -5.0}
    res = _results([0], {OURS: [0.8]})
    res["random_return"], res["expert_return"] = 0.0, 100.0
    res["variants"][OURS][0]["retrain"] = dict(rec)
    ref = "reference: PPO on the true reward (same retrain protocol)"
    true_rec = dict(rec, curve=[dict(c, learned_return=None) for c in rec["curve"]])
    for key in ("demo_learned_return", "random_learned_return"):
        true_rec.pop(key)
    res["variants"][ref] = [{"seed": 2, "retrain": {"true_return": 80.0, "steps": 300, "n_retrains": 2,
                                                    "retrains": [true_rec, dict(true_rec, curve=[])]}}]
    rows = airl_report.retrain_curves(res)
    assert rows[0][:4] == (OURS, 0, 0, [100, 200, 300])
    assert rows[0][4] == pytest.approx([0.2, 0.6, 0.8])
    assert rows[0][5] == ([100, 200], pytest.approx([0.5, 1.5]))   # (5 + 5) / 20, (25 + 5) / 20
    res["variants"][OURS][0]["retrain"]["learned_return"] = 0.0     # the final policy's, where recorded
    assert airl_report.retrain_curves(res)[0][5] == ([100, 200, 300], pytest.approx([0.5, 1.5, 0.25]))
    assert len(rows) == 2 and rows[1][:3] == (ref, 2, 0) and rows[1][5] is None   # the curve-less retrain is left out
    f = tmp_path / "r.json"
    f.write_text(json.dumps(res))
    out = tmp_path / "c.png"
    assert bench_airl.main(["curves", "--report", str(f), "--out", str(out)]) == 0 and out.stat().st_size > 0
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(_results([0], {OURS: [0.8]})))
    with pytest.raises(SystemExit, match=r"no retrain curves in .*bare.json"):
        bench_airl.main(["curves", "--report", str(bare), "--out", str(out)])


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


def test_late_scores_average_the_final_policy_with_the_late_curve_points():
    """The late-checkpoint score: per reward, the mean normalised return of the curve points at
    >= 75% of the run and the final policy, averaged over its retrains; a reward with a retrain
    lacking such a point is left out, and the report prints the score and ours - imitation."""

    def rec(final, pts):
        return {"true_return": final, "steps": 1000, "curve": [{"steps": s, "true_return": x} for s, x in pts]}

    res = _results([0, 1], {OURS: [0.8, 0.8], IM: [0.5, 0.5]})
    res["random_return"], res["expert_return"] = 0.0, 100.0
    ours, im = res["variants"][OURS], res["variants"][IM]
    ours[0]["retrain"] = rec(10.0, [(500, 90.0), (750, 100.0), (900, 70.0)])      # (100 + 70 + 10) / 3
    # (0.7 + 0.3) / 2
    ours[1]["retrain"] = airl_rescore._mean_retrain([rec(60.0, [(800, 80.0)]), rec(40.0, [(900, 20.0)])])
    im[0]["retrain"] = rec(50.0, [(900, 30.0)])
    im[1]["retrain"] = rec(50.0, [(500, 30.0)])        # no point at >= 750: left out
    late = airl_report.late_scores(res)
    assert late[OURS] == {0: pytest.approx(0.6), 1: pytest.approx(0.5)}
    assert late[IM] == {0: pytest.approx(0.4)}
    text = airl_report.report(res)
    assert "Scored by the late checkpoints" in text and "0.55 ± 0.05 (0.60, 0.50)" in text
    im[1]["retrain"] = rec(50.0, [(800, 30.0)])
    assert "- " + OURS + " - imitation = +0.150 (2 vs 2 seeds" in airl_report.report(res)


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


def _rescore_with_distances(scores, distances, curve_distances=None):
    """A rescore JSON of ours' retrains: per seed (0, 1, ...) its true return and distance."""
    runs = []
    for seed, (ret, dist) in enumerate(zip(scores, distances)):
        rt = {"true_return": ret, "steps": 100, "demo_energy_distance": dist}
        if curve_distances is not None:
            rt["curve"] = [{"steps": 50, "true_return": ret / 2, "demo_energy_distance": curve_distances[seed]}]
        runs.append({"seed": seed, "retrain": rt})
    return {"env": "point_mass", "retrain_steps": 100, "expert_return": 10.0, "random_return": 0.0,
            "variants": {"ours: AIRL, g(s)": runs}}


def test_select_takes_per_seed_the_reward_whose_policy_is_closest_to_the_demonstrations(tmp_path, capsys):
    import json

    from bench import bench_airl as bench
    a = _rescore_with_distances([9.0, 2.0, 8.0], [0.1, 0.9, 0.2], curve_distances=[0.5, 0.1, 0.5])
    b = _rescore_with_distances([5.0, 7.0, 9.0], [0.3, 0.2, 0.4], curve_distances=[0.1, 0.5, 0.1])
    out = airl_report.select_rewards([a, b], ["a.json", "b.json"])
    assert [r["selected"] for r in out["rows"]] == [0, 1, 0]     # by distance, not by return
    assert out["selected"] == pytest.approx([0.9, 0.7, 0.8])
    assert out["per_file_mean"] == pytest.approx([19 / 30, 21 / 30])
    assert out["oracle_mean"] == pytest.approx((0.9 + 0.7 + 0.9) / 3)   # seed 2's oracle differs from the pick
    at = airl_report.select_rewards([a, b], ["a.json", "b.json"], at=50)     # by the curve point's distance
    assert [r["selected"] for r in at["rows"]] == [1, 0, 1]
    # K retrains: the mean distance of the K
    k2 = _rescore_with_distances([9.0, 2.0, 8.0], [0.1, 0.9, 0.2])
    k2["variants"]["ours: AIRL, g(s)"][0]["retrain"] = {"true_return": 9.0, "retrains": [
        {"true_return": 9.0, "demo_energy_distance": 0.1}, {"true_return": 9.0, "demo_energy_distance": 0.7}]}
    assert airl_report.select_rewards([k2, b], ["k2.json", "b.json"])["rows"][0]["selected"] == 1
    for bad, msg in ((dict(b, env="seals/Hopper-v1"), "env"),
                     (dict(b, config={"retrain_recipe": "vecnorm"}), "retrain_recipe"),
                     (_rescore_with_distances([1.0], [None]), "seed 0 has no demo_energy")):
        with pytest.raises(ValueError, match=msg):
            airl_report.select_rewards([a, bad], ["a.json", "bad.json"])
    with pytest.raises(ValueError, match="at least two"):
        airl_report.select_rewards([a], ["a.json"])
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a)), pb.write_text(json.dumps(b))
    assert bench.main(["select", "--report", str(pa), str(pb), "--out", str(tmp_path / "s.json")]) == 0
    printed = capsys.readouterr().out
    assert "selected: 0.800" in printed
    assert json.loads((tmp_path / "s.json").read_text())["selected_mean"] == pytest.approx(0.8)
    assert (tmp_path / "s.png").stat().st_size > 0
    # the picture's legend names each file by the part where they differ, cut at "_"
    assert airl_report._distinct_parts(["r_at500000_1000000.json", "r_mean500000-750000_1000000.json"]) == [
        "at500000", "mean500000-750000"]
    assert airl_report._distinct_parts(["a.json", "b.json"]) == ["a.json", "b.json"]   # nothing would be left
    # ranks of the distances (0.1, 0.3, 0.9, 0.2, 0.2, 0.4) against the scores' (0.9, 0.5, 0.2, 0.7, 0.8, 0.9)
    assert out["spearman_distance_return"] == pytest.approx(-9 / 17)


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
