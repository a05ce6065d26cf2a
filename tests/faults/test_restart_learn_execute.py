"""Kill -9 and restart, during one run: the learner (live mode), the executor, the simulator.

learner (bags + live, checkpoint, resume) -> reward_model (latched) -> executor -> action ->
simulator (lockstep, first_episode_id=-1) -> transition -> learner. The test listens to
``episode_event``, ``reward_model`` and ``learned_reward`` (one estimate per transition the
learner took in).

* learner killed after it re-learned from live episodes: restarted with the same command
  line it reloads its checkpoint (model + live transitions), publishes that model at once and
  its next learn uses the transitions heard before the kill; the transitions it had taken in
  after its last checkpoint are the in-flight loss (printed);
* executor killed: the simulator re-publishes the observation on its action timeout, the
  restarted executor gets the latched model from the learner and answers; the run goes on;
* simulator killed mid-episode: the restarted one (fresh episode ids) is answered by the
  executor that never stopped, and the learner keeps learning from it.
"""
from __future__ import annotations

import os
import re
import signal

from mce_irl_ros.io.reward_model import load_learner_checkpoint
from mce_irl_ros.ros.qos import QOS_DATA, QOS_LATCHED, QOS_RECORD
from tests.faults.test_restart_record import _kill, report
from tests.nodes._irl_util import write_expert_bag
from tests.nodes._ros_helpers import procs, ros_client, ros_domain, spin_until, wait_exit  # noqa: F401

SIM = {"num_episodes": 0, "seed": 3, "action_timeout_s": 0.3, "first_episode_id": -1}
EXE = {"num_episodes": 0, "samples_per_pair": 4, "seed": 1}


