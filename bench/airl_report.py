"""The tables and figures of bench/bench_airl.py's results JSONs: the statistics (normalised
scores, the one-sided permutation test of "ahead"), pooling several files' seeds into one table,
the table itself (``--report``), and the ``plot`` / ``curves`` / ``select`` figures and reward
selection.  Pure reading: nothing here runs AIRL or retrains a policy.

    .venv/bin/python -m bench.bench_airl --report A.json [B.json ...]   # report(); several: pool_results()
    .venv/bin/python -m bench.bench_airl plot --report A.json ... --out F.png
    .venv/bin/python -m bench.bench_airl curves --report R.json ... --out F.png
    .venv/bin/python -m bench.bench_airl select --report R500k.json R750k.json [--out S.json]
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench import _airl_common as common
from bench.result_files import read_result
from mce_irl_ros.io.files import atomic_write_text, json_dumps


# ----------------------------------------------------------------------------- report
def _stats(xs, digits: int = 3):
    xs = np.asarray([x for x in xs if x is not None and np.isfinite(x)], dtype=np.float64)
    if not xs.size:
        return "n/a"
    return f"{xs.mean():.{digits}f} ± {xs.std():.{digits}f}" if xs.size > 1 else f"{xs.mean():.{digits}f}"


def _per_seed(xs) -> str:
    xs = [x for x in xs if x is not None]
    return f" ({', '.join(f'{x:.2f}' for x in xs)})" if len(xs) > 1 else ""


def normalised_scores(runs, key: str, rnd: float, exp: float) -> list:
    """Each run's normalised score, None where it has none: ``key`` "retrain" (PPO retrained
    on its reward) or "generator" (the AIRL generator)."""
    if key == "retrain":
        return [common.normalised(r["retrain"]["true_return"], rnd, exp) if r.get("retrain") else None for r in runs]
    return [common.normalised(r["generator_true_return"], rnd, exp) if "generator_true_return" in r else None
            for r in runs]


def permutation_p(xs, ys, *, exact_limit: int = 1_000_000, samples: int = 200_000, seed: int = 0) -> float:
    """One-sided permutation p-value of ``mean(xs) - mean(ys)`` being this large if the two sets
    of per-seed scores were exchangeable: the share of the C(n+m, n) relabellings whose
    difference of means is at least the observed one (ties counted).

    Exact while C(n+m, n) <= ``exact_limit`` (10 vs 10 seeds: 184 756). Beyond it (20 vs 20:
    1.4e11) it is estimated from ``samples`` random relabellings drawn with a fixed ``seed``,
    as (hits + 1) / (samples + 1), which never reports a p below what the samples can show."""
    from itertools import chain, combinations, islice
    from math import comb

    z = np.asarray(list(xs) + list(ys), dtype=np.float64)
    n, m = len(xs), len(ys)
    if n == 0 or m == 0:
        raise ValueError(f"permutation_p: both sides need scores ({n} vs {m})")
    observed = z[:n].mean() - z[n:].mean()
    total = z.sum()

    def at_least(first) -> int:   # first: (k, n) rows of the indices relabelled as xs
        sums = z[first].sum(axis=1)
        return int(np.count_nonzero(sums / n - (total - sums) / m >= observed - 1e-12))

    count = comb(n + m, n)
    if count <= exact_limit:   # every relabelling, 100 000 at a time (memory flat in exact_limit)
        combos, hits = combinations(range(n + m), n), 0
        while True:
            block = np.fromiter(chain.from_iterable(islice(combos, 100_000)), dtype=np.intp)
            if block.size == 0:
                return hits / count
            hits += at_least(block.reshape(-1, n))
    return float(mc_permutation_p(z[None, :n], z[None, n:], samples, np.random.default_rng(seed))[0])


def mc_permutation_p(xs, ys, relabellings: int, rng) -> np.ndarray:
    """:func:`permutation_p`'s estimate from random relabellings, for each row of a batch:
    ``xs`` (rows, n), ``ys`` (rows, m), every row tested against the same ``relabellings``
    random relabellings of its n + m scores, p = (hits + 1) / (relabellings + 1), ties counted
    as hits.  The relabellings come from ``rng`` in the same order whatever the batch or
    chunk size, so one row's p is the one a call with that row alone gives."""
    xs, ys = np.atleast_2d(np.asarray(xs, np.float64)), np.atleast_2d(np.asarray(ys, np.float64))
    if xs.shape[0] != ys.shape[0]:
        raise ValueError(f"mc_permutation_p: {xs.shape[0]} rows of xs against {ys.shape[0]} of ys")
    n, m = xs.shape[1], ys.shape[1]
    if n == 0 or m == 0:
        raise ValueError(f"mc_permutation_p: both sides need scores ({n} vs {m})")
    z = np.concatenate([xs, ys], axis=1)                      # (rows, n + m)
    total = z.sum(axis=1, keepdims=True)
    observed = xs.mean(axis=1, keepdims=True) - ys.mean(axis=1, keepdims=True)
    hits = np.zeros(z.shape[0], dtype=np.int64)
    done = 0
    while done < relabellings:   # in chunks: (rows, chunk, n) gathered at a time, about 2e6 values
        k = min(max(1, 2_000_000 // (z.shape[0] * n)), relabellings - done)
        first = np.argsort(rng.random((k, n + m)), axis=1)[:, :n]   # (k, n): indices relabelled as xs
        sums = z[:, first].sum(axis=2)                            # (rows, k)
        hits += np.count_nonzero(sums / n - (total - sums) / m >= observed - 1e-12, axis=1)
        done += k
    return (hits + 1) / (relabellings + 1)


def _gap(xs, ys, unit: str = "") -> str:
    """``mean(xs) - mean(ys)`` with the seed counts and its one-sided permutation p."""
    return (f"{np.mean(xs) - np.mean(ys):+.3f}{unit} ({len(xs)} vs {len(ys)} seeds; "
            f"one-sided permutation p = {permutation_p(xs, ys):.3f})")


def _comparison(res: dict) -> list:
    """Each of our state-only variants against imitation's on the retrained score and the
    generator, when a results JSON has both: the difference of the means and its permutation
    p-value (how often seeds this few give a gap this large by chance)."""
    rnd, exp = res["random_return"], res["expert_return"]
    im = _imitation_variant(res)
    if im is None or isinstance(res["variants"][im], str):
        return []
    ours_names = [n for n, runs in res["variants"].items()
                  if n.startswith("ours: AIRL, g(s)") and not isinstance(runs, str)]
    keys = (("PPO retrained on the learned reward", "retrain"), ("AIRL generator", "generator"))
    theirs = {key: [v for v in normalised_scores(res["variants"][im], key, rnd, exp) if v is not None]
              for _, key in keys}
    out = []
    for name in ours_names:
        who = "ours" if name == "ours: AIRL, g(s)" else f"ours ({name.split('g(s), ', 1)[-1]})"
        for what, key in keys:
            xs = [v for v in normalised_scores(res["variants"][name], key, rnd, exp) if v is not None]
            ys = theirs[key]
            if len(xs) >= 2 and len(ys) >= 2:
                out.append(f"{what}: {who} - imitation = {_gap(xs, ys, ' normalised')}")
    return ["", *out] if out else []


#: The suffix a results JSON's ``config`` gives our variants' names in reports and pools
#: (the bench names its variants the same whatever its flags: ``rescore`` finds them so).
VARIANT_FLAGS = (("reward_input_norm", lambda v: "input norm"),
                 ("reward_obs_exclude", lambda v: "g without column" + ("s " if len(v) > 1 else " ")
                  + " ".join(str(c) for c in v)),
                 ("retrain_reward", lambda v: "retrained on f = g + gamma h' - h" if v == "shaped" else ""))


def label_variants(res: dict) -> dict:
    """``res`` with our variants named by the flags that change them (``VARIANT_FLAGS``:
    "ours: AIRL, g(s)" of a ``--reward-input-norm`` run is "ours: AIRL, g(s), input norm"), so
    that pooled runs with and without a flag stay apart.  Idempotent."""
    cfg = res.get("config", {})
    suffix = "".join(f", {label(cfg[key])}" for key, label in VARIANT_FLAGS if cfg.get(key) and label(cfg[key]))
    if not suffix:
        return res
    variants = {(n + suffix if n.startswith("ours:") and not n.endswith(suffix) else n): runs
                for n, runs in res["variants"].items()}
    return dict(res, variants=variants)


#: What results JSONs must share to be pooled: the env, both budgets, the normalisation and
#: the retrain protocol (keys of the JSON, then of its ``config``).
POOL_KEYS = ("env", "airl_steps", "retrain_steps", "expert_return", "random_return", "reward_at",
             "reward_mean_of", "ensemble")
POOL_CONFIG_KEYS = ("retrain_recipe", "retrain_ppo", "retrain_gamma", "discount", "expert", "retrain_reward")
#: the value a config key has in files written before it existed
CONFIG_DEFAULTS = {"retrain_reward": "g"}


#: The config keys two rescores of the same rewards must share (rescore --reuse, select).
REUSE_CONFIG_KEYS = ("retrain_recipe", "retrain_ppo", "retrain_gamma", "n_eval", "retrain_reward")


def _imitation_variant(src: dict):
    """The name of the imitation variant of a results JSON (None if it has none)."""
    return next((n for n in src["variants"] if n.startswith("imitation")), None)


def _first_difference(ref: dict, other: dict, keys: Sequence[str], config_keys: Sequence[str]):
    """The first of ``keys`` (of the results JSONs) or ``config_keys`` (of their ``config``) in
    which ``other`` differs from ``ref`` (floats to 1e-9): ``(label, ref's value, other's)``,
    or None.  What pooling (:func:`pool_results`) and ``rescore --reuse`` check."""
    for k in keys:
        a, b = ref.get(k), other.get(k)
        if not (math.isclose(a, b, rel_tol=1e-9) if isinstance(a, float) and isinstance(b, float) else a == b):
            return k, a, b
    for k in config_keys:
        a, b = (d.get("config", {}).get(k, CONFIG_DEFAULTS.get(k)) for d in (ref, other))
        if a != b:
            return f"config {k}", a, b
    return None


def pool_results(results: list, names: Sequence[str] = ()) -> dict:
    """One results JSON from several runs of the same bench: the runs of each variant
    concatenated over the files that have it (sorted by seed), variants named by
    :func:`label_variants`.  So other seeds of a run, or another variant's rescore on the same
    bag, pool into one table.  Refuses (ValueError, naming the file and the key) results that
    differ in what :data:`POOL_KEYS` / :data:`POOL_CONFIG_KEYS` fix, in the retrains per
    reward, and a seed of a variant that two files both have."""
    names = list(names) or [f"results {i}" for i in range(len(results))]
    results = [label_variants(r) for r in results]
    first = results[0]
    for name, res in zip(names[1:], results[1:]):
        diff = _first_difference(first, res, POOL_KEYS, POOL_CONFIG_KEYS)
        if diff:
            raise ValueError(f"{name}: {diff[0]} is {diff[2]!r}, {names[0]} has {diff[1]!r}")
        if _retrains_per_reward(res) != _retrains_per_reward(first):
            raise ValueError(f"{name}: each reward retrained {_retrains_per_reward(res)} times, "
                             f"{names[0]}: {_retrains_per_reward(first)} (rescore --retrain-seeds)")
    out = dict(first, variants={}, pooled_from=names)
    vnames = list(dict.fromkeys(v for res in results for v in res["variants"]))   # first-seen order
    for vname in vnames:
        runs, seen = [], {}
        for name, res in zip(names, results):
            if vname not in res["variants"]:
                continue
            part = res["variants"][vname]
            if isinstance(part, str):
                raise ValueError(f"{name}: variant {vname!r} did not run ({part})")
            for r in part:
                if r["seed"] in seen:
                    raise ValueError(f"seed {r['seed']} of {vname!r} is in both {seen[r['seed']]} and {name}")
                seen[r["seed"]] = name
                runs.append(r)
        out["variants"][vname] = sorted(runs, key=lambda r: r["seed"])
    out["seeds"] = sorted({r["seed"] for runs in out["variants"].values() for r in runs})
    if first.get("ensemble_groups"):   # rescore --ensemble: every file's groups
        out["ensemble_groups"] = sorted(g for res in results for g in res.get("ensemble_groups", []))
    return out


def _retrains_per_reward(res: dict) -> list:
    """The K of ``rescore --retrain-seeds K`` in a results JSON (sorted set over its runs)."""
    return sorted({r["retrain"].get("n_retrains", 1) for runs in res["variants"].values()
                   if not isinstance(runs, str) for r in runs if r.get("retrain")})


def _retrain_spread(res: dict) -> list:
    """For rewards retrained K > 1 times (``rescore --retrain-seeds K``): each seed's K
    normalised returns, the mean spread across one reward's K PPO runs against the spread of
    the per-reward means across seeds."""
    rnd, exp = res["random_return"], res["expert_return"]
    out = []
    for name, runs in res["variants"].items():
        if isinstance(runs, str):
            continue
        multi = [r for r in runs if r.get("retrain") and r["retrain"].get("n_retrains", 1) > 1]
        if not multi:
            continue
        per = {r["seed"]: [common.normalised(x, rnd, exp) for x in r["retrain"]["per_retrain"]] for r in multi}
        within = float(np.mean([np.std(v) for v in per.values()]))
        across = float(np.std([np.mean(v) for v in per.values()]))
        ks = sorted({len(v) for v in per.values()})
        out.append(f"{name}: each reward retrained {'/'.join(map(str, ks))} times "
                   f"(PPO seeds seed + 1000 j); per seed "
                   + "; ".join(f"{s}: " + " / ".join(f"{x:.2f}" for x in v) for s, v in sorted(per.items()))
                   + f". Spread of one reward's retrains {within:.2f} (mean sd), of the seeds' means {across:.2f}")
    return ["", *out] if out else []


#: ``late_scores``: the checkpoints a retrain is scored by besides its final policy, those at
#: or past this fraction of its run (``rescore --retrain-eval-at``).
LATE_FROM = 0.75


def late_scores(res: dict, from_frac: float = LATE_FROM) -> dict:
    """Each reward's retrained score by its late checkpoints: per variant, per seed, the mean
    normalised true return of the final policy and of the curve points at ``from_frac`` of
    the run or later, averaged over the reward's retrains.  Less the luck of the last PPO
    updates than the final score alone (a run can collapse in its last 2%, "Hopper: a twice
    longer retrain").  Only rewards whose every retrain has such a curve point."""
    rnd, exp = res["random_return"], res["expert_return"]
    out = {}
    for vname, runs in res["variants"].items():
        for run in ([] if isinstance(runs, str) else runs):
            rt = run.get("retrain") or {}
            per = []
            for rec in rt.get("retrains", [rt]):
                late = [c["true_return"] for c in rec.get("curve") or () if c["steps"] >= from_frac * rec["steps"]]
                if not late:
                    break
                per.append(float(np.mean([common.normalised(x, rnd, exp) for x in late + [rec["true_return"]]])))
            else:
                if per:
                    out.setdefault(vname, {})[run["seed"]] = float(np.mean(per))
    return out


def _late_report(res: dict) -> list:
    late = late_scores(res)
    if not late:
        return []
    lines = ["", f"Scored by the late checkpoints (the final policy and the curve points at >= {LATE_FROM:.0%} "
             "of the run, normalised, mean per reward):", ""]
    lines += [f"- {name}: {_stats(list(v.values()), 2)}{_per_seed(list(v.values()))}" for name, v in late.items()]
    im = _imitation_variant(res)
    for name, v in late.items():
        if name.startswith("ours") and im in late and len(v) >= 2 and len(late[im]) >= 2:
            xs, ys = list(v.values()), list(late[im].values())
            lines.append(f"- {name} - imitation = {_gap(xs, ys)}")
    return lines


def report(res: dict) -> str:
    rnd, exp = res["random_return"], res["expert_return"]
    cfg = res.get("config", {})
    lines = [f"env {res['env']}: AIRL {res['airl_steps']} generator env steps"
             + (f" (ours' reward snapshot of a {res['snapshot_of_airl_steps']}-step run)"
                if res.get("reward_at") is not None else "")
             + (f" (ours' reward: the standardised mean of its snapshots at {res['reward_mean_of']} of a "
                f"{res['snapshot_of_airl_steps']}-step run)" if res.get("reward_mean_of") else "")
             + (f" (ours' reward: the standardised mean of {res['ensemble']} AIRL seeds' rewards, groups "
                f"{res['ensemble_groups']}; a group is named by its first seed)" if res.get("ensemble") else "")
             + f" + retrain {res['retrain_steps']} steps per seed, seeds {res['seeds']}, "
             f"{res['n_demos']} demonstrations ({res['demo_source']})",
             f"expert return {exp:.2f}, random {rnd:.2f} (normalised = (score - random) / (expert - random))"
             + (f"; expert {Path(cfg['expert']).name}" if cfg.get("expert") else "")
             + f"; AIRL discount {cfg.get('discount', 0.99)}, retrain discount {cfg.get('retrain_gamma', 0.99)}"
             + (f", retrain recipe {cfg['retrain_recipe']} {' '.join(cfg.get('retrain_ppo') or [])}"
                if cfg.get("retrain_recipe", "default") != "default" else "")
             + ("; ours retrained on AIRL's shaped f = g(s) + gamma h(s') - h(s), not g alone"
                if cfg.get("retrain_reward", "g") == "shaped" else ""), "",
             "| variant | normalised return, PPO retrained on the learned reward (per seed) | its true return | "
             "normalised return of the AIRL generator | its true return | corr(g, r) on expert cells | "
             "AIRL wall s / seed | retrain wall s / seed |",
             "|---|---|---|---|---|---|---|---|"]
    for name, runs in res["variants"].items():
        if isinstance(runs, str):
            lines.append(f"| {name} | {runs} | | | | |")
            continue
        nr, ng = (normalised_scores(runs, key, rnd, exp) for key in ("retrain", "generator"))
        corr = [r.get("grid_corr") for r in runs]
        raw_r = [r["retrain"]["true_return"] if r.get("retrain") else None for r in runs]
        raw_g = [r.get("generator_true_return") for r in runs]
        lines.append(f"| {name} | {_stats(nr, 2)}{_per_seed(nr)} | {_stats(raw_r, 1)} | "
                     f"{_stats(ng, 2)}{_per_seed(ng)} | {_stats(raw_g, 1)} | {_stats(corr, 2)} | "
                     f"{_stats([r.get('airl_wall_s') for r in runs], 0)} | "
                     f"{_stats([r['retrain'].get('wall_s') if r.get('retrain') else None for r in runs], 0)} |")
    lines += _comparison(res)
    lines += _retrain_spread(res)
    lines += _late_report(res)
    curves = {name: runs for name, runs in res["variants"].items()
              if not isinstance(runs, str) and any(len(r.get("generator_curve", ())) > 1 for r in runs)}
    for name, runs in curves.items():
        steps = sorted({c["env_steps"] for r in runs for c in r["generator_curve"]})
        lines += ["", f"{name}: the AIRL generator's normalised return along the same run (per seed)", "",
                  "| generator env steps | " + " | ".join(f"{s:,}" for s in steps) + " |",
                  "|---|" + "---|" * len(steps)]
        cells = []
        for s_ in steps:
            xs = [common.normalised(c["generator_true_return"], rnd, exp)
                  for r in runs for c in r["generator_curve"] if c["env_steps"] == s_]
            cells.append(f"{_stats(xs, 2)}{_per_seed(xs)}")
        lines.append("| normalised return | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# imitation's published AIRL scores (normalised; about 10M steps, its own experts), drawn as a
# reference line by `plot` where the env has one
IMITATION_PUBLISHED = {"seals/Swimmer-v1": 0.970, "seals/Hopper-v1": 0.921, "seals/HalfCheetah-v1": 0.627}


def plot(args, log=print) -> int:
    """``plot --report A.json B.json ... --out F.png``: each results JSON (a bench run or its
    rescores) as one panel column (``--pool``: one panel of the files pooled as ``--report``
    pools them), the per-seed normalised scores of every variant as dots
    (retrained PPO filled, the AIRL generator hollow) with their mean as a bar."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not args.report or not args.out:
        raise SystemExit("plot: --report RESULTS.json [...] and --out FILE.png are required")
    results = [label_variants(read_result(p)) for p in args.report]
    if args.pool:   # one panel: the files' seeds pooled (what --report prints for them)
        try:
            results = [pool_results(results, args.report)]
        except ValueError as exc:
            raise SystemExit(f"plot --pool: {exc}") from exc
    width = max(4.2, 1.8 * max(len(r["variants"]) for r in results))   # room for the title and labels
    fig, axes = plt.subplots(1, len(results), figsize=(width * len(results), 4.2), sharey=True, squeeze=False)
    colours = {"ours": "tab:blue", "imitation": "tab:orange", "reference": "tab:gray"}
    for ax, res in zip(axes[0], results):
        rnd, exp = res["random_return"], res["expert_return"]
        cfg = res.get("config", {})
        names = [n for n, r in res["variants"].items() if not isinstance(r, str)]
        for i, name in enumerate(names):
            c = ("tab:green" if name.endswith("input norm")
                 else colours.get(name.split(":")[0].split(" ")[0], "tab:olive"))
            for key, filled, dx in (("retrain", True, -0.12), ("generator", False, 0.12)):
                ys = [y for y in normalised_scores(res["variants"][name], key, rnd, exp) if y is not None]
                if not ys:
                    continue
                ax.scatter(np.full(len(ys), i + dx), ys, s=28, zorder=3, edgecolors=c,
                           facecolors=c if filled else "none",
                           label=("PPO retrained on the reward" if filled else "AIRL generator") if i == 0 else None)
                ax.hlines(np.mean(ys), i + dx - 0.09, i + dx + 0.09, colors=c, linewidth=2.5, zorder=2)
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels([n.split(",")[0].replace(": AIRL", "") + ("\ninput norm" if n.endswith("input norm") else "")
                            if not n.startswith("reference") else "PPO, true reward" for n in names], fontsize=8)
        ax.axhline(1.0, color="k", linewidth=0.6, linestyle=":")
        if res["env"] in IMITATION_PUBLISHED:
            ax.axhline(IMITATION_PUBLISHED[res["env"]], color="tab:orange", linewidth=0.8, linestyle="--", alpha=0.7,
                       label="imitation's published score" if ax is axes[0][0] else None)
        ks = _retrains_per_reward(res)
        snap = (f"\nits reward at that point of a {res['snapshot_of_airl_steps']:,}-step run"
                if res.get("reward_at") is not None else "")
        if res.get("reward_mean_of"):
            snap = f"\nits reward: the mean of its snapshots at {'/'.join(f'{m:,}' for m in res['reward_mean_of'])}"
        if res.get("ensemble"):
            snap += f"\nits reward: the mean of {res['ensemble']} AIRL seeds' rewards"
        ax.set_title(f"{res['env']}: AIRL {res['airl_steps']:,} steps{snap}\nretrain {res['retrain_steps']:,} steps, "
                     f"protocol {cfg.get('retrain_recipe', 'default')}"
                     + (f", mean of {'/'.join(map(str, ks))} retrains" if ks and ks != [1] else ""), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("normalised return (1 = expert, 0 = random)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05 if len(labels) <= 2 else 0.09, 1, 1))   # a second legend row below 2
    fig.savefig(args.out, dpi=110)
    log(f"wrote {args.out}")
    return 0


def retrain_curves(res: dict) -> list:
    """Every retrain of a results JSON that has a curve (``rescore --retrain-eval-at``):
    ``(variant, seed, j, steps, normalised true returns, normalised learned returns or None)``,
    the run's final score appended at its last step.  The learned return is normalised like
    the true one, by the same reward: ``(G - G_random) / (G_demos - G_random)``, so 1 is the
    demonstrations' learned return and a retrain above 1 there "beats the expert" by g."""
    rnd, exp = res["random_return"], res["expert_return"]
    out = []
    for vname, runs in res["variants"].items():
        for run in ([] if isinstance(runs, str) else runs):
            rt = run.get("retrain") or {}
            for j, rec in enumerate(rt.get("retrains", [rt])):
                if not rec.get("curve"):
                    continue
                steps = [c["steps"] for c in rec["curve"]] + [rec["steps"]]
                true = [common.normalised(c["true_return"], rnd, exp) for c in rec["curve"]]
                true.append(common.normalised(rec["true_return"], rnd, exp))
                learned = None
                if rec.get("demo_learned_return") is not None and rec["curve"][0]["learned_return"] is not None:
                    g_rnd, g_exp = rec["random_learned_return"], rec["demo_learned_return"]
                    pts = [(c["steps"], c["learned_return"]) for c in rec["curve"]]
                    if rec.get("learned_return") is not None:   # the final policy's (runs since it is recorded)
                        pts.append((rec["steps"], rec["learned_return"]))
                    learned = ([s for s, _ in pts], [(g - g_rnd) / (g_exp - g_rnd) for _, g in pts])
                out.append((vname, run["seed"], j, steps, true, learned))
    return out


def _distance_at(rt: dict, at: int | None) -> float | None:
    """A retrain record's ``demo_energy_distance``: its final policy's (``at`` None), or its
    curve point's at ``at`` steps; the mean over the K retrains of a ``_mean_retrain`` record."""
    recs = rt.get("retrains") or [rt]
    xs = []
    for r in recs:
        if at is None:
            x = r.get("demo_energy_distance")
        else:
            x = next((c.get("demo_energy_distance") for c in r.get("curve", []) if c["steps"] >= at), None)
        if x is None:
            return None
        xs.append(x)
    return float(np.mean(xs))


def select_rewards(results: Sequence[dict], names: Sequence[str], at: int | None = None) -> dict:
    """``select``: of several rescores of one run's rewards (its snapshots, say), take for each
    seed the reward whose retrained policy's states are closest to the demonstrations'
    (smallest ``demo_energy_distance``, of the final policy or of its curve point at ``at``
    steps), a choice that uses no true reward.  Returns the per-seed table and the normalised
    true returns of each file, of the selection, and of the oracle that picks by true return
    (an upper bound, not a method).  ValueError: files of other envs, budgets or seeds, or a
    retrain without the distance (rescored before it was measured)."""
    name = "ours: AIRL, g(s)"
    if len(results) < 2:
        raise ValueError("select needs at least two rescores to choose between")
    first = results[0]
    for res, path in zip(results, names):   # the same env, normalisation and retrain protocol
        diff = _first_difference(first, res, ("env", "retrain_steps", "expert_return", "random_return"),
                                 REUSE_CONFIG_KEYS)
        if diff:
            raise ValueError(f"{path}: {diff[0]} {diff[2]!r} differs from {names[0]}'s {diff[1]!r}")
        if name not in res["variants"] or isinstance(res["variants"][name], str):
            raise ValueError(f"{path}: has no retrained '{name}' runs")
    rnd, exp = first["random_return"], first["expert_return"]
    by_seed = [{r["seed"]: r for r in res["variants"][name]} for res in results]
    seeds = sorted(set.intersection(*(set(b) for b in by_seed)))
    if not seeds:
        raise ValueError("the files have no seed in common")
    rows = []
    for seed in seeds:
        dist, score = [], []
        for b, path in zip(by_seed, names):
            rt = b[seed].get("retrain")
            d = _distance_at(rt, at) if rt else None
            if d is None:
                where = "its final policy" if at is None else f"its curve point at {at} steps"
                raise ValueError(f"{path}: seed {seed} has no demo_energy_distance for {where} "
                                 "(rescored before the distance was measured: rescore it again)")
            dist.append(d)
            score.append(common.normalised(rt["true_return"], rnd, exp))
        pick = int(np.argmin(dist))
        rows.append({"seed": seed, "distance": dist, "normalised": score, "selected": pick,
                     "selected_file": names[pick], "oracle": int(np.argmax(score))})
    table = np.asarray([r["normalised"] for r in rows])
    chosen = table[np.arange(len(rows)), [r["selected"] for r in rows]]
    from scipy.stats import spearmanr
    dists = np.asarray([r["distance"] for r in rows])
    rho = spearmanr(dists.ravel(), table.ravel())[0] if dists.size > 2 else float("nan")
    return {"env": first["env"], "files": list(names), "select_at": at, "seeds": seeds, "rows": rows,
            "spearman_distance_return": float(rho),
            "per_file_mean": table.mean(axis=0).tolist(), "per_file_std": table.std(axis=0).tolist(),
            "selected_mean": float(chosen.mean()), "selected_std": float(chosen.std()),
            "selected": chosen.tolist(), "oracle_mean": float(table.max(axis=1).mean()),
            "selected_vs_files_p": [permutation_p(chosen, table[:, k]) for k in range(table.shape[1])]}


def select(args, log=print) -> int:
    """``select --report A.json B.json ... [--select-at N] [--out S.json]``: select_rewards,
    printed as a table."""
    if not args.report:
        raise SystemExit("select: --report RESCORE.json RESCORE.json [...] is required")
    try:
        out = select_rewards([read_result(p) for p in args.report], args.report,
                             getattr(args, "select_at", None))
    except ValueError as exc:
        raise SystemExit(f"select: {exc}") from exc
    short = [Path(p).name for p in args.report]
    where = "final policy" if out["select_at"] is None else f"policy at {out['select_at']} retrain steps"
    log(f"{out['env']}: per seed, the reward whose retrained {where} is closest to the demonstrations' "
        "states (energy distance, no true reward used)")
    for k, n in enumerate(short):
        log(f"  [{k}] {n}")
    log("seed | " + " | ".join(f"[{k}] distance, normalised" for k in range(len(short))) + " | selected")
    for r in out["rows"]:
        cells = " | ".join(f"{d:.3f}, {v:.3f}" for d, v in zip(r["distance"], r["normalised"]))
        log(f"{r['seed']} | {cells} | [{r['selected']}]")
    for k in range(len(short)):
        log(f"[{k}] mean {out['per_file_mean'][k]:.3f} +- {out['per_file_std'][k]:.3f}; "
            f"selected - [{k}]: {out['selected_mean'] - out['per_file_mean'][k]:+.3f} "
            f"(one-sided permutation p = {out['selected_vs_files_p'][k]:.3f})")
    log(f"selected: {out['selected_mean']:.3f} +- {out['selected_std']:.3f} "
        f"({', '.join(f'{v:.2f}' for v in out['selected'])}); oracle by true return {out['oracle_mean']:.3f}")
    log(f"Spearman correlation of distance and normalised return over every (seed, file): "
        f"{out['spearman_distance_return']:+.3f} (negative: closer policies score higher)")
    if args.out:
        atomic_write_text(args.out, json_dumps(out, indent=1))
        log(f"wrote {args.out}")
        png = Path(args.out).with_suffix(".png")
        _plot_selection(out, short, png)
        log(f"wrote {png}")
    return 0


def _distinct_parts(names: Sequence[str]) -> list:
    """The names less the start and end they all share, cut at ``_`` (the legend of files that
    differ in one part: ``..._at500000_1000000.json``, ``..._mean500000-..._1000000.json`` ->
    ``at500000``, ``mean500000-...``); if a name would be left empty, the names as they are."""
    if len(names) < 2:
        return list(names)
    pre = os.path.commonprefix(list(names))
    suf = os.path.commonprefix([n[::-1] for n in names])[::-1]
    head = pre.rfind("_") + 1                     # cut at the separators, not inside a number
    tail = len(suf) - suf.find("_") if "_" in suf else 0
    if any(len(n) - tail <= head for n in names):
        return list(names)
    return [n[head:len(n) - tail] for n in names]


def _plot_selection(out: dict, short: Sequence[str], png: Path) -> None:
    """select's picture: each seed's rewards as points (distance to the demonstrations' states,
    normalised return), joined per seed, the selected one ringed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    markers = "os^Dv<>p"
    for k, name in enumerate(_distinct_parts(short)):   # the legend: one grey marker per file
        ax.plot([], [], markers[k % len(markers)], color="grey", ms=7, label=f"[{k}] {name}")
    for i, r in enumerate(out["rows"]):
        colour = plt.cm.tab10(i % 10)
        ax.plot(r["distance"], r["normalised"], "-", color=colour, alpha=0.5, lw=1)
        for k, (d, v) in enumerate(zip(r["distance"], r["normalised"])):
            ax.plot(d, v, markers[k % len(markers)], color=colour, ms=7)
        k = r["selected"]
        ax.plot(r["distance"][k], r["normalised"][k], "o", ms=15, mfc="none", mec="k", lw=1.5)
        ax.annotate(f"seed {r['seed']}", (r["distance"][k], r["normalised"][k]), fontsize=7,
                    xytext=(6, -10), textcoords="offset points")
    ax.axhline(1.0, color="grey", ls=":", lw=1)
    where = "end of retrain" if out["select_at"] is None else f"{out['select_at']} retrain steps"
    ax.set_xlabel(f"energy distance to the demonstrations' states ({where})")
    ax.set_ylabel("normalised true return of the retrained policy")
    ax.set_title(f"{out['env']}: selected (ringed) {out['selected_mean']:.2f}, oracle {out['oracle_mean']:.2f}, "
                 f"Spearman {out['spearman_distance_return']:+.2f}", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=min(3, len(short)), frameon=False)
    fig.tight_layout()
    fig.savefig(png, dpi=120, bbox_inches="tight")
    plt.close(fig)


def curves(args, log=print) -> int:
    """``curves --report A.json ... --out F.png``: the retrain curves of rescores run with
    ``--retrain-eval-at``, one column per variant: the normalised true return of each PPO run
    along its training (top) and its normalised learned return (bottom; 1 = the
    demonstrations under the same g).  A run whose learned return keeps rising while its true
    return falls is optimising the learned reward past what it shares with the true one."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not args.report or not args.out:
        raise SystemExit("curves: --report RESCORE.json [...] and --out FILE.png are required")
    rows = []
    for p in args.report:
        res = label_variants(read_result(p))
        rows += [(res["env"],) + r for r in retrain_curves(res)]
    if not rows:
        raise SystemExit(f"curves: no retrain curves in {', '.join(args.report)} "
                         "(rescore with --retrain-eval-at STEPS ... records them)")
    names = list(dict.fromkeys(r[1] for r in rows))
    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 6.4), sharex=True, squeeze=False)
    cmap = plt.get_cmap("tab10")
    for col, name in enumerate(names):
        top, bottom = axes[0][col], axes[1][col]
        labelled = set()
        mine = [r for r in rows if r[1] == name]
        for _env, _, seed, j, steps, true, learned in mine:
            c, lbl = cmap(seed % 10), f"seed {seed}" + (f", retrain {j}" if j else "")
            top.plot(steps, true, marker="o", ms=3, color=c, label=None if lbl in labelled else lbl)
            labelled.add(lbl)   # a run drawn from two files (two spans of its steps) is named once
            if learned is not None:
                bottom.plot(*learned, marker="o", ms=3, color=c)
        top.set_title(f"{mine[-1][0]}\n{name.replace(' (same retrain protocol)', '')}", fontsize=9)
        for ax in (top, bottom):
            ax.axhline(1.0, color="k", linewidth=0.6, linestyle=":")
            ax.grid(alpha=0.3)
        bottom.set_xlabel("retrain env steps")
        top.legend(fontsize=7)
        if name.startswith("reference"):
            bottom.text(0.5, 0.5, "true reward: the top row", ha="center", va="center", transform=bottom.transAxes)
    axes[0][0].set_ylabel("normalised true return")
    axes[1][0].set_ylabel("normalised learned return\n(1 = demonstrations under g)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    log(f"wrote {args.out}")
    return 0
