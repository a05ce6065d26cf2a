"""Record expert demonstrations and learn a reward live (for full ROS 2 installs).

    ros2 launch mce_irl_ros pipeline.launch.py episodes:=5 output:=bags/run1
    ros2 launch mce_irl_ros pipeline.launch.py serve:=true      # keep the learner serving
    ros2 launch mce_irl_ros pipeline.launch.py --show-args      # the arguments, documented

Starts simulator + demonstrator + recorder (-> the bag in output) and a learner that learns
from the live `transition` topic once `episodes` episodes are complete and publishes
`learned_reward` / `reward_model` and the reward / visitation grids (`visualization/*`, latched),
which the recorder keeps in the bag beside the data topics; the model file is
<output>/reward_model.safetensors.

When the work is done (the simulator ran its episodes, the learner published and saved its
model) the recorder is stopped (SIGINT: its bag is closed, readable) and launch exits 0 by
itself. With serve:=true the learner keeps serving until Ctrl-C. A node that exits with a
non-zero code stops the launch, which then exits 1 naming the node.

The argument values are checked before any node starts (an unknown task or algorithm, a params
file that does not exist or does not parse, an output directory that exists and is not empty):
one error line naming the problem, exit 1, nothing written.

launch/pipeline.launch.xml is the same pipeline in XML (without the checks). On a wheels-only
machine (no `launch` package) `mce_demo` runs the same nodes as processes instead.
"""
import os
import time
from pathlib import Path

import yaml
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription
from mce_irl_ros.learning import registry as algorithms
from mce_irl_ros.ros.qos import DATA_TOPICS, LEARNER_RECORD_TOPICS
from mce_irl_ros.tasks import registry as tasks

PKG = "mce_irl_ros"
NODES = ("simulator", "demonstrator", "recorder", "learner")
#: the demonstrations and what the live learner publishes (its model, reward and visitation grids)
RECORDED = [*DATA_TOPICS, *LEARNER_RECORD_TOPICS]
MODEL_FILE = "reward_model.safetensors"
TRUE = ("true", "1", "yes", "on")
FALSE = ("false", "0", "no", "off")

ARGUMENTS = [
    ("episodes", "40", "expert episodes to record; the learner learns once they are complete"),
    ("task", tasks.DEFAULT_TASK, "task of the simulator, demonstrator, recorder and learner; "
     "one of: " + ", ".join(tasks.names())),
    ("algorithm", "mce", "the learner's algorithm; one of: " + ", ".join(algorithms.names())),
    ("output", "", "bag directory to create (must not exist or be empty; the model is "
     f"written into it as {MODEL_FILE}); '' = bags/pipeline_<YYYYmmdd_HHMMSS>"),
    ("params_file", "", "a ROS 2 parameters YAML (<node>: ros__parameters: ...) applied to every "
     "node after the packaged config/<node>.yaml and before these arguments; '' = none"),
    ("serve", "false", "true: keep the learner serving (re-learning, publishing) until Ctrl-C; "
     "false: exit 0 once the model is learned, published and saved"),
    ("seed", "0", "seed of the simulator's first episode and of the demonstrator's sampler"),
]


class LaunchArgumentError(ValueError):
    """A launch argument value refused before any node starts."""


