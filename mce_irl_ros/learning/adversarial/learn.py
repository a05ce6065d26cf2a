"""One adversarial learn, the learner's job: transitions -> demonstrations -> a trained run ->
the published model and its files (no rclpy).

:func:`learn_adversarial` builds the demonstrations (:mod:`~mce_irl_ros.learning.adversarial.data`),
trains an :class:`~mce_irl_ros.learning.adversarial.run.AdversarialRun` (resuming its
checkpoint when asked), saves reward-net snapshots, optionally publishes their standardised
mean, and writes the net, the generator's policy and the loss curves.  The mean of several
seeds' runs is :mod:`mce_irl_ros.learning.adversarial.ensembles`.
"""
from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mce_irl_ros.learning.adversarial.config import (
    AdversarialConfig,
    check_snapshot_at,
    snapshot_path,
)
from mce_irl_ros.learning.adversarial.data import (
    demonstrations_fingerprint,
    rollouts_from_transitions,
)
from mce_irl_ros.learning.adversarial.net_reward import learned_model
from mce_irl_ros.learning.adversarial.plots import plot_history
from mce_irl_ros.learning.adversarial.run import AdversarialRun

__all__ = ["AdversarialLearnResult", "learn_adversarial"]

log = logging.getLogger(__name__)


@dataclass
class AdversarialLearnResult:
    """What :func:`learn_adversarial` produced (``model`` and ``seconds`` like ``pipeline.LearnResult``)."""

    model: object                  # RewardModel (the reward on the grid) or NetRewardModel
    run: AdversarialRun
    seconds: float                 # this call's wall time
    resumed_from: int = 0          # iteration of the checkpoint resumed (0 = fresh)
    net_path: str = ""
    plot_path: str = ""
    policy_path: str = ""
    demos_info: dict = field(default_factory=dict)
    net: object = None             # the published reward net: run.net, or the snapshots' MeanRewardNet
    snapshot_paths: list[str] = field(default_factory=list)   # reward nets saved at ``snapshot_at``
    member_paths: list[str] = field(default_factory=list)     # learn_adversarial_seeds: each seed's net



def _load_snapshot(path: str, fingerprint: str, algorithm: str):
    """A snapshot written by this run (or the run it resumes): ValueError naming the file if it
    is missing or of other demonstrations / another algorithm."""
    from safetensors import safe_open

    from mce_irl_ros.io.reward_nets import load_reward_net

    if not os.path.exists(path):
        raise ValueError(f"reward snapshot {path} is missing: the run passed its iteration without "
                         "saving it (resumed from a checkpoint of a run without snapshot_at?)")
    with safe_open(path, framework="pt") as fh:
        meta = fh.metadata() or {}
    if meta.get("demonstrations") != fingerprint or meta.get("algorithm") != algorithm:
        raise ValueError(f"reward snapshot {path} is of another run (algorithm {meta.get('algorithm')!r}, "
                         f"demonstrations {meta.get('demonstrations')!r}; this run: {algorithm!r}, "
                         f"{fingerprint!r})")
    return load_reward_net(path).eval()



