"""The large-n paths of the assignment and the near-leg search against independent references."""

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching
from scipy.spatial.distance import cdist

import planner.departure_schedule as departure_schedule
from planner.assignment import bottleneck_matching
from planner.formations import cube_lattice, sphere


def _bisected_bottleneck(distances: np.ndarray) -> float:
    """The smallest entry t such that the legs <= t hold a perfect matching (Hopcroft-Karp per threshold)."""
    values = np.unique(distances)
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        matching = maximum_bipartite_matching(csr_matrix(distances <= values[mid]), perm_type="column")
        lo, hi = (mid + 1, hi) if (matching < 0).any() else (lo, mid)
    return float(values[lo])


@pytest.mark.parametrize("seed", range(6))
def test_bottleneck_matching_in_blocks_is_the_bisected_bottleneck_at_hundreds(seed):
    # integer distances (ties everywhere) and a few expensive rows, so the bound has to rise past the lower bound
    rng = np.random.default_rng(seed)
    n = 300
    distances = rng.integers(0, 40, (n, n)).astype(np.float64)
    distances[rng.choice(n, 5, replace=False)] += 35.0
    match, bottleneck_m = bottleneck_matching(distances)
    assert sorted(match) == list(range(n))
    assert bottleneck_m == _bisected_bottleneck(distances) == distances[np.arange(n), match].max()


def test_near_leg_pairs_in_chunks_are_the_pairs_of_sample_points_within_reach(monkeypatch):
    start, end = sphere(120, 3.0, center=(0, 0, 40)), cube_lattice(120, 3.0, center=(4, 0, 45))
    radius_m = 6.0
    i, j = departure_schedule.near_leg_pairs(start, end, radius_m)
    monkeypatch.setattr(departure_schedule, "NEAR_PAIR_CHUNK_POINTS", 97)  # many chunks, cut at odd places
    chunked = departure_schedule.near_leg_pairs(start, end, radius_m)
    # the reference: every pair of sample points within reach, from the same sampling of the legs
    spacing = departure_schedule.LEG_SAMPLE_SPACING_M
    samples = [s + np.linspace(0, 1, int(np.ceil(np.linalg.norm(e - s) / spacing)) + 1)[:, None] * (e - s) for s, e in zip(start, end)]
    expected = {(a, b) for a in range(len(start)) for b in range(a + 1, len(start))
                if cdist(samples[a], samples[b]).min() <= radius_m + spacing}
    assert set(zip(i.tolist(), j.tolist())) == expected
    assert np.array_equal(chunked[0], i) and np.array_equal(chunked[1], j)