def test_kill_learner_executor_simulator(procs, tmp_path):
    from mce_irl_interfaces.msg import EpisodeEvent, RewardEstimate, RewardModel

    expert = tmp_path / "expert"
    write_expert_bag(expert, 3)
    ckpt = tmp_path / "learner.ckpt"
    learner_params = {"bags": [str(expert)], "live": True, "relearn_every_episodes": 2,
                      "samples_per_pair": 4, "max_iter": 30, "checkpoint": str(ckpt),
                      "resume": True, "checkpoint_interval_s": 0.5,
                      "output": str(tmp_path / "model.safetensors")}
    learner = procs.start("learner", learner_params)
    exe = procs.start("executor", EXE)
    with ros_client() as (node, ex):
        ends, models, estimates = [], [], []
        node.create_subscription(EpisodeEvent, "episode_event",
                                 lambda m: ends.append(m.episode_id) if m.event == 1 else None,
                                 QOS_DATA)
        node.create_subscription(RewardModel, "reward_model",
                                 lambda m: models.append(m.reward_model_id), QOS_LATCHED)
        est = node.create_subscription(RewardEstimate, "learned_reward", estimates.append,
                                       QOS_RECORD)   # KEEP_ALL: not one estimate is missed

        def wait(pred, timeout=60, alive=()):
            assert spin_until(ex, pred, timeout, list(alive)), procs.outputs()

        def log(p, pattern, timeout=60):  # wait for a log line, listening meanwhile
            rx = re.compile(pattern)
            assert spin_until(ex, lambda: rx.search(p.output), timeout, [p]), procs.outputs()
            return rx.search(p.output)

        # every estimate of the first learner is counted: matched before anything flows, and
        # the simulator starts once the learner listens to 'transition'
        wait(lambda: est.get_publisher_count() >= 1, alive=[learner])
        sim = procs.start("simulator", {**SIM, "wait_for_subscribers":
                                        ["action", "observation", "transition"]})

        # --- learned from the bag, then again from 2 live episodes (checkpointed after it)
        wait(lambda: len(set(models)) >= 2, alive=[learner, sim])
        log(learner, r"checkpoint saved \(after learning\): [1-9]")
        wait(lambda: len(ends) >= 3)
        _kill(learner)
        for _ in range(25):   # what the dead learner sent is in (it acked nothing after)
            ex.spin_once(timeout_sec=0.02)
        heard_before_kill = len(estimates)
        saved = load_learner_checkpoint(ckpt)
        learner2 = procs.start("learner", learner_params, name="learner2")
        m = log(learner2, r"resumed from checkpoint .*: (\d+) live transitions "
                          r"\((\d+) complete episodes\), model (\S+)")
        resumed, resumed_model = int(m.group(1)), m.group(3)
        assert resumed == saved.n_transitions and resumed_model == saved.model.reward_model_id
        n_models = len(models)
        wait(lambda: len(models) > n_models, alive=[learner2])
        # republished at once, before any new learn; reward_model is latched with depth 1, so a
        # subscriber that matches learner2 late gets only its newest model — check the order
        # in learner2's own log rather than which sample this client happened to get first
        # (the sample can arrive before the line is in the log: wait for the line)
        log(learner2, re.escape(f"published resumed reward model {resumed_model} on"))
        out = learner2.output
        i_pub = out.find(f"published resumed reward model {resumed_model} on")
        i_learned = out.find("learned mce_irl-")
        assert i_pub >= 0 and (i_learned < 0 or i_pub < i_learned), procs.outputs()
        # its next learn uses the bag + the resumed live episodes + new ones
        m = log(learner2, r"learning \(mce\) from 1 bag\(s\) \+ the resumed live "
                          r"transitions: (\d+) episodes")
        assert int(m.group(1)) >= 3 + int(saved.counters["complete_live"]), procs.outputs()
        report("learner_kill", {"transitions_taken_in": heard_before_kill,
                                "in_checkpoint": resumed,
                                "lost_in_flight": heard_before_kill - resumed})
        # (heard - resumed is what the learner took in after its last checkpoint; it can also
        # come out negative by a few dozen: estimates the learner published just before the
        # kill that never left its process. It is reported, not asserted.)

        # --- the executor dies; the simulator re-publishes, the new executor answers
        n = len(ends)
        _kill(exe)
        exe2 = procs.start("executor", EXE, name="executor2")
        wait(lambda: len(ends) >= n + 2, alive=[sim, exe2])
        log(exe2, r"from topic 'reward_model'\) ready", 5)

        # --- the simulator dies mid-episode; the restarted one gets fresh ids, is answered
        _kill(sim)
        last_id = max(ends)
        sim2 = procs.start("simulator", SIM, name="simulator2")
        first2 = int(log(sim2, r"first episode id (\d+)").group(1))
        wait(lambda: sum(e >= first2 for e in ends) >= 2, alive=[sim2, exe2])
        sim2.send(signal.SIGINT)
        assert wait_exit(sim2, 20) == 0, procs.outputs()
    for p in (exe2, learner2):
        p.send(signal.SIGINT)
        assert wait_exit(p, 20) == 0, procs.outputs()

    s1 = sim.summary()  # None: killed
    s2 = sim2.summary()
    assert s1 is None and s2["first_episode_id"] == first2 > last_id, s2
    assert s2["episodes_ended"] >= 2 and set(s2["dropped"]) <= {"stale_step"}, s2
    e2 = exe2.summary()
    assert e2["episodes"] >= 2 and e2["observations_dropped"] == 0, e2
    l2 = learner2.summary()
    assert l2["resumed"]["transitions"] == resumed and l2["learns"] >= 1, l2
    assert l2["live_transitions"] > resumed and l2["checkpoints_saved"] >= 1, l2
    assert not l2["dropped"], l2
    final = load_learner_checkpoint(ckpt)
    assert final.n_transitions >= l2["live_transitions"] - 1000, final.n_transitions
    # the checkpoint holds no pickle: a safetensors header, our format
    head = ckpt.read_bytes()[:4096]
    assert b"mce_irl_ros/learner_checkpoint" in head and not head.startswith(b"\x80")
    assert re.search(r"resumed from checkpoint", learner2.output)
    assert os.path.getsize(ckpt) > 0