def learn_adversarial(algorithm: str, arrays: dict, *, horizon: int, env_fn, config: AdversarialConfig,
                      discretiser=None, task_name: str, checkpoint: str = "", resume: bool = False,
                      checkpoint_every: int = 0, progress=None, should_stop=None, net_output: str = "",
                      plot_output: str = "", policy_output: str = "", metadata: dict | None = None,
                      snapshot_at: Sequence[int] = (), reward_mean: bool = False,
                      info: Callable[[str], None] = log.info) -> AdversarialLearnResult:
    """Demonstrations from transition ``arrays`` (``state``, ``raw_action`` or ``action``,
    ``next_state``, ``episode_id``, ``step``) -> a trained run -> the grid reward model
    (``discretiser`` given: the point mass) or a :class:`NetRewardModel` (``discretiser``
    None: a gymnasium task, whose reward is the net on the full observation).

    With ``resume`` and an existing ``checkpoint`` the run continues from it up to
    ``config.iterations`` (a checkpoint of another algorithm, reward net or demonstration
    set raises ValueError).  The net (safetensors, :func:`~mce_irl_ros.core.reward_nets.save_reward_net`)
    the loss curves (PNG) and the generator's policy (``policy_output``,
    :func:`~mce_irl_ros.learning.sb3.generator.save_policy`: what the demonstrator's
    ``policy: sb3`` acts with) are written when paths are given; checkpoints go to ``checkpoint``
    every ``checkpoint_every`` iterations and at the end.

    ``snapshot_at`` (iterations) saves the reward net at those iterations and at the end to
    :func:`snapshot_path` files beside ``net_output`` (required then).  With ``reward_mean``
    the published reward is the :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` of
    those snapshots and the final net, each standardised on the demonstrations' states
    (docs/adversarial.md, "The mean of a run's snapshots"); ``net_output`` then holds that
    mean (self-contained), the final net alone its ``.it<iterations>`` snapshot.
    """
    from mce_irl_ros.core.reward_nets import MeanRewardNet
    from mce_irl_ros.io.reward_nets import save_reward_net

    t0 = time.perf_counter()
    snapshot_at = check_snapshot_at(snapshot_at, config.iterations, mean=reward_mean)
    if snapshot_at and not net_output:
        raise ValueError("snapshot_at needs net_output: the snapshots are saved beside it")
    for p in (net_output, plot_output, policy_output, checkpoint):
        if p:
            os.makedirs(os.path.dirname(os.path.abspath(p)), exist_ok=True)
    acts = arrays.get("raw_action", arrays.get("action"))
    demos, dinfo = rollouts_from_transitions(arrays["state"], acts, arrays["next_state"],
                                             arrays["episode_id"], arrays["step"], horizon)
    info(f"{algorithm}: {dinfo['n_episodes']} demonstration episodes of {horizon} steps from "
         f"{dinfo['n_transitions']} transitions (dropped {dinfo['dropped_episodes']})")
    run = AdversarialRun(algorithm, demos, env_fn, config, env_name=task_name)
    fingerprint = demonstrations_fingerprint(demos)

    def save_snapshot(it: int) -> str:
        path = snapshot_path(net_output, it)
        save_reward_net(path, run.net, metadata={
            "algorithm": algorithm, "task": task_name, "iteration": str(int(it)),
            "env_steps": str(int(run.env_steps)), "demonstrations": fingerprint})
        info(f"{algorithm}: saved the reward net of iteration {it} ({run.env_steps} environment steps) "
             f"to {path}")
        return path
    resumed = 0
    if checkpoint and resume and os.path.exists(checkpoint):
        st = run.load_checkpoint(checkpoint)
        resumed = int(st["iteration"])
        info(f"{algorithm}: resumed from checkpoint {checkpoint} at iteration {resumed} "
             f"({run.env_steps} environment steps)")
    if run.iteration < config.iterations:
        info(f"{algorithm}: training iterations {run.iteration + 1}..{config.iterations} "
             f"({config.gen_episodes} generator episodes x {horizon} steps each, {config.generator.upper()} "
             f"generator)")

        def on_iter(it, last):
            if checkpoint_every and plot_output and it % checkpoint_every == 0:
                try:
                    plot_history(run.history, plot_output, title=f"{algorithm} (iteration {it})")
                except Exception as exc:  # plotting must never stop learning
                    info(f"cannot write the loss curves {plot_output}: {exc}")
            if it in snapshot_at:
                save_snapshot(it)
            if progress is not None:
                progress(it, last)
        run.train(progress=on_iter, checkpoint_path=checkpoint or None, checkpoint_every=checkpoint_every,
                  should_stop=should_stop)
    meta = {"algorithm": algorithm, "config": config.to_json(), "iterations": run.iteration,
            "env_steps": run.env_steps, "train_seconds": round(run.seconds, 3),
            "n_demonstrations": demos.n_episodes, "n_transitions": dinfo["n_transitions"],
            "dropped_episodes": dinfo["dropped_episodes"], "resumed_from_iteration": resumed,
            "reward": ("reward_test on the grid (AIRL: g) at the cell centres, velocity 0"
                       if discretiser is not None else
                       "reward_test (AIRL: g) of the net in net_file, on the full observation"),
            "net_file": net_output or "",
            "history": {k: [float(x) for x in v] for k, v in run.history.items()
                        if k in ("disc_loss", "loss", "disc_acc_expert", "disc_acc_gen",
                                 "gen_objective", "gen_entropy", "env_steps")}}
    meta.update(metadata or {})
    obs_dim = int(np.prod(demos.obs.shape[2:]))
    net, snaps = run.net, []
    if snapshot_at and run.iteration >= config.iterations:   # a run cut short keeps what it saved
        snaps = [snapshot_path(net_output, it) for it in snapshot_at] + [save_snapshot(run.iteration)]
        meta["snapshots"] = {"iterations": list(snapshot_at) + [run.iteration], "files": snaps}
        if reward_mean:
            members = [_load_snapshot(p, fingerprint, algorithm) for p in snaps[:-1]] + [run.net]
            states = demos.obs.reshape(-1, obs_dim)   # s_0 .. s_{L-1}
            net = MeanRewardNet.standardised(members, states.detach().cpu().numpy())
            meta["reward"] = ("the mean of the snapshots' reward_test (AIRL: g), each standardised "
                              "by its mean / std on the demonstrations' states")
            meta["snapshots"].update(shift=net.shift.tolist(), scale=net.scale.tolist())
            info(f"{algorithm}: the published reward is the standardised mean of the {len(snaps)} "
                 f"snapshots (iterations {meta['snapshots']['iterations']}; their std on the "
                 f"demonstrations' states {[round(x, 4) for x in net.scale.tolist()]})")
    model = learned_model(net, discretiser, algorithm=algorithm, task=task_name, obs_dim=obs_dim,
                           horizon=horizon, net_file=net_output, metadata=meta)
    if net_output:
        save_reward_net(net_output, net, metadata={"reward_model_id": model.reward_model_id,
                                                   "algorithm": algorithm, "task": task_name,
                                                   "horizon": str(int(horizon))})
    if policy_output:
        from mce_irl_ros.learning.sb3.generator import save_policy

        save_policy(policy_output, run.generator, metadata={
            "reward_model_id": model.reward_model_id, "algorithm": algorithm, "task": task_name,
            "iterations": run.iteration, "env_steps": run.env_steps})
    if plot_output and run.history:
        plot_history(run.history, plot_output, title=f"{algorithm}: {run.iteration} iterations, "
                     f"{run.env_steps} environment steps")
    return AdversarialLearnResult(model, run, time.perf_counter() - t0, resumed, net_output, plot_output,
                                  policy_output, dinfo, net, snaps)


