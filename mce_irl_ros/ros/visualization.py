"""The learned reward where ROS users look: message builders for RViz / Foxglove (no spinning).

For a task with a position grid (:mod:`mce_irl_ros.tasks.registry`), the tabular reward model's
grid becomes a ``nav_msgs/OccupancyGrid`` and the executed trajectory and the policy's action
per cell a ``visualization_msgs/MarkerArray``. All in the frame :data:`FRAME_ID` (``map``),
whose coordinates are the task's positions (metres: ``observation[:2]``).

Grid geometry (:func:`grid_geometry`). The model's grid is ``grid_bins = (nx, ny)`` cells over
``[grid_low, grid_high]`` with flat state index ``s = iy * nx + ix`` (x fastest,
:class:`~mce_irl_ros.tasks.grid.GridDiscretiser`). That is exactly OccupancyGrid's row-major
``data`` order, so ``data[s]`` is state ``s``: ``info.width = nx``, ``info.height = ny``,
``info.origin`` the corner ``(grid_low[0], grid_low[1], 0)`` of cell (0, 0) (identity
orientation) and ``info.resolution`` the cell size. An OccupancyGrid has square cells; where the
task's cells are not square (``dx != dy``) ``resolution`` is the x cell size ``dx``, so x is to
scale and the drawn grid's y extent is ``ny * dx`` instead of ``ny * dy``
(:attr:`GridGeometry.square` says which). The point mass's grid (12 x 12 over [-1, 1]^2) is
square: resolution 1/6 m.

Cell values (OccupancyGrid ``data``, int8):

* reward (:func:`reward_grid_msg`): linear in the state reward ``r(s)``: 0 = the lowest reward
  on the grid, 100 = the highest, ``round(100 (r - min) / (max - min))``; a constant reward is 50
  everywhere. For an ``r(s, a)`` model ``r(s) = max_a r(s, a)`` (the best reward available at s).
  RViz's Map display ("costmap" / "map" colour scheme) and Foxglove's 3D panel draw it as is.
* visitation (:func:`visitation_grid_msg`): linear in the (non-negative) visitation ``d(s)``
  with 0 = never visited, 100 = the most visited cell, ``round(100 d / max d)``; nothing visited
  is 0 everywhere. Used for the expert's state visitation (counts of the demonstrations' cells,
  :func:`state_visits`) and the learned policy's (its occupancy measure).
* -1 (unknown) for a non-finite value.

Topics (all TRANSIENT_LOCAL, depth 1: latched, so a late RViz / Foxglove / bag sees the last
one): :data:`REWARD_GRID_TOPIC`, :data:`EXPERT_VISITATION_TOPIC`,
:data:`POLICY_VISITATION_TOPIC` (the learner), :data:`TRAJECTORY_TOPIC` and
:data:`POLICY_ACTIONS_TOPIC` (the executor). docs/ros_interfaces.md, "Visualization".
"""
from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from nav_msgs.msg import OccupancyGrid
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from mce_irl_ros.ros.qos import VIZ_TOPIC_TYPES  # the one table of the topics' types

__all__ = [
    "FRAME_ID", "REWARD_GRID_TOPIC", "EXPERT_VISITATION_TOPIC", "POLICY_VISITATION_TOPIC",
    "TRAJECTORY_TOPIC", "POLICY_ACTIONS_TOPIC", "VIZ_TOPIC_TYPES", "GridGeometry",
    "grid_geometry", "model_geometry", "reward_cells", "visitation_cells", "state_reward",
    "state_visits", "occupancy_grid", "reward_grid_msg", "visitation_grid_msg",
    "trajectory_markers", "policy_action_markers", "ExecutorMarkers", "LearnerGrids",
]

FRAME_ID = "map"
REWARD_GRID_TOPIC = "visualization/reward_grid"
EXPERT_VISITATION_TOPIC = "visualization/expert_visitation"
POLICY_VISITATION_TOPIC = "visualization/policy_visitation"
TRAJECTORY_TOPIC = "visualization/trajectory"
POLICY_ACTIONS_TOPIC = "visualization/policy_actions"


