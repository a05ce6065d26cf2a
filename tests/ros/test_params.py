"""ros/params.py: typed parameter specs.  Param.check / ParamSpec.check_values /
validate_params_file need no rclpy; one test declares a spec on a real node."""
from __future__ import annotations

import math

import pytest

from mce_irl_ros.ros.params import Param, ParamError, ParamSpec, validate_params_file

SPEC = ParamSpec("demo", [
    Param("iterations", 10, "Iterations.", minimum=1, maximum=1000, read_only=False),
    Param("rate", 2.0, "Rate in Hz.", minimum=0.0, exclusive_minimum=True, maximum=100.0,
          read_only=False),
    Param("mode", "fast", "Mode.", choices=("fast", "slow")),
    Param("enabled", True, "On or off."),
    Param("topics", ["a", "b"], "Topics."),
    Param("extra", [], "Anything list-like."),
    Param("wait", 1, "An int or a list.", dynamic_typing=True),
    Param("bins", [12, 12], "Ints."),
    Param("gains", [0.5], "Floats."),
])


def test_check_types_and_normalisation():
    p = SPEC.get("rate")
    assert p.check(3) == 3.0 and isinstance(p.check(3), float)
    assert SPEC.get("topics").check(("x",)) == ["x"]
    assert SPEC.get("extra").check(None) == [] and SPEC.get("extra").check(b"") == []
    assert SPEC.get("wait").check(["t"]) == ["t"] and SPEC.get("wait").check(3) == 3
    assert SPEC.get("gains").check([1, 2.5]) == [1.0, 2.5]
    assert SPEC.get("extra").check([1, "x"]) == [1, "x"]     # empty default: any elements
    for name, bad, words in [
            ("iterations", 2.5, "must be an integer"), ("iterations", True, "must be an integer"),
            ("rate", "x", "must be a number"), ("rate", True, "must be a number"),
            ("rate", math.inf, "must be finite"), ("rate", math.nan, "must be finite"),
            ("enabled", 1, "must be a bool"), ("mode", 3, "must be a string"),
            ("topics", "a", "must be a list of strings"), ("topics", {"a": 1}, "must be a list"),
            ("topics", ["a", 3], "got 3 at index 1"), ("bins", [1, 2.5], "got 2.5 at index 1"),
            ("gains", [1.0, "x"], "got 'x' at index 1")]:
        with pytest.raises(ParamError, match=repr(name)) as ei:
            SPEC.get(name).check(bad)
        assert words in str(ei.value), (name, bad, str(ei.value))


def test_check_ranges_and_choices():
    it, rate, mode = SPEC.get("iterations"), SPEC.get("rate"), SPEC.get("mode")
    assert it.check(1) == 1 and it.check(1000) == 1000
    with pytest.raises(ParamError, match=r"'iterations' must be >= 1, got 0"):
        it.check(0)
    with pytest.raises(ParamError, match=r"'iterations' must be <= 1000, got 1001"):
        it.check(1001)
    with pytest.raises(ParamError, match=r"'rate' must be > 0, got 0.0"):
        rate.check(0.0)
    assert rate.check(1e-9) == 1e-9
    with pytest.raises(ParamError, match=r"'mode' must be one of 'fast', 'slow'; got 'medium'"):
        mode.check("medium")
    assert rate.constraint_text() == "> 0; <= 100"
    assert mode.constraint_text() == "one of 'fast', 'slow'"


def test_spec_table():
    assert len(SPEC) == 9 and "rate" in SPEC and "nope" not in SPEC and SPEC.get("nope") is None
    assert [p.name for p in SPEC][:2] == ["iterations", "rate"]
    both = SPEC + [Param("more", 1, "One more.", minimum=0)]
    assert both.node == "demo" and len(both) == 10 and len(SPEC) == 9
    with pytest.raises(ValueError, match="duplicate"):
        SPEC + [Param("rate", 1.0, "Again.")]
    with pytest.raises(TypeError):
        Param("bad", None, "No type.").kind  # noqa: B018


def test_check_values():
    got = SPEC.check_values({"iterations": 5, "rate": 1})
    assert got["iterations"] == 5 and got["rate"] == 1.0 and got["mode"] == "fast"
    assert got["topics"] == ["a", "b"]
    with pytest.raises(ParamError, match=r"demo: unknown parameter\(s\) bogus, zzz"):
        SPEC.check_values({"bogus": 1, "zzz": 2, "rate": 1.0})
    with pytest.raises(ParamError, match="'iterations' must be >= 1"):
        SPEC.check_values({"iterations": 0})


