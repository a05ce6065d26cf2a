"""Figures for docs/task_point_mass.md.

    MUJOCO_GL=egl .venv/bin/python -m mce_irl_ros.tasks.figures docs/figures

writes ``task_point_mass_topdown.png`` (MuJoCo offscreen render; skipped with a
message when no OpenGL backend is available) and ``task_point_mass_paths.png``
(matplotlib: layout, grid and trajectories of the soft-optimal MCE policy and of
the ME-optimistic planner rolled out in the physics).  Prints the measured
numbers.  Needs matplotlib (not a runtime dependency of the package).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from mce_irl_ros.tasks.grid import default_discretiser, estimate_transitions, true_reward_on_grid
from mce_irl_ros.tasks.point_mass import default_task


def optimistic_policy(mdp, reward):
    """ME IRL's optimistic backup V_t = logsumexp_a [r + log E exp V_{t+1}] -> policy (H, S, A):
    the action marginals of the core's ME trajectory model (core.me_irl.me_partition, eq. 56)."""
    from mce_irl_ros.core.me_irl import me_partition

    return me_partition(mdp, reward).policy


def run_policy(task, disc, policy, n_episodes, seed):
    rng = np.random.default_rng(seed)
    trajs, fell = [], []
    for ep in range(n_episodes):
        task.reset(seed=seed * 10_000 + ep)
        pts = [task.position]
        while not task.done:
            s = int(disc.index(task.position))
            task.step(int(rng.choice(task.n_actions, p=policy[task.t, s])))
            pts.append(task.position)
        trajs.append(np.array(pts))
        fell.append(task.in_pit)
    return trajs, np.array(fell)


def render_topdown(task, path, size=600):
    task.reset(seed=0)
    try:
        img = task.render(size, size)
    except Exception as exc:  # no OpenGL backend
        print(f"MuJoCo render skipped ({type(exc).__name__}: {exc}); set MUJOCO_GL=egl", file=sys.stderr)
        return False
    from PIL import Image

    Image.fromarray(img).save(path, optimize=True)
    return True


def plot_paths(task, disc, trajs_mce, fell_mce, trajs_me, fell_me, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    colours = {"pit": "black", "noisy": "orange", "goal": "limegreen", "start": "royalblue"}
    for name, box in task.regions.items():
        ax.add_patch(Rectangle(box.low, *box.size, color=colours[name], alpha=0.8 if name == "pit" else 0.55,
                               lw=0, label=name))
    for name, box in task.walls.items():
        lo = np.maximum(box.low, -1.1)
        hi = np.minimum(box.high, 1.1)
        ax.add_patch(Rectangle(lo, *(hi - lo), color="silver", alpha=0.9, lw=0,
                               label="wall" if name == "wall_divider" else None))
    for x in np.linspace(disc.low[0], disc.high[0], disc.nx + 1):
        ax.axvline(x, color="0.8", lw=0.5, zorder=0)
    for y in np.linspace(disc.low[1], disc.high[1], disc.ny + 1):
        ax.axhline(y, color="0.8", lw=0.5, zorder=0)
    for trajs, fell, c, lab in ((trajs_mce, fell_mce, "tab:blue", "MCE soft-optimal"),
                                (trajs_me, fell_me, "tab:red", "ME-optimistic")):
        for i, tr in enumerate(trajs):
            ax.plot(tr[:, 0], tr[:, 1], "-", color=c, alpha=0.5, lw=1.2, label=lab if i == 0 else None)
            if fell[i]:
                ax.plot(tr[-1, 0], tr[-1, 1], "x", color=c, ms=7, mew=2)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.set_title("RiskyPath on a MuJoCo point mass (x = fell in the pit)")
    ax.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("outdir", nargs="?", default="docs/figures")
    ap.add_argument("--episodes", type=int, default=12)
    args = ap.parse_args(argv)
    os.makedirs(args.outdir, exist_ok=True)
    from mce_irl_ros.core.soft_vi import soft_value_iteration

    task, disc = default_task(seed=0), default_discretiser()
    t0 = time.perf_counter()
    mdp = estimate_transitions(task, disc, samples_per_pair=32, seed=0)
    print(f"estimated T: {mdp} in {time.perf_counter() - t0:.2f}s")
    r = true_reward_on_grid(task, disc)
    mce = soft_value_iteration(mdp, r).policy
    me = optimistic_policy(mdp, r)
    tm, fm = run_policy(task, disc, mce, args.episodes, seed=1)
    te, fe = run_policy(task, disc, me, args.episodes, seed=2)
    print(f"pit: MCE {fm.mean():.2f}  ME-optimistic {fe.mean():.2f} ({args.episodes} episodes each)")
    if render_topdown(task, os.path.join(args.outdir, "task_point_mass_topdown.png")):
        print("wrote", os.path.join(args.outdir, "task_point_mass_topdown.png"))
    plot_paths(task, disc, tm, fm, te, fe, os.path.join(args.outdir, "task_point_mass_paths.png"))
    print("wrote", os.path.join(args.outdir, "task_point_mass_paths.png"))


if __name__ == "__main__":
    main()
