"""The learner's work, apart from ROS: learn from bags and live transitions on a worker
thread, hold the model in use, estimate rewards, checkpoint (no rclpy).

A :class:`LearnerSession` is made from the checked :class:`~mce_irl_ros.learning.learner.config.LearnerSettings`
and the task.  The node feeds it decoded transitions (:meth:`estimate`, :meth:`take_live`) and
drains its results on the ROS thread (:meth:`results`): ``("model", result)`` to publish
(after :meth:`adopt`), ``("fatal", text)`` (exit 1), ``("refused", text)`` (exit 2).  The worker
thread only computes, logs and writes files; everything it hands over goes through the queue.
``log`` is any logger with ``info`` / ``warning`` / ``error`` taking a message (and, ignored by
plain loggers, rclpy's ``throttle_duration_sec``).

What the learner does (the node's parameters, docs/ros_interfaces.md)
---------------------------------------------------------------------
At start-up a background thread discretises the task (``T(s'|s,a)`` estimated by
simulating the MJCF model), reads the Transitions recorded in ``bags`` and learns; with
``live:=true`` transitions heard on ``transition`` are collected too and the reward is
re-learned every ``relearn_every_episodes`` complete episodes (with a ``source`` spec the
live transitions are those the spec makes of its topics' messages, ``ros.live_source``;
``transition`` then only gets estimates). After each learn the model is
published on ``reward_model`` and saved to ``output`` (safetensors). Every well-formed
Transition heard gets a RewardEstimate on ``learned_reward`` (reward of the current model at
the transition's state / action cell, header stamp copied; ``NaN`` with an empty
``reward_model_id`` before the first model exists). Malformed transitions are counted, logged
(rate-limited) and dropped. The learner never subscribes to ``evaluation/true_reward`` and
never reads ``Transition.reward``. Live transitions are also checked for order
(``ros.conversions.SequenceGuard``, in the node): a repeated (episode_id, step), an older
stamp, a step > 0 of a forgotten older episode are counted and dropped (no estimate).

Checkpoints (docs/reliability.md): with ``checkpoint`` set, the learner's state -- the last
model and every live transition it holds, plus its counters and configuration -- is saved
there (safetensors, no pickle; atomically) after each learn and every
``checkpoint_interval_s`` while new transitions come in. With ``resume: true`` a learner
started with that checkpoint present reloads it (and publishes the model at once); without
one it starts fresh, so the same command line serves the first start and every restart.

Neural rewards (``algorithm`` ``airl``, ``gcl`` or ``gan_gcl``; docs/adversarial.md): the
recorded continuous transitions become fixed-length demonstrations and the reward is learned
by AIRL / GCL / GAN-GCL against a stable-baselines3 generator acting in the task's gymnasium
environment (the simulator's MJCF physics; :mod:`mce_irl_ros.learning.adversarial_pipeline`). Progress
lines every ``log_every`` iterations, the loss curves as a PNG (``plot``, rewritten at every
checkpoint), the net as safetensors (``net_output``). ``checkpoint`` then holds the training
state (reward net, discriminator and generator optimisers, iteration, history; safetensors) every
``checkpoint_every`` iterations; ``resume: true`` continues from it up to ``iterations``. The
published RewardModel is the learned ``reward_test`` (AIRL's ``g``) at the grid's cell centres;
each RewardEstimate is the net's ``reward_test`` at the transition's full state. ``snapshot_at``
also saves the net at those iterations (and the end), and ``reward_mean_of_snapshots`` publishes
their standardised mean (``core.reward_nets.MeanRewardNet``) instead of the final net.
``seeds`` (two or more) runs one training per seed, one after another, each with its own
``<file stem>.seed<N>`` files, and publishes the standardised mean of their final nets (what
``reward_mean`` writes from K separate runs). These algorithms learn from bags only (``live``
is refused); live transitions still get estimates.

Gymnasium tasks (``task:=seals/Hopper-v1``, any env the simulator steps; airl / gcl / gan_gcl
only): the bags' Transitions carry the env's observations and its actions normalised to
``[-1, 1]`` (:mod:`mce_irl_ros.tasks.gym_task`), and the generator practises in the same
task (``GymTaskEnv``: the same normalisation, fixed length, absorbed termination). There is
no grid, so nothing is published on ``reward_model``: the reward *is* the net, saved to
``net_output`` (safetensors, ``core.reward_nets.load_reward_net``), and every RewardEstimate
on ``learned_reward`` is its ``reward_test`` at the transition's observation, with the net's
``reward_model_id``. The defaults of the adversarial parameters are then the seals
benchmark's best tested settings (docs/benchmarks.md): 4 generator episodes per iteration,
generator learning rate 3e-4, 8 discriminator steps, a replay buffer of 500 past generator
episodes, g on the full observation, normalised generator observations.

Serving a saved net (``reward_net:=<file>``): the learner learns nothing and puts that net in
use at start-up: an earlier run's ``net_output`` (or a snapshot) or ``reward_mean``'s output
(the standardised mean of several runs' nets). The file is read as safetensors and checked
before anything is published: it must be a reward net, state-only, of this task (its ``task``
metadata, where it has one) and of this task's observation size, else the start is refused
(exit 2). Estimates carry the file's own ``reward_model_id`` (a mean has none: it gets
``mean-<UTC time>-<8 hex of the file's sha256>``). ``bags``, ``live`` and ``checkpoint`` are
refused beside it.

After each learn on a grid task the node also publishes the reward and the expert's / learned
policy's state visitation as latched OccupancyGrids (``LearnResult.expert_visitation``).

Bags (``source``): the project's Transition bags by default; with a source spec
(``io.sources``) any rosbag2 / ROS 1 bag of standard message types, its check report logged
before learning; dataset directories (imitation / LeRobot, ``io.export``) are read either way.
Bags are read before ``T`` is estimated, so an unusable one is refused at once ("no
transitions in bag X", exit 2).  Start-up checks (``learning.startup_checks``): the problem's
memory estimate against ``max_problem_bytes``, the output paths, a flattening ``l2`` (warned).

Bags are checked before learning: a bag recorded for another task (metadata
``custom_data`` ``mce_irl_ros.task``), a ``bag_topic`` of another or unknown type, a
Transition topic recorded with another message definition (type hash) or whose states have
another length refuse the start with a clear error naming the bag and topic (exit 2).

ROS work stays on the executor thread (see ros/runtime.py); the worker thread only
computes, logs and writes the model file, and hands results over through a queue that a
timer drains.
"""
from __future__ import annotations

