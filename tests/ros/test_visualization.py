"""mce_irl_ros.ros.visualization: the reward / visitation OccupancyGrids agree with the reward
model (geometry of the task's grid, argmax cell, value ordering), the MarkerArrays with the
trajectory and the policy; through CDR, no spinning."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.serialization import deserialize_message, serialize_message

from mce_irl_ros.io.reward_model_types import RewardModel
from mce_irl_ros.ros import visualization as viz
from mce_irl_ros.tasks import registry
from mce_irl_ros.tasks.grid import GridDiscretiser
from tests.nodes._ros_helpers import node_in_process, ros_ctx, ros_domain  # noqa: F401


def _model(reward, bins=(4, 3), low=(-1.0, -0.5), high=(1.0, 1.0), actions=9):
    return RewardModel(reward=reward, grid_low=low, grid_high=high, grid_bins=bins,
                       num_actions=actions, discount=0.99, horizon=10, task="point_mass_risky",
                       algorithm="MCE IRL")


def _cdr(m):
    return deserialize_message(serialize_message(m), type(m))


def test_reward_grid_matches_the_model_argmax_and_order():
    rng = np.random.default_rng(3)
    r = rng.normal(size=12)
    model = _model(r)
    g = _cdr(viz.reward_grid_msg(model, stamp_ns=1_500_000_007))
    data = np.asarray(g.data, dtype=np.int64)
    assert g.header.frame_id == viz.FRAME_ID == "map"
    assert (g.header.stamp.sec, g.header.stamp.nanosec) == (1, 500_000_007)
    assert (g.info.width, g.info.height) == (4, 3) and data.shape == (12,)
    # argmax / argmin cells agree, and the order of the values is the reward's (ties aside)
    assert int(np.argmax(data)) == int(np.argmax(r)) and data.max() == 100
    assert int(np.argmin(data)) == int(np.argmin(r)) and data.min() == 0
    i, j = np.triu_indices(12, 1)
    strict = np.abs(r[i] - r[j]) > 0.02 * np.ptp(r)   # beyond the rounding to 0..100
    assert np.all(np.sign(data[i] - data[j])[strict] == np.sign(r[i] - r[j])[strict])
    np.testing.assert_allclose(data, 100 * (r - r.min()) / np.ptp(r), atol=0.5)
    # cell (ix, iy) of a position is data[iy * width + ix], the model's own state index
    disc = GridDiscretiser(model.grid_low, model.grid_high, model.grid_bins)
    p = np.array([0.7, 0.9])
    ix = int((p[0] - g.info.origin.position.x) // (2.0 / 4))
    iy = int((p[1] - g.info.origin.position.y) // (1.5 / 3))
    assert iy * g.info.width + ix == int(disc.index(p))
    assert (g.info.origin.position.x, g.info.origin.position.y) == (-1.0, -0.5)
    assert g.info.origin.orientation.w == 1.0


def test_geometry_of_the_registry_task_grid_and_non_square_cells():
    grid = registry.default().grid
    geo = viz.grid_geometry(grid.low, grid.high, grid.bins)
    assert geo.square and (geo.width, geo.height) == tuple(grid.bins)
    assert geo.resolution == pytest.approx((grid.high[0] - grid.low[0]) / grid.bins[0])
    assert geo.origin == tuple(grid.low)
    # non-square cells: resolution is the x cell size (documented)
    geo = viz.grid_geometry((0.0, 0.0), (2.0, 1.0), (4, 4))
    assert not geo.square and geo.resolution == 0.5 and geo.cell_size == (0.5, 0.25)
    np.testing.assert_allclose(geo.centres()[5], [0.75, 0.375])   # s = 5: ix 1, iy 1
    with pytest.raises(ValueError, match="2-D"):
        viz.grid_geometry((0.0,), (1.0,), (3,))


def test_constant_state_action_and_non_finite_rewards():
    assert set(viz.reward_grid_msg(_model(np.full(12, 2.5))).data) == {50}
    rsa = np.zeros((12, 9))
    rsa[7, 4] = 3.0      # r(s) = max_a r(s, a)
    g = viz.reward_grid_msg(_model(rsa))
    assert int(np.argmax(g.data)) == 7 and g.data[7] == 100 and g.data[0] == 0
    assert viz.reward_cells([1.0, np.nan, 3.0]).tolist() == [0, -1, 100]


def test_visitation_grid():
    model = _model(np.zeros(12))
    states = np.array([[0, 1, 1, 5], [0, 1, 5, 5]])
    visits = viz.state_visits(states, 12)
    assert visits[[0, 1, 5]].tolist() == [2, 3, 3] and visits.sum() == 8
    g = _cdr(viz.visitation_grid_msg(model, visits))
    assert g.data[1] == g.data[5] == 100 and g.data[0] == 67 and g.data[2] == 0
    assert set(viz.visitation_grid_msg(model, np.zeros(12)).data) == {0}
    with pytest.raises(ValueError, match="non-negative"):
        viz.visitation_cells([-1.0, 1.0])
    with pytest.raises(ValueError, match="12 cells"):
        viz.visitation_grid_msg(model, np.ones(11))
    with pytest.raises(ValueError, match=r"\[0, 12\)"):
        viz.state_visits([12], 12)


def test_trajectory_markers():
    from visualization_msgs.msg import Marker

    pts = np.array([[0.0, 0.0, 1.0, 0.0], [0.1, 0.2, 0.0, 0.0], [0.3, 0.1, 0.0, 0.0]])
    ma = _cdr(viz.trajectory_markers(pts, stamp_ns=5))
    line, end = ma.markers
    assert line.type == Marker.LINE_STRIP and line.header.frame_id == "map"
    assert [(p.x, p.y) for p in line.points] == [(0.0, 0.0), (0.1, 0.2), (0.3, 0.1)]
    assert end.type == Marker.SPHERE and (end.pose.position.x, end.pose.position.y) == (0.3, 0.1)
    assert viz.trajectory_markers(np.zeros((0, 2))).markers[1].action == Marker.DELETE


def test_policy_action_markers_point_along_the_argmax_action():
    from visualization_msgs.msg import Marker

    dirs = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1],
                     [1, -1]], dtype=float)
    geo = viz.grid_geometry((0.0, 0.0), (2.0, 1.0), (2, 1))
    pi = np.full((2, 9), 0.01)
    pi[0, 3] = 0.9   # cell 0: N
    pi[1, 0] = 0.9   # cell 1: stay
    ma = _cdr(viz.policy_action_markers(pi, geo, dirs))
    clear, a0, a1 = ma.markers
    assert clear.action == Marker.DELETEALL
    assert a0.type == Marker.ARROW and a0.id == 0 and a0.ns == "policy"
    (x0, y0), (x1, y1) = [(p.x, p.y) for p in a0.points]
    assert (x0, y0) == (0.5, 0.5) and x1 == pytest.approx(0.5) and y1 > y0
    assert a1.type == Marker.SPHERE and (a1.pose.position.x, a1.pose.position.y) == (1.5, 0.5)
    with pytest.raises(ValueError, match="does not match"):
        viz.policy_action_markers(pi[:, :4], geo, dirs)


def test_executor_markers_follow_the_episode():
    em = viz.ExecutorMarkers(np.eye(2))
    em.add(1, [0.1, 0.2, 0.0, 0.0])
    em.add(1, [0.3, 0.4, 0.0, 0.0])
    assert [(p.x, p.y) for p in em.trajectory().markers[0].points] == [(0.1, 0.2), (0.3, 0.4)]
    em.add(2, [0.5, 0.6])      # another episode starts a new trajectory
    assert em.points == [(0.5, 0.6)] and em.episode == 2


def test_the_executor_publishes_its_markers(tmp_path, ros_ctx):  # noqa: F811
    """In process: the executor (model file, 4 x 4 grid) publishes the policy's action per cell
    once it has planned and the trajectory of the observations it answered (latched)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import Marker, MarkerArray

    from mce_irl_ros.io.reward_model import save_reward_model
    from mce_irl_ros.nodes.executor import Executor
    from mce_irl_ros.ros import conversions as conv
    from mce_irl_ros.ros.qos import QOS_LATCHED

    model = _model(np.arange(16.0), bins=(4, 4), low=(-1.0, -1.0), high=(1.0, 1.0))
    path = save_reward_model(model, tmp_path / "m.safetensors")
    node = node_in_process(Executor, ros_ctx, reward_model_file=str(path), samples_per_pair=2,
                           trajectory_every_steps=2, executor="single", num_episodes=0)
    client = rclpy.create_node("viz_client", context=ros_ctx)
    got: dict[str, list] = {"policy": [], "trajectory": []}
    for topic, key in ((viz.POLICY_ACTIONS_TOPIC, "policy"), (viz.TRAJECTORY_TOPIC, "trajectory")):
        client.create_subscription(MarkerArray, topic, got[key].append, QOS_LATCHED)
    ex = SingleThreadedExecutor(context=ros_ctx)
    ex.add_node(node)
    ex.add_node(client)
    try:
        for step, xy in enumerate([(0.1, 0.2), (0.3, 0.4)]):
            node._on_observation(conv.observation_msg([*xy, 0.0, 0.0], 7, step))
        deadline = time.monotonic() + 10.0
        while not (got["policy"] and got["trajectory"]) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        pol, traj = got["policy"][-1].markers, got["trajectory"][-1].markers
    finally:
        ex.shutdown()
        client.destroy_node()
        node.destroy_node()
    assert pol[0].action == Marker.DELETEALL and len(pol) == 1 + 16
    pi0, dirs = np.asarray(node.policy.policy)[0], node.task.discrete_velocities
    for s in range(16):   # each arrow points along its cell's most likely action
        m, d = pol[1 + s], dirs[int(np.argmax(pi0[s]))]
        if np.linalg.norm(d) == 0:
            assert m.type == Marker.SPHERE
        else:
            v = np.array([m.points[1].x - m.points[0].x, m.points[1].y - m.points[0].y])
            np.testing.assert_allclose(v / np.linalg.norm(v), d / np.linalg.norm(d), atol=1e-9)
    np.testing.assert_allclose([(p.x, p.y) for p in traj[0].points], [(0.1, 0.2), (0.3, 0.4)])


