"""config/*.yaml say "Defaults shown": every parameter a file sets must be one its node
declares, and where the node's default is a literal in the source, the file must show that
value. Read from the node sources with ``ast`` (``self.param`` / ``p`` / ``P`` calls), so a
renamed or re-defaulted parameter fails here instead of silently diverging from the file."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NODES = ROOT / "mce_irl_ros" / "nodes"
# config file -> (node section in the file, node sources declaring its parameters)
FILES = {
    "simulator.yaml": ("simulator", ["simulator.py"]),
    "demonstrator.yaml": ("demonstrator", ["demonstrator.py"]),
    "recorder.yaml": ("recorder", ["recorder.py"]),
    "learner.yaml": ("learner", ["learner.py"]),
    "learner_airl.yaml": ("learner", ["learner.py"]),
    "learner_airl_seals.yaml": ("learner", ["learner.py"]),
    "learner_airl_hopper.yaml": ("learner", ["learner.py"]),
    "executor.yaml": ("executor", ["executor.py"]),
    "replay.yaml": ("replay", ["replay.py"]),
}
# per file: parameters whose value there is deliberately not the node default
OVERRIDES = {"learner_airl.yaml": {"algorithm"},
             "learner_airl_seals.yaml": {"algorithm", "task", "iterations", "log_every"},
             "learner_airl_hopper.yaml": {"algorithm", "task", "iterations", "log_every", "disc_steps",
                                          "reward_input_norm"},
             "executor.yaml": {"executor"}}   # documented in the file: single, not events

_MISSING = object()


def declared(sources) -> dict:
    """{name: literal default or _MISSING} of every parameter declared in ``sources`` (and the
    shared ones of nodes/_common.py)."""
    out = {}
    for src in list(sources) + ["_common.py"]:
        tree = ast.parse((NODES / src).read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call) or len(node.args) < 2:
                continue
            f = node.func
            name = f.id if isinstance(f, ast.Name) else (f.attr if isinstance(f, ast.Attribute)
                                                         else "")
            if name not in ("p", "P", "param"):
                continue
            first = node.args[0]
            if not (isinstance(first, ast.Constant) and isinstance(first.value, str)):
                continue
            try:
                default = ast.literal_eval(node.args[1])
            except ValueError:
                default = _MISSING
            out[first.value] = default
    return out


@pytest.mark.parametrize("fname", sorted(FILES))
def test_config_file_matches_the_node(fname):
    section, sources = FILES[fname]
    doc = yaml.safe_load((ROOT / "config" / fname).read_text())
    assert list(doc) == [section], f"config/{fname}: top-level key must be {section!r}"
    params = doc[section]["ros__parameters"]
    decl = declared(sources)
    assert len(decl) > 5, decl                      # the parser found the declarations
    unknown = sorted(set(params) - set(decl))
    assert not unknown, f"config/{fname} sets parameters its node does not declare: {unknown}"
    wrong = {k: (v, decl[k]) for k, v in params.items()
             if decl[k] is not _MISSING and k not in OVERRIDES.get(fname, set())
             and not (v == decl[k] and type(v) in (type(decl[k]), int, float)
                      and (isinstance(v, bool) == isinstance(decl[k], bool)))}
    assert not wrong, (f"config/{fname} shows values that are not the node's defaults "
                       f"(file, node): {wrong}")


#: learner parameters whose default depends on the task (learner.ADVERSARIAL_DEFAULTS)
TASK_DEFAULTS = {"learner_airl.yaml": "point_mass", "learner_airl_seals.yaml": "gym"}


@pytest.mark.parametrize("fname", sorted(TASK_DEFAULTS))
def test_learner_task_dependent_defaults_shown(fname):
    from mce_irl_ros.nodes.learner import ADVERSARIAL_DEFAULTS

    params = yaml.safe_load((ROOT / "config" / fname).read_text())["learner"]["ros__parameters"]
    want = ADVERSARIAL_DEFAULTS[TASK_DEFAULTS[fname]]
    assert set(want) <= set(params), f"config/{fname} does not show {sorted(set(want) - set(params))}"
    wrong = {k: (params[k], v) for k, v in want.items() if params[k] != v or type(params[k]) is not type(v)}
    assert not wrong, f"config/{fname}: (file, node default for its task) {wrong}"


def test_the_check_can_fail(tmp_path):
    """The parser sees a parameter and its default (guards against a check that passes
    because it reads nothing)."""
    decl = declared(["simulator.py"])
    assert decl["episode_length"] == 50 and decl["resend_buffer"] == 50000 and "executor" in decl
    assert decl["mode"] == "lockstep"
