"""mce_irl_ros.ros.conversions: round trips through real messages (and CDR), validation errors
that name the field and the problem."""
from __future__ import annotations

import array
import math

import numpy as np
import pytest

from mce_irl_ros.ros import conversions as conv

msg = pytest.importorskip("mce_irl_interfaces.msg")


def _cdr_roundtrip(m):
    from rclpy.serialization import deserialize_message, serialize_message

    return deserialize_message(serialize_message(m), type(m))


# --------------------------------------------------------------------------- as_vector


def test_as_vector_accepts_and_copies():
    a = array.array("d", [1.0, 2.0])
    v = conv.as_vector(a, "x", length=2)
    assert v.dtype == np.float64 and v.tolist() == [1.0, 2.0]
    v[0] = 9.0
    assert a[0] == 1.0  # a copy, not a view of the message buffer
    assert conv.as_vector([1, 2, 3], "x").dtype == np.float64
    assert conv.as_vector(array.array("d"), "x").shape == (0,)


@pytest.mark.parametrize("values, kwargs, reason, text", [
    ([1.0, 2.0, 3.0], {"length": 4}, "wrong_length", "obs: wrong length 3, expected 4"),
    ([1.0], {"lengths": (2, 3)}, "wrong_length", "obs: wrong length 1, expected 2 or 3"),
    ([0.0, math.nan], {}, "non_finite", "obs[1]: nan is not finite"),
    ([math.inf], {}, "non_finite", "obs[0]: inf is not finite"),
    ([-math.inf], {"allow_nan": True}, "non_finite", "obs[0]: -inf is not finite"),
    ([1e7], {}, "too_large", "obs[0]: 10000000.0 is too large"),
    (np.zeros(5000), {}, "too_large", "obs: too large (5000 elements, at most 4096)"),
    ([0.0, 1.5], {"low": -1.0, "high": 1.0}, "out_of_range", "obs[1]: 1.5 is out of range [-1, 1]"),
    ([[1.0, 2.0]], {}, "wrong_type", "obs: expected a 1-D array"),
    (["a"], {}, "wrong_type", "obs: not a float array"),
])
def test_as_vector_errors_name_field_and_problem(values, kwargs, reason, text):
    with pytest.raises(conv.ConversionError) as ei:
        conv.as_vector(values, "obs", **kwargs)
    assert ei.value.reason == reason
    assert str(ei.value).startswith(text), str(ei.value)
    assert isinstance(ei.value, ValueError)


def test_as_vector_nan_allowed_when_asked():
    v = conv.as_vector([math.nan, 1.0], "r", allow_nan=True)
    assert math.isnan(v[0])


# --------------------------------------------------------------------------- messages


def test_observation_roundtrip_through_cdr():
    m = conv.observation_msg(np.array([0.1, -0.2, 0.3, 0.0]), 7, 3, stamp_ns=1_500_000_000_123,
                             frame_id="world")
    assert isinstance(m.observation, array.array)
    d = conv.observation_from_msg(_cdr_roundtrip(m))
    assert d.episode_id == 7 and d.step == 3 and d.stamp_ns == 1_500_000_000_123
    np.testing.assert_array_equal(d.observation, [0.1, -0.2, 0.3, 0.0])


def test_observation_validation():
    m = msg.Observation()
    m.observation = [1.0, 2.0]
    with pytest.raises(conv.ConversionError, match=r"^observation: wrong length 2, expected 4"):
        conv.observation_from_msg(m)
    m.observation = [1.0, 2.0, math.nan, 0.0]
    with pytest.raises(conv.ConversionError, match=r"^observation\[2\]: nan is not finite"):
        conv.observation_from_msg(m)
    with pytest.raises(conv.ConversionError, match="wrong length 3"):
        conv.observation_msg([1.0, 2.0, 3.0], 0, 0)


@pytest.mark.parametrize("action, values", [(0, [0.0]), (8, [8.0]), (np.int64(3), [3.0]),
                                            ([0.5, -1.0], [0.5, -1.0])])
def test_action_roundtrip(action, values):
    m = _cdr_roundtrip(conv.action_msg(action, 2, 5))
    d = conv.action_from_msg(m)
    assert d.values.tolist() == values and (d.episode_id, d.step) == (2, 5)
    if isinstance(action, (int, np.integer)):
        assert d.discrete and d.action == int(action) and isinstance(d.action, int)
    else:
        assert not d.discrete and d.action.tolist() == values


@pytest.mark.parametrize("values, reason, text", [
    ([1.0, 2.0, 3.0], "wrong_length", "action: wrong length 3, expected 1 or 2"),
    ([], "wrong_length", "action: wrong length 0"),
    ([math.nan], "non_finite", "action[0]: nan is not finite"),
    ([0.0, math.inf], "non_finite", "action[1]: inf is not finite"),
    ([9.0], "out_of_range", "action[0]: discrete action 9 is out of range [0, 9)"),
    ([-1.0], "out_of_range", "action[0]: discrete action -1 is out of range"),
    ([2.5], "not_integer", "action[0]: discrete action 2.5 is not an integer index"),
    ([0.5, 1.5], "out_of_range", "action[1]: 1.5 is out of range [-1, 1]"),
    (list(range(100)), "too_large", "action: too large (100 elements"),
])
def test_action_validation(values, reason, text):
    m = msg.Action()
    m.action = [float(v) for v in values]
    with pytest.raises(conv.ConversionError) as ei:
        conv.action_from_msg(m)
    assert ei.value.reason == reason and str(ei.value).startswith(text), str(ei.value)


