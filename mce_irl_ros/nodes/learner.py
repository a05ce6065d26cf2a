"""learner: learns a reward by IRL from bags and/or the live ``transition`` topic.

    transition (Transition) --> learner --> learned_reward (RewardEstimate, one per transition)
    (live + source spec: its topics, e.g. joint_states + cmd_vel, via ros/live_source.py)
                                        --> reward_model   (RewardModel, TRANSIENT_LOCAL, depth 1)
                                        --> visualization/reward_grid, .../expert_visitation,
                                            .../policy_visitation (OccupancyGrid, latched; grid
                                            tasks: ros/visualization.LearnerGrids)

Bags may be the project's Transition bags, bags of standard types read through a ``source``
spec (io.sources) or dataset directories (io.export).  Absurd parameter sets (a problem larger
than ``max_problem_bytes``, an output path that is a directory) are refused at start-up
(learning/learner/startup_checks.py).  The adversarial parameter rows live in ros/learner_params.py.

ROS wiring only (docs/ros_interfaces.md): :data:`PARAMS`, publishers, subscription, timers.
What the learner does -- bags to a dataset, the live store, learning on a worker thread,
checkpoints, the adversarial algorithms, serving a saved net -- is
:class:`~mce_irl_ros.learning.learner.session.LearnerSession` (no rclpy; its docstring tells the whole
behaviour); the algorithms are :mod:`mce_irl_ros.learning.registry`'s.  Malformed or
out-of-order transitions are counted, logged (rate-limited) and dropped; start-up errors exit 2.
"""
from __future__ import annotations

from dataclasses import replace

from mce_irl_ros.learning import registry
from mce_irl_ros.learning.adversarial.config import ADVERSARIAL_DEFAULTS, learner_defaults
from mce_irl_ros.learning.learner.config import (
    DEFAULT_OUTPUT_NAME,
    LearnerSettings,
    SettingsError,
    algorithm_description,
)
from mce_irl_ros.ros.learner_params import ADVERSARIAL_PARAMS, COUNT, COUNT0, POSITIVE, SEED
from mce_irl_ros.ros.params import Param, ParamSpec
from mce_irl_ros.ros.qos import (
    QOS_DATA,
    QOS_LATCHED,
    TASK_KEY,
    TOPIC_TYPES,
    SizeGuard,
    transition_limit,
)
from mce_irl_ros.ros.runtime import ConfigError, DropCounter, NodeBase, make_task, run
from mce_irl_ros.tasks import registry as tasks

_N1, _N0, _POS, _SEED = COUNT, COUNT0, POSITIVE, SEED
TRANSITION_TYPE = TOPIC_TYPES["transition"]
conv = None   # ros.conversions, imported once the node exists (discoverable first: issue #31)

