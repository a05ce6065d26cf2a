"""Scoring saved AIRL rewards again (bench/bench_airl.py ``rescore``, ``diagnose``,
``export-net``): each saved reward (ours' checkpoints and snapshots, imitation's exported g(s))
is retrained by a fresh PPO under a retrain protocol (bench/airl_ppo.py), with earlier rescores'
retrains reused, snapshot means and ensembles of seeds, and the result written as a results
JSON beside the run's.  ``map_seeds`` runs per-seed work in this process or in spawned workers.

The results folder and the repository root come in ``args.results`` / ``args.repo`` (set by
bench_airl.main from its Path(args.results) / REPO).
"""
from __future__ import annotations

import json
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from bench import _airl_common as common
from bench.airl_ppo import _recipe_discount, _retrain_ppo, _retrain_recipe
from bench.airl_report import REUSE_CONFIG_KEYS, _first_difference, _imitation_variant, report
from bench.result_files import read_result
from mce_irl_ros.io.files import atomic_write_text, json_dumps


def snapshot_name(seed: int, milestone: int | None = None) -> str:
    """The work-folder file of ours' saved AIRL run of ``seed``: at its end, or the snapshot
    taken when its generator passed ``milestone`` env steps (an ``--eval-at`` point)."""
    return f"ours_airl_seed{seed}" + (f"_at{milestone}" if milestone is not None else "") + ".safetensors"


