"""The core demo: MCE vs ME IRL on RiskyPath and reward recovery on a slippery grid.

ROS-free; prints a comparison table and writes PNG plots.  Run with
``mce_demo core`` (or ``python -m mce_irl_ros.cli.demo_core``).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mce_irl_ros.core import mce_irl, occupancy_measures, soft_value_iteration
from mce_irl_ros.core.envs import gridworld, risky_path
from mce_irl_ros.core.me_irl import me_irl
from mce_irl_ros.core.metrics import epic_distance, normalised_return, policy_return
from mce_irl_ros.io.files import atomic_write_text, json_dumps


def _p(msg: str) -> None:
    print(msg, flush=True)


def risky_path_study():
    """Primer Figure 1: which path does each method's reward lead to?"""
    task = risky_path()
    mdp = task.mdp
    phi = np.zeros((4, 2))
    phi[2, 0] = phi[3, 1] = 1.0                      # features: reached goal / reached trap
    rows = []
    for trap in (-1.0, -2.0, -100.0):
        true_r = phi @ np.array([1.0, trap])
        expert = soft_value_iteration(mdp, true_r)
        occ = occupancy_measures(mdp, expert.policy)
        mce = mce_irl(mdp, phi, occ)
        me = me_irl(mdp, phi, occ)
        row = {"trap_reward": trap, "expert_shortcut": expert.policy[0, 0, 1]}
        for name, out in (("mce", mce), ("me", me)):
            replanned = soft_value_iteration(mdp, out.reward)
            row[f"{name}_shortcut"] = replanned.policy[0, 0, 1]
            row[f"{name}_model_shortcut"] = out.policy[0, 0, 1]
            row[f"{name}_theta"] = out.theta.tolist()
            row[f"{name}_return"] = policy_return(mdp, replanned.policy, true_r)
        row["expert_return"] = policy_return(mdp, expert.policy, true_r)
        rows.append(row)
    return rows


def cliff_study(n_traj: int = 500, seed: int = 0):
    """A slippery 6x6 grid with a stay action (decomposable) and a random state reward."""
    rng = np.random.default_rng(seed)
    true_r = np.round(rng.normal(size=36), 2)
    task = gridworld(6, 6, stay_action=True, slip=0.1, reward=true_r, start=None, horizon=30,
                     discount=1.0)
    mdp = task.mdp
    expert = soft_value_iteration(mdp, true_r)
    occ = occupancy_measures(mdp, expert.policy)
    uniform = np.full((mdp.horizon, mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions) \
        if mdp.horizon else np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)
    from mce_irl_ros.core.trajectories import sample_trajectories
    demos = sample_trajectories(mdp, expert.policy, n_traj, np.random.default_rng(seed))
    results = {}
    S = mdp.n_states
    for label, demo, method in (("exact occupancy / Newton", occ, "newton"),
                                ("exact occupancy / L-BFGS", occ, "lbfgs"),
                                ("exact occupancy / Adam (Algorithm 1)", occ, "adam"),
                                (f"{n_traj} trajectories / Newton", demos, "newton")):
        t0 = time.perf_counter()
        out = mce_irl(mdp, np.eye(S), demo, method=method, max_iter=3000 if method == "adam" else 100,
                      l2=0.0 if demo is occ else 1e-3)
        dt = time.perf_counter() - t0
        replanned = soft_value_iteration(mdp, out.reward)
        ret = policy_return(mdp, replanned.policy, true_r)
        results[label] = {
            "iterations": out.iterations, "converged": out.converged, "feature_gap": out.feature_gap,
            "epic": epic_distance(out.reward, true_r, mdp=mdp), "return": ret, "seconds": dt,
            "history": out.history["feature_gap"], "reward": out.reward,
        }
    results["_expert_return"] = policy_return(mdp, expert.policy, true_r)
    results["_random_return"] = policy_return(mdp, uniform, true_r)
    results["_task"] = task
    return results