@dataclass(frozen=True)
class GridGeometry:
    """OccupancyGrid geometry of a 2-D task grid (see the module docstring)."""

    width: int                       # nx
    height: int                      # ny
    resolution: float                # m / cell (the x cell size)
    origin: tuple[float, float]      # corner of cell (0, 0)
    cell_size: tuple[float, float]   # (dx, dy)

    @property
    def square(self) -> bool:
        return bool(np.isclose(self.cell_size[0], self.cell_size[1], rtol=1e-9, atol=0.0))

    @property
    def n_cells(self) -> int:
        return self.width * self.height

    def centres(self) -> np.ndarray:
        """``(S, 2)`` cell centres in flat state order (x fastest)."""
        ix, iy = np.meshgrid(np.arange(self.width), np.arange(self.height))
        c = np.stack([ix.ravel() + 0.5, iy.ravel() + 0.5], axis=1) * np.asarray(self.cell_size)
        return c + np.asarray(self.origin)


def grid_geometry(low, high, bins) -> GridGeometry:
    low = np.asarray(low, dtype=np.float64).reshape(-1)
    high = np.asarray(high, dtype=np.float64).reshape(-1)
    b = tuple(int(x) for x in np.asarray(bins).reshape(-1))
    if not (len(b) == low.size == high.size == 2):
        raise ValueError(f"an OccupancyGrid needs a 2-D grid, got bins {list(b)}")
    if min(b) < 1 or not np.all(high > low):
        raise ValueError(f"need bins >= 1 and high > low, got {list(b)}, {low}, {high}")
    cell = (high - low) / np.asarray(b)
    return GridGeometry(b[0], b[1], float(cell[0]), (float(low[0]), float(low[1])),
                        (float(cell[0]), float(cell[1])))


def model_geometry(model) -> GridGeometry:
    """The geometry of a :class:`~mce_irl_ros.io.reward_model_types.RewardModel`'s grid."""
    return grid_geometry(model.grid_low, model.grid_high, model.grid_bins)


def state_reward(model) -> np.ndarray:
    """``(S,)``: ``r(s)``, or ``max_a r(s, a)`` for a state-action model."""
    r = np.asarray(model.reward, dtype=np.float64)
    return r if r.ndim == 1 else r.max(axis=1)


def reward_cells(values) -> np.ndarray:
    """int8 cells: 0 = min, 100 = max (linear), constant = 50, non-finite = -1."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    ok = np.isfinite(v)
    out = np.full(v.shape, -1, dtype=np.int8)
    if ok.any():
        lo, hi = v[ok].min(), v[ok].max()
        out[ok] = 50 if hi <= lo else np.rint(100.0 * (v[ok] - lo) / (hi - lo))
    return out


def visitation_cells(values) -> np.ndarray:
    """int8 cells: 0 = never visited, 100 = the most visited (linear), non-finite = -1."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    ok = np.isfinite(v)
    if np.any(v[ok] < 0):
        raise ValueError("a visitation must be non-negative")
    out = np.full(v.shape, -1, dtype=np.int8)
    hi = v[ok].max(initial=0.0)
    out[ok] = 0 if hi <= 0 else np.rint(100.0 * v[ok] / hi)
    return out


def state_visits(states, n_states: int) -> np.ndarray:
    """``(S,)`` visit counts of flat cell indices (e.g. ``Trajectories.states``)."""
    s = np.asarray(states, dtype=np.int64).reshape(-1)
    if s.size and (s.min() < 0 or s.max() >= n_states):
        raise ValueError(f"cell indices must be in [0, {n_states})")
    return np.bincount(s, minlength=int(n_states)).astype(np.float64)


