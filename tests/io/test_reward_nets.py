"""Reward-net files (io/reward_nets.py): safetensors state_dicts plus the net's JSON config, no
pickle; atomic writes; files written by the pre-#30 writer (safetensors.torch.save_file) load."""
import json
import os

import pytest
import torch

from mce_irl_ros.core.reward_nets import (
    BasicRewardNet,
    MLPStateActionFn,
    MLPStateFn,
    ShapedRewardNet,
    TabularStateActionFn,
    TabularStateFn,
    build_module,
)
from mce_irl_ros.io.reward_nets import (
    CONFIG_KEY,
    load_reward_net,
    load_state_dict,
    save_reward_net,
    save_state_dict,
    state_dict_bytes,
)

torch.set_num_threads(1)


@pytest.mark.parametrize("make", [
    lambda: ShapedRewardNet(TabularStateActionFn(5, 2), TabularStateFn(5), 0.95),
    lambda: ShapedRewardNet(MLPStateFn(3, (4, 4), activation="tanh"), MLPStateFn(3, (6,)), 0.5),
    lambda: BasicRewardNet(MLPStateActionFn(3, act_dim=2, hidden=(4,))),
    lambda: BasicRewardNet(TabularStateFn(5, dtype=torch.float32)),
    lambda: ShapedRewardNet(MLPStateFn(3, (4,), input_norm=True, obs_indices=[0, 2]),
                            MLPStateFn(3, (4,), input_norm=True), 0.9),
])
def test_safetensors_round_trip(tmp_path, make):
    torch.manual_seed(1)
    net = make()
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p))
    net.update_input_norm(torch.randn(20, 3, dtype=torch.float64) * 3 + 1)   # statistics are saved too
    path = tmp_path / "net.safetensors"
    save_reward_net(path, net, metadata={"note": "test"})
    # a plain safetensors file: 8-byte header length, JSON header with our config
    raw = path.read_bytes()
    header = json.loads(raw[8:8 + int.from_bytes(raw[:8], "little")])
    assert header["__metadata__"]["note"] == "test"
    assert json.loads(header["__metadata__"]["mce_irl_ros.reward_net"]) == json.loads(json.dumps(net.config()))
    rebuilt = load_reward_net(path)                      # from the stored config
    into = load_reward_net(path, make())                 # into a fresh net of the same config
    for other in (rebuilt, into):
        assert type(other) is type(net)
        for (k1, v1), (k2, v2) in zip(net.state_dict().items(), other.state_dict().items()):
            assert k1 == k2 and v1.dtype == v2.dtype and torch.equal(v1, v2)


def test_load_rejects_mismatches(tmp_path):
    path = tmp_path / "net.safetensors"
    save_reward_net(path, BasicRewardNet(TabularStateFn(4)))
    with pytest.raises(ValueError, match="does not match"):
        load_reward_net(path, BasicRewardNet(TabularStateFn(5)))
    with pytest.raises(ValueError, match="reserved"):
        save_reward_net(path, BasicRewardNet(TabularStateFn(4)), metadata={"mce_irl_ros.reward_net": "x"})
    plain = tmp_path / "plain.safetensors"
    save_state_dict(plain, TabularStateFn(4))
    with pytest.raises(ValueError, match="not a reward-net file"):
        load_reward_net(plain)
    with pytest.raises(ValueError, match="unknown reward-net class"):
        build_module({"class": "Pickle"})


def test_state_dict_helpers_for_any_module(tmp_path):
    torch.manual_seed(2)
    mod = torch.nn.Linear(3, 2, dtype=torch.float64)
    path = tmp_path / "m.safetensors"
    save_state_dict(path, mod, {"k": 1})
    other = load_state_dict(path, torch.nn.Linear(3, 2, dtype=torch.float64))
    assert torch.equal(other.weight, mod.weight) and torch.equal(other.bias, mod.bias)


def test_files_of_the_old_writer_load_and_the_bytes_are_the_same(tmp_path):
    """Before #30 core/reward_nets.py wrote with safetensors.torch.save_file; that file loads,
    and the atomic writer's file has the same header and the same tensor bytes."""
    from safetensors.torch import save_file

    torch.manual_seed(3)
    net = ShapedRewardNet(MLPStateFn(3, (4,), input_norm=True), MLPStateFn(3, (5,)), 0.9)
    net.update_input_norm(torch.randn(10, 3, dtype=torch.float64))
    old = tmp_path / "old.safetensors"
    meta = {"reward_model_id": "abc", CONFIG_KEY: json.dumps(net.config(), sort_keys=True)}
    save_file({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}, str(old), metadata=meta)
    back = load_reward_net(old)
    for (k1, v1), (k2, v2) in zip(net.state_dict().items(), back.state_dict().items()):
        assert k1 == k2 and torch.equal(v1, v2)
    new = tmp_path / "new.safetensors"
    save_reward_net(new, net, metadata={"reward_model_id": "abc"})
    for got in (new.read_bytes(), state_dict_bytes(net, meta)):
        assert _split(got) == _split(old.read_bytes())


def _split(raw: bytes):
    """(parsed JSON header, tensor bytes) of a safetensors file: the metadata map's key order in
    the header is not fixed from one write to the next, its content is."""
    n = int.from_bytes(raw[:8], "little")
    return json.loads(raw[8:8 + n]), raw[8 + n:]


def test_save_is_atomic_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "sub" / "net.safetensors"          # the parent is created
    save_reward_net(path, BasicRewardNet(TabularStateFn(4)))
    before = path.read_bytes()
    assert sorted(os.listdir(path.parent)) == ["net.safetensors"]

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)             # the rename fails: the old file stays
    with pytest.raises(OSError, match="disk full"):
        save_reward_net(path, BasicRewardNet(TabularStateFn(4, dtype=torch.float32)))
    monkeypatch.undo()
    assert path.read_bytes() == before and sorted(os.listdir(path.parent)) == ["net.safetensors"]
