"""The main job as a launch file: record expert demonstrations, learn a reward from the bag,
execute the learned reward (for full ROS 2 installs).

    ros2 launch mce_irl_ros main.launch.py episodes:=10 eval_episodes:=5 output:=bags/main1
    ros2 launch mce_irl_ros main.launch.py --show-args      # the arguments, documented

Three phases, one after the other, each started when the previous one has ended (event
handlers on process exit; a node exiting non-zero stops the launch, which exits 1 naming it):

1. record:  simulator + demonstrator (the soft-optimal expert) + recorder -> <output>/demonstrations
            (the demonstrator is stopped with SIGINT once the simulator and the recorder are done);
2. learn:   a recorder of the learner's latched topics -> <output>/learned_<algorithm>, then (once
            it records) the learner on the bag -> <output>/demonstrations/reward_model_<algorithm>
            .safetensors; the recorder is stopped once the learner has exited;
3. execute: simulator + executor (soft VI on the learned reward, seed + 1000) + recorder ->
            <output>/eval_<algorithm>; the executor's result is <output>/executor.json.

Launch exits 0 by itself when the executor, the simulator and the recorder of phase 3 are done.
The arguments shared with pipeline.launch.py are checked the same way (pipeline.launch.py's
check_arguments: task, algorithm, episodes, seed, params_file, output) before any node starts.
``mce_demo`` (make demo) runs the same job with its own process management, the random-policy
and ME IRL comparison, the plots and summary.json; it also runs where the launch stack is not
installed.
"""
import importlib.util
import os
import time
from pathlib import Path

from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown, matches_action
from launch.events.process import ShutdownProcess
from launch_ros.actions import Node

from launch import LaunchDescription
from mce_irl_ros.ros.qos import LEARNER_RECORD_TOPICS