def _stamp(stamp_ns: int):
    return Time(sec=int(stamp_ns) // 1_000_000_000, nanosec=int(stamp_ns) % 1_000_000_000)


def occupancy_grid(cells, geometry: GridGeometry, *, stamp_ns: int = 0, frame_id: str = FRAME_ID):
    """A ``nav_msgs/OccupancyGrid`` of int8 ``cells`` (flat state order) on ``geometry``."""
    c = np.asarray(cells, dtype=np.int8).reshape(-1)
    if c.size != geometry.n_cells:
        raise ValueError(f"{c.size} cells for a {geometry.width} x {geometry.height} grid")
    msg = OccupancyGrid()
    msg.header.stamp = _stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.info.map_load_time = msg.header.stamp
    msg.info.resolution = geometry.resolution
    msg.info.width, msg.info.height = geometry.width, geometry.height
    msg.info.origin.position.x, msg.info.origin.position.y = geometry.origin
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", c.tobytes())
    return msg


def reward_grid_msg(model, *, stamp_ns: int = 0, frame_id: str = FRAME_ID):
    """The model's reward as an OccupancyGrid (0 = lowest reward, 100 = highest)."""
    return occupancy_grid(reward_cells(state_reward(model)), model_geometry(model),
                          stamp_ns=stamp_ns, frame_id=frame_id)


def visitation_grid_msg(model, visitation, *, stamp_ns: int = 0, frame_id: str = FRAME_ID):
    """A ``(S,)`` state visitation on the model's grid (0 = never, 100 = most visited)."""
    geo = model_geometry(model)
    v = np.asarray(visitation, dtype=np.float64).reshape(-1)
    if v.size != geo.n_cells:
        raise ValueError(f"visitation has {v.size} values, the grid {geo.n_cells} cells")
    return occupancy_grid(visitation_cells(v), geo, stamp_ns=stamp_ns, frame_id=frame_id)


def _marker(kind: int, ns: str, mid: int, header, rgba, scale) -> Marker:
    m = Marker(type=kind, ns=ns, id=int(mid), action=Marker.ADD)
    m.header = header
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(x) for x in scale)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(x) for x in rgba)
    m.frame_locked = False
    return m


def _header(stamp_ns: int, frame_id: str):
    return Header(stamp=_stamp(stamp_ns), frame_id=frame_id)


def _point(x: float, y: float, z: float):
    return Point(x=float(x), y=float(y), z=float(z))


def trajectory_markers(points, *, stamp_ns: int = 0, frame_id: str = FRAME_ID,
                       width: float = 0.02, z: float = 0.02):
    """The executed trajectory (positions ``(N, >= 2)``) as a MarkerArray: a green LINE_STRIP
    (ns ``trajectory``, id 0) and a SPHERE at its last position (ns ``trajectory``, id 1)."""
    p = np.asarray(points, dtype=np.float64)
    p = np.zeros((0, 2)) if p.size == 0 else p.reshape(p.shape[0], -1)[:, :2]
    h = _header(stamp_ns, frame_id)
    line = _marker(Marker.LINE_STRIP, "trajectory", 0, h, (0.1, 0.8, 0.2, 1.0), (width, 0, 0))
    line.points = [_point(x, y, z) for x, y in p]
    end = _marker(Marker.SPHERE, "trajectory", 1, h, (0.1, 0.8, 0.2, 1.0), (4 * width,) * 3)
    if len(p):
        end.pose.position = _point(p[-1, 0], p[-1, 1], z)
    else:
        end.action = Marker.DELETE
    return MarkerArray(markers=[line, end])


