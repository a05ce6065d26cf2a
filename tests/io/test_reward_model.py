"""Reward model files: safetensors + JSON round trip; hostile or broken files are refused clearly."""
import json
import os
import pickle
import struct

import numpy as np
import pytest

from mce_irl_ros.io.reward_model import (
    FORMAT,
    RewardModelFileError,
    load_reward_model,
    reward_model_from_bytes,
    reward_model_to_bytes,
    save_reward_model,
)
from mce_irl_ros.io.reward_model_types import RewardModel


def _model(reward=None, **kw):
    args = dict(reward=np.linspace(-1, 2, 144) if reward is None else reward, grid_low=[-1.0, -1.0],
                grid_high=[1.0, 1.0], grid_bins=(12, 12), num_actions=9, discount=1.0, horizon=50,
                task="point_mass_risky", algorithm="mce_irl",
                metadata={"feature_gap": 1e-4, "dropped_episodes": {"incomplete": 1}, "note": "ünïcode"})
    args.update(kw)
    return RewardModel(**args)


def _header(data: bytes) -> dict:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8:8 + n])


def _with_header(data: bytes, header: dict) -> bytes:
    (n,) = struct.unpack("<Q", data[:8])
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + data[8 + n:]


@pytest.mark.parametrize("reward", [None, np.arange(144 * 9, dtype=float).reshape(144, 9)])
def test_round_trip(tmp_path, reward):
    m = _model(reward)
    p = save_reward_model(m, tmp_path / "sub" / "model.safetensors")
    assert p.is_file() and not [f for f in os.listdir(p.parent) if f.endswith(".tmp")]
    m2 = load_reward_model(p)
    assert np.array_equal(m2.reward, m.reward) and m2.reward.dtype == np.float64
    assert np.array_equal(m2.grid_low, m.grid_low) and np.array_equal(m2.grid_high, m.grid_high)
    for k in ("grid_bins", "num_actions", "discount", "horizon", "task", "algorithm",
              "reward_model_id", "metadata"):
        assert getattr(m2, k) == getattr(m, k), k
    # an ordinary safetensors file: other readers see the tensors and our metadata
    from safetensors import safe_open
    with safe_open(str(p), framework="np") as f:
        assert f.metadata()["format"] == FORMAT
        assert sorted(f.keys()) == ["grid_bins", "grid_high", "grid_low", "reward"]


def test_overwrite_is_atomic(tmp_path):
    p = tmp_path / "m.safetensors"
    save_reward_model(_model(), p)
    save_reward_model(_model(np.zeros(144)), p)
    assert np.all(load_reward_model(p).reward == 0.0)


def test_rejects_a_pickle_file(tmp_path):
    class Boom:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    p = tmp_path / "evil.safetensors"
    p.write_bytes(pickle.dumps(Boom()))
    with pytest.raises(RewardModelFileError, match="Python pickle.*refusing"):
        load_reward_model(p)
    assert not (tmp_path / "pwned").exists()
    p.write_bytes(b"PK\x03\x04" + b"\0" * 100)
    with pytest.raises(RewardModelFileError, match="zip archive.*torch.save"):
        load_reward_model(p)


@pytest.mark.parametrize("cut", [0, 5, 8, 30, -1, -200])
def test_rejects_a_truncated_file(tmp_path, cut):
    data = reward_model_to_bytes(_model())
    p = tmp_path / "cut.safetensors"
    p.write_bytes(data[:cut])
    with pytest.raises(RewardModelFileError, match="truncated") as e:
        load_reward_model(p)
    assert str(p) in str(e.value)


