"""The state-space benchmark's ceiling of likelihood-ratio model selection
(benchmarks/statespace_em.py, ``separability``): the figures docs/analysis.md quotes."""

from __future__ import annotations

from _benchmarks import load_benchmark

bench = load_benchmark("statespace_em")


def test_the_best_threshold_is_the_best_of_the_smaller_share_right():
    # worked by hand: at 2 all four two-state values are above and 3 of 4 one-state values at or
    # below (0.75); no threshold gets both shares to 1; 15 of the 16 pairs are ordered
    out = bench.separability([3.0, 4.0, 5.0, 6.0], [0.0, 1.0, 2.0, 3.5])
    assert out["best_min_correct"] == 0.75 and out["threshold"] == 2.0
    assert out["auc"] == round(15 / 16, 3)


def test_separated_and_identical_statistics():
    apart = bench.separability([10.0, 11.0, 12.0], [0.0, 1.0, 2.0])
    assert apart["best_min_correct"] == 1.0 and apart["auc"] == 1.0
    assert apart["two_state_above_q95"] == 1.0
    same = bench.separability([1.0, 1.0], [1.0, 1.0])  # nothing tells them apart
    assert same["auc"] == 0.5 and same["best_min_correct"] == 0.0


def test_the_exact_null_test_uses_the_one_state_95th_percentile():
    # worked by hand, not with the benchmark's own np.quantile: the one-state values 0, 1, ...,
    # 19 have their 95th percentile (linear interpolation, Hyndman & Fan type 7) at position
    # 0.95 x 19 = 18.05, so 18.05; of the two-state values, 18.1 and 30 are above it
    out = bench.separability([10.0, 18.0, 18.1, 30.0], [float(v) for v in range(20)])
    assert out["one_state_q95"] == 18.05
    assert out["two_state_above_q95"] == 0.5
