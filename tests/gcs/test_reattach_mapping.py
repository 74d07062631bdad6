"""Mapping drones to slots without an upload: by the show file each holds, then by position in the air."""

from __future__ import annotations

import numpy as np

from fleet.state import DroneId
from gcs.mapping import fill_by_position, map_by_crc

DRONES = [DroneId("127.0.0.1", 14600 + k, k + 1) for k in range(4)]


def test_each_drone_gets_the_slot_whose_file_it_holds_and_unknown_or_shared_crcs_are_left_over():
    slot_crcs = [0xA0, 0xA1, 0xA2, 0xA3]
    held = {DRONES[0]: 0xA2, DRONES[1]: 0xA0, DRONES[2]: 0xBAD, DRONES[3]: 0}
    mapping = map_by_crc(DRONES, held, slot_crcs)
    assert mapping.slots == {DRONES[0]: 2, DRONES[1]: 0}
    assert mapping.leftover == [DRONES[2], DRONES[3]] and mapping.missing == [1, 3]
    # two drones holding the same file cannot both fly it: neither is trusted with the slot
    twins = map_by_crc(DRONES[:2], {DRONES[0]: 0xA1, DRONES[1]: 0xA1}, slot_crcs)
    assert twins.slots == {} and twins.missing == [0, 1, 2, 3]


def test_left_over_drones_fill_the_missing_slots_by_3d_distance_to_where_those_slots_are_now():
    slot_crcs = [0xA0, 0xA1, 0xA2, 0xA3]
    mapping = map_by_crc(DRONES, {DRONES[0]: 0xA0, DRONES[1]: 0xA1}, slot_crcs)
    # slots 2 and 3 are stacked above the same spot: only the height tells them apart
    now = np.array([[0, 0, 5], [3, 0, 5], [6, 0, 4], [6, 0, 8]], dtype=float)
    positions = {DRONES[2]: np.array([6.2, 0.1, 7.7]), DRONES[3]: np.array([5.9, -0.2, 4.3])}
    filled = fill_by_position(mapping, positions, now, max_distance_m=1.5)
    assert filled.slots == {DRONES[0]: 0, DRONES[1]: 1, DRONES[2]: 3, DRONES[3]: 2}
    assert filled.leftover == [] and filled.missing == []
    far = fill_by_position(mapping, {DRONES[2]: np.array([20.0, 0, 4]), DRONES[3]: np.array([6.0, 0, 8.2])}, now, 1.5)
    assert far.slots[DRONES[3]] == 3 and far.leftover == [DRONES[2]] and far.missing == [2]