def map_seeds(fn, seeds, jobs: int, *fargs):
    """Yield ``(seed, fn(seed, *fargs))`` as each seed finishes: in this process when ``jobs`` is 1,
    else in up to ``jobs`` worker processes (spawned, so no forked torch / MuJoCo state)."""
    if jobs <= 1 or len(seeds) <= 1:
        for seed in seeds:
            yield seed, fn(seed, *fargs)
        return
    with ProcessPoolExecutor(max_workers=min(jobs, len(seeds)),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        futures = {ex.submit(fn, seed, *fargs): seed for seed in seeds}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


def _reward_from_checkpoint(path: Path, retrain_reward: str = "g"):
    """``(reward, checkpoint state)`` of a saved AIRL run (AdversarialRun.save_checkpoint file):
    ``retrain_reward`` "g": ``reward_test(obs) -> (B,)``; "shaped": AIRL's whole ``f(obs,
    next_obs, dones) -> (B,)`` (core.reward_nets.numpy_shaped_reward). SystemExit naming the
    file if it has no potential to shape with."""
    from mce_irl_ros.core.reward_nets import numpy_shaped_reward
    from mce_irl_ros.learning.adversarial_pipeline import AdversarialRun, reward_test_fn

    net = AdversarialRun.reward_net_from_checkpoint(path)
    if retrain_reward != "shaped":
        return reward_test_fn(net), AdversarialRun.read_checkpoint_state(path)
    try:
        fn = numpy_shaped_reward(net)
    except ValueError as e:
        raise SystemExit(f"--retrain-reward shaped: {path}: {e}") from None
    return fn, AdversarialRun.read_checkpoint_state(path)


def _check_retrain_reward(args, paths) -> None:
    """``--retrain-reward shaped`` retrains one AIRL checkpoint's f: SystemExit, before any
    retraining, for an exported g (imitation's .npz has no potential) or a mean of rewards."""
    if getattr(args, "retrain_reward", "g") == "g":
        return
    npz = sorted(str(p) for p in paths if str(p).endswith(".npz"))
    if npz:
        raise SystemExit(f"--retrain-reward {args.retrain_reward}: {', '.join(npz)} hold(s) g alone, no potential "
                         "h to shape with (imitation's exported reward); --skip imitation leaves them out")
    if getattr(args, "reward_mean_of", None) or getattr(args, "ensemble", None):
        raise SystemExit(f"--retrain-reward {args.retrain_reward} shapes one run's g by its own h: "
                         "not with --reward-mean-of or --ensemble")


def export_net(args, log=print) -> int:
    """The saved rewards of a bench run as reward-net files, which ``reward_mean`` and the
    learner's ``reward_net:=`` take: for each of ``--seeds`` of ``--tag``, the reward net of its
    checkpoint (at ``--reward-at``, else the run's end) written beside it as ``<checkpoint
    stem>.net.safetensors``, with the learner's metadata (algorithm, task, horizon, a
    ``reward_model_id``) and the checkpoint's name. Exit 0, or SystemExit naming a missing run."""
    from mce_irl_ros.io.reward_nets import save_reward_net
    from mce_irl_ros.learning.adversarial_pipeline import AdversarialRun, NetRewardModel

    work = Path(args.results) / f"airl_{args.env.replace('/', '_')}_{args.tag}"
    at, L = getattr(args, "reward_at", None), common.ENVS[args.env]["length"]
    cks = [work / snapshot_name(seed, at) for seed in args.seeds]
    missing = [str(c) for c in cks if not c.exists()]
    if missing:
        raise SystemExit(f"export-net: no saved run {', '.join(missing)}")
    for seed, ck in zip(args.seeds, cks):
        net = AdversarialRun.reward_net_from_checkpoint(ck)   # AIRL: g's input size is the task's observation's
        model = NetRewardModel.from_net(net, algorithm="airl", task=args.env, obs_dim=net.g.obs_dim, horizon=L)
        out = ck.with_name(ck.stem + ".net.safetensors")
        save_reward_net(out, net, metadata={"reward_model_id": model.reward_model_id, "algorithm": "airl",
                                            "task": args.env, "horizon": str(L), "checkpoint": ck.name})
        log(f"seed {seed}: {out} ({model.reward_model_id})")
    return 0


#: seals observations hold qpos then qvel, the torso's x position first: its index and that
#: of the forward velocity (the true reward is mostly that velocity).
X_INDICES = {"seals/Swimmer-v1": (0, 5), "seals/Hopper-v1": (0, 6), "seals/HalfCheetah-v1": (0, 9)}


def diagnose(args, log=print) -> int:
    """What the saved rewards of a bench run (``ours_airl_seed*.safetensors``) respond to:
    Pearson correlations of g(s_t) with the true step reward r_t, the x position and the
    forward velocity, on the expert's states and on a random policy's (where a fresh PPO
    starts), g's mean and sd on each, and how far below the expert's states g puts the random
    policy's (``gap_below_expert_sd``, in g's sd on the expert's states).  Inference only."""
    if args.env not in X_INDICES:
        raise SystemExit(f"diagnose: seals envs only ({sorted(X_INDICES)})")
    tag = args.env.replace("/", "_") + (f"_{args.tag}" if args.tag else "")
    work = Path(args.results) / f"airl_{tag}"
    at = getattr(args, "reward_at", None)
    ix, iv = X_INDICES[args.env]
    L = common.ENVS[args.env]["length"]
    demos = common.load_demos(work / "demos.npz")
    env_fn = common.make_env_fn(args.env)
    # random-policy states and their true step rewards
    rng = np.random.default_rng(777)
    env = env_fn()
    rs, rr = [], []
    for e in range(10):
        o, _ = env.reset(seed=777 + e)
        for _ in range(L):
            o2, r, *_ = env.step(rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32))
            rs.append(np.asarray(o, np.float64))
            rr.append(float(r))
            o = o2
    sets = {"expert states": demos["obs"][:, :-1].reshape(-1, demos["obs"].shape[2]),
            "random-policy states": np.stack(rs)}
    corr = lambda a, b: float(np.corrcoef(a, b)[0, 1])  # noqa: E731
    rows = []
    for seed in args.seeds:
        path = work / snapshot_name(seed, at)
        if not path.exists():
            raise SystemExit(f"diagnose: no saved reward {path}")
        fn, _ = _reward_from_checkpoint(path)
        gs = {name: fn(S) for name, S in sets.items()}
        g_expert = gs["expert states"]
        for name, S in sets.items():
            g = gs[name]
            row = {"seed": seed, "states": name, "corr_g_x": corr(g, S[:, ix]), "corr_g_vx": corr(g, S[:, iv]),
                   "g_mean": float(g.mean()), "g_std": float(g.std())}
            if name.startswith("random"):
                row["corr_g_r"] = corr(g, np.asarray(rr))
                # how far below the expert's states g puts a random policy's, in g's sd on the expert's
                row["gap_below_expert_sd"] = float((g_expert.mean() - g.mean()) / g_expert.std())
            rows.append(row)
            log(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))
    out = Path(args.results) / (f"airl_{tag}_diagnose.json" if at is None else f"airl_{tag}_at{at}_diagnose.json")
    atomic_write_text(out, json_dumps(rows, indent=1))
    log(f"wrote {out}")
    return 0


