"""The learner's non-ROS parts without rclpy: settings checks, the live store and its window,
checkpoints, bag reading and a whole tabular session (learn from a bag, estimates, resume)."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from mce_irl_ros.learning.learner.config import LearnerSettings, SettingsError
from mce_irl_ros.learning.learner.live_store import LiveStore, StoredTransition, concat_arrays


def _params(**kw):
    from mce_irl_ros.learning.adversarial.config import learner_defaults

    d = {"task": "point_mass", "bags": [], "live": False, "reward_net": "", "algorithm": "mce",
         "relearn_every_episodes": 10, "max_live_transitions": 1_000_000, "output": "",
         "grid_bins": [12, 12], "samples_per_pair": 32, "transition_seed": 0, "horizon": 0,
         "features": "state", "method": "", "max_iter": 100, "gap_tol": 1e-3, "l2": 1e-2,
         "exit_after_learning": False, "bag_topic": "", "model_path": "", "checkpoint": "",
         "resume": False, "checkpoint_interval_s": 5.0, "reward_mean_of_snapshots": False,
         "torch_threads": 1, "checkpoint_every": 10, "log_every": 1, "net_output": "", "plot": "",
         "policy_output": ""}
    for k, v in learner_defaults(kw.get("task", "point_mass") != "point_mass").items():
        d.setdefault(k, v)
    d.update(kw)
    return d


class _Log:
    def __init__(self):
        self.lines = []

    def info(self, text, **_):
        self.lines.append(text)

    warning = error = info


def _td(e, t, x=0.0):
    return StoredTransition(e, t, np.array([x, 0.0, 0.0, 0.0]), np.array([1.0]),
                            np.array([x + 0.1, 0.0, 0.0, 0.0]), 0.0, False, False, 1000 * e + t)


@pytest.mark.parametrize("params, msg", [
    ({"live": True, "algorithm": "foo"}, "unknown IRL algorithm 'foo'"),
    ({}, "nothing to learn from"),
    ({"bags": ["/no/such/bag"]}, "does not exist"),
    ({"live": True, "resume": True}, "'checkpoint' is empty"),
    ({"live": True, "algorithm": "airl"}, "learns from bags only"),
    ({"live": True, "grid_bins": [3]}, "'grid_bins' must be two positive integers"),
    ({"live": True, "algorithm": "airl", "hidden": [0]}, "'hidden' must be positive"),
    ({"live": True, "algorithm": "gcl", "reward_input_norm": True}, "is an airl option"),
    ({"live": True, "algorithm": "airl", "seeds": [2]}, "parameter 'seeds': seeds: [2] has 1 seed"),
    ({"reward_net": "x", "live": True}, "learns nothing, but live asked for learning"),
])
def test_settings_refusals_name_the_parameter(params, msg):
    with pytest.raises(SettingsError) as ei:
        LearnerSettings.from_params(_params(**params), gym=False)
    assert msg in str(ei.value)


def test_settings_gym_refuses_tabular_and_derives_outputs(tmp_path):
    with pytest.raises(SettingsError, match="use airl, gcl or gan_gcl"):
        LearnerSettings.from_params(_params(task="seals/Swimmer-v1", live=True), gym=True)
    s = LearnerSettings.from_params(_params(algorithm="AIRL", bags=[str(tmp_path)]), gym=False)
    assert s.algorithm == "airl" and s.neural and s.adversarial.replay_episodes == 1000
    assert s.adversarial.reward_obs_indices == (0, 1) and s.adversarial.disc_steps == 16
    assert s.output == str(tmp_path / "reward_model.safetensors")
    assert s.net_output == str(tmp_path / "reward_model.net.safetensors")
    s = LearnerSettings.from_params(_params(algorithm="gcl", bags=[str(tmp_path)]), gym=False)
    assert s.adversarial.replay_episodes == 0 and s.adversarial.replay_fraction is None
    s = LearnerSettings.from_params(_params(live=True, method="lbfgs"), gym=False)
    assert s.tabular.method == "lbfgs" and not s.neural and s.relearn_every == 10


def test_live_store_window_counts_and_restore():
    live = LiveStore(horizon=3, max_live=10)
    for e in range(1, 9):
        for t in range(3):
            live.add(_td(e, t, 0.1 * t), 1)
            if live.over_cap():
                live.slide()
    assert len(live) <= 10 and live.complete == 8
    cols = live.columns()
    kept = sorted(set(cols["episode_id"].tolist()))
    assert kept == list(range(9 - len(kept), 9))
    assert live.dropped + len(live) == 24 and live.dropped_episodes == 8 - len(kept)
    assert set(live.steps) == set(live.store.keys.values())
    seen = []
    again = LiveStore(horizon=3, max_live=0)
    n = again.restore(cols, {"complete_at_last_learn": 99}, lambda *a: seen.append(a))
    assert n == len(live) and len(seen) == n and again.complete == len(kept)
    assert again.complete_at_last_learn == len(kept)       # clipped to what is complete
    a = again.arrays()
    both = concat_arrays(a, a)
    assert len(both["step"]) == 2 * n and both["episode_id"].max() > a["episode_id"].max()
    # a source spec's live episodes count from above the resumed ones
    assert again.next_episode_id() == 9 and LiveStore(horizon=3).next_episode_id() == 0


def test_tabular_session_learns_from_a_bag_estimates_and_resumes(tmp_path):
    """A whole tabular learn (bags -> model -> estimates -> checkpoint -> resume), no rclpy."""
    pytest.importorskip("mujoco")
    from mce_irl_ros.learning.learner.session import LearnerSession
    from mce_irl_ros.tasks.point_mass import PointMassRiskyTask
    from tests.nodes._irl_util import write_expert_bag

    bag = tmp_path / "bag"
    write_expert_bag(bag, 6)
    ck = tmp_path / "learner.ckpt"
    task = PointMassRiskyTask()

    def decode(msg):   # the ROS layer's transition_from_msg, for the duck-typed bag message
        return SimpleNamespace(episode_id=int(msg.episode_id), step=int(msg.step),
                               state=np.asarray(msg.state), action=np.asarray(msg.action),
                               next_state=np.asarray(msg.next_state), stamp_ns=0)

    s = LearnerSettings.from_params(_params(bags=[str(bag)], samples_per_pair=4, max_iter=5,
                                            checkpoint=str(ck), live=True), gym=False)
    log = _Log()
    ss = LearnerSession(s, task, log=log, state_dim=4, decode=decode)
    ss.start()
    got = []
    deadline = time.monotonic() + 120
    while not got and time.monotonic() < deadline:
        got = [p for k, p in ss.results() if k == "model"]
        time.sleep(0.05)
    assert got, log.lines
    ss.adopt(got[0])
    ss.checkpoint_after_learning()
    assert ss.model.algorithm == "mce_irl" and (bag / "reward_model.safetensors").exists()
    r, mid = ss.estimate(_td(1, 0), 1)
    assert np.isfinite(r) and mid == ss.model.reward_model_id
    ss.take_live(_td(7, 0), 1)
    ss.ck.save("periodic")
    assert ss.stop(30) and ss.summary()["learns"] == 1 and ss.ck.saved == 2

    s2 = LearnerSettings.from_params(_params(bags=[str(bag)], samples_per_pair=4, live=True,
                                             checkpoint=str(ck), resume=True), gym=False)
    again = LearnerSession(s2, task, log=_Log(), state_dim=4, decode=decode)
    again.resume()
    assert again.model.reward_model_id == ss.model.reward_model_id and len(again.live) == 1
    assert again.resumed["transitions"] == 1
    s3 = LearnerSettings.from_params(_params(bags=[str(bag)], samples_per_pair=4, live=True,
                                             checkpoint=str(ck), resume=True,
                                             grid_bins=[10, 10]), gym=False)
    with pytest.raises(SettingsError, match="does not match this learner"):
        LearnerSession(s3, task, log=_Log(), state_dim=4, decode=decode).resume()
