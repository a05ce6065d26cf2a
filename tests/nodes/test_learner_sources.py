"""learner (issue #32): demonstrations that are not the project's Transition bags.

* a bag written by rosbags' own writer in standard types (JointState + Twist, no episode
  markers; scripts/make_standard_bag.py) learned through a source spec
  (``source:=config/sources/point_mass_joint_state.yaml``, io.sources);
* the same demonstrations as a LeRobot v3.0 dataset directory in ``bags`` (io.export).

Both learners run at once; each publishes and saves a finite reward model learned from the six
episodes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mce_irl_ros.cli.launcher import NodeProcess
from tests.io.sources._bags import msb
from tests.nodes._irl_util import ros_env  # noqa: F401

SPEC = Path(__file__).resolve().parents[2] / "config" / "sources" / "point_mass_joint_state.yaml"


def test_learns_from_a_standard_types_bag_through_a_spec_and_from_a_dataset(ros_env, tmp_path):
    from mce_irl_ros.io.export import write_lerobot
    from mce_irl_ros.io.reward_model import load_reward_model
    from mce_irl_ros.io.sources import read_source

    bag, dataset = tmp_path / "joint_state_bag", tmp_path / "lerobot"
    msb.write_expert_bag(bag, msb.expert_arrays(6), "mcap", state_hz=10, action_hz=10)
    write_lerobot(read_source(str(SPEC), [str(bag)]).columns, dataset)
    common = {"exit_after_learning": True, "samples_per_pair": 4, "executor": "single"}
    runs = {
        "spec": NodeProcess("learner", {**common, "bags": [str(bag)], "source": str(SPEC),
                                        "output": str(tmp_path / "spec.safetensors")},
                            env=ros_env),
        "dataset": NodeProcess("learner", {**common, "bags": [str(dataset)],
                                           "output": str(tmp_path / "dataset.safetensors")},
                               env=ros_env),
    }
    try:
        for name, p in runs.items():
            assert p.wait(timeout=90) == 0, f"{name}:\n{p.output}"
    finally:
        for p in runs.values():
            p.stop()
    spec_out = runs["spec"].output
    assert "bag " + str(bag) + " [mcap]: 6 episodes, 300 transitions" in spec_out, spec_out
    for name, p in runs.items():
        out = p.output
        assert "6 episodes of 50 steps from 300 transitions" in out, out
        m = load_reward_model(tmp_path / f"{name}.safetensors")
        assert m.reward.shape == (144,) and np.isfinite(m.reward).all() and m.reward.std() > 0
        assert f"published reward model {m.reward_model_id}" in out, out
