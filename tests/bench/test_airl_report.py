"""bench/airl_report.py: the tables and figures that a number in docs/benchmarks.md rests on.

* The permutation p-value of the report's ours-vs-imitation line, and its Monte-Carlo
  estimate batched over rows (what bench/power_airl.py tests each bootstrap draw with).
* `--report A.json B.json`: other seeds' runs pooled into one table (and refused when the env,
  budgets, normalisation or retrain protocol differ, or a seed is in both); the line of a
  reward's K retrains.
* `plot --pool`, `curves` and the late-checkpoint score; `select`: per seed, the reward whose
  retrained policy is closest to the demonstrations' states.
"""
from __future__ import annotations

import numpy as np
import pytest

from bench import airl_report, airl_rescore
from tests.bench.airl_helpers import IM, OURS, _results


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
