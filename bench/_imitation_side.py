"""The `imitation` side of bench/bench_core.py.  Runs ONLY inside .venv-imitation.

It imports the peer library (imitation 1.0.1 and its tabular-env package seals)
and calls it; nothing of it is copied here.  bench_core.py talks to this script
through files only: a job in JSON, MDPs and arrays in .npz (read with
allow_pickle=False), results in .npz / JSON.  No pickle anywhere.

    .venv-imitation/bin/python bench/_imitation_side.py JOB.json

Job tasks ("task" key):
  info      versions, BLAS / thread info                      -> job["out"] (JSON)
  gen       seals RandomTransitionEnv MDPs (imitation's own test MDPs)  -> one .npz per case
  agree     mce_partition_fh + mce_occupancy_measures per case           -> one .npz per case
  speed     time MCEIRL training-loop iterations on one MDP              -> job["out"] (JSON)
  converge  MCEIRL (Adam) iterations to a feature gap, per case          -> job["out"] (JSON)

Conventions of imitation 1.0.1 that the caller maps: state-only reward (S,);
V[t, s], Q[t, s, a], pi[t, s, a] for t < H with Q[H-1] = r; the occupancy D has
H+1 rows (t = 0..H) and Dcum = sum_{t=0}^{H} gamma^t D[t] (one row more than
ours).  RandomTransitionEnv stores T in float32; every job here renormalises it
in float64 and puts that array back on the env, so both libraries see the same
float64 T (and imitation's T @ V does not re-cast a float32 tensor every step).
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = os.environ.get("BENCH_THREADS", "1")

import numpy as np  # noqa: E402


def _torch():
    import torch as th
    th.set_num_threads(int(os.environ.get("BENCH_THREADS", "1")))
    return th


# ----------------------------------------------------------------- MDP files
def _env_from_npz(path):
    """A seals TabularModelPOMDP holding the float64 T of an exported MDP."""
    from seals import base_envs
    z = np.load(path, allow_pickle=False)
    S, A = int(z["n_states"]), int(z["n_actions"])
    T = np.zeros((S * A, S))
    indptr, indices, data = z["indptr"], z["indices"], z["data"]
    rows = np.repeat(np.arange(S * A), np.diff(indptr))
    T[rows, indices] = data
    env = base_envs.TabularModelPOMDP(
        transition_matrix=T.reshape(S, A, S),
        observation_matrix=np.array(z["obs"], dtype=np.float64),
        reward_matrix=np.array(z["reward"], dtype=np.float64),
        horizon=int(z["horizon"]),
        initial_state_dist=np.array(z["init"], dtype=np.float64),
    )
    return env


def task_gen(job):
    from seals.diagnostics import random_trans
    out = []
    for c in job["cases"]:
        t0 = time.perf_counter()
        env = random_trans.RandomTransitionEnv(
            n_states=c["n_states"], n_actions=c["n_actions"], branch_factor=c["branch_factor"],
            horizon=c["horizon"], random_obs=c["random_obs"],
            obs_dim=c.get("obs_dim") if c["random_obs"] else None, generator_seed=c["seed"])
        S, A = env.state_dim, env.action_dim
        T = env.transition_matrix.astype(np.float64).reshape(S * A, S)
        T /= T.sum(axis=1, keepdims=True)
        nz_rows, nz_cols = np.nonzero(T)
        indptr = np.concatenate([[0], np.cumsum(np.bincount(nz_rows, minlength=S * A))])
        init = np.asarray(env.initial_state_dist, dtype=np.float64)
        init = init / init.sum()
        obs = np.asarray(env.observation_matrix, dtype=np.float64)
        w = np.asarray(env.reward_weights, dtype=np.float64)
        idx = np.int32 if T.size < 2 ** 31 else np.int64
        np.savez(c["out"], n_states=S, n_actions=A, horizon=int(env.horizon), indptr=indptr.astype(idx),
                 indices=nz_cols.astype(idx), data=T[nz_rows, nz_cols], init=init, obs=obs,
                 reward_weights=w, reward=obs @ w, seed=c["seed"], branch_factor=c["branch_factor"])
        out.append({"out": c["out"], "seconds": time.perf_counter() - t0, "nnz": int(len(nz_cols))})
    return out


# ------------------------------------------------------------------ agreement
def task_agree(job):
    from imitation.algorithms import mce_irl
    res = []
    for c in job["cases"]:
        env = _env_from_npz(c["mdp"])
        r = np.array(env.reward_matrix, dtype=np.float64)
        g = float(c["gamma"])
        V, Q, pi = mce_irl.mce_partition_fh(env, reward=r, discount=g)
        D, Dcum = mce_irl.mce_occupancy_measures(env, pi=pi, discount=g)
        np.savez(c["out"], V=V, Q=Q, pi=pi, D=D, Dcum=Dcum)
        res.append(c["out"])
    return res


# ---------------------------------------------------------------------- speed
def _linear_reward_net(env, th, seed):
    """imitation's linear reward model on observations (its tests' make_reward_net), in float64."""
    from imitation.rewards import reward_nets
    th.manual_seed(seed)
    net = reward_nets.BasicRewardNet(env.observation_space, env.action_space, use_action=False,
                                     use_next_state=False, use_done=False, hid_sizes=[])
    return net.double()


def task_speed(job):
    th = _torch()
    from imitation.algorithms import mce_irl
    env = _env_from_npz(job["mdp"])
    g = float(job.get("gamma", 1.0))
    r_true = np.array(env.reward_matrix, dtype=np.float64)
    _, _, pi_E = mce_irl.mce_partition_fh(env, reward=r_true, discount=g)
    _, demo = mce_irl.mce_occupancy_measures(env, pi=pi_E, discount=g)
    net = _linear_reward_net(env, th, seed=0)
    algo = mce_irl.MCEIRL(demo, env, net, rng=np.random.default_rng(0), discount=g,
                          linf_eps=0.0, grad_l2_eps=0.0, log_interval=None)
    obs_th = th.as_tensor(env.observation_matrix, dtype=net.dtype)
    n = int(job["repeats"])
    it_times = []
    for _ in range(n + 1):            # the first is a warm-up, dropped
        t0 = time.perf_counter()
        algo._train_step(obs_th)     # one iteration of MCEIRL.train's loop
        it_times.append(time.perf_counter() - t0)
    it_times = it_times[1:]
    vi_t, occ_t = [], []
    for _ in range(int(job.get("component_repeats", 1))):
        r = net(obs_th, None, None, None).detach().numpy().reshape(-1)
        t0 = time.perf_counter()
        _, _, pi = mce_irl.mce_partition_fh(env, reward=r, discount=g)
        t1 = time.perf_counter()
        mce_irl.mce_occupancy_measures(env, pi=pi, discount=g)
        t2 = time.perf_counter()
        vi_t.append(t1 - t0)
        occ_t.append(t2 - t1)
    return {"iteration_s": it_times, "partition_fh_s": vi_t, "occupancy_s": occ_t,
            "dense_T_bytes": int(env.transition_matrix.nbytes),
            "T_dtype": str(env.transition_matrix.dtype)}


# ---------------------------------------------------------------- convergence
def task_converge(job):
    th = _torch()
    from imitation.algorithms import mce_irl
    out = []
    for c in job["cases"]:
        env = _env_from_npz(c["mdp"])
        g = float(c["gamma"])
        phi = np.array(env.observation_matrix, dtype=np.float64)
        r_true = np.array(env.reward_matrix, dtype=np.float64)
        # Expert occupancy built the way imitation's own tests do it.
        _, _, pi_E = mce_irl.mce_partition_fh(env, reward=r_true, discount=g)
        _, demo = mce_irl.mce_occupancy_measures(env, pi=pi_E, discount=g)
        mu_E = demo @ phi
        net = _linear_reward_net(env, th, seed=int(c.get("seed", 0)))
        algo = mce_irl.MCEIRL(demo, env, net, rng=np.random.default_rng(0), discount=g,
                              optimizer_kwargs={"lr": float(c.get("lr", 1e-2))},
                              linf_eps=0.0, grad_l2_eps=0.0, log_interval=None)
        obs_th = th.as_tensor(env.observation_matrix, dtype=net.dtype)
        tol, cap, tcap = float(c["gap_tol"]), int(c["max_iter"]), float(c["time_cap_s"])
        reached, best, gap, k = None, np.inf, np.inf, 0
        t0 = time.perf_counter()
        stop = "iteration cap"
        for k in range(cap + 1):
            # _train_step evaluates the current reward (k Adam updates so far), then updates it.
            _, visitations = algo._train_step(obs_th)
            gap = float(np.max(np.abs(visitations @ phi - mu_E)))
            best = min(best, gap)
            if gap <= tol:
                reached = k
                stop = "gap reached"
                break
            if time.perf_counter() - t0 > tcap:
                stop = "time cap"
                break
        out.append({"case": c.get("name"), "reached_at": reached, "iterations_run": k,
                    "final_gap": gap, "best_gap": best, "seconds": time.perf_counter() - t0,
                    "stop": stop})
    return out


# ----------------------------------------------------------------------- info
def task_info(job):
    import imitation
    import scipy
    import seals
    th = _torch()
    info = {"python": platform.python_version(), "imitation": imitation.__version__,
            "seals": getattr(seals, "__version__", "?"), "numpy": np.__version__,
            "scipy": scipy.__version__, "torch": th.__version__, "torch_threads": th.get_num_threads()}
    try:
        import gymnasium
        info["gymnasium"] = gymnasium.__version__
    except ImportError:  # pragma: no cover
        pass
    try:
        import threadpoolctl
        info["threadpools"] = [{k: d.get(k) for k in ("user_api", "internal_api", "num_threads", "version")}
                               for d in threadpoolctl.threadpool_info()]
    except ImportError:
        info["threadpools"] = None
    return info


TASKS = {"info": task_info, "gen": task_gen, "agree": task_agree, "speed": task_speed,
         "converge": task_converge}


def main(argv):
    with open(argv[1]) as f:
        job = json.load(f)
    result = TASKS[job["task"]](job)
    with open(job["result"], "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
