"""The capped sum-of-L^p assignment against brute force and against scipy's dense solver."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from planner.capped_assignment import capped_assignment
from planner.formations import cube_lattice, helix


def _brute_force(start, end, exponent):
    """(bottleneck, min sum (L/bottleneck)^p with every L <= bottleneck, min sum (L/bottleneck)^p uncapped)."""
    legs = [np.linalg.norm(end[list(perm)] - start, axis=1) for perm in itertools.permutations(range(len(start)))]
    bottleneck = min(leg.max() for leg in legs)
    capped = min(((leg / bottleneck) ** exponent).sum() for leg in legs if leg.max() <= bottleneck + 1e-12)
    free = min(((leg / bottleneck) ** exponent).sum() for leg in legs)
    return bottleneck, capped, free


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("exact", [True, False])
def test_capped_optimum_matches_brute_force(seed, exact):
    rng = np.random.default_rng(seed)
    start, end = rng.uniform(-10, 10, (6, 3)), rng.uniform(-10, 10, (6, 3))
    bottleneck, capped_cost, free_cost = _brute_force(start, end, 3.0)
    assignment, cap_m = capped_assignment(start, end, 3.0, exact=exact)
    legs = np.linalg.norm(end[assignment] - start, axis=1)
    assert sorted(assignment) == list(range(6))
    assert cap_m == pytest.approx(bottleneck) and legs.max() <= cap_m + 1e-12
    assert ((legs / cap_m) ** 3).sum() == pytest.approx(capped_cost)
    assignment, cap_m = capped_assignment(start, end, 3.0, capped=False, exact=exact)
    legs = np.linalg.norm(end[assignment] - start, axis=1)
    assert ((legs / cap_m) ** 3).sum() == pytest.approx(free_cost)


def test_capped_optimum_matches_scipy_dense_solver_at_hundreds():
    start = helix(400, 3.1, center=(0, 0, 40))
    end = cube_lattice(400, 2.75, center=(10, 0, 45))
    assignment, cap_m = capped_assignment(start, end, 3.0)
    distances = cdist(start, end)
    legs = distances[np.arange(400), assignment]
    assert np.unique(assignment).size == 400 and legs.max() <= cap_m * (1 + 1e-12)
    cost = np.where(distances <= cap_m * (1 + 1e-12), (distances / cap_m) ** 3, 1e6)
    reference = cost[linear_sum_assignment(cost)].sum()
    assert ((legs / cap_m) ** 3).sum() == pytest.approx(reference, rel=1e-9)
    # the sparse solver (near targets, then swaps) keeps the cap and comes close
    sparse, sparse_cap = capped_assignment(start, end, 3.0, exact=False)
    sparse_legs = distances[np.arange(400), sparse]
    assert np.unique(sparse).size == 400 and sparse_cap == cap_m and sparse_legs.max() <= cap_m * (1 + 1e-12)
    assert reference - 1e-9 <= ((sparse_legs / cap_m) ** 3).sum() <= 1.05 * reference


def test_above_the_dense_solver_the_bottleneck_matching_keeps_the_sparse_graph_perfect(monkeypatch):
    import planner.capped_assignment as capped_module

    start = helix(400, 3.1, center=(0, 0, 40))
    end = cube_lattice(400, 2.75, center=(10, 0, 45))
    _, cap_m = capped_assignment(start, end, 3.0)
    monkeypatch.setattr(capped_module, "DENSE_SOLVER_MAX_DRONES", 100)
    monkeypatch.setattr(capped_module, "NEAREST_TARGETS", 2)  # too few near targets for a perfect matching alone

    def no_dense_graph(*args, **kwargs):
        raise AssertionError("Hopcroft-Karp's graph of every leg within the cap is n^2 memory")

    monkeypatch.setattr(capped_module, "maximum_bipartite_matching", no_dense_graph)
    assignment, sparse_cap = capped_assignment(start, end, 3.0)
    legs = cdist(start, end)[np.arange(400), assignment]
    assert np.unique(assignment).size == 400 and sparse_cap == cap_m and legs.max() <= cap_m * (1 + 1e-12)
