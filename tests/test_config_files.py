"""config/*.yaml say "Defaults shown": each file is a ROS params file for one node, checked
against that node's parameter table (``mce_irl_ros.nodes.<node>.PARAMS`` plus
``NodeBase.BASE_PARAMS``) with :func:`mce_irl_ros.ros.params.validate_params_file`: every key
must be a declared parameter of the right type and range, and where the file shows a value it
must be the node's default (unless listed in OVERRIDES)."""
from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml

from mce_irl_ros.ros.params import ParamSpec, load_params_file, validate_params_file

pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
NODES = ("simulator", "demonstrator", "recorder", "learner", "executor", "replay")
# config file -> the node it configures (its top-level key)
FILES = {
    "simulator.yaml": "simulator",
    "demonstrator.yaml": "demonstrator",
    "recorder.yaml": "recorder",
    "learner.yaml": "learner",
    "learner_airl.yaml": "learner",
    "learner_airl_seals.yaml": "learner",
    "learner_airl_hopper.yaml": "learner",
    "executor.yaml": "executor",
    "replay.yaml": "replay",
}
# per file: parameters whose value there is deliberately not the node default
OVERRIDES = {"learner_airl.yaml": {"algorithm"},
             "learner_airl_seals.yaml": {"algorithm", "task", "iterations", "log_every"},
             "learner_airl_hopper.yaml": {"algorithm", "task", "iterations", "log_every", "disc_steps",
                                          "reward_input_norm"},
             "executor.yaml": {"executor"}}   # documented in the file: single, not events


def node_spec(node: str) -> ParamSpec:
    """``PARAMS + NodeBase.BASE_PARAMS`` of node module ``mce_irl_ros.nodes.<node>``."""
    from mce_irl_ros.ros.runtime import NodeBase

    module = importlib.import_module(f"mce_irl_ros.nodes.{node}")
    spec = getattr(module, "PARAMS", None)
    assert isinstance(spec, ParamSpec), (
        f"mce_irl_ros.nodes.{node} has no module-level PARAMS = ParamSpec({node!r}, [...]) "
        "(every node declares its parameters from one table; see mce_irl_ros.ros.params)")
    assert spec.node == node, f"mce_irl_ros.nodes.{node}.PARAMS is named {spec.node!r}"
    return spec + NodeBase.BASE_PARAMS


def task_dependent(node: str) -> set[str]:
    """Parameters whose default depends on the task (the learner's ADVERSARIAL_DEFAULTS,
    checked by test_learner_task_dependent_defaults_shown)."""
    if node != "learner":
        return set()
    from mce_irl_ros.nodes.learner import ADVERSARIAL_DEFAULTS

    return {k for table in ADVERSARIAL_DEFAULTS.values() for k in table}


def test_every_config_file_is_listed():
    assert sorted(p.name for p in CONFIG.glob("*.yaml")) == sorted(FILES)


@pytest.mark.parametrize("node", NODES)
def test_every_node_has_a_params_table(node):
    spec = node_spec(node)
    assert len(spec) > 3
    undescribed = [p.name for p in spec if not p.description.strip()]
    assert not undescribed, f"{node}: parameters without a description: {undescribed}"
    unbounded = [p.name for p in spec if p.kind in ("int", "float") and not p.dynamic_typing
                 and p.choices is None and (p.minimum is None or p.maximum is None)]
    assert not unbounded, f"{node}: numeric parameters without a minimum and a maximum: " \
        f"{unbounded}"


@pytest.mark.parametrize("fname", sorted(FILES))
def test_config_file_matches_the_node(fname):
    node = FILES[fname]
    path = CONFIG / fname
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == [node], f"config/{fname}: top-level key must be {node!r}"
    spec = node_spec(node)
    problems = validate_params_file(path, {node: spec})
    assert not problems, "\n".join(problems)
    params = load_params_file(path)[node]
    defaults = spec.defaults()
    skip = OVERRIDES.get(fname, set()) | task_dependent(node)
    wrong = {k: (v, defaults[k]) for k, v in params.items() if k not in skip
             and (v if spec.get(k).dynamic_typing else spec.get(k).check(v)) != defaults[k]}
    assert not wrong, (f"config/{fname} shows values that are not the node's defaults "
                       f"(file, node): {wrong}")


#: learner parameters whose default depends on the task (learner.ADVERSARIAL_DEFAULTS)
TASK_DEFAULTS = {"learner_airl.yaml": "point_mass", "learner_airl_seals.yaml": "gym"}


@pytest.mark.parametrize("fname", sorted(TASK_DEFAULTS))
def test_learner_task_dependent_defaults_shown(fname):
    from mce_irl_ros.nodes.learner import ADVERSARIAL_DEFAULTS

    params = yaml.safe_load((CONFIG / fname).read_text())["learner"]["ros__parameters"]
    want = ADVERSARIAL_DEFAULTS[TASK_DEFAULTS[fname]]
    assert set(want) <= set(params), f"config/{fname} does not show {sorted(set(want) - set(params))}"
    wrong = {k: (params[k], v) for k, v in want.items() if params[k] != v or type(params[k]) is not type(v)}
    assert not wrong, f"config/{fname}: (file, node default for its task) {wrong}"


def test_the_check_can_fail(tmp_path):
    """A bad params file is refused with the key named: an unknown key, a wrong type, a value
    out of range, a value not among the choices, a wrong node name."""
    spec = node_spec("simulator")
    bad = tmp_path / "bad.yaml"
    bad.write_text("simulator:\n  ros__parameters:\n"
                   "    episode_lenght: 50\n"            # typo: unknown key
                   "    seed: 'three'\n"                 # wrong type
                   "    real_time_factor: 0.0\n"         # out of range (>= 0.001)
                   "    mode: fast\n"                    # not a choice
                   "    num_episodes: 10\n")             # fine
    problems = validate_params_file(bad, {"simulator": spec})
    assert len(problems) == 4, problems
    text = "\n".join(problems)
    for words in ("unknown parameter 'episode_lenght'", "'seed' must be an integer",
                  "'real_time_factor' must be >= 0.001", "'mode' must be one of"):
        assert words in text, (words, text)
    other = tmp_path / "other.yaml"
    other.write_text("simulatr:\n  ros__parameters:\n    seed: 1\n")
    assert "unknown node 'simulatr'" in validate_params_file(other, {"simulator": spec})[0]
    # and the shipped file passes the same check
    assert validate_params_file(CONFIG / "simulator.yaml", {"simulator": spec}) == []
