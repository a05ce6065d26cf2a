"""The source spec: YAML loading and validation (errors name the key)."""
import pytest

from mce_irl_ros.io.sources import TRANSITION_SPEC, SpecError, load_spec, spec_from_dict
from tests.io.sources._bags import ROBOT_SPEC, spec


def test_the_example_spec_loads():
    s = load_spec("config/sources/point_mass_joint_state.yaml")
    assert s.name == "point_mass_joint_state" and s.state_dim == 4 and s.action_dim == 2
    assert s.state[0].joints == ("x", "y") and s.action[0].scale == (0.6, 0.6)
    assert s.timing.rate_hz == 10.0 and s.episodes.by == "gap" and s.tabular.bins == (12, 12)
    assert s.topics() == ["/joint_states", "/cmd_vel"]


def test_builtin_transition_spec():
    assert load_spec("builtin:transition") is TRANSITION_SPEC
    s = spec_from_dict({"kind": "transition", "topic": "/demo"})
    assert s.kind == "transition" and s.topic == "/demo"
    with pytest.raises(SpecError, match="state: not used by kind 'transition'"):
        spec_from_dict({"kind": "transition", "state": []})


def test_slices_expand_and_labels():
    s = spec_from_dict(spec(action=[{"topic": "cmd", "fields": ["data[1:4]"]}]))
    assert s.action[0].fields == ("data[1]", "data[2]", "data[3]") and s.action[0].topic == "/cmd"
    assert s.action_labels() == ["/cmd:data[1]", "/cmd:data[2]", "/cmd:data[3]"]
    assert s.state_labels()[:2] == ["/joint_states:position[a]", "/joint_states:position[b]"]


@pytest.mark.parametrize("changes, key", [
    ({"bogus": 1}, "bogus"),
    ({"state": []}, "state"),
    ({"state": [{"topic": "/j", "field": "position"}]}, r"state\[0\].joints"),
    ({"state": [{"topic": "/j", "field": "speed", "joints": ["a"]}]}, r"state\[0\].field"),
    ({"state": [{"topic": "/j", "joints": ["a", "a"]}]}, r"state\[0\].joints"),
    ({"action": [{"fields": ["x"]}]}, r"action\[0\].topic"),
    ({"action": [{"topic": "/c", "fields": ["x"], "colour": 1}]}, r"action\[0\].colour"),
    ({"action": [{"topic": "/c", "fields": ["a", "b"], "scale": [1, 2, 3]}]},
     r"action\[0\].scale"),
    ({"action": [{"topic": "/c", "fields": ["data[:3]"]}]}, r"action\[0\].fields\[0\]"),
    ({"timing": {"pairing": "nearest"}}, "timing.tolerance_s"),
    ({"timing": {"rate_hz": -1}}, "timing.rate_hz"),
    ({"timing": {"clock": "wall"}}, "timing.clock"),
    ({"episodes": {"by": "marker"}}, "episodes.marker_topic"),
    ({"episodes": {"window_steps": 2.5}}, "episodes.window_steps"),
    ({"tabular": {"dims": [0, 9], "bins": [3, 3]}}, r"tabular.dims\[1\]"),
    ({"tabular": {"bins": [3]}}, "tabular.bins"),
    ({"tabular": {"bins": [3, 3], "low": [0, 0]}}, "tabular.high"),
])
def test_bad_specs_name_the_key(changes, key):
    with pytest.raises(SpecError, match=key):
        spec_from_dict(spec(**changes))


def test_yaml_errors(tmp_path):
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("state: [\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(tmp_path / "bad.yaml")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(SpecError, match="empty"):
        load_spec(tmp_path / "empty.yaml")
    import yaml
    (tmp_path / "ok.yaml").write_text(yaml.safe_dump(ROBOT_SPEC))
    assert load_spec(tmp_path / "ok.yaml").path == str(tmp_path / "ok.yaml")


@pytest.mark.parametrize("text, match", [
    ("{a: 2001-02-30}", "cannot be constructed"),          # PyYAML raised ValueError
    ("{a: !!int 1a}", "cannot be constructed"),
    ("{a: " + "[" * 3000 + "}", "nested deeper"),          # RecursionError
    ("{a: &x [1], b: *x}", "anchor"),                      # aliases refused, as in metadata.yaml
])
def test_hostile_yaml_is_a_spec_error(text, match, tmp_path):
    """Found by fuzzing (helper Z): each raised ValueError / RecursionError through load_spec."""
    with pytest.raises(SpecError, match=match):
        load_spec(text)
    (tmp_path / "s.yaml").write_text(text)
    with pytest.raises(SpecError, match=match):
        load_spec(tmp_path / "s.yaml")


def test_spec_file_not_utf8_fifo_or_huge(tmp_path):
    import os

    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe state: 1")
    with pytest.raises(SpecError, match="not UTF-8"):
        load_spec(tmp_path / "bin.yaml")
    os.mkfifo(tmp_path / "fifo.yaml")                         # the open would block forever
    with pytest.raises(SpecError, match="not a regular file"):
        load_spec(tmp_path / "fifo.yaml")
    (tmp_path / "big.yaml").write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(SpecError, match="not a source spec"):
        load_spec(tmp_path / "big.yaml")


def test_inline_spec_string():
    import json
    s = load_spec(json.dumps(ROBOT_SPEC))
    assert s.name == "arm" and s.state_dim == 4
    with pytest.raises(SpecError, match="inline spec"):
        load_spec("{state: [")