def _retrain_unit(unit, args) -> dict:
    """One retraining: ``unit`` = (variant, seed, saved reward file, or the files whose
    standardised mean is the reward (``--reward-mean-of``), or None for the true reward,
    retrain index j); PPO's seed is ``seed + 1000 * j`` (j = 0: the seed itself, as before
    --retrain-seeds).  A ``--jobs`` worker's unit, so the reward is loaded in the worker."""
    _, seed, path, j = unit
    paths = [] if path is None else [path] if isinstance(path, str) else list(path)
    which = getattr(args, "retrain_reward", "g")   # rescore has checked these files for it
    fns = [common.load_mlp_reward(p)[0] if p.endswith(".npz") else _reward_from_checkpoint(Path(p), which)[0]
           for p in paths]
    eval_at = list(getattr(args, "retrain_eval_at", None) or [])
    demos = Path(paths[0]).parent / "demos.npz" if paths else None
    obs = demo_states = None
    if demos is not None and demos.exists():   # how closely the retrained policy visits the demonstrators' states
        obs = common.load_demos(demos)["obs"]
        demo_states = obs[:, :-1].reshape(-1, obs.shape[-1])
    if len(fns) > 1:   # rescore --reward-mean-of: the snapshots' standardised mean
        if demo_states is None:
            raise SystemExit(f"rescore --reward-mean-of: no demonstrations {demos} to standardise the rewards on")
        from mce_irl_ros.core.reward_nets import standardised_mean_reward

        fn = standardised_mean_reward(fns, demo_states)
    else:
        fn = fns[0] if fns else None
    rt = common.retrain(args.env, fn, args.retrain_steps, seed + 1000 * j, n_eval=args.n_eval,
                        ppo_kwargs=_retrain_ppo(args), recipe=_retrain_recipe(args),
                        curve_at=eval_at, n_curve=getattr(args, "n_eval_curve", 20), demo_states=demo_states,
                        progress=_retrain_progress(unit, args))
    if eval_at and fn is not None and demo_states is not None:   # the curve's scale
        rt["demo_learned_return"] = demo_learned_return(fn, obs)
        rt["random_learned_return"] = float(common.random_returns(
            common.make_env_fn(args.env), getattr(args, "n_eval_curve", 20), 70_000 + seed,
            common.ENVS[args.env]["length"], state_reward=fn)[1].mean())
    return rt


def _retrain_progress(unit, args):
    """A retrain's progress lines (one JSON line on stdout per tenth of the run and per curve
    point; the workers share the parent's stdout, so a --jobs run's log says how far each is)."""
    vname, seed, _, j = unit
    total = int(args.retrain_steps)

    def say(point: dict) -> None:
        line = {"variant": vname, "seed": seed, "retrain": j, "progress": f"{point['steps'] / total:.0%}",
                "steps": point["steps"], "wall_s": round(point["wall_s"], 1)}
        line.update({k: round(v, 3) for k, v in point.items()
                     if k not in ("steps", "wall_s") and isinstance(v, float)})
        print(json.dumps(line), flush=True)
    return say


def demo_learned_return(fn, obs: np.ndarray) -> float:
    """The demonstrations' mean learned return ``sum_t g(s_t)`` (``obs``: their ``(n, L + 1, d)``
    observations; t < L, the states actions were taken in; what a retrain curve's
    ``learned_return`` is compared with). A reward over transitions (``fn.takes_next_obs``):
    ``sum_t f(s_t, s_t+1)``, none of them terminal (fixed-length episodes)."""
    n, length = obs.shape[0], obs.shape[1] - 1
    s, s_next = obs[:, :length].reshape(n * length, -1), obs[:, 1:].reshape(n * length, -1)
    g = common.learned_reward(fn, s, s_next, np.zeros(n * length)).reshape(n, length)
    return float(g.sum(axis=1).mean())


