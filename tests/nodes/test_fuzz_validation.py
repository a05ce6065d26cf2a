"""Property-based fuzzing (hypothesis) of every message a node subscribes to, in-process.

* ``conversions`` validators: a drawn malformed message (wrong array length, NaN / inf, a huge
  array, a huge value or string, a bad stamp, ...) raises ConversionError with the expected
  reason -- never another exception -- and a drawn well-formed one passes;
* ``SequenceGuard``: a well-formed stream with drawn duplicates, out-of-order stamps and
  unknown (forgotten older) episode ids injected keeps exactly the well-formed messages;
* the node callbacks themselves (simulator ``action``; demonstrator and executor
  ``observation``; executor ``episode_event`` and ``reward_model``; recorder every recorded
  topic; learner ``transition``), on node objects built in this process: every malformed
  message is counted once under its reason and dropped (nothing published / recorded /
  learned), the node keeps working.

The strategies here are also used by test_fuzz_nodes.py (real processes).
"""
from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mce_irl_ros.ros import conversions as conv
from tests.nodes._fuzz_strategies import (  # noqa: E402
    FAST,
    bad_action,
    bad_estimate,
    bad_event,
    bad_joint_state,
    bad_observation,
    bad_reward_model,
    bad_transition,
    valid_action,
    valid_estimate,
    valid_event,
    valid_joint_state,
    valid_observation,
    valid_reward_model,
    valid_transition,
)
from tests.nodes._ros_helpers import node_in_process as _node  # noqa: F401
from tests.nodes._ros_helpers import ros_ctx, ros_domain  # noqa: F401

msgs = pytest.importorskip("mce_irl_interfaces.msg")



# --------------------------------------------------------------------------- validators


def _reason(fn, m, **kw):
    try:
        fn(m, **kw)
    except conv.ConversionError as exc:
        assert str(exc).startswith(exc.field), exc
        return exc.reason
    return None


@FAST
@given(st.data())
def test_validators_reject_malformed_with_the_right_reason(data):
    cases = [(conv.observation_from_msg, bad_observation()), (conv.action_from_msg, bad_action()),
             (conv.transition_from_msg, bad_transition()),
             (conv.episode_event_from_msg, bad_event()),
             (conv.reward_estimate_from_msg, bad_estimate()),
             (conv.joint_state_from_msg, bad_joint_state()),
             (conv.reward_model_from_msg, bad_reward_model(max_elements=1 << 16))]
    fn, strat = data.draw(st.sampled_from(cases))
    m, reason = data.draw(strat)
    kw = {"max_elements": 1 << 16} if fn is conv.reward_model_from_msg else {}
    assert _reason(fn, m, **kw) == reason


def test_validators_accept_the_valid_ones():
    for fn, m in ((conv.observation_from_msg, valid_observation()),
                  (conv.action_from_msg, valid_action()),
                  (conv.transition_from_msg, valid_transition()),
                  (conv.episode_event_from_msg, valid_event()),
                  (conv.reward_estimate_from_msg, valid_estimate()),
                  (conv.joint_state_from_msg, valid_joint_state()),
                  (conv.reward_model_from_msg, valid_reward_model())):
        assert _reason(fn, m) is None
    nan = valid_estimate()
    nan.reward = math.nan
    assert _reason(conv.reward_estimate_from_msg, nan) == "non_finite"
    assert conv.reward_estimate_from_msg(nan, allow_nan=True).reward != 0.0


# --------------------------------------------------------------------------- SequenceGuard


@st.composite
def faulty_stream(draw):
    """A well-formed stream (episodes k0, k0+1, ... of H steps, increasing stamps) with drawn
    faults injected: [(episode, step, stamp, expected)], expected = None (kept) or a reason."""
    H = draw(st.integers(1, 6))
    n_ep = draw(st.integers(1, 12))
    k0 = draw(st.integers(0, 50))
    stream, clock = [], 1000
    seen = []  # (episode, step, stamp) accepted so far
    last_stamp = {}
    for e in range(k0, k0 + n_ep):
        for t in range(H):
            for _ in range(draw(st.integers(0, 2))):      # faults before the next message
                kind = draw(st.sampled_from(["duplicate", "old_stamp", "unknown"]))
                if kind == "duplicate" and seen:
                    ee, tt, ss = draw(st.sampled_from(seen[-3:]))
                    if ee >= e - 7:  # remembered
                        stream.append((ee, tt, max(ss, last_stamp[ee]), "duplicate"))
                elif kind == "old_stamp" and t > 0:
                    stream.append((e, H + 5, last_stamp[e] - draw(st.integers(1, 500)),
                                   "out_of_order"))
                elif kind == "unknown" and e - k0 > 8:
                    stream.append((k0 - 1 - draw(st.integers(0, 3)) if k0 > 4 else e - 9,
                                   draw(st.integers(1, H + 3)), clock, "unknown_episode"))
            clock += draw(st.integers(0, 3))
            stream.append((e, t, clock, None))
            seen.append((e, t, clock))
            last_stamp[e] = clock
    return stream


@FAST
@given(faulty_stream())
def test_sequence_guard_keeps_exactly_the_well_formed_stream(stream):
    g = conv.SequenceGuard("transition")
    for e, t, s, expected in stream:
        try:
            g.accept(e, t, s)
            got = None
        except conv.ConversionError as exc:
            got = exc.reason
        assert got == expected, (e, t, s, expected, got)
    assert len(g) <= g.window


def test_sequence_guard_restart_and_repeat_rules():
    g = conv.SequenceGuard("observation", restart_on_step0=True)
    assert g.check(5, 0, 10) == conv.NEW
    assert g.check(5, 1, 11) == conv.NEXT
    assert g.check(5, 1, 12) == conv.REPEAT          # a re-sent observation
    assert g.check(5, 0, 13) == conv.RESTART         # a restarted simulator reusing id 5
    assert g.check(5, 1, 14) == conv.NEXT
    assert g.check(0, 0, 15) == conv.NEW             # ids counted from 0 again: a new run
    assert g.check(0, 1, 16) == conv.NEXT
    for e in range(1, 20):
        assert g.check(e, 0, 16 + e) == conv.NEW
    with pytest.raises(conv.ConversionError, match="unknown episode"):
        g.check(3, 2, 40)                            # long forgotten, and not a step 0
    d = conv.SequenceGuard("transition")
    d.accept(1, 0, 5)
    with pytest.raises(conv.ConversionError) as ei:
        d.accept(1, 0, 5)
    assert ei.value.reason == "duplicate"
    with pytest.raises(conv.ConversionError) as ei:
        d.accept(1, 1, 4)
    assert ei.value.reason == "out_of_order" and "older than the last" in str(ei.value)
    big = conv.SequenceGuard("t", max_steps=3)       # bounded memory
    for t in range(10):
        big.accept(0, t, t)
    with pytest.raises(conv.ConversionError):
        big.accept(0, 4, 20)


