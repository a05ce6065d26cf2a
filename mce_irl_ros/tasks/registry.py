"""The one task registry: task name -> :class:`~mce_irl_ros.tasks.definition.TaskDefinition`.

Every node, the message conversions and the learning code find a task here by the name the
``task`` parameter (or a bag, or a reward model) carries::

    from mce_irl_ros.tasks import registry

    d = registry.get("point_mass")            # also "point_mass_risky" (its bags' name), ""
    d.obs_dim, d.action_dim, d.n_actions, d.grid.bins, d.joint_names
    task = registry.make_task("point_mass", "", 50)      # or a gymnasium id: "seals/Hopper-v1"
    disc = d.make_discretiser()                          # the default position grid

Built-in tasks are the modules named in :data:`BUILTIN_MODULES`; each defines a module-level
``DEFINITION``. Adding a task = writing its module and adding its name there. Any other name
goes to the name factories (:data:`NAME_FACTORIES`): a gymnasium env id (``seals/*``,
``Pendulum-v1``) gets a ``kind="gym"`` definition whose task is
:class:`~mce_irl_ros.tasks.gym_task.GymTask` (its dimensions are known once it is built).

Nothing heavy is imported to look a task up (a definition is plain data; MuJoCo and
gymnasium are imported when a task is built).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable

from mce_irl_ros.tasks.definition import GridDefaults, TaskDefinition, TaskError

__all__ = [
    "BUILTIN_MODULES", "NAME_FACTORIES", "DEFAULT_TASK", "TaskDefinition", "TaskError",
    "GridDefaults", "get", "default", "names", "register", "is_gym_task", "make_task",
    "gym_definition",
]

#: Modules of the built-in tasks (each defines ``DEFINITION``), in the order they are listed.
BUILTIN_MODULES: tuple[str, ...] = (
    "mce_irl_ros.tasks.point_mass",
)
#: The task of an empty name (the nodes' default ``task`` parameter).
DEFAULT_TASK = "point_mass"

_by_name: dict[str, TaskDefinition] = {}
_loaded = False


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in BUILTIN_MODULES:
        register(importlib.import_module(module).DEFINITION)


def register(definition: TaskDefinition) -> TaskDefinition:
    """Make ``definition`` findable by each of its names (a name taken by another task is
    a ValueError)."""
    for n in definition.names:
        other = _by_name.get(n)
        if other is not None and other is not definition:
            raise ValueError(f"task name {n!r} is already registered (task {other.name!r})")
    for n in definition.names:
        _by_name[n] = definition
    return definition


def names() -> tuple[str, ...]:
    """The canonical names of the built-in (registered) tasks."""
    _load()
    return tuple(dict.fromkeys(d.name for d in _by_name.values()))


# --------------------------------------------------------------------------- gymnasium ids


def gym_definition(env_id: str) -> TaskDefinition:
    """The definition of a gymnasium env id: continuous actions in ``[-1, 1]^action_dim``
    (``tasks.gym_task.GymTask``), no grid, dimensions known once built."""

    def build(model_path: str | None, episode_length: int):
        from mce_irl_ros.tasks.gym_task import GymTask, GymTaskError

        try:
            return GymTask(env_id, episode_length=episode_length)
        except GymTaskError as exc:
            raise TaskError(str(exc), param="task") from None

    return TaskDefinition(name=env_id, kind="gym", build=build,
                          description=f"gymnasium env {env_id!r}")


def _looks_like_gym_id(name: str) -> bool:
    return bool(name)


#: ``(accepts(name), definition(name))`` pairs tried, in order, for a name no built-in task has.
NAME_FACTORIES: list[tuple[Callable[[str], bool], Callable[[str], TaskDefinition]]] = [
    (_looks_like_gym_id, gym_definition),
]


# --------------------------------------------------------------------------- look-up


def get(name: str) -> TaskDefinition:
    """The definition of task ``name`` (``''`` = :data:`DEFAULT_TASK`); a :class:`TaskError`
    if no task and no name factory knows it."""
    _load()
    name = str(name or DEFAULT_TASK)
    d = _by_name.get(name)
    if d is not None:
        return d
    for accepts, factory in NAME_FACTORIES:
        if accepts(name):
            return factory(name)
    raise TaskError(f"unknown task {name!r} (built-in: {', '.join(names())}; or a gymnasium "
                    "env id)", param="task")


def default() -> TaskDefinition:
    """The definition of :data:`DEFAULT_TASK`."""
    return get(DEFAULT_TASK)


def is_gym_task(name: str) -> bool:
    """True for a gymnasium env id (``seals/Hopper-v1``), False for a built-in task (any of
    its names) or ``''``."""
    return get(name).is_gym


def make_task(name: str, model_path: str | None = "", episode_length: int = 0):
    """The simulator-side task ``name`` (``model_path`` '' = packaged, ``episode_length`` 0 =
    the task's default, for a gymnasium env its TimeLimit). Raises :class:`TaskError` (a
    ValueError) with a clear message and, where it applies, ``param`` = the parameter at
    fault: ``"task"`` (unknown / unusable env id), ``"model_path"`` (a model file for a task
    that brings its own). A bad MJCF file is a TaskError with the file named."""
    d = get(name)
    try:
        return d.make(model_path or None, episode_length)
    except TaskError:       # also ModelFileError: the message names the file
        raise
    except (ValueError, OSError) as exc:
        raise TaskError(f"cannot build the task: {exc}") from None
