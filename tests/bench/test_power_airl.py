"""bench/power_airl.py: the bootstrap power of the benchmark's "ahead" test.

* The power is about alpha when both sides draw from the same scores, near 1 for a clear
  separation, and grows with the seeds per side for a moderate one.
* The normal-approximation n is the textbook formula, infinite for no positive difference.
* The CLI pools results JSONs, names variants by a unique piece of their name (refusing none
  or several, with the candidates), prints the table and writes the figure and the JSON.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from bench import airl_report, power_airl


def test_power_is_alpha_without_a_difference_and_grows_with_seeds():
    same = np.random.default_rng(3).normal(size=30)
    null, _ = power_airl.bootstrap_power(same, same, 20, draws=600, relabellings=400)
    assert null < 0.09   # alpha 0.05, MC se about 0.009
    far, _ = power_airl.bootstrap_power(same + 5, same, 10, draws=200, relabellings=400)
    assert far == 1.0
    behind, _ = power_airl.bootstrap_power(same, same + 1, 20, draws=200, relabellings=400)
    assert behind == 0.0   # a one-sided test: the side behind never passes
    mid = [power_airl.bootstrap_power(same + 0.4, same, n, draws=400, relabellings=400)[0] for n in (10, 40)]
    assert mid[0] + 0.2 < mid[1]
    power, se = power_airl.bootstrap_power(same + 0.4, same, 10, draws=400, relabellings=400)
    assert se == pytest.approx(np.sqrt(power * (1 - power) / 400))
    assert (power, se) == power_airl.bootstrap_power(same + 0.4, same, 10, draws=400, relabellings=400)   # seeded
    with pytest.raises(ValueError, match="at least 2 observed scores"):
        power_airl.bootstrap_power([1.0], same, 10)


def test_normal_n_is_the_textbook_formula():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 1.0, 2.0, 3.0])   # d = 1, var 5/3 each
    z = 1.6448536269514722 + 0.8416212335729143
    assert power_airl.normal_n(a, b) == pytest.approx(z * z * (10 / 3))
    assert power_airl.normal_n(b, a) == float("inf")


def _file(tmp_path, name, scores_by_variant):
    res = {"env": "seals/Hopper-v1", "airl_steps": 500000, "retrain_steps": 1000000, "expert_return": 100.0,
           "random_return": 0.0, "n_demos": 30, "demo_source": "test",
           "config": {"retrain_recipe": "vecnorm-lin", "retrain_ppo": [], "retrain_gamma": 0.99}, "variants": {}}
    for vname, (seeds, xs) in scores_by_variant.items():
        res["variants"][vname] = [{"seed": s, "retrain": {"true_return": 100.0 * x, "wall_s": 1.0}}
                                  for s, x in zip(seeds, xs)]
    res["seeds"] = sorted({s for seeds, _ in scores_by_variant.values() for s in seeds})
    path = tmp_path / name
    path.write_text(json.dumps(res))
    return str(path)


def test_cli_pools_files_picks_variants_and_writes_figure(tmp_path, capsys):
    ours, im, true = "ours: AIRL, g(s)", "imitation 1.0.1: AIRL, g(s), its published config", \
        "reference: PPO on the true reward (same retrain protocol)"
    rng = np.random.default_rng(5)
    f1 = _file(tmp_path, "a.json", {ours: (range(6), 1.0 + 0.05 * rng.normal(size=6)),
                                    im: (range(6), 0.8 + 0.2 * rng.normal(size=6))})
    f2 = _file(tmp_path, "b.json", {true: (range(6), 1.02 + 0.02 * rng.normal(size=6))})
    png, out = tmp_path / "power.png", tmp_path / "power.json"
    assert power_airl.main(["--report", f1, f2, "--pair", "true reward", "imitation", "--pair", "ours", "imitation",
                            "--n", "4", "8", "--draws", "50", "--relabellings", "200",
                            "--out", str(png), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{true}  against  {im}" in text and f"{ours}  against  {im}" in text
    assert "| 4 |" in text and "| 8 |" in text and "normal approximation" in text
    assert png.stat().st_size > 10_000
    saved = json.loads(out.read_text())
    assert [p["ahead"] for p in saved["pairs"]] == [true, ours]
    assert [n for n, *_ in saved["pairs"][0]["rows"]] == [4, 8]
    assert saved["pairs"][0]["observed_p"] == pytest.approx(airl_report.permutation_p(saved["pairs"][0]["a"],
                                                                                     saved["pairs"][0]["b"]))
    with pytest.raises(SystemExit, match="'AIRL' matches 2 variants"):
        power_airl.main(["--report", f1, f2, "--pair", "AIRL", "imitation", "--draws", "5"])
    with pytest.raises(SystemExit, match="'gail' matches 0 variants .none.; the variants are"):
        power_airl.main(["--report", f1, "--pair", "gail", "imitation", "--draws", "5"])