def _mean_retrain(rts: list) -> dict:
    """K retrainings of one reward (in retrain order j) as one score: the mean true return
    (``true_return``), the spread across the K PPO runs (``retrain_std``), each run's return
    (``per_retrain``) and whole record (``retrains``, what ``rescore --reuse`` takes back).
    Records reused from files that kept only the returns add no evaluation sd or wall time."""
    if len(rts) == 1:
        return rts[0]
    ret = np.asarray([r["true_return"] for r in rts])

    def mean_of(key):
        xs = [r[key] for r in rts if r.get(key) is not None]
        return float(np.mean(xs)) if xs else None

    return {"true_return": float(ret.mean()), "retrain_std": float(ret.std()),
            "per_retrain": [float(x) for x in ret], "true_return_std": mean_of("true_return_std"),
            "wall_s": mean_of("wall_s"), "steps": rts[0]["steps"], "n_retrains": len(rts), "retrains": list(rts),
            **({"demo_energy_distance": distance} if (distance := mean_of("demo_energy_distance")) is not None else {})}


#: What must match between a rescore and an earlier one whose retrains it reuses (besides the
#: saved rewards themselves, ``rescored_from``): the budget, and the protocol in its config
#: (airl_report.REUSE_CONFIG_KEYS).
REUSE_KEYS = ("retrain_steps", "reward_at", "reward_mean_of", "ensemble", "ensemble_groups")


def reusable_retrains(paths: Sequence, res: dict) -> dict:
    """``rescore --reuse A.json ...``: ``(variant, seed) -> {j: retrain record}`` from earlier
    rescores of the same saved rewards under the same protocol.  Retrain j of a reward is PPO
    seed ``seed + 1000 j`` and reproduces exactly, so a K = 3 rescore after a K = 1 one needs
    only j = 1, 2.  A K = 1 file gives its j = 0 record; a K > 1 file its ``retrains`` (older
    files: only the returns, ``per_retrain``).  The first file that has a j keeps it.  A file
    of other rewards or another protocol is refused, naming the file and the key."""
    out: dict = {}
    for p in paths:
        old = read_result(p)
        if old.get("rescored_from") != res["rescored_from"]:
            raise SystemExit(f"rescore --reuse {p}: it rescored {old.get('rescored_from')!r}, "
                             f"this rescore {res['rescored_from']!r} (not the same saved rewards)")
        diff = _first_difference(res, old, REUSE_KEYS, REUSE_CONFIG_KEYS)
        if diff:
            raise SystemExit(f"rescore --reuse {p}: {diff[0]} is {diff[2]!r}, this rescore's {diff[1]!r}")
        for vname, runs in old["variants"].items():
            for run in ([] if isinstance(runs, str) else runs):
                rt = run.get("retrain")
                if not rt:
                    continue
                if "retrains" in rt:
                    recs = rt["retrains"]
                elif "per_retrain" in rt:
                    recs = [{"true_return": x, "true_return_std": None, "wall_s": None, "steps": rt["steps"]}
                            for x in rt["per_retrain"]]
                else:
                    recs = [rt]
                slot = out.setdefault((vname, run["seed"]), {})
                for j, rec in enumerate(recs):
                    slot.setdefault(j, dict({k: v for k, v in rec.items() if k != "reused_from"}, reused_from=str(p)))
    return out


def rescore_suffix(args) -> str:
    """The protocol part of a rescore's file name: the recipe, its ``--retrain-ppo`` overrides,
    a discount other than the recipe's own (``_g0.999``: ``--retrain-gamma``) and ``_xK``."""
    g = args.retrain_gamma
    named_by_override = any(o.startswith("gamma=") for o in args.retrain_ppo)
    discount = f"_g{g:g}" if g is not None and g != _recipe_discount(args) and not named_by_override else ""
    shaped = "" if getattr(args, "retrain_reward", "g") == "g" else "_" + args.retrain_reward
    return (args.retrain_recipe + shaped + "".join("_" + o.replace("=", "") for o in args.retrain_ppo) + discount
            + (f"_x{args.retrain_seeds}" if args.retrain_seeds > 1 else ""))


