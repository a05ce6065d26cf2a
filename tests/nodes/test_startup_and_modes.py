"""Clear start-up errors (exit 2, one line), clean SIGINT/SIGTERM shutdown, realtime mode."""
from __future__ import annotations

import signal
from pathlib import Path

import pytest

from mce_irl_ros.io import bag
from mce_irl_ros.ros.qos import QOS_DATA
from tests.nodes._ros_helpers import ALONE, procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401


def _error_lines(text):
    """The node's error lines (not Fast DDS's own transport diagnostics, e.g. an SHM port lock
    left by a killed process of another test)."""
    return [ln for ln in text.splitlines() if "error" in ln.lower() and "RTPS_" not in ln]


def test_startup_errors_exit_2_with_one_line(procs, tmp_path):
    existing = tmp_path / "existing_bag"
    existing.mkdir()
    (existing / "something").write_text("x")
    cases = {
        "bad_model": ("simulator", {"model_path": str(tmp_path / "nope.xml")},
                      ["MJCF model file not found", "nope.xml"]),
        "not_mjcf": ("simulator", {"model_path": str(existing / "something")},
                     ["not an MJCF file"]),
        "episode_length": ("simulator", {"episode_length": -1}, ["'episode_length'", ">= 0"]),
        "gym_task": ("simulator", {"task": "CartPole-v1"}, ["'task'", "Box action space"]),
        "gym_unknown": ("simulator", {"task": "seals/NoSuchEnv-v1"}, ["'task'", "gymnasium.make failed"]),
        "gym_model": ("simulator", {"task": "seals/Swimmer-v1", "model_path": "/x.xml"},
                      ["'model_path'", "seals/Swimmer-v1"]),
        "demo_gym_expert": ("demonstrator", {"task": "seals/Swimmer-v1"}, ["policy 'expert'", "'sb3'"]),
        "learner_gym_mce": ("learner", {"task": "seals/Swimmer-v1", "bags": [str(existing)]},
                            ["'algorithm'", "'mce'", "airl, gcl or gan_gcl"]),
        "learner_gym_position": ("learner", {"task": "seals/Swimmer-v1", "algorithm": "airl",
                                             "reward_inputs": "position", "bags": [str(existing)]},
                                 ["'reward_inputs'", "whole observation"]),
        "learner_gym_model": ("learner", {"task": "seals/Swimmer-v1", "algorithm": "airl",
                                          "model_path": "/x.xml", "bags": [str(existing)]},
                              ["'model_path'", "seals/Swimmer-v1"]),
        "mode": ("simulator", {"mode": "fast"}, ["'mode'", "lockstep"]),
        "type": ("simulator", {"num_episodes": 2.5}, ["'num_episodes'"]),
        "real_time_factor": ("simulator", {"mode": "realtime", "real_time_factor": 1e-300},
                             ["'real_time_factor'", ">= 0.001"]),
        "recorder_qos_depth": ("recorder", {"output": str(tmp_path / "b3"), "qos_depth": 2147483648},
                               ["'qos_depth'"]),
        "demo_policy": ("demonstrator", {"policy": "clever"}, ["'policy'", "expert"]),
        "demo_model": ("demonstrator", {"model_path": "/no/such.xml"}, ["not found"]),
        "recorder_exists": ("recorder", {"output": str(existing)}, ["already exists"]),
        "recorder_action_dim": ("recorder", {"output": str(tmp_path / "b1"), "action_dim": 1},
                                ["'action_dim'", "discrete index"]),
        "recorder_gym_task": ("recorder", {"output": str(tmp_path / "b2"), "task": "seals/NoSuchEnv-v1"},
                              ["'task'", "gymnasium.make failed"]),
        "recorder_topic": ("recorder", {"output": str(tmp_path / "b"), "topics": ["mystery"]},
                           ["'mystery'", "pkg/msg/Type"]),
        "replay_missing": ("replay", {"bag": str(tmp_path / "missing")}, ["bag not found"]),
        "replay_none": ("replay", {}, ["no bag given"]),
    }
    alone = dict(procs.env, **ALONE)   # no peers: see ALONE
    started = {k: (procs.start(node, params, name=k, env=alone), words)
               for k, (node, params, words) in cases.items()}  # all at once: start-up is slow
    for k, (p, words) in started.items():
        rc = wait_exit(p, 30)
        out = p.output
        assert rc == 2, f"{k}: rc={rc}\n{out}"
        lines = _error_lines(out)
        assert len(lines) == 1, f"{k}: expected one error line:\n{out}"
        assert lines[0].startswith(f"{p.cmd[0].rsplit('/', 1)[-1]}: error: ") or \
            ": error: " in lines[0], lines
        for w in words:
            assert w in lines[0], f"{k}: {w!r} not in {lines[0]!r}"
        assert "Traceback" not in out, out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_shutdown_closes_bag(procs, tmp_path, sig):
    out = tmp_path / "bag"
    rec = procs.start("recorder", {"output": str(out)})
    sim = procs.start("simulator", {"wait_for_subscribers": 1})  # waits forever for an action pub
    assert rec.wait_output(r"recording 6 topics", 30), procs.outputs()
    assert sim.wait_output(r"mode=lockstep", 30), procs.outputs()
    rec.send(sig)
    sim.send(sig)
    assert wait_exit(rec, 5) == 0, procs.outputs()
    assert wait_exit(sim, 5) == 0, procs.outputs()
    assert rec.summary() is not None and sim.summary()["steps"] == 0, procs.outputs()
    bi = bag.info(out)
    assert bi.complete and bi.message_count == 0, bi


