"""learner: learns a reward by MCE IRL from bags and/or the live ``transition`` topic.

Graph (docs/ros_interfaces.md)::

    transition (Transition)  -->  learner  -->  learned_reward (RewardEstimate, one per transition)
                                           -->  reward_model   (RewardModel, TRANSIENT_LOCAL, depth 1)

At start-up a background thread discretises the task (``T(s'|s,a)`` estimated by
simulating the MJCF model), reads the Transitions recorded in ``bags`` and learns; with
``live:=true`` transitions heard on ``transition`` are collected too and the reward is
re-learned every ``relearn_every_episodes`` complete episodes. After each learn the model is
published on ``reward_model`` and saved to ``output`` (safetensors). Every well-formed
Transition heard gets a RewardEstimate on ``learned_reward`` (reward of the current model at
the transition's state / action cell, header stamp copied; ``NaN`` with an empty
``reward_model_id`` before the first model exists). Malformed transitions are counted, logged
(rate-limited) and dropped. The learner never subscribes to ``evaluation/true_reward`` and
never reads ``Transition.reward``. Live transitions are also checked for order
(:class:`~mce_irl_ros.ros.conversions.SequenceGuard`): a repeated (episode_id, step), an older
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

Bags are checked before learning: a bag recorded for another task (metadata
``custom_data`` ``mce_irl_ros.task``), a ``bag_topic`` of another or unknown type, a
Transition topic recorded with another message definition (type hash) or whose states have
another length refuse the start with a clear error naming the bag and topic (exit 2).

ROS work stays on the executor thread (see nodes/_common.py); the worker thread only
computes, logs and writes the model file, and hands results over through a queue that a
timer drains.

Example::

    learner --ros-args -p bags:="['bags/expert']" -p exit_after_learning:=true
    learner --ros-args --params-file config/learner.yaml -p live:=true
    learner --ros-args -p task:=seals/Hopper-v1 -p algorithm:=airl -p bags:="['bags/hopper']"
    learner --ros-args -p task:=seals/Swimmer-v1 -p reward_net:=runs/mean3.net.safetensors
"""
from __future__ import annotations

import math
import os
import queue
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from mce_irl_ros.io.reward_model import (
    LearnerCheckpoint,
    RewardModelFileError,
    empty_live_columns,
    load_learner_checkpoint,
    save_learner_checkpoint,
    save_reward_model,
)
from mce_irl_ros.learning import adversarial_pipeline as ap
from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.conversions import (
    ConversionError,
    reward_estimate_msg,
    reward_model_msg,
    transition_from_msg,
)
from mce_irl_ros.ros.runtime import (
    QOS_DATA,
    QOS_LATCHED,
    TASK_KEY,
    ConfigError,
    DropCounter,
    NodeBase,
    make_task,
    run,
)
from mce_irl_ros.tasks.gym_task import is_gym_task

TRANSITION_TYPE = "mce_irl_interfaces/msg/Transition"
DEFAULT_OUTPUT_NAME = "reward_model.safetensors"
#: Action bins per axis of the 9 discrete "king moves" ({-1, 0, 1} x {-1, 0, 1}).
ACTION_BINS_PER_AXIS = 3
#: Defaults of the adversarial parameters that differ between the point mass and a
#: gymnasium task (the point-mass and the seals benchmark settings, docs/benchmarks.md). A
#: gymnasium task's are the best configuration the benchmark tested on seals/Swimmer-v1:
#: 8 discriminator steps and a buffer of 500 past generator episodes (0.95 +- 0.02 of the
#: expert for a PPO retrained on the reward, six seeds fixed in advance); Hopper's tested
#: configuration is config/learner_airl_hopper.yaml.
ADVERSARIAL_DEFAULTS = {
    "point_mass": {"gen_episodes": 16, "gen_lr": 1e-3, "disc_steps": 16, "replay_episodes": 1000,
                   "reward_inputs": "position", "normalize_obs": False, "reward_input_norm": False},
    "gym": {"gen_episodes": 4, "gen_lr": 3e-4, "disc_steps": 8, "replay_episodes": 500,
            "reward_inputs": "state", "normalize_obs": True, "reward_input_norm": False},
}


def reward_model_to_msg(model: pl.RewardModel, stamp_ns: int | None = None):
    """mce_irl_interfaces/RewardModel for a :class:`~mce_irl_ros.learning.pipeline.RewardModel`."""
    return reward_model_msg(
        model.reward, reward_model_id=model.reward_model_id, algorithm=model.algorithm,
        task=model.task, num_states=model.n_states, num_actions=model.num_actions,
        grid_low=model.grid_low, grid_high=model.grid_high, grid_bins=model.grid_bins,
        num_action_bins=ACTION_BINS_PER_AXIS, discount=model.discount, horizon=model.horizon,
        metadata=model.metadata, stamp_ns=stamp_ns)


class _Transitions:
    """Columns of well-formed transitions; episodes are keyed by (source, topic, episode_id)."""

    def __init__(self):
        self.keys: dict[tuple[str, str, int], int] = {}
        self._next_key = 0
        self.cols: dict[str, list] = {k: [] for k in ("state", "action", "next_state", "key",
                                                      "step", "episode_id", "stamp_ns",
                                                      "raw_action")}

    def add(self, source: str, topic: str, td, action_index: int) -> int:
        ek = (source, topic, td.episode_id)
        key = self.keys.get(ek)
        if key is None:   # numbered in order of arrival, never reused (drop_oldest)
            key = self.keys[ek] = self._next_key
            self._next_key += 1
        for k, v in (("state", td.state), ("action", action_index), ("next_state", td.next_state),
                     ("key", key), ("step", td.step), ("episode_id", td.episode_id),
                     ("stamp_ns", td.stamp_ns), ("raw_action", td.action)):
            self.cols[k].append(v)
        return key

    def drop_oldest(self, keep: int) -> tuple[list, int]:
        """Forget whole episodes, oldest first, until at most ``keep`` transitions remain;
        returns (the dropped episode keys, transitions dropped)."""
        n = len(self)
        if n <= keep:
            return [], 0
        counts: dict[int, int] = {}
        for k in self.cols["key"]:
            counts[k] = counts.get(k, 0) + 1
        dropped, left = set(), n
        for k in sorted(counts):                 # keys are numbered in order of arrival
            if left <= keep:
                break
            dropped.add(k)
            left -= counts[k]
        mask = [k not in dropped for k in self.cols["key"]]
        for name, col in self.cols.items():
            self.cols[name] = [v for v, m in zip(col, mask) if m]
        self.keys = {ek: k for ek, k in self.keys.items() if k not in dropped}
        return sorted(dropped), n - left

    def columns(self) -> dict:
        """The checkpoint columns (reward_model_io.CHECKPOINT_COLUMNS)."""
        n = len(self)
        if not n:
            return empty_live_columns(conv.STATE_DIM)
        return {
            "state": np.asarray(self.cols["state"], dtype=np.float64).reshape(n, -1),
            "next_state": np.asarray(self.cols["next_state"], dtype=np.float64).reshape(n, -1),
            "action": np.asarray(self.cols["action"], dtype=np.int64),
            "episode_id": np.asarray(self.cols["episode_id"], dtype=np.uint64),
            "step": np.asarray(self.cols["step"], dtype=np.int64),
            "stamp_ns": np.asarray(self.cols["stamp_ns"], dtype=np.int64),
        }

    def __len__(self) -> int:
        return len(self.cols["step"])

    def arrays(self) -> dict:
        n = len(self)
        return {
            "state": np.asarray(self.cols["state"], dtype=np.float64).reshape(n, -1),
            "action": np.asarray(self.cols["action"], dtype=np.int64),
            "next_state": np.asarray(self.cols["next_state"], dtype=np.float64).reshape(n, -1),
            "episode_id": np.asarray(self.cols["key"], dtype=np.int64),
            "step": np.asarray(self.cols["step"], dtype=np.int64),
            "raw_action": list(self.cols["raw_action"]),   # as recorded (continuous commands)
        }