#: What a rescore copies from the AIRL run of each reward into its own runs (the report's generator
#: and AIRL wall columns), beside the new retrains.
_AIRL_RUN_KEYS = ("generator_true_return", "airl_wall_s", "airl_env_steps")


def _airl_measured_at(run: dict, at, src_json, flag: str | None) -> dict:
    """What the AIRL run of one seed measured, to carry into a rescore of its reward: at the
    run's end, or (``at``: ``rescore --reward-at``) at the snapshot its generator curve recorded
    there: the generator's return, the env steps and the wall time up to that point (``flag``: the
    rescore option that asked for ``at``, named when the run has no snapshot there)."""
    if at is None:
        return {k: run[k] for k in _AIRL_RUN_KEYS if run.get(k) is not None}
    point = next((c for c in run.get("generator_curve", []) if c.get("milestone") == at), None)
    if point is None:
        have = sorted(c["milestone"] for c in run.get("generator_curve", []) if "milestone" in c)
        raise SystemExit(f"rescore {flag} {at}: seed {run['seed']} of {src_json.name} has no snapshot "
                         f"there (its snapshots: {have or 'none'})")
    return {"generator_true_return": point["generator_true_return"], "airl_env_steps": point["env_steps"],
            "airl_wall_s": point["airl_wall_s"]}


def _mean_of_points(points, at, src: dict) -> list | None:
    """``rescore --reward-mean-of``'s points, checked and sorted (None when not given): at least
    two distinct points, none past the run's end (its end: the final reward), not with --reward-at."""
    if not points:
        return None
    if at is not None:
        raise SystemExit("rescore: --reward-at and --reward-mean-of both given; one reward per rescore")
    pts = sorted(set(int(p) for p in points))
    if len(pts) < 2:
        raise SystemExit(f"rescore --reward-mean-of {points}: needs two or more distinct points "
                         "(one snapshot: --reward-at)")
    late = [p for p in pts if p > src["airl_steps"] or p <= 0]
    if late:
        raise SystemExit(f"rescore --reward-mean-of: {late} outside the run (1 to {src['airl_steps']} "
                         "generator steps; its end is its final reward)")
    return pts


def _ensemble_groups(k, seeds, args) -> list | None:
    """``rescore --ensemble K``'s groups: ``--seeds`` cut in order into groups of K (None when
    not given).  Each group's reward is the standardised mean of its K AIRL runs' rewards, and
    the group is named (and its PPO seeded) by its first seed.  Ours only; K >= 2 dividing the
    number of seeds."""
    if not k:
        return None
    k = int(k)
    if k < 2:
        raise SystemExit(f"rescore --ensemble {k}: needs two or more AIRL seeds per reward")
    if len(seeds) % k or len(set(seeds)) != len(seeds):
        raise SystemExit(f"rescore --ensemble {k}: --seeds {list(seeds)} are not distinct seeds in groups of {k}")
    if "imitation" not in args.skip:
        raise SystemExit("rescore --ensemble: ours' rewards only; add --skip imitation")
    return [list(seeds[i:i + k]) for i in range(0, len(seeds), k)]


def _ensemble_measured(members: list) -> dict:
    """What the AIRL runs of one ``--ensemble`` group measured: their generators' mean return
    (each member's kept), and the AIRL env steps and wall time of all K runs together (what the
    group's reward cost)."""
    out = {"ensemble_seeds": [m["seed"] for m in members]}
    gens = [m.get("generator_true_return") for m in members]
    if all(g is not None for g in gens):
        out.update(generator_true_return=float(np.mean(gens)), member_generator_true_return=gens)
    for key in ("airl_env_steps", "airl_wall_s"):
        xs = [m.get(key) for m in members]
        if all(x is not None for x in xs):
            out[key] = sum(xs)
    return out


