"""Hypothesis strategies of malformed (and well-formed) messages for every subscribed topic,
with the reason each must be dropped with (used by test_fuzz_validation.py, test_fuzz_callbacks.py
and test_fuzz_nodes.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from mce_irl_ros.ros import conversions as conv

msgs = pytest.importorskip("mce_irl_interfaces.msg")

#: hypothesis settings of the in-process fuzz tests (validators; node callbacks)
FAST = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NODE = settings(max_examples=40, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

# --------------------------------------------------------------------------- strategies

small = st.floats(-0.9, 0.9, allow_nan=False)
nonfinite = st.sampled_from([math.nan, math.inf, -math.inf])
huge_len = st.integers(conv.MAX_ARRAY_LEN + 1, 3 * conv.MAX_ARRAY_LEN)
long_text = st.integers(conv.MAX_STRING_LEN + 1, 4 * conv.MAX_STRING_LEN).map(lambda n: "f" * n)


def _vec(n):
    return st.lists(small, min_size=n, max_size=n)


@st.composite
def bad_vector(draw, length: int, field: str, *, allowed=None, max_len=conv.MAX_ARRAY_LEN,
               max_abs=True):
    """(values, reason) for a float[] field that must have ``length`` (or one of ``allowed``)
    finite small values."""
    allowed = allowed or (length,)
    kinds = ["wrong_length", "non_finite", "huge"] + (["big_value"] if max_abs else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "wrong_length":
        n = draw(st.integers(0, min(max_len, 40)).filter(lambda k: k not in allowed))
        return draw(_vec(n)), "wrong_length"
    if kind == "huge":
        n = draw(st.integers(max_len + 1, max_len + 3 * conv.MAX_ARRAY_LEN))
        return [0.0] * n, "too_large"
    v = draw(_vec(length))
    i = draw(st.integers(0, length - 1))
    if kind == "non_finite":
        v[i] = draw(nonfinite)
        return v, "non_finite"
    v[i] = draw(st.floats(1.01 * conv.MAX_ABS_VALUE, 1e300)) * draw(st.sampled_from([1, -1]))
    return v, "too_large"


@st.composite
def bad_header(draw):
    """(mutator, reason) breaking a message header."""
    if draw(st.booleans()):
        text = draw(long_text)
        return (lambda m: setattr(m.header, "frame_id", text)), "too_large"
    ns = draw(st.integers(1_000_000_000, 2 ** 32 - 1))
    return (lambda m: setattr(m.header.stamp, "nanosec", ns)), "out_of_range"


def valid_observation(episode=0, step=0, stamp_ns=1):
    return conv.observation_msg([0.1, -0.2, 0.0, 0.3], episode, step, stamp_ns=stamp_ns)


@st.composite
def bad_observation(draw, episode=0, step=0, stamp_ns=1):
    m = valid_observation(episode, step, stamp_ns)
    if draw(st.integers(0, 4)) == 0:
        f, reason = draw(bad_header())
        f(m)
        return m, reason
    v, reason = draw(bad_vector(conv.OBSERVATION_DIM, "observation"))
    m.observation = v
    return m, reason


def valid_action(episode=0, step=0, stamp_ns=1, a=1):
    return conv.action_msg(a, episode, step, stamp_ns=stamp_ns)


@st.composite
def bad_action_values(draw) -> tuple[list, str]:
    kind = draw(st.sampled_from(["wrong_length", "non_finite", "huge", "out_of_range",
                                 "not_integer", "continuous_range"]))
    if kind == "wrong_length":
        n = draw(st.integers(0, 16).filter(lambda k: k not in (1, 2)))
        return [0.0] * n, "wrong_length"
    if kind == "huge":
        return [0.0] * draw(st.integers(17, 3 * conv.MAX_ARRAY_LEN)), "too_large"
    if kind == "non_finite":
        n = draw(st.sampled_from([1, 2]))
        v = [0.0] * n
        v[draw(st.integers(0, n - 1))] = draw(nonfinite)
        return v, "non_finite"
    if kind == "out_of_range":
        a = draw(st.integers(9, 10 ** 6) | st.integers(-10 ** 6, -1))
        return [float(a)], "out_of_range"
    if kind == "not_integer":
        a = draw(st.floats(-8.5, 8.5).filter(lambda x: not float(x).is_integer()))
        return [a], "not_integer"
    v = [draw(small), draw(small)]
    v[draw(st.integers(0, 1))] = draw(st.floats(1.0001, 1e300)) * draw(st.sampled_from([1, -1]))
    return v, "out_of_range"


@st.composite
def bad_action(draw, episode=0, step=0, stamp_ns=1):
    m = valid_action(episode, step, stamp_ns)
    if draw(st.integers(0, 4)) == 0:
        f, reason = draw(bad_header())
        f(m)
        return m, reason
    v, reason = draw(bad_action_values())
    m.action = v
    return m, reason


def valid_transition(episode=0, step=0, stamp_ns=1):
    return conv.transition_msg(episode, step, [0.1, 0.0, 0.0, 0.0], 1,
                               [0.2, 0.0, 0.1, 0.0], stamp_ns=stamp_ns)


@st.composite
def bad_transition(draw, episode=0, step=0, stamp_ns=1):
    m = valid_transition(episode, step, stamp_ns)
    which = draw(st.sampled_from(["state", "next_state", "action", "reward", "header"]))
    if which == "header":
        f, reason = draw(bad_header())
        f(m)
    elif which == "reward":
        m.reward = draw(st.sampled_from([math.inf, -math.inf]))
        reason = "non_finite"
    elif which == "action":
        m.action, reason = draw(bad_action_values())
    else:
        v, reason = draw(bad_vector(conv.STATE_DIM, which))
        setattr(m, which, v)
    return m, reason


def valid_event(event=conv.EVENT_START, episode=0, steps=0, stamp_ns=1):
    return conv.episode_event_msg(event, episode, steps, stamp_ns=stamp_ns)


@st.composite
def bad_event(draw, episode=0, stamp_ns=1):
    m = valid_event(conv.EVENT_END, episode, 5, stamp_ns)
    kind = draw(st.sampled_from(["event", "return", "header"]))
    if kind == "event":
        m.event = draw(st.integers(3, 255))
        return m, "out_of_range"
    if kind == "return":
        m.episode_return = draw(st.sampled_from([math.inf, -math.inf]))
        return m, "non_finite"
    f, reason = draw(bad_header())
    f(m)
    return m, reason


def valid_estimate(episode=0, step=0, stamp_ns=1):
    return conv.reward_estimate_msg(episode, step, -0.5, "ground_truth", stamp_ns=stamp_ns)


@st.composite
def bad_estimate(draw, episode=0, step=0, stamp_ns=1):
    m = valid_estimate(episode, step, stamp_ns)
    kind = draw(st.sampled_from(["reward", "id", "header"]))
    if kind == "reward":
        m.reward = draw(st.sampled_from([math.inf, -math.inf]))
        return m, "non_finite"
    if kind == "id":
        m.reward_model_id = draw(long_text)
        return m, "too_large"
    f, reason = draw(bad_header())
    f(m)
    return m, reason


def valid_joint_state(stamp_ns=1):
    return conv.joint_state_msg(["x", "y"], [0.1, 0.2], [0.0, 0.0], [], stamp_ns=stamp_ns)


@st.composite
def bad_joint_state(draw, stamp_ns=1):
    m = valid_joint_state(stamp_ns)
    kind = draw(st.sampled_from(["length", "non_finite", "names", "name", "header"]))
    if kind == "length":
        m.position = [0.0] * draw(st.integers(1, 40).filter(lambda k: k != 2))
        return m, "wrong_length"
    if kind == "non_finite":
        m.velocity = [0.0, draw(nonfinite)]
        return m, "non_finite"
    if kind == "names":
        n = draw(huge_len)
        m.name = ["j"] * n
        return m, "too_large"
    if kind == "name":
        m.name = ["x", draw(long_text)]
        return m, "too_large"
    f, reason = draw(bad_header())
    f(m)
    return m, reason


def valid_reward_model(side=2, model_id="m1"):
    S = side * side
    return conv.reward_model_msg(np.linspace(-1.0, 1.0, S), reward_model_id=model_id,
                                 num_actions=9, grid_low=[-1, -1], grid_high=[1, 1],
                                 grid_bins=[side, side], horizon=5, task="point_mass_risky",
                                 algorithm="test")


@st.composite
def bad_reward_model(draw, max_elements=1 << 20):
    m = valid_reward_model()
    kind = draw(st.sampled_from(["non_finite", "length", "shape", "grid", "json", "id",
                                 "huge", "header"]))
    if kind == "non_finite":
        r = [0.0] * 4
        r[draw(st.integers(0, 3))] = draw(nonfinite)
        m.reward = r
        return m, "non_finite"
    if kind == "length":
        m.reward = [0.0] * draw(st.integers(0, 40).filter(lambda k: k != 4))
        return m, "wrong_length"
    if kind == "shape":
        m.shape = [4] * draw(st.integers(4, 64))
        return m, "wrong_length"
    if kind == "grid":
        m.grid_bins = [3, 3]
        return m, "inconsistent"
    if kind == "json":
        m.metadata_json = draw(st.sampled_from(["{", "[1, 2]", "nan", "{'a': 1}"]))
        return m, "wrong_type"
    if kind == "id":
        m.reward_model_id = draw(long_text)
        return m, "too_large"
    if kind == "huge":
        n = max_elements + draw(st.integers(1, 1000))
        m.reward = np.zeros(n)
        m.shape = [n]
        m.num_states = n
        m.grid_bins = []
        m.grid_low = []
        m.grid_high = []
        return m, "too_large"
    f, reason = draw(bad_header())
    f(m)
    return m, reason


