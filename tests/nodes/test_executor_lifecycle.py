"""The executor as a managed (lifecycle) node (ros/lifecycle.ManagedNode): configure loads the
model, activate starts answering, deactivate sends the stop action at once, cleanup releases,
a bad model leaves it unconfigured with the reason; and the lifecycle services of a process
started with autostart:=false."""
from __future__ import annotations

import numpy as np
import pytest

from mce_irl_ros.io.reward_model import save_reward_model
from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros import diagnostics as diag
from mce_irl_ros.ros.lifecycle import FAIL, OK
from tests.nodes._ros_helpers import (  # noqa: F401
    node_in_process,
    procs,
    ros_client,
    ros_ctx,
    ros_domain,
    spin_until,
    wait_exit,
)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    m = pl.RewardModel(np.linspace(-1, 1, 16), (-1.0, -1.0), (1.0, 1.0), (4, 4), 9, 1.0, 10,
                       "point_mass_risky", "test", "lifecycle-model")
    return save_reward_model(m, tmp_path_factory.mktemp("lc") / "m.safetensors")


def _obs(step: int):
    return conv.observation_msg([0.1, -0.2, 0.0, 0.3], 5, step, stamp_ns=1 + step)


def test_transitions_in_process(ros_ctx, model_file):
    from mce_irl_ros.nodes.executor import Executor

    ex = node_in_process(Executor, ros_ctx, reward_model_file=str(model_file),
                         samples_per_pair=2, num_episodes=0, autostart=False,
                         publish_markers=False)
    try:
        assert ex.lc_state == "unconfigured" and ex.policy is None and not ex._managed
        assert ex.trigger_configure() == OK and ex.lc_state == "inactive"
        assert ex.policy.model.reward_model_id == "lifecycle-model"
        sent = []
        ex.pub_action.publish = lambda m: sent.append((m.episode_id, m.step, list(m.action)))
        ex._on_observation(_obs(0))           # inactive: held, not answered
        assert sent == [] and ex.actions_published == 0
        assert ex.trigger_activate() == OK and ex.lc_state == "active"
        assert [s[:2] for s in sent] == [(5, 0)]                 # the held one, answered
        ex._on_observation(_obs(1))
        assert [s[:2] for s in sent] == [(5, 0), (5, 1)]
        assert ex.trigger_deactivate() == OK and ex.lc_state == "inactive"
        assert sent[-1] == (5, 1, [0.0])      # the stop action (zero velocity) at once
        ex._on_observation(_obs(2))
        assert len(sent) == 3 and ex.summary()["lifecycle_state"] == "inactive"
        assert ex.trigger_cleanup() == OK and ex.lc_state == "unconfigured"
        assert ex.policy is None and not ex._managed
        assert ex.trigger_shutdown() == OK and ex.lc_state == "finalized"
        assert ex.exit_requested and ex.exit_reason == "lifecycle shutdown"
    finally:
        ex.destroy_node()


def test_a_bad_model_leaves_it_unconfigured_with_the_reason(ros_ctx, tmp_path):
    from mce_irl_ros.nodes.executor import Executor

    ex = node_in_process(Executor, ros_ctx, reward_model_file=str(tmp_path / "none.safetensors"),
                         autostart=False)
    try:
        assert ex.trigger_configure() == FAIL and ex.lc_state == "unconfigured"
        assert "reward_model_file" in ex.lc_error and not ex._managed
        s = ex.diagnostic_status()
        assert s.level == diag.ERROR and s.message.startswith("unconfigured: "), s
        assert s.as_dict()["lifecycle_error"] == ex.lc_error
    finally:
        ex.destroy_node()


def test_lifecycle_services_of_the_process(procs, model_file):
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    p = procs.start("executor", {"reward_model_file": str(model_file), "samples_per_pair": 2,
                                 "autostart": False})
    with ros_client() as (node, ex):
        get = node.create_client(GetState, "executor/get_state")
        change = node.create_client(ChangeState, "executor/change_state")
        assert spin_until(ex, lambda: get.service_is_ready() and change.service_is_ready(), 20,
                          [p]), p.output

        def call(cli, req):
            fut = cli.call_async(req)
            assert spin_until(ex, fut.done, 20, [p]), p.output
            return fut.result()

        assert call(get, GetState.Request()).current_state.id == State.PRIMARY_STATE_UNCONFIGURED
        for t, want in ((Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
                        (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE)):
            assert call(change, ChangeState.Request(transition=Transition(id=t))).success
            assert call(get, GetState.Request()).current_state.id == want
        req = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVE_SHUTDOWN))
        assert call(change, req).success
    assert wait_exit(p, 20) == 0, p.output
    assert "lifecycle shutdown" in p.output, p.output


def test_an_exception_in_configure_is_kept(ros_ctx, model_file):
    from rclpy.lifecycle import TransitionCallbackReturn

    from mce_irl_ros.nodes.executor import Executor

    ex = node_in_process(Executor, ros_ctx, reward_model_file=str(model_file), autostart=False)
    try:
        ex.configure = lambda: 1 / 0          # a bug, not a refusal: rclpy would swallow it
        assert ex.trigger_configure() == TransitionCallbackReturn.ERROR
        assert ex.lc_state == "unconfigured" and ex.lc_error.startswith("ZeroDivisionError")
        assert isinstance(ex._unexpected, ZeroDivisionError)
    finally:
        ex.destroy_node()
