"""Helpers of bench/bench_airl.py that a number in docs/benchmarks.md rests on.

* _airl_common's exported MLP rewards (how imitation's learned g(s) reaches the project's
  venv for `bench_airl.py rescore`): the reloaded net computes what torch computes with the
  same weights, and a file whose probe outputs disagree, or that names an unknown layer or
  misses an array, is refused with its name in the error.
* The permutation p-value of the report's ours-vs-imitation line.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import _airl_common as common  # noqa: E402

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
    import bench_airl

    # 3 vs 3 seeds: C(6, 3) = 20 relabellings; a complete separation is the 1 most extreme
    assert bench_airl.permutation_p([4.0, 5.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(1 / 20)
    assert bench_airl.permutation_p([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == 1.0
    # any other split: the share counted by brute force over the 20 splits
    xs, ys = [4.0, 2.0, 3.0], [5.0, 1.0, 0.5]
    from itertools import combinations
    z = xs + ys
    obs = np.mean(xs) - np.mean(ys)
    want = np.mean([np.mean([z[i] for i in c]) - np.mean([z[i] for i in range(6) if i not in c]) >= obs - 1e-12
                    for c in combinations(range(6), 3)])
    assert bench_airl.permutation_p(xs, ys) == pytest.approx(want)
    assert bench_airl.permutation_p([1.0, 1.0], [1.0, 1.0]) == 1.0   # ties count
