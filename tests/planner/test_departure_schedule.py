"""The scheduler's shortcut (skipping, in batches, the departures the last blocker rules out) changes no plan."""

import numpy as np

from planner.capped_assignment import capped_assignment
from planner.departure_schedule import Legs, conflict_pairs, precedence_order, schedule_departures
from planner.formations import cube_lattice, sphere
from planner.limits import Limits

LIMITS = Limits(min_separation_m=2.5, vmax_mps=2.985, amax_mps2=2.985, jmax_mps3=4.975)
DT = 0.04


def _schedule(start, end, target_s):
    assignment, _ = capped_assignment(start, end, 3.0)
    legs = Legs(start, end[assignment], LIMITS, DT)
    pairs = conflict_pairs(legs, 2.52)
    order = precedence_order(legs, pairs, 2.52)
    return schedule_departures(legs, pairs, order, 2.52, target_s, delay_step=2, max_delay=400)


def test_skipping_blocked_departures_gives_the_same_schedule_as_trying_each():
    start, end = sphere(80, 3.0, center=(0, 0, 30)), cube_lattice(80, 2.75, center=(0, 0, 34))
    skipping = _schedule(start, end, target_s=0.0)
    # a positive target shorter than every leg leaves every profile as it is but turns the skipping off
    one_by_one = _schedule(start, end, target_s=1e-9)
    assert np.count_nonzero(skipping.delay) >= 5  # the case makes drones wait, so the shortcut is exercised
    np.testing.assert_array_equal(skipping.delay, one_by_one.delay)
    np.testing.assert_array_equal(skipping.blocker, one_by_one.blocker)
    np.testing.assert_array_equal(skipping.profile, one_by_one.profile)
