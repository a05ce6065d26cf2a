"""The learner's start-up checks of what its parameters imply, made before anything is
allocated or learned (no rclpy; issue #33 item 7): the memory of the tabular problem and the
files it will write.  Each refusal is a one-line
:class:`~mce_irl_ros.learning.learner.config.SettingsError` (the node exits 2).

Memory (:func:`problem_bytes`): a tabular learn holds, at its peak, the ``T(s'|s,a)``
estimate's samples (``S x A x samples_per_pair`` simulated control steps, about
:data:`BYTES_PER_SAMPLE` bytes each while they are drawn, simulated and counted), the sparse
transition matrix (at most ``min(samples_per_pair, S)`` successors per (state, action)), the
one-hot feature matrix (``S x S``, or ``S x A x S*A`` for ``state_action`` features; dense) and
the per-step tables of the backward / forward passes (``horizon x S x A`` floats, a few of
them).  :func:`check_problem_size` refuses a parameter set whose estimate exceeds
``max_problem_bytes`` (0 = half of the memory available now, :func:`available_memory_bytes`),
naming the estimate, the limit and the largest part, so ``grid_bins:=[2000,2000]`` or
``samples_per_pair:=1000000000`` stop at once instead of a MemoryError after minutes.

Files (:func:`check_output_paths`): every file the run will write (``output``, ``checkpoint``,
the adversarial ``net_output`` / ``plot`` / ``policy_output``) must not be a directory, and its
nearest existing ancestor (the writers create missing directories) must be a writable
directory, so a run does not learn for minutes and then fail on the rename.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from mce_irl_ros.learning.learner.config import LearnerSettings, SettingsError

__all__ = ["BYTES_PER_SAMPLE", "TABLES_PER_STEP", "L2_FLAT", "available_memory_bytes",
           "problem_bytes", "check_problem_size", "check_output_paths", "l2_warning",
           "format_bytes", "check_startup"]

#: Working memory per simulated (cell, action) sample of the T estimate: start position, start
#: velocity, command, end position (2 float64 each), destination and row indices, weights,
#: the COO -> CSR copies and the batch simulator's own arrays (measured order: ~150-200 B).
BYTES_PER_SAMPLE = 200
#: ``horizon x S x A`` float64 tables alive at once in a learn (time-varying policy, its
#: gradient, the per-step state-action occupancy, the soft Q values).
TABLES_PER_STEP = 4
#: ``l2`` above this (the ridge penalty on one-hot reward weights) flattens the reward: the
#: weights' size is about the feature-expectation gap (<= the horizon) divided by ``l2``.
L2_FLAT = 1.0


def available_memory_bytes() -> int:
    """Memory available now (os.sysconf: available physical pages x page size; 0 unknown)."""
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 0


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} PiB"   # pragma: no cover


def problem_bytes(n_states: int, n_actions: int, samples_per_pair: int, horizon: int,
                  features: str = "state") -> dict[str, int]:
    """Estimated peak bytes of a tabular learn, by part (Python ints: no overflow)."""
    S, A, n, H = int(n_states), int(n_actions), int(samples_per_pair), max(int(horizon), 1)
    d = S * A if features == "state_action" else S
    rows = S * A if features == "state_action" else S
    return {
        "transition samples": S * A * n * BYTES_PER_SAMPLE,
        "transition matrix": S * A * min(n, S) * 16 * 2,
        "features": rows * d * 8,
        "per-step tables": TABLES_PER_STEP * H * S * A * 8 + 2 * (H + 1) * S * 8,
    }


def check_problem_size(settings: LearnerSettings, *, n_actions: int, horizon: int,
                       limit: int | None = None, available: int | None = None) -> int:
    """Refuse (SettingsError) a tabular parameter set whose memory estimate exceeds
    ``limit`` (default: the ``max_problem_bytes`` parameter; 0 = half of ``available``, the
    memory available now).  Returns the estimate (0 for a neural or gymnasium run)."""
    if settings.neural or settings.gym or settings.reward_net:
        return 0
    v = settings.values
    S = 1
    for b in settings.bins:
        S *= int(b)
    parts = problem_bytes(S, n_actions, v["samples_per_pair"], horizon, v["features"])
    total = sum(parts.values())
    if limit is None:
        limit = int(v.get("max_problem_bytes", 0) or 0)
    what = "max_problem_bytes"
    if limit <= 0:
        avail = available_memory_bytes() if available is None else int(available)
        if avail <= 0:
            return total     # unknown: nothing to compare with
        limit, what = avail // 2, "half the available memory; max_problem_bytes"
    if total > limit:
        big = max(parts, key=parts.get)
        raise SettingsError(
            f"the tabular problem needs about {format_bytes(total)} ({total} bytes: grid_bins "
            f"{list(settings.bins)} = {S} states x {n_actions} actions, samples_per_pair "
            f"{v['samples_per_pair']}, horizon {horizon}, features {v['features']!r}; most of it "
            f"the {big}, {format_bytes(parts[big])}), more than the limit {format_bytes(limit)} "
            f"({what}): use a coarser grid_bins or fewer samples_per_pair / a shorter horizon, "
            "or raise max_problem_bytes")
    return total


def _check_file(param: str, path: str) -> None:
    p = Path(path)
    if p.is_dir():
        raise SettingsError(f"parameter {param!r}: {path!r} is an existing directory, not a file "
                            "path")
    parent = p.parent if str(p.parent) else Path(".")
    while not parent.exists() and parent != parent.parent:   # the writers make missing dirs
        parent = parent.parent
    if not parent.is_dir():
        raise SettingsError(f"parameter {param!r}: {str(parent)!r} on the way to {path!r} is "
                            "not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SettingsError(f"parameter {param!r}: cannot write to the directory of {path!r} "
                            f"({str(parent)!r})")
    if p.exists() and not os.access(p, os.W_OK):
        raise SettingsError(f"parameter {param!r}: {path!r} exists and is not writable")


def check_output_paths(settings: LearnerSettings) -> None:
    """Every file the run will write: not a directory, its nearest existing ancestor a writable
    directory (the default ``output`` in the first bag included)."""
    files: Mapping[str, str] = {"output": settings.output, "checkpoint": settings.checkpoint}
    if settings.neural:
        files = {**files, "net_output": settings.net_output, "plot": settings.plot,
                 "policy_output": settings.policy_output}
    for param, path in files.items():
        if path:
            _check_file(param, str(path))


def l2_warning(settings: LearnerSettings) -> str:
    """A warning line when ``l2`` is large enough to flatten the reward ('' otherwise)."""
    l2 = float(settings.values.get("l2", 0.0))
    if settings.neural or l2 <= L2_FLAT:
        return ""
    return (f"parameter 'l2' = {l2:g} is large: the ridge penalty outweighs the demonstrations "
            f"(reward weights of size about horizon / l2), the learned reward will be nearly "
            f"flat (the default is 0.01; values above {L2_FLAT:g} are rarely useful)")


def check_startup(settings: LearnerSettings, *, n_actions: int, horizon: int) -> list[str]:
    """The learner's start-up checks (SettingsError) before anything is allocated: the files
    it writes, then the problem's memory; returns the warnings to log."""
    check_output_paths(settings)
    check_problem_size(settings, n_actions=n_actions, horizon=horizon)
    return [w for w in (l2_warning(settings),) if w]