PARAMS = ParamSpec("learner", [
    Param("task", "point_mass", "The task the bags were recorded in, as the simulator's 'task': "
          "'point_mass' (the built-in point mass; every algorithm) or a gymnasium env id with a "
          "Box action space (e.g. seals/Hopper-v1; airl / gcl / gan_gcl only: the reward is a net "
          "on the full observation, no grid)."),
    Param("bags", [], "Bag directories (rosbag2 layout, MCAP; with 'source' any rosbag2 / ROS 1 "
          "bag) or dataset directories (imitation / LeRobot v3.0, see export_demos) whose "
          "transitions are learned from at start-up; may be empty when live is true."),
    Param("source", "", "How the bags' messages become transitions: '' or 'builtin:transition' = "
          f"the project's {TRANSITION_TYPE} bags; else a demonstration source spec (a YAML path, "
          "e.g. config/sources/point_mass_joint_state.yaml, or an inline YAML mapping; "
          "io.sources, docs of bag_check) that reads any rosbag2 MCAP / SQLite3 or ROS 1 bag of "
          "standard message types (JointState, Twist, Odometry, ...). Dataset directories in "
          "'bags' are read as datasets either way. Checked at start-up (exit 2 naming the key)."),
    Param("live", False, "Also learn from live transitions (re-learning every "
          "relearn_every_episodes): the 'transition' topic's, or with a 'source' spec the "
          "transitions made by that spec of its topics' live messages (JointState, Twist, ...; "
          "'transition' then gets estimates only)."),
    Param("reward_net", "", "Serve this saved reward net instead of learning: a net_output file "
          "(or snapshot) of an earlier airl / gcl / gan_gcl run of this task, or reward_mean's "
          "output (safetensors, nothing unpickled). Every well-formed Transition then gets its "
          "reward_test on 'learned_reward' at once (the point mass: also the grid RewardModel on "
          "'reward_model'); no bags, no live learning; '' = learn."),
    Param("algorithm", "mce", algorithm_description(),
          constraints="one of " + ", ".join(repr(n) for n in registry.names())),
    Param("relearn_every_episodes", 10, "Live mode: learn (again) after every this many new "
          "complete live episodes (may be changed at run time: applies from the next complete "
          "episode).", read_only=False, **_N1),
    Param("max_live_transitions", 1_000_000, "Live mode: keep at most this many live transitions "
          "(in memory and in the checkpoint); past it the oldest whole episodes are forgotten, so "
          "a long live run learns from a sliding window (a few hundred bytes per transition). "
          "0 = no limit.", minimum=0, maximum=10**12),
    Param("output", "", f"Path of the reward model file written after each learn (default: "
          f"<first bag>/{DEFAULT_OUTPUT_NAME}; live-only runs without it save nothing)."),
    Param("grid_bins", [12, 12], "Position grid cells per axis (x, y) over the arena."),
    Param("samples_per_pair", 32, "Simulated control steps per (cell, action) to estimate "
          "T(s'|s,a) from the MJCF model.", **_N1),
    Param("transition_seed", 0, "Seed of the T(s'|s,a) estimate.", **_SEED),
    Param("horizon", 0, "Demonstration horizon H in steps (0 = the task's episode length); "
          "episodes need steps 0..H-1.", **_N0),
    Param("features", "state", "Reward features (one-hot): 'state' for r(s) or 'state_action' "
          "for r(s, a).", choices=registry.FEATURES),
    Param("method", "", "Optimiser ('' = the algorithm's: " + ", ".join(
          f"{registry.get(n).default_method} for {n}" for n in registry.names("tabular")) + ").",
          choices=("", *registry.methods())),
    Param("max_iter", 100, "Maximum IRL iterations per learn.", **_N1),
    Param("gap_tol", 1e-3, "Stop when the sup-norm feature-expectation gap (regularised "
          "gradient when l2 > 0) is below this.", maximum=1e6, **_POS),
    Param("l2", 1e-2, "Ridge penalty on the reward weights (MAP estimate); above 1 the reward "
          "comes out nearly flat (a warning says so).", minimum=0.0, maximum=1e3),
    Param("max_problem_bytes", 0, "Refuse at start-up (exit 2) a tabular problem whose memory "
          "estimate (states x actions x samples_per_pair samples, transitions, features, horizon "
          "x states x actions tables; learning/learner/startup_checks.py) exceeds this many bytes; 0 = "
          "half of the memory available at start-up.", minimum=0, maximum=2**62),
    Param("exit_after_learning", False, "Exit (0) once the first model is learned, published "
          "and saved."),
    Param("bag_topic", "", f"Transition topic of the bags ('' = every {TRANSITION_TYPE} topic)."),
    Param("model_path", "", "MJCF model of the task ('' = packaged); must be the simulator's."),
    Param("checkpoint", "", "Learner state file (safetensors): the last model and the live "
          "transitions, saved after each learn and every checkpoint_interval_s; '' = no "
          "checkpoints. airl/gcl/gan_gcl: the training state, every checkpoint_every iterations."),
    Param("resume", False, "At start-up reload 'checkpoint' if it exists (a missing one starts "
          "fresh; a bad or mismatched one is an error)."),
    Param("checkpoint_interval_s", 5.0, "Also save the checkpoint this often while new live "
          "transitions come in.", maximum=86400.0, **_POS),
    *ADVERSARIAL_PARAMS,
])


def _for_task(gym: bool) -> ParamSpec:   # PARAMS but 'task', with the task's defaults
    d = learner_defaults(gym)
    return ParamSpec("learner", [replace(p, default=d[p.name]) if p.name in ADVERSARIAL_DEFAULTS
                                 ["gym"] else p for p in PARAMS if p.name != "task"])


