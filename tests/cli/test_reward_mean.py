"""reward_mean: the standardised mean of several saved reward nets, on a bag's demonstration states."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mce_irl_ros.cli import reward_mean as rm
from mce_irl_ros.core.reward_nets import (
    BasicRewardNet,
    MeanRewardNet,
    MLPStateActionFn,
    MLPStateFn,
    ShapedRewardNet,
    numpy_reward_test,
    standardised_mean_reward,
)
from mce_irl_ros.io.bag import BagWriter
from mce_irl_ros.io.reward_nets import load_reward_net, save_reward_net
from mce_irl_ros.ros import conversions as conv

DIM = 5


def _bag(path, states, *, topic="/transition", bad_at=(), action_dim=3):
    """A bag of Transitions with these states (one episode); the steps in ``bad_at`` carry a NaN state."""
    with BagWriter(path) as w:
        w.add_topic(topic, "mce_irl_interfaces/msg/Transition")
        for t, s in enumerate(states):
            s = np.array(s, dtype=np.float64)
            if t in bad_at:
                s[0] = np.nan
            m = conv.transition_msg(0, t, s, np.zeros(action_dim), s, stamp_ns=t + 1, validate=False)
            w.write(topic, m, t + 1)
    return path


def _airl_net(seed, dim=DIM):
    torch.manual_seed(seed)
    return ShapedRewardNet(MLPStateFn(dim, (8,)), MLPStateFn(dim, (8,)), 0.99)


@pytest.fixture
def runs(tmp_path):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(40, DIM))
    bag = _bag(tmp_path / "demos", states, bad_at=(7,))
    nets = []
    for k in range(3):
        p = tmp_path / f"run{k}.net.safetensors"
        save_reward_net(p, _airl_net(k))
        nets.append(p)
    return tmp_path, bag, states, nets


def test_reward_mean_writes_the_standardised_mean_of_the_nets_on_the_bags_states(runs, capsys):
    tmp, bag, states, nets = runs
    out = tmp / "mean.net.safetensors"
    assert rm.main([*map(str, nets), "--bags", str(bag), "-o", str(out), "--json"]) == 0
    printed = capsys.readouterr().out
    mean = load_reward_net(out)
    assert isinstance(mean, MeanRewardNet) and len(mean.members) == 3
    # standardised on the bag's well-formed states: the NaN one (step 7) was dropped and counted
    kept = np.delete(states, 7, axis=0)
    fns = [numpy_reward_test(load_reward_net(p)) for p in nets]
    want = standardised_mean_reward(fns, kept)
    probe = np.random.default_rng(1).normal(size=(6, DIM))
    assert numpy_reward_test(mean)(probe) == pytest.approx(want(probe), rel=1e-10, abs=1e-12)
    assert numpy_reward_test(mean)(kept).mean() == pytest.approx(0.0, abs=1e-10)   # each member centred there
    assert "1 malformed dropped" in printed and "39 transitions" in printed
    summary = json.loads(printed[printed.index("{"):])
    assert summary["n_states"] == 39 and summary["bags"][0]["dropped_malformed"] == 1
    corr = np.asarray(summary["correlation"])
    assert corr.shape == (3, 3) and np.allclose(np.diag(corr), 1.0)
    assert corr[0, 1] == pytest.approx(np.corrcoef(fns[0](kept), fns[1](kept))[0, 1])
    # the file says what it is made of
    from safetensors import safe_open
    with safe_open(str(out), "pt") as f:
        meta = f.metadata()
    members = json.loads(meta["members"])
    assert [m["file"] for m in members] == [str(p) for p in nets] and all(len(m["sha256"]) == 64 for m in members)
    assert meta["n_states"] == "39" and json.loads(meta["scale"]) == pytest.approx(mean.scale.tolist())
    assert not list(tmp.glob("*.tmp"))


def test_reward_mean_is_a_console_script():
    proc = subprocess.run([sys.executable, "-m", "mce_irl_ros.cli.reward_mean", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and "standardised on the demonstrations' states" in proc.stdout


def test_reward_mean_refuses_what_it_cannot_use_and_names_it(runs, capsys):
    tmp, bag, states, nets = runs
    out = tmp / "mean.net.safetensors"
    base = [str(nets[0]), str(nets[1]), "--bags", str(bag), "-o", str(out)]
    wrong_dim = tmp / "wrong_dim.net.safetensors"
    save_reward_net(wrong_dim, _airl_net(5, dim=DIM + 2))
    constant = tmp / "constant.net.safetensors"
    flat = BasicRewardNet(MLPStateFn(DIM, (4,)))
    with torch.no_grad():
        for prm in flat.parameters():
            prm.zero_()
    save_reward_net(constant, flat)
    sa = tmp / "state_action.net.safetensors"
    save_reward_net(sa, BasicRewardNet(MLPStateActionFn(DIM, act_dim=2, hidden=(4,))))
    foreign = tmp / "foreign.safetensors"
    foreign.write_bytes(b"\x80\x04K\x01.")        # a pickle, never loaded as one
    other_bag = _bag(tmp / "other", np.zeros((3, DIM + 1)))
    empty_topic = tmp / "no_transitions"
    with BagWriter(empty_topic) as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
    cases = [
        ([str(nets[0]), "--bags", str(bag), "-o", str(out)], "1 reward net given; a mean needs two"),
        ([str(nets[0]), str(nets[0]), "--bags", str(bag), "-o", str(out)], "given twice"),
        ([str(nets[0]), str(tmp / "nope.safetensors"), "--bags", str(bag), "-o", str(out)],
         "nope.safetensors: no such file"),
        ([str(nets[0]), str(foreign), "--bags", str(bag), "-o", str(out)],
         "foreign.safetensors: not a saved reward net"),
        ([str(nets[0]), str(wrong_dim), "--bags", str(bag), "-o", str(out)],
         "wrong_dim.net.safetensors: not a reward of the bags' 5-element states"),
        ([str(nets[0]), str(constant), "--bags", str(bag), "-o", str(out)],
         "constant.net.safetensors is constant or non-finite"),
        ([str(nets[0]), str(sa), "--bags", str(bag), "-o", str(out)],
         "state_action.net.safetensors: its reward depends"),
        (base[:3] + [str(bag), str(other_bag)] + base[4:], "a state of 6 elements, the states before it have 5"),
        (base[:3] + [str(empty_topic)] + base[4:], "no mce_irl_interfaces/msg/Transition topic"),
        (base[:3] + [str(tmp / "missing_bag")] + base[4:], "cannot read bag"),
        (base + ["--topic", "/elsewhere"], "named '/elsewhere'"),
        ([str(nets[0]), str(nets[1]), "--bags", str(bag), "-o", str(nets[1])], "is one of the input nets"),
    ]
    for argv, msg in cases:
        assert rm.main(argv) == 1, argv
        err = capsys.readouterr().err
        assert msg in err and err.startswith("reward_mean: error: "), (argv, err)
        assert not out.exists(), argv                              # nothing written on a refusal
    assert rm.main(base) == 0
    before = out.read_bytes()
    assert rm.main(base) == 1 and "exists (--force replaces it)" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert rm.main([str(nets[2]), str(nets[1]), "--bags", str(bag), "-o", str(out), "--force"]) == 0
    assert out.read_bytes() != before


def test_reward_mean_reads_a_truncated_bag_up_to_its_last_intact_chunk(runs, capsys):
    tmp, _, _, nets = runs
    rng = np.random.default_rng(3)
    bag = _bag(tmp / "long", rng.normal(size=(4000, DIM)))
    (mcap,) = Path(bag).glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])                 # a recorder killed mid-write
    out = tmp / "mean.net.safetensors"
    assert rm.main([str(nets[0]), str(nets[1]), "--bags", str(bag), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    n = int(text.split(" transitions")[0].rsplit(" ", 1)[-1])
    assert 0 < n < 4000 and load_reward_net(out) is not None
