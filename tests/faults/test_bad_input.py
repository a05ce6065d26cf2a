"""Bad input at start-up: hostile / wrong MJCF paths, out-of-range parameters, unusable
learner checkpoints and bags of the wrong task or type. Each is refused with exit code 2 and
one clear line naming the file (and topic) and what is wrong.

* ``check_model_file`` policy, in-process (every case);
* the same checks and parameter ranges through real node processes (all started at once);
* the learner refusing bags: recorded for another task (metadata), transitions of another
  state length, a ``bag_topic`` of another type or of a type that is not installed, a
  Transition topic recorded with another message definition, a bag with no Transition topic,
  a chunk with flipped bytes (file and byte offset in the error).
"""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml

from mce_irl_ros.io.bag import BagWriter
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.model_files import MAX_MODEL_BYTES, check_model_file
from mce_irl_ros.ros.qos import TASK_KEY
from mce_irl_ros.ros.runtime import ConfigError
from tests.nodes._ros_helpers import ALONE, procs, ros_domain, wait_exit  # noqa: F401

PACKAGED = Path(__file__).resolve().parents[2] / "mce_irl_ros" / "tasks" / "assets" / \
    "point_mass.xml"


def _mjcf_cases(tmp: Path) -> dict:
    """name -> (path, words expected in the error)."""
    d = tmp / "models"
    (d / "sub").mkdir(parents=True)
    out = tmp / "outside.xml"
    out.write_text("<mujoco/>")
    cases = {}

    def case(name, text, words, fname=None, binary=False):
        p = d / (fname or f"{name}.xml")
        p.write_bytes(text) if binary else p.write_text(text)
        cases[name] = (p, words)

    cases["missing"] = (d / "nope.xml", ["MJCF model file not found", "nope.xml"])
    cases["directory"] = (d / "sub", ["is a directory"])
    case("not_xml", "this is not XML at all {", ["not an MJCF file", "not well-formed XML"])
    case("binary", b"\x89PNG\r\n\x1a\n\x00\x00", ["not well-formed XML"], binary=True)
    case("urdf", "<robot name='r'><link name='a'/></robot>", ["not an MJCF file",
                                                              "root element <robot>"])
    case("huge", "<mujoco>" + " " * (MAX_MODEL_BYTES + 10) + "</mujoco>",
         ["over the limit", str(MAX_MODEL_BYTES)])
    case("dtd", "<!DOCTYPE m [<!ENTITY a 'aaaa'>]><mujoco>&a;</mujoco>", ["DTD"])
    case("include_up", "<mujoco><include file='../outside.xml'/></mujoco>",
         ["<include file='../outside.xml'>", "outside the model's directory"])
    case("include_abs", f"<mujoco><include file='{out}'/></mujoco>", ["outside"])
    case("mesh_up", "<mujoco><asset><mesh file='../../etc/x.stl'/></asset></mujoco>",
         ["<mesh file=", "outside"])
    case("meshdir", "<mujoco><compiler meshdir='/etc'/></mujoco>", ["meshdir='/etc'",
                                                                    "outside"])
    (d / "sub" / "evil.xml").write_text("<mujoco><include file='../../outside.xml'/></mujoco>")
    case("nested", "<mujoco><include file='sub/evil.xml'/></mujoco>", ["outside"])
    (d / "link.xml").symlink_to(out)
    case("symlink", "<mujoco><include file='link.xml'/></mujoco>", ["link.xml", "outside"])
    case("cycle", "<mujoco><include file='cycle.xml'/></mujoco>", ["included twice"])
    return cases


def test_check_model_file_policy(tmp_path):
    check_model_file(str(PACKAGED))                       # the packaged model passes
    ok = tmp_path / "ok"
    (ok / "parts").mkdir(parents=True)
    (ok / "parts" / "p.xml").write_text("<mujoco><worldbody/></mujoco>")
    (ok / "main.xml").write_text("<mujoco><compiler meshdir='parts'/>"
                                 "<include file='parts/p.xml'/></mujoco>")
    check_model_file(str(ok / "main.xml"))                # includes inside its directory
    for name, (path, words) in _mjcf_cases(tmp_path).items():
        with pytest.raises(ConfigError) as ei:
            check_model_file(str(path))
        msg = str(ei.value)
        assert "\n" not in msg, (name, msg)
        for w in words:
            assert w in msg, (name, w, msg)


def _expert_like_bag(path, *, state_dim=4, task=None, topic="/transition", n_eps=3, H=5):
    custom = {TASK_KEY: task} if task else None
    with BagWriter(path, custom_data=custom) as w:
        w.add_topic(topic, "mce_irl_interfaces/msg/Transition")
        k = 0
        for e in range(n_eps):
            for t in range(H):
                k += 1
                m = conv.transition_msg(e, t, np.zeros(state_dim), 1, np.zeros(state_dim),
                                        stamp_ns=k, validate=False)
                w.write(topic, m, k)
    return path


