"""The main job: the whole pipeline as separate ROS 2 node processes on an isolated domain.

1. record:  simulator + demonstrator (soft-optimal expert) + recorder  -> bag under bags/
2. learn:   learner reads the bag -> reward model (MCE IRL; ME IRL beside it for comparison);
            a recorder keeps its reward model and reward / visitation grids in learned_<algo>/
3. execute: simulator + executor (soft VI on the learned reward) + recorder -> evaluation bag;
            the same with a uniform-random policy as the normalisation baseline
4. summary: returns under the true reward, EPIC to the true grid reward, messages published vs
            recorded; PNG plots beside the bag.

``mce_demo`` runs it; ``mce_demo core`` runs the ROS-free tabular demo instead.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from mce_irl_ros.cli.launcher import ProcessGroup, ros_env
from mce_irl_ros.io.files import atomic_write_text, json_dumps

PHASE_TIMEOUT_S = 240.0


def _say(msg: str) -> None:
    print(msg, flush=True)


def _echo(line: str) -> bool:
    """Which node output lines the demo shows while it runs."""
    if "summary {" in line:
        return False
    return any(k in line for k in ("ERROR", "WARN", "learned ", "iteration", "estimating T",
                                   "mean true return", "saved reward model", "done:"))


def _summary(node) -> dict:
    from mce_irl_ros.ros.runtime import parse_summary
    return parse_summary(node.output) or {}


def _wait_all(nodes, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    for n in nodes:
        left = max(1.0, deadline - time.monotonic())
        try:
            rc = n.wait(timeout=left)
        except Exception:
            raise RuntimeError(f"{what}: {n.name} did not finish within {timeout:.0f} s; last output:\n"
                               + "\n".join(n.lines[-20:])) from None
        if rc != 0:
            raise RuntimeError(f"{what}: {n.name} exited with code {rc}; last output:\n"
                               + "\n".join(n.lines[-20:]))


def run_episodes(env, *, policy: str, episodes: int, seed: int, bag: Path,
                 reward_model_file: Path | None = None, summary_file: Path | None = None) -> dict:
    """One simulator + one acting node (demonstrator or executor) + a recorder, to completion."""
    with ProcessGroup(env, echo=_echo) as g:
        rec = g.start("recorder", {"output": str(bag), "stop_after_episodes": episodes})
        if not rec.wait_for_line("recording", 30):
            raise RuntimeError("recorder did not start:\n" + rec.output)
        sim = g.start("simulator", {"num_episodes": episodes, "seed": seed, "wait_for_recorder": True,
                                    "executor": "single"})
        if policy in ("expert", "random"):
            actor = g.start("demonstrator", {"policy": policy, "seed": seed, "executor": "single"})
        else:
            params = {"reward_model_file": str(reward_model_file), "num_episodes": episodes,
                      "seed": seed, "executor": "single"}
            if summary_file:
                params["summary_file"] = str(summary_file)
            actor = g.start("executor", params)
        _wait_all([sim, rec], PHASE_TIMEOUT_S, f"{policy} episodes")
        if policy not in ("expert", "random"):
            _wait_all([actor], 30, f"{policy} episodes")
        else:
            actor.stop()
        return {"simulator": _summary(sim), "recorder": _summary(rec), "actor": _summary(actor)}


def learn(env, bag: Path, algorithm: str, output: Path, record: Path | None = None) -> dict:
    """One learner on ``bag``; with ``record``, a recorder keeps its latched reward model and
    reward / visitation grids (qos.LEARNER_RECORD_TOPICS) in that bag."""
    from mce_irl_ros.ros.qos import LEARNER_RECORD_TOPICS

    with ProcessGroup(env, echo=_echo) as g:
        rec = None
        if record is not None:
            rec = g.start("recorder", {"output": str(record), "topics": list(LEARNER_RECORD_TOPICS),
                                       "executor": "single"})
            if not rec.wait_for_line("recording", 30):
                raise RuntimeError("recorder did not start:\n" + rec.output)
        lr = g.start("learner", {"bags": [str(bag)], "algorithm": algorithm, "output": str(output),
                                 "exit_after_learning": True, "executor": "single"})
        _wait_all([lr], PHASE_TIMEOUT_S, f"learner ({algorithm})")
        if rec is not None:   # the learner waited for the recorder's acknowledgements
            rec.stop()
        return _summary(lr)


def episodes_from_bag(bag: Path):
    """Per-episode position paths and true returns from a recorded bag."""
    from mce_irl_ros.io.bag import read_episode_events, read_transitions

    tr = read_transitions(bag, topic="/transition")
    ev = read_episode_events(bag, topic="/episode_event")
    paths: dict[int, list] = {}
    for ep, step, s, s2 in zip(tr.episode_id.tolist(), tr.step.tolist(), tr.state, tr.next_state):
        paths.setdefault(ep, []).append((step, tuple(s[:2]), tuple(s2[:2])))
    returns = {int(ep): float(r) for e, ep, r in zip(ev.event, ev.episode_id, ev.episode_return)
               if int(e) == 1}
    out = {}
    for ep, steps in paths.items():
        steps.sort()
        xy = [s[1] for s in steps] + [steps[-1][2]]
        out[ep] = np.array(xy)
    return out, returns


def _plots(out_dir: Path, problem, models: dict[str, object], expert_paths, learned_paths) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from mce_irl_ros.tasks.grid import true_reward_on_grid

    task, disc = problem.task, problem.discretiser
    nx, ny = disc.nx, disc.ny
    files = []
    true_r = true_reward_on_grid(task, disc)
    panels = [("true reward", true_r)] + [(f"learned ({k.upper()} IRL)", m.reward if m.reward.ndim == 1
                                           else m.reward.max(axis=1)) for k, m in models.items()]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8))
    valid = problem.valid_states
    for ax, (title, r) in zip(axes, panels):
        z = np.where(valid, r - np.average(r, weights=valid.astype(float)), np.nan).reshape(ny, nx)
        img = ax.imshow(z, origin="lower", extent=(disc.low[0], disc.high[0], disc.low[1], disc.high[1]),
                        cmap="viridis")
        ax.set_title(title + " (centred)")
        fig.colorbar(img, ax=ax, shrink=0.8)
    fig.tight_layout()
    files.append(out_dir / "reward_maps.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for k, m in models.items():
        h = m.metadata.get("history", {}).get("feature_gap", [])
        if h:
            ax.semilogy(np.maximum(h, 1e-16), marker=".", label=f"{k.upper()} IRL")
    ax.axhline(models["mce"].metadata.get("gap_tol", 1e-3), color="k", lw=0.6, ls="--", label="tolerance")
    ax.set_xlabel("outer iteration")
    ax.set_ylabel("feature gap |mu_E - mu_pi| (sup)")
    ax.set_title("learning curve (learner node, from the bag)")
    ax.legend()
    fig.tight_layout()
    files.append(out_dir / "learning_curve.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    colours = {"pit": "black", "noisy": "orange", "goal": "limegreen", "start": "royalblue"}
    for name, box in task.regions.items():
        ax.add_patch(Rectangle(box.low, *box.size, color=colours.get(name, "grey"), alpha=0.6, lw=0,
                               label=name))
    for _name, box in task.walls.items():
        lo, hi = np.maximum(box.low, -1.1), np.minimum(box.high, 1.1)
        ax.add_patch(Rectangle(lo, *(hi - lo), color="silver", lw=0))
    for paths, colour, label in ((expert_paths, "tab:blue", "expert (demonstrations)"),
                                 (learned_paths, "tab:red", "learned MCE reward (executor)")):
        for i, p in enumerate(list(paths.values())[:25]):
            ax.plot(p[:, 0], p[:, 1], "-", color=colour, alpha=0.45, lw=1.1, label=label if i == 0 else None)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.set_title("trajectories on the MuJoCo point mass")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    files.append(out_dir / "trajectories.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


def run_pipeline(args) -> int:
    from mce_irl_ros.io.bag import info as bag_info
    from mce_irl_ros.io.reward_model import load_reward_model
    from mce_irl_ros.learning.pipeline import evaluate_model, problem_for_model

    t_start = time.perf_counter()
    stamp = time.strftime("%Y%m%d_%H%M%S")
    root = Path(args.out or f"bags/demo_{stamp}")
    root.mkdir(parents=True, exist_ok=False)
    env = ros_env(domain_id=args.domain_id, log_dir=str(root / "ros_log"))
    _say(f"== mce_irl_ros demo: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} (discovery LOCALHOST), output {root}")

    demo_bag = root / "demonstrations"
    _say(f"[1/4] recording {args.episodes} expert episodes: simulator + demonstrator + recorder -> {demo_bag}")
    t0 = time.perf_counter()
    rec = run_episodes(env, policy="expert", episodes=args.episodes, seed=args.seed, bag=demo_bag)
    published = rec["simulator"].get("transitions_published")
    recorded = rec["recorder"].get("recorded", {}).get("/transition")
    _say(f"      {published} transitions published, {recorded} recorded "
         f"({rec['simulator'].get('steps_per_s')} steps/s) in {time.perf_counter() - t0:.1f} s")

    _say("[2/4] learning from the bag: learner (MCE IRL), learner (ME IRL, for comparison)")
    models = {}
    learn_summ = {}
    for algo in ("mce", "me"):
        out = demo_bag / f"reward_model_{algo}.safetensors"
        learn_summ[algo] = learn(env, demo_bag, algo, out, record=root / f"learned_{algo}")
        models[algo] = load_reward_model(out)

    _say(f"[3/4] executing: {args.eval_episodes} episodes each for the MCE reward, the ME reward and a "
         "uniform-random policy")
    runs = {}
    for name, kw in (("mce", {"policy": "executor", "reward_model_file": demo_bag / "reward_model_mce.safetensors"}),
                     ("me", {"policy": "executor", "reward_model_file": demo_bag / "reward_model_me.safetensors"}),
                     ("random", {"policy": "random"})):
        bag = root / f"eval_{name}"
        runs[name] = run_episodes(env, episodes=args.eval_episodes, seed=args.seed + 1000, bag=bag, **kw)
        runs[name]["bag"] = bag

    _say("[4/4] evaluating")
    expert_paths, expert_returns = episodes_from_bag(demo_bag)
    problem = problem_for_model(models["mce"])
    evals = {k: evaluate_model(m, problem) for k, m in models.items()}
    exp_ret = float(np.mean(list(expert_returns.values())))
    res = {}
    for name in ("mce", "me", "random"):
        paths, rets = episodes_from_bag(runs[name]["bag"])
        res[name] = (float(np.mean(list(rets.values()))), paths)
    rand_ret = res["random"][0]

    def norm(x):
        return (x - rand_ret) / (exp_ret - rand_ret)

    info = bag_info(demo_bag)
    files = _plots(root, problem, models, expert_paths, res["mce"][1])
    topic_counts = {t.name: t.message_count for t in info.topics}
    lines = [
        "",
        f"summary ({args.episodes} demonstrations, {args.eval_episodes} evaluation episodes each, physics rollouts)",
        f"  expert return (true reward)          {exp_ret:8.2f}",
        f"  random-policy return                 {rand_ret:8.2f}",
        f"  learned MCE reward -> policy return  {res['mce'][0]:8.2f}   normalised {norm(res['mce'][0]):.3f}",
        f"  learned ME reward  -> policy return  {res['me'][0]:8.2f}   normalised {norm(res['me'][0]):.3f}",
        f"  EPIC(learned, true) on the grid      MCE {evals['mce'].epic_expert:.3f} / ME {evals['me'].epic_expert:.3f}"
        f" (expert-visited cells); MCE {evals['mce'].epic_uniform:.3f} / ME {evals['me'].epic_uniform:.3f} (all cells)",
        f"  transitions published / recorded     {published} / {topic_counts.get('/transition')}"
        f"   (bag: {info.message_count} messages, status {info.status})",
        f"  learner: MCE {models['mce'].metadata.get('iterations')} iterations in "
        f"{models['mce'].metadata.get('learn_seconds')} s; ME {models['me'].metadata.get('iterations')} iterations",
        "  plots: " + ", ".join(str(f) for f in files),
        f"  total {time.perf_counter() - t_start:.1f} s",
    ]
    for ln in lines:
        _say(ln)
    summary = {
        "expert_return": exp_ret, "random_return": rand_ret,
        "learned_return": {k: res[k][0] for k in ("mce", "me")},
        "normalised_return": {k: norm(res[k][0]) for k in ("mce", "me")},
        "epic": {k: e.as_dict() for k, e in evals.items()},
        "transitions_published": published, "transitions_recorded": topic_counts.get("/transition"),
        "recorder": rec["recorder"], "simulator": rec["simulator"], "learners": learn_summ,
        "bag": str(demo_bag), "plots": [str(f) for f in files],
    }
    atomic_write_text(root / "summary.json", json_dumps(summary, indent=2, lenient=True))
    ok = published == topic_counts.get("/transition")
    if not ok:
        _say("ERROR: recorded transitions differ from published ones")
    return 0 if ok else 1


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "core":
        from mce_irl_ros.cli.demo_core import main as core_main
        return core_main(argv[1:])
    ap = argparse.ArgumentParser(prog="mce_demo", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=40, help="expert demonstrations to record")
    ap.add_argument("--eval-episodes", type=int, default=20, help="evaluation episodes per policy")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="output directory (default bags/demo_<time>)")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random 110-200)")
    args = ap.parse_args(argv)
    try:
        return run_pipeline(args)
    except RuntimeError as exc:
        print(f"mce_demo: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