def _concat(a: dict, b: dict) -> dict:
    if not a or not len(a["step"]):
        return b
    if not b or not len(b["step"]):
        return a
    off = int(a["episode_id"].max()) + 1
    out = {k: (a[k] + b[k]) if isinstance(a[k], list) else np.concatenate([a[k], b[k]])
           for k in a if k in b}
    out["episode_id"] = np.concatenate([a["episode_id"], b["episode_id"] + off])
    return out


class Learner(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("learner", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        P = self.param
        task = P("task", "point_mass", "The task the bags were recorded in, as the simulator's "
                 "'task': 'point_mass' (the built-in point mass; every algorithm) or a gymnasium "
                 "env id with a Box action space (e.g. seals/Hopper-v1; airl / gcl / gan_gcl "
                 "only: the reward is a net on the full observation, no grid).")
        self.gym = is_gym_task(task)
        self.bags: list[str] = [str(b) for b in P(
            "bags", [], "Bag directories (rosbag2 layout, MCAP) whose Transitions are learned from "
            "at start-up; may be empty when live is true.")]
        self.live: bool = P("live", False, "Also learn from Transitions heard on the live "
                            "'transition' topic (re-learning every relearn_every_episodes).")
        self.reward_net: str = P(
            "reward_net", "", "Serve this saved reward net instead of learning: a net_output "
            "file (or snapshot) of an earlier airl / gcl / gan_gcl run of this task, or "
            "reward_mean's output (safetensors, nothing unpickled). Every well-formed Transition "
            "then gets its reward_test on 'learned_reward' at once (the point mass: also the grid "
            "RewardModel on 'reward_model'); no bags, no live learning; '' = learn.")
        algorithm = P("algorithm", "mce", "IRL algorithm: 'mce' (maximum causal entropy IRL), "
                      "'me' (maximum entropy IRL, eq. 56, for comparison), or a neural reward "
                      "learned with a stable-baselines3 generator: 'airl', 'gcl', 'gan_gcl'.")
        self.algorithm = _check_algorithm(algorithm)
        self.neural = self.algorithm in ap.ALGORITHMS
        if self.gym and not self.neural and not self.reward_net:
            raise ConfigError(f"parameter 'algorithm': {self.algorithm!r} learns a tabular reward "
                              f"on the point-mass grid; task {task!r} has continuous states: use "
                              "airl, gcl or gan_gcl")
        self.relearn_every: int = P(
            "relearn_every_episodes", 10, "Live mode: learn (again) after every this many new "
            "complete live episodes.", minimum=1)
        self.max_live: int = P(
            "max_live_transitions", 1_000_000, "Live mode: keep at most this many live "
            "transitions (in memory and in the checkpoint); past it the oldest whole episodes "
            "are forgotten, so a long live run learns from a sliding window (a few hundred "
            "bytes per transition). 0 = no limit.", minimum=0)
        self.output: str = P("output", "", "Path of the reward model file written after each learn "
                             f"(default: <first bag>/{DEFAULT_OUTPUT_NAME}; live-only runs without "
                             "it save nothing).")
        bins = P("grid_bins", [12, 12], "Position grid cells per axis (x, y) over the arena.")
        if len(bins) != 2 or any(isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in bins):
            raise ConfigError(f"parameter 'grid_bins' must be two positive integers, got {bins!r}")
        self.bins = tuple(int(b) for b in bins)
        self.samples_per_pair: int = P(
            "samples_per_pair", 32, "Simulated control steps per (cell, action) to estimate "
            "T(s'|s,a) from the MJCF model.", minimum=1)
        self.transition_seed: int = P("transition_seed", 0, "Seed of the T(s'|s,a) estimate.",
                                      minimum=0)
        horizon = P("horizon", 0, "Demonstration horizon H in steps (0 = the task's episode "
                    "length); episodes need steps 0..H-1.", minimum=0)
        self.features: str = P("features", "state", "Reward features (one-hot): 'state' for r(s) "
                               "or 'state_action' for r(s, a).", choices=pl.FEATURES)
        self.method: str = P("method", "", "Optimiser ('' = newton for mce, lbfgs for me).",
                             choices=("", "newton", "lbfgs", "gradient", "adam"))
        self.max_iter: int = P("max_iter", 100, "Maximum IRL iterations per learn.", minimum=1)
        self.gap_tol: float = P("gap_tol", 1e-3, "Stop when the sup-norm feature-expectation gap "
                                "(regularised gradient when l2 > 0) is below this.", minimum=0.0,
                                exclusive_minimum=True)
        self.l2: float = P("l2", 1e-2, "Ridge penalty on the reward weights (MAP estimate).",
                           minimum=0.0)
        self.exit_after_learning: bool = P(
            "exit_after_learning", False, "Exit (code 0) once the first model is learned, "
            "published and saved (scripted runs).")
        self.bag_topic: str = P("bag_topic", "", "Transition topic to read from the bags ('' = "
                                f"every {TRANSITION_TYPE} topic).")
        model_path = P("model_path", "", "MJCF model of the task ('' = packaged); must be the "
                       "simulator's.")
        self.checkpoint: str = P("checkpoint", "", "Learner state file (safetensors): the last "
                                 "model and the live transitions, saved after each learn and "
                                 "every checkpoint_interval_s; '' = no checkpoints.")
        self.resume: bool = P("resume", False, "At start-up reload 'checkpoint' if it exists "
                              "(a missing one starts fresh; a bad or mismatched one is an "
                              "error).")
        self.checkpoint_interval_s: float = P(
            "checkpoint_interval_s", 5.0, "Also save the checkpoint this often while new live "
            "transitions come in.", minimum=0.0, exclusive_minimum=True)
        self._declare_neural()
        if self.resume and not self.checkpoint:
            raise ConfigError("parameter 'resume' is true but 'checkpoint' is empty")
        if self.reward_net and (self.bags or self.live or self.checkpoint):
            given = [k for k, v in (("bags", self.bags), ("live", self.live),
                                    ("checkpoint", self.checkpoint)) if v]
            raise ConfigError(f"parameter 'reward_net': serving {self.reward_net!r} learns nothing, but "
                              f"{' and '.join(given)} asked for learning; give one or the other")
        if self.neural and self.live:
            raise ConfigError(f"algorithm {self.algorithm!r} learns from bags only (live:=true "
                              "is for mce / me); live transitions still get reward estimates")
        if not self.bags and not self.live and not self.reward_net:
            raise ConfigError("nothing to learn from: give bags:=[...] and/or live:=true "
                              "(or reward_net:=<file> to serve a saved net)")
        for b in self.bags:
            if not os.path.exists(b):
                raise ConfigError(f"parameter 'bags': {b!r} does not exist")
        if not self.output and self.bags:
            self.output = str(Path(self.bags[0]) / DEFAULT_OUTPUT_NAME)
        if self.neural and self.output:
            stem = self.output[:-len(".safetensors")] if self.output.endswith(".safetensors") \
                else self.output
            self.net_output = self.net_output or f"{stem}.net.safetensors"
            self.plot = self.plot or f"{stem}.curves.png"
            self.policy_output = self.policy_output or f"{stem}.policy.safetensors"
        if self.gym:   # no grid model to write: the net file is the reward
            self.output = ""

        self.task = make_task(task, model_path, int(horizon) if self.gym else 0)
        if self.gym:
            self.task.close()   # its dimensions and length are what the learner needs
        self.horizon = int(horizon) or self.task.episode_length
        self.state_dim = getattr(self.task, "obs_dim", conv.STATE_DIM)
        self.action_dim = getattr(self.task, "action_dim", conv.CONTINUOUS_ACTION_DIM)
        self.n_discrete = self.task.n_actions
        self.log = self.get_logger()
        for b in self.bags:
            self._check_bag(b)

        # --- state shared with the worker (guarded by the GIL + the queue hand-over)
        self.model: pl.RewardModel | None = None
        self._disc = None
        self._live = _Transitions()
        self._live_steps: dict[int, set] = {}
        self._complete_live = 0
        self._live_dropped = 0            # live transitions forgotten (max_live_transitions)
        self._live_dropped_episodes = 0
        self._complete_at_last_learn = 0
        self._jobs: queue.Queue[dict | None] = queue.Queue()
        self._results: queue.Queue[tuple] = queue.Queue()
        self._busy = True              # the start-up job is queued below
        self._learns = 0
        self._transitions_heard = 0
        self._estimates = 0
        self._learn_seconds: list[float] = []
        self.drops = DropCounter(self, "transition")
        self.guard = conv.SequenceGuard("transition")
        self._saved_len = 0            # live transitions in the last checkpoint
        self._saved_model = None
        self._checkpoints = 0
        self._resumed: dict | None = None
        self._net = None               # neural: the published net's reward_test (numpy; ROS thread only)
        self._adv_iterations = 0
        self._adv_env_steps = 0
        self._snapshots: list[str] = []   # reward nets saved at snapshot_at (and the end)
        self._members: list[str] = []     # seeds: each seed's run's net (the published one is their mean)
        if self.neural and self.resume:
            for ck in [ap.seed_path(self.checkpoint, s) for s in self.seeds] or [self.checkpoint]:
                if os.path.exists(ck):
                    self._check_adversarial_checkpoint(ck)
        elif self.resume and os.path.exists(self.checkpoint):
            self._load_checkpoint()
        elif self.resume:
            self.log.info(f"no checkpoint at {self.checkpoint} yet: starting fresh")

        self.model_pub = self.create_publisher(_msg("RewardModel"), "reward_model", QOS_LATCHED)
        self.estimate_pub = self.create_publisher(_msg("RewardEstimate"), "learned_reward", QOS_DATA)
        self.create_subscription(_msg("Transition"), "transition", self.on_transition, QOS_DATA)
        self.create_timer(0.05, self.on_timer)
        if self.checkpoint and not self.neural:
            self.create_timer(self.checkpoint_interval_s, self._periodic_checkpoint)
        if self.model is not None:  # resumed: publish the model at once (latched)
            self.model_pub.publish(reward_model_to_msg(self.model, stamp_ns=self.now_ns()))
            self.log.info(f"published resumed reward model {self.model.reward_model_id} on "
                          f"{self.model_pub.topic_name}")

        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        if self.reward_net:
            self._serve()
            return
        self._worker = threading.Thread(target=self._work, name="learner-worker", daemon=True)
        self._worker.start()
        self._jobs.put({"kind": "start", "live": self._live.arrays() if len(self._live) else {}})
        where = (f"task {self.task.name} ({self.state_dim}-d observations, {self.action_dim}-d "
                 f"actions), net {self.net_output or '(none)'}" if self.gym else
                 f"grid {list(self.bins)}, output {self.output or '(none)'}")
        self.log.info(f"learner: algorithm {self.algorithm}, bags {self.bags or '[]'}, live "
                      f"{self.live}, H {self.horizon}, {where}")

    def _serve(self) -> None:
        """reward_net: load the file, check it fits this task, and put it in use at once."""
        try:
            served = ap.load_served_net(self.reward_net, task=self.task.name, obs_dim=self.state_dim)
        except ValueError as exc:
            raise ConfigError(f"parameter 'reward_net': {exc}") from None
        meta = {"source": "served", "net_file": self.reward_net, "file_metadata": served.metadata}
        if self.gym:
            self.model = ap.NetRewardModel(served.algorithm, self.task.name, self.state_dim, self.horizon,
                                           served.reward_model_id, self.reward_net, meta)
        else:   # the point mass: the grid model too, as a learned one is published
            from mce_irl_ros.tasks.grid import GridDiscretiser

            disc = GridDiscretiser(self.task.arena.low, self.task.arena.high, self.bins)
            self.model = ap.reward_model_from_net(served.net, disc, algorithm=served.algorithm,
                                                  horizon=self.horizon, task=self.task.name, metadata=meta,
                                                  reward_model_id=served.reward_model_id)
            self._disc = disc
            self.model_pub.publish(reward_model_to_msg(self.model, stamp_ns=self.now_ns()))
        self._net = ap.reward_test_fn(served.net)
        self.algorithm = served.algorithm   # what made the served reward (the summary's "algorithm")
        where = "" if self.gym else f"; its grid RewardModel on {self.model_pub.topic_name}"
        self.log.info(f"serving reward net {self.reward_net} ({served.algorithm}, {served.reward_model_id}) "
                      f"for task {self.task.name}: estimates on {self.estimate_pub.topic_name}{where}; "
                      "not learning")

    # ------------------------------------------------------------------ ROS thread
    def on_transition(self, msg) -> None:
        self._transitions_heard += 1
        try:
            td = self._decode(msg)
            self.guard.accept(td.episode_id, td.step, td.stamp_ns)
        except ConversionError as exc:
            self.drops.drop(exc.reason, str(exc))
            return
        a = 0 if self.gym else int(pl.action_indices([td.action])[0])
        if a < 0:  # a valid continuous command always maps; an index was range-checked
            self.drops.drop("out_of_range", f"transition.action {td.action.tolist()} unusable")
            return
        model = self.model
        if model is None:
            reward, model_id = math.nan, ""
        elif self._net is not None:   # neural: reward_test (AIRL's g) at the full state
            reward = float(self._net(np.asarray(td.state, dtype=np.float64).reshape(1, -1))[0])
            model_id = model.reward_model_id
        else:
            s = int(self._disc.index(td.state[:2]))
            reward = float(model.reward[s] if model.state_only else model.reward[s, a])
            model_id = model.reward_model_id
        self.estimate_pub.publish(reward_estimate_msg(td.episode_id, td.step, reward, model_id,
                                                      stamp_ns=td.stamp_ns))
        self._estimates += 1
        if self.live:
            self._take_live(td, a)
            if self.max_live and len(self._live) > self.max_live:
                self._slide_live_window()
            self._maybe_relearn()

    def _decode(self, msg):
        """A Transition of this learner's task (its state length and action size)."""
        return transition_from_msg(msg, state_dim=self.state_dim, n_actions=self.n_discrete,
                                   action_dim=self.action_dim)

    def _take_live(self, td, action_index: int) -> None:
        """Store one live transition and count its episode complete once it has every step."""
        key = self._live.add("live", "transition", td, action_index)
        steps = self._live_steps.setdefault(key, set())
        if td.step < self.horizon and td.step not in steps:
            steps.add(td.step)
            if len(steps) == self.horizon:
                self._complete_live += 1

    def _slide_live_window(self) -> None:
        """Bound the live store: forget the oldest episodes down to 90 % of the cap (so the
        O(n) rebuild runs once per 10 % of the cap, not per transition)."""
        keys, n = self._live.drop_oldest(int(self.max_live * 0.9))
        for k in keys:
            self._live_steps.pop(k, None)
        if self._live_dropped == 0:
            self.log.info(f"live store reached max_live_transitions={self.max_live}: the "
                          "oldest episodes are forgotten from now on (a sliding window)")
        self._live_dropped += n
        self._live_dropped_episodes += len(keys)

    def _maybe_relearn(self) -> None:
        if self._busy or self._complete_live - self._complete_at_last_learn < self.relearn_every:
            return
        self._complete_at_last_learn = self._complete_live
        self._busy = True
        self._jobs.put({"kind": "learn", "live": self._live.arrays(),
                        "reason": f"{self._complete_live} complete live episodes"})

    def on_timer(self) -> None:
        while True:
            try:
                kind, payload = self._results.get_nowait()
            except queue.Empty:
                break
            if kind == "model":
                self._publish_model(payload)
            elif kind == "idle":
                self._busy = False
                self._maybe_relearn()
            elif kind == "fatal":
                self.log.error(payload)
                self.request_exit(1, payload)
            elif kind == "refused":  # unusable input bags: like a bad parameter
                self.log.error(payload)
                self.request_exit(2, payload)

    def _publish_model(self, result) -> None:
        m = result.model
        self._disc = None if self.gym else m.discretiser()
        if self.neural:
            self._net = ap.reward_test_fn(result.net_copy)   # numpy in / out (an MLP's: numpy)
            self._adv_iterations = int(m.metadata["iterations"])   # with seeds: the runs together
            self._adv_env_steps = int(m.metadata["env_steps"])
            self._snapshots = list(result.snapshot_paths)
            self._members = list(result.member_paths)
        self.model = m
        self._learns += 1
        self._learn_seconds.append(result.seconds)
        if self.gym:   # no grid: the net is the model; estimates carry its id
            self.log.info(f"reward net {m.reward_model_id} in use: estimates on "
                          f"{self.estimate_pub.topic_name} (no grid RewardModel for task "
                          f"{self.task.name})")
        else:
            self.model_pub.publish(reward_model_to_msg(m, stamp_ns=self.now_ns()))
            self.log.info(f"published reward model {m.reward_model_id} on "
                          f"{self.model_pub.topic_name}")
        if self.checkpoint and not self.neural:
            self._save_checkpoint("after learning")
        if self.exit_after_learning:
            self.request_exit(0, f"learned {m.reward_model_id}")

    # ------------------------------------------------------------------ worker thread
    def _work(self) -> None:
        problem = None
        bag_arrays: dict = {}
        while True:
            job = self._jobs.get()
            if job is None or self._stop.is_set():
                return
            try:
                if problem is None and not self.neural:
                    problem = self._make_problem()
                if job["kind"] == "start":
                    if self.bags:
                        try:
                            bag_arrays = self._read_bags()
                        except _BagRefused as exc:
                            self._results.put(("refused", f"refusing the bags: {exc}"))
                            self._results.put(("idle", None))
                            continue
                        src = f"{len(self.bags)} bag(s)"
                        if job.get("live"):
                            src += " + the resumed live transitions"
                        self._learn(problem, _concat(bag_arrays, job.get("live") or {}), src)
                    else:
                        self.log.info(f"waiting for {self.relearn_every} complete live "
                                      f"episodes of {self.horizon} steps on 'transition'")
                else:
                    self._learn(problem, _concat(bag_arrays, job["live"]), job["reason"])
            except _Stopped:
                return
            except _BagRefused as exc:  # e.g. a checkpoint of other demonstrations: exit 2
                self._results.put(("refused", f"refusing to learn: {exc}"))
            except (ValueError, OSError) as exc:
                msg = f"learning failed: {exc}"
                if job["kind"] == "start" and not self.live:
                    self._results.put(("fatal", msg))
                else:
                    self.log.error(msg)
            except Exception as exc:  # a bug: log the traceback and stop the node (exit 1)
                self.log.error(traceback.format_exc())
                self._results.put(("fatal", f"learner worker crashed: {type(exc).__name__}: {exc}"))
            self._results.put(("idle", None))

    def _make_problem(self) -> pl.Problem:
        S = self.bins[0] * self.bins[1]
        self.log.info(f"estimating T(s'|s,a) by simulating the MJCF model: {S} cells x "
                      f"{self.task.n_actions} actions x {self.samples_per_pair} samples")
        t0 = time.perf_counter()
        problem = pl.make_problem(self.task, bins=self.bins, samples_per_pair=self.samples_per_pair,
                                  seed=self.transition_seed, horizon=self.horizon)
        self.log.info(f"T estimated in {time.perf_counter() - t0:.2f} s ({problem.mdp}, "
                      f"{int(problem.estimate.blocked_cells.sum())} blocked cells)")
        return problem

    def _check_bag(self, path: str) -> None:
        """Start-up checks of a bag (ConfigError naming the bag): readable, recorded for this
        task, the selected topics are Transitions of the installed definition."""
        from mce_irl_ros.io.bag import BagError, BagReader, type_description_hash

        try:
            with BagReader(path, warn=False) as reader:
                custom = (reader.metadata or {}).get("custom_data") or {}
                topics = {n: t for n, t in reader.topics.items()}
        except BagError as exc:
            raise ConfigError(f"parameter 'bags': cannot read bag {path!r}: {exc}") from None
        task = custom.get(TASK_KEY) if isinstance(custom, dict) else None
        if task and str(task) != self.task.name:
            raise ConfigError(f"bag {path!r} was recorded for task {str(task)!r} (metadata.yaml "
                              f"custom_data {TASK_KEY}), not this learner's task "
                              f"{self.task.name!r}")
        listing = ", ".join(f"{n} ({t.type})" for n, t in sorted(topics.items())) or "none"
        if self.bag_topic:
            t = topics.get(self.bag_topic)
            if t is None:
                raise ConfigError(f"bag {path!r} has no topic {self.bag_topic!r} (bag_topic; "
                                  f"topics: {listing})")
            if t.type != TRANSITION_TYPE:
                raise ConfigError(f"bag {path!r} topic {self.bag_topic!r} has type {t.type!r}, "
                                  f"not {TRANSITION_TYPE} (bag_topic)")
            selected = [self.bag_topic]
        else:
            selected = [n for n, t in topics.items() if t.type == TRANSITION_TYPE]
            if not selected:
                raise ConfigError(f"bag {path!r} has no {TRANSITION_TYPE} topic (topics: "
                                  f"{listing})")
        want = type_description_hash(TRANSITION_TYPE)
        for name in selected:
            have = topics[name].type_description_hash
            if have and want and have != want:
                raise ConfigError(f"bag {path!r} topic {name!r} was recorded with another "
                                  f"definition of {TRANSITION_TYPE} (type hash {have}, the "
                                  f"installed one is {want})")

    def _read_bags(self) -> dict:
        from mce_irl_ros.io.bag import BagError, BagReader

        store = _Transitions()
        malformed = 0
        for path in self.bags:
            t0 = time.perf_counter()
            n0 = len(store)
            try:
                with BagReader(path) as reader:
                    topics = sorted(name for name, t in reader.topics.items()
                                    if t.type == TRANSITION_TYPE
                                    and (not self.bag_topic or name == self.bag_topic))
                    if not topics:
                        raise _BagRefused(
                            f"bag {path!r} has no {TRANSITION_TYPE} topic"
                            + (f" named {self.bag_topic!r}" if self.bag_topic else "")
                            + f" (topics: {sorted(reader.topics)})")
                    counts: dict[str, int] = {}
                    for m in reader.messages(topics):
                        i = counts[m.topic] = counts.get(m.topic, 0) + 1
                        try:
                            td = self._decode(m.msg)
                        except ConversionError as exc:
                            if exc.reason == "wrong_length" and "state" in exc.field:
                                raise _BagRefused(
                                    f"bag {path!r} topic {m.topic!r} message {i} (log time "
                                    f"{m.log_time_ns} ns): {exc} -- recorded for another task? "
                                    f"(task {self.task.name!r} has {self.state_dim}-element "
                                    "states)") from None
                            malformed += 1
                            continue
                        a = 0 if self.gym else int(pl.action_indices([td.action])[0])
                        if a < 0:
                            malformed += 1
                            continue
                        store.add(path, m.topic, td, a)
            except BagError as exc:
                raise _BagRefused(f"cannot read bag {path!r}: {exc}") from None
            self.log.info(f"read {len(store) - n0} transitions on {topics} from {path} in "
                          f"{time.perf_counter() - t0:.2f} s")
        if malformed:
            self.log.warning(f"{malformed} malformed transitions in the bags were skipped")
        return store.arrays()

    def _learn(self, problem: pl.Problem | None, arrays: dict, source: str) -> None:
        if self.neural:
            return self._learn_adversarial(arrays, source)
        demos = pl.build_demonstrations(arrays["state"], arrays["action"], arrays["next_state"],
                                        arrays["episode_id"], arrays["step"], problem.discretiser,
                                        self.horizon, n_actions=problem.mdp.n_actions)
        self.log.info(f"learning ({self.algorithm}) from {source}: {demos.summary()}")
        t_last = [0.0]

        def progress(it, theta, hist):
            if self._stop.is_set():
                raise _Stopped()
            now = time.perf_counter()
            if now - t_last[0] >= 0.5 or it == 1:
                t_last[0] = now
                self.log.info(f"{self.algorithm} iteration {it}: feature gap "
                              f"{hist['feature_gap'][-1]:.3e}, log-likelihood "
                              f"{hist['log_likelihood'][-1]:.6g}")

        result = pl.learn_reward(problem, demos, algorithm=self.algorithm, features=self.features,
                                 method=self.method or None, max_iter=self.max_iter,
                                 gap_tol=self.gap_tol, l2=self.l2, callback=progress,
                                 metadata={"source": source, "bags": self.bags})
        m, irl = result.model, result.irl
        self.log.info(f"learned {m.reward_model_id} in {result.seconds:.2f} s: {irl.iterations} "
                      f"iterations, converged {irl.converged}, feature gap {irl.feature_gap:.3e} "
                      f"({irl.message})")
        if self.output:
            path = save_reward_model(m, self.output)
            self.log.info(f"saved reward model to {path}")
        self._results.put(("model", result))

    # ------------------------------------------------------------------ checkpoints
    def _config(self) -> dict:
        """What a checkpoint must agree on to be resumed."""
        return {"task": self.task.name, "grid_bins": list(self.bins), "horizon": self.horizon,
                "algorithm": self.algorithm, "features": self.features,
                "state_dim": conv.STATE_DIM}

    def _save_checkpoint(self, why: str) -> None:
        t0 = time.perf_counter()
        try:
            ck = LearnerCheckpoint(
                self._config(),
                {"complete_live": self._complete_live,
                 "complete_at_last_learn": self._complete_at_last_learn,
                 "learns": self._learns, "transitions_heard": self._transitions_heard},
                self._live.columns(), self.model)
            save_learner_checkpoint(ck, self.checkpoint)
        except (OSError, ValueError) as exc:
            self.log.error(f"cannot save the checkpoint {self.checkpoint}: {exc}",
                           throttle_duration_sec=10.0)
            return
        self._saved_len = len(self._live)
        self._saved_model = self.model
        self._checkpoints += 1
        text = (f"checkpoint saved ({why}): {len(self._live)} live transitions, model "
                f"{self.model.reward_model_id if self.model else '(none)'} -> "
                f"{self.checkpoint} in {time.perf_counter() - t0:.3f} s")
        if why == "after learning":
            self.log.info(text)
        else:
            self.log.info(text, throttle_duration_sec=30.0)

    def _periodic_checkpoint(self) -> None:
        if len(self._live) != self._saved_len or self.model is not self._saved_model:
            self._save_checkpoint("periodic")

    def _load_checkpoint(self) -> None:
        try:
            ck = load_learner_checkpoint(self.checkpoint)
        except RewardModelFileError as exc:
            raise ConfigError(f"parameter 'checkpoint': {exc}") from None
        want = self._config()
        diff = {k: (ck.config.get(k), v) for k, v in want.items() if ck.config.get(k) != v}
        if diff:
            raise ConfigError(f"checkpoint {self.checkpoint!r} does not match this learner: "
                              + "; ".join(f"{k} {a!r} in the checkpoint, {b!r} here"
                                          for k, (a, b) in diff.items()))
        cols = ck.live
        if cols["state"].shape[0] and cols["state"].shape[1] != conv.STATE_DIM:
            raise ConfigError(f"checkpoint {self.checkpoint!r}: states have "
                              f"{cols['state'].shape[1]} elements, expected {conv.STATE_DIM}")
        for i in range(ck.n_transitions):
            td = conv.TransitionData(int(cols["episode_id"][i]), int(cols["step"][i]),
                                     cols["state"][i], None, cols["next_state"][i], math.nan,
                                     False, False, int(cols["stamp_ns"][i]))
            try:
                self.guard.accept(td.episode_id, td.step, td.stamp_ns)
            except ConversionError:
                pass
            self._take_live(td, int(cols["action"][i]))
        if self.max_live and len(self._live) > self.max_live:
            self._slide_live_window()
        c = ck.counters
        self._complete_at_last_learn = min(int(c.get("complete_at_last_learn", 0) or 0),
                                           self._complete_live)
        if ck.model is not None:
            if ck.model.grid_bins != self.bins:
                raise ConfigError(f"checkpoint {self.checkpoint!r}: its model's grid "
                                  f"{list(ck.model.grid_bins)} is not {list(self.bins)}")
            self.model = ck.model
            self._disc = ck.model.discretiser()
        self._saved_len = len(self._live)
        self._saved_model = self.model
        self._resumed = {"transitions": ck.n_transitions, "complete_episodes": self._complete_live,
                         "model": ck.model.reward_model_id if ck.model else ""}
        self.log.info(f"resumed from checkpoint {self.checkpoint}: {ck.n_transitions} live "
                      f"transitions ({self._complete_live} complete episodes), model "
                      f"{ck.model.reward_model_id if ck.model else '(none)'}")

    # ------------------------------------------------------------------ neural rewards
    def _declare_neural(self) -> None:
        """Parameters of the airl / gcl / gan_gcl path (declared always, used by those)."""
        P = self.param
        d = ap.AdversarialConfig()
        td = ADVERSARIAL_DEFAULTS["gym" if self.gym else "point_mass"]
        per_task = " (default: the point mass {}, a gymnasium task {})".format
        pm, gy = ADVERSARIAL_DEFAULTS["point_mass"], ADVERSARIAL_DEFAULTS["gym"]
        self.adv_iterations: int = P("iterations", d.iterations, "airl/gcl/gan_gcl: training "
                                     "iterations in total (a resumed run continues up to this).",
                                     minimum=1)
        generator = P("generator", d.generator, "airl/gcl/gan_gcl: the generator's "
                      "stable-baselines3 learner.", choices=("ppo", "sac"))
        gen_episodes: int = P("gen_episodes", td["gen_episodes"], "airl/gcl/gan_gcl: generator "
                              "episodes sampled (and learned from) per iteration"
                              + per_task(pm["gen_episodes"], gy["gen_episodes"]) + ".", minimum=1)
        n_envs: int = P("n_envs", d.n_envs, "airl/gcl/gan_gcl: environment copies stepped in "
                        "lockstep by the generator.", minimum=1)
        disc_steps: int = P("disc_steps", td["disc_steps"], "airl/gcl/gan_gcl: discriminator / "
                            "reward gradient steps per iteration (the benchmarks' settings, "
                            "docs/benchmarks.md)" + per_task(pm["disc_steps"], gy["disc_steps"])
                            + ".", minimum=1)
        replay: int = P("replay_episodes", td["replay_episodes"], "airl: past generator episodes "
                        "kept for the discriminator's negative class (on the point mass the "
                        "early generators' falls into the pit teach g the pit; "
                        "docs/benchmarks.md); 0 = on-policy AIRL"
                        + per_task(pm["replay_episodes"], gy["replay_episodes"]) + ".", minimum=0)
        replay_fraction: float = P("replay_fraction", 0.5, "airl: the buffer's share of the "
                                   "discriminator's negative class.", minimum=0.0, maximum=1.0)
        disc_batch: int = P("disc_batch_size", d.disc_batch_size, "airl/gcl/gan_gcl: "
                            "discriminator minibatch of transitions per class (0 = all).",
                            minimum=0)
        disc_lr: float = P("disc_lr", d.disc_lr, "airl/gcl/gan_gcl: Adam learning rate of the "
                           "reward net.", minimum=0.0, exclusive_minimum=True)
        gen_lr: float = P("gen_lr", td["gen_lr"], "airl/gcl/gan_gcl: the generator's learning "
                          "rate" + per_task(pm["gen_lr"], gy["gen_lr"]) + ".", minimum=0.0,
                          exclusive_minimum=True)
        normalize_obs: bool = P("normalize_obs", td["normalize_obs"], "airl/gcl/gan_gcl: "
                                "normalise the generator's observations (running mean / std; "
                                "the reward net always sees them as recorded)"
                                + per_task(pm["normalize_obs"], gy["normalize_obs"]) + ".")
        discount: float = P("discount", d.discount, "airl/gcl/gan_gcl: gamma of the generator "
                            "and of AIRL's shaping term.", minimum=0.0, exclusive_minimum=True)
        hidden = P("hidden", list(d.hidden), "airl/gcl/gan_gcl: hidden layer widths of the "
                   "reward net (g, h, r_theta).")
        reward_inputs = P("reward_inputs", td["reward_inputs"], "airl/gcl/gan_gcl: what g / "
                          "r_theta see: 'position' (the point mass's x, y; its reward is "
                          "positional) or 'state' (the whole observation; the only choice for "
                          "a gymnasium task)" + per_task(pm["reward_inputs"], gy["reward_inputs"])
                          + ".", choices=("position", "state"))
        obs_exclude = P("reward_obs_exclude", [], "airl/gcl/gan_gcl: observation columns g / "
                        "r_theta do not see (e.g. [0]: seals/Swimmer-v1's x position, which its "
                        "true reward does not use; AIRL's h still sees them). A column outside "
                        "the observations is refused when the run is built.")
        input_norm: bool = P("reward_input_norm", td["reward_input_norm"], "airl: g and h "
                             "standardise their inputs by running statistics of the states "
                             "(both classes, updated before each discriminator step; saved in "
                             "the net file), so a state column's units do not matter"
                             + per_task(pm["reward_input_norm"], gy["reward_input_norm"]) + ".")
        snapshot_at = P("snapshot_at", [], "airl/gcl/gan_gcl: iterations at which the reward "
                        "net is also saved, beside net_output as <net_output stem>.it<N>.safetensors "
                        "(the final net too, as .it<iterations>); [] = none.")
        self.reward_mean: bool = P("reward_mean_of_snapshots", False, "airl/gcl/gan_gcl: publish "
                                   "and save as net_output the mean of the snapshot_at nets and the "
                                   "final one, each standardised by its mean / std on the "
                                   "demonstrations' states, instead of the final net alone (a vote "
                                   "of the run's rewards: docs/adversarial.md, \"The mean of a run's "
                                   "snapshots\").")
        seed: int = P("seed", 0, "airl/gcl/gan_gcl: seed of the nets, the generator and its "
                      "environments.", minimum=0)
        seeds = P("seeds", [], "airl/gcl/gan_gcl: two or more seeds (they replace 'seed'): one "
                  "run per seed, one after another, each saving its files as <file stem>.seed<N> "
                  "(net, policy, curves, checkpoint); the published reward, saved as net_output, "
                  "is the mean of their final nets, each standardised by its mean / std on the "
                  "demonstrations' states (what reward_mean writes from K runs; docs/adversarial.md); "
                  "[] = one run with 'seed'.")
        self.seeds: tuple[int, ...] = ()
        self.torch_threads: int = P("torch_threads", 1, "airl/gcl/gan_gcl: torch's threads for "
                                    "training. 1 (the benchmarks' setting) learns the same net on "
                                    "every machine; 0 = torch's default, one per core, whose float "
                                    "sums, and so the learned net, depend on the core count.",
                                    minimum=0)
        self.checkpoint_every: int = P("checkpoint_every", 10, "airl/gcl/gan_gcl: save "
                                       "'checkpoint' (and the loss curves) every this many "
                                       "iterations (0 = only at the end).", minimum=0)
        self.log_every: int = P("log_every", 1, "airl/gcl/gan_gcl: a progress line every this "
                                "many iterations.", minimum=1)
        self.net_output: str = P("net_output", "", "airl/gcl/gan_gcl: the reward net file "
                                 "(safetensors; '' = <output without .safetensors>.net.safetensors).")
        self.plot: str = P("plot", "", "airl/gcl/gan_gcl: loss curves PNG ('' = <output "
                           "without .safetensors>.curves.png).")
        self.policy_output: str = P("policy_output", "", "airl/gcl/gan_gcl: the generator's "
                                    "policy after learning (safetensors; the demonstrator's "
                                    "policy:=sb3 acts with it; '' = <output without "
                                    ".safetensors>.policy.safetensors).")
        if not self.neural:
            return
        if isinstance(hidden, bool) or not hidden or not all(
                isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden):
            raise ConfigError(f"parameter 'hidden' must be positive integers, got {hidden!r}")
        if discount > 1.0:
            raise ConfigError(f"parameter 'discount' must be in (0, 1], got {discount}")
        if input_norm and self.algorithm != "airl":
            raise ConfigError(f"parameter 'reward_input_norm' is an airl option (its discriminator "
                              f"steps update the statistics), not {self.algorithm}'s")
        if obs_exclude and (not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0
                                    for c in obs_exclude)):
            raise ConfigError(f"parameter 'reward_obs_exclude' must be column indices >= 0, "
                              f"got {obs_exclude!r}")
        if obs_exclude and reward_inputs == "position":
            raise ConfigError("parameter 'reward_obs_exclude' is for reward_inputs:=state "
                              "('position' already gives g the point mass's x, y alone)")
        if self.gym and reward_inputs == "position":
            raise ConfigError("parameter 'reward_inputs': 'position' is the point mass's (x, y); "
                              "a gymnasium task's reward net sees the whole observation ('state')")
        if seeds:
            try:
                self.seeds = ap.check_seeds(seeds)
            except ValueError as exc:
                raise ConfigError(f"parameter 'seeds': {exc}") from None
            if snapshot_at or self.reward_mean:
                raise ConfigError("parameter 'seeds': the mean of several seeds' runs is not combined "
                                  "with snapshot_at / reward_mean_of_snapshots; give one or the other")
        self.torch_threads = ap.set_torch_threads(self.torch_threads)
        try:
            self.snapshot_at = ap.check_snapshot_at(snapshot_at, self.adv_iterations,
                                                    mean=self.reward_mean)
        except ValueError as exc:
            raise ConfigError(f"parameter 'snapshot_at' / 'reward_mean_of_snapshots': {exc}") from None
        try:
            self.adv_config = ap.AdversarialConfig(
                iterations=self.adv_iterations, generator=generator, gen_episodes=gen_episodes,
                n_envs=n_envs, disc_steps=disc_steps, disc_batch_size=disc_batch or None,
                disc_lr=disc_lr, gen_lr=gen_lr, discount=discount, hidden=tuple(hidden),
                normalize_obs=normalize_obs,
                reward_obs_indices=(0, 1) if reward_inputs == "position" else None, seed=seed,
                replay_episodes=replay if self.algorithm == "airl" else 0,
                replay_fraction=replay_fraction if replay and self.algorithm == "airl" else None,
                reward_input_norm=bool(input_norm), reward_obs_exclude=obs_exclude or None)
        except ValueError as exc:
            raise ConfigError(f"bad {self.algorithm} parameters: {exc}") from None

    def _check_adversarial_checkpoint(self, path: str) -> None:
        """At start-up: a checkpoint to resume (``checkpoint``, or with ``seeds`` one seed's)
        must be ours and of this algorithm (exit 2)."""
        try:
            st = ap.AdversarialRun.read_checkpoint_state(path)
        except Exception as exc:
            raise ConfigError(f"parameter 'checkpoint': {path!r} cannot be resumed: "
                              f"{exc}") from None
        if st.get("algorithm") != self.algorithm:
            raise ConfigError(f"checkpoint {path!r} is of algorithm "
                              f"{st.get('algorithm')!r}, this learner runs {self.algorithm!r}")
        it = int(st.get("iteration", 0))
        if self.seeds:   # the iteration each seed's run resumes at
            self._resumed = dict(self._resumed or {}, **{path: it})
        else:
            self._resumed = {"iteration": it}

    def _learn_adversarial(self, arrays: dict, source: str) -> None:
        import copy

        from mce_irl_ros.tasks.grid import GridDiscretiser

        disc = None if self.gym else GridDiscretiser(self.task.arena.low, self.task.arena.high,
                                                     self.bins)
        cfg = self.adv_config

        def progress(it, last, seed=None):
            if it % self.log_every == 0 or it == 1 or it == cfg.iterations:
                loss = last.get("disc_loss", last.get("loss", math.nan))
                acc = ""
                if "disc_acc_expert" in last:
                    acc = (f", accuracy expert {last['disc_acc_expert']:.3f} generator "
                           f"{last['disc_acc_gen']:.3f}")
                run = "" if seed is None else f" (seed {seed})"
                self.log.info(f"{self.algorithm}{run} iteration {it}/{cfg.iterations}: loss {loss:.4f}"
                              f"{acc}, generator objective {last.get('gen_objective', math.nan):.3f}, "
                              f"entropy {last.get('gen_entropy', math.nan):.3f}, "
                              f"{int(last.get('env_steps', 0))} env steps, "
                              f"{last.get('wall_time', 0.0):.1f} s")

        def stop():
            return self._stop.is_set()

        if self.gym:
            env_fn = ap.gym_task_env_factory(self.task.name, self.horizon)
        else:
            env_fn = ap.point_mass_env_factory(self.task.model_path or None, self.horizon)
        self.log.info(f"learning ({self.algorithm}) from {source}"
                      + (f": the mean of {len(self.seeds)} runs, seeds {list(self.seeds)}" if self.seeds else ""))
        common = dict(horizon=self.horizon, env_fn=env_fn, config=cfg, discretiser=disc,
                      task_name=self.task.name, checkpoint=self.checkpoint, resume=self.resume,
                      checkpoint_every=self.checkpoint_every, should_stop=stop,
                      net_output=self.net_output, plot_output=self.plot,
                      policy_output=self.policy_output,
                      metadata={"source": source, "bags": self.bags}, info=self.log.info)
        try:
            if self.seeds:
                res = ap.learn_adversarial_seeds(
                    self.algorithm, arrays, seeds=self.seeds,
                    progress=lambda seed, it, last: progress(it, last, seed), **common)
            else:
                res = ap.learn_adversarial(self.algorithm, arrays, progress=progress,
                                           snapshot_at=self.snapshot_at, reward_mean=self.reward_mean,
                                           **common)
        except ValueError as exc:
            if "checkpoint" in str(exc):
                raise _BagRefused(str(exc)) from None
            raise
        if self._stop.is_set():
            raise _Stopped()
        m, run = res.model, res.run
        h = run.history
        if self.seeds:
            self.log.info(f"learned {m.reward_model_id} in {res.seconds:.2f} s: the standardised mean of "
                          f"{len(self.seeds)} runs' rewards (seeds {list(self.seeds)}, "
                          f"{m.metadata['env_steps']} environment steps in all); the runs' nets: "
                          f"{', '.join(res.member_paths)}")
        else:
            self.log.info(f"learned {m.reward_model_id} in {res.seconds:.2f} s: {run.iteration} "
                          f"iterations, {run.env_steps} environment steps"
                          + (f" (resumed at iteration {res.resumed_from})" if res.resumed_from else "")
                          + (f", final accuracy expert {h['disc_acc_expert'][-1]:.3f} generator "
                             f"{h['disc_acc_gen'][-1]:.3f}" if h.get("disc_acc_expert") else ""))
        if self.output:
            path = save_reward_model(m, self.output)
            self.log.info(f"saved reward model to {path}")
        if res.net_path:
            self.log.info(f"saved reward net to {res.net_path}")
        if res.plot_path:
            self.log.info(f"saved loss curves to {res.plot_path}")
        if res.policy_path:
            self.log.info(f"saved the generator's policy to {res.policy_path} (demonstrator "
                          "policy:=sb3 sb3_policy:=<it>)")
        res.net_copy = copy.deepcopy(res.net).eval()    # the published net (the snapshots' mean, if asked)
        self._results.put(("model", res))

    # ------------------------------------------------------------------ shutdown
    def summary(self) -> dict:
        return {
            "node": self.get_name(), "algorithm": self.algorithm, "learns": self._learns,
            "reward_model_id": self.model.reward_model_id if self.model else "",
            "transitions_heard": self._transitions_heard, "estimates_published": self._estimates,
            "dropped": self.drops.as_dict(), "live_transitions": len(self._live),
            "complete_live_episodes": self._complete_live,
            "live_dropped_transitions": self._live_dropped,
            "live_dropped_episodes": self._live_dropped_episodes,
            "learn_seconds": [round(s, 3) for s in self._learn_seconds],
            "output": self.output, "checkpoints_saved": self._checkpoints,
            "resumed": self._resumed, "reward_net": self.reward_net,
            **({"iterations": self._adv_iterations, "env_steps": self._adv_env_steps,
                "net_output": self.net_output, "plot": self.plot,
                "policy_output": self.policy_output, "snapshots": self._snapshots,
                "reward_mean_of_snapshots": self.reward_mean, "seeds": list(self.seeds),
                "member_nets": self._members, "torch_threads": self.torch_threads} if self.neural else {}),
        }

    def on_shutdown(self, reason: str) -> None:
        # stop the worker (a learn is cut at its next iteration) and wait for it: a thread
        # still inside MuJoCo / numpy while the interpreter exits can crash it (SIGSEGV seen)
        self._stop.set()
        self._jobs.put(None)
        if self._worker is not None:
            self._worker.join(10.0)
            if self._worker.is_alive():
                self.log.warning("the learning thread did not stop within 10 s")
        super().on_shutdown(reason)


def _check_algorithm(name) -> str:
    key = str(name).strip().lower()
    if key in ap.ALGORITHMS:
        return key
    try:
        return pl.check_algorithm(key)
    except ValueError:
        raise ConfigError(f"parameter 'algorithm': unknown IRL algorithm {name!r}: supported are "
                          f"{sorted(pl.ALGORITHMS) + sorted(ap.ALGORITHMS)} ('mce' = maximum causal "
                          "entropy IRL, 'me' = maximum entropy IRL, 'airl' / 'gcl' / 'gan_gcl' = "
                          "neural rewards with a stable-baselines3 generator)") from None


class _Stopped(Exception):
    """The node is shutting down: the worker abandons its job."""


class _BagRefused(ValueError):
    """An input bag cannot be used (another task, unreadable): the learner exits 2."""


def _msg(name: str):
    import mce_irl_interfaces.msg as m

    return getattr(m, name)


def main(args=None) -> int:
    return run(lambda ctx, argv: Learner(context=ctx), args, prog="learner")


if __name__ == "__main__":
    raise SystemExit(main())
