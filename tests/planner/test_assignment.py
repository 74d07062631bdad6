"""Assignments against brute force over every permutation of small random instances."""

import itertools

import numpy as np
import pytest

from planner.assignment import (
    assign,
    bottleneck_assignment,
    bottleneck_lower_bound,
    bottleneck_matching,
    index_assignment,
    min_sum_assignment,
)
from planner.errors import InputError


def _brute_force(start, end):
    """(min total, min longest leg, min total among the assignments with that longest leg)."""
    best_sum, best_max, best_sum_at_max = np.inf, np.inf, np.inf
    for perm in itertools.permutations(range(len(start))):
        legs = np.linalg.norm(end[list(perm)] - start, axis=1)
        best_sum = min(best_sum, legs.sum())
        if legs.max() < best_max - 1e-12:
            best_max, best_sum_at_max = legs.max(), legs.sum()
        elif abs(legs.max() - best_max) <= 1e-12:
            best_sum_at_max = min(best_sum_at_max, legs.sum())
    return best_sum, best_max, best_sum_at_max


@pytest.mark.parametrize("seed", range(15))
def test_min_sum_and_bottleneck_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    start, end = rng.uniform(-10, 10, (6, 3)), rng.uniform(-10, 10, (6, 3))
    best_sum, best_max, best_sum_at_max = _brute_force(start, end)
    columns, legs = min_sum_assignment(start, end)
    assert legs.sum() == pytest.approx(best_sum)
    columns, legs = bottleneck_assignment(start, end)
    assert sorted(columns) == list(range(6))
    assert legs.max() == pytest.approx(best_max)
    assert legs.sum() == pytest.approx(best_sum_at_max)
    np.testing.assert_allclose(legs, np.linalg.norm(end[columns] - start, axis=1))


@pytest.mark.parametrize("seed", range(40))
def test_bottleneck_matching_is_the_brute_force_minimax(seed):
    # integer distances: ties everywhere, and the lower bound is often not the answer
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    distances = rng.integers(0, 12, (n, n)).astype(np.float64)
    best = min(distances[np.arange(n), list(perm)].max() for perm in itertools.permutations(range(n)))
    match, bottleneck_m = bottleneck_matching(distances)
    assert sorted(match) == list(range(n))
    assert bottleneck_m == best
    assert distances[np.arange(n), match].max() == best


def test_bottleneck_matching_beyond_the_lower_bound():
    # drones 0 and 1 both need target 0 within the lower bound (2): one of them must go 9 m
    distances = np.array([[1.0, 9.0, 9.0], [1.0, 9.0, 9.0], [9.0, 1.0, 2.0]])
    assert bottleneck_lower_bound(distances) == 2.0
    match, bottleneck_m = bottleneck_matching(distances)
    assert sorted(match) == [0, 1, 2] and bottleneck_m == 9.0


def test_bottleneck_trades_total_for_the_longest_leg():
    # s1 = e1 = origin; s2 = (3, 0, 0); e2 on both |e2| = 3 and |e2 - s2| = 5:
    # x^2 + y^2 = 9 and (x - 3)^2 + y^2 = 25  =>  x = -7/6, y = sqrt(275) / 6
    # identity: legs 0 and 5 (total 5, longest 5); swapped: legs 3 and 3 (total 6, longest 3)
    start = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    end = np.array([[0.0, 0, 0], [-7 / 6, np.sqrt(275) / 6, 0]])
    columns, legs = min_sum_assignment(start, end)
    assert list(columns) == [0, 1]
    np.testing.assert_allclose(legs, [0.0, 5.0])
    columns, legs = bottleneck_assignment(start, end)
    assert list(columns) == [1, 0]
    np.testing.assert_allclose(legs, [3.0, 3.0])


def test_index_assignment_and_dispatch():
    start = np.array([[0.0, 0, 0], [1, 0, 0]])
    end = np.array([[1.0, 0, 0], [0, 0, 0]])
    columns, legs = index_assignment(start, end)
    assert list(columns) == [0, 1] and list(legs) == [1.0, 1.0]
    columns, legs = assign(start, end, "min-sum")
    assert list(columns) == [1, 0] and list(legs) == [0.0, 0.0]
    with pytest.raises(InputError, match="assignment: must be one of"):
        assign(start, end, "random")


def test_bottleneck_scales_to_thousands():
    from planner.formations import helix, sphere

    start, end = sphere(1500, 3.0), helix(1500, 3.0)
    columns, legs = bottleneck_assignment(start, end)
    assert np.unique(columns).size == 1500
    # no assignment can beat the longest of the shortest legs out of any single start point
    from scipy.spatial import cKDTree

    assert legs.max() >= cKDTree(end).query(start)[0].max() - 1e-9
    assert legs.max() <= min_sum_assignment(start, end)[1].max() + 1e-9
