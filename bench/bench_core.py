#!/usr/bin/env python
"""Issue #2: the ROS-free core (soft VI, occupancy measures, MCE IRL) side by side
with the peer library `imitation` 1.0.1 (`imitation.algorithms.mce_irl`).

    .venv/bin/python -m bench.bench_core            # full run (about 10 minutes)
    .venv/bin/python -m bench.bench_core --quick    # smaller sizes, about 2-3 minutes
    make bench                                      # python -m bench.run_all -> this script

Prints a machine summary and one table per item:
  1. agreement of soft VI (V, Q, policy) and occupancy with imitation's
     mce_partition_fh / mce_occupancy_measures on imitation's random MDPs
     (seals RandomTransitionEnv, as in imitation's own tests);
  2. time per MCE IRL iteration at S=2000, A=8, H=100: ours (dense and CSR input)
     vs one iteration of imitation's MCEIRL training loop;
  3. scale: S=100,000, A=8, 8 successors, H=100: one soft VI + occupancy pass,
     wall time, peak RSS (fresh subprocess), achieved vs measured memory bandwidth;
  4. convergence: iterations to a feature gap <= 1e-6 on a random-MDP suite:
     ours (Newton, L-BFGS) vs imitation's MCEIRL (Adam).

`imitation` pins gymnasium~=0.29 / stable-baselines3~=2.2.1, so it lives in its own
venv, .venv-imitation (gitignored), created here on first use (torch==2.13.0 first,
then imitation==1.0.1, which brings seals 0.2.1).  The two venvs exchange JSON jobs
and .npz arrays (np.load(allow_pickle=False)); bench/_imitation_side.py is the
imitation side.  Without that venv (--no-imitation, or no package index), our side
still runs and imitation's columns say why they are empty.

Everything runs on one core: OMP/MKL/OPENBLAS_NUM_THREADS=1 on both sides and
torch.set_num_threads(1) on imitation's (ours does not use torch here).  The machine
is shared and noisy: timings are medians of repeats, and ratios are what to read.
Results are also written to bench/results/core.json (gitignored).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse as sp  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

from mce_irl_ros.core import TabularMDP, mce_irl, occupancy_measures, soft_value_iteration  # noqa: E402
from mce_irl_ros.core.demonstrations import expert_visitation  # noqa: E402
from mce_irl_ros.core.mce_irl import LinearIRLObjective  # noqa: E402
from mce_irl_ros.io.files import atomic_write_text, json_dumps  # noqa: E402

IMIT_VENV = REPO / ".venv-imitation"
IMIT_PY = IMIT_VENV / "bin" / "python"
IMIT_SIDE = REPO / "bench" / "_imitation_side.py"
RESULTS = REPO / "bench" / "results"
IMIT_PINS = (["torch==2.13.0"], ["imitation==1.0.1", "seals==0.2.1"])
GAP_TOL = 1e-6


# --------------------------------------------------------------------- output
class Report:
    def __init__(self):
        self.tables = []

    def table(self, title, headers, rows, notes=()):
        cells = [[str(c) for c in r] for r in rows]
        widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
        line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
        print(f"\n### {title}\n")
        print(line(headers))
        print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
        for r in cells:
            print(line(r))
        prev_item = False
        for n in notes:
            item = n.startswith("- ")
            print(n if (item and prev_item) else f"\n{n}")
            prev_item = item
        sys.stdout.flush()
        self.tables.append({"title": title, "headers": list(headers), "rows": cells, "notes": list(notes)})


def fmt_t(s):
    if s is None or not np.isfinite(s):
        return "n/a"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1:
        return f"{s * 1e3:.1f} ms"
    return f"{s:.2f} s"


def fmt_e(x):
    return "n/a" if x is None else f"{x:.1e}"


def median(xs):
    return float(np.median(xs)) if len(xs) else float("nan")


# ------------------------------------------------------------ imitation venv
class Imitation:
    """Runs jobs in .venv-imitation; ``self.error`` says why it is unavailable."""

    def __init__(self, enabled: bool, workdir: Path):
        self.workdir = workdir
        self.error = None if enabled else "skipped (--no-imitation)"
        self.info = {}
        self._n = 0
        if enabled:
            self._ensure()

    @property
    def ok(self):
        return self.error is None

    def _works(self):
        if not IMIT_PY.exists():
            return False
        r = subprocess.run([str(IMIT_PY), "-c", "import imitation.algorithms.mce_irl, seals.diagnostics.random_trans"],
                           capture_output=True, text=True)
        return r.returncode == 0

    def _ensure(self):
        if self._works():
            return
        print(f"==> creating {IMIT_VENV.name} for the peer library (one-time, about 2 minutes)", flush=True)
        py = shutil.which("python3.11") or sys.executable
        steps = [[py, "-m", "venv", str(IMIT_VENV)]] if not IMIT_PY.exists() else []
        pip = [str(IMIT_PY), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
        steps += [pip + pins for pins in IMIT_PINS]   # torch first: an unpinned torch downloads GBs
        for cmd in steps:
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
                self.error = f"could not build {IMIT_VENV.name}: `{' '.join(cmd[-3:])}` failed: {' / '.join(tail)}"
                print("    " + self.error, flush=True)
                return
        if not self._works():
            self.error = f"{IMIT_VENV.name} was built but `import imitation` fails"

    def run(self, job: dict, timeout=None, background=False):
        """Run a job; returns its JSON result (or a Popen + result path when background)."""
        self._n += 1
        jpath = self.workdir / f"job{self._n}_{job['task']}.json"
        job = dict(job, result=str(self.workdir / f"job{self._n}_{job['task']}.result.json"))
        atomic_write_text(jpath, json_dumps(job))
        env = dict(os.environ, BENCH_THREADS="1", PYTHONWARNINGS="ignore")
        cmd = [str(IMIT_PY), str(IMIT_SIDE), str(jpath)]
        if background:
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            return proc, job["result"]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0:
            raise RuntimeError(f"imitation job {job['task']} failed:\n{r.stderr[-2000:]}")
        return json.loads(Path(job["result"]).read_text())

    @staticmethod
    def collect(handle):
        proc, result = handle
        out, err = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"imitation job failed:\n{err[-2000:]}")
        return json.loads(Path(result).read_text())


# ----------------------------------------------------------------- MDP helpers
def load_mdp(path, *, dense=False, horizon="file", discount=1.0):
    """Our TabularMDP (CSR or dense (S, A, S) input) from an exported .npz, plus its arrays."""
    z = np.load(path, allow_pickle=False)
    S, A = int(z["n_states"]), int(z["n_actions"])
    P = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=(S * A, S))
    H = int(z["horizon"]) if horizon == "file" else horizon
    T = P.toarray().reshape(S, A, S) if dense else P
    mdp = TabularMDP(T, z["init"], horizon=H, discount=discount, n_actions=A)
    return mdp, {"obs": np.array(z["obs"]), "reward": np.array(z["reward"]), "nnz": P.nnz}


def gen_csr(S, A, k, seed):
    """Random CSR T with exactly k distinct successors per (s, a), Dirichlet(1) probabilities."""
    rng = np.random.default_rng(seed)
    step = max(1, (S - 1) // k)
    inc = rng.integers(1, step + 1, size=(S * A, k))          # k distinct offsets, sum < S
    cols = (rng.integers(0, S, size=(S * A, 1)) + np.cumsum(inc, axis=1)) % S
    cols.sort(axis=1)
    p = rng.gamma(1.0, size=(S * A, k))
    p /= p.sum(axis=1, keepdims=True)
    idx = np.int32 if S < 2 ** 31 else np.int64
    P = sp.csr_matrix((p.ravel(), cols.ravel().astype(idx), np.arange(0, S * A * k + 1, k, dtype=idx)),
                      shape=(S * A, S))
    init = rng.gamma(1.0, size=S)
    return P, init / init.sum(), rng.standard_normal(S)


# ------------------------------------------------------------ machine summary
def machine_summary(rep: Report, imit: Imitation, args):
    cpu = "?"
    try:
        for ln in open("/proc/cpuinfo"):
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = int(open("/proc/meminfo").read().split("MemTotal:")[1].split()[0]) / 2 ** 20
    except (OSError, IndexError, ValueError):
        mem = float("nan")

    def blas(mod):
        try:
            import threadpoolctl  # optional
            pools = threadpoolctl.threadpool_info()
            return "; ".join(f"{p.get('internal_api')} {p.get('version')} ({p.get('num_threads')} threads)"
                             for p in pools)
        except ImportError:
            try:
                b = mod.show_config(mode="dicts")["Build Dependencies"]["blas"]
                return f"{b.get('name')} {b.get('version')} (threadpoolctl absent: build info)"
            except Exception:  # noqa: BLE001
                return "?"

    rows = [
        ["command", " ".join([Path(sys.executable).name, *sys.argv])],
        ["date (UTC)", datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M")],
        ["CPU", f"{cpu}; {os.cpu_count()} logical CPUs, affinity {len(os.sched_getaffinity(0))}; "
                f"load avg {' '.join(f'{x:.2f}' for x in os.getloadavg())}"],
        ["memory", f"{mem:.1f} GiB"],
        ["ours", f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"],
        ["ours: numpy BLAS", blas(np)],
        ["ours: scipy BLAS", blas(scipy)],
        ["ours: threads", "OMP/MKL/OPENBLAS_NUM_THREADS=" + os.environ["OPENBLAS_NUM_THREADS"]
                          + " (torch not used by these code paths)"],
    ]
    if imit.ok:
        try:
            i = imit.run({"task": "info"})
            imit.info = i
            rows.append(["imitation venv", f"imitation {i['imitation']}, seals {i['seals']}, gymnasium "
                         f"{i.get('gymnasium')}, numpy {i['numpy']}, scipy {i['scipy']}, torch {i['torch']}"])
            tp = i.get("threadpools")
            rows.append(["imitation: BLAS / threads",
                         ("; ".join(f"{p['internal_api']} {p['version']} ({p['num_threads']} threads)" for p in tp)
                          if tp else "threadpoolctl absent") + f"; torch threads {i['torch_threads']}"])
        except Exception as e:  # noqa: BLE001
            imit.error = f"info job failed: {e}"
    if not imit.ok:
        rows.append(["imitation", f"unavailable: {imit.error}"])
    rows.append(["mode", "quick" if args.quick else "full"])
    rep.table("Machine", ["item", "value"], rows)


# ----------------------------------------------------------------- 1 agreement
def item_agreement(rep: Report, imit: Imitation, args, work: Path):
    # (S, A, branch_factor, H, random_obs, obs_dim, seed) in the spirit of imitation's test_random_mdp
    cases = [(5, 3, 2, 10, False, None, 42), (12, 2, 1, 5, True, 16, 0), (16, 3, 2, 10, False, None, 1),
             (50, 4, 5, 30, True, 8, 2), (200, 8, 8, 50, False, None, 3)]
    if not args.quick:
        cases += [(500, 6, 10, 100, True, 16, 4)]
    gammas = [1.0, 0.9] if args.quick else [1.0, 0.99, 0.9]
    title = "1. Agreement with imitation (max abs difference; target <= 1e-8)"
    if not imit.ok:
        rep.table(title, ["result"], [[f"not run: imitation unavailable ({imit.error})"]])
        return
    gen = [{"out": str(work / f"agree_{i}.npz"), "n_states": S, "n_actions": A, "branch_factor": b, "horizon": H,
            "random_obs": ro, "obs_dim": d, "seed": sd} for i, (S, A, b, H, ro, d, sd) in enumerate(cases)]
    imit.run({"task": "gen", "cases": gen})
    jobs = [{"mdp": g["out"], "gamma": gm, "out": str(work / f"agree_{i}_g{gm}.npz")}
            for i, g in enumerate(gen) for gm in gammas]
    imit.run({"task": "agree", "cases": jobs})
    rows, worst = [], 0.0
    for j in jobs:
        theirs = np.load(j["out"], allow_pickle=False)
        diffs = {k: 0.0 for k in ("V", "Q", "pi", "D", "Dcum")}
        for dense in (True, False):
            mdp, arr = load_mdp(j["mdp"], dense=dense, discount=j["gamma"])
            H, g = mdp.horizon, mdp.discount
            res = soft_value_iteration(mdp, arr["reward"])
            occ = occupancy_measures(mdp, res.policy)
            # imitation's Dcum sums t = 0..H (H+1 rows); ours sums t < H: add the last row.
            dcum = occ.discounted + g ** H * occ.per_time[H]
            for k, a, b in (("V", res.V, theirs["V"]), ("Q", res.Q, theirs["Q"]), ("pi", res.policy, theirs["pi"]),
                            ("D", occ.per_time, theirs["D"]), ("Dcum", dcum, theirs["Dcum"])):
                diffs[k] = max(diffs[k], float(np.max(np.abs(a - b))))
        worst = max(worst, *diffs.values())
        rows.append([f"S={mdp.n_states} A={mdp.n_actions} H={H} nnz={arr['nnz']}", f"{g:g}",
                     f"{np.max(np.abs(theirs['V'])):.3g}"] + [fmt_e(diffs[k]) for k in ("V", "Q", "pi", "D", "Dcum")])
    rep.table(title, ["MDP (seals RandomTransitionEnv)", "gamma", "max abs V", "V", "Q", "policy", "D_t (H+1,S)",
                      "Dcum"], rows,
              [f"Worst difference over all cases and both our inputs (dense (S,A,S) and CSR): {worst:.1e} "
               f"({'meets' if worst <= 1e-8 else 'MISSES'} the 1e-8 target).",
               "Mapping: imitation's V[t,s], Q[t,s,a], pi[t,s,a] (t < H, Q[H-1] = r) are ours one to one; its "
               "occupancy D has H+1 rows = our per_time; its Dcum = sum_{t<=H} gamma^t D[t] = our discounted + "
               "gamma^H per_time[H]. Rewards are the env's own state rewards (obs @ reward_weights); T is the "
               "env's float32 matrix renormalised in float64 and given to both libraries."])


# -------------------------------------------------------------------- 2 speed
def _time_ours(mdp, phi, reward, repeats):
    """Median times of one MCE IRL iteration (value_and_grad at a fresh theta), and of VI / occupancy."""
    res = soft_value_iteration(mdp, reward)
    occ = occupancy_measures(mdp, res.policy)
    del res
    obj = LinearIRLObjective(mdp, phi, expert_visitation(mdp, occ))
    rng = np.random.default_rng(0)
    d = phi.shape[1]
    it_t, vi_t, occ_t = [], [], []
    for _ in range(repeats):
        theta = rng.standard_normal(d)
        gc.collect()
        t0 = time.perf_counter()
        obj.value_and_grad(theta)
        it_t.append(time.perf_counter() - t0)
        obj._cache = obj._cache_theta = None      # free the cached solution before the next one
        r = phi @ theta
        t0 = time.perf_counter()
        res = soft_value_iteration(mdp, r)
        t1 = time.perf_counter()
        occupancy_measures(mdp, res.policy)
        t2 = time.perf_counter()
        del res
        vi_t.append(t1 - t0)
        occ_t.append(t2 - t1)
    return median(it_t), median(vi_t), median(occ_t)


def item_speed(rep: Report, imit: Imitation, args, work: Path):
    S, A, H, d = 2000, 8, 100, 16
    reps_ours, reps_imit = (3, 1) if args.quick else (7, 3)
    title = f"2. Time per MCE IRL iteration, S={S}, A={A}, H={H}, gamma=1, d={d} features (target ratio >= 10x)"
    variants = [("random, <= 8 successors", 8)]
    if not args.quick:
        variants.append(("fully dense T (all S successors)", S))
    rows, notes = [], []
    for label, bf in variants:
        path = work / f"speed_b{bf}.npz"
        if imit.ok:
            imit.run({"task": "gen", "cases": [{"out": str(path), "n_states": S, "n_actions": A, "branch_factor": bf,
                                                "horizon": H, "random_obs": True, "obs_dim": d, "seed": 7}]})
        else:
            if bf != 8:
                continue
            P, init, _ = gen_csr(S, A, bf, 7)
            rng = np.random.default_rng(7)
            obs = rng.normal(0, 2, (S, d))
            np.savez(path, n_states=S, n_actions=A, horizon=H, indptr=P.indptr, indices=P.indices, data=P.data,
                     init=init, obs=obs, reward=obs @ rng.normal(size=d))
        theirs = None
        if imit.ok:
            theirs = imit.run({"task": "speed", "mdp": str(path), "repeats": reps_imit, "component_repeats": 1})
            t_imit = median(theirs["iteration_s"])
            rows.append([label, "imitation MCEIRL (dense (S,A,S) float64)", fmt_t(t_imit),
                         fmt_t(median(theirs["partition_fh_s"])), fmt_t(median(theirs["occupancy_s"])), "1x",
                         f"{len(theirs['iteration_s'])}"])
        else:
            t_imit = None
        for dense in (True, False):
            if dense is False and bf == S:
                continue    # a CSR copy of a fully dense T is not an input anyone would choose
            mdp, arr = load_mdp(path, dense=dense)
            t0 = time.perf_counter()
            soft_value_iteration(mdp, arr["reward"])       # first call: includes the one-time CSR copy of dense T
            first = time.perf_counter() - t0
            t_it, t_vi, t_occ = _time_ours(mdp, arr["obs"], arr["reward"], reps_ours)
            ratio = ("n/a" if not t_imit
                     else f"{t_imit / t_it:.0f}x" if t_imit / t_it >= 10 else f"{t_imit / t_it:.1f}x")
            kind = "ours, dense (S,A,S) input" if dense else "ours, CSR (S*A,S) input"
            rows.append([label, kind, fmt_t(t_it), fmt_t(t_vi), fmt_t(t_occ), ratio, f"{reps_ours}"])
            if dense and bf != S:
                notes.append(f"- first soft VI on the dense input ({label}): {fmt_t(first)}, including the one-time "
                             f"CSR copy of the {S * A * S * 8 / 1e6:.0f} MB tensor (kept with the MDP and reused).")
            del mdp
            gc.collect()
        if theirs:
            notes.append(f"- imitation's T for '{label}': {theirs['dense_T_bytes'] / 1e6:.0f} MB {theirs['T_dtype']}.")
    rep.table(title, ["MDP", "implementation", "per iteration (median)", "soft VI", "occupancy",
                      "speed-up vs imitation", "repeats"], rows,
              notes + ["One iteration = soft VI + occupancy + gradient. Ours: LinearIRLObjective.value_and_grad at a "
                       "new theta (soft VI, occupancy, feature expectations, gradient). imitation: one "
                       "MCEIRL._train_step, i.e. one pass of MCEIRL.train's loop (reward net forward, "
                       "mce_occupancy_measures -> mce_partition_fh, backward, Adam step); its soft VI / occupancy "
                       "columns time mce_partition_fh and mce_occupancy_measures(pi=...) alone. Dense input with few "
                       "non-zeros is planned through a CSR copy of T (made once per MDP): the speed-up on a sparse "
                       "random MDP comes from that; on a fully dense T both libraries are bound by streaming the "
                       "same 256 MB tensor per step."])


# -------------------------------------------------------------------- 3 scale
def _child_bandwidth(nbytes):
    n = nbytes // 8
    a = np.ones(n)
    b = np.empty_like(a)
    np.copyto(b, a)
    ts = []
    for _ in range(10):
        t0 = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t0)
    # STREAM convention: best of the repeats, read + write bytes counted.
    return {"bytes": n * 8, "copy_s": min(ts), "GBps": 2 * n * 8 / min(ts) / 1e9,
            "GBps_median": 2 * n * 8 / median(ts) / 1e9}


def _peak_rss_mb():
    """This process's peak RSS (VmHWM).  ru_maxrss is not used: Linux carries the parent's
    peak into a child spawned with vfork/posix_spawn, as subprocess does."""
    try:
        for ln in open("/proc/self/status"):
            if ln.startswith("VmHWM:"):
                return int(ln.split()[1]) / 2 ** 10
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 10


def _child_scale(S, A, k, H, passes, store_q):
    import mce_irl_ros.core.soft_vi as sv

    def cpu():
        u = resource.getrusage(resource.RUSAGE_SELF)
        return u.ru_utime, u.ru_stime

    t0 = time.perf_counter()
    P, init, r = gen_csr(S, A, k, seed=0)
    mdp = TabularMDP(P, init, horizon=H, discount=1.0, n_actions=A)
    del P
    sv._transition_ops(mdp)                      # what the first soft VI call would build
    build = time.perf_counter() - t0
    rss_mdp = _peak_rss_mb()
    vi_t, occ_t, user, sys_ = [], [], [], []
    for _ in range(passes):
        u0, s0 = cpu()
        t0 = time.perf_counter()
        res = soft_value_iteration(mdp, r, store_q=store_q)
        t1 = time.perf_counter()
        occ = occupancy_measures(mdp, res.policy)
        t2 = time.perf_counter()
        u1, s1 = cpu()
        vi_t.append(t1 - t0)
        occ_t.append(t2 - t1)
        user.append(u1 - u0)
        sys_.append(s1 - s0)
        assert abs(occ.per_time[H].sum() - 1) < 1e-9
        del res, occ
        gc.collect()
    return {"build_s": build, "vi_s": vi_t, "occ_s": occ_t, "user_s": user, "sys_s": sys_, "nnz": int(mdp.nnz),
            "idx_bytes": int(mdp.transition_matrix.indices.dtype.itemsize),
            "rss_after_mdp_MB": rss_mdp, "peak_rss_MB": _peak_rss_mb()}


def _child(kind, env=None, **kw):
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, "--child-args", json.dumps(kw)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **(env or {})))
    if r.returncode != 0:
        raise RuntimeError(f"child {kind} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def bytes_per_pass(S, A, nnz, H, ib, store_q):
    """Array traffic of one soft VI + occupancy pass, each array counted once per step it is used.

    backward step: CSR (data 8 + index ib per nnz, indptr), V gather (8 per nnz), r read,
    Q[t] write (store_q), policy[t] write, V[t] write;  forward step: policy[t] read,
    d_t read, (S, A) weights write + read, CSR again, scatter into d_{t+1} (8 per nnz),
    discounted (S, A) read + write.
    """
    SA = S * A
    csr = (8 + ib) * nnz + ib * (SA + 1)
    back = csr + 8 * nnz + 8 * S + (8 * SA if store_q else 0) + 8 * SA + 8 * S
    fwd = 8 * SA + 8 * S + 16 * SA + csr + 8 * nnz + 16 * SA
    return H * (back + fwd), {"CSR reads": 2 * H * csr, "gather/scatter": 2 * H * 8 * nnz,
                              "(S,A) arrays": H * ((8 * SA if store_q else 0) + 8 * SA + 8 * SA + 32 * SA),
                              "(S,) vectors": H * 24 * S}


def item_scale(rep: Report, imit: Imitation, args, work: Path):
    S = 20_000 if args.quick else 100_000
    A, k, H = 8, 8, 100
    passes = 3 if args.quick else 4
    load0 = os.getloadavg()[0]
    bw_big = _child("bandwidth", nbytes=2 ** 30)          # also warms this VM's memory for the next child
    bw_l3 = _child("bandwidth", nbytes=64 * 2 ** 20)
    rows = []
    results = {}
    keep = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(2 ** 40)}
    configs = [("store_q=True (default)", True, None), ("store_q=False", False, None),
               ("store_q=True, malloc keeps freed memory", True, keep)]
    for label, store_q, env in configs:
        c = _child("scale", env=env, S=S, A=A, k=k, H=H, passes=passes, store_q=store_q)
        results[label] = c
        tot = [v + o for v, o in zip(c["vi_s"], c["occ_s"])]
        warm = tot[1:]
        nb, _ = bytes_per_pass(S, A, c["nnz"], H, c["idx_bytes"], store_q)
        gbps = nb / median(warm) / 1e9
        cpu = [u + y for u, y in zip(c["user_s"], c["sys_s"])][1:]
        ok_t = median(warm) <= 3.0
        ok_c = median(cpu) <= 3.0
        ok_m = c["peak_rss_MB"] <= 2048
        rows.append([f"ours, CSR, {label}", fmt_t(median(warm)),
                     f"{fmt_t(median(c['vi_s'][1:]))} + {fmt_t(median(c['occ_s'][1:]))}",
                     f"{median(c['user_s'][1:]):.2f} / {median(c['sys_s'][1:]):.2f} / {median(cpu):.2f} s",
                     fmt_t(tot[0]),
                     f"{c['peak_rss_MB']:.0f} MB", f"{nb / 1e9:.1f} GB", f"{gbps:.1f} GB/s",
                     " / ".join("ok" if x else "MISS" for x in (ok_t, ok_c, ok_m))])
    dense_bytes = S * A * S * 8
    rows.append(["imitation (dense (S,A,S) float64)", "not run", "", "", "", f"needs {dense_bytes / 1e9:.0f} GB for T",
                 "", "", "MISS / MISS / MISS"])
    c = results[configs[0][0]]
    nb, parts = bytes_per_pass(S, A, c["nnz"], H, c["idx_bytes"], True)
    rep.table(f"3. Scale: S={S:,}, A={A}, {k} successors per (s,a) (nnz={c['nnz']:,}), H={H}, gamma=1: "
              "one soft VI + occupancy pass on one core (targets <= 3 s, <= 2 GB)",
              ["implementation", "pass (median of warm)", "soft VI + occupancy", "CPU user / sys / total",
               "first pass (cold)",
               "peak RSS (process)",
               "bytes moved (est.)", "achieved", "target: wall <= 3 s / CPU <= 3 s / RSS <= 2 GB"], rows,
              [f"- Measured copy bandwidth on this machine (numpy copyto, read+write bytes counted, one core, best "
               f"of 10 / median): {bw_big['GBps']:.1f} / {bw_big['GBps_median']:.1f} GB/s for a "
               f"{bw_big['bytes'] / 2 ** 30:.0f} GiB array, {bw_l3['GBps']:.1f} / {bw_l3['GBps_median']:.1f} GB/s "
               f"for {bw_l3['bytes'] / 2 ** 20:.0f} MiB (fits the L3 cache). The CSR matrix "
               f"({c['nnz'] * (8 + c['idx_bytes']) / 1e6:.0f} MB) is re-read every step and can stay in a large L3.",
               "- Bytes-moved model (each array counted once per step that uses it): "
               + ", ".join(f"{k2} {v / 1e9:.1f} GB" for k2, v in parts.items()) + f"; total {nb / 1e9:.1f} GB.",
               f"- Each configuration runs in a fresh subprocess: {passes} passes, the first reported as 'cold' "
               f"(it first-touches the fresh output arrays, {2 * H * S * A * 8 / 1e9:.2f} GB with Q), the median of "
               "the rest as the pass time. Peak RSS = VmHWM of that "
               f"process, MDP generation included (peak after building the MDP: {c['rss_after_mdp_MB']:.0f} MB). "
               "store_q=True keeps Q (H,S,A) as MCE IRL does by default; policy (H,S,A) is always kept.",
               "- 'CPU user / sys / total': the pass's own CPU time (getrusage; medians of the warm passes, so "
               "total need not be user + sys). Each pass returns fresh (H,S,A) arrays; "
               "glibc maps them anew, and on this VM (free-page reporting to the host) touching memory the guest "
               "has handed back costs up to ~2 us per 4 KiB page, which shows up as sys time and makes the wall "
               "time swing. The 'malloc keeps freed memory' row (MALLOC_MMAP_MAX_=0, MALLOC_TRIM_THRESHOLD_=2^40 "
               "in that process only) reuses the previous pass's pages: its wall time is the compute cost.",
               f"- 1-minute load average at the start / end of this item: {load0:.2f} / {os.getloadavg()[0]:.2f} "
               f"on {os.cpu_count()} CPUs (other tenants' work slows both wall and CPU time).",
               f"- imitation: mce_partition_fh needs env.transition_matrix as a dense (S,A,S) array: "
               f"{S}*{A}*{S}*8 bytes = {dense_bytes / 1e9:.0f} GB; not run."])


# -------------------------------------------------------------- 4 convergence
def item_convergence(rep: Report, imit: Imitation, args, work: Path):
    H = 20
    settings = [("finite H=20, gamma=1", H, 1.0), ("finite H=20, gamma=0.95", H, 0.95),
                ("infinite, gamma=0.9", None, 0.9)]
    if args.quick:
        groups = [(50, 4, "rand8", [0], [0]), (50, 4, "onehot", [0], [0]),
                  (200, 6, "rand8", [0], [0]), (200, 6, "onehot", [0], [0])]
        imit_cap, imit_tcap = 5000, {50: 10.0, 200: 10.0}
    else:
        # (S, A, features, our seeds, imitation seeds): imitation runs at its own pace on the other core,
        # so it gets fewer seeds where each of its runs hits the time cap.
        groups = [(50, 4, "rand8", [0, 1, 2], [0, 1]), (50, 4, "onehot", [0, 1, 2], [0, 1]),
                  (200, 6, "rand8", [0, 1, 2], [0]), (200, 6, "onehot", [0, 1, 2], [0]),
                  (1000, 8, "rand8", [0, 1, 2], [0]), (1000, 8, "onehot", [0], [])]
        imit_cap, imit_tcap = 5000, {50: 60.0, 200: 45.0, 1000: 20.0}
    cases = []
    for S, A, feat, seeds, iseeds in groups:
        for seed in seeds:
            cases.append({"S": S, "A": A, "feat": feat, "seed": seed, "imit": seed in iseeds,
                          "path": str(work / f"conv_S{S}_{feat}_s{seed}.npz")})
    gen = [{"out": c["path"], "n_states": c["S"], "n_actions": c["A"], "branch_factor": min(8, c["S"]), "horizon": H,
            "random_obs": c["feat"] == "rand8", "obs_dim": 8 if c["feat"] == "rand8" else None, "seed": 100 + c["seed"]}
           for c in cases]
    if imit.ok:
        imit.run({"task": "gen", "cases": gen})
    else:
        for g in gen:
            S, A = g["n_states"], g["n_actions"]
            P, init, _ = gen_csr(S, A, min(8, S), g["seed"])
            rng = np.random.default_rng(g["seed"])
            obs = rng.normal(0, 2, (S, 8)) if g["random_obs"] else np.eye(S)
            np.savez(g["out"], n_states=S, n_actions=A, horizon=H, indptr=P.indptr, indices=P.indices, data=P.data,
                     init=init, obs=obs, reward=obs @ rng.normal(size=obs.shape[1]))
    # imitation runs in the background on the other core while ours runs (iteration counts do not depend on timing)
    handle = None
    if imit.ok:
        jobs = [{"mdp": c["path"], "gamma": g, "gap_tol": GAP_TOL, "max_iter": imit_cap,
                 "time_cap_s": imit_tcap[c["S"]], "lr": 1e-2, "seed": c["seed"], "name": f"{c['path']}|{g}"}
                for c in cases if c["imit"] for _, h, g in settings if h is not None]
        handle = imit.run({"task": "converge", "cases": jobs}, background=True)
    ours = {}
    for c in cases:
        for sname, h, g in settings:
            mdp, arr = load_mdp(c["path"], horizon=h, discount=g)
            res = soft_value_iteration(mdp, arr["reward"])
            occ = occupancy_measures(mdp, res.policy)
            for method in ("newton", "lbfgs"):
                t0 = time.perf_counter()
                out = mce_irl(mdp, arr["obs"], occ, method=method, gap_tol=GAP_TOL)
                ours[(c["path"], sname, method)] = {
                    "iters": out.iterations, "passes": out.history["planning_passes"][-1], "ok": out.converged,
                    "gap": out.feature_gap, "s": time.perf_counter() - t0}
    theirs = {}
    if handle is not None:
        try:
            for r in Imitation.collect(handle):
                path, g = r["case"].split("|")
                theirs[(path, float(g))] = r
        except Exception as e:  # noqa: BLE001
            imit.error = f"converge job failed: {e}"
    rows = []
    worst = {"newton": 0, "lbfgs": 0}
    for S, A, feat, _seeds, iseeds in groups:
        cs = [c for c in cases if c["S"] == S and c["feat"] == feat]
        d = 8 if feat == "rand8" else S
        for sname, h, g in settings:
            cell, secs = {}, []
            for method in ("newton", "lbfgs"):
                rs = [ours[(c["path"], sname, method)] for c in cs]
                its = [r["iters"] for r in rs]
                fails = sum(not r["ok"] for r in rs)
                worst[method] = max(worst[method], max(its) if not fails else 10 ** 9)
                cell[method] = (f"{int(np.median(its))} [{min(its)}-{max(its)}] / "
                                f"{int(np.median([r['passes'] for r in rs]))}"
                                + (f" ({fails} not reached)" if fails else ""))
                secs.append(fmt_t(median([r["s"] for r in rs])))
            if h is None:
                im = "n/a (finite horizon only)"
            elif not imit.ok:
                im = f"n/a ({imit.error})"
            elif not iseeds:
                im = "not run (time)"
            else:
                parts = []
                for c in cs:
                    r = theirs.get((c["path"], g)) if c["imit"] else None
                    if r is None:
                        continue
                    parts.append(f"{r['reached_at']}" if r["reached_at"] is not None else
                                 f"not reached ({r['iterations_run']} it, {r['stop']}; best gap {r['best_gap']:.0e})")
                im = "; ".join(parts) if parts else "n/a"
            rows.append([f"S={S} A={A} {'d=8 random' if feat == 'rand8' else f'one-hot d={d}'}", sname, len(cs),
                         cell["newton"], cell["lbfgs"], " / ".join(secs), im])
    verdict = "; ".join(f"{m} worst {w if w < 10 ** 9 else 'not reached'} ({'meets' if w <= 50 else 'MISSES'} <= 50)"
                        for m, w in worst.items())
    rep.table(f"4. Convergence: iterations to feature gap <= {GAP_TOL:g} (target <= 50 for ours)",
              ["MDP (" + ("seals RandomTransitionEnv" if imit.ok else "bench generator") + ")", "setting", "seeds",
               "ours newton: it median [min-max] / passes",
               "ours lbfgs: it median [min-max] / passes", "ours wall newton / lbfgs",
               "imitation MCEIRL (Adam lr=1e-2): it to gap, per seed"],
              rows,
              [f"- Ours: {verdict}. 'passes' = soft-VI evaluations incl. Hessian-vector passes (Newton) and "
               "line-search trials (L-BFGS); imitation does one pass per iteration.",
               f"- imitation: cap {imit_cap} iterations or a wall-time cap per run ("
               + ", ".join(f"S={k}: {v:g} s" for k, v in imit_tcap.items())
               + "; fewer seeds than ours where runs hit the cap; the wall-time cap makes 'not reached' depend on the "
               "machine's load); a linear reward net on the observations (BasicRewardNet, hid_sizes=[], as in "
               "imitation's tests) cast to float64, default Adam lr=1e-2, driven by MCEIRL._train_step (the body of "
               "MCEIRL.train) so the feature gap can be checked every iteration; expert occupancy from "
               "mce_partition_fh + mce_occupancy_measures as in its tests; its gap is over its own H+1-row occupancy. "
               "It ran in a background process on the other core while ours ran.",
               "- Expert = the soft-optimal occupancy of the env's true reward (realisable); features = the env's "
               "observations (random N(0,2) d=8, or one-hot). Ours starts at theta=0, imitation at its net's "
               "seeded random init. imitation supports finite horizons only. With gamma<1, MCEIRL plans with "
               "mce_partition_fh's default discount=1.0 (mce_occupancy_measures(reward=...) does not pass it on) "
               "while discounting the occupancy, so it fits a slightly different model than the expert's."])


# ----------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes and fewer repeats (about 2-3 minutes)")
    ap.add_argument("--no-imitation", action="store_true", help="our side only; do not build .venv-imitation")
    ap.add_argument("--items", default="1,2,3,4", help="comma-separated subset of items to run")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--child-args", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kw = json.loads(args.child_args)
        out = {"bandwidth": _child_bandwidth, "scale": _child_scale}[args.child](**kw)
        print(json.dumps(out))
        return 0
    t_start = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="bench_core_"))
    rep = Report()
    try:
        imit = Imitation(not args.no_imitation, work)
        machine_summary(rep, imit, args)
        items = {"1": item_agreement, "2": item_speed, "3": item_scale, "4": item_convergence}
        for key in args.items.split(","):
            t0 = time.perf_counter()
            items[key.strip()](rep, imit, args, work)
            print(f"\n(item {key} took {time.perf_counter() - t0:.0f} s)", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    total = time.perf_counter() - t_start
    print(f"\nTotal wall time {total:.0f} s.")
    RESULTS.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS / ("core_quick.json" if args.quick else "core.json"),
                      json_dumps({"tables": rep.tables, "wall_s": total}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
