"""Results JSONs built for the tests of the AIRL bench (tests/bench/test_airl_report.py,
tests/bench/test_bench_airl.py): two variants' names and a rescore JSON of given scores."""
from __future__ import annotations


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
