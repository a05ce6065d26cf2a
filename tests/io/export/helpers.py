"""Small TransitionColumns for the export tests (no bag needed)."""
from __future__ import annotations

import numpy as np

from mce_irl_ros.io.export.common import make_columns

FIELDS = ("state", "action", "next_state", "episode_id", "step", "reward", "done", "truncated",
          "stamp_ns")


def columns(lengths=(3, 4), episode_ids=(7, 9), dim=2, discrete=True, rewards=True, seed=0,
            period_ns=50_000_000):
    """Episodes of chained states (next_state[t] == state[t+1]); the first ends done, the last
    truncated; header stamps every ``period_ns``."""
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in FIELDS}
    for e, length in zip(episode_ids, lengths, strict=True):
        s = rng.normal(size=(length + 1, dim))
        for t in range(length):
            rows["state"].append(s[t])
            rows["next_state"].append(s[t + 1])
            rows["action"].append([float(rng.integers(3))] if discrete else rng.normal(size=2))
            rows["episode_id"].append(e)
            rows["step"].append(t)
            rows["reward"].append(rng.normal() if rewards else np.nan)
            rows["done"].append(e == episode_ids[0] and t == length - 1)
            rows["truncated"].append(e == episode_ids[-1] and t == length - 1)
            rows["stamp_ns"].append(10**9 + t * period_ns)
    return make_columns("memory", "test", **{k: np.array(v) for k, v in rows.items()})


def assert_same(a, b, fields=FIELDS):
    for k in fields:
        x, y = getattr(a, k), getattr(b, k)
        assert x.shape == y.shape, (k, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (k, x, y)
