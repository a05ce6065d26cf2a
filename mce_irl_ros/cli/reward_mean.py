"""reward_mean: one reward from the nets of several learner runs, standardised on the demonstrations.

An AIRL reward of one run can be exploited by a policy trained from scratch on it, and which
runs' rewards are is a matter of their seeds (docs/benchmarks.md, "Swimmer: the mean of
several AIRL seeds' rewards"). This tool writes the mean of several saved reward nets (the
learner's ``net_output`` files of runs with other ``seed`` values, or their snapshots), each
standardised by its mean and standard deviation on the demonstrations' states first, so that
every run weighs the same whatever the scale of its g:

    r(s) = 1/K  sum_k (g_k(s) - mu_k) / sd_k

The result is a :class:`~mce_irl_ros.core.reward_nets.MeanRewardNet` in one safetensors file
(members and statistics together; ``core.reward_nets.load_reward_net`` rebuilds it), the same
class the learner publishes with ``reward_mean_of_snapshots``. The demonstrations' states are
the ``state`` of every Transition in ``--bags`` (the bags the runs learned from); malformed
transitions are counted and dropped, a truncated bag is read up to its last intact chunk.

    reward_mean runs/s0.net.safetensors runs/s1.net.safetensors runs/s2.net.safetensors \\
        --bags bags/swimmer -o runs/mean3.net.safetensors

It prints each member's statistics and how far the members agree (Pearson correlations on the
demonstrations' states). Exit status: 0 written, 1 a file could not be used (named), 2 usage.
"""
from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mce_irl_ros.io.bag import TRANSITION_TYPE  # the type the states are read from
from mce_irl_ros.io.files import json_dumps


class RewardMeanError(Exception):
    """A file that cannot be used; the message names it and what was wrong."""


def _sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def read_states(bags: Sequence[str], topic: str | None = None) -> tuple[np.ndarray, dict]:
    """The ``state`` of every well-formed Transition in ``bags`` as one ``(n, d)`` float64
    array, and a report: transitions read and dropped per bag, and the bag reader's notes
    (a truncated file, a missing one).  RewardMeanError names the bag when it cannot be read,
    has no Transition topic (or not ``topic``), or has states of another length than the
    bags before it."""
    from mce_irl_ros.io.bag import BagError, NoTransitionTopicError, read_transitions
    from mce_irl_ros.ros import conversions as conv

    dim: list[int] = []

    def well_formed(rec) -> bool:
        try:
            n_act = len(rec.msg.action)   # any task's actions: only the states matter here
            td = conv.transition_from_msg(rec.msg, state_dim=None, action_dim=n_act if n_act > 1
                                          else conv.CONTINUOUS_ACTION_DIM)
        except conv.ConversionError:
            return False
        d = np.asarray(td.state).shape[0]
        if not dim:
            dim.append(d)
        if d != dim[0]:
            raise RewardMeanError(
                f"bag {rec.bag} topic {rec.topic!r}: a state of {d} elements, the "
                f"states before it have {dim[0]} (recorded for another task?)")
        return True

    try:
        cols = read_transitions(list(bags), topic=topic, accept=well_formed)
    except NoTransitionTopicError as exc:
        raise RewardMeanError(str(exc)) from None
    except BagError as exc:
        raise RewardMeanError(f"cannot read bag {exc.file or list(bags)}: {exc}") from None
    report = {"bags": [{"bag": r.bag, "topics": r.topics, "transitions": r.kept,
                        "dropped_malformed": r.dropped, "notes": r.notes} for r in cols.reports]}
    if len(cols) < 2:
        raise RewardMeanError(f"bags {list(bags)}: {len(cols)} usable transitions; the standardisation "
                              "needs two or more states")
    return cols.state, report


def load_members(paths: Sequence[str], obs_dim: int | None = None) -> list:
    """The reward nets saved in ``paths`` (``core.reward_nets.save_reward_net`` files, read as
    safetensors: nothing is unpickled), checked as the learner's ``reward_net`` is
    (``adversarial_pipeline.load_served_net``).  RewardMeanError names a file that is missing,
    not a reward net, not state-only (the mean is standardised on states alone), or (``obs_dim``
    given) not a reward of the bags' ``obs_dim``-element states."""
    from mce_irl_ros.learning.adversarial_pipeline import load_served_net

    nets = []
    for p in paths:
        try:
            nets.append(load_served_net(p, obs_dim=obs_dim, states_of="the bags'").net)
        except ValueError as exc:
            raise RewardMeanError(str(exc)) from None
    return nets


