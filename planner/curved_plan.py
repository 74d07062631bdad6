"""Curved legs with departure delays: the plan tried where straight legs queue (planner.scheduled).

For each via height of VIA_HEIGHTS_M the legs of a fixed assignment are curved through their via
points (planner.curved_legs), scheduled (planner.track_schedule) and rescheduled with the late
drones first ``repair_rounds`` times; the plan that ends first wins. Search budget: one schedule
per via height and repair round.
"""

from __future__ import annotations

import numpy as np

from planner.curved_legs import curved_tracks
from planner.departure_schedule import ScheduleError
from planner.limits import Limits
from planner.track_schedule import schedule_tracks, track_order, track_pairs, track_positions

VIA_HEIGHTS_M = (10.0, 6.0)  # via points this far along the formations' normals, one attempt each


def curved_plan(start: np.ndarray, targets: np.ndarray, limits: Limits, dt: float, clearance_m: float,
                delay_step: int, max_delay: int, repair_rounds: int) -> tuple[np.ndarray | None, list[str]]:
    """(positions (steps, n, 3) of the curved plan that ends first or None, one line per attempt that found no schedule).

    targets (n, 3): each drone's own target (the assignment is fixed); limits: the planning limits.
    """
    best, reasons = None, []
    for via_m in VIA_HEIGHTS_M:
        tracks = curved_tracks(start, targets, via_m, limits, dt)
        pairs = track_pairs(tracks, clearance_m)
        order = track_order(tracks, start, targets, clearance_m)
        failure = None
        for _ in range(repair_rounds + 1):
            try:
                delay, _ = schedule_tracks(tracks, pairs, order, clearance_m, delay_step, max_delay, limits.vmax_mps)
            except ScheduleError as exc:  # the drone that found no departure goes first next time
                failure = f"curved legs via {via_m:g} m: drone {exc.drone} cannot keep clear of drone {exc.other}"
                late = np.array([exc.drone])
            else:
                failure = None
                end_step = delay + tracks.arrival
                if best is None or end_step.max() < best[0]:
                    best = (int(end_step.max()), tracks, delay)
                late = np.flatnonzero(delay > 0)
                if not len(late):
                    break
                late = late[np.argsort(-end_step[late], kind="stable")]
            order = np.concatenate([late, order[~np.isin(order, late)]])
        if failure is not None:
            reasons.append(failure)
    return (None if best is None else track_positions(best[1], best[2])), reasons
