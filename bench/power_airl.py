"""How many seeds per side the bench's "ahead" test needs: a bootstrap power analysis.

The AIRL benchmark calls one variant ahead of another when the one-sided permutation p of
the difference of their mean normalised returns is below 0.05 (``airl_report.permutation_p``,
the rule of every pre-registered test in docs/archive/benchmarks-log-2026.md).  This script asks how often
that test would pass with ``n`` seeds per side, if each side's seeds were drawn from the
scores it has already shown:

* each draw takes ``n`` scores with replacement from each side's observed per-seed scores
  (so the effect it assumes is the observed one, and the spread is each side's own, tail
  included);
* it runs the test on the draw with ``--relabellings`` random relabellings
  (``airl_report.mc_permutation_p``, the estimate ``permutation_p`` makes beyond its exact
  limit);
* the power at ``n`` is the share of ``--draws`` draws with p < ``--alpha``, with its
  Monte-Carlo standard error.

It prints, per pair of variants, the observed means, the test on the observed scores, the
power at each ``n``, the first ``n`` of the grid at which the power reaches ``--target``, and
the normal-approximation ``n`` for the same target as a cross-check.  ``--out F.png`` draws
the power curves.

Usage (the results JSONs are pooled as ``bench_airl.py --report`` pools them; a variant is
named by a piece of its name that matches exactly one variant)::

    .venv/bin/python -m bench.power_airl --report A.json B.json ... \\
        --pair "true reward" imitation --pair "ours" imitation --out power.png
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from statistics import NormalDist

import numpy as np

if __name__ == "__main__" and not __package__:   # `python bench/power_airl.py`: import bench.* from the repo
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from bench import airl_report  # noqa: E402
from bench.result_files import expand_paths, read_result  # noqa: E402
from mce_irl_ros.io.files import atomic_write_text, json_dumps  # noqa: E402

DEFAULT_N = (10, 20, 40, 80, 160, 320)


def bootstrap_power(a: Sequence[float], b: Sequence[float], n: int, *, draws: int = 1000,
                    relabellings: int = 2000, alpha: float = 0.05, seed: int = 0) -> tuple:
    """The share of ``draws`` bootstrap samples (``n`` scores drawn with replacement from each
    of ``a`` and ``b``) whose one-sided permutation test of "a is ahead" gives p < ``alpha``:
    ``(power, its Monte-Carlo standard error)``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.size < 2 or b.size < 2:
        raise ValueError(f"bootstrap_power: each side needs at least 2 observed scores ({a.size} vs {b.size})")
    if n < 2 or draws < 1 or relabellings < 1:
        raise ValueError(f"bootstrap_power: n, draws and relabellings must be >= 2, 1, 1 "
                         f"(got {n}, {draws}, {relabellings})")
    rng = np.random.default_rng(seed)
    passed = 0
    for start in range(0, draws, 200):   # 200 draws at a time
        k = min(200, draws - start)
        xs, ys = rng.choice(a, size=(k, n)), rng.choice(b, size=(k, n))
        passed += int(np.count_nonzero(airl_report.mc_permutation_p(xs, ys, relabellings, rng) < alpha))
    power = passed / draws
    return power, float(np.sqrt(power * (1 - power) / draws))


def normal_n(a: Sequence[float], b: Sequence[float], *, alpha: float = 0.05, target: float = 0.8) -> float:
    """Seeds per side at which a one-sided z test of the observed difference of means reaches
    ``target`` power, with each side's observed sd: (z_alpha + z_target)^2 (sa^2 + sb^2) / d^2.
    Infinite where the observed difference is not positive."""
    d = float(np.mean(a) - np.mean(b))
    if d <= 0:
        return float("inf")
    z = NormalDist().inv_cdf(1 - alpha) + NormalDist().inv_cdf(target)
    return z * z * (np.var(a, ddof=1) + np.var(b, ddof=1)) / (d * d)


def find_variant(variants: Sequence[str], piece: str) -> str:
    """The one variant whose name contains ``piece`` (case-insensitive); an exact name wins.
    Refuses, naming the candidates, none or several."""
    if piece in variants:
        return piece
    hits = [v for v in variants if piece.lower() in v.lower()]
    if len(hits) != 1:
        raise SystemExit(f"power_airl: {piece!r} matches {len(hits)} variants "
                         f"({'; '.join(hits) if hits else 'none'}); the variants are: {'; '.join(variants)}")
    return hits[0]


