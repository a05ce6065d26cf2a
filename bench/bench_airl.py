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

This module holds the CLI, the demonstrations and the AIRL runs of both libraries; its parts:
bench/airl_ppo.py (the experts' PPO recipes, ``train-expert``, the retrain protocols),
bench/airl_rescore.py (``rescore``, ``diagnose``, ``export-net``), bench/airl_report.py (the
table, ``plot``, ``curves``, ``select``), bench/_airl_common.py (what both libraries' sides share).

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
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if __name__ == "__main__" and not __package__:   # `python bench/bench_airl.py`: import bench.* from the repo
    sys.path[0] = str(REPO)

from bench import _airl_common as common  # noqa: E402
from bench.airl_ppo import (  # noqa: E402
    RECIPES,
    RETRAIN_RECIPES,
    RETRAIN_REWARDS,
    _overrides,
    _retrain_ppo,
    _retrain_recipe,
    train_expert,
)
from bench.airl_report import (  # noqa: E402
    curves,
    label_variants,
    plot,
    pool_results,
    report,
    select,
)
from bench.airl_rescore import (  # noqa: E402
    _retrain_unit,
    diagnose,
    export_net,
    map_seeds,
    rescore,
    snapshot_name,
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
    from mce_irl_ros.learning.sb3.generator import load_policy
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


#: The settings every seals table in docs/benchmarks.md was measured with, for flags left unset
#: (4 generator episodes and 4 discriminator steps per round, no replay buffer, PPO lr 3e-4).
#: The learner's own gym defaults (learning.adversarial.config.TASK_DEFAULTS["gym"]: 8 steps,
#: 500 replay episodes) are the best configuration these benchmarks found, not their protocol.
SEALS_PROTOCOL = {"gen_episodes": 4, "disc_steps": 4, "replay_episodes": 0, "gen_lr": 3e-4}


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
    # Unset flags: the point mass takes the learner's own defaults; a seals env the protocol
    # every seals table was measured with (SEALS_PROTOCOL; the learner's gym defaults differ).
    from mce_irl_ros.learning.adversarial.config import TASK_DEFAULTS

    defaults = TASK_DEFAULTS["point_mass"] if args.env == "point_mass" else SEALS_PROTOCOL
    for key in SEALS_PROTOCOL:
        if getattr(args, key) is None:
            setattr(args, key, defaults[key])
    if args.quick:
        args.seeds, args.airl_steps, args.retrain_steps = args.seeds[:1], 16_000, 16_000
    log = lambda m: print(m, flush=True)  # noqa: E731

    args.retrain_gamma = _retrain_ppo(args)["gamma"]
    args.results, args.repo = RESULTS, REPO   # the folders bench/airl_rescore.py reads and writes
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
        from mce_irl_ros.learning.sb3.generator import load_policy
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
           "config": {k: v for k, v in vars(args).items() if k not in ("command", "resume_runs", "results", "repo")},
           "variants": {}}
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