def _pipeline():
    """pipeline.launch.py beside this file (its argument checks and node configuration)."""
    spec = importlib.util.spec_from_file_location(
        "mce_irl_ros_pipeline_launch", Path(__file__).with_name("pipeline.launch.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


P = _pipeline()
PKG = P.PKG
SHARED = ("episodes", "task", "algorithm", "output", "params_file", "seed")
OUTPUT_HELP = ("directory to create (must not exist or be empty): the phases' bags "
               "demonstrations/ (with the model file), learned_<algorithm>/, eval_<algorithm>/ "
               "and executor.json; '' = bags/main_<YYYYmmdd_HHMMSS>")
ARGUMENTS = [
    *((name, default, OUTPUT_HELP if name == "output" else text)
      for name, default, text in P.ARGUMENTS if name in SHARED),
    ("eval_episodes", "20", "episodes the executor acts in with the learned reward (phase 3)"),
]


def check_arguments(values: dict) -> dict:
    """The launch arguments as typed values, or pipeline's LaunchArgumentError naming the bad one."""
    values = dict(values)
    if not values["output"].strip():
        values["output"] = os.path.join("bags", time.strftime("main_%Y%m%d_%H%M%S"))
    a = P.check_arguments({**values, "serve": "false"})
    try:
        a["eval_episodes"] = int(values["eval_episodes"])
    except ValueError:
        raise P.LaunchArgumentError(f"eval_episodes:={values['eval_episodes']!r} is not an "
                                    "integer") from None
    if a["eval_episodes"] < 1:
        raise P.LaunchArgumentError(f"eval_episodes:={a['eval_episodes']} must be >= 1")
    return a


def _node(a: dict, name: str, overrides: dict) -> Node:
    extra = [a["params_file"]] if a["params_file"] else []
    return Node(package=PKG, executable=name, name=name, output="screen",
                parameters=[P._config(name), *extra, overrides])


def _phases(a: dict) -> dict:
    out = Path(a["output"])
    bag, task, algo = out / "demonstrations", a["task"], a["algorithm"]
    model = bag / f"reward_model_{algo}.safetensors"
    bag_task = P.tasks.get(task).bag_name
    sim = {"task": task, "wait_for_recorder": True}
    return {
        "record": {
            "recorder": {"output": str(bag), "task": bag_task,
                         "stop_after_episodes": a["episodes"]},
            "simulator": {**sim, "num_episodes": a["episodes"], "seed": a["seed"]},
            "demonstrator": {"task": task, "seed": a["seed"]},
        },
        "learn": {
            "recorder": {"output": str(out / f"learned_{algo}"),
                         "topics": list(LEARNER_RECORD_TOPICS), "task": bag_task},
            "learner": {"task": task, "bags": [str(bag)], "algorithm": algo,
                        "output": str(model), "exit_after_learning": True},
        },
        "execute": {
            "recorder": {"output": str(out / f"eval_{algo}"), "task": bag_task,
                         "stop_after_episodes": a["eval_episodes"]},
            "simulator": {**sim, "num_episodes": a["eval_episodes"], "seed": a["seed"] + 1000},
            "executor": {"task": task, "reward_model_file": str(model),
                         "num_episodes": a["eval_episodes"], "seed": a["seed"] + 1000,
                         "summary_file": str(out / "executor.json")},
        },
    }


def _start(context, *_args, **_kw):
    values = {name: context.launch_configurations[name] for name, _d, _t in ARGUMENTS}
    a = check_arguments(values)   # LaunchArgumentError: launch logs it, stops, exits 1
    phases = _phases(a)

    def stop(node):
        return EmitEvent(event=ShutdownProcess(process_matcher=matches_action(node)))

    def watch(phase: str, nodes: dict, then) -> list:
        """Exit handlers of one phase: a non-zero exit stops the launch; ``then(done)`` gives the
        actions once a node exits 0 (``done``: the names exited so far)."""
        done: set[str] = set()

        def on_exit(event, ctx):
            if ctx.is_shutdown:
                return None
            name = next(n for n, act in nodes.items() if act is event.action)
            if event.returncode != 0:
                raise RuntimeError(f"{phase}: node {name} exited with code {event.returncode}; "
                                   "stopping the main job")
            done.add(name)
            return then(done)

        return [RegisterEventHandler(OnProcessExit(target_action=n, on_exit=on_exit))
                for n in nodes.values()]

    def record():
        nodes = {n: _node(a, n, p) for n, p in phases["record"].items()}

        def then(done):
            if {"simulator", "recorder"} <= done and "demonstrator" not in done:
                return [stop(nodes["demonstrator"])]
            return learn() if done == set(nodes) else None
        return [LogInfo(msg=f"[1/3] recording {a['episodes']} expert episodes -> "
                            f"{phases['record']['recorder']['output']}"),
                *watch("record", nodes, then), *nodes.values()]

    def learn():
        nodes = {n: _node(a, n, p) for n, p in phases["learn"].items()}
        started = []

        def on_io(event):   # the learner once the recorder of its latched topics records
            if not started and b"recording" in event.text:
                started.append(True)
                return [nodes["learner"]]
            return None

        def then(done):
            if done == {"learner"}:
                return [stop(nodes["recorder"])]
            return execute() if done == set(nodes) else None
        return [LogInfo(msg=f"[2/3] learning ({a['algorithm']}) from the bag -> "
                            f"{phases['learn']['learner']['output']}"),
                *watch("learn", nodes, then),
                RegisterEventHandler(OnProcessIO(target_action=nodes["recorder"],
                                                 on_stdout=on_io, on_stderr=on_io)),
                nodes["recorder"]]

    def execute():
        nodes = {n: _node(a, n, p) for n, p in phases["execute"].items()}

        def then(done):
            if done == set(nodes):
                return [LogInfo(msg=f"main job done: results in {a['output']} (executor.json)"),
                        EmitEvent(event=Shutdown(reason="main job done"))]
            return None
        return [LogInfo(msg=f"[3/3] executing the learned reward for {a['eval_episodes']} "
                            f"episodes -> {phases['execute']['recorder']['output']}"),
                *watch("execute", nodes, then), *nodes.values()]

    return [LogInfo(msg=f"main job: task {a['task']}, algorithm {a['algorithm']}, "
                        f"{a['episodes']} demonstrations, {a['eval_episodes']} evaluation "
                        f"episodes, output {a['output']}"), *record()]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_start),
    ])
