"""AIRL on continuous control: ours (core.adversarial.AIRL + core.generators_sb3.SB3Generator)
side by side with imitation 1.0.1's AIRL on the same env, the same demonstrations and the
same environment-step budget (docs/archive/benchmarks-log-2026.md, "AIRL on continuous control").

    .venv/bin/python -m bench.bench_airl                                  # point mass, 3 seeds
    .venv/bin/python -m bench.bench_airl --env seals/Swimmer-v1 --airl-steps 50000 --retrain-steps 50000
    .venv/bin/python -m bench.bench_airl --quick                          # 1 seed, small budget
    .venv/bin/python -m bench.bench_airl --jobs 3                         # the 3 seeds at once (3 processes)
    .venv/bin/python -m bench.bench_airl train-expert --env seals/Swimmer-v1 --steps 300000
    .venv/bin/python -m bench.bench_airl node-check --env seals/Swimmer-v1 --demos 4 --iterations 2 \
        --disc-steps 8 --replay-episodes 500 --expert bench/experts/seals_Swimmer-v1_ppo_mc_b32.safetensors
                                       # the learner node with its gymnasium defaults == this bench
    .venv/bin/python -m bench.bench_airl node-check --env seals/Hopper-v1 --demos 10 \
        --node-params config/learner_airl_hopper.yaml --reward-input-norm --replay-episodes 500 \
        --expert bench/experts/seals_Hopper-v1_ppo_modelcard.safetensors   # the Hopper file == this bench
    .venv/bin/python -m bench.bench_airl rescore --env seals/Hopper-v1 --tag T --seeds 0 1 2 \
        --retrain-recipe vecnorm --retrain-seeds 3 --jobs 2        # saved rewards retrained again
    .venv/bin/python -m bench.bench_airl rescore ... --retrain-seeds 5 --reuse R3.json   # runs only j = 3, 4
    .venv/bin/python -m bench.bench_airl rescore ... --retrain-eval-at 250000 500000 750000   # + curves
    .venv/bin/python -m bench.bench_airl rescore ... --reward-at 500000 --skip imitation   # ours' reward
                                             # as saved at that --eval-at point of the run (a snapshot)
    .venv/bin/python -m bench.bench_airl curves --report R.json --out F.png   # the retrain curves drawn
    .venv/bin/python -m bench.bench_airl export-net --env seals/Swimmer-v1 --tag T --seeds 24 25 26
                          # the saved rewards as reward-net files (reward_mean, learner reward_net:=)
    .venv/bin/python -m bench.bench_airl select --report R500k.json R750k.json   # per seed, the reward
                          # whose retrained policy is closest to the demonstrations' states (no true reward)
    .venv/bin/python -m bench.bench_airl --report A.json [B.json ...]  # the table; several: seeds pooled

Point-mass defaults (docs/archive/benchmarks-log-2026.md, "What changed"): 16 discriminator steps per
iteration / round for both libraries (``--disc-steps``), and for ours a buffer of the whole
run's past generator episodes in the discriminator's negative class (``--replay-episodes
1000``, share 0.5; core.adversarial.AIRL ``replay_episodes``).  seals envs keep 4 steps and
no buffer (their tables were measured so).

Per seed and library: AIRL for ``--airl-steps`` generator environment steps, then the score
of the learned reward: a fresh SB3 PPO trained from scratch on it for ``--retrain-steps``
(bench/_airl_common.retrain: the same protocol and hyper-parameters for every reward,
including the true reward as a reference), evaluated by the true return of 50 episodes,
normalised ``(score - random) / (expert - random)`` (random: uniform actions; expert: the
demonstrations' mean return).  Also: the AIRL generator's own normalised return, and (point
mass) the Pearson correlation of the learned g on the 12 x 12 grid with the true reward on
the cells the expert visits.  Wall times are of this shared 2-core machine (noisy).

Demonstrations come from an RL expert trained on the true reward (SB3 PPO through
core.generators_sb3, saved with save_policy; ``train-expert``):

* point mass: recorded through ROS -- simulator + demonstrator (``policy: sb3``) + recorder
  processes -> an MCAP bag -> read back with mce_irl_ros.io.bag, as the learner node does;
* seals MuJoCo envs: recorded through ROS the same way, with the simulator's gymnasium task
  (``task: <env>``, ``--demo-source ros``, the default), or the same rollouts written straight
  into a bag with mce_irl_ros.io.bag.BagWriter (``--demo-source bagwriter``; bit-identical
  transitions). Either bag is labelled with the env (custom_data ``mce_irl_ros.task``), so the
  learner node (``task: <env>``) learns from it too.

Both libraries get the same demonstrations as .npz (np.load(allow_pickle=False)).  imitation
runs in .venv-imitation (imitation 1.0.1 pins gymnasium~=0.29 / stable-baselines3~=2.2.1),
created here on first use, plus mujoco 2.3.7 (gymnasium 0.29's MuJoCo XML does not load in
mujoco >= 3) and imageio; bench/_imitation_airl_side.py is that side.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if __name__ == "__main__" and not __package__:   # `python bench/bench_airl.py`: import bench.* from the repo
    sys.path[0] = str(REPO)

from bench import _airl_common as common  # noqa: E402
from bench.airl_report import (  # noqa: E402
    REUSE_CONFIG_KEYS,
    _first_difference,
    _imitation_variant,
    curves,
    label_variants,
    plot,
    pool_results,
    report,
    select,
)
from bench.result_files import expand_paths, read_result  # noqa: E402
from mce_irl_ros.io.files import atomic_write_text, json_dumps  # noqa: E402

RESULTS = REPO / "bench" / "results"
IMIT_VENV = REPO / ".venv-imitation"
IMIT_PY = IMIT_VENV / "bin" / "python"
IMIT_SIDE = "bench._imitation_airl_side"   # run as a module from the repo root (PYTHONPATH=REPO)
IMIT_PINS = (["torch==2.13.0"], ["imitation==1.0.1", "seals==0.2.1"], ["mujoco==2.3.7", "imageio==2.38.2"])
POINT_MASS_EXPERT = REPO / "tests" / "data" / "point_mass_expert_ppo.safetensors"


def expert_path(env: str) -> Path:
    if env == "point_mass":
        return POINT_MASS_EXPERT
    return RESULTS / "experts" / (env.replace("/", "_") + "_ppo.safetensors")


# ----------------------------------------------------------------------------- experts
#: PPO hyper-parameters of the experts imitation released for its benchmarks, as their model
#: cards list them (rl-baselines3-zoo tuned values, seals/*-v0 cards; 1M steps each).  Both
#: cards normalise rewards (VecNormalize, norm_reward) and observations (a running-mean
#: features extractor); here: SB3Generator(normalize_reward, normalize_obs).  One change: a
#: rollout is two whole 1000-step episodes (2000 steps) instead of 2048 steps of one env, so
#: every episode is complete (no variable horizon).
MODEL_CARD_PPO = {
    "seals/Swimmer-v1": dict(gamma=0.999, batch_size=8, clip_range=0.1, ent_coef=5.167107294612664e-08,
                             gae_lambda=0.95, learning_rate=0.0001214437022727675, max_grad_norm=2.0,
                             n_epochs=20, vf_coef=0.6162112311062333, activation="Tanh"),
    "seals/Hopper-v1": dict(gamma=0.995, batch_size=512, clip_range=0.1, ent_coef=0.0010159833764878474,
                            gae_lambda=0.98, learning_rate=0.0003904770450788824, max_grad_norm=0.9,
                            n_epochs=20, vf_coef=0.20315938606555833, activation="ReLU"),
}

#: The rl-baselines3-zoo PPO entry for (gym) Swimmer-v3 as its model card lists it: SB3's
#: default PPO (lr 3e-4, batch 64, 10 epochs, clip 0.2) with gamma 0.9999 and normalised
#: observations (the card also adds a time feature; not here).  16x fewer gradient steps per
#: sample than the seals card's batch of 8, which takes ~1.5 h per 1M steps on these cores.
ZOO_PPO = {
    "seals/Swimmer-v1": dict(gamma=0.9999, batch_size=64, clip_range=0.2, ent_coef=0.0, gae_lambda=0.95,
                             learning_rate=3e-4, max_grad_norm=0.5, n_epochs=10, vf_coef=0.5, activation="Tanh",
                             normalize_reward=False),
}
RECIPES = {"model-card": MODEL_CARD_PPO, "zoo": ZOO_PPO}



def _recipe(env: str, recipe: str) -> dict:
    """The PPO settings of ``recipe`` for ``env``: PPO keyword arguments plus ``gamma``,
    ``n_envs``, ``episodes`` (per update), ``normalize_obs``, ``normalize_reward`` and
    optionally ``activation`` (a torch.nn name; nets (64, 64) then)."""
    if recipe == "default":
        pm = env == "point_mass"
        return dict(gamma=0.99 if pm else 0.999, learning_rate=1e-3 if pm else 3e-4, n_epochs=10,
                    batch_size=256, ent_coef=0.0, n_envs=8, episodes=16 if pm else 8,
                    normalize_obs=not pm, normalize_reward=False)
    if recipe not in RECIPES:
        raise SystemExit(f"unknown recipe {recipe!r} (default, {', '.join(RECIPES)})")
    if env not in RECIPES[recipe]:
        raise SystemExit(f"no {recipe} recipe for {env}; have {sorted(RECIPES[recipe])}")
    # two whole episodes per update, both normalisations unless the recipe says otherwise
    return dict(dict(n_envs=2, episodes=2, normalize_obs=True, normalize_reward=True), **RECIPES[recipe][env])


def train_expert(env: str, steps: int, out: Path, seed: int = 0, recipe: str = "default",
                 overrides: dict | None = None, log=print) -> dict:
    """SB3 PPO (tanh-squashed, core.generators_sb3) on the TRUE reward, saved with save_policy.

    ``recipe``: ``"default"`` (8 envs x 1 episode per update, batch 256, gamma 0.999) or
    ``"model-card"`` (MODEL_CARD_PPO: the hyper-parameters of imitation's released experts) or
    ``"zoo"`` (ZOO_PPO); ``overrides`` replace entries of a recipe (``--ppo batch_size=32``)."""
    import torch

    from mce_irl_ros.learning.generators_sb3 import SB3Generator, save_policy

    torch.set_num_threads(1)
    L = common.ENVS[env]["length"]
    kw = dict(_recipe(env, recipe), **(overrides or {}))
    n_envs, episodes, gamma = kw.pop("n_envs"), kw.pop("episodes"), kw.pop("gamma")
    norm_obs, norm_reward = kw.pop("normalize_obs"), kw.pop("normalize_reward")
    activation = kw.pop("activation", None)
    if activation is not None:
        kw["policy_kwargs"] = dict(activation_fn=getattr(torch.nn, activation),
                                   net_arch=dict(pi=[64, 64], vf=[64, 64]))
    gen = SB3Generator(common.make_env_fn(env), algo="ppo", length=L, n_envs=n_envs,
                       episodes_per_improve=episodes, discount=gamma, algo_kwargs=kw, seed=seed,
                       normalize_obs=norm_obs, normalize_reward=norm_reward)
    t0 = time.perf_counter()
    it = 0
    every = max(1, 20_000 // (L * episodes))
    best = -np.inf
    while gen.env_steps < steps:
        r = gen.sample(episodes)
        gen.improve(None)
        it += 1
        if it % every == 0:
            ret = float(r.info['env_reward'].sum(1).mean())
            best = max(best, ret)
            log(f"expert {env} ({recipe}): {gen.env_steps} steps, return {ret:.2f} (best {best:.2f}), "
                f"{time.perf_counter() - t0:.0f} s")
    ev = gen.evaluate(32)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_policy(out, gen, metadata={"trained_on": "true reward", "env_steps": gen.env_steps, "recipe": recipe,
                                    "eval_return": ev["mean"], "seed": seed,
                                    "train_wall_s": round(time.perf_counter() - t0, 1)})
    log(f"expert {env}: saved {out} (return {ev['mean']:.2f} +- {ev['std']:.2f}, "
        f"{time.perf_counter() - t0:.0f} s)")
    return ev


# ----------------------------------------------------------------------------- demonstrations
def _read_transition_bag(path: Path, state_dim=None) -> dict:
    """Transitions of a bag (every Transition topic, mce_irl_ros.io.bag.read_transitions), rows
    whose state, action or next state is not all finite dropped."""
    from mce_irl_ros.io.bag import read_transitions

    cols = read_transitions([path], finite=True, warn=True)   # warn: a salvaged bag says so, as before
    return cols.arrays("state", "action", "next_state", "episode_id", "step")


def record_point_mass_bag(bag: Path, episodes: int, seed: int, log=print) -> dict:
    """simulator + demonstrator(policy sb3) + recorder as ROS processes, to completion."""
    from mce_irl_ros.cli.launcher import ProcessGroup, ros_env

    env = ros_env(log_dir=tempfile.mkdtemp(prefix="bench_airl_ros_"))
    t0 = time.perf_counter()
    with ProcessGroup(env) as g:
        rec = g.start("recorder", {"output": str(bag), "stop_after_episodes": episodes,
                                   "topics": ["transition", "action", "observation", "episode_event",
                                              "evaluation/true_reward"]})
        if not rec.wait_for_line("recording", 60):
            raise RuntimeError("recorder did not start:\n" + rec.output)
        demo = g.start("demonstrator", {"policy": "sb3", "sb3_policy": str(POINT_MASS_EXPERT), "seed": seed,
                                        "executor": "single"})
        sim = g.start("simulator", {"num_episodes": episodes, "seed": seed, "wait_for_recorder": True,
                                    "executor": "single"})
        for p, t in ((sim, 600), (rec, 60)):
            if p.wait(timeout=t) != 0:
                raise RuntimeError(f"{p.name} failed:\n" + "\n".join(p.lines[-30:]))
        demo.stop()
    log(f"recorded {episodes} expert episodes through ROS into {bag} in {time.perf_counter() - t0:.1f} s")
    return _read_transition_bag(bag)


def record_seals_bag(env_name: str, bag: Path, episodes: int, seed: int, expert: Path | None = None,
                     log=print) -> dict:
    """simulator (``task: <env>``) + demonstrator (``policy: sb3``, the expert) + recorder as ROS
    processes, to completion: the seals demonstrations recorded the way a user records them.
    Episode e is reset with seed 10_000 + e and the expert samples with ``seed``, as in
    :func:`write_seals_bag` (which gives the same transitions without ROS)."""
    from mce_irl_ros.cli.launcher import ProcessGroup, ros_env

    expert = expert or expert_path(env_name)
    env = ros_env(log_dir=tempfile.mkdtemp(prefix="bench_airl_ros_"))
    t0 = time.perf_counter()
    with ProcessGroup(env) as g:
        # the recorder validates at the task's sizes (state_dim / action_dim 0: from task)
        rec = g.start("recorder", {"output": str(bag), "stop_after_episodes": episodes, "task": env_name,
                                   "topics": ["transition", "action", "observation", "episode_event",
                                              "evaluation/true_reward", "joint_states"]})
        if not rec.wait_for_line("recording", 60):
            raise RuntimeError("recorder did not start:\n" + rec.output)
        demo = g.start("demonstrator", {"task": env_name, "policy": "sb3", "sb3_policy": str(expert),
                                        "seed": seed, "executor": "single"})
        sim = g.start("simulator", {"task": env_name, "episode_length": 0, "num_episodes": episodes,
                                    "seed": 10_000, "wait_for_recorder": True, "executor": "single"})
        for p, t in ((sim, 1800), (rec, 60)):
            if p.wait(timeout=t) != 0:
                raise RuntimeError(f"{p.name} failed:\n" + "\n".join(p.lines[-30:]))
        demo.stop()
    log(f"recorded {episodes} expert episodes of {env_name} through ROS into {bag} in "
        f"{time.perf_counter() - t0:.1f} s")
    return _read_transition_bag(bag)


def write_seals_bag(env_name: str, bag: Path, episodes: int, seed: int, expert: Path | None = None,
                    log=print) -> dict:
    """The expert's rollouts straight into a bag (BagWriter, Transition messages), read back
    like any bag: ``--demo-source bagwriter``, the same transitions as :func:`record_seals_bag`
    without ROS."""
    from mce_irl_ros.io.bag import BagWriter
    from mce_irl_ros.learning.generators_sb3 import load_policy
    from mce_irl_ros.ros.conversions import transition_msg

    expert = load_policy(expert or expert_path(env_name), seed=seed)
    env = common.make_env_fn(env_name)()
    L = common.ENVS[env_name]["length"]
    t0 = time.perf_counter()
    k = 0
    custom = {"mce_irl_ros.task": env_name, "mce_irl_ros.source": "BagWriter (no simulator node)"}
    with BagWriter(bag, custom_data=custom) as w:
        for e in range(episodes):
            o, _ = env.reset(seed=10_000 + e)
            for t in range(L):
                a = np.clip(expert.act(o)[0], env.action_space.low, env.action_space.high)
                o2, r, term, trunc, _ = env.step(a.astype(np.float32))
                stamp = 1_000_000_000 + k * 1_000_000
                w.write("/transition", transition_msg(e, t, o, a, o2, truncated=trunc, stamp_ns=stamp,
                                                      state_dim=None), stamp)
                o, k = o2, k + 1
    log(f"wrote {episodes} expert episodes of {env_name} into {bag} with BagWriter in {time.perf_counter() - t0:.1f} s")
    return _read_transition_bag(bag)


def demos_from_arrays(arrays: dict, env_name: str, L: int):
    from mce_irl_ros.learning.adversarial_pipeline import rollouts_from_transitions

    roll, info = rollouts_from_transitions(arrays["state"], arrays["action"], arrays["next_state"],
                                           arrays["episode_id"], arrays["step"], L)
    return roll, info


def true_returns(roll, env_name: str) -> np.ndarray:
    """The demonstrations' true returns (evaluation only): point mass r(s_t) from the position;
    seals: replaying is not possible, so None (the caller uses the recorded rewards)."""
    if env_name == "point_mass":
        from mce_irl_ros.tasks.point_mass import default_task
        task = default_task()
        pos = roll.obs.numpy()[..., :2]
        return task.reward_at(pos).sum(axis=1)
    return None


# ----------------------------------------------------------------------------- imitation venv
def ensure_imitation(log=print) -> str:
    """'' if .venv-imitation works, else why not (it is created / completed here on first use)."""
    check = "import imitation.algorithms.adversarial.airl, seals, mujoco, imageio"
    if IMIT_PY.exists() and subprocess.run([str(IMIT_PY), "-c", check], capture_output=True).returncode == 0:
        return ""
    steps = [] if IMIT_PY.exists() else [["python3.11", "-m", "venv", str(IMIT_VENV)]]
    for pins in IMIT_PINS:
        steps.append([str(IMIT_PY), "-m", "pip", "install", "-q"] + pins)
    for cmd in steps:
        log("imitation venv: " + " ".join(cmd))
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            return f"`{' '.join(cmd)}` failed: {r.stderr[-500:]}"
    r = subprocess.run([str(IMIT_PY), "-c", check], capture_output=True, text=True)
    return "" if r.returncode == 0 else f"import fails: {r.stderr[-500:]}"


def run_imitation_side(job: dict, work: Path, jobs: int, log=print):
    """Run bench/_imitation_airl_side.py in .venv-imitation on ``job``'s seeds, split over up to
    ``jobs`` concurrent processes (one job file and one result file each).  Returns ``(why it
    failed or '', runs sorted by seed, the library versions imitation's side reported)``."""
    seeds = list(job["seeds"])
    n = max(1, min(jobs, len(seeds)))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = []
    for i in range(n):
        sub = dict(job, seeds=seeds[i::n])
        suffix = "" if n == 1 else f"_{i}"
        if n > 1:
            sub["out"] = str(work / f"imitation{suffix}.json")
            sub["log_dir"] = f"{job['log_dir']}{suffix}"
        jf = work / f"imitation_job{suffix}.json"
        atomic_write_text(jf, json_dumps(sub))
        # output to files, not pipes: a pipe nobody reads yet (the first process is waited for
        # first) fills with imitation's progress bars and stalls the other processes
        logs = (work / f"imitation{suffix}.stdout.log", work / f"imitation{suffix}.stderr.log")
        with open(logs[0], "w") as fo, open(logs[1], "w") as fe:
            procs.append((sub, logs, subprocess.Popen([str(IMIT_PY), "-m", IMIT_SIDE, str(jf)], env=env,
                                                      cwd=REPO, stdout=fo, stderr=fe)))
    failed, runs, versions = [], [], {}
    for sub, logs, proc in procs:
        proc.wait()
        out, err = (f.read_text(errors="replace") for f in logs)
        sys.stdout.write("".join(ln + "\n" for ln in out.splitlines() if ln.startswith("{")))
        if proc.returncode != 0:
            failed.append(f"seeds {sub['seeds']}: {err[-800:]}")
            log(err[-3000:])
            continue
        im = json.loads(Path(sub["out"]).read_text())
        runs += im["runs"]
        versions = im["versions"]
    return "; ".join(failed), sorted(runs, key=lambda r: r["seed"]), versions


# ----------------------------------------------------------------------------- our side
def ours_config(env_name: str, args, iterations: int, seed: int, reward_obs_indices=None):
    """Our AdversarialConfig for the bench's flags (one place: run_ours and node-check)."""
    from mce_irl_ros.learning import adversarial_pipeline as ap

    return ap.AdversarialConfig(iterations=iterations, gen_episodes=args.gen_episodes, n_envs=args.n_envs,
                                disc_steps=args.disc_steps, disc_batch_size=args.demo_batch_size,
                                disc_lr=args.disc_lr, gen_lr=args.gen_lr, hidden=tuple(args.hidden),
                                discount=args.discount, reward_obs_indices=reward_obs_indices, seed=seed,
                                normalize_obs=env_name != "point_mass",
                                replay_episodes=args.replay_episodes, replay_fraction=args.replay_fraction,
                                potential_penalty=args.potential_penalty, generator_reward=args.generator_reward,
                                reward_input_norm=args.reward_input_norm,
                                reward_obs_exclude=getattr(args, "reward_obs_exclude", None))


def node_check(args, expert: Path, log=print) -> int:
    """The learner node is the bench's AIRL: record ``--demos`` expert episodes of a seals env
    through ROS, learn ``--iterations`` from the bag with the learner node as a user runs it
    (``learner --params-file <--node-params> -p task:=<env>``: the file's values, else the node's
    defaults),
    learn the same iterations in-process with this bench's own path (its bag reader and
    :func:`ours_config` for the flags given), and compare the two reward nets parameter for
    parameter. Exit 0 if they are identical, 1 if not."""
    import torch

    from mce_irl_ros.cli.launcher import ros_env
    from mce_irl_ros.io.reward_nets import load_reward_net
    from mce_irl_ros.learning import adversarial_pipeline as ap

    if args.env == "point_mass":
        raise SystemExit("node-check: give a seals env (--env seals/Hopper-v1); the point mass's learner "
                         "node is checked in docs/archive/benchmarks-log-2026.md, 'The learner node, end to end'")
    torch.set_num_threads(1)
    L = common.ENVS[args.env]["length"]
    work = Path(tempfile.mkdtemp(prefix="bench_airl_node_check_"))
    bag = work / "expert_bag"
    arrays = record_seals_bag(args.env, bag, args.demos, seed=1, expert=expert, log=log)
    seed = args.seeds[0]
    cmd = [str(REPO / ".venv" / "bin" / "learner"), "--ros-args", "--params-file",
           str(REPO / args.node_params), "-p", f"task:={args.env}",
           "-p", f"bags:=['{bag}']", "-p", f"iterations:={args.iterations}", "-p", f"seed:={seed}",
           "-p", "exit_after_learning:=true", "-p", "log_every:=1"]
    log("learner node: " + " ".join(cmd[1:]))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=ros_env(log_dir=str(work / "ros_log")), capture_output=True, text=True,
                          timeout=7200)
    node_s = time.perf_counter() - t0
    out = proc.stdout + proc.stderr
    if proc.returncode != 0:
        log(out[-4000:])
        raise SystemExit(f"node-check: the learner node exited {proc.returncode}")
    for line in out.splitlines():
        if "iteration" in line or "learned" in line:
            log("  " + line.split("]: ", 1)[-1])
    node_net = load_reward_net(bag / "reward_model.net.safetensors")
    demos, _ = demos_from_arrays(arrays, args.env, L)
    t0 = time.perf_counter()
    run = ap.AdversarialRun("airl", demos, common.make_env_fn(args.env),
                            ours_config(args.env, args, args.iterations, seed), env_name=args.env)
    run.train()
    bench_s = time.perf_counter() - t0
    a, b = node_net.state_dict(), run.net.state_dict()
    diff = max(float((a[k] - b[k]).abs().max()) for k in b) if set(a) == set(b) else float("inf")
    same = diff == 0.0
    log(json.dumps({"env": args.env, "iterations": args.iterations, "env_steps": run.env_steps, "seed": seed,
                    "node_wall_s": round(node_s, 1), "bench_train_s": round(bench_s, 1),
                    "nets_identical": same, "max_abs_diff": diff}))
    return 0 if same else 1


def snapshot_name(seed: int, milestone: int | None = None) -> str:
    """The work-folder file of ours' saved AIRL run of ``seed``: at its end, or the snapshot
    taken when its generator passed ``milestone`` env steps (an ``--eval-at`` point)."""
    return f"ours_airl_seed{seed}" + (f"_at{milestone}" if milestone is not None else "") + ".safetensors"


def run_ours(env_name: str, demos, seed: int, args, reward_obs_indices, grid=None) -> dict:
    import torch

    from mce_irl_ros.learning import adversarial_pipeline as ap

    torch.set_num_threads(1)
    L = common.ENVS[env_name]["length"]
    iters = max(1, args.airl_steps // (args.gen_episodes * L))
    cfg = ours_config(env_name, args, iters, seed, reward_obs_indices)
    run = ap.AdversarialRun("airl", demos, common.make_env_fn(env_name), cfg, env_name=env_name)
    curve = []       # the generator's true return at env-step milestones of this one run
    wall0 = 0.0
    prior = getattr(args, "resume_runs", {}).get(seed)
    if prior is not None:   # --resume-from: continue the saved run of that tag (same demonstrations)
        run.load_checkpoint(prior["checkpoint"])
        curve = list(prior["run"].get("generator_curve", []))
        wall0 = float(prior["run"].get("airl_wall_s", 0.0))
        print(json.dumps({"seed": seed, "resumed_from": str(prior["checkpoint"]), "env_steps": run.env_steps,
                          "iteration": run.iteration}), flush=True)
    milestones = sorted(m for m in (getattr(args, "eval_at", None) or [])
                        if run.env_steps < m < args.airl_steps)

    def progress(it, last):
        while milestones and run.env_steps >= milestones[0]:
            m = milestones.pop(0)
            ev = run.generator.evaluate(getattr(args, "n_eval_curve", 20))["mean"]
            point = {"env_steps": run.env_steps, "generator_true_return": ev,
                     "airl_wall_s": wall0 + time.perf_counter() - t0}
            if getattr(args, "save_dir", None):   # the reward as it is here: `rescore --reward-at m` scores it
                snap = Path(args.save_dir) / snapshot_name(seed, m)
                run.save_checkpoint(snap)
                point.update(milestone=m, snapshot=snap.name)
            curve.append(point)
            print(json.dumps({"seed": seed, "env_steps": run.env_steps, "generator_true_return": round(ev, 2),
                              "airl_wall_s": round(point["airl_wall_s"], 1)}
                             | ({"snapshot": point["snapshot"]} if "snapshot" in point else {})), flush=True)

    t0 = time.perf_counter()
    run.train(progress=progress)
    wall = wall0 + time.perf_counter() - t0
    gen_ret = run.generator.evaluate(args.n_eval)["mean"]
    end = {"env_steps": run.env_steps, "generator_true_return": gen_ret, "airl_wall_s": wall}
    if curve and curve[-1]["env_steps"] == run.env_steps:   # a milestone crossed on the last iteration:
        # its snapshot stays named
        end.update({k: v for k, v in curve.pop().items() if k in ("milestone", "snapshot")})
    curve.append(end)
    if getattr(args, "save_dir", None):   # reward net + generator + history, to re-score the reward later (safetensors)
        run.save_checkpoint(Path(args.save_dir) / snapshot_name(seed))
    fn = run.reward_test_fn()
    rt = None if args.retrain_steps <= 0 else common.retrain(   # --retrain-steps 0: the generator only
        env_name, fn, args.retrain_steps, seed, n_eval=args.n_eval, ppo_kwargs=_retrain_ppo(args),
        recipe=_retrain_recipe(args))
    h = run.history
    acc = (np.asarray(h["disc_acc_expert"]) + np.asarray(h["disc_acc_gen"])) / 2
    out = {"seed": seed, "airl_wall_s": wall, "airl_env_steps": run.env_steps, "generator_true_return": gen_ret,
           "retrain": rt, "disc_acc_max": float(acc.max()), "disc_acc_last5": float(acc[-5:].mean()),
           "generator_curve": curve}
    if grid is not None:
        c = np.asarray(grid)
        x = np.concatenate([c, np.zeros((c.shape[0], demos.obs.shape[2] - 2))], axis=1)
        out["grid_g"] = [float(v) for v in fn(x)]
    return out


def _ours_seed(seed: int, env_name: str, arrays: dict, args, reward_obs_indices, grid) -> dict:
    """One seed of one of our variants, from the demonstrations' arrays (a ``--jobs`` worker's unit)."""
    demos, _ = demos_from_arrays(arrays, env_name, common.ENVS[env_name]["length"])
    return run_ours(env_name, demos, seed, args, reward_obs_indices, grid)


def _true_seed(seed: int, args) -> dict:
    """PPO retrained on the true reward, one seed (the reference row)."""
    return {"seed": seed, "retrain": _retrain_unit(("reference", seed, None, 0), args)}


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

    work = RESULTS / f"airl_{args.env.replace('/', '_')}_{args.tag}"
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
    work = RESULTS / f"airl_{tag}"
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
    out = RESULTS / (f"airl_{tag}_diagnose.json" if at is None else f"airl_{tag}_at{at}_diagnose.json")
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
    work, src_json = RESULTS / f"airl_{tag}", RESULTS / f"airl_{tag}.json"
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
               rescored_from=str(src_json.relative_to(REPO)),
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
    out_path = Path(args.out) if args.out else RESULTS / f"airl_{tag}_rescore_{suffix}_{args.retrain_steps}.json"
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


#: The fixed default retrain protocol (_airl_common.retrain: 8 envs x 250 steps per update,
#: batch 256, 10 epochs, lr 1e-3, GAE 0.95) plus VecNormalize of observations and rewards:
#: the one change that makes a reward's scale irrelevant to the retrained PPO.
RETRAIN_VECNORM = dict(n_envs=8, episodes=2, normalize_obs=True, normalize_reward=True, batch_size=256,
                       n_epochs=10, learning_rate=1e-3, gamma=0.99, gae_lambda=0.95, ent_coef=0.0)
#: RETRAIN_VECNORM with the learning rate decayed linearly from 1e-3 to 0 over the run
#: (rl-baselines3-zoo's ``lin_`` schedules): at a constant 1e-3 a policy can collapse in the
#: last updates of a run on the very reward it is trained on (docs/archive/benchmarks-log-2026.md, "Hopper: a
#: twice longer retrain"), so the score would measure PPO's luck, not the reward.
RETRAIN_VECNORM_LIN = dict(RETRAIN_VECNORM, learning_rate="lin_1e-3")
RETRAIN_RECIPES = {"vecnorm": RETRAIN_VECNORM, "vecnorm-lin": RETRAIN_VECNORM_LIN}
#: what ``rescore --retrain-reward`` retrains our AIRL rewards on (see _reward_from_checkpoint)
RETRAIN_REWARDS = ("g", "shaped")


def _retrain_recipe(args) -> dict | None:
    """The retrain PPO recipe (None: _airl_common.retrain's fixed default protocol)."""
    name = getattr(args, "retrain_recipe", "default")
    if name in RETRAIN_RECIPES:
        rec = RETRAIN_RECIPES[name]
        return dict(rec) if args.env != "point_mass" else dict(rec, episodes=16)
    return None if name == "default" else _recipe(args.env, name)


def _retrain_ppo(args) -> dict:
    """Keyword arguments of the retrain PPO on top of its recipe: the discount
    (``--retrain-gamma``; a recipe's own unless given) and ``--retrain-ppo`` overrides."""
    kw = _overrides(getattr(args, "retrain_ppo", []))
    gamma = args.retrain_gamma if args.retrain_gamma is not None else _recipe_discount(args)
    return dict(kw, gamma=kw.get("gamma", gamma))


def _recipe_discount(args) -> float:
    """The retrain recipe's own discount (0.99 for the fixed default protocol)."""
    return (_retrain_recipe(args) or {}).get("gamma", 0.99)


def _overrides(items) -> dict:
    """``["batch_size=32", "activation=Tanh"]`` -> ``{"batch_size": 32, "activation": "Tanh"}``
    (numbers parsed as int / float, never evaluated)."""
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--ppo {item!r}: expected KEY=VALUE")
        for cast in (int, float):
            try:
                out[key] = cast(val)
                break
            except ValueError:
                continue
        else:
            out[key] = {"true": True, "false": False}.get(val.lower(), val)
    return out


def main(argv=None) -> int:
    ap_ = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap_.add_argument("command", nargs="?", default="bench",
                     choices=("bench", "train-expert", "rescore", "diagnose", "node-check", "plot", "curves",
                              "select", "export-net"))
    ap_.add_argument("--env", default="point_mass", choices=sorted(common.ENVS))
    ap_.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap_.add_argument("--airl-steps", type=int, default=48_000)
    ap_.add_argument("--retrain-steps", type=int, default=48_000,
                     help="retraining PPO steps per learned reward (0: ours, score the generator only)")
    ap_.add_argument("--demos", type=int, default=30, help="expert episodes")
    ap_.add_argument("--gen-episodes", type=int, default=None,
                     help="generator episodes per iteration / round (point mass 16, else 4)")
    ap_.add_argument("--n-envs", type=int, default=8)
    ap_.add_argument("--disc-steps", type=int, default=None,
                     help="discriminator steps per iteration / round, both libraries (point mass 16, else 4)")
    ap_.add_argument("--demo-batch-size", type=int, default=512)
    ap_.add_argument("--disc-lr", type=float, default=1e-3)
    ap_.add_argument("--gen-lr", type=float, default=None)
    ap_.add_argument("--hidden", type=int, nargs="+", default=[32, 32])
    ap_.add_argument("--discount", type=float, default=0.99)
    ap_.add_argument("--n-eval", type=int, default=50)
    ap_.add_argument("--retrain-gamma", type=float, default=None,
                     help="discount of the retrained PPO (every variant, both libraries; default 0.99, "
                          "or the --retrain-recipe's)")
    ap_.add_argument("--retrain-recipe", default="default", choices=("default", *RETRAIN_RECIPES, *RECIPES),
                     help="PPO hyper-parameters of the retrained policy (every variant, both libraries): "
                          "default = the fixed protocol of _airl_common.retrain; vecnorm = the same plus "
                          "observation and reward normalisation; vecnorm-lin = vecnorm with the learning "
                          "rate decayed linearly from 1e-3 to 0 over the run; model-card = the experts' recipe "
                          "(with both normalisations)")
    ap_.add_argument("--retrain-reward", default="g", choices=RETRAIN_REWARDS,
                     help="rescore: what our rewards are retrained on: g = the state reward g(s) (AIRL's "
                          "reward_test, as imitation's; default); shaped = AIRL's whole f = g(s) + gamma h(s') "
                          "- h(s), g shaped by the potential it was learned with (ours only: imitation's saved "
                          "reward is g alone)")
    ap_.add_argument("--retrain-ppo", nargs="*", default=[], metavar="KEY=VALUE",
                     help="override entries of the retrain PPO (e.g. batch_size=32, as the Swimmer expert)")
    ap_.add_argument("--replay-episodes", type=int, default=None,
                     help="ours: past generator episodes kept for the discriminator's negative class "
                          "(point mass: 1000, i.e. the whole run; else 0)")
    ap_.add_argument("--replay-fraction", type=float, default=None,
                     help="ours: the buffer's share of the negative class (default 0.5 with a buffer)")
    ap_.add_argument("--potential-penalty", type=float, default=0.0, help="ours: lambda * mean(h^2)")
    ap_.add_argument("--reward-input-norm", action="store_true",
                     help="ours: g and h standardise their inputs by running statistics of the discriminator's "
                          "states (as imitation's RunningNorm does; raw inputs by default)")
    ap_.add_argument("--reward-obs-exclude", type=int, nargs="+", default=None, metavar="COL",
                     help="ours: observation columns g(s) does not see (e.g. 0, seals/Swimmer-v1's x "
                          "position; h still sees all)")
    ap_.add_argument("--generator-reward", default="f_minus_log_pi", choices=("f_minus_log_pi", "f"),
                     help="ours: what the generator is improved on (imitation's is f)")
    ap_.add_argument("--steps", type=int, default=200_000, help="train-expert: environment steps")
    ap_.add_argument("--iterations", type=int, default=3, help="node-check: AIRL iterations of both runs")
    ap_.add_argument("--node-params", default="config/learner_airl_seals.yaml", metavar="YAML",
                     help="node-check: the learner node's --params-file (its other values: the node's defaults)")
    ap_.add_argument("--recipe", default="default", choices=("default", *RECIPES),
                     help="train-expert: PPO hyper-parameters (model-card: those of imitation's released experts)")
    ap_.add_argument("--expert", default=None,
                     help="the expert policy file (train-expert: where to save it; default "
                          "bench/results/experts/<env>_ppo.safetensors)")
    ap_.add_argument("--ppo", nargs="*", default=[], metavar="KEY=VALUE",
                     help="train-expert (and a missing expert): override entries of the recipe (numbers or names)")
    ap_.add_argument("--demo-source", default="ros", choices=("ros", "bagwriter"),
                     help="seals envs: record the demonstrations through ROS (simulator task:=<env> + "
                          "demonstrator policy sb3 + recorder; default) or write the same rollouts "
                          "into the bag directly (BagWriter; same transitions, no ROS)")
    ap_.add_argument("--tag", default="", help="suffix of the work folder / results file (e.g. per expert)")
    ap_.add_argument("--eval-at", type=int, nargs="*", default=None, metavar="STEPS",
                     help="ours: also evaluate the AIRL generator at these generator env steps of the same run, "
                          "and save the reward there (ours_airl_seed<s>_at<STEPS>.safetensors, for rescore "
                          "--reward-at; default: every 500k below --airl-steps)")
    ap_.add_argument("--n-eval-curve", type=int, default=20,
                     help="episodes per --eval-at / --retrain-eval-at evaluation")
    ap_.add_argument("--retrain-eval-at", type=int, nargs="*", default=None, metavar="STEPS",
                     help="rescore: also evaluate each retrained PPO at these env steps of its run (true and "
                          "learned return; the run and its score stay the same; `curves` draws them)")
    ap_.add_argument("--imitation-config", default="bench", choices=("bench", "published"),
                     help="imitation's side: bench = the settings matched to ours (the flags above); published = "
                          "imitation's own tuned benchmark configuration for the env (bench/_imitation_airl_side.py "
                          "PUBLISHED: its PPO, discriminator and normalisation settings)")
    ap_.add_argument("--reward-at", type=int, default=None, metavar="STEPS",
                     help="rescore / diagnose: ours' reward as it was at this --eval-at point of the run "
                          "(the snapshot ours_airl_seed<s>_at<STEPS>.safetensors; ours only)")
    ap_.add_argument("--reward-mean-of", type=int, nargs="+", default=None, metavar="STEPS",
                     help="rescore: ours' reward as the mean of its snapshots at these --eval-at points (the "
                          "run's --airl-steps: its final reward), each standardised on the demonstrations' "
                          "states so that they weigh the same; ours only")
    ap_.add_argument("--ensemble", type=int, default=None, metavar="K",
                     help="rescore: cut --seeds in order into groups of K and retrain, per group, the "
                          "standardised mean of its K AIRL runs' rewards (at --reward-at / --reward-mean-of "
                          "or their ends); a group is named and its PPO seeded by its first seed; ours only")
    ap_.add_argument("--retrain-seeds", type=int, default=1, metavar="K",
                     help="rescore: retrain each saved reward K times (PPO seeds seed + 1000 j) and score "
                          "it by the mean (the retraining's own noise is large: docs/archive/benchmarks-log-2026.md)")
    ap_.add_argument("--reuse", nargs="+", default=[], metavar="RESCORE.json",
                     help="rescore: take the retrains these earlier rescores of the same saved rewards and "
                          "protocol already ran (retrain j of a reward reproduces exactly) and run only the rest")
    ap_.add_argument("--imitation-retrain-venv", default="ours", choices=("ours", "imitation"),
                     help="where imitation's learned reward is retrained: by the same code as ours in "
                          "this venv (its side exports g(s); the default since 2026-12-17), or in "
                          ".venv-imitation (older sb3 / gymnasium / mujoco: the tables before)")
    ap_.add_argument("--resume-from", default=None, metavar="TAG",
                     help="ours: continue each seed's saved AIRL run of the bench run tagged TAG (its "
                          "demonstrations, checkpoint and generator curve) up to --airl-steps in total")
    ap_.add_argument("--jobs", type=int, default=1,
                     help="run up to this many seeds at once, each in its own process (every variant, both "
                          "libraries; results are the same as one at a time, the wall times are not)")
    ap_.add_argument("--no-imitation", action="store_true")
    ap_.add_argument("--skip", nargs="*", default=[], help="variants to skip: ours_pos ours_state imitation true")
    ap_.add_argument("--quick", action="store_true", help="1 seed, 16k + 16k steps")
    ap_.add_argument("--out", default=None)
    ap_.add_argument("--select-at", type=int, default=None, metavar="STEPS",
                     help="select: compare the retrained policies' distances at this curve point "
                          "(--retrain-eval-at) instead of at the end of the retrain")
    ap_.add_argument("--pool", action="store_true",
                     help="plot: draw the --report files pooled into one panel (same env, budgets, protocol)")
    ap_.add_argument("--report", default=None, nargs="+",
                     help="print the table of a results JSON and exit; several JSONs of the same env, budgets "
                          "and retrain protocol (other seeds) are pooled into one table (plot: the JSONs to draw)")
    args = ap_.parse_args(argv)
    if args.report:   # a pattern no file matched: the names of docs/results' archives (bench/result_files.py)
        args.report = expand_paths(args.report)
    if args.command == "plot":
        return plot(args)
    if args.command == "curves":
        return curves(args)
    if args.command == "select":
        return select(args)
    if args.report:
        results = [label_variants(read_result(p)) for p in args.report]
        try:   # several: their seeds pooled into one table (same env, budgets, protocol)
            print(report(results[0] if len(results) == 1 else pool_results(results, args.report)))
        except ValueError as exc:
            raise SystemExit(f"--report: {exc}") from exc
        return 0
    L = common.ENVS[args.env]["length"]
    if args.gen_episodes is None:
        args.gen_episodes = 16 if args.env == "point_mass" else 4   # 4: every seals table's setting
    if args.disc_steps is None:
        args.disc_steps = 16 if args.env == "point_mass" else 4
    if args.replay_episodes is None:
        args.replay_episodes = 1000 if args.env == "point_mass" else 0
    if args.gen_lr is None:
        args.gen_lr = 1e-3 if args.env == "point_mass" else 3e-4
    if args.quick:
        args.seeds, args.airl_steps, args.retrain_steps = args.seeds[:1], 16_000, 16_000
    log = lambda m: print(m, flush=True)  # noqa: E731

    args.retrain_gamma = _retrain_ppo(args)["gamma"]
    expert = Path(args.expert) if args.expert else expert_path(args.env)
    if args.command == "rescore":
        return rescore(args, log)
    if args.retrain_reward != "g":
        raise SystemExit(f"--retrain-reward {args.retrain_reward} is a rescore option (a bench run retrains on g)")
    if args.command == "diagnose":
        return diagnose(args, log)
    if args.command == "node-check":
        return node_check(args, expert, log)
    if args.command == "export-net":
        return export_net(args, log)
    if args.command == "train-expert":
        train_expert(args.env, args.steps, expert, recipe=args.recipe, overrides=_overrides(args.ppo), log=log)
        return 0

    if args.retrain_steps <= 0:   # the generators only, and the saved rewards for `rescore`
        args.skip = sorted(set(args.skip) | {"true"})
    if args.reward_obs_exclude:      # a bad column is refused now, not after the demonstrations
        from mce_irl_ros.learning import adversarial_pipeline as ap
        env = common.make_env_fn(args.env)()
        try:
            ap.reward_columns(ours_config(args.env, args, 1, 0), int(np.prod(env.observation_space.shape)))
        except ValueError as exc:
            raise SystemExit(f"--reward-obs-exclude: {exc}") from None
        finally:
            env.close()
    tag = args.env.replace("/", "_") + ("_quick" if args.quick else "") + (f"_{args.tag}" if args.tag else "")
    work = RESULTS / f"airl_{tag}"
    work.mkdir(parents=True, exist_ok=True)
    args.save_dir = str(work)
    args.resume_runs = {}
    if args.resume_from:
        src_tag = args.env.replace("/", "_") + f"_{args.resume_from}"
        src = json.loads((RESULTS / f"airl_{src_tag}.json").read_text())
        runs = {r["seed"]: r for r in src["variants"].get("ours: AIRL, g(s)", []) if not isinstance(r, str)}
        for seed in args.seeds:
            ck = RESULTS / f"airl_{src_tag}" / snapshot_name(seed)
            if seed not in runs or not ck.exists():
                raise SystemExit(f"--resume-from {args.resume_from}: no saved run of seed {seed} ({ck})")
            args.resume_runs[seed] = {"checkpoint": ck, "run": runs[seed]}
        if not (work / "expert_bag").exists():   # the same demonstrations (the checkpoint checks them too)
            import shutil
            shutil.copytree(RESULTS / f"airl_{src_tag}" / "expert_bag", work / "expert_bag")
            if (RESULTS / f"airl_{src_tag}" / "expert_bag.source").exists():
                shutil.copy(RESULTS / f"airl_{src_tag}" / "expert_bag.source", work / "expert_bag.source")
    if args.eval_at is None:
        args.eval_at = list(range(500_000, args.airl_steps, 500_000))
    if not expert.exists():
        log(f"no expert for {args.env}: training one ({args.steps} steps, recipe {args.recipe})")
        train_expert(args.env, args.steps, expert, recipe=args.recipe, overrides=_overrides(args.ppo), log=log)

    # --- demonstrations: a bag, read back, exported as .npz for both sides
    # (how a bag was made is kept beside it, expert_bag.source: a re-used or copied bag keeps its label)
    bag, bag_source = work / "expert_bag", work / "expert_bag.source"
    if bag.exists():
        arrays = _read_transition_bag(bag)
        source = (bag_source.read_text().strip() if bag_source.exists()
                  else "a re-used bag (how it was made was not recorded)")
        log(f"re-using the demonstrations in {bag} ({source})")
    else:
        if args.env == "point_mass":
            arrays = record_point_mass_bag(bag, args.demos, seed=1, log=log)
        elif args.demo_source == "ros":
            arrays = record_seals_bag(args.env, bag, args.demos, seed=1, expert=expert, log=log)
        else:
            arrays = write_seals_bag(args.env, bag, args.demos, seed=1, expert=expert, log=log)
        source = ("simulator + demonstrator(policy sb3) + recorder -> bag"
                  if args.env == "point_mass" or args.demo_source == "ros"
                  else "expert rollouts -> BagWriter -> bag (no ROS)")
        bag_source.write_text(source + "\n")
    demos, dinfo = demos_from_arrays(arrays, args.env, L)
    npz = work / "demos.npz"
    obs_full = np.concatenate([demos.obs.numpy(), demos.next_obs.numpy()[:, -1:]], axis=1)
    env_fn = common.make_env_fn(args.env)
    ret = true_returns(demos, args.env)
    if ret is None:   # seals: the expert's true returns from fresh rollouts of the same policy
        from mce_irl_ros.learning.generators_sb3 import load_policy
        ex = load_policy(expert, seed=1)
        ret = common.rollout_returns(lambda o: ex.act(o), env_fn, min(args.demos, 20), 10_000, L)
    common.save_demos(npz, obs_full, demos.acts.numpy(), ret, args.env, source)
    expert_ret = float(np.mean(ret))
    random_ret = float(common.random_returns(env_fn, 50, 777, L).mean())
    log(f"{demos.n_episodes} demonstrations (expert return {expert_ret:.2f}); random return {random_ret:.2f}")

    grid, r_true, visited = None, None, None
    if args.env == "point_mass":
        from mce_irl_ros.tasks.grid import default_discretiser, true_reward_on_grid
        from mce_irl_ros.tasks.point_mass import default_task
        disc = default_discretiser()
        grid = disc.centres()
        r_true = true_reward_on_grid(default_task(), disc)
        visited = np.zeros(disc.n_states, bool)
        visited[disc.index(demos.obs.numpy().reshape(-1, demos.obs.shape[2])[:, :2])] = True

    res = {"env": args.env, "airl_steps": args.airl_steps, "retrain_steps": args.retrain_steps,
           "seeds": args.seeds, "n_demos": demos.n_episodes, "demo_source": source,
           "expert_return": expert_ret, "random_return": random_ret,
           "config": {k: v for k, v in vars(args).items() if k not in ("command", "resume_runs")}, "variants": {}}
    out_path = Path(args.out) if args.out else RESULTS / f"airl_{tag}.json"

    def save():
        atomic_write_text(out_path, json_dumps(res, indent=1))

    def add_corr(runs):
        if grid is None:
            return
        from mce_irl_ros.learning.adversarial_pipeline import grid_correlation
        for r in runs:
            if "grid_g" in r:
                r["grid_corr"] = grid_correlation(np.asarray(r["grid_g"]), r_true, visited)

    variants = []
    if args.env == "point_mass" and "ours_pos" not in args.skip:
        variants.append(("ours: AIRL, g(x, y)", (0, 1)))
    if "ours_state" not in args.skip:
        variants.append(("ours: AIRL, g(s)", None))
    for name, idx in variants:
        runs = []
        for seed, r in map_seeds(_ours_seed, args.seeds, args.jobs, args.env, arrays, args, idx, grid):
            runs.append(r)
            runs.sort(key=lambda x: x["seed"])
            add_corr([r])
            log(json.dumps({"variant": name, "seed": seed, "airl_wall_s": round(r["airl_wall_s"], 1),
                            "gen_norm": round(common.normalised(r["generator_true_return"], random_ret,
                                                                expert_ret), 3),
                            "retrain_norm": round(common.normalised(r["retrain"]["true_return"], random_ret,
                                                                    expert_ret), 3)
                            if r["retrain"] else None,
                            "corr": r.get("grid_corr")}))
            res["variants"][name] = runs
            save()

    if not args.no_imitation and "imitation" not in args.skip:
        why = ensure_imitation(log)
        name = "imitation 1.0.1: AIRL, g(s)" + (", its published config"
                                                if args.imitation_config == "published" else "")
        if why:
            res["variants"][name] = f"unavailable: {why}"
        else:
            retrain_here = args.imitation_retrain_venv == "ours"
            job = {"env": args.env, "demos": str(npz), "seeds": args.seeds, "airl_steps": args.airl_steps,
                   "retrain_steps": 0 if retrain_here else args.retrain_steps, "gen_episodes": args.gen_episodes,
                   "n_envs": args.n_envs,
                   "disc_steps": args.disc_steps, "demo_batch_size": args.demo_batch_size, "disc_lr": args.disc_lr,
                   "gen_lr": args.gen_lr, "hidden": args.hidden, "discount": args.discount, "n_eval": args.n_eval,
                   "retrain_gamma": _retrain_ppo(args)["gamma"], "retrain_recipe": _retrain_recipe(args),
                   "config": args.imitation_config, "reward_dir": str(work),
                   "out": str(work / "imitation.json"), "log_dir": str(work / "imitation_logs"),
                   "grid": None if grid is None else grid.tolist()}
            failed, runs, versions = run_imitation_side(job, work, args.jobs, log)
            if failed:
                res["variants"][name] = f"failed: {failed}"
            else:
                if retrain_here and args.retrain_steps > 0:   # its exported g(s), retrained by our code
                    units = [(name, r["seed"], r["reward_file"], 0) for r in runs]
                    by_seed = {r["seed"]: r for r in runs}
                    for (_, seed, _, _), rt in map_seeds(_retrain_unit, units, args.jobs, args):
                        by_seed[seed]["retrain"] = dict(rt, venv="project")
                        log(json.dumps({"variant": name, "seed": seed, "retrain_norm": round(
                            common.normalised(rt["true_return"], random_ret, expert_ret), 3)}))
                res["imitation_versions"] = versions
                add_corr(runs)
                res["variants"][name] = runs
        save()

    if "true" not in args.skip:
        runs = []
        for seed, r in map_seeds(_true_seed, args.seeds, args.jobs, args):
            runs.append(r)
            runs.sort(key=lambda x: x["seed"])
            log(json.dumps({"variant": "true reward", "seed": seed, "retrain_norm": round(
                common.normalised(r["retrain"]["true_return"], random_ret, expert_ret), 3)}))
        res["variants"]["reference: PPO on the true reward (same retrain protocol)"] = runs
        save()
    text = report(res)
    atomic_write_text(work / "table.md", text + "\n")
    print("\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
