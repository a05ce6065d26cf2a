"""The learner session's adversarial path (airl / gcl / gan_gcl; no rclpy): one learn or the
mean of several seeds' runs with the learner's progress lines, its checkpoint checks at
start-up, the net put in use, and its summary fields.  Functions of a
:class:`~mce_irl_ros.learning.learner.session.LearnerSession`.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

from mce_irl_ros.learning.adversarial.config import seed_path, set_torch_threads
from mce_irl_ros.learning.adversarial.data import gym_task_env_factory, point_mass_env_factory
from mce_irl_ros.learning.adversarial.ensembles import learn_adversarial_seeds
from mce_irl_ros.learning.adversarial.learn import learn_adversarial
from mce_irl_ros.learning.adversarial.run import AdversarialRun, reward_test_fn
from mce_irl_ros.learning.learner.bag_dataset import BagRefused
from mce_irl_ros.learning.learner.config import SettingsError

__all__ = ["AdversarialState", "set_threads", "checkpoints", "check_checkpoint", "learn",
           "adopt", "summary"]


@dataclass
class AdversarialState:
    """What the summary reports of the adversarial learns."""

    iterations: int = 0
    env_steps: int = 0
    snapshots: list = field(default_factory=list)   # reward nets saved at snapshot_at (and the end)
    members: list = field(default_factory=list)     # seeds: each run's net (the published: their mean)
    torch_threads: int = 1


def set_threads(session) -> None:
    session.adv.torch_threads = set_torch_threads(session.settings.torch_threads)


def checkpoints(settings) -> list[str]:
    """The checkpoint files a resume reads: ``checkpoint``, or with ``seeds`` each seed's."""
    return [seed_path(settings.checkpoint, s) for s in settings.seeds] or [settings.checkpoint]


def check_checkpoint(session, path: str) -> None:
    """At start-up: a checkpoint to resume must be ours and of this algorithm (SettingsError)."""
    try:
        st = AdversarialRun.read_checkpoint_state(path)
    except Exception as exc:
        raise SettingsError(f"parameter 'checkpoint': {path!r} cannot be resumed: "
                            f"{exc}") from None
    algorithm = session.settings.algorithm
    if st.get("algorithm") != algorithm:
        raise SettingsError(f"checkpoint {path!r} is of algorithm "
                            f"{st.get('algorithm')!r}, this learner runs {algorithm!r}")
    it = int(st.get("iteration", 0))
    if session.settings.seeds:   # the iteration each seed's run resumes at
        session.resumed = dict(session.resumed or {}, **{path: it})
    else:
        session.resumed = {"iteration": it}


def learn(session, arrays: dict, source: str):
    """One adversarial learn (or the mean of ``seeds``' runs) from transition ``arrays``:
    the result to put in use (its ``net_copy``: the published net)."""
    from mce_irl_ros.learning.learner.session import Stopped
    from mce_irl_ros.tasks.grid import GridDiscretiser

    s, log, task = session.settings, session.log, session.task
    cfg, algorithm, seeds = s.adversarial, s.algorithm, s.seeds
    disc = None if s.gym else GridDiscretiser(task.arena.low, task.arena.high, s.bins)

    def progress(it, last, seed=None):
        if it % s.log_every == 0 or it == 1 or it == cfg.iterations:
            loss = last.get("disc_loss", last.get("loss", math.nan))
            acc = ""
            if "disc_acc_expert" in last:
                acc = (f", accuracy expert {last['disc_acc_expert']:.3f} generator "
                       f"{last['disc_acc_gen']:.3f}")
            run = "" if seed is None else f" (seed {seed})"
            log.info(f"{algorithm}{run} iteration {it}/{cfg.iterations}: loss {loss:.4f}"
                     f"{acc}, generator objective {last.get('gen_objective', math.nan):.3f}, "
                     f"entropy {last.get('gen_entropy', math.nan):.3f}, "
                     f"{int(last.get('env_steps', 0))} env steps, "
                     f"{last.get('wall_time', 0.0):.1f} s")

    if s.gym:
        env_fn = gym_task_env_factory(task.name, session.horizon)
    else:
        env_fn = point_mass_env_factory(task.model_path or None, session.horizon)
    log.info(f"learning ({algorithm}) from {source}"
             + (f": the mean of {len(seeds)} runs, seeds {list(seeds)}" if seeds else ""))
    common = dict(horizon=session.horizon, env_fn=env_fn, config=cfg, discretiser=disc,
                  task_name=task.name, checkpoint=s.checkpoint, resume=s.resume,
                  checkpoint_every=s.checkpoint_every, should_stop=session.stopping,
                  net_output=s.net_output, plot_output=s.plot, policy_output=s.policy_output,
                  metadata={"source": source, "bags": s.bags}, info=log.info)
    try:
        if seeds:
            res = learn_adversarial_seeds(algorithm, arrays, seeds=seeds,
                                          progress=lambda seed, it, last: progress(it, last, seed),
                                          **common)
        else:
            res = learn_adversarial(algorithm, arrays, progress=progress,
                                    snapshot_at=s.snapshot_at, reward_mean=s.reward_mean, **common)
    except ValueError as exc:
        if "checkpoint" in str(exc):
            raise BagRefused(str(exc)) from None
        raise
    if session.stopping():
        raise Stopped()
    _log_result(session, res)
    session.save_model(res.model)
    for path, what in ((res.net_path, "reward net"), (res.plot_path, "loss curves")):
        if path:
            log.info(f"saved {what} to {path}")
    if res.policy_path:
        log.info(f"saved the generator's policy to {res.policy_path} (demonstrator "
                 "policy:=sb3 sb3_policy:=<it>)")
    res.net_copy = copy.deepcopy(res.net).eval()    # the published net (the snapshots' mean, if asked)
    return res


def _log_result(session, res) -> None:
    m, run, seeds = res.model, res.run, session.settings.seeds
    h = run.history
    if seeds:
        session.log.info(f"learned {m.reward_model_id} in {res.seconds:.2f} s: the standardised "
                         f"mean of {len(seeds)} runs' rewards (seeds {list(seeds)}, "
                         f"{m.metadata['env_steps']} environment steps in all); the runs' nets: "
                         f"{', '.join(res.member_paths)}")
    else:
        session.log.info(
            f"learned {m.reward_model_id} in {res.seconds:.2f} s: {run.iteration} "
            f"iterations, {run.env_steps} environment steps"
            + (f" (resumed at iteration {res.resumed_from})" if res.resumed_from else "")
            + (f", final accuracy expert {h['disc_acc_expert'][-1]:.3f} generator "
               f"{h['disc_acc_gen'][-1]:.3f}" if h.get("disc_acc_expert") else ""))


def adopt(session, result) -> None:
    """Put a learned net in use (ROS thread): numpy reward_test, the summary's counts."""
    m, a = result.model, session.adv
    session.net_fn = reward_test_fn(result.net_copy)   # numpy in / out (an MLP's: numpy)
    a.iterations = int(m.metadata["iterations"])       # with seeds: the runs together
    a.env_steps = int(m.metadata["env_steps"])
    a.snapshots = list(result.snapshot_paths)
    a.members = list(result.member_paths)


def summary(session) -> dict[str, Any]:
    s, a = session.settings, session.adv
    return {"iterations": a.iterations, "env_steps": a.env_steps, "net_output": s.net_output,
            "plot": s.plot, "policy_output": s.policy_output, "snapshots": a.snapshots,
            "reward_mean_of_snapshots": s.reward_mean, "seeds": list(s.seeds),
            "member_nets": a.members, "torch_threads": a.torch_threads}
