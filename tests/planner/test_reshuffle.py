"""The layered reshuffle and landing: any permutation of a grid, safe by construction, checked by the verifier."""

import numpy as np
import pytest

from planner.formations import takeoff_grid
from planner.limits import Limits
from planner.profiles import rest_to_rest_time
from planner.reshuffle import land_on_spots, land_when_clear, straight_moves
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


PLANNED = Limits(vmax_mps=2.985, amax_mps2=2.985, jmax_mps3=4.975)  # the planning margin below LIMITS


def test_a_drone_lands_once_no_other_drone_can_cross_its_column():
    # drone 1 flies past column 0 (1 m beside it, below drone 0); drone 2 is far from everything
    start = np.array([[0.0, 0.0, 10.0], [-9.0, 1.0, 7.0], [30.0, 0.0, 10.0]])
    end = np.array([[0.0, 0.0, 10.0], [9.0, 1.0, 7.0], [30.0, 0.0, 10.0]])
    flight = straight_moves(start, end, DT, PLANNED)
    ground = end * [1.0, 1.0, 0.0]
    during, landing = land_when_clear(flight, ground, DT, PLANNED)
    positions = np.concatenate([during, landing[1:]])
    assert verify_plan(positions, DT, start, ground, LIMITS, path_ratio=False).ok
    np.testing.assert_array_equal(during[:, 1], flight[:, 1])  # drone 1's flight is unchanged
    beside = np.flatnonzero(np.abs(flight[:, 1, 0]) < 2.5)
    leaves = np.argmax(positions[:, 0, 2] < 10.0)
    assert leaves > beside.max()  # drone 0 waits for drone 1 to pass
    assert np.argmax(positions[:, 2, 2] < 10.0) == 1 and positions[len(flight) - 1, 2, 2] < 10.0  # drone 2 does not


def test_drones_all_above_their_own_spot_just_land():
    ground = takeoff_grid(4, 3.0)
    shuffle, landing = land_on_spots(ground + [0.0, 0.0, ALTITUDE_M], np.arange(4), ALTITUDE_M, 3.0, DT, LIMITS)
    assert len(shuffle) == 1  # no level leg
    assert np.all(landing[:, :, :2] == ground[None, :, :2])
    np.testing.assert_allclose(landing[-1], ground, atol=1e-9)