class Learner(NodeBase):
    def __init__(self, *, context=None, cli_args=None, parameter_overrides=None):
        super().__init__("learner", context=context, cli_args=cli_args,
                         parameter_overrides=parameter_overrides)
        global conv   # the logic (scipy, the task code) only now that the node is discoverable
        from mce_irl_ros.learning.learner.bag_dataset import BagRefused, check_bag, check_source
        from mce_irl_ros.learning.learner.session import LearnerSession
        from mce_irl_ros.learning.learner.startup_checks import check_startup
        from mce_irl_ros.ros import conversions as conv
        from mce_irl_ros.ros import visualization as viz
        task = self.declare_params(ParamSpec("learner", [PARAMS.get("task")])).task
        gym = tasks.is_gym_task(task)
        values = {"task": task, **vars(self.declare_params(_for_task(gym)))}
        try:
            s = LearnerSettings.from_params(values, gym=gym)
        except SettingsError as exc:
            raise ConfigError(str(exc)) from None
        self.task = make_task(task, s.model_path, int(s.horizon) if gym else 0)
        if gym:
            self.task.close()   # its dimensions and length are what the learner needs
        self.state_dim, self.action_dim = self.task.obs_dim, self.task.action_dim
        self.log = self.get_logger()
        self.session = ss = LearnerSession(s, self.task, log=self.log, state_dim=self.state_dim,
                                           decode=self._decode)
        # relearn_every_episodes may change at run time (the only writable row)
        self.add_post_set_parameters_callback(
            lambda ps: s.values.update({p.name: p.value for p in ps}))
        self.drops = DropCounter(self, "transition")
        self.guard = conv.SequenceGuard("transition")
        import mce_irl_interfaces.msg as m

        self.model_pub = self.create_publisher(m.RewardModel, "reward_model", QOS_LATCHED)
        self.estimate_pub = self.create_publisher(m.RewardEstimate, "learned_reward", QOS_DATA)
        self.grids = None if s.gym else viz.LearnerGrids(self, QOS_LATCHED)
        try:
            check_source(s.source)
            for b in s.bags:
                check_bag(b, task=self.task.name, task_key=TASK_KEY, bag_topic=s.bag_topic,
                          source=s.source)
            for warning in check_startup(s, n_actions=self.task.n_actions, horizon=ss.horizon):
                self.log.warning(warning)
            ss.resume(accept=self.guard.accept)   # the guard learns the resumed transitions
            served = ss.serve() if s.reward_net else None
        except (BagRefused, SettingsError) as exc:
            raise ConfigError(str(exc)) from None
        from rclpy.serialization import deserialize_message  # raw: the size check comes first

        self.transition_guard = g = SizeGuard(self.on_transition, m.Transition, transition_limit(
            self.state_dim, self.action_dim), deserialize_message, self.drops)
        self.create_subscription(m.Transition, "transition", g, QOS_DATA, raw=True)
        self.source_live = self._source_topics(s) if s.live else None
        self.create_timer(1.0, g.idle)   # the heap trim after a refused flood
        self.create_timer(0.05, self.on_timer)
        if s.checkpoint and not s.neural:
            self.create_timer(s.checkpoint_interval_s, ss.ck.periodic)
        if served is not None:
            return self._serving(served)
        if ss.model is not None:  # resumed: publish the model at once (latched)
            self._publish_grid(ss.model, "resumed reward model")
        ss.start()

    # the state the in-process tests look at
    _live = property(lambda self: self.session.live)
    _estimates = property(lambda self: self.session.estimates)
    _worker = property(lambda self: self.session.worker)

    def _serving(self, served) -> None:
        """reward_net: the checked file is in use at once."""
        where = ""
        if not self.session.settings.gym:   # the point mass: the grid model, as a learned one
            self._publish_grid(served.model, None)
            where = f"; its grid RewardModel on {self.model_pub.topic_name}"
        sv = served.served
        self.log.info(f"serving reward net {sv.path} ({sv.algorithm}, {sv.reward_model_id}) for "
                      f"task {self.task.name}: estimates on {self.estimate_pub.topic_name}{where}; "
                      "not learning")

    def _source_topics(self, s):
        """live with a source spec: its topics make the live transitions (ros/live_source)."""
        from mce_irl_ros.io.sources import is_builtin, load_spec

        if is_builtin(s.source):     # '' / builtin:transition / a 'kind: transition' spec
            return None
        from mce_irl_ros.ros.live_source import LiveSourceTopics

        self.source_guard = conv.SequenceGuard("source")
        return LiveSourceTopics(self, load_spec(s.source), lambda tr: self.on_transition(tr, True),
                                DropCounter(self, "source message"),
                                first_episode_id=self.session.live.next_episode_id())

    def _decode(self, msg):   # a Transition of this learner's task
        return conv.transition_from_msg(msg, state_dim=self.state_dim, n_actions=self.task.n_actions,
                                   action_dim=self.action_dim)

    def on_transition(self, msg, from_source: bool = False) -> None:
        ss = self.session
        ss.transitions_heard += 1
        try:
            td = self._decode(msg)
            (self.source_guard if from_source else self.guard).accept(td.episode_id, td.step,
                                                                      td.stamp_ns)
        except conv.ConversionError as exc:
            self.drops.drop(exc.reason, str(exc))
            return
        a = ss.action_index(td)
        if a < 0:  # a valid continuous command always maps; an index was range-checked
            self.drops.drop("out_of_range", f"transition.action {td.action.tolist()} unusable")
            return
        reward, model_id = ss.estimate(td, a)
        self.estimate_pub.publish(conv.reward_estimate_msg(td.episode_id, td.step, reward,
                                                           model_id, stamp_ns=td.stamp_ns))
        ss.estimates += 1
        if ss.settings.live and (from_source or self.source_live is None):
            ss.take_live(td, a)

    def on_timer(self) -> None:
        for kind, payload in self.session.results():
            if kind == "model":
                self._publish_model(payload)
            else:   # "fatal": a crash (exit 1); "refused": unusable input bags (exit 2)
                self.log.error(payload)
                self.request_exit(1 if kind == "fatal" else 2, payload)

    def _publish_model(self, result) -> None:
        ss, m = self.session, result.model
        ss.adopt(result)
        if ss.settings.gym:   # no grid: the net is the model; estimates carry its id
            self.log.info(f"reward net {m.reward_model_id} in use: estimates on "
                          f"{self.estimate_pub.topic_name} (no grid RewardModel for task "
                          f"{self.task.name})")
        else:
            self._publish_grid(m, "reward model", result)
        ss.checkpoint_after_learning()
        if ss.settings.exit_after_learning:
            self._flush_latched()
            self.request_exit(0, f"learned {m.reward_model_id}")

    def _flush_latched(self, timeout_s: float = 3.0) -> None:
        """Before exiting: let the matched readers (a recorder) acknowledge the latched model."""
        from rclpy.duration import Duration

        pubs = [self.model_pub, *(self.grids.pubs.values() if self.grids else ())]
        for p in pubs:
            if p.get_subscription_count() and not p.wait_for_all_acked(Duration(seconds=timeout_s)):
                self.log.warning(f"{p.topic_name}: not acknowledged by every reader in {timeout_s} s")

    def _publish_grid(self, model, what: str | None, result=None) -> None:
        self.model_pub.publish(conv.reward_model_to_msg(model, stamp_ns=self.now_ns()))
        if self.grids is not None:   # visualization/reward_grid (+ visitation grids of result)
            self.grids.publish(model, result, stamp_ns=self.now_ns())
        if what:
            self.log.info(f"published {what} {model.reward_model_id} on "
                          f"{self.model_pub.topic_name}")

    def summary(self) -> dict:
        ss = self.session
        out = {"node": self.get_name(), "transitions_heard": ss.transitions_heard,
               "estimates_published": ss.estimates, "dropped": self.drops.as_dict(), **ss.summary()}
        if self.source_live is not None:
            out["source_live"] = self.source_live.summary()
        return out

    def on_shutdown(self, reason: str) -> None:
        # wait for the worker: one inside MuJoCo / numpy at interpreter exit can crash (SIGSEGV)
        if not self.session.stop(10.0):
            self.log.warning("the learning thread did not stop within 10 s")
        super().on_shutdown(reason)


def main(args=None) -> int:
    return run(lambda ctx, argv: Learner(context=ctx), args, prog="learner")


if __name__ == "__main__":
    raise SystemExit(main())
