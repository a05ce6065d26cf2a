"""bench/bench_ros.py's A/B summary: the median of paired ratios with a bootstrap interval."""
from __future__ import annotations

import math
import statistics

from bench.bench_ros import ab_rows, median_interval


def test_median_interval():
    assert median_interval([1.0] * 10) == (1.0, 1.0)
    assert all(math.isnan(x) for x in median_interval([1.0]))
    vals = [float(v) for v in range(1, 101)]
    lo, hi = median_interval(vals)
    assert lo < statistics.median(vals) < hi and 35 < lo and hi < 66
    wide = median_interval(vals[::10])          # fewer pairs: a wider interval
    assert wide[1] - wide[0] > hi - lo
    assert median_interval(vals) == (lo, hi)    # seeded: the same figures each run


def test_ab_rows_reports_the_interval_and_the_count_below_one():
    pairs = [{"off": {"steps_per_s": 100.0, "lossless": True},
              "on": {"steps_per_s": s, "lossless": True}} for s in (90.0, 95.0, 105.0, 97.0)]
    text = ab_rows(pairs, "Fast DDS profile A/B", "unbounded", "bounded")
    assert "4 interleaved pairs" in text and "median of paired ratios 0.960" in text
    assert "95 % bootstrap interval 0.900-1.050" in text and "3 of 4 below 1" in text
    assert "recorded == published in every run" in text
