"""Write the legacy files of tests/data/legacy/ WITH THE OLD CODE (commit 217d4f3, the last commit
before the architecture redesign of issue #30), so that tests/io/test_legacy_files.py can check
that the new code still reads what the old code wrote.

Run it against that commit, never against the current tree:

    git worktree add /tmp/legacy_src 217d4f3
    AMENT_PREFIX_PATH=$PWD/.venv PYTHONPATH=/tmp/legacy_src \\
        .venv/bin/python tests/data/legacy/make_legacy_files.py tests/data/legacy
    git worktree remove --force /tmp/legacy_src

It writes (all deterministic but for time stamps of ids, recorded in the manifest):

* ``point_mass_bag/``: a rosbag2-layout MCAP bag of 3 point-mass episodes, written the way the
  old recorder node did (old ``mce_irl_ros.bag.BagWriter`` with the recorder's custom_data, the
  contract QoS of ``nodes._common.qos_for_topic``, and rclpy-serialised CDR bytes cut by
  ``cdr_trimmer`` as the recorder's raw subscriptions delivered them): ``/transition``
  (Transition), ``/episode_event`` (EpisodeEvent START/END), ``/action`` (Action);
* ``reward_model.safetensors``: a tabular reward model (old ``reward_model_io.save_reward_model``);
* ``learner_checkpoint.safetensors``: a learner checkpoint with live transitions and that model
  (old ``reward_model_io.save_learner_checkpoint``);
* ``airl_reward_net.safetensors``: an AIRL reward net (old ``core.reward_nets.save_reward_net``);
* ``manifest.json``: what was written (every value the test compares).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent)
EPISODES, STEPS = 3, 30
T0 = 1_760_000_000_000_000_000  # log time of the first message (ns)


def write_bag(out: Path, manifest: dict) -> None:
    from mce_irl_interfaces.msg import Action, EpisodeEvent, Transition
    from rclpy.serialization import serialize_message

    from mce_irl_ros import conversions as conv
    from mce_irl_ros.bag import BagWriter, cdr_trimmer
    from mce_irl_ros.nodes._common import TASK_KEY, qos_for_topic

    rng = np.random.default_rng(30)
    custom = {"mce_irl_ros.recorder": "recorder node", TASK_KEY: "point_mass_risky"}
    trims = {cls: cdr_trimmer(cls) or (lambda b: b) for cls in (Transition, EpisodeEvent, Action)}
    rows = {k: [] for k in ("episode_id", "step", "state", "action", "next_state", "reward",
                            "done", "truncated", "stamp_ns", "log_time_ns")}
    events = []
    t = T0
    with BagWriter(out, custom_data=custom) as w:
        for rel, typ in (("transition", Transition), ("episode_event", EpisodeEvent),
                         ("action", Action)):
            w.add_topic(f"/{rel}", typ, qos_for_topic(rel))

        def put(topic, msg, log_time):
            w.write(topic, trims[type(msg)](serialize_message(msg)), log_time)

        for ep in range(EPISODES):
            seed = 1000 + ep
            put("/episode_event", conv.episode_event_msg(0, ep, 0, seed=seed, stamp_ns=t), t)
            events.append([0, ep, 0, None, seed, t])
            pos = rng.uniform(-0.8, 0.8, size=2)
            vel = np.zeros(2)
            ret = 0.0
            for step in range(STEPS):
                t += 20_000_000
                a = np.clip(rng.normal(0.0, 0.6, size=2), -1.0, 1.0)
                s = np.concatenate([pos, vel])
                vel = 0.8 * vel + 0.2 * a
                pos = np.clip(pos + 0.05 * vel, -1.0, 1.0)
                s2 = np.concatenate([pos, vel])
                r = float(-np.linalg.norm(pos - [0.7, 0.7]))
                done = step == STEPS - 1 and ep == 1
                trunc = step == STEPS - 1 and ep != 1
                ret += r
                put("/action", conv.action_msg(a, ep, step, stamp_ns=t - 1_000_000),
                    t - 1_000_000)
                put("/transition", conv.transition_msg(ep, step, s, a, s2, reward=r, done=done,
                                                       truncated=trunc, stamp_ns=t), t)
                for k, v in (("episode_id", ep), ("step", step), ("state", s.tolist()),
                             ("action", a.tolist()), ("next_state", s2.tolist()), ("reward", r),
                             ("done", done), ("truncated", trunc), ("stamp_ns", t),
                             ("log_time_ns", t)):
                    rows[k].append(v)
            t += 20_000_000
            ev = 1 if ep == 1 else 2
            put("/episode_event", conv.episode_event_msg(ev, ep, STEPS, episode_return=ret,
                                                         seed=seed, stamp_ns=t), t)
            events.append([ev, ep, STEPS, ret, seed, t])
            if ep == 0:
                w.new_file()  # a bag of two .mcap files, as a recorder with max_file_size
        count = w.message_count
    manifest["bag"] = {"dir": out.name, "custom_data": custom, "message_count": count,
                       "topics": {"/transition": EPISODES * STEPS, "/action": EPISODES * STEPS,
                                  "/episode_event": 2 * EPISODES},
                       "transitions": rows, "episode_events": events}


def write_models(out: Path, manifest: dict) -> None:
    from mce_irl_ros.pipeline import RewardModel
    from mce_irl_ros.reward_model_io import (
        LearnerCheckpoint,
        save_learner_checkpoint,
        save_reward_model,
    )

    rng = np.random.default_rng(31)
    bins = (4, 3)
    reward = rng.normal(size=(12, 9))
    model = RewardModel(reward=reward, grid_low=[-1.0, -1.0], grid_high=[1.0, 1.0],
                        grid_bins=bins, num_actions=9, discount=0.95, horizon=40,
                        task="point_mass_risky", algorithm="mce_irl",
                        metadata={"source": "legacy", "iterations": 12, "gap": 1e-4})
    save_reward_model(model, out / "reward_model.safetensors")
    manifest["reward_model"] = {
        "file": "reward_model.safetensors", "reward": reward.tolist(), "grid_low": [-1.0, -1.0],
        "grid_high": [1.0, 1.0], "grid_bins": list(bins), "num_actions": 9, "discount": 0.95,
        "horizon": 40, "task": "point_mass_risky", "algorithm": "mce_irl",
        "reward_model_id": model.reward_model_id, "metadata": model.metadata}
    n = 25
    live = {"state": rng.normal(size=(n, 4)), "next_state": rng.normal(size=(n, 4)),
            "action": rng.integers(0, 9, size=n).astype(np.int64),
            "episode_id": np.repeat(np.arange(5, dtype=np.uint64), 5),
            "step": np.tile(np.arange(5, dtype=np.int64), 5),
            "stamp_ns": (T0 + np.arange(n) * 1000).astype(np.int64)}
    config = {"algorithm": "mce", "bins": [4, 3], "horizon": 40, "task": "point_mass_risky"}
    counters = {"received": 31, "malformed": 2, "learned": 3}
    save_learner_checkpoint(LearnerCheckpoint(config, counters, live, model),
                            out / "learner_checkpoint.safetensors")
    manifest["learner_checkpoint"] = {
        "file": "learner_checkpoint.safetensors", "config": config, "counters": counters,
        "live": {k: v.tolist() for k, v in live.items()},
        "reward_model_id": model.reward_model_id}


def write_reward_net(out: Path, manifest: dict) -> None:
    import torch

    from mce_irl_ros.core.reward_nets import (
        MLPStateFn,
        ShapedRewardNet,
        numpy_reward_test,
    )
    from mce_irl_ros.io.reward_nets import save_reward_net

    torch.manual_seed(32)
    net = ShapedRewardNet(MLPStateFn(4, (8, 8)), MLPStateFn(4, (8,)), 0.99)
    path = out / "airl_reward_net.safetensors"
    save_reward_net(path, net, metadata={"source": "legacy"})
    states = np.random.default_rng(33).normal(size=(6, 4))
    manifest["airl_reward_net"] = {
        "file": path.name, "class": type(net).__name__, "config": net.config(),
        "states": states.tolist(),
        "reward_test": np.asarray(numpy_reward_test(net)(states), dtype=np.float64).tolist(),
        "n_parameters": int(sum(p.numel() for p in net.parameters()))}


def run() -> None:
    import mce_irl_ros

    if (Path(mce_irl_ros.__file__).parent / "io").exists():
        sys.exit(f"{mce_irl_ros.__file__} is the new tree; run this against commit 217d4f3 "
                 "(PYTHONPATH=/tmp/legacy_src, see the docstring)")
    OUT.mkdir(parents=True, exist_ok=True)
    manifest = {"written_by": "tests/data/legacy/make_legacy_files.py at commit 217d4f3"}
    write_bag(OUT / "point_mass_bag", manifest)
    write_models(OUT, manifest)
    write_reward_net(OUT, manifest)
    text = json.dumps(manifest, indent=1, sort_keys=True, allow_nan=False)
    (OUT / "manifest.json").write_text(text + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    run()