import math
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.learning.learner import adversarial as adv
from mce_irl_ros.learning.learner.bag_dataset import BagRefused, read_bags
from mce_irl_ros.learning.learner.checkpoint import CheckpointKeeper
from mce_irl_ros.learning.learner.config import LearnerSettings, SettingsError
from mce_irl_ros.learning.learner.live_store import LiveStore, concat_arrays

__all__ = ["LearnerSession", "Stopped"]


class Stopped(Exception):
    """The session is shutting down: the worker abandons its job."""


class LearnerSession:
    def __init__(self, settings: LearnerSettings, task: Any, *, log: Any, state_dim: int,
                 decode: Callable[[Any], Any] | None = None):
        s = self.settings = settings
        self.task, self.log, self.state_dim = task, log, int(state_dim)
        self.decode = decode                        # bag messages -> transitions (ROS layer's)
        self.horizon = int(s.horizon) or task.episode_length
        self.model = None
        self.disc = None                            # the grid of the model in use (point mass)
        self.net_fn = None                          # neural: the net's reward_test (numpy)
        self.live = LiveStore(self.horizon, s.max_live, self.state_dim)
        self.learns = 0
        self.transitions_heard = 0                  # counted by the node
        self.estimates = 0
        self.learn_seconds: list[float] = []
        self.resumed: dict | None = None
        self.served_algorithm = ""                  # reward_net: what made the served reward
        self.adv = adv.AdversarialState()
        self.ck = CheckpointKeeper(self)
        self._jobs: queue.Queue[dict | None] = queue.Queue()
        self._results: queue.Queue[tuple] = queue.Queue()
        self.busy = True                            # the start-up job is queued by start()
        self._stop = threading.Event()
        self.worker: threading.Thread | None = None
        if s.neural:
            adv.set_threads(self)

    # ------------------------------------------------------------------ start-up
    def resume(self, accept: Callable[[Any], Any] | None = None) -> None:
        """``resume``: reload the checkpoint if there is one (SettingsError when it cannot be
        used); ``accept(episode_id, step, stamp_ns)`` sees each live transition read back (the
        order guard)."""
        s = self.settings
        if not s.resume:
            return
        if s.neural:
            for path in adv.checkpoints(s):
                if os.path.exists(path):
                    adv.check_checkpoint(self, path)
        elif os.path.exists(s.checkpoint):
            self.ck.load(accept)
        else:
            self.log.info(f"no checkpoint at {s.checkpoint} yet: starting fresh")

    def start(self) -> None:
        """Start the worker thread on the start-up job (bags, resumed live transitions)."""
        s, t = self.settings, self.task
        where = (f"task {t.name} ({self.state_dim}-d observations, {t.action_dim}-d actions), "
                 f"net {s.net_output or '(none)'}" if s.gym else
                 f"grid {list(s.bins)}, output {s.output or '(none)'}")
        self.worker = threading.Thread(target=self._work, name="learner-worker", daemon=True)
        self.worker.start()
        self._jobs.put({"kind": "start", "live": self.live.arrays()})
        self.log.info(f"learner: algorithm {s.algorithm}, bags {s.bags or '[]'}, live "
                      f"{s.live}, H {self.horizon}, {where}")

    def serve(self):
        """``reward_net``: load and check the file (SettingsError), put it in use at once."""
        from mce_irl_ros.learning.adversarial.serving import serve
        from mce_irl_ros.tasks.grid import GridDiscretiser

        s = self.settings
        disc = None if s.gym else GridDiscretiser(self.task.arena.low, self.task.arena.high,
                                                  s.bins)
        try:
            served = serve(s.reward_net, task=self.task.name, obs_dim=self.state_dim,
                           horizon=self.horizon, discretiser=disc)
        except ValueError as exc:
            raise SettingsError(f"parameter 'reward_net': {exc}") from None
        self.model, self.disc, self.net_fn = served.model, disc, served.reward_fn
        self.served_algorithm = served.served.algorithm
        return served

    # ------------------------------------------------------------------ estimates / live
    def action_index(self, td) -> int:
        """The grid action of a transition (0 on a gymnasium task; < 0 unusable)."""
        return 0 if self.settings.gym else int(pl.action_indices([td.action])[0])

    def estimate(self, td, action_index: int) -> tuple[float, str]:
        """(reward, reward_model_id) of the model in use at the transition (NaN, '' before
        the first model)."""
        m = self.model
        if m is None:
            return math.nan, ""
        if self.net_fn is not None:   # neural: reward_test (AIRL's g) at the full state
            return (float(self.net_fn(np.asarray(td.state, dtype=np.float64).reshape(1, -1))[0]),
                    m.reward_model_id)
        s = int(self.disc.index(td.state[:2]))
        r = m.reward[s] if m.state_only else m.reward[s, action_index]
        return float(r), m.reward_model_id

    def take_live(self, td, action_index: int) -> None:
        """Store a live transition (sliding the window past the cap) and re-learn when due."""
        self.live.add(td, action_index)
        if self.live.over_cap() and self.live.slide():
            self.log.info(f"live store reached max_live_transitions={self.live.max_live}: the "
                          "oldest episodes are forgotten from now on (a sliding window)")
        self.maybe_relearn()

    def maybe_relearn(self) -> None:
        if self.busy or not self.live.due(self.settings.relearn_every):
            return
        self.live.mark_learned()
        self.busy = True
        self._jobs.put({"kind": "learn", "live": self.live.store.arrays(),
                        "reason": f"{self.live.complete} complete live episodes"})

    # ------------------------------------------------------------------ results (ROS thread)
    def results(self) -> Iterator[tuple[str, Any]]:
        """The worker's results so far (``idle`` is handled here)."""
        while True:
            try:
                kind, payload = self._results.get_nowait()
            except queue.Empty:
                return
            if kind == "idle":
                self.busy = False
                self.maybe_relearn()
            else:
                yield kind, payload

    def adopt(self, result) -> None:
        """Put a learned result in use (ROS thread)."""
        m = result.model
        self.disc = None if self.settings.gym else m.discretiser()
        if self.settings.neural:
            adv.adopt(self, result)
        self.model = m
        self.learns += 1
        self.learn_seconds.append(result.seconds)

    def checkpoint_after_learning(self) -> None:
        """Once the learned model is published: the tabular learner's checkpoint."""
        if self.settings.checkpoint and not self.settings.neural:
            self.ck.save("after learning")

    # ------------------------------------------------------------------ worker thread
    def _work(self) -> None:
        problem = None
        bag_arrays: dict = {}
        s = self.settings
        while True:
            job = self._jobs.get()
            if job is None or self._stop.is_set():
                return
            try:
                if job["kind"] == "start" and s.bags:   # bags first: a refusal comes at once
                    try:
                        bag_arrays = self._read_bags()
                    except BagRefused as exc:
                        self._results.put(("refused", f"refusing the bags: {exc}"))
                        self._results.put(("idle", None))
                        continue
                if problem is None and not s.neural:
                    problem = self._make_problem()
                if job["kind"] == "start":
                    if s.bags:
                        src = f"{len(s.bags)} bag(s)"
                        if job.get("live"):
                            src += " + the resumed live transitions"
                        self._learn(problem, concat_arrays(bag_arrays, job.get("live") or {}), src)
                    else:
                        where = ("the source spec's topics" if str(s.values.get("source", "")
                                                                    ).strip() not in
                                 ("", "builtin:transition") else "'transition'")
                        self.log.info(f"waiting for {s.relearn_every} complete live "
                                      f"episodes of {self.horizon} steps on {where}")
                else:
                    self._learn(problem, concat_arrays(bag_arrays, job["live"]), job["reason"])
            except Stopped:
                return
            except BagRefused as exc:  # e.g. a checkpoint of other demonstrations: exit 2
                self._results.put(("refused", f"refusing to learn: {exc}"))
            except (ValueError, OSError) as exc:
                msg = f"learning failed: {exc}"
                if job["kind"] == "start" and not s.live:
                    self._results.put(("fatal", msg))
                else:
                    self.log.error(msg)
            except Exception as exc:  # a bug: log the traceback and stop the node (exit 1)
                self.log.error(traceback.format_exc())
                self._results.put(("fatal", f"learner worker crashed: {type(exc).__name__}: {exc}"))
            self._results.put(("idle", None))

    def stopping(self) -> bool:
        return self._stop.is_set()

    def _make_problem(self) -> pl.Problem:
        s = self.settings
        S = s.bins[0] * s.bins[1]
        self.log.info(f"estimating T(s'|s,a) by simulating the MJCF model: {S} cells x "
                      f"{self.task.n_actions} actions x {s.samples_per_pair} samples")
        t0 = time.perf_counter()
        problem = pl.make_problem(self.task, bins=s.bins, samples_per_pair=s.samples_per_pair,
                                  seed=s.transition_seed, horizon=self.horizon)
        self.log.info(f"T estimated in {time.perf_counter() - t0:.2f} s ({problem.mdp}, "
                      f"{int(problem.estimate.blocked_cells.sum())} blocked cells)")
        return problem

    def _read_bags(self) -> dict:
        s = self.settings
        return read_bags(s.bags, decode=self.decode, action_index=self.action_index,
                         task=self.task.name, state_dim=self.state_dim, bag_topic=s.bag_topic,
                         log=self.log, source=s.values.get("source", ""), horizon=self.horizon)

    def _learn(self, problem: pl.Problem | None, arrays: dict, source: str) -> None:
        s = self.settings
        if s.neural:
            return self._results.put(("model", adv.learn(self, arrays, source)))
        demos = pl.build_demonstrations(arrays["state"], arrays["action"], arrays["next_state"],
                                        arrays["episode_id"], arrays["step"], problem.discretiser,
                                        self.horizon, n_actions=problem.mdp.n_actions)
        self.log.info(f"learning ({s.algorithm}) from {source}: {demos.summary()}")
        t_last = [0.0]

        def progress(it, theta, hist):
            if self._stop.is_set():
                raise Stopped()
            now = time.perf_counter()
            if now - t_last[0] >= 0.5 or it == 1:
                t_last[0] = now
                self.log.info(f"{s.algorithm} iteration {it}: feature gap "
                              f"{hist['feature_gap'][-1]:.3e}, log-likelihood "
                              f"{hist['log_likelihood'][-1]:.6g}")

        result = pl.learn_reward(problem, demos, algorithm=s.algorithm, callback=progress,
                                 metadata={"source": source, "bags": s.bags},
                                 **s.tabular.as_kwargs())
        m, irl = result.model, result.irl
        self.log.info(f"learned {m.reward_model_id} in {result.seconds:.2f} s: {irl.iterations} "
                      f"iterations, converged {irl.converged}, feature gap {irl.feature_gap:.3e} "
                      f"({irl.message})")
        self.save_model(m)
        self._results.put(("model", result))

    def save_model(self, model) -> None:
        if self.settings.output:
            from mce_irl_ros.io.reward_model import save_reward_model

            path = save_reward_model(model, self.settings.output)
            self.log.info(f"saved reward model to {path}")

    # ------------------------------------------------------------------ summary / shutdown
    def summary(self) -> dict:
        s = self.settings
        out = {
            "algorithm": self.served_algorithm or s.algorithm, "learns": self.learns,
            "reward_model_id": self.model.reward_model_id if self.model else "",
            "live_transitions": len(self.live), "complete_live_episodes": self.live.complete,
            "live_dropped_transitions": self.live.dropped,
            "live_dropped_episodes": self.live.dropped_episodes,
            "learn_seconds": [round(x, 3) for x in self.learn_seconds],
            "output": s.output, "checkpoints_saved": self.ck.saved,
            "resumed": self.resumed, "reward_net": s.reward_net,
        }
        if s.neural:
            out.update(adv.summary(self))
        return out

    def stop(self, timeout: float = 10.0) -> bool:
        """Stop the worker (a learn is cut at its next iteration) and wait for it; False if it
        is still running after ``timeout`` s."""
        self._stop.set()
        self._jobs.put(None)
        if self.worker is not None:
            self.worker.join(timeout)
            return not self.worker.is_alive()
        return True
