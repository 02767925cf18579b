"""The frontier search's statistics: the exact test, bisection on a monotone toy, caps."""

from math import comb

import pytest

from marmot_hub.frontier import Bisection, frontier_intensities, killed, one_sided_fisher


def test_fisher_against_hand_computed_tails():
    # 3 of 3 mutant laps OOB, 0 of 3 original: only one table is as extreme, 1 / C(6, 3)
    assert one_sided_fisher(3, 3, 0, 3) == pytest.approx(1 / 20)
    # 0 OOB on either side: nothing to explain, p = 1
    assert one_sided_fisher(0, 5, 0, 5) == 1.0
    # 4 of 10 vs 0 of 10: P(X >= 4), X ~ Hypergeom(20 laps, 4 OOB, 10 drawn) = C(4,4) C(16,6) / C(20,10)
    assert one_sided_fisher(4, 10, 0, 10) == pytest.approx(comb(16, 6) / comb(20, 10))
    with pytest.raises(ValueError, match="6 OOB laps out of 5"):
        one_sided_fisher(6, 5, 0, 5)


def test_killed_needs_significance_not_just_more_failures():
    assert killed(4, 4, 0, 4) == (True, pytest.approx(1 / 70))
    assert killed(2, 4, 0, 4)[0] is False  # p = 3/14: more failures, but not significantly
    assert killed(10, 10, 3, 10)[0] is True and killed(4, 10, 3, 10)[0] is False


def test_bisection_finds_the_weakest_value_of_a_monotone_toy():
    calls = []

    def fails(x):
        calls.append(x)
        return x >= 0.37

    search = Bisection(fails, weak=0.0, strong=1.0, steps=6)
    weakest, strongest_not = search.run()
    assert strongest_not < 0.37 <= weakest and weakest - strongest_not == pytest.approx(1 / 64)
    assert len(calls) == len(set(calls)) == 8  # the two ends, then one probe per step
    assert search.run() == (weakest, strongest_not) and len(calls) == 8  # probes are remembered


def test_bisection_on_a_log_scale_and_at_the_caps():
    weakest, below = Bisection(lambda lr: lr >= 3e-3, weak=1e-4, strong=1e-1, steps=8, log=True).run()
    assert below < 3e-3 <= weakest and weakest / below < 1.05
    assert Bisection(lambda x: False, weak=0, strong=5).run() == (None, 5)  # never fails up to its cap
    assert Bisection(lambda x: True, weak=0, strong=5).run() == (0, None)  # fails even at the weak end


def test_frontier_intensities_from_measured_rates():
    assert frontier_intensities({1: 0.0, 2: 0.1, 3: 0.5, 4: 0.9, 5: 1.0}) == (4, 2)
    assert frontier_intensities({1: 0.0, 2: 0.3}) == (None, 1)
    assert frontier_intensities({1: 0.9, 2: 1.0}) == (1, None)
