"""Measures of a flown show: the simulator's ground truth against the plan.

``start_shifts_s`` is how the report's ``start_spread_ms`` is measured, not reported by the drones:
per drone, the time shift that best aligns its flown path with its planned path over the first
seconds of its motion. A drone whose clock is off shows up in it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

AIRBORNE_M = 0.5
"""Above this height (m) a drone counts as airborne for ``closest_pairs``."""
MOTION_THRESHOLD_M = 0.05
"""A planned drone has started moving once it is this far from its first position."""


def truth_by_slot(truth: dict[str, np.ndarray], takeoff: np.ndarray, heading_deg: float) -> np.ndarray:
    """(k, n_slots, 3) show-frame ground truth (``sitl.recorder`` npz: positions (k, n, 3) world ENU
    around the show origin), column i being slot i: columns are matched to slots by their first
    positions against ``takeoff`` (n_slots, 3), a minimum-cost assignment."""
    from scipy.optimize import linear_sum_assignment

    from fleet.geo import enu_to_show

    flown = enu_to_show(np.asarray(truth["positions"], dtype=np.float64), heading_deg)  # (k, n, 3)
    rows, cols = linear_sum_assignment(np.linalg.norm(flown[0][:, None, :2] - takeoff[None, :, :2], axis=2))
    by_slot = np.empty(takeoff.shape[0], dtype=np.int64)
    by_slot[cols] = rows
    return flown[:, by_slot]


def plan_at(positions: np.ndarray, dt: float, t_s: np.ndarray, drones: np.ndarray) -> np.ndarray:
    """Planned positions of ``drones`` at show times ``t_s`` by linear interpolation, held at the ends.

    positions: (steps, n, 3) metres; t_s and drones broadcast together; returns (*shape, 3).
    """
    steps = positions.shape[0]
    u = np.clip(np.asarray(t_s) / dt, 0.0, steps - 1.0)
    i0 = np.minimum(np.floor(u).astype(np.int64), steps - 2)
    frac = (u - i0)[..., None]
    return positions[i0, drones] * (1.0 - frac) + positions[i0 + 1, drones] * frac


def start_shifts_s(
    positions: np.ndarray,
    dt: float,
    truth_t_s: np.ndarray,
    truth_positions: np.ndarray,
    window_s: float = 4.0,
    search_s: float = 1.0,
) -> np.ndarray:
    """(n,) seconds each drone's flown path lags its plan, fitted over its first ``window_s`` of motion.

    positions: (steps, n, 3) planned, show time 0 = the commanded start. truth_t_s: (T,) increasing
    show times of the ground-truth samples (as far apart as the simulator's steps really were);
    truth_positions: (T, n, 3) in the same frame. The shift minimises the mean squared distance,
    searched over ±``search_s`` to 0.5 ms resolution.
    """
    n = positions.shape[1]
    moved = np.linalg.norm(positions - positions[:1], axis=2) > MOTION_THRESHOLD_M  # (steps, n)
    first_motion_s = np.argmax(moved, axis=0) * dt
    truth_dt = float(np.median(np.diff(truth_t_s)))
    k = max(2, int(round((window_s + search_s) / truth_dt)))
    start_idx = np.searchsorted(truth_t_s, first_motion_s - search_s)
    idx = np.minimum(start_idx[None, :] + np.arange(k)[:, None], len(truth_t_s) - 1)  # (k, n)
    drones = np.arange(n)[None, :]
    flown = truth_positions[idx, drones]  # (k, n, 3)
    t = truth_t_s[idx]  # (k, n)

    def cost(shift_s: np.ndarray) -> np.ndarray:  # (n,) shifts -> (n,) mean squared error
        return np.mean(np.sum((flown - plan_at(positions, dt, t - shift_s[None, :], drones)) ** 2, axis=2), axis=0)

    best = np.zeros(n)
    for step_s, half_width_s in ((0.01, search_s), (0.0005, 0.01)):
        offsets = np.arange(-half_width_s, half_width_s + step_s / 2, step_s)
        costs = np.stack([cost(best + o) for o in offsets])  # (len(offsets), n)
        best = best + offsets[np.argmin(costs, axis=0)]
    return best


def max_deviation_m(positions: np.ndarray, dt: float, truth_t_s: np.ndarray, truth_positions: np.ndarray) -> float:
    """The largest distance between any drone's flown and planned position at the same show time."""
    n = positions.shape[1]
    inside = (truth_t_s >= 0) & (truth_t_s <= (positions.shape[0] - 1) * dt)
    t = truth_t_s[inside][:, None]
    planned = plan_at(positions, dt, np.broadcast_to(t, (t.shape[0], n)), np.arange(n)[None, :])
    return float(np.max(np.linalg.norm(truth_positions[inside] - planned, axis=2), initial=0.0))


def min_separation_m(truth_positions: np.ndarray) -> float:
    """The smallest distance between any two drones over all samples. truth_positions: (T, n, 3)."""
    if truth_positions.shape[1] < 2:
        return float("inf")
    return float(min(cKDTree(frame).query(frame, k=2)[0][:, 1].min() for frame in truth_positions))


def closest_approach(truth_positions: np.ndarray, column: int) -> tuple[float, int, int]:
    """Where drone ``column`` came closest to any other over all samples: (distance m, sample index,
    the other drone's column). truth_positions: (T, n, 3), n >= 2; the samples go in chunks of about
    a million distances, so that thousands of drones need little memory."""
    steps, n = truth_positions.shape[:2]
    others = np.delete(np.arange(n), column)
    chunk = max(1, 1_000_000 // n)
    best = (float("inf"), 0, int(others[0]))
    for start in range(0, steps, chunk):
        frames = truth_positions[start : start + chunk]
        distances = np.linalg.norm(frames[:, others] - frames[:, column : column + 1], axis=2)  # (chunk, n - 1)
        t, j = np.unravel_index(np.argmin(distances), distances.shape)
        if distances[t, j] < best[0]:
            best = (float(distances[t, j]), start + int(t), int(others[j]))
    return best


def simulator_timing(truth: dict[str, np.ndarray]) -> dict[str, float]:
    """How closely the simulator kept its step rate (``sitl.recorder`` npz): its mean and largest
    step, and how many steps took over twice the nominal ``dt_s``. The physics keeps real time
    regardless (a late step covers the time it missed); a starved simulator flies coarser steps."""
    gaps_s = np.diff(np.asarray(truth["gps_time_s"], dtype=np.float64))
    if gaps_s.size == 0:
        return {"sim_mean_step_ms": 0.0, "sim_max_step_gap_ms": 0.0, "sim_late_steps": 0}
    return {
        "sim_mean_step_ms": round(1000 * float(gaps_s.mean()), 1),
        "sim_max_step_gap_ms": round(1000 * float(gaps_s.max()), 1),
        "sim_late_steps": int(np.sum(gaps_s > 2 * float(truth["dt_s"]))),
    }


def closest_pairs(positions: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int] | None]]:
    """Per frame of positions (k, n, 3): the smallest distance between two airborne drones (inf with
    fewer than two), and which two."""
    distances, pairs = np.full(len(positions), np.inf), []
    for k, frame in enumerate(positions):
        up = np.flatnonzero(frame[:, 2] > AIRBORNE_M)
        if up.size < 2:
            pairs.append(None)
            continue
        d, j = cKDTree(frame[up]).query(frame[up], k=2)
        i = int(np.argmin(d[:, 1]))
        distances[k] = d[i, 1]
        pairs.append((int(up[i]), int(up[j[i, 1]])))
    return distances, pairs
