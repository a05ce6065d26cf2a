"""Files written by the OLD code (commit 217d4f3, before the issue #30 redesign; generator:
tests/data/legacy/make_legacy_files.py) are read by the new code with the same content."""
from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from mce_irl_ros.io.bag import (  # noqa: E402
    BagReader,
    BagWriter,
    info,
    read_episode_events,
    read_transitions,
)
from mce_irl_ros.io.reward_model import load_learner_checkpoint, load_reward_model  # noqa: E402
from mce_irl_ros.io.reward_nets import load_reward_net  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "legacy"
MANIFEST = json.loads((DATA / "manifest.json").read_text())
BAG = DATA / "point_mass_bag"

pytest.importorskip("mce_irl_interfaces.msg")


def test_legacy_bag_info_and_topics():
    m = MANIFEST["bag"]
    bi = info(BAG)
    assert bi.complete and bi.status == "complete" and not bi.problems
    assert bi.message_count == m["message_count"] == sum(m["topics"].values())
    assert {t.name: t.message_count for t in bi.topics} == m["topics"]
    assert len(bi.files) == 2 and bi.episodes == 3
    with BagReader(BAG) as r:
        custom = r.metadata["custom_data"]
        assert {k: custom[k] for k in m["custom_data"]} == m["custom_data"]
        assert r.topics["/transition"].qos[0]["depth"] == 1000  # QOS_DATA of the old recorder


def test_legacy_bag_transitions_equal_what_was_written():
    want = MANIFEST["bag"]["transitions"]
    cols = read_transitions(BAG)
    assert len(cols) == len(want["step"]) == 90
    np.testing.assert_array_equal(cols.state, np.array(want["state"]))
    np.testing.assert_array_equal(cols.action, np.array(want["action"]))
    np.testing.assert_array_equal(cols.next_state, np.array(want["next_state"]))
    np.testing.assert_array_equal(cols.reward, want["reward"])
    assert cols.episode_id.tolist() == want["episode_id"] and cols.step.tolist() == want["step"]
    assert cols.done.tolist() == want["done"] and cols.truncated.tolist() == want["truncated"]
    assert cols.stamp_ns.tolist() == want["stamp_ns"]
    assert cols.log_time_ns.tolist() == want["log_time_ns"]
    ev = read_episode_events(BAG)
    got = [[int(e), int(i), int(s), None if e == 0 else float(r), int(sd), int(t)]
           for e, i, s, r, sd, t in zip(ev.event, ev.episode_id, ev.steps, ev.episode_return,
                                        ev.seed, ev.log_time_ns)]
    assert got == MANIFEST["bag"]["episode_events"]


def test_legacy_bag_messages_decode_to_the_generated_classes():
    from mce_irl_interfaces.msg import Action

    want = MANIFEST["bag"]["transitions"]
    with BagReader(BAG) as r:
        acts = [m.msg for m in r.messages("/action")]
    assert len(acts) == 90 and all(type(a) is Action for a in acts)
    assert [list(a.action) for a in acts] == want["action"]
    assert [a.episode_id for a in acts] == want["episode_id"]


def test_legacy_bag_can_be_appended_to_and_repaired(tmp_path):
    bag = tmp_path / "b"
    shutil.copytree(BAG, bag)
    from std_msgs.msg import String

    with BagWriter(bag, mode="a") as w:
        w.write("/chatter", String(data="new"), 2_000_000_000_000_000_000)
    bi = info(bag)
    assert bi.complete and bi.message_count == MANIFEST["bag"]["message_count"] + 1
    assert len(bi.files) == 3
    assert len(read_transitions(bag)) == 90


def test_legacy_reward_model():
    m = MANIFEST["reward_model"]
    model = load_reward_model(DATA / m["file"])
    np.testing.assert_array_equal(model.reward, np.array(m["reward"]))
    assert model.reward.shape == (12, 9) and model.reward.dtype == np.float64
    np.testing.assert_array_equal(model.grid_low, m["grid_low"])
    np.testing.assert_array_equal(model.grid_high, m["grid_high"])
    assert list(model.grid_bins) == m["grid_bins"] and model.num_actions == m["num_actions"]
    assert (model.discount, model.horizon) == (m["discount"], m["horizon"])
    assert (model.task, model.algorithm) == (m["task"], m["algorithm"])
    assert model.reward_model_id == m["reward_model_id"] and model.metadata == m["metadata"]


def test_legacy_learner_checkpoint():
    m = MANIFEST["learner_checkpoint"]
    ck = load_learner_checkpoint(DATA / m["file"])
    assert ck.config == m["config"] and ck.counters == m["counters"]
    assert ck.n_transitions == 25
    for k, v in m["live"].items():
        np.testing.assert_array_equal(ck.live[k], np.array(v), err_msg=k)
    assert ck.live["episode_id"].dtype == np.uint64 and ck.live["action"].dtype == np.int64
    assert ck.model is not None and ck.model.reward_model_id == m["reward_model_id"]
    np.testing.assert_array_equal(ck.model.reward, MANIFEST["reward_model"]["reward"])


def test_legacy_airl_reward_net():
    import torch

    from mce_irl_ros.core.reward_nets import numpy_reward_test

    m = MANIFEST["airl_reward_net"]
    net = load_reward_net(DATA / m["file"])
    assert type(net).__name__ == m["class"] == "ShapedRewardNet"
    assert json.loads(json.dumps(net.config())) == m["config"]
    assert sum(p.numel() for p in net.parameters()) == m["n_parameters"]
    with torch.no_grad():
        got = np.asarray(numpy_reward_test(net)(np.array(m["states"])), dtype=np.float64)
    np.testing.assert_allclose(got, m["reward_test"], rtol=0, atol=1e-12)