class _P:
    def __init__(self, name, value):
        self.name, self.value = name, value


def test_check_update():
    assert SPEC.check_update([_P("iterations", 7), _P("unknown", 1)]) is None
    assert "'iterations' must be <= 1000" in SPEC.check_update([_P("iterations", 5000)])
    assert "read-only" in SPEC.check_update([_P("mode", "slow")])


def _write(tmp_path, text):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    return f


def test_validate_params_file(tmp_path):
    specs = {"demo": SPEC}
    good = _write(tmp_path, "demo:\n  ros__parameters:\n    iterations: 3\n    rate: 5\n"
                            "    topics: [x]\n")
    assert validate_params_file(good, specs) == []
    bad = _write(tmp_path, "/**/demo:\n  ros__parameters:\n    iterations: 0\n    rte: 5.0\n"
                           "    mode: medium\n    enabled: 'yes'\n")
    problems = validate_params_file(bad, specs)
    assert len(problems) == 4, problems
    text = "\n".join(problems)
    for key in ("'iterations' must be >= 1", "unknown parameter 'rte'", "'mode' must be one of",
                "'enabled' must be a bool"):
        assert key in text, (key, text)
    assert all(str(bad) in p and "demo" in p for p in problems)
    other = _write(tmp_path, "nobody:\n  ros__parameters:\n    x: 1\n")
    assert "unknown node 'nobody'" in validate_params_file(other, specs)[0]
    star = _write(tmp_path, "'**':\n  ros__parameters:\n    rate: -1.0\n    mode: slow\n")
    assert validate_params_file(star, specs) == [f"{star}: **: parameter 'rate' must be > 0, "
                                                 "got -1.0"]
    for text, words in [("a: [1", "not valid YAML"), ("- 1\n", "mapping of node names"),
                        ("demo:\n  params: {}\n", "exactly one 'ros__parameters'")]:
        with pytest.raises(ParamError, match=words):
            validate_params_file(_write(tmp_path, text), specs)


def test_declare_on_a_node_descriptor_and_refused_set():
    """declare() puts description, range and read_only into the descriptor; ros2 param set
    with a value out of range is refused with the reason and the old value stays."""
    pytest.importorskip("rclpy")
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from mce_irl_ros.ros.runtime import ConfigError, NodeBase

    ctx = Context()
    rclpy.init(context=ctx, domain_id=24)
    try:
        node = NodeBase("params_test", context=ctx,
                        parameter_overrides=[Parameter("iterations", value=20)])
        try:
            ns = node.declare_params(SPEC)
            assert ns.iterations == 20 and ns.rate == 2.0 and ns.topics == ["a", "b"]
            d_it, d_rate, d_mode = node.describe_parameters(["iterations", "rate", "mode"])
            assert d_it.description == "Iterations." and not d_it.read_only
            (r,) = d_it.integer_range
            assert (r.from_value, r.to_value) == (1, 1000)
            (fr,) = d_rate.floating_point_range
            assert (fr.from_value, fr.to_value) == (0.0, 100.0)
            assert d_rate.additional_constraints == "> 0; <= 100"
            assert d_mode.read_only and "one of 'fast', 'slow'" in d_mode.additional_constraints
            assert node.describe_parameter("executor").read_only   # NodeBase.BASE_PARAMS

            (res,) = node.set_parameters([Parameter("iterations", value=5000)])
            assert not res.successful and "5000" in res.reason, res.reason
            assert node.get_parameter("iterations").value == 20
            (res,) = node.set_parameters([Parameter("rate", value=0.0)])  # in ROS range, not ours
            assert not res.successful and "'rate' must be > 0" in res.reason, res.reason
            assert node.get_parameter("rate").value == 2.0
            (res,) = node.set_parameters([Parameter("iterations", value=30)])
            assert res.successful and node.get_parameter("iterations").value == 30
            (res,) = node.set_parameters([Parameter("mode", value="slow")])
            assert not res.successful and node.get_parameter("mode").value == "fast"
        finally:
            node.destroy_node()
        bad = NodeBase("params_test2", context=ctx,
                       parameter_overrides=[Parameter("iterations", value=0)])
        try:
            with pytest.raises(ConfigError, match="parameter 'iterations' must be >= 1, got 0"):
                bad.declare_params(SPEC)   # rclpy refuses it (range): the reason in our words
        finally:
            bad.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
