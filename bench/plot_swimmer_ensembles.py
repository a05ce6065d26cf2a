"""Figure: seals/Swimmer-v1, PPO retrained from scratch (1M steps, vecnorm-lin) on each learned
reward: single AIRL runs' 500k rewards, the standardised mean of 3 and of 6 runs' 500k rewards
(``bench_airl.py rescore --ensemble``), the same two with a replay buffer of past generator
episodes in AIRL's negative class (``--replay-episodes 500``), and imitation's AIRL rewards on
the same bag and protocol.  Reads the results JSONs in docs/results (docs/archive/benchmarks-log-2026.md,
"Swimmer: the mean of several AIRL seeds' rewards" and the buffer's sections); writes
docs/figures/airl_swimmer_ensembles.png (or ``--out``).

    .venv/bin/python -m bench.plot_swimmer_ensembles [--out F.png]
"""
import argparse
import sys
from pathlib import Path

import numpy as np

from bench.result_files import read_result

REPO = Path(__file__).resolve().parents[1]
RES = REPO / "docs" / "results"
P = "airl_seals_Swimmer-v1_"
TAGS = ("mc2_1m_d8", "mc2_1m_d8_s611", "mc2_1m_d8_s1217")
GROUPS = [
    ("ours, one run's\n500k reward", [f"{P}{t}_rescore_vecnorm-lin_at500000_1000000.json" for t in TAGS],
     "ours"),
    ("ours, mean of 3\nruns' 500k rewards",
     [f"{P}{t}_rescore_vecnorm-lin_at500000_ens3_1000000.json" for t in TAGS], "ours"),
    ("ours, mean of 6\nruns' 500k rewards",
     [f"{P}{t}_rescore_vecnorm-lin_x2_at500000_ens6_1000000.json" for t in TAGS], "ours"),
    ("ours + buffer, one\nrun's 500k reward", [f"{P}mc2_500k_d8_replay_s1823_rescore_vecnorm-lin_1000000.json",
                                               f"{P}mc2_500k_d8_replay_s2432_rescore_vecnorm-lin_1000000.json",
                                               f"{P}mc2_500k_d8_replay_s2432_rescore_vecnorm-lin_s3032_1000000.json"],
     "ours"),
    ("ours + buffer, mean\nof 3 runs' rewards", [f"{P}mc2_500k_d8_replay_s2432_rescore_vecnorm-lin_ens3_1000000.json",
                                                f"{P}mc2_500k_d8_replay_s3338_rescore_vecnorm-lin_ens3_1000000.json"],
     "ours"),
    ("imitation,\n500k reward", [f"{P}mc2_500k_same_rescore_vecnorm-lin_1000000.json",
                                  f"{P}mc2_500k_same_s35_rescore_vecnorm-lin_1000000.json"], "imitation"),
    ("imitation,\n1M reward", [f"{P}mc2_1m_imp_rescore_vecnorm-lin_1000000.json",
                                f"{P}mc2_1m_imp_s35_rescore_vecnorm-lin_1000000.json"], "imitation"),
]


def scores(files, side):
    """Per reward: the normalised return of each of its retrains."""
    out = []
    for f in files:
        d = read_result(RES / f)   # docs/results/<f>, or its record in docs/results/*.jsonl
        rnd, exp = d["random_return"], d["expert_return"]
        for name, runs in d["variants"].items():
            if not name.startswith(side) or isinstance(runs, str):
                continue
            for r in runs:
                rt = r["retrain"]
                out.append([(x["true_return"] - rnd) / (exp - rnd) for x in rt.get("retrains", [rt])])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "figures" / "airl_swimmer_ensembles.png"),
                    help="the PNG to write")
    out = Path(ap.parse_args(argv).out)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10.5, 4.6))
    for i, (label, files, side) in enumerate(GROUPS):
        per = scores(files, side)
        c = "tab:blue" if side == "ours" else "tab:orange"
        rng = np.random.default_rng(i)
        for _k, xs in enumerate(per):
            jitter = rng.uniform(-0.12, 0.12)
            ax.scatter([i + jitter] * len(xs), xs, s=26, color=c, zorder=3, alpha=0.85)
            if len(xs) > 1:   # the retrains of one reward, joined
                ax.plot([i + jitter] * len(xs), xs, color=c, linewidth=0.8, alpha=0.6)
        means = [float(np.mean(xs)) for xs in per]
        ax.hlines(np.mean(means), i - 0.25, i + 0.25, colors="k", linewidth=2, zorder=4)
        ax.annotate(f"{np.mean(means):.2f}\n({len(per)} rewards)", (i + 0.27, np.mean(means)), fontsize=8,
                    va="center")
        print(f"{label.replace(chr(10), ' ')}: {np.mean(means):.3f} over {len(per)} rewards")
    ax.axhline(1.0, color="k", linewidth=0.6, linestyle=":")
    ax.axhline(0.970, color="tab:red", linewidth=0.8, linestyle="--")
    ax.text(len(GROUPS) - 0.5, 0.975, "imitation's published 0.970", color="tab:red", fontsize=7, ha="right")
    ax.set_xticks(range(len(GROUPS)))
    ax.set_xticklabels([g[0] for g in GROUPS], fontsize=8)
    ax.set_ylabel("normalised return of a PPO retrained\nfrom scratch on the reward (1 = expert)")
    ax.set_title("seals/Swimmer-v1, same bag: 1M-step vecnorm-lin retrain (bar: mean over rewards; "
                 "joined dots: one reward retrained twice)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out.resolve().relative_to(REPO) if out.resolve().is_relative_to(REPO) else out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
