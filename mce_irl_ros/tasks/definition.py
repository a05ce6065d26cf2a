"""What the rest of the system needs to know about a task: :class:`TaskDefinition`.

A task module (``tasks/point_mass.py``) builds one ``TaskDefinition`` -- its name(s), the
dimensions of its observations and actions, its discrete action set, its joints, the default
position grid, and how to build the simulator task and the grid discretiser -- and
:mod:`mce_irl_ros.tasks.registry` makes it findable by name. Nodes, message conversions and
the learning code read dimensions from the definition, never from a task module.

Plain data (numpy-free); no MuJoCo / gymnasium import happens here or when a definition is
read: only :meth:`TaskDefinition.make` / :meth:`TaskDefinition.make_discretiser` build things.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

__all__ = ["GridDefaults", "TaskDefinition", "TaskError", "ModelFileError", "JointStateData"]


class TaskError(ValueError):
    """A task that cannot be found or built (the message names the task and why).

    ``param`` names the node parameter the problem is in (``"task"``, ``"model_path"``) where
    there is one, so a node can say ``parameter 'task': <message>``."""

    def __init__(self, message: str, param: str | None = None):
        super().__init__(message)
        self.param = param


class ModelFileError(TaskError):
    """A task's model file (MJCF) is missing, unreadable, not MJCF, or lacks a required
    element."""


class JointStateData(NamedTuple):
    """A task's joint state: the fields of a sensor_msgs/JointState (converted by
    mce_irl_ros.ros.conversions); arrays are numpy float64."""

    name: tuple[str, ...]
    position: Any
    velocity: Any
    effort: Any


@dataclass(frozen=True)
class GridDefaults:
    """The default position grid of a task: ``bins`` cells per axis over ``[low, high]``."""

    bins: tuple[int, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        if not len(self.bins) == len(self.low) == len(self.high):
            raise ValueError(f"grid bins {self.bins}, low {self.low} and high {self.high} "
                             "must have the same length")

    @property
    def dim(self) -> int:
        return len(self.bins)


@dataclass(frozen=True)
class TaskDefinition:
    """One task, as the registry knows it.

    ``obs_dim`` / ``action_dim`` are ``None`` where they are only known once the task is built
    (a gymnasium id: read them from the built task's ``obs_dim`` / ``action_dim``).
    ``n_actions`` is the size of the discrete action set (0: continuous actions only);
    ``action_dim`` the length of a continuous command in ``[-1, 1]^action_dim``.
    ``grid`` is ``None`` for a task that is not discretised on a position grid (no tabular
    IRL, no planning expert). ``kind`` is ``"builtin"`` (a module of this package) or
    ``"gym"`` (a gymnasium env id).

    ``build(model_path, episode_length)`` builds the simulator-side task (``model_path``
    ``None`` = packaged, ``episode_length`` 0 = the task's default); ``build_discretiser(low,
    high, bins)`` the grid discretiser; ``discretise_actions((N, action_dim) commands)`` the
    discrete action index of each (finite, any range: clipped) continuous command.
    """

    name: str
    build: Callable[[str | None, int], Any]
    kind: str = "builtin"
    aliases: tuple[str, ...] = ()
    bag_name: str = ""
    description: str = ""
    obs_dim: int | None = None
    state_dim: int | None = None
    action_dim: int | None = None
    n_actions: int = 0
    action_names: tuple[str, ...] = ()
    action_bins_per_axis: int = 0
    joint_names: tuple[str, ...] = ()
    episode_length: int = 0
    grid: GridDefaults | None = None
    uses_model_file: bool = False
    build_discretiser: Callable[[Sequence[float], Sequence[float], Sequence[int]], Any] | None \
        = None
    discretise_actions: Callable[[Any], Any] | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("builtin", "gym"):
            raise ValueError(f"task {self.name!r}: kind must be 'builtin' or 'gym', "
                             f"got {self.kind!r}")
        if self.state_dim is None and self.obs_dim is not None:
            object.__setattr__(self, "state_dim", self.obs_dim)
        if not self.bag_name:
            object.__setattr__(self, "bag_name", self.name)

    @property
    def names(self) -> tuple[str, ...]:
        """Every name the task is known by (``task`` parameter values, bag task names)."""
        return tuple(dict.fromkeys((self.name, self.bag_name, *self.aliases)))

    @property
    def is_gym(self) -> bool:
        return self.kind == "gym"

    @property
    def has_grid(self) -> bool:
        """Whether the task is discretised on a position grid (tabular IRL, planning expert)."""
        return self.grid is not None and self.build_discretiser is not None

    def make(self, model_path: str | None = None, episode_length: int = 0) -> Any:
        """The simulator-side task; a :class:`TaskError` (a ValueError) if it cannot be built."""
        if model_path and not self.uses_model_file:
            raise TaskError(f"task {self.name!r} brings its own model (no model file)",
                            param="model_path")
        return self.build(model_path or None, int(episode_length or 0))

    def make_discretiser(self, low: Sequence[float] | None = None,
                         high: Sequence[float] | None = None,
                         bins: Sequence[int] | None = None) -> Any:
        """The grid discretiser (the task's default grid where an argument is ``None``)."""
        if not self.has_grid:
            raise TaskError(f"task {self.name!r} has no position grid")
        g = self.grid
        return self.build_discretiser(g.low if low is None else low,
                                      g.high if high is None else high,
                                      g.bins if bins is None else bins)