def rescore(args, log=print) -> int:
    """Score the rewards a finished bench run saved again under a retrain protocol
    (``--retrain-recipe`` / ``--retrain-ppo`` / ``--retrain-steps``), all in this venv with the
    same code: ours (work folder ``ours_airl_seed*.safetensors``) and imitation's where its side
    exported them (``imitation_reward_seed*.npz``, checked against imitation's own outputs on
    load; ``--skip imitation`` leaves them out), with PPO on the true reward under the same
    protocol as the reference (``--skip true``).  Writes ``airl_<tag>_rescore_<recipe>_<steps>.json``
    next to the run's own results."""
    tag = args.env.replace("/", "_") + (f"_{args.tag}" if args.tag else "")
    work, src_json = Path(args.results) / f"airl_{tag}", Path(args.results) / f"airl_{tag}.json"
    if not src_json.exists():
        raise SystemExit(f"rescore: no results {src_json} (run the bench with --tag {args.tag!r} first)")
    src = json.loads(src_json.read_text())
    name, im_name = "ours: AIRL, g(s)", _imitation_variant(src)
    at = getattr(args, "reward_at", None)
    mean_of = _mean_of_points(getattr(args, "reward_mean_of", None), at, src)
    flag = "--reward-at" if at is not None else "--reward-mean-of" if mean_of else None
    groups = _ensemble_groups(getattr(args, "ensemble", None), args.seeds, args)
    if flag and im_name and "imitation" not in args.skip:
        raise SystemExit(f"rescore {flag}: only ours saves mid-run rewards (imitation's side "
                         "exports its final reward); add --skip imitation")
    def milestone(m):   # a point of the run -> its snapshot's milestone (its end: the final reward, None)
        return None if m == src["airl_steps"] else m

    # the point of the run whose generator the rescore reports: --reward-at's, or the last of --reward-mean-of's
    last = at if not mean_of else milestone(mean_of[-1])
    airl_measured = {}   # variant -> seed -> what the AIRL run itself measured, carried into the rescore's runs
    for vname in (name, im_name) if flag is None else (name,):   # ours only there (checked above)
        runs = src["variants"].get(vname, []) if vname else []
        airl_measured[vname] = {} if isinstance(runs, str) else {
            r["seed"]: _airl_measured_at(r, last, src_json, flag) for r in runs}
    rewards = {}   # (variant, seed) -> the saved reward files (several: the reward is their mean)
    if "ours_state" not in args.skip:
        rewards.update({(name, s): tuple(work / snapshot_name(s, milestone(m)) for m in mean_of)
                        if mean_of else (work / snapshot_name(s, at),) for s in args.seeds})
    if groups:   # --ensemble: one reward per group, the mean of all its members' files, named by its first seed
        members = {g[0]: [rewards.pop((name, s)) for s in g] for g in groups}
        rewards.update({(name, lead): tuple(p for files in ms for p in files) for lead, ms in members.items()})
        measured = airl_measured.get(name, {})
        missing_runs = sorted(s for g in groups for s in g if s not in measured)
        if missing_runs:
            raise SystemExit(f"rescore --ensemble: seeds {missing_runs} have no run in {src_json.name}")
        airl_measured[name] = {g[0]: _ensemble_measured([dict(measured[s], seed=s) for s in g]) for g in groups}
    if im_name and "imitation" not in args.skip:
        rewards.update({(im_name, s): (work / f"imitation_reward_seed{s}.npz",) for s in args.seeds})
    files = {(k, p) for k, paths in rewards.items() for p in paths}
    missing = sorted(str(p) for _, p in files if not p.exists())
    if missing:
        raise SystemExit(f"rescore: no saved reward for {', '.join(missing)} (runs before the bench saved them "
                         "cannot be rescored; --skip ours_state / imitation leaves a side out"
                         + (f"; {flag} needs a run whose --eval-at included each point, from 2026-12-18 on)"
                            if flag else ")"))
    _check_retrain_reward(args, [p for _, p in files])
    for _key, path in sorted(files):   # fail now, not after hours of retraining
        if path.suffix == ".npz":
            log(f"{path.name}: imitation's g(s) reloaded, relative error on its probe states "
                f"{common.load_mlp_reward(path)[1]['probe_rel_err']:.1e}")
        else:
            _reward_from_checkpoint(path, getattr(args, "retrain_reward", "g"))
    res = dict(src, retrain_steps=args.retrain_steps, seeds=args.seeds, variants={},
               rescored_from=str(src_json.relative_to(args.repo)),
               config=dict(src.get("config", {}), retrain_recipe=args.retrain_recipe,
                           retrain_ppo=args.retrain_ppo, retrain_gamma=args.retrain_gamma, n_eval=args.n_eval,
                           retrain_reward=getattr(args, "retrain_reward", "g"),
                           retrain_eval_at=args.retrain_eval_at or []))
    if at is not None:   # the reward of the run as it was at `at` generator steps: that is its AIRL budget
        res.update(reward_at=at, airl_steps=at, snapshot_of_airl_steps=src["airl_steps"])
    if mean_of:   # snapshots up to the last point: that is its AIRL budget
        res.update(reward_mean_of=mean_of, airl_steps=mean_of[-1], snapshot_of_airl_steps=src["airl_steps"])
    if groups:   # a reward per group of seeds; the table's seeds are the groups' first seeds
        res.update(ensemble=len(groups[0]), ensemble_groups=groups, seeds=[g[0] for g in groups])
    suffix = rescore_suffix(args) + ("" if at is None else f"_at{at}") + (
        "_mean" + "-".join(map(str, mean_of)) if mean_of else "") + (f"_ens{len(groups[0])}" if groups else "")
    out_path = (Path(args.out) if args.out
                else Path(args.results) / f"airl_{tag}_rescore_{suffix}_{args.retrain_steps}.json")
    rnd, exp = src["random_return"], src["expert_return"]
    log(f"rescore {src_json.name}: retrain {args.retrain_steps} steps, recipe {args.retrain_recipe} "
        f"{_retrain_recipe(args)} + {_retrain_ppo(args)} -> {out_path.name}")
    variants = sorted(rewards, key=lambda k: (k[0] != name, k[1]))
    variants += [] if "true" in args.skip else [("reference: PPO on the true reward (same retrain protocol)", s)
                                                for s in res["seeds"]]
    k = max(1, int(args.retrain_seeds))
    reuse = reusable_retrains(args.reuse, res) if args.reuse else {}
    if args.reuse:
        res["reused_from"] = [str(p) for p in args.reuse]
    done, units = {}, []
    for vname, seed in variants:
        for j in range(k):
            rec = reuse.get((vname, seed), {}).get(j)
            if rec is not None:
                done.setdefault((vname, seed), {})[j] = rec
            else:
                paths = rewards.get((vname, seed))
                units.append((vname, seed, None if paths is None else tuple(map(str, paths)), j))
    if args.reuse:
        log(f"reusing {sum(len(d) for d in done.values())} of {len(variants) * k} retrains "
            f"({', '.join(map(str, args.reuse))}); {len(units)} to run")

    def finish(vname, seed):
        rt = _mean_retrain([done[(vname, seed)][i] for i in range(k)])   # in retrain order
        run = {"seed": seed, "retrain": rt}
        if (vname, seed) in rewards:
            run.update(airl_measured.get(vname, {}).get(seed, {}))
        res["variants"].setdefault(vname, []).append(run)
        res["variants"][vname].sort(key=lambda r: r["seed"])
        atomic_write_text(out_path, json_dumps(res, indent=1))

    for vname, seed in variants:
        if len(done.get((vname, seed), {})) == k:
            finish(vname, seed)
    for (vname, seed, _path, j), rt in map_seeds(_retrain_unit, units, args.jobs, args):
        log(json.dumps({"variant": vname, "seed": seed, "retrain": j, "retrain_wall_s": round(rt["wall_s"], 1),
                        "retrain_norm": round(common.normalised(rt["true_return"], rnd, exp), 3)}
                       | ({"curve_norm": {c["steps"]: round(common.normalised(c["true_return"], rnd, exp), 3)
                                          for c in rt["curve"]}} if rt.get("curve") else {})))
        done.setdefault((vname, seed), {})[j] = rt
        if len(done[(vname, seed)]) == k:
            finish(vname, seed)
    print("\n" + report(res))
    return 0