def retrain_scores(res: dict, vname: str) -> list:
    """The per-seed normalised retrained scores of a variant of a (pooled) results JSON."""
    runs = res["variants"][vname]
    if isinstance(runs, str):
        raise SystemExit(f"power_airl: variant {vname!r} did not run ({runs})")
    scores = airl_report.normalised_scores(runs, "retrain", res["random_return"], res["expert_return"])
    return [s for s in scores if s is not None]


def analyse(a, b, ns, *, draws, relabellings, alpha, target, seed) -> dict:
    rows = [(n, *bootstrap_power(a, b, n, draws=draws, relabellings=relabellings, alpha=alpha, seed=seed + n))
            for n in ns]
    reached = next((n for n, power, _ in rows if power >= target), None)
    return {"observed_p": airl_report.permutation_p(a, b), "rows": rows, "reached": reached,
            "normal_n": normal_n(a, b, alpha=alpha, target=target)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--report", nargs="+", required=True,
                    help="results JSONs, pooled as bench_airl --report pools them")
    ap.add_argument("--pair", nargs=2, action="append", required=True, metavar=("AHEAD", "BEHIND"),
                    help="a variant tested as ahead of another (a piece of each name); repeatable")
    ap.add_argument("--n", nargs="+", type=int, default=list(DEFAULT_N), help="seeds per side to evaluate")
    ap.add_argument("--draws", type=int, default=1000, help="bootstrap draws per n")
    ap.add_argument("--relabellings", type=int, default=2000, help="permutation relabellings per draw")
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--target", type=float, default=0.8, help="the power asked for")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="PNG of the power curves")
    ap.add_argument("--json", default=None, help="write the figures as JSON too")
    args = ap.parse_args(argv)

    args.report = expand_paths(args.report)
    results = [read_result(p) for p in args.report]
    try:
        res = airl_report.pool_results(results, args.report)
    except ValueError as exc:
        raise SystemExit(f"power_airl: {exc}") from exc
    names = list(res["variants"])
    pairs = [(find_variant(names, a), find_variant(names, b)) for a, b in args.pair]
    print(f"env {res['env']}: AIRL {res['airl_steps']} steps + retrain {res['retrain_steps']} steps; "
          f"one-sided permutation test at p < {args.alpha}; {args.draws} bootstrap draws per n, "
          f"{args.relabellings} relabellings per draw")
    out = []
    for ahead, behind in pairs:
        a, b = retrain_scores(res, ahead), retrain_scores(res, behind)
        r = analyse(a, b, args.n, draws=args.draws, relabellings=args.relabellings, alpha=args.alpha,
                    target=args.target, seed=args.seed)
        print(f"\n{ahead}  against  {behind}")
        print(f"  observed (mean ± sd over seeds, as --report prints them): {airl_report._stats(a)} ({len(a)} seeds) "
              f"against {airl_report._stats(b)} ({len(b)} seeds): {np.mean(a) - np.mean(b):+.3f}, "
              f"p = {r['observed_p']:.3f}")
        print("  | seeds per side | power (± MC se) |\n  |---|---|")
        for n, power, se in r["rows"]:
            print(f"  | {n} | {power:.3f} ± {se:.3f} |")
        print(f"  power >= {args.target}: " + (f"first at n = {r['reached']} of the grid" if r["reached"]
                                                 else "at no n of the grid")
              + f"; normal approximation: n = {r['normal_n']:.0f} per side")
        out.append({"ahead": ahead, "behind": behind, "a": a, "b": b, **r})
    if args.json:
        atomic_write_text(args.json, json_dumps({"report": args.report, "alpha": args.alpha, "draws": args.draws,
                                                 "relabellings": args.relabellings, "pairs": out}, indent=1))
    if args.out:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.2 + 0.25 * len(out)))
        for r in out:
            ns, power, se = (np.array(c) for c in zip(*r["rows"]))
            ax.errorbar(ns, power, yerr=se, marker="o", capsize=3,
                        label=f"{r['ahead']} vs {r['behind']} ({np.mean(r['a']) - np.mean(r['b']):+.3f} observed)")
        ax.axhline(args.target, color="grey", ls="--", lw=1)
        ax.axhline(args.alpha, color="grey", ls=":", lw=1)
        ax.set_xscale("log", base=2)
        ax.set_xticks(args.n, [str(n) for n in args.n])
        ax.set_ylim(0, 1)
        ax.set_xlabel("seeds per side")
        ax.set_ylabel(f"P(one-sided permutation p < {args.alpha})")
        ax.set_title(f"{res['env']}: power of the 'ahead' test (bootstrap of observed seeds)", fontsize=9)
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.16))   # below: the curves fill the axes
        fig.tight_layout()
        fig.savefig(args.out, dpi=120)
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
