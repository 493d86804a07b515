"""evojax_rl.across_seeds: the one definition of a sweep's figures, and the report's band for few seeds."""

from __future__ import annotations

import numpy as np
import pytest

from evojax_rl import across_seeds


def test_mean_over_seeds_and_std_across_them():
    figure = across_seeds.summarize([500.0, 120.25, 500.0, 442.0], seeds=[0, 1, 2, 5])
    assert figure.seeds == (0, 1, 2, 5) and figure.values == (500.0, 120.25, 500.0, 442.0)
    assert figure.mean == pytest.approx(390.5625)
    assert figure.std == pytest.approx(np.std([500.0, 120.25, 500.0, 442.0]))   # ddof 0: the seeds' own spread
    assert across_seeds.describe(figure) == ("390.6 ± 157.9 (mean ± std over 4 seeds; per seed 0: 500.0, 1: 120.2, "
                                             "2: 500.0, 5: 442.0)")
    assert across_seeds.describe(across_seeds.summarize([388.04], seeds=[3])) == "388.0 (seed 3 alone)"
    assert across_seeds.summarize(np.array([1.0, 3.0])).seeds == (0, 1)
    with pytest.raises(ValueError, match=r"^summarize: 2 values for 3 seeds \[0, 1, 2\]$"):
        across_seeds.summarize([1.0, 2.0], seeds=[0, 1, 2])
    with pytest.raises(ValueError, match=r"^summarize needs at least one seed's value, got none$"):
        across_seeds.summarize([])


def test_bootstrap_interval_stays_within_the_seeds_where_mean_plus_1_96_sd_does_not():
    # Three seeds at CartPole's maximum of 500 and one that failed: mean ± 1.96 sd leaves [0, 500].
    values = np.array([500.0, 500.0, 500.0, 0.0])
    assert values.mean() + 1.96 * values.std(ddof=1) > 500
    low, high = across_seeds.bootstrap_interval(values)
    assert 0.0 <= low < values.mean() < high <= 500.0
    spread = np.array([1.0, 2.5, 4.0, 9.0, 13.0, 21.0])
    band = across_seeds.bootstrap_interval(spread)
    assert band == across_seeds.bootstrap_interval(spread)                 # seeded: the same band every time
    assert spread.min() < band[0] < band[1] < spread.max()
    # Two seeds: the resampled means are a, (a + b) / 2 and b with chances 1/4, 1/2, 1/4: the band is min-max.
    assert across_seeds.bootstrap_interval([3.0, 7.0]) == (3.0, 7.0)
    assert across_seeds.bootstrap_interval([4.5]) == (4.5, 4.5)
    # Curves: one band per evaluation, each that of its column alone.
    curves = np.array([[0.0, 10.0, 500.0], [20.0, 30.0, 500.0], [40.0, 90.0, 0.0]])
    low, high = across_seeds.bootstrap_interval(curves)
    assert low.shape == high.shape == (3,)
    for column in range(3):
        single = across_seeds.bootstrap_interval(curves[:, column])
        assert (low[column], high[column]) == pytest.approx(tuple(map(float, single)))
        assert curves[:, column].min() <= low[column] <= high[column] <= curves[:, column].max()
    with pytest.raises(ValueError, match=r"^confidence must lie in \(0, 1\), got 95$"):
        across_seeds.bootstrap_interval(values, confidence=95)


def test_describe_with_the_interval():
    figure = across_seeds.summarize([3.0, 7.0], seeds=[0, 1])
    assert across_seeds.describe(figure, interval=True) == (
        "5.0 ± 2.0 (mean ± std over 2 seeds; 95 % bootstrap interval of the mean 3.0 to 7.0; per seed 0: 3.0, 1: 7.0)")
