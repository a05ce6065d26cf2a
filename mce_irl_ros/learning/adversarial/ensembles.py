"""The mean of several seeds' adversarial runs (the learner's ``seeds``; no rclpy).

:func:`learn_adversarial_seeds` runs one :func:`~mce_irl_ros.learning.adversarial.learn.learn_adversarial`
per seed, one after another, each with its own files (:func:`~mce_irl_ros.learning.adversarial.config.seed_path`),
and publishes the :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` of their final nets,
each standardised on the demonstrations' states (what ``reward_mean`` writes from K runs).
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from mce_irl_ros.learning.adversarial.config import AdversarialConfig, check_seeds, seed_path
from mce_irl_ros.learning.adversarial.learn import (
    AdversarialLearnResult,
    learn_adversarial,
    log,
)
from mce_irl_ros.learning.adversarial.net_reward import learned_model

__all__ = ["learn_adversarial_seeds"]


def learn_adversarial_seeds(algorithm: str, arrays: dict, *, seeds: Sequence[int], horizon: int, env_fn,
                            config: AdversarialConfig, discretiser=None, task_name: str,
                            checkpoint: str = "", resume: bool = False, checkpoint_every: int = 0,
                            progress=None, should_stop=None, net_output: str = "", plot_output: str = "",
                            policy_output: str = "", metadata: dict | None = None,
                            info: Callable[[str], None] = log.info) -> AdversarialLearnResult:
    """One :func:`learn_adversarial` run per seed of ``seeds`` (``config.seed`` replaced), one
    after another, then the published reward: the
    :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` of their final nets, each
    standardised by its mean / std on the demonstrations' states (what the ``reward_mean`` tool
    writes from K learner runs; docs/adversarial.md, "The mean of several seeds' rewards").

    Each run keeps its own files at :func:`seed_path` of ``net_output``, ``plot_output``,
    ``policy_output`` and ``checkpoint`` (so ``resume`` continues each run from its own
    checkpoint, and a finished run is not trained again); ``net_output`` holds the mean.
    ``progress(seed, iteration, last)`` is called as the runs train.  If ``should_stop`` ends a
    run early, the result is that run's, with no mean (``net`` is None).
    """
    from mce_irl_ros.core.reward_nets import MeanRewardNet
    from mce_irl_ros.io.reward_nets import save_reward_net

    t0 = time.perf_counter()
    seeds = check_seeds(seeds)
    results = []
    for k, seed in enumerate(seeds, 1):
        info(f"{algorithm}: run {k} of {len(seeds)} of the mean, seed {seed}")
        res = learn_adversarial(
            algorithm, arrays, horizon=horizon, env_fn=env_fn,
            config=replace(config, seed=int(seed)), discretiser=discretiser, task_name=task_name,
            checkpoint=seed_path(checkpoint, seed), resume=resume, checkpoint_every=checkpoint_every,
            progress=None if progress is None else (lambda it, last, s=seed: progress(s, it, last)),
            should_stop=should_stop, net_output=seed_path(net_output, seed),
            plot_output=seed_path(plot_output, seed), policy_output=seed_path(policy_output, seed),
            metadata=dict(metadata or {}, seed=int(seed)), info=info)
        if res.run.iteration < config.iterations:   # stopped: no mean of unfinished runs
            res.seconds = time.perf_counter() - t0
            res.net = None
            return res
        results.append(res)
    first = results[0]
    obs_dim = int(np.prod(first.run.demos.obs.shape[2:]))
    states = first.run.demos.obs.reshape(-1, obs_dim).detach().cpu().numpy()
    net = MeanRewardNet.standardised([r.net.eval() for r in results], states)
    files = [r.net_path for r in results]
    meta = {"algorithm": algorithm, "config": config.to_json(), "seeds": list(seeds),
            "reward": ("the mean of the seeds' final reward_test (AIRL: g), each standardised by its "
                       "mean / std on the demonstrations' states"),
            "members": [{"seed": s, "net_file": f, "iterations": r.run.iteration, "env_steps": r.run.env_steps,
                         "reward_model_id": r.model.reward_model_id} for s, f, r in zip(seeds, files, results)],
            "shift": net.shift.tolist(), "scale": net.scale.tolist(),
            "iterations": sum(r.run.iteration for r in results),
            "env_steps": sum(r.run.env_steps for r in results), "net_file": net_output or ""}
    meta.update(metadata or {})
    info(f"{algorithm}: the published reward is the standardised mean of {len(seeds)} runs' rewards "
         f"(seeds {list(seeds)}; their std on the demonstrations' states "
         f"{[round(x, 4) for x in net.scale.tolist()]})")
    model = learned_model(net, discretiser, algorithm=algorithm, task=task_name, obs_dim=obs_dim,
                           horizon=horizon, net_file=net_output, metadata=meta)
    if net_output:   # its folder: made by the first run, whose files sit beside it (seed_path)
        save_reward_net(net_output, net, metadata={
            "reward_model_id": model.reward_model_id, "algorithm": algorithm, "task": task_name,
            "horizon": str(int(horizon)), "seeds": json.dumps(list(seeds)),
            "members": json.dumps(files), "shift": json.dumps(net.shift.tolist()),
            "scale": json.dumps(net.scale.tolist())})
    last = results[-1]
    return AdversarialLearnResult(model, last.run, time.perf_counter() - t0, first.resumed_from, net_output,
                                  "", "", first.demos_info, net, [], member_paths=files)
