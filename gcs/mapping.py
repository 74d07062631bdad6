"""Map discovered drones to show slots: by configured identity, by the show file each holds (its
SHOW_CRC), or by position (the nearest takeoff spot, or where each slot should be at this show time)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from fleet.state import DroneId


@dataclass
class SlotMapping:
    """Which drone flies which slot, the drones left over and the slots nobody fills."""

    slots: dict[DroneId, int] = field(default_factory=dict)
    leftover: list[DroneId] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"mapping: {len(self.slots)} drones mapped, {len(self.leftover)} left over, {len(self.missing)} slots missing"]
        out += [f"  left over: {drone}" for drone in self.leftover]
        out += [f"  missing: slot {slot}" for slot in self.missing]
        return out


def map_by_position(
    drones: list[DroneId], positions_enu_m: np.ndarray, takeoff_enu_m: np.ndarray, max_distance_m: float
) -> SlotMapping:
    """Assign drones to takeoff spots minimising the total horizontal distance (an assignment problem).

    positions_enu_m: (n, 3) reported positions in the show frame (NaN rows: no position yet).
    takeoff_enu_m: (m, 3) takeoff spots, one per slot. A drone farther than ``max_distance_m``
    from the spot it would get stays unmapped, and so does that spot.
    """
    positions = np.asarray(positions_enu_m, dtype=float).reshape(-1, 3)
    takeoff = np.asarray(takeoff_enu_m, dtype=float).reshape(-1, 3)
    distance = np.linalg.norm(positions[:, None, :2] - takeoff[None, :, :2], axis=2)
    slots = _assign(distance, max_distance_m)
    mapping = SlotMapping(slots={drones[row]: col for row, col in slots.items()})
    mapping.leftover = [d for d in drones if d not in mapping.slots]
    mapping.missing = _unfilled(mapping, len(takeoff))
    return mapping


def map_by_crc(drones: list[DroneId], show_crcs: dict[DroneId, int], slot_crcs: list[int]) -> SlotMapping:
    """Each drone to the slot whose show file it holds (``show_crcs``: its SHOW_CRC, the MAVFTP CRC32;
    ``slot_crcs[i]``: slot i's file's). A drone with no, an unknown or a shared CRC is left over."""
    slot_of_crc = {crc: slot for slot, crc in enumerate(slot_crcs) if slot_crcs.count(crc) == 1}
    holders = [show_crcs.get(d) for d in drones]
    mapping = SlotMapping()
    for drone, crc in zip(drones, holders):
        if crc in slot_of_crc and holders.count(crc) == 1:
            mapping.slots[drone] = slot_of_crc[crc]
        else:
            mapping.leftover.append(drone)
    mapping.missing = _unfilled(mapping, len(slot_crcs))
    return mapping


def fill_by_position(
    mapping: SlotMapping, positions_enu_m: dict[DroneId, np.ndarray], targets_enu_m: np.ndarray, max_distance_m: float
) -> SlotMapping:
    """``mapping`` with its left-over drones given its missing slots by 3D distance (an assignment problem).

    positions_enu_m: each drone's show-frame position (m). targets_enu_m: (n_slots, 3) where each slot
    should be now (the plan at the current show time). A pair farther apart than ``max_distance_m`` stays unmapped.
    """
    drones, slots = list(mapping.leftover), list(mapping.missing)
    if not drones or not slots:
        return mapping
    positions = np.array([positions_enu_m[d] for d in drones], dtype=float).reshape(-1, 3)
    targets = np.asarray(targets_enu_m, dtype=float)[slots]
    chosen = _assign(np.linalg.norm(positions[:, None, :] - targets[None, :, :], axis=2), max_distance_m)
    filled = SlotMapping(slots={**mapping.slots, **{drones[row]: slots[col] for row, col in chosen.items()}})
    filled.leftover = [d for d in drones if d not in filled.slots]
    filled.missing = [slot for slot in slots if slot not in set(filled.slots.values())]
    return filled


def _assign(distance_m: np.ndarray, max_distance_m: float) -> dict[int, int]:
    """Row → column of the minimum-total assignment of ``distance_m`` (NaN: impossible), pairs within the limit."""
    cost = np.where(np.isfinite(distance_m), distance_m, 1e9)
    rows, cols = linear_sum_assignment(cost)
    return {int(row): int(col) for row, col in zip(rows, cols) if cost[row, col] <= max_distance_m}


def _unfilled(mapping: SlotMapping, n_slots: int) -> list[int]:
    mapped_slots = set(mapping.slots.values())
    return [slot for slot in range(n_slots) if slot not in mapped_slots]


def map_by_id(drones: list[DroneId], configured: dict[DroneId, int], n_slots: int) -> SlotMapping:
    """Use the fleet file's drone → slot table; unknown drones are left over, absent ones leave slots missing."""
    present = set(drones)
    mapping = SlotMapping(
        slots={drone: slot for drone, slot in configured.items() if drone in present},
        leftover=[drone for drone in drones if drone not in configured],
    )
    mapping.missing = _unfilled(mapping, n_slots)
    return mapping
