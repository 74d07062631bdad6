"""The layered reshuffle and landing: any permutation of a grid, safe by construction, checked by the verifier."""

import numpy as np
import pytest

from planner.formations import takeoff_grid
from planner.limits import Limits
from planner.profiles import rest_to_rest_time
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
    landed = int(np.ceil(rest_to_rest_time(ALTITUDE_M, LIMITS.vmax_mps, LIMITS.amax_mps2, LIMITS.jmax_mps3) / DT))
    assert np.allclose(positions[landed:, staying], ground[None, staying], atol=1e-9)  # they land at once
    assert np.all(landing[:, :, :2] == landing[:1, :, :2])  # the landing is vertical only
    # layers timed one by one beat all climbs, then all level legs, then all descents
    layers = round((positions[:, :, 2].max() - ALTITUDE_M) / 3.0)
    top, longest = layers * 3.0, np.linalg.norm(spots[destination] - spots, axis=1).max()
    all_at_once = sum(rest_to_rest_time(d, LIMITS.vmax_mps, LIMITS.amax_mps2, LIMITS.jmax_mps3) for d in (top, longest, top + ALTITUDE_M))
    assert (len(positions) - 1) * DT < all_at_once


def test_a_swap_of_neighbours_uses_two_layers():
    ground = takeoff_grid(4, 3.0)
    spots = ground + [0.0, 0.0, ALTITUDE_M]
    destination = np.array([1, 0, 2, 3])
    shuffle, landing = land_on_spots(spots, destination, ALTITUDE_M, 3.0, DT, LIMITS)
    cruise = np.sort(shuffle[:, :2, 2].max(axis=0))
    assert cruise[1] - cruise[0] == pytest.approx(3.0)
    np.testing.assert_allclose(landing[-1], ground[destination], atol=1e-9)
