"""Serving a saved reward net without the node (learning/adversarial/serving.py): the grid model on the
point mass, a NetRewardModel on a gymnasium-sized observation, refusals naming the file."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mce_irl_ros.core.reward_nets import MLPStateFn, ShapedRewardNet  # noqa: E402
from mce_irl_ros.io.reward_nets import save_reward_net  # noqa: E402
from mce_irl_ros.learning.adversarial.net_reward import NetRewardModel  # noqa: E402
from mce_irl_ros.learning.adversarial.serving import serve  # noqa: E402
from mce_irl_ros.tasks.grid import GridDiscretiser  # noqa: E402


def _save(path, dim, **meta):
    torch.manual_seed(0)
    save_reward_net(path, ShapedRewardNet(MLPStateFn(dim, (8,)), MLPStateFn(dim, (8,)), 0.99),
                    metadata=meta)
    return str(path)


def test_serve_on_the_grid_and_as_a_net(tmp_path):
    f = _save(tmp_path / "pm.net.safetensors", 4, algorithm="airl", task="point_mass_risky",
              reward_model_id="airl-20261218T000000Z-abcdef01")
    disc = GridDiscretiser([-1.0, -1.0], [1.0, 1.0], (4, 4))
    s = serve(f, task="point_mass_risky", obs_dim=4, horizon=50, discretiser=disc)
    assert s.model.reward.shape == (16,) and s.model.algorithm == "airl"
    assert s.model.reward_model_id == "airl-20261218T000000Z-abcdef01"
    assert s.reward_fn(np.zeros((3, 4))).shape == (3,)
    g = _save(tmp_path / "gym.net.safetensors", 10, task="seals/Swimmer-v1")
    s = serve(g, task="seals/Swimmer-v1", obs_dim=10, horizon=20)
    assert isinstance(s.model, NetRewardModel) and s.model.net_file == g
    assert s.model.reward_model_id.startswith("reward-")       # no id of its own: hashed
    with pytest.raises(ValueError, match="learned for task 'seals/Swimmer-v1'"):
        serve(g, task="seals/Hopper-v1", obs_dim=10, horizon=20)
    with pytest.raises(ValueError, match="not a reward of this task's 11-element states"):
        serve(g, task="seals/Swimmer-v1", obs_dim=11, horizon=20)
    with pytest.raises(ValueError, match="no such file"):
        serve(str(tmp_path / "none"), task="x", obs_dim=4, horizon=1)