def policy_action_markers(policy, geometry: GridGeometry, directions, *, stamp_ns: int = 0,
                          frame_id: str = FRAME_ID, z: float = 0.01):
    """The policy's most likely action per cell as a MarkerArray: a DELETEALL, then per cell
    ``s`` (id ``s``, ns ``policy``) a blue ARROW from the cell centre along the action's
    direction (``directions`` ``(A, 2)``, e.g. the task's ``discrete_velocities``; length 0.4 of
    the smaller cell side) or, for a zero direction ("stay"), a SPHERE. ``policy`` is ``(S, A)``
    action probabilities (a time-indexed policy: pass one slice)."""
    pi = np.asarray(policy, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    if pi.shape != (geometry.n_cells, d.shape[0]):
        raise ValueError(f"policy {pi.shape} does not match {geometry.n_cells} cells x "
                         f"{d.shape[0]} actions")
    h = _header(stamp_ns, frame_id)
    out = [Marker(action=Marker.DELETEALL, ns="policy", header=h)]
    size = min(geometry.cell_size)
    norm = np.linalg.norm(d, axis=1)
    unit = np.divide(d, norm[:, None], out=np.zeros_like(d), where=norm[:, None] > 0)
    blue = (0.2, 0.4, 1.0, 0.9)
    for s, (c, a) in enumerate(zip(geometry.centres(), np.argmax(pi, axis=1), strict=True)):
        if norm[a] > 0:
            m = _marker(Marker.ARROW, "policy", s, h, blue, (0.06 * size, 0.15 * size, 0.15 * size))
            tip = c + 0.4 * size * unit[a]
            m.points = [_point(c[0], c[1], z), _point(tip[0], tip[1], z)]
        else:
            m = _marker(Marker.SPHERE, "policy", s, h, blue, (0.15 * size,) * 3)
            m.pose.position = _point(c[0], c[1], z)
        out.append(m)
    return MarkerArray(markers=out)


class ExecutorMarkers:
    """The executor's MarkerArrays: the executed trajectory of the episode it acts in (positions
    ``observation[:2]``, restarted when another episode begins) and the current policy's most
    likely action per cell (the step-0 slice of a time-indexed policy)."""

    def __init__(self, directions, frame_id: str = FRAME_ID):
        self.directions = np.asarray(directions, dtype=np.float64)
        self.frame_id = frame_id
        self.episode: int | None = None
        self.points: list[tuple[float, float]] = []

    def add(self, episode_id: int, observation) -> None:
        if episode_id != self.episode:
            self.episode, self.points = episode_id, []
        o = np.asarray(observation, dtype=np.float64).reshape(-1)
        self.points.append((float(o[0]), float(o[1])))

    def trajectory(self, stamp_ns: int = 0) -> MarkerArray:
        return trajectory_markers(np.asarray(self.points).reshape(-1, 2), stamp_ns=stamp_ns,
                                  frame_id=self.frame_id)

    def policy(self, model, policy, stamp_ns: int = 0) -> MarkerArray:
        pi = np.asarray(policy, dtype=np.float64)
        return policy_action_markers(pi[0] if pi.ndim == 3 else pi, model_geometry(model),
                                     self.directions, stamp_ns=stamp_ns, frame_id=self.frame_id)


class LearnerGrids:
    """The learner's three latched OccupancyGrid publishers (created on ``node`` with ``qos``,
    TRANSIENT_LOCAL depth 1) and what it publishes on them for a model: the reward grid always;
    the learned policy's visitation where ``result.irl.occupancy`` exists (its ``discounted``
    state occupancy) and the expert's where ``result.expert_visitation`` (``(S,)``) does."""

    TOPICS = (REWARD_GRID_TOPIC, EXPERT_VISITATION_TOPIC, POLICY_VISITATION_TOPIC)

    def __init__(self, node, qos, frame_id: str = FRAME_ID):
        self.pubs = {t: node.create_publisher(OccupancyGrid, t, qos) for t in self.TOPICS}
        self.frame_id = frame_id

    def messages(self, model, result=None, *, stamp_ns: int = 0) -> dict[str, OccupancyGrid]:
        if len(model.grid_bins) != 2:
            return {}
        kw = {"stamp_ns": stamp_ns, "frame_id": self.frame_id}
        out = {REWARD_GRID_TOPIC: reward_grid_msg(model, **kw)}
        occ = getattr(getattr(result, "irl", None), "occupancy", None)
        if occ is not None and np.size(occ.discounted) == model.n_states:
            out[POLICY_VISITATION_TOPIC] = visitation_grid_msg(model, occ.discounted, **kw)
        visits = getattr(result, "expert_visitation", None)
        if visits is not None and np.size(visits) == model.n_states:
            out[EXPERT_VISITATION_TOPIC] = visitation_grid_msg(model, visits, **kw)
        return out

    def publish(self, model, result=None, *, stamp_ns: int = 0) -> list[str]:
        """Publish the grids of ``model`` (and ``result``, a LearnResult); the topics sent."""
        out = self.messages(model, result, stamp_ns=stamp_ns)
        for topic, msg in out.items():
            self.pubs[topic].publish(msg)
        return list(out)