def test_action_discrete_only_and_msg_errors():
    m = conv.action_msg([0.1, 0.2], 0, 0)
    with pytest.raises(conv.ConversionError, match="expected 1"):
        conv.action_from_msg(m, allow_continuous=False)
    with pytest.raises(conv.ConversionError, match="out of range"):
        conv.action_msg(9, 0, 0)
    with pytest.raises(conv.ConversionError, match=r"action\[0\]: 2.0 is out of range"):
        conv.action_msg([2.0, 0.0], 0, 0)
    with pytest.raises(conv.ConversionError, match="action.step"):
        conv.action_msg(1, 0, -1)


def test_transition_roundtrip_and_validation():
    s, s2 = np.array([0.1, 0.2, 0.0, 0.0]), np.array([0.2, 0.2, 1.0, 0.0])
    m = conv.transition_msg(4, 9, s, 1, s2, truncated=True, stamp_ns=42)
    d = conv.transition_from_msg(_cdr_roundtrip(m))
    assert (d.episode_id, d.step, d.done, d.truncated, d.stamp_ns) == (4, 9, False, True, 42)
    assert d.action.tolist() == [1.0] and math.isnan(d.reward)
    np.testing.assert_array_equal(d.state, s)
    np.testing.assert_array_equal(d.next_state, s2)
    m.reward = 1.5
    assert conv.transition_from_msg(m).reward == 1.5
    for field, value, text in [
        ("state", [0.0, 0.0, 0.0], "transition.state: wrong length 3, expected 4"),
        ("next_state", [0.0, math.nan, 0.0, 0.0], "transition.next_state[1]: nan is not finite"),
        ("action", [1.0, 2.0, 3.0], "transition.action: wrong length 3"),
        ("action", [0.5], "transition.action[0]: discrete action 0.5 is not an integer"),
        ("reward", math.inf, "transition.reward: inf is not finite"),
    ]:
        bad = conv.transition_msg(4, 9, s, 1, s2)
        setattr(bad, field, value)
        with pytest.raises(conv.ConversionError) as ei:
            conv.transition_from_msg(bad)
        assert str(ei.value).startswith(text), str(ei.value)


def test_episode_event_and_reward_estimate():
    m = _cdr_roundtrip(conv.episode_event_msg(conv.EVENT_END, 3, 50, episode_return=-2.5,
                                              seed=11))
    d = conv.episode_event_from_msg(m)
    assert (d.event, d.episode_id, d.steps, d.episode_return, d.seed) == (1, 3, 50, -2.5, 11)
    assert d.name == "END"
    with pytest.raises(conv.ConversionError, match="START"):
        conv.episode_event_msg(7, 0, 0)
    r = conv.reward_estimate_from_msg(_cdr_roundtrip(
        conv.reward_estimate_msg(1, 2, 0.25, "ground_truth")))
    assert (r.episode_id, r.step, r.reward, r.reward_model_id) == (1, 2, 0.25, "ground_truth")
    bad = conv.reward_estimate_msg(1, 2, math.nan, "x")
    with pytest.raises(conv.ConversionError, match="reward_estimate.reward"):
        conv.reward_estimate_from_msg(bad)


def test_joint_state_from_task_and_back():
    from mce_irl_ros.tasks import default_task

    task = default_task(seed=0)
    m = _cdr_roundtrip(conv.joint_state_msg(task.joint_state(), stamp_ns=5))
    d = conv.joint_state_from_msg(m)
    assert d.name == ("x", "y") and d.stamp_ns == 5
    np.testing.assert_allclose(d.position, task.position)
    with pytest.raises(conv.ConversionError, match="joint_state.velocity: wrong length 1"):
        conv.joint_state_msg(["x", "y"], [0.0, 0.0], [1.0])
    m.effort = [1.0, 2.0, 3.0]
    with pytest.raises(conv.ConversionError, match="joint_state.effort"):
        conv.joint_state_from_msg(m)