def check_arguments(values: dict) -> dict:
    """The launch arguments as typed values, or LaunchArgumentError naming the bad one."""
    task, algorithm = values["task"].strip(), values["algorithm"].strip()
    if task not in tasks.names():
        raise LaunchArgumentError(f"task:={task!r} is not a known task (known: "
                                  f"{', '.join(tasks.names())})")
    algo = algorithms.lookup(algorithm)
    if algo is None:
        raise LaunchArgumentError(f"algorithm:={algorithm!r} is not a known algorithm (known: "
                                  f"{', '.join(algorithms.names())})")
    ints = {}
    for key in ("episodes", "seed"):
        try:
            ints[key] = int(values[key])
        except ValueError:
            raise LaunchArgumentError(f"{key}:={values[key]!r} is not an integer") from None
    if ints["episodes"] < 1:
        raise LaunchArgumentError(f"episodes:={ints['episodes']} must be >= 1")
    if ints["seed"] < 0:
        raise LaunchArgumentError(f"seed:={ints['seed']} must be >= 0")
    serve = values["serve"].strip().lower()
    if serve not in TRUE + FALSE:
        raise LaunchArgumentError(f"serve:={values['serve']!r} is not a boolean (true / false)")
    params_file = values["params_file"].strip()
    if params_file:
        params_file = str(Path(params_file).expanduser().resolve())
        check_params_file(params_file)
    output = values["output"].strip()
    if not output:
        output = os.path.join("bags", time.strftime("pipeline_%Y%m%d_%H%M%S"))
    out = Path(output).expanduser().resolve()
    if out.exists() and not out.is_dir():
        raise LaunchArgumentError(f"output:={output!r} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        raise LaunchArgumentError(f"output:={output!r} exists and is not empty (choose a "
                                  "new directory; nothing was written)")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
                raise LaunchArgumentError(f"output:={output!r}: {parent} is not a writable "
                                          "directory")
            break
    return {"task": task, "algorithm": algo.name, "episodes": ints["episodes"],
            "seed": ints["seed"], "serve": serve in TRUE, "params_file": params_file,
            "output": str(out)}


def check_params_file(path: str) -> None:
    p = Path(path)
    if not p.is_file():
        raise LaunchArgumentError(f"params_file:={path!r} does not exist (or is not a file)")
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise LaunchArgumentError(f"params_file:={path!r} does not parse as YAML: "
                                  f"{' '.join(str(e).split())}") from None
    if not isinstance(data, dict):
        raise LaunchArgumentError(f"params_file:={path!r} is not a mapping of node names to "
                                  "'ros__parameters'")
    for node, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise LaunchArgumentError(f"params_file:={path!r}: node {node!r} has no "
                                      "'ros__parameters' mapping")


def _config(name: str):
    return os.path.join(FindPackageShare(PKG).find(PKG), "config", f"{name}.yaml")


def node_overrides(a: dict) -> dict:
    """{node name: the parameters the launch sets on it} for checked arguments ``a`` (on top of
    config/<node>.yaml and the params file; bench/bench_launch.py starts the same nodes directly
    with them)."""
    episodes = a["episodes"]
    return {
        # start stepping once the demonstrator (action / observation) and BOTH the recorder and
        # the learner (transition:2) are matched: transitions are volatile, a learner still
        # estimating T(s'|s,a) when the episodes run would never hear them
        "simulator": {"task": a["task"], "num_episodes": episodes, "seed": a["seed"],
                      "wait_for_recorder": True,
                      "wait_for_subscribers": ["action", "observation", "transition:2"]},
        "demonstrator": {"task": a["task"], "seed": a["seed"]},
        # stopped by the launch (SIGINT: the bag is closed) once the learner is done, so that
        # what the learner published last is in the bag too
        "recorder": {"output": a["output"], "topics": RECORDED,
                     "task": tasks.get(a["task"]).bag_name},
        "learner": {"task": a["task"], "algorithm": a["algorithm"], "live": True,
                    "relearn_every_episodes": episodes,
                    "output": os.path.join(a["output"], MODEL_FILE),
                    "exit_after_learning": not a["serve"]},
    }


def _nodes(a: dict) -> list:
    extra = [a["params_file"]] if a["params_file"] else []
    return [Node(package=PKG, executable=name, name=name, output="screen",
                 parameters=[_config(name), *extra, overrides])
            for name, overrides in node_overrides(a).items()]


def _start(context, *_args, **_kw):
    values = {name: context.launch_configurations[name] for name, _d, _t in ARGUMENTS}
    a = check_arguments(values)   # LaunchArgumentError: launch logs it, stops, exits 1
    nodes = _nodes(a)
    by_name = dict(zip(NODES, nodes, strict=True))
    done: set[str] = set()

    def on_exit(event, ctx):
        name = next(n for n, act in by_name.items() if act is event.action)
        if ctx.is_shutdown:
            return None
        if event.returncode != 0:
            raise RuntimeError(f"node {name} exited with code {event.returncode}; "
                               "stopping the pipeline")
        done.add(name)
        if not a["serve"] and {"simulator", "learner"} <= done:
            return [LogInfo(msg=f"pipeline done: the model is in {a['output']}; "
                                "stopping the recorder and the demonstrator"),
                    EmitEvent(event=Shutdown(reason="pipeline done"))]
        return None

    handlers = [RegisterEventHandler(OnProcessExit(target_action=by_name[n], on_exit=on_exit))
                for n in NODES]
    return [LogInfo(msg=f"pipeline: task {a['task']}, algorithm {a['algorithm']}, "
                        f"{a['episodes']} episodes, bag {a['output']}"
                        + (", serving until Ctrl-C" if a["serve"] else "")),
            *handlers, *nodes]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_start),
    ])