def build_mean(paths: Sequence[str], states: np.ndarray):
    """``(MeanRewardNet, member functions)`` of the nets in ``paths`` standardised on ``states``.
    RewardMeanError names a member whose input size is not the states' or that is constant on them."""
    from mce_irl_ros.core.reward_nets import (
        MeanRewardNet,
        numpy_reward_test,
        reward_standardisation,
    )

    nets = load_members(paths, obs_dim=states.shape[1])
    fns, stats = [], []
    for p, net in zip(paths, nets):
        fn = numpy_reward_test(net)
        try:   # one member at a time, so that the error names its file (states: >= 2 rows, read_states)
            stats.append(reward_standardisation([fn], states)[0])
        except ValueError as exc:
            raise RewardMeanError(f"reward net {p} is constant or non-finite on the demonstrations' states "
                                  f"({exc})") from None
        fns.append(fn)
    mean = MeanRewardNet(nets, [m for m, _ in stats], [sd for _, sd in stats])
    return mean, fns


def agreement(fns: Sequence, states: np.ndarray) -> np.ndarray:
    """Pearson correlations of the members' rewards on ``states`` (K x K)."""
    g = np.stack([np.asarray(fn(states), dtype=np.float64).reshape(-1) for fn in fns])
    return np.atleast_2d(np.corrcoef(g))


def write_mean(paths: Sequence[str], bags: Sequence[str], out: str, *, topic: str | None = None,
               force: bool = False, log=print) -> dict:
    """Build the mean of ``paths`` on ``bags``' states and save it to ``out`` (atomically:
    a crash leaves no half-written file).  Returns what was done (the CLI prints it)."""
    from mce_irl_ros.io.reward_nets import save_reward_net

    paths = [str(p) for p in paths]
    if len(paths) < 2:
        raise RewardMeanError(f"{len(paths)} reward net given; a mean needs two or more")
    resolved = [Path(p).resolve() for p in paths]
    if len(set(resolved)) != len(resolved):
        raise RewardMeanError(f"a reward net is given twice: {paths}")
    out_p = Path(out)
    if out_p.resolve() in resolved:
        raise RewardMeanError(f"output {out} is one of the input nets; write the mean to a new file")
    if out_p.exists() and not force:
        raise RewardMeanError(f"output {out} exists (--force replaces it)")
    states, report = read_states(bags, topic)
    for b in report["bags"]:
        log(f"{b['bag']}: {b['transitions']} transitions on {b['topics']}"
            + (f", {b['dropped_malformed']} malformed dropped" if b["dropped_malformed"] else "")
            + "".join(f"; {n}" for n in b["notes"]))
    mean, fns = build_mean(paths, states)
    corr = agreement(fns, states)
    shift, scale = mean.shift.tolist(), mean.scale.tolist()
    meta = {"reward": "the mean of the members' reward_test, each standardised by its mean / std on "
                      "the demonstrations' states (mce_irl_ros reward_mean)",
            "members": json_dumps([{"file": p, "sha256": _sha256(Path(p))} for p in paths]),
            "bags": json_dumps([str(b) for b in bags]), "n_states": str(states.shape[0]),
            "shift": json_dumps(shift), "scale": json_dumps(scale)}
    save_reward_net(out_p, mean, metadata=meta)   # atomic (io.files): no half-written file
    off = corr[~np.eye(len(paths), dtype=bool)]
    for p, mu, sd in zip(paths, shift, scale):
        log(f"member {p}: mean {mu:.4g}, std {sd:.4g} on the {states.shape[0]} demonstration states")
    log(f"members' agreement on those states: Pearson r {off.min():.2f} to {off.max():.2f} "
        f"(mean {off.mean():.2f})")
    log(f"wrote {out} (the standardised mean of {len(paths)} reward nets)")
    return {"out": str(out_p), "n_states": int(states.shape[0]), "shift": shift, "scale": scale,
            "correlation": corr.tolist(), "bags": report["bags"]}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reward_mean", description=(
        "Write the mean of several saved reward nets (learner net_output files), each standardised on "
        "the demonstrations' states, as one reward net file."))
    ap.add_argument("nets", nargs="+", help="reward net files (safetensors, core.reward_nets.save_reward_net)")
    ap.add_argument("--bags", nargs="+", required=True, help="the demonstration bags the runs learned from")
    ap.add_argument("-o", "--output", required=True, help="where to write the mean (safetensors)")
    ap.add_argument("--topic", default=None, help=f"the {TRANSITION_TYPE} topic (default: every one)")
    ap.add_argument("--force", action="store_true", help="replace an existing output file")
    ap.add_argument("--json", action="store_true", help="also print the summary as JSON")
    args = ap.parse_args(argv)
    try:
        done = write_mean(args.nets, args.bags, args.output, topic=args.topic, force=args.force)
    except (RewardMeanError, OSError) as exc:   # a file named in the message: nothing written
        print(f"reward_mean: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json_dumps(done, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