def test_a_repeated_sigint_does_not_interrupt_the_shutdown(procs, tmp_path):
    """ros2 launch without a terminal forwards a second SIGINT: the recorder still closes its
    bag, exits 0 and prints no traceback (a second signal used to raise KeyboardInterrupt in
    the middle of on_shutdown)."""
    out = tmp_path / "bag"
    rec = procs.start("recorder", {"output": str(out)})
    assert rec.wait_output(r"recording 6 topics", 30), procs.outputs()
    rec.send(signal.SIGINT)
    assert rec.wait_output(r"shutting down", 10), rec.output
    rec.send(signal.SIGINT)  # lands while the bag is being closed / rclpy torn down
    assert wait_exit(rec, 10) == 0, procs.outputs()
    assert "Traceback" not in rec.output and "KeyboardInterrupt" not in rec.output, rec.output
    assert rec.summary() is not None, rec.output
    assert bag.info(out).complete


def test_realtime_mode_steps_on_its_own(procs):
    """Realtime mode, also started with the packaged --params-file plus -p overrides."""
    from mce_irl_interfaces.msg import EpisodeEvent, Transition

    H = 10
    config = Path(__file__).resolve().parents[2] / "config" / "simulator.yaml"
    sim = procs.start("simulator", args=["--ros-args", "--params-file", str(config)],
                      params={"mode": "realtime", "control_rate": 50.0,
                              "real_time_factor": 2.0, "episode_length": H, "num_episodes": 2,
                              "wait_for_subscribers": ["transition", "episode_event"]})
    with ros_client() as (node, ex):
        trs, evs = [], []
        node.create_subscription(Transition, "transition", trs.append, QOS_DATA)
        node.create_subscription(EpisodeEvent, "episode_event", evs.append, QOS_DATA)
        assert spin_until(ex, lambda: len(trs) >= 2 * H and len(evs) >= 4, 30, [sim]), \
            procs.outputs()
    assert wait_exit(sim, 10) == 0, procs.outputs()
    s = sim.summary()
    assert s["idle_steps"] == 2 * H and s["steps"] == 2 * H, s  # nobody sent actions: 'stay'
    assert all(list(m.action) == [0.0] for m in trs)
    assert [(e.event, e.episode_id) for e in evs] == [(0, 0), (1, 0), (0, 1), (1, 1)]
    # 100 Hz: 20 steps take ~0.2 s of wall time
    assert 40 <= s["steps_per_s"] <= 150, s