def test_reward_model_roundtrip_and_validation():
    r = np.arange(144 * 9, dtype=float).reshape(144, 9) / 100
    m = conv.reward_model_msg(r, reward_model_id="m1", algorithm="mce_irl", task="t",
                              grid_low=[-1, -1], grid_high=[1, 1], grid_bins=[12, 12],
                              num_action_bins=9, horizon=50, metadata={"lr": np.float64(0.5)})
    d = conv.reward_model_from_msg(_cdr_roundtrip(m))
    np.testing.assert_array_equal(d.reward, r)
    assert (d.num_states, d.num_actions, d.grid_bins, d.horizon) == (144, 9, (12, 12), 50)
    assert d.metadata == {"lr": 0.5} and d.reward_model_id == "m1"
    s_only = conv.reward_model_from_msg(conv.reward_model_msg(np.zeros(144), reward_model_id="s",
                                                              num_actions=9))
    assert s_only.reward.shape == (144,) and s_only.num_actions == 9
    bad = conv.reward_model_msg(r, reward_model_id="m1")
    bad.reward = bad.reward[:-1]
    with pytest.raises(conv.ConversionError, match="reward_model.reward: wrong length 1295"):
        conv.reward_model_from_msg(bad)
    bad = conv.reward_model_msg(r, reward_model_id="m1", grid_low=[-1, -1], grid_high=[1, 1],
                                grid_bins=[10, 12])
    with pytest.raises(conv.ConversionError, match="num_states=144"):
        conv.reward_model_from_msg(bad)
    with pytest.raises(conv.ConversionError, match="not finite"):
        conv.reward_model_msg(np.array([1.0, np.nan]), reward_model_id="x")
    with pytest.raises(conv.ConversionError, match="does not match"):
        conv.reward_model_msg(r, reward_model_id="x", num_states=100)


def test_validate_message_dispatch():
    m = conv.transition_msg(0, 0, [0.0] * 4, 1, [0.0] * 4)
    assert isinstance(conv.validate_message("mce_irl_interfaces/msg/Transition", m),
                      conv.TransitionData)
    assert conv.validate_message("std_msgs/msg/String", object()) is None


def test_time_helpers():
    t = conv.ns_to_time(3_000_000_007)
    assert (t.sec, t.nanosec) == (3, 7) and conv.time_to_ns(t) == 3_000_000_007


@pytest.mark.parametrize("values", [[1.0, 2.0], [math.nan, 1.0], [1.0, math.inf], [1e7, math.nan],
                                    [0.5, -1.5], [], [2e6, 0.0], list(range(40))])
@pytest.mark.parametrize("kwargs", [{}, {"allow_nan": True}, {"low": -1.0, "high": 1.0},
                                    {"max_abs": None, "lengths": (1, 2)}, {"max_len": 16}])
def test_fast_path_for_message_arrays_matches_numpy_path(values, kwargs):
    """Message fields (array.array('d')) take a pure-python fast path: same result/errors."""
    def outcome(v):
        try:
            return ("ok", conv.as_vector(v, "f", **kwargs).tolist())
        except conv.ConversionError as exc:
            return ("err", exc.reason, str(exc))

    a = outcome(array.array("d", values))
    b = outcome(np.array(values, dtype=np.float64))
    assert repr(a) == repr(b)


# --------------------------------------------------------------------------- the package


def test_every_public_name_is_one_module_of_the_package():
    import importlib

    mods = ("validation", "project", "standard", "reward_model", "recorder", "sequence")
    owner = {}
    for name in mods:
        mod = importlib.import_module(f"mce_irl_ros.ros.conversions.{name}")
        for n in mod.__all__:
            assert n not in owner, f"{n} in {owner.get(n)} and {name}"
            owner[n] = name
            assert getattr(conv, n) is getattr(mod, n)
    assert set(conv.__all__) == set(owner) | {"validate_message", "VALIDATED_TYPES"}


def test_default_dims_are_the_default_tasks():
    from mce_irl_ros.tasks import registry

    d = registry.default()
    assert (conv.OBSERVATION_DIM, conv.STATE_DIM, conv.CONTINUOUS_ACTION_DIM,
            conv.NUM_DISCRETE_ACTIONS) == (d.obs_dim, d.state_dim, d.action_dim, d.n_actions)


def test_msg_to_reward_model_needs_a_grid_reward():
    m = conv.reward_model_msg(np.zeros((4, 2, 4)), reward_model_id="sas", grid_low=[0, 0],
                              grid_high=[1, 1], grid_bins=[2, 2], horizon=3)
    with pytest.raises(ValueError, match=r"\[4, 2, 4\] is not supported"):
        conv.msg_to_reward_model(m)
    m = conv.reward_model_msg(np.arange(4.0), reward_model_id="s", num_actions=2, grid_low=[0, 0],
                              grid_high=[1, 1], grid_bins=[2, 2], horizon=3,
                              metadata={"x": np.arange(2)})
    rm = conv.msg_to_reward_model(_cdr_roundtrip(m))
    assert rm.reward.tolist() == [0, 1, 2, 3] and rm.metadata == {"x": [0, 1]}
    from mce_irl_ros.tasks import registry

    back = conv.reward_model_to_msg(rm, stamp_ns=5)     # task '' = the default task
    assert conv.time_to_ns(back.header.stamp) == 5
    assert back.num_action_bins == registry.default().action_bins_per_axis
    rm.task = "seals/Swimmer-v1"                        # a gym task: no action bins
    assert conv.reward_model_to_msg(rm).num_action_bins == 0