ROOT = Path(__file__).resolve().parents[2]


def _panels(node):
    """Every panel of a Foxglove layout's content tree."""
    if node.get("type") == "panel":
        yield node
    for item in node.get("items", []):
        yield from _panels(item["content"])


def test_shipped_rviz_config_shows_the_topics():
    doc = yaml.safe_load((ROOT / "config/rviz/mce_irl_ros.rviz").read_text())
    vm = doc["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == viz.FRAME_ID
    shown = {d["Topic"]["Value"]: d for d in vm["Displays"] if "Topic" in d}
    for topic, msgtype in viz.VIZ_TOPIC_TYPES.items():
        d = shown["/" + topic]
        want = "rviz_default_plugins/" + ("Map" if msgtype.endswith("OccupancyGrid")
                                          else "MarkerArray")
        assert d["Class"] == want, topic
        assert d["Topic"]["Durability Policy"] == "Transient Local" and d["Topic"]["Depth"] == 1
    assert shown["/" + viz.REWARD_GRID_TOPIC]["Enabled"] is True


def test_shipped_foxglove_layout_shows_the_grid_markers_and_reward_plot():
    text = (ROOT / "config/foxglove/mce_irl_ros_layout.json").read_text()
    panels = list(_panels(json.loads(text)["content"]))
    three_d = [p for p in panels if p["panelType"] == "ThreeDee"]
    plots = [p for p in panels if p["panelType"] == "Plot"]
    main = three_d[0]["config"]
    assert main["fixedFrame"] == viz.FRAME_ID
    assert {"/" + viz.REWARD_GRID_TOPIC, "/" + viz.TRAJECTORY_TOPIC,
            "/" + viz.POLICY_ACTIONS_TOPIC} <= set(main["topics"])
    assert main["topics"]["/" + viz.REWARD_GRID_TOPIC]["visible"] is True
    assert [s["value"] for p in plots for s in p["config"]["paths"]] == ["/learned_reward.reward"]
    # the file is what the builder writes (python -m mce_irl_ros.ros.foxglove)
    pytest.importorskip("foxglove")
    from mce_irl_ros.ros import foxglove as fx

    assert text == fx.layout_text()


def test_learner_grids_from_a_learn_result():
    """LearnerGrids (the learner's publishers) without DDS: a stand-in node records them."""
    from types import SimpleNamespace

    class Pub:
        def __init__(self):
            self.sent = []

        def publish(self, m):
            self.sent.append(m)

    class FakeNode:
        def create_publisher(self, cls, topic, qos):
            assert qos == "latched"
            return Pub()

    g = viz.LearnerGrids(FakeNode(), "latched")
    model = _model(np.arange(12.0))
    assert g.publish(model) == [viz.REWARD_GRID_TOPIC]        # a resumed model: reward only
    occ = SimpleNamespace(discounted=np.r_[np.zeros(11), 4.0])
    result = SimpleNamespace(irl=SimpleNamespace(occupancy=occ), expert_visitation=np.ones(12))
    sent = g.publish(model, result, stamp_ns=3)
    assert sorted(sent) == sorted(viz.LearnerGrids.TOPICS)
    pol = g.pubs[viz.POLICY_VISITATION_TOPIC].sent[-1]
    assert int(np.argmax(pol.data)) == 11 and pol.data[11] == 100
    assert set(g.pubs[viz.EXPERT_VISITATION_TOPIC].sent[-1].data) == {100}
    assert int(np.argmax(g.pubs[viz.REWARD_GRID_TOPIC].sent[-1].data)) == 11
