#!/usr/bin/env python
"""Soft value iteration + occupancy at scale (issue #34): the numba kernel against the
numpy/scipy path and a plain scipy CSR reference, with the memory-bandwidth floor.

    .venv/bin/python bench/bench_kernel.py                 # S = 10k, 100k, 1M (1M once), fit at 100k
    .venv/bin/python bench/bench_kernel.py --quick         # S = 10k, 50k, one repeat, no fit
    .venv/bin/python bench/bench_kernel.py --sizes 100000 --repeats 5 --fit 100000 1000000
    .venv/bin/python bench/bench_kernel.py --interleave 100000 --ivariants kernel1 kernelN plain
    .venv/bin/python bench/bench_kernel.py --scaling       # copy + random gathers, 1..all threads

Problem: ``random_mdp`` with A = 8, 8 successors per (s, a), H = 100, gamma = 1, a
Gaussian state reward.  One *pass* = one finite-horizon soft value iteration plus one
occupancy pass (what one MCE IRL gradient costs).  Each (size, variant) runs in a fresh
child process so that its peak RSS (VmHWM) is its own.  Variants:

* ``kernel 1T`` / ``kernel allT``: ``engine="numba", store="lazy"`` with 1 / all threads:
  V (H, S) is the only table; the forward kernel recomputes pi_t from V;
* ``numpy``: today's reference path, ``engine="numpy"`` (``store="dense"`` where the
  (H, S, A) policy and Q fit in memory, else ``store="lazy"``);
* ``plain scipy``: written here: ``Q = r + P @ V`` with scipy CSR, log-sum-exp in numpy,
  the (H, S, A) policy stored, the forward pass through a transposed CSR copy.

Floor = bytes that must stream per pass / copy bandwidth measured in this run (numpy
copyto on 512 MiB, read + write counted, best of 5, one core): T twice per step (data,
indices, indptr) plus V written and read and the occupancy read and written, per step.
Timings are min and median over ``--repeats`` passes after one warm-up pass (the first
call also loads the numba cache; the compile time with an empty cache is measured
separately at S = 10k).  The fit: ``mce_irl(method="lbfgs", gap_tol=1e-6)`` from theta = 0
on 8 state features, the demonstrations being the exact occupancy of the soft-optimal
policy for a random theta; it reports iterations, passes and wall time.  The float32
mode (float32 T, V and occupancy, float64 accumulators) is timed and compared with
float64 at the largest S below 1M.

Results go to bench/results/kernel.json (kernel_quick.json with --quick).  Timings only;
nothing is asserted.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

A, K, H = 8, 8, 100


def _status(key):
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith(key + ":"):
                return int(ln.split()[1]) / 2**10
    return float("nan")


def _build(S, seed=0, n_features=None):
    from mce_irl_ros.core.envs import random_mdp
    task = random_mdp(n_states=S, n_actions=A, branching=K, horizon=H, discount=1.0, sparse=True,
                      seed=seed, n_features=n_features)
    gc.collect()
    return task


def bytes_floor(S, nnz, ib=4):
    csr = (8 + ib) * nnz + ib * (S * A + 1)
    return H * (2 * csr + 2 * 8 * S + 2 * 8 * S)


def bytes_kernel(S, nnz, ib=4):
    """What the fused kernels read/write per pass (V[t+1] gathers counted once per step)."""
    csr = (8 + ib) * nnz + ib * (S * A + 1)
    back = csr + 8 * S * A + 8 * S + 8 * S
    fwd = csr + 8 * S * A + 3 * 8 * S + 8 * S + 16 * S * A
    return H * (back + fwd)


def bandwidth(nbytes=512 * 2**20):
    a = np.ones(nbytes // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t0)
    return 2 * a.nbytes / min(ts) / 1e9


def gather_time(S, nnz, reps=3):
    """Seconds of one random gather of ``nnz`` float64 from an (S,) vector (numpy take, int32
    uniform indices like random_mdp's successors), best of ``reps``: a pass needs 3 H of them
    (backward gather, forward gather, forward scatter) whatever the streamed bytes."""
    rng = np.random.default_rng(0)
    idx = rng.integers(0, S, size=nnz, dtype=np.int32)
    v = rng.random(S)
    out = np.empty(nnz)
    ts, cpu = [], []
    for _ in range(reps + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        np.take(v, idx, out=out, mode="clip")    # 'raise' with out= buffers (slow)
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    del idx, out
    return min(ts[1:]), min(cpu[1:])


def thread_scaling(S=1_000_000, nbytes=512 * 2**20, reps=7):
    """Where the memory system saturates with threads: a streaming copy (``nbytes``, read +
    write counted) and a random gather (max(8 S, 2**25) float64 from an (S,) vector, uniform
    int32 indices: the kernel's access pattern) with numba ``prange`` at 1..all threads, best of
    ``reps``. Returns rows of (threads, copy GB/s, gather ns per element)."""
    import numba
    from numba import njit, prange

    @njit(parallel=True, cache=False)
    def copy(a, b):
        for i in prange(a.size):
            b[i] = a[i]

    @njit(parallel=True, cache=False)
    def gather(v, idx, out):
        for i in prange(idx.size):
            out[i] = v[idx[i]]

    a = np.ones(nbytes // 8)
    b = np.empty_like(a)
    rng = np.random.default_rng(0)
    v = rng.random(S)
    idx = rng.integers(0, S, size=max(8 * S, 2**25), dtype=np.int32)
    out = np.empty(idx.size)
    rows = []
    for n in range(1, numba.config.NUMBA_NUM_THREADS + 1):
        numba.set_num_threads(n)
        copy(a, b)
        gather(v, idx, out)
        tc, tg = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            copy(a, b)
            tc.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            gather(v, idx, out)
            tg.append(time.perf_counter() - t0)
        rows.append({"threads": n, "copy_GBps": 2 * a.nbytes / min(tc) / 1e9,
                     "gather_ns": min(tg) / idx.size * 1e9, "S": S})
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return rows


def plain_scipy_pass(P, PT, r, d0):
    S = r.shape[0]
    V = np.empty((H, S))
    pi = np.empty((H, S, A))
    for t in range(H - 1, -1, -1):
        Q = r + (P @ V[t + 1]).reshape(S, A) if t < H - 1 else r.copy()
        m = Q.max(axis=1)
        V[t] = m + np.log(np.exp(Q - m[:, None]).sum(axis=1))
        pi[t] = np.exp(Q - V[t][:, None])
    d = d0.copy()
    disc = np.zeros((S, A))
    for t in range(H):
        x = d[:, None] * pi[t]
        disc += x
        d = PT @ x.reshape(-1)
    return V, d, disc


def child_pass(S, variant, repeats):
    from mce_irl_ros.core.occupancy import occupancy_measures
    from mce_irl_ros.core.soft_vi import soft_value_iteration
    t0 = time.perf_counter()
    task = _build(S)
    mdp, r = task.mdp, np.broadcast_to(task.reward[:, None], (S, A)).copy()
    build_s = time.perf_counter() - t0
    out = {"S": S, "variant": variant, "nnz": mdp.nnz, "build_s": build_s,
           "rss_after_build_MB": _status("VmRSS"), "hwm_after_build_MB": _status("VmHWM")}
    import numba
    nthreads = numba.config.NUMBA_NUM_THREADS
    if variant == "plain":
        P = mdp.transition_matrix
        PT = P.T.tocsr()

        def run():
            return plain_scipy_pass(P, PT, r, mdp.initial)
    else:
        if variant == "numpy":
            dense_bytes = 2 * H * S * A * 8
            store = "dense" if dense_bytes < 0.3 * _avail() else "lazy"
            kw = dict(engine="numpy", store=store)
        else:
            kw = dict(engine="numba", store="lazy", threads=1 if variant == "kernel1" else nthreads)
        out["options"] = {k: v for k, v in kw.items()}

        def run():
            res = soft_value_iteration(mdp, r, **kw)
            occ = occupancy_measures(mdp, res.policy, engine=kw["engine"], threads=kw.get("threads"))
            return res.V, occ.per_time[-1], occ.discounted_sa
    t0, c0 = time.perf_counter(), time.process_time()
    V, dH, disc = run()        # first pass (numba: cache load); at S >= 1M it is the timed pass
    out["first_s"] = time.perf_counter() - t0
    out["first_cpu_s"] = time.process_time() - c0
    out["check"] = {"V0_mean": float(V[0].mean()), "dH_sum": float(dH.sum()),
                    "disc_sum": float(disc.sum())}
    np.save(os.environ["BENCH_KERNEL_OUT"], np.concatenate([V[0], dH]))
    del V, dH, disc
    gc.collect()
    ts = [out["first_s"]] if S >= 1_000_000 else []
    cpu = [out["first_cpu_s"]] if S >= 1_000_000 else []
    for _ in range(repeats - len(ts)):
        t0, c0 = time.perf_counter(), time.process_time()
        res = run()
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)     # CPU seconds of the process (all threads)
        del res
        gc.collect()
    out.update(times_s=ts, min_s=min(ts), median_s=statistics.median(ts), threads=nthreads,
               cpu_s=cpu, min_cpu_s=min(cpu), peak_rss_MB=_status("VmHWM"),
               load_avg=os.getloadavg())
    return out


def child_f32(S, repeats):
    """float32 compute mode (float32 T, V, occupancy; float64 accumulators) against float64."""
    from mce_irl_ros.core import TabularMDP
    from mce_irl_ros.core.occupancy import occupancy_measures
    from mce_irl_ros.core.soft_vi import soft_value_iteration
    task = _build(S)
    m64 = task.mdp
    P32 = m64.transition_matrix.astype(np.float32)
    m32 = TabularMDP(P32, m64.initial, horizon=H, discount=1.0, n_actions=A, dtype=np.float32)
    del P32
    r = np.broadcast_to(task.reward[:, None], (S, A)).copy()
    out = {"S": S}
    for name, mdp in (("float64", m64), ("float32", m32)):
        def run(mdp=mdp):
            res = soft_value_iteration(mdp, r, engine="numba", store="lazy", threads=1)
            occ = occupancy_measures(mdp, res.policy, engine="numba", threads=1)
            return res.V, occ
        V, occ = run()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run()
            ts.append(time.perf_counter() - t0)
        out[name] = {"min_s": min(ts), "median_s": statistics.median(ts)}
        if name == "float64":
            V64, occ64 = V, occ
        else:
            out["V_max_rel_err"] = float(np.abs(V - V64).max() / np.abs(V64).max())
            out["V_max_rel_err_elementwise"] = float((np.abs(V - V64) / np.maximum(np.abs(V64), 1.0)).max())
            out["d_max_abs_err"] = float(np.abs(occ.per_time - occ64.per_time).max())
            out["disc_sa_max_rel_err"] = float(np.abs(occ.discounted_sa - occ64.discounted_sa).max()
                                               / np.abs(occ64.discounted_sa).max())
    return out


def child_compile():
    """First kernel call with an empty numba cache (compile) vs a warm one, S = 10k."""
    from mce_irl_ros.core.occupancy import occupancy_measures
    from mce_irl_ros.core.soft_vi import soft_value_iteration
    task = _build(10_000)
    t0 = time.perf_counter()
    res = soft_value_iteration(task.mdp, task.reward, engine="numba", store="lazy")
    occupancy_measures(task.mdp, res.policy, engine="numba")
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = soft_value_iteration(task.mdp, task.reward, engine="numba", store="lazy")
    occupancy_measures(task.mdp, res.policy, engine="numba")
    return {"first_call_s": first, "second_call_s": time.perf_counter() - t0}


def child_fit(S, max_iter, method="lbfgs"):
    """One MCE IRL fit; progress (iteration, grad norm, passes, seconds) on stderr."""
    from mce_irl_ros.core import mce_irl
    from mce_irl_ros.core.occupancy import occupancy_measures
    from mce_irl_ros.core.soft_vi import soft_value_iteration
    t0 = time.perf_counter()
    task = _build(S, seed=1, n_features=8)
    mdp = task.mdp
    expert = soft_value_iteration(mdp, task.reward, engine="numba", store="lazy")
    demo = occupancy_measures(mdp, expert.policy, engine="numba")
    demo.per_time = None                      # the fit needs only the discounted visitation
    del expert
    gc.collect()
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    iters = []

    c0 = time.process_time()
    print(f"fit S={S} setup (build + expert pass) {setup:.1f} s", file=sys.stderr, flush=True)

    def progress(it, theta, hist):
        iters.append(time.perf_counter() - t0)
        print(f"fit S={S} iter {it} grad_norm {hist['grad_norm'][-1]:.3e} passes "
              f"{hist['planning_passes'][-1]} {iters[-1]:.1f} s cpu {time.process_time() - c0:.1f} s "
              f"rss {_status('VmRSS'):.0f} MB load {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)

    fit = mce_irl(mdp, task.features, demo, method=method, gap_tol=1e-6, max_iter=max_iter,
                  callback=progress)
    wall = time.perf_counter() - t0
    return {"S": S, "method": method, "engine": fit.soft_vi.engine, "store":
            "lazy" if fit.soft_vi.is_lazy else "dense", "setup_s": setup, "fit_s": wall,
            "iterations": fit.iterations, "iteration_times_s": iters,
            "fit_cpu_s": time.process_time() - c0,
            "passes": fit.history["planning_passes"][-1], "converged": bool(fit.converged),
            "grad_norm": fit.history["grad_norm"][-1], "feature_gap": fit.feature_gap,
            "message": fit.message, "peak_rss_MB": _status("VmHWM")}


IVARIANTS = {
    # name: (kwargs of soft_value_iteration / occupancy_measures, threads: 1 or "all")
    "kernel1": dict(engine="numba", store="lazy", threads=1),
    "kernel1_t32": dict(engine="numba", store="lazy", threads=1, policy_table="float32"),
    "kernel1_t64": dict(engine="numba", store="lazy", threads=1, policy_table="float64"),
    "kernelN": dict(engine="numba", store="lazy", threads=None),
    "kernelN_t32": dict(engine="numba", store="lazy", threads=None, policy_table="float32"),
    "kernel1_dense": dict(engine="numba", store="dense", threads=1),
    "numpy": dict(engine="numpy", store="dense"),
    "numpy_lazy": dict(engine="numpy", store="lazy"),   # where (H, S, A) tables do not fit
    "auto": dict(),
}


def _load_impl(rev):
    """The ``_numba_impl`` module of git revision ``rev`` (or the file ``rev`` if it ends in
    ``.py``), imported from a copy in a temporary folder under a fixed module name (numba's
    on-disk cache records the module name)."""
    import hashlib
    import importlib.util
    if rev.endswith(".py"):
        src = Path(rev).read_text()
    else:
        src = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:mce_irl_ros/core/kernels/_numba_impl.py"],
                             capture_output=True, text=True, check=True).stdout
    name = "bench_kernel_impl_" + hashlib.sha1(src.encode()).hexdigest()[:12]
    d = Path(tempfile.gettempdir()) / name
    d.mkdir(exist_ok=True)
    f = d / f"{name}.py"
    if not f.exists() or f.read_text() != src:
        f.write_text(src)
    spec = importlib.util.spec_from_file_location(name, f)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def interleaved(S, variants, rounds, old_rev=None, warmup=True):
    """All ``variants`` in this one process, in turn, ``rounds`` times (after one warm-up
    pass each): wall and CPU seconds per pass, so that the load the other processes of a
    shared machine put on it falls on every variant alike.  ``kernel1@REV``: the one-thread
    kernel with the ``_numba_impl`` of git revision REV (``old_rev``).  ``warmup=False``: the
    first round is timed too (for S = 1M, where a pass takes minutes).  ``hwm_MB``: the
    process's peak RSS after each variant's first pass (VmHWM; monotone, so only the first
    variant's is its own)."""
    from mce_irl_ros.core import kernels as kn
    from mce_irl_ros.core.occupancy import occupancy_measures
    from mce_irl_ros.core.soft_vi import soft_value_iteration
    task = _build(S)
    mdp, r = task.mdp, np.broadcast_to(task.reward[:, None], (S, A)).copy()
    cur = kn._impl()
    impls = {}
    if old_rev:
        impls[f"kernel1@{old_rev}"] = _load_impl(old_rev)
    runs = {}
    for v in variants:
        if v == "plain":
            P = mdp.transition_matrix
            PT = P.T.tocsr()
            runs[v] = (lambda P=P, PT=PT: plain_scipy_pass(P, PT, r, mdp.initial)), None
            continue
        base = v.split("@")[0]
        kw = dict(IVARIANTS[base])
        impl = impls.get(v, cur)

        def run(kw=kw):
            res = soft_value_iteration(mdp, r, **kw)
            occ = occupancy_measures(mdp, res.policy, engine=kw.get("engine"), threads=kw.get("threads"))
            return res.V, occ.per_time[-1], occ.discounted_sa
        runs[v] = run, impl
    times = {v: {"wall": [], "cpu": []} for v in variants}
    ref, diffs, hwm = None, {}, {}
    loads = [os.getloadavg()]
    first = 0 if warmup else 1
    for rnd in range(first, rounds + 1):     # round 0: warm-up (numba cache load, page faults)
        for v in variants:
            fn, impl = runs[v]
            kn._IMPL = impl or cur
            gc.collect()
            try:
                t0, c0 = time.perf_counter(), time.process_time()
                out = fn()
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            finally:
                kn._IMPL = cur
            if rnd == first:
                arr = np.concatenate([out[0][0], out[1]])
                ref = arr if ref is None else ref
                diffs[v] = float(np.abs(arr - ref).max())
                hwm[v] = _status("VmHWM")
            if rnd > 0:
                times[v]["wall"].append(wall)
                times[v]["cpu"].append(cpu)
            del out
            print(f"round {rnd} {v}: wall {wall:.2f} s cpu {cpu:.2f} s load {os.getloadavg()[0]:.1f}",
                  file=sys.stderr, flush=True)
        loads.append(os.getloadavg())
    bw = bandwidth()                 # after the passes: its 1 GiB of buffers is not in their VmHWM
    floor = bytes_floor(S, mdp.nnz) / (bw * 1e9)
    rows = []
    base = "plain" if "plain" in variants else variants[-1]
    for v in variants:
        w, c = times[v]["wall"], times[v]["cpu"]
        rows.append({"variant": v, "wall_s": w, "cpu_s": c, "min_wall_s": min(w),
                     "median_wall_s": statistics.median(w), "min_cpu_s": min(c),
                     "median_cpu_s": statistics.median(c), "max_abs_diff_vs_first": diffs[v],
                     "hwm_MB": hwm[v]})
    b = next(x for x in rows if x["variant"] == base)
    lines = [f"S = {S:,}, {rounds} rounds interleaved in one process; copy bandwidth {bw:.1f} GB/s, "
             f"bytes floor {floor:.2f} s; load average {loads[0][0]:.1f} at the start, "
             f"{max(x[0] for x in loads):.1f} max, {loads[-1][0]:.1f} at the end",
             f"| variant | CPU s min | CPU s median | wall s min | wall s median | wall min / floor | "
             f"CPU min / {base} | CPU median / {base} | wall min / {base} | wall median / {base} | "
             f"max abs diff vs {variants[0]} | peak RSS after it MB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in rows:
        lines.append(
            f"| {x['variant']} | {x['min_cpu_s']:.2f} | {x['median_cpu_s']:.2f} | {x['min_wall_s']:.2f} | "
            f"{x['median_wall_s']:.2f} | {x['min_wall_s'] / floor:.1f} | "
            f"{x['min_cpu_s'] / b['min_cpu_s']:.2f} | {x['median_cpu_s'] / b['median_cpu_s']:.2f} | "
            f"{x['min_wall_s'] / b['min_wall_s']:.2f} | {x['median_wall_s'] / b['median_wall_s']:.2f} | "
            f"{x['max_abs_diff_vs_first']:.1e} | {x['hwm_MB']:.0f} |")
    return {"S": S, "rounds": rounds, "copy_GBps": bw, "floor_s": floor, "load_avg": loads,
            "numba_threads": kn.resolve_threads(None), "rows": rows, "table": lines,
            "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}


def _avail():
    from mce_irl_ros.core.kernels import available_memory
    return available_memory() or 8 * 2**30


def _child(kind, env=None, **kw):
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, "--child-args", json.dumps(kw)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **(env or {})))
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def _fmt(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="S = 10k, 50k, one repeat, no fit")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--repeats", type=int, default=3, help="timed passes per variant (S < 1M)")
    ap.add_argument("--fit", type=int, nargs="*", default=None, help="sizes of the full MCE IRL fit")
    ap.add_argument("--fit-max-iter", type=int, default=200)
    ap.add_argument("--repeats-1m", type=int, default=1, help="timed passes per variant at S >= 1M")
    ap.add_argument("--no-f32", action="store_true", help="skip the float32 comparison")
    ap.add_argument("--variants", nargs="+", default=["kernel1", "kernelN", "numpy", "plain"],
                    choices=["kernel1", "kernelN", "numpy", "plain"])
    ap.add_argument("--out", default=None, help="results file (default bench/results/kernel.json)")
    ap.add_argument("--interleave", type=int, default=None, metavar="S",
                    help="one process, S states: the --ivariants in turn, --rounds times")
    ap.add_argument("--ivariants", nargs="+", default=["kernel1", "kernel1_t32", "plain"],
                    help=f"for --interleave: {', '.join(IVARIANTS)}, plain, kernel1@REV (needs --old-rev)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--old-rev", default=None, help="git revision of the kernel1@REV variant")
    ap.add_argument("--no-warmup", action="store_true", help="for --interleave: time the first round too")
    ap.add_argument("--scaling", type=int, nargs="*", default=None, metavar="S",
                    help="only the memory system at 1..all threads: copy bandwidth and random "
                         "gathers from an (S,) vector (default S = 100k and 1M)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--child-args", default="{}", help=argparse.SUPPRESS)
    args, _ = ap.parse_known_args(argv)
    if args.child:
        kw = json.loads(args.child_args)
        fn = {"pass": child_pass, "compile": child_compile, "fit": child_fit, "f32": child_f32}[args.child]
        print(json.dumps(fn(**kw)))
        return 0
    if args.scaling is not None:
        print("| S of the gathered vector | threads | copy GB/s | x 1 thread | random gather ns per "
              "element | x 1 thread |\n|---|---|---|---|---|---|")
        rows = []
        for S in args.scaling or [100_000, 1_000_000]:
            res = thread_scaling(S)
            rows += res
            for r in res:
                print(f"| {S:,} | {r['threads']} | {r['copy_GBps']:.1f} | "
                      f"{r['copy_GBps'] / res[0]['copy_GBps']:.2f} | {r['gather_ns']:.2f} | "
                      f"{res[0]['gather_ns'] / r['gather_ns']:.2f} |", flush=True)
        out = Path(args.out).resolve() if args.out else REPO / "bench" / "results" / "kernel_scaling.json"
        from mce_irl_ros.io.files import atomic_write_text, json_dumps
        atomic_write_text(out, json_dumps({"rows": rows, "load_avg": os.getloadavg(),
                                           "started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}))
        print(f"results: {out}")
        return 0
    if args.interleave:
        res = interleaved(args.interleave, args.ivariants, args.rounds, args.old_rev, not args.no_warmup)
        print("\n".join(res["table"]))
        out = Path(args.out).resolve() if args.out else \
            REPO / "bench" / "results" / f"kernel_interleaved_{args.interleave}.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        from mce_irl_ros.io.files import atomic_write_text, json_dumps
        atomic_write_text(out, json_dumps(res))
        print(f"results: {out}")
        return 0
    sizes = args.sizes or ([10_000, 50_000] if args.quick else [10_000, 100_000, 1_000_000])
    fit_sizes = args.fit if args.fit is not None else ([] if args.quick else [100_000])
    import numba
    info = {"machine": platform.node(), "cpus": os.cpu_count(), "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "numba": numba.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "load_avg_start": os.getloadavg(), "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
    bw = bandwidth()
    info["copy_GBps"] = bw
    print(f"copy bandwidth (numpy copyto 512 MiB, best of 5): {bw:.1f} GB/s; "
          f"{info['cpus']} CPUs, load average {info['load_avg_start'][0]:.1f}", flush=True)
    with tempfile.TemporaryDirectory() as cache:
        comp = _child("compile", env={"NUMBA_CACHE_DIR": cache})
    warm = _child("compile")
    info["compile"] = {"empty_cache": comp, "warm_cache": warm}
    print(f"numba first call at S=10k: empty cache {_fmt(comp.get('first_call_s'))} s, warm cache "
          f"{_fmt(warm.get('first_call_s'))} s, then {_fmt(warm.get('second_call_s'))} s", flush=True)
    rows = []
    tmp = tempfile.mkdtemp()
    for S in sizes:
        reps = 1 if args.quick else (args.repeats_1m if S >= 1_000_000 else args.repeats)
        ref = None
        for variant in args.variants:
            if variant == "plain" and 2 * H * S * A * 8 > 0.5 * _avail():
                rows.append({"S": S, "variant": variant, "skipped": "its (H, S, A) policy table does not fit"})
                continue
            outf = os.path.join(tmp, f"{S}_{variant}.npy")
            r = _child("pass", env={"BENCH_KERNEL_OUT": outf}, S=S, variant=variant, repeats=reps)
            r.setdefault("S", S)
            r.setdefault("variant", variant)
            if "error" not in r:
                arr = np.load(outf)
                if ref is None:
                    ref = arr
                r["max_abs_diff_vs_kernel1"] = float(np.abs(arr - ref).max())
                fl = bytes_floor(S, r["nnz"]) / (bw * 1e9)
                r["floor_s"] = fl
                r["kernel_bytes_GB"] = bytes_kernel(S, r["nnz"]) / 1e9
                r["floor_bytes_GB"] = bytes_floor(S, r["nnz"]) / 1e9
            rows.append(r)
            print(json.dumps(r), flush=True)
        nnz = S * A * K
        gt, gcpu = gather_time(S, nnz)
        rows.append({"S": S, "variant": "gather", "gather_s": gt, "gather_floor_s": 3 * H * gt,
                     "gather_cpu_s": gcpu, "gather_floor_cpu_s": 3 * H * gcpu,
                     "ns_per_gather": gt / nnz * 1e9})
        print(json.dumps(rows[-1]), flush=True)
    f32_sizes = [] if args.no_f32 else [S for S in sizes if S < 1_000_000][-1:]
    f32 = [dict({"S": S}, **_child("f32", S=S, repeats=1 if args.quick else args.repeats)) for S in f32_sizes]
    for f in f32:
        print(json.dumps(f), flush=True)
    fits = [dict({"S": S}, **_child("fit", S=S, max_iter=args.fit_max_iter)) for S in fit_sizes]
    for f in fits:
        print(json.dumps(f), flush=True)
    info["load_avg_end"] = os.getloadavg()
    names = {"kernel1": "kernel 1T", "kernelN": "kernel allT", "numpy": "numpy path", "plain": "plain scipy"}
    lines = ["| S | variant | min s | median s | min CPU s | min / floor | min / plain scipy | peak RSS MB | "
             "RSS after build MB | max abs diff vs kernel 1T |", "|---|---|---|---|---|---|---|---|---|---|"]
    for S in sizes:
        plain = next((r for r in rows if r["S"] == S and r["variant"] == "plain" and "min_s" in r), None)
        for r in (r for r in rows if r["S"] == S and r["variant"] != "gather"):
            name = names[r["variant"]] + (f" ({r.get('threads')})" if r["variant"] == "kernelN" else "")
            if "min_s" not in r:
                lines.append(f"| {S:,} | {name} | {r.get('skipped') or r.get('error')} | | | | | | | |")
                continue
            lines.append(
                f"| {S:,} | {name} | {_fmt(r['min_s'])} | {_fmt(r['median_s'])} | {_fmt(r.get('min_cpu_s'))} | "
                f"{_fmt(r['min_s'] / r['floor_s'])} | "
                f"{_fmt(r['min_s'] / plain['min_s']) if plain else '-'} | {r['peak_rss_MB']:.0f} | "
                f"{r['rss_after_build_MB']:.0f} | {r['max_abs_diff_vs_kernel1']:.1e} |")
        fr = next((r for r in rows if r["S"] == S and "floor_s" in r), None)
        if fr:
            lines.append(f"| {S:,} | floor ({fr['floor_bytes_GB']:.2f} GB at {bw:.1f} GB/s; the kernel moves "
                         f"{fr['kernel_bytes_GB']:.2f} GB) | {_fmt(fr['floor_s'])} | | | 1.00 | | | | |")
        gr = next((r for r in rows if r["S"] == S and r["variant"] == "gather"), None)
        k1 = next((r for r in rows if r["S"] == S and r["variant"] == "kernel1" and "min_s" in r), None)
        if gr:
            lines.append(f"| {S:,} | random-gather reference (3 H numpy takes of nnz from (S,): "
                         f"{gr['ns_per_gather']:.2f} ns each) | {_fmt(gr['gather_floor_s'])} | | "
                         f"{_fmt(gr['gather_floor_cpu_s'])} | "
                         f"{_fmt(gr['gather_floor_s'] / fr['floor_s']) if fr else '-'} | "
                         f"kernel 1T / this: {_fmt(k1['min_s'] / gr['gather_floor_s']) if k1 else '-'} | | | |")
    for f in f32:
        if "error" in f:
            lines += ["", f"float32 mode: {f['error']}"]
            continue
        lines += ["", "| S | float32 mode (kernel, 1 thread) | float64 min s | float32 min s | speed-up | "
                      "max rel err V | max abs err d_t | max rel err discounted_sa |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| {f['S']:,} | float32 T, V, occupancy | {f['float64']['min_s']:.2f} | "
                  f"{f['float32']['min_s']:.2f} | {f['float64']['min_s'] / f['float32']['min_s']:.2f}x | "
                  f"{f['V_max_rel_err']:.1e} | {f['d_max_abs_err']:.1e} | {f['disc_sa_max_rel_err']:.1e} |"]
    if fits:
        lines += ["", "| S | MCE IRL fit (lbfgs, gap_tol 1e-6) | iterations | passes | wall s | grad norm | "
                      "converged | peak RSS MB |", "|---|---|---|---|---|---|---|---|"]
        for f in fits:
            if "error" in f:
                lines.append(f"| {f['S']:,} | {f['error']} | | | | | | |")
                continue
            lines.append(f"| {f['S']:,} | {f['message'][:40]} | {f['iterations']} | {f['passes']} | "
                         f"{f['fit_s']:.0f} | {f['grad_norm']:.1e} | {f['converged']} | {f['peak_rss_MB']:.0f} |")
    print("\n".join(lines))
    out = Path(args.out).resolve() if args.out else \
        REPO / "bench" / "results" / ("kernel_quick.json" if args.quick else "kernel.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    from mce_irl_ros.io.files import atomic_write_text, json_dumps
    atomic_write_text(out, json_dumps({"info": info, "rows": rows, "float32": f32, "fits": fits,
                                       "table": lines}))
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
