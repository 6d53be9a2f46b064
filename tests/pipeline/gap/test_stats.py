"""The reality-gap statistics against known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metanav.core.errors import OptionError
from metanav.pipeline.errors import GapError
from metanav.pipeline.gap.stats import (
    DynamicsOptions,
    benjamini_hochberg,
    bootstrap_difference,
    compare_dynamics,
    compare_visitation,
    jensen_shannon,
    mc_goodness_of_fit,
    mc_homogeneity,
    mean_band,
    resamples_needed,
    total_variation,
)


def test_total_variation_of_hand_made_distributions() -> None:
    p = np.array([0.5, 0.5, 0.0])
    q = np.array([0.0, 0.5, 0.5])
    assert total_variation(p, q) == pytest.approx(0.5)
    assert total_variation(p, p) == 0.0
    # counts are normalised first: (2, 2, 0) is p
    assert total_variation(np.array([2, 2, 0]), q) == pytest.approx(0.5)
    assert total_variation(np.array([1.0, 0.0]), np.array([0.0, 1.0])) == pytest.approx(1.0)


def test_jensen_shannon_of_hand_made_distributions() -> None:
    # disjoint supports: divergence 1 bit, distance 1
    assert jensen_shannon(np.array([1.0, 0.0]), np.array([0.0, 1.0])) == pytest.approx(1.0)
    # p = (1, 0), q = (1/2, 1/2): m = (3/4, 1/4)
    # KL(p||m) = log2(4/3); KL(q||m) = 1/2 log2(2/3) + 1/2 log2(2)
    kl_p = math.log2(4 / 3)
    kl_q = 0.5 * math.log2(0.5 / 0.75) + 0.5 * math.log2(0.5 / 0.25)
    expected = math.sqrt(0.5 * kl_p + 0.5 * kl_q)
    assert jensen_shannon(np.array([1.0, 0.0]), np.array([0.5, 0.5])) == pytest.approx(expected)
    # vectorised over rows
    rows = jensen_shannon(np.array([[1, 0], [3, 3]]), np.array([[0, 1], [1, 1]]))
    assert rows == pytest.approx([1.0, 0.0])


def test_goodness_of_fit_statistic_is_the_g_statistic() -> None:
    counts = np.array([7, 2, 1])
    probs = np.array([0.5, 0.3, 0.2])
    expected = 10 * probs
    g = 2 * sum(o * math.log(o / e) for o, e in zip(counts, expected, strict=True))
    stat, p = mc_goodness_of_fit(counts, probs, 999, np.random.default_rng(0))
    assert stat == pytest.approx(g)
    assert 1 / 1000 <= p <= 1.0


def test_goodness_of_fit_p_values_are_uniform_under_the_null() -> None:
    probs = np.array([0.4, 0.3, 0.2, 0.1])
    rng = np.random.default_rng(12345)
    pvalues = np.array(
        [mc_goodness_of_fit(rng.multinomial(60, probs), probs, 499, rng)[1] for _ in range(400)]
    )
    # A valid test: P(p <= alpha) about alpha (binomial sd at 400 draws: ~1.1 and ~2.5 points).
    assert np.mean(pvalues <= 0.05) == pytest.approx(0.05, abs=0.035)
    assert np.mean(pvalues <= 0.5) == pytest.approx(0.5, abs=0.08)
    assert np.mean(pvalues) == pytest.approx(0.5, abs=0.05)


def test_goodness_of_fit_p_value_is_small_for_another_distribution() -> None:
    rng = np.random.default_rng(7)
    counts = rng.multinomial(40, [0.1, 0.2, 0.3, 0.4])
    _, p = mc_goodness_of_fit(counts, np.array([0.4, 0.3, 0.2, 0.1]), 4999, rng)
    assert p < 0.001


def test_goodness_of_fit_refuses_zero_null_probability() -> None:
    with pytest.raises(GapError, match="pseudo-count"):
        mc_goodness_of_fit(np.array([1, 1]), np.array([1.0, 0.0]), 9, np.random.default_rng(0))


def test_homogeneity_p_values_are_uniform_under_the_null() -> None:
    probs = np.array([0.5, 0.25, 0.15, 0.1])
    rng = np.random.default_rng(2024)
    pvalues = np.array(
        [
            mc_homogeneity(rng.multinomial(40, probs), rng.multinomial(80, probs), 499, rng)[1]
            for _ in range(400)
        ]
    )
    assert np.mean(pvalues <= 0.05) == pytest.approx(0.05, abs=0.035)
    assert np.mean(pvalues <= 0.5) == pytest.approx(0.5, abs=0.08)


def test_homogeneity_detects_a_shift_and_a_novel_next_state() -> None:
    rng = np.random.default_rng(3)
    _, p = mc_homogeneity(np.array([2, 18, 0]), np.array([30, 10, 0]), 4999, rng)
    assert p < 0.001
    # a next state the exploration never saw, often in the trials
    _, p_novel = mc_homogeneity(np.array([10, 0, 10]), np.array([40, 0, 0]), 4999, rng)
    assert p_novel < 0.001
    # identical proportions: nothing to find
    stat, p_same = mc_homogeneity(np.array([5, 5]), np.array([10, 10]), 999, rng)
    assert stat == pytest.approx(0.0)
    assert p_same == 1.0


def test_homogeneity_of_a_single_next_state_is_one() -> None:
    assert mc_homogeneity(np.array([4, 0]), np.array([9, 0]), 99, np.random.default_rng(0)) == (
        0.0,
        1.0,
    )


def test_benjamini_hochberg_against_a_hand_computed_case() -> None:
    p = np.array([0.01, 0.04, 0.03, 0.005, 0.20])
    # sorted: 0.005, 0.01, 0.03, 0.04, 0.20 ; p*m/rank: 0.025, 0.025, 0.05, 0.05, 0.20
    # then cumulative minimum from the top: 0.025, 0.025, 0.05, 0.05, 0.20
    q = benjamini_hochberg(p)
    assert q == pytest.approx([0.025, 0.05, 0.05, 0.025, 0.20])
    assert list(q <= 0.05) == [True, True, True, True, False]
    assert list(q <= 0.03) == [True, False, False, True, False]


def test_bootstrap_interval_covers_a_known_difference() -> None:
    rng = np.random.default_rng(11)
    covered = 0
    for _ in range(300):
        real = rng.normal(3.0, 1.0, 10)
        sim = rng.normal(1.0, 1.0, 100)
        interval = bootstrap_difference(real, sim, resamples=2000, seed=int(rng.integers(1e9)))
        covered += interval.low <= 2.0 <= interval.high
    # nominal 95 % (285 of 300): the bootstrap-t covers 281; the percentile interval, too narrow
    # with 10 runs, covered 270 here
    assert covered >= 275
    one = bootstrap_difference(np.array([3.0, 4.0]), np.array([1.0, 1.0, 1.0]), 500, seed=1)
    assert one.estimate == pytest.approx(2.5)
    assert 2.0 <= one.low <= 2.5 <= one.high <= 3.0
    assert bootstrap_difference(np.array([3.0, 4.0]), np.array([1.0]), 500, seed=1) == (
        bootstrap_difference(np.array([3.0, 4.0]), np.array([1.0]), 500, seed=1)
    )


def test_mean_band_holds_the_mean_of_simulated_runs() -> None:
    rng = np.random.default_rng(5)
    sim = rng.normal(0.0, 1.0, (200, 50))
    low, high = mean_band(sim, n_real=10, resamples=2000, seed=0)
    # the mean of 10 N(0, 1) lies in +-1.96/sqrt(10) = +-0.62
    assert np.median(high) == pytest.approx(0.62, abs=0.08)
    assert np.median(low) == pytest.approx(-0.62, abs=0.08)
    fresh = rng.normal(0.0, 1.0, (10, 50)).mean(axis=0)
    assert np.mean((fresh >= low) & (fresh <= high)) >= 0.8


def _world(rng: np.random.Generator, size: int = 4) -> np.ndarray:
    probs = rng.dirichlet(np.ones(size), size=(size, 2))
    return np.asarray(probs)


def test_compare_dynamics_flags_the_changed_pair_only() -> None:
    rng = np.random.default_rng(99)
    probs = _world(rng)
    explored = np.zeros((4, 2, 4), dtype=np.int64)
    trial = np.zeros((4, 2, 4), dtype=np.int64)
    for s in range(4):
        for a in range(2):
            explored[s, a] = rng.multinomial(200, probs[s, a])
            trial[s, a] = rng.multinomial(60, probs[s, a])
    trial[2, 1] = rng.multinomial(60, np.array([0.0, 0.0, 0.0, 1.0]))  # a blocked passage
    trial[3, 0] = [1, 1, 0, 0]  # too few to test
    explored[1, 1] = 0  # never tried in exploration
    result = compare_dynamics(trial, explored, DynamicsOptions(resamples=999, seed=4))
    flagged = result.pairs[result.pairs["flagged"]]
    assert [(int(r.state), int(r.action)) for r in flagged.itertuples()] == [(2, 1)]
    assert result.pairs.iloc[0][["state", "action"]].tolist() == [2, 1]  # ranked by JS first
    assert result.tested == 6
    assert list(result.unexplored.itertuples(index=False, name=None)) == [(1, 1, 60)]
    untested = result.pairs[~result.pairs["tested"]]
    assert untested[["state", "action"]].values.tolist() == [[3, 0]]
    # same seed, same answer
    again = compare_dynamics(trial, explored, DynamicsOptions(resamples=999, seed=4))
    assert again.pairs.equals(result.pairs)


def test_compare_dynamics_lists_novel_next_states_and_tests_them_by_goodness_of_fit() -> None:
    explored = np.zeros((3, 1, 3), dtype=np.int64)
    trial = np.zeros((3, 1, 3), dtype=np.int64)
    explored[0, 0] = [50, 50, 0]
    trial[0, 0] = [5, 5, 10]
    result = compare_dynamics(
        trial, explored, DynamicsOptions(method="goodness-of-fit", resamples=999)
    )
    assert result.novel.values.tolist() == [[0, 0, 2, 10]]
    assert bool(result.pairs.loc[0, "flagged"])
    assert result.pairs.loc[0, "tv"] == pytest.approx(0.5)


def test_compare_dynamics_refuses_other_maps_and_no_overlap() -> None:
    with pytest.raises(GapError, match="another map"):
        compare_dynamics(np.zeros((3, 8, 3), np.int64), np.zeros((4, 8, 4), np.int64))
    trial = np.zeros((2, 1, 2), dtype=np.int64)
    explored = np.zeros((2, 1, 2), dtype=np.int64)
    trial[0, 0, 1] = 3
    explored[1, 0, 0] = 3
    with pytest.raises(GapError, match="share no states"):
        compare_dynamics(trial, explored)


def test_visitation_test_is_null_for_exchangeable_runs_and_finds_a_shift() -> None:
    rng = np.random.default_rng(8)
    occupancy = np.array([0.4, 0.3, 0.2, 0.1])
    pvalues = np.array(
        [
            compare_visitation(
                rng.multinomial(500, occupancy, size=8),
                rng.multinomial(500, occupancy, size=60),
                resamples=199,
                seed=i,
            ).p
            for i in range(200)
        ]
    )
    assert np.mean(pvalues <= 0.05) == pytest.approx(0.05, abs=0.04)
    assert np.mean(pvalues) == pytest.approx(0.5, abs=0.06)
    sim = rng.multinomial(500, occupancy, size=60)
    result = compare_visitation(rng.multinomial(500, occupancy, size=8), sim, 99, seed=0)
    assert result.real.sum() == pytest.approx(1.0)
    shifted = rng.multinomial(500, [0.25, 0.25, 0.25, 0.25], size=8)
    moved = compare_visitation(shifted, sim, resamples=999, seed=0)
    assert moved.p < 0.01
    assert moved.tv == pytest.approx(total_variation(moved.real, moved.sim))


def test_resamples_reach_the_first_bh_threshold() -> None:
    # 300 tests at FDR 0.05: the first BH threshold is 0.05 / 300; 1 / (B + 1) must be below it
    assert resamples_needed(300, DynamicsOptions(resamples=999)) == 12000
    assert resamples_needed(10, DynamicsOptions(resamples=999)) == 999
    assert 1 / (resamples_needed(300, DynamicsOptions()) + 1) < 0.05 / 300


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"method": "exact"}, r"^method='exact' must be one of homogeneity, goodness-of-fit$"),
        ({"statistic": "t"}, r"^statistic='t' must be one of g, chi2$"),
        ({"min_count": 0}, r"^min_count=0 must be at least 1$"),
        ({"fdr": 1.0}, r"^fdr=1\.0 must lie strictly between 0 and 1$"),
        ({"resamples": 9}, r"^resamples=9 must be at least 99 \(a Monte Carlo p-value is a"),
    ],
)
def test_bad_dynamics_options_name_the_argument(options: dict[str, object], message: str) -> None:
    with pytest.raises(GapError, match=message) as err:
        DynamicsOptions(**options)  # type: ignore[arg-type]
    assert isinstance(err.value, OptionError) and err.value.argument == next(iter(options))


def test_samples_to_resolve_a_divergence() -> None:
    from metanav.pipeline.gap.stats import samples_to_resolve

    # pooled (4 + 4) / 16 = 1/2 on two next states: sum sqrt(p (1 - p)) = 1; tv 0.5 ->
    # n = 1 / (2 pi 0.25^2) = 2.55 -> 3 tries
    assert samples_to_resolve(np.array([8, 0]), np.array([0, 8]), 0.5) == 3
    # a quarter of the divergence needs 16 times the tries: n = 1 / (2 pi 0.0625^2) = 40.7
    assert samples_to_resolve(np.array([8, 0]), np.array([0, 8]), 0.125) == 41
    assert samples_to_resolve(np.array([5, 0]), np.array([7, 0]), 0.0) == 0


def test_reward_ratio_is_the_ratio_of_means_with_an_interval_around_it() -> None:
    from metanav.pipeline.gap.predict import reward_ratio

    real = np.array([2.0, 4.0, 3.0, 5.0, 1.0])
    sim = np.array([1.0, 3.0, 2.0, 2.0])
    ratio = reward_ratio(real, sim)
    assert ratio["estimate"] == pytest.approx(3.0 / 2.0)
    assert ratio["low"] < 1.5 < ratio["high"]
    assert reward_ratio(real, np.zeros(4)) == {"estimate": None, "low": None, "high": None}
    # one repeated value on each side: no spread for BCa, the percentile interval is a point
    flat = reward_ratio(np.full(5, 2.0), np.full(4, 4.0))
    assert flat["estimate"] == flat["low"] == flat["high"] == pytest.approx(0.5)
