"""The layered reshuffle and landing: any permutation of a grid, safe by construction, checked by the verifier."""

import numpy as np
import pytest

from planner.formations import takeoff_grid
from planner.limits import Limits
from planner.reshuffle import land_on_spots
from planner.verify import verify_plan

LIMITS = Limits()
ALTITUDE_M = 5.0
DT = 0.04


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_any_permutation_lands_each_drone_below_its_destination_within_the_limits(seed):
    ground = takeoff_grid(25, 3.0)
    spots = ground + [0.0, 0.0, ALTITUDE_M]
    destination = np.arange(25)  # the first five already hover above their own spot
    destination[5:] = 5 + np.random.default_rng(seed).permutation(20)
    shuffle, landing = land_on_spots(spots, destination, ALTITUDE_M, 3.0, DT, LIMITS)
    positions = np.concatenate([shuffle, landing[1:]])
    report = verify_plan(positions, DT, spots, ground[destination], LIMITS, path_ratio=False)
    assert report.ok, report.violations
    np.testing.assert_allclose(positions[-1], ground[destination], atol=1e-9)
    staying = destination == np.arange(25)
    # drones above their own spot are down by the end of the reshuffle; the others are up at a layer
    np.testing.assert_allclose(shuffle[-1, staying, 2], 0.0, atol=1e-9)
    assert np.all(shuffle[-1, ~staying, 2] >= ALTITUDE_M + 3.0)


def test_a_swap_of_neighbours_uses_two_layers():
    ground = takeoff_grid(4, 3.0)
    spots = ground + [0.0, 0.0, ALTITUDE_M]
    destination = np.array([1, 0, 2, 3])
    shuffle, landing = land_on_spots(spots, destination, ALTITUDE_M, 3.0, DT, LIMITS)
    cruise = np.sort(shuffle[-1, :2, 2])
    assert cruise[1] - cruise[0] == pytest.approx(3.0)
    np.testing.assert_allclose(landing[-1], ground[destination], atol=1e-9)