def _plots(out_dir: Path, risky_rows, cliff):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    x = np.arange(len(risky_rows))
    w = 0.2
    for i, (key, label) in enumerate((("expert_shortcut", "expert (true reward)"),
                                      ("mce_shortcut", "MCE IRL reward, re-planned"),
                                      ("me_shortcut", "ME IRL reward, re-planned"),
                                      ("me_model_shortcut", "ME IRL model itself"))):
        ax.bar(x + (i - 1.5) * w, [r[key] for r in risky_rows], w, label=label)
    ax.set_xticks(x, [f"trap reward {r['trap_reward']:g}" for r in risky_rows])
    ax.set_ylabel("P(shortcut at s0)")
    ax.set_title("RiskyPath (primer Fig. 1): MCE keeps the safe path, ME gambles")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "risky_path.png", dpi=120)
    plt.close(fig)

    task = cliff["_task"]
    W, H = task.info.get("width"), task.info.get("height")
    labels = [k for k in cliff if not k.startswith("_")]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    true_r = task.reward
    for ax, (title, r) in zip(axes[:2], (("true reward", true_r),
                                         ("learned (exact occupancy)", cliff[labels[0]]["reward"]))):
        img = ax.imshow((r - r.mean()).reshape(H, W), origin="lower", cmap="viridis")
        ax.set_title(title)
        fig.colorbar(img, ax=ax, shrink=0.8)
    for k in labels:
        axes[2].semilogy(np.maximum(cliff[k]["history"], 1e-16), label=k)
    axes[2].axhline(1e-6, color="k", lw=0.5, ls="--")
    axes[2].set_xlabel("outer iteration")
    axes[2].set_ylabel("feature gap (sup norm)")
    axes[2].set_title("learning curves")
    axes[2].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out_dir / "grid_recovery.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="mce_demo core", description=__doc__)
    ap.add_argument("--out", default="bags/core_demo", help="directory for plots and summary.json")
    ap.add_argument("--trajectories", type=int, default=500)
    args = ap.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    _p("== RiskyPath (primer Figure 1): features = [reached goal, reached trap] ==")
    rows = risky_path_study()
    _p(f"{'trap r':>7} | {'P(shortcut): expert':>19} {'MCE':>7} {'ME':>7} {'ME model':>8} | "
       f"{'return: expert':>14} {'MCE':>7} {'ME':>7}")
    for r in rows:
        _p(f"{r['trap_reward']:7g} | {r['expert_shortcut']:19.3f} {r['mce_shortcut']:7.3f} "
           f"{r['me_shortcut']:7.3f} {r['me_model_shortcut']:8.3f} | {r['expert_return']:14.3f} "
           f"{r['mce_return']:7.3f} {r['me_return']:7.3f}")

    _p("\n== Slippery 6x6 grid with stay (decomposable): recovering a random state reward ==")
    cliff = cliff_study(args.trajectories)
    er, rr = cliff["_expert_return"], cliff["_random_return"]
    _p(f"expert return {er:.3f}, uniform-random return {rr:.3f}")
    _p(f"{'demonstrations / optimiser':<40} {'iters':>5} {'gap':>9} {'EPIC':>6} {'norm. return':>12} {'time':>7}")
    for k, v in cliff.items():
        if k.startswith("_"):
            continue
        _p(f"{k:<40} {v['iterations']:5d} {v['feature_gap']:9.2e} {v['epic']:6.3f} "
           f"{normalised_return(v['return'], rr, er):12.3f} {v['seconds']:6.2f}s")
    _plots(out_dir, rows, cliff)
    summary = {"risky_path": rows,
               "grid_recovery": {k: {kk: vv for kk, vv in v.items() if kk not in ("history", "reward")}
                               for k, v in cliff.items() if not k.startswith("_")}}
    atomic_write_text(out_dir / "summary.json", json_dumps(summary, indent=2))
    _p(f"\nplots: {out_dir / 'risky_path.png'}, {out_dir / 'grid_recovery.png'}; summary: {out_dir / 'summary.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