def _bag_cases(tmp: Path) -> dict:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    cases = {}
    cases["other_task"] = ({"bags": [str(_expert_like_bag(tmp / "reacher", task="reacher"))]},
                           ["reacher", "recorded for task 'reacher'", "point_mass_risky"])
    cases["state_len"] = ({"bags": [str(_expert_like_bag(tmp / "six", state_dim=6))],
                           "samples_per_pair": 2},
                          ["six", "topic '/transition' message 1", "wrong length 6",
                           "another task"])
    s = tmp / "strings"
    with BagWriter(s) as w:
        w.write("/transition", String(data="not a transition"), 1)
    cases["topic_type"] = ({"bags": [str(s)], "bag_topic": "/transition"},
                           ["strings", "'/transition' has type 'std_msgs/msg/String'"])
    cases["no_transitions"] = ({"bags": [str(s)]}, ["strings", "no mce_irl_interfaces/msg/"
                                                    "Transition topic", "std_msgs/msg/String"])
    u = tmp / "unknown"
    with BagWriter(u) as w:
        w.add_topic("/weird", "no_such_pkg/msg/Thing", msgdef="string data\n")
        w.write("/weird", serialize_message(String(data="abc")), 1)
    cases["unknown_type"] = ({"bags": [str(u)], "bag_topic": "/weird"},
                             ["unknown", "'/weird' has type 'no_such_pkg/msg/Thing'"])
    h = _expert_like_bag(tmp / "olddef")
    meta = yaml.safe_load((h / "metadata.yaml").read_text())
    for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        t["topic_metadata"]["type_description_hash"] = "RIHS01_" + "ab" * 32
    (h / "metadata.yaml").write_text(yaml.safe_dump(meta))
    cases["definition"] = ({"bags": [str(h)]}, ["olddef", "'/transition'",
                                                "another definition", "RIHS01_abab"])
    c = _expert_like_bag(tmp / "flipped")
    f = c / "flipped_0.mcap"
    data = bytearray(f.read_bytes())
    at = len(data) * 2 // 5                      # inside the one chunk
    data[at:at + 8] = bytes(x ^ 0xFF for x in data[at:at + 8])
    f.write_bytes(bytes(data))
    cases["flipped_bytes"] = ({"bags": [str(c)], "samples_per_pair": 2},
                              ["cannot read bag", "flipped_0.mcap", "byte offset",
                               "CRC mismatch"])
    return cases


def test_startup_refusals_exit_2_with_one_line(procs, tmp_path):
    from mce_irl_ros.io.reward_model import (
        LearnerCheckpoint,
        empty_live_columns,
        save_learner_checkpoint,
    )

    m = _mjcf_cases(tmp_path)
    pk = tmp_path / "pickled.ckpt"
    pk.write_bytes(pickle.dumps({"state": [1, 2, 3]}))
    other = tmp_path / "other.ckpt"
    save_learner_checkpoint(LearnerCheckpoint(
        {"task": "point_mass_risky", "grid_bins": [10, 10], "horizon": 50, "algorithm":
         "mce_irl", "features": "state", "state_dim": 4}, {}, empty_live_columns()), other)
    live = {"live": True}
    cases = {
        "sim_dir": ("simulator", {"model_path": str(m["directory"][0])}, ["is a directory"]),
        "demo_urdf": ("demonstrator", {"model_path": str(m["urdf"][0])}, ["root element"]),
        "exe_include": ("executor", {"model_path": str(m["include_up"][0])}, ["outside"]),
        "learner_huge": ("learner", {**live, "model_path": str(m["huge"][0])},
                         ["over the limit"]),
        "sim_timeout": ("simulator", {"action_timeout_s": -1.0}, ["'action_timeout_s'", ">= 0"]),
        "sim_first_id": ("simulator", {"first_episode_id": -2}, ["'first_episode_id'", ">= -1"]),
        "rec_bytes": ("recorder", {"output": str(tmp_path / "b1"), "max_message_bytes": 0},
                      ["'max_message_bytes'", ">= 1"]),
        "exe_elements": ("executor", {"max_reward_elements": 0}, ["'max_reward_elements'"]),
        "learner_interval": ("learner", {**live, "checkpoint": str(tmp_path / "c"),
                                         "checkpoint_interval_s": 0.0},
                             ["'checkpoint_interval_s'", "> 0"]),
        "learner_resume": ("learner", {**live, "resume": True}, ["'checkpoint' is empty"]),
        "learner_pickle": ("learner", {**live, "resume": True, "checkpoint": str(pk)},
                           ["pickled.ckpt", "Python pickle", "refusing"]),
        "learner_mismatch": ("learner", {**live, "resume": True, "checkpoint": str(other)},
                             ["other.ckpt", "does not match", "grid_bins [10, 10]"]),
    }
    for k, (params, words) in _bag_cases(tmp_path).items():
        cases[f"bag_{k}"] = ("learner", params, words)
    alone = dict(procs.env, **ALONE)   # no peers: see ALONE
    started = {k: (procs.start(node, params, name=k, env=alone), words)
               for k, (node, params, words) in cases.items()}   # all at once: start-up is slow
    for k, (p, words) in started.items():
        rc = wait_exit(p, 60)
        out = p.output
        assert rc == 2, f"{k}: rc={rc}\n{out}"
        # (Fast DDS's own transport diagnostics, e.g. an SHM port lock left by a killed
        # process of another test, are not the node's error line)
        lines = [ln for ln in out.splitlines() if "error" in ln.lower() and "RTPS_" not in ln]
        assert len(lines) == 1, f"{k}: expected one error line:\n{out}"
        for w in words:
            assert w in lines[0], f"{k}: {w!r} not in {lines[0]!r}"
        assert "Traceback" not in out, out