def test_rejects_wrong_shapes_and_types(tmp_path):
    data = reward_model_to_bytes(_model())
    hdr = _header(data)
    # reward shape does not match the grid: rewrite header (143 values) and drop 8 bytes
    h = json.loads(json.dumps(hdr))
    lo, hi = h["reward"]["data_offsets"]
    assert hi - lo == 144 * 8
    h["reward"]["shape"] = [143]
    h["reward"]["data_offsets"] = [lo, hi - 8]
    for k, t in h.items():
        if k not in ("__metadata__", "reward") and t["data_offsets"][0] >= hi:
            t["data_offsets"] = [o - 8 for o in t["data_offsets"]]
    (n,) = struct.unpack("<Q", data[:8])
    body = data[8 + n:]
    body = body[:hi - 8] + body[hi:]
    hb = json.dumps(h).encode()
    bad = struct.pack("<Q", len(hb)) + hb + body
    with pytest.raises(RewardModelFileError, match=r"reward has shape \(143,\); expected \(144,\)"):
        reward_model_from_bytes(bad)

    # wrong dtype
    h = json.loads(json.dumps(hdr))
    h["grid_low"]["dtype"] = "I64"
    with pytest.raises(RewardModelFileError, match="'grid_low' has dtype 'I64'"):
        reward_model_from_bytes(_with_header(data, h))
    # 3-D reward tensor
    from safetensors.numpy import save
    meta = hdr["__metadata__"]
    t = {"reward": np.zeros((2, 2, 2)), "grid_low": np.zeros(2), "grid_high": np.ones(2),
         "grid_bins": np.array([1, 2])}
    with pytest.raises(RewardModelFileError, match=r"'reward' must be \(S,\) or \(S, A\)"):
        reward_model_from_bytes(save(t, metadata=meta))
    # a missing tensor, an extra one
    with pytest.raises(RewardModelFileError, match="has tensors"):
        reward_model_from_bytes(save({"reward": np.zeros(144)}, metadata=meta))
    # metadata of the wrong type / not JSON / missing
    info = json.loads(meta["model"])
    for change, msg in ((dict(num_actions="9"), "'num_actions'.*wrong type"),
                        (dict(horizon=True), "'horizon'.*wrong type")):
        m2 = dict(meta, model=json.dumps({**info, **change}))
        with pytest.raises(RewardModelFileError, match=msg):
            reward_model_from_bytes(save(_tensors(data), metadata=m2))
    with pytest.raises(RewardModelFileError, match="not valid JSON"):
        reward_model_from_bytes(save(_tensors(data), metadata=dict(meta, model="{")))
    with pytest.raises(RewardModelFileError, match="lacks 'task'"):
        info2 = {k: v for k, v in info.items() if k != "task"}
        reward_model_from_bytes(save(_tensors(data),
                                     metadata=dict(meta, model=json.dumps(info2))))


def _tensors(data):
    from safetensors.numpy import load
    return load(data)


def test_rejects_foreign_and_oversized_files(tmp_path):
    from safetensors.numpy import save
    p = tmp_path / "x.safetensors"
    p.write_bytes(save({"weight": np.zeros(3)}))
    with pytest.raises(RewardModelFileError, match="not an mce_irl_ros reward model"):
        load_reward_model(p)
    data = reward_model_to_bytes(_model())
    h = _header(data)
    h["__metadata__"]["format_version"] = "99"
    with pytest.raises(RewardModelFileError, match="version '99' is not supported"):
        reward_model_from_bytes(_with_header(data, h))
    p.write_bytes(b"hello world, not a model")
    with pytest.raises(RewardModelFileError, match="not a safetensors"):
        load_reward_model(p)
    p.write_bytes(struct.pack("<Q", 2 ** 40) + b"{}")
    with pytest.raises(RewardModelFileError, match="header length"):
        load_reward_model(p)
    p.write_bytes(data)
    with pytest.raises(RewardModelFileError, match="over the limit"):
        load_reward_model(p, max_bytes=100)
    with pytest.raises(RewardModelFileError, match="not found"):
        load_reward_model(tmp_path / "nope.safetensors")
    with pytest.raises(RewardModelFileError, match="not a regular file"):
        load_reward_model(tmp_path)


def test_refuses_to_save_non_json_metadata(tmp_path):
    with pytest.raises(ValueError, match="not plain JSON"):
        save_reward_model(_model(metadata={"x": float("nan")}), tmp_path / "m.safetensors")
    assert not list(tmp_path.iterdir())
