"""The data of an adversarial run: demonstrations from recorded transitions, and the
environments its generator practises in (no rclpy).

:func:`rollouts_from_transitions` groups transitions ``(state, action, next_state,
episode_id, step)`` -- from bags or a live topic -- into fixed-length
:class:`~mce_irl_ros.core.generators.Rollouts` of float observations and continuous actions
(episodes need every step ``0 .. H-1``; truncation is never a termination);
:func:`demonstrations_fingerprint` names a demonstration set (checkpoints and snapshots are
tied to it).  :func:`point_mass_env_factory` / :func:`gym_task_env_factory` make the
gymnasium environment of a task as the simulator steps it.
"""
from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np

from mce_irl_ros.learning.pipeline import complete_episodes

__all__ = ["rollouts_from_transitions", "demonstrations_fingerprint", "point_mass_env_factory",
           "gym_task_env_factory"]


def rollouts_from_transitions(states, actions, next_states, episode_ids, steps, horizon: int):
    """Group transitions into ``(N, H)`` float :class:`Rollouts` (continuous actions).

    Returns ``(rollouts, info)``; ``info`` counts episodes used / dropped (incomplete,
    malformed: non-finite values or a discrete action) and steps beyond ``H`` (ignored).
    A repeated step keeps its first occurrence.  Raises ValueError if no episode is usable.
    """
    import torch

    from mce_irl_ros.core.generators import Rollouts

    H = int(horizon)
    if H < 1:
        raise ValueError(f"horizon must be >= 1, got {H}")
    ep = np.asarray(episode_ids).reshape(-1)
    st = np.asarray(steps).reshape(-1)
    N = ep.shape[0]
    if N == 0:
        raise ValueError("no transitions to learn from")
    S = np.asarray(states, dtype=np.float64).reshape(N, -1)
    NS = np.asarray(next_states, dtype=np.float64).reshape(N, -1)
    if isinstance(actions, np.ndarray) and actions.dtype != object:
        A = np.asarray(actions, dtype=np.float64).reshape(N, -1)
    else:
        lens = {len(np.atleast_1d(a)) for a in actions}
        k = max(lens)
        A = np.full((N, k), np.nan)
        for i, a in enumerate(actions):
            a = np.atleast_1d(np.asarray(a, dtype=np.float64))
            if a.shape[0] == k:
                A[i] = a
    if A.shape[1] < 2:
        raise ValueError("the neural algorithms learn from continuous actions (action=[vx, vy, ...]); "
                         "these transitions carry discrete action indices")
    good = np.all(np.isfinite(S), 1) & np.all(np.isfinite(NS), 1) & np.all(np.isfinite(A), 1)
    keep, ids, dropped, cut = complete_episodes(ep, st, good, H)
    ids = [int(i) for i in ids]
    if not keep:
        raise ValueError(f"no complete episode of {H} steps among {N} transitions in "
                         f"{len(np.unique(ep))} episodes (dropped: {dropped}); set the horizon to the "
                         "recorded episode length")
    idx = np.stack(keep)                                 # (n, H)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    roll = Rollouts(obs=t(S[idx]), acts=t(A[idx]), next_obs=t(NS[idx]),
                    dones=torch.zeros(idx.shape, dtype=torch.bool))
    info = {"n_episodes": len(keep), "n_transitions": N, "n_malformed": int((~good).sum()),
            "dropped_episodes": dropped, "n_cut_to_horizon": cut, "episode_ids": ids}
    return roll, info


def demonstrations_fingerprint(demos) -> str:
    h = hashlib.sha256()
    for x in (demos.obs, demos.acts, demos.next_obs):
        h.update(np.ascontiguousarray(x.detach().cpu().numpy()).tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- environments
def point_mass_env_factory(model_path: str | None = None, episode_length: int | None = None,
                           **task_kwargs) -> Callable[[], object]:
    """Factory of the continuous point-mass gymnasium env (the simulator's physics)."""
    def make():
        from mce_irl_ros.tasks.gym_env import PointMassRiskyEnv
        from mce_irl_ros.tasks.point_mass import PointMassRiskyTask

        kw = dict(task_kwargs)
        if episode_length is not None:
            kw["episode_length"] = int(episode_length)
        return PointMassRiskyEnv(continuous=True, task=PointMassRiskyTask(model_path or None, **kw))
    make.__name__ = "point_mass_continuous"
    return make


def gym_task_env_factory(env_id: str, episode_length: int = 0) -> Callable[[], object]:
    """Factory of a gymnasium task as the simulator steps it (tasks.gym_task.GymTaskEnv:
    actions normalised to [-1, 1], fixed length, early termination absorbed)."""
    def make():
        from mce_irl_ros.tasks.gym_task import GymTaskEnv

        return GymTaskEnv(env_id, episode_length=episode_length)
    make.__name__ = env_id
    return make


