"""The show monitor judges each drone's position at the time it was measured, not at the station's now."""

from __future__ import annotations

import numpy as np

from fleet.stage import ShowStage
from fleet.state import DroneId, FleetState
from gcs.monitor import ShowMonitor

DT_S = 0.04
SPEED_MPS = 3.0


def head_on_plan(steps: int = 200) -> np.ndarray:
    """(steps, 2, 3): two drones flying at 3 m/s along x, 4 m apart in y (show-frame metres)."""
    t = np.arange(steps) * DT_S
    positions = np.zeros((steps, 2, 3))
    positions[:, 0, 0] = positions[:, 1, 0] = SPEED_MPS * t
    positions[:, 1, 1] = 4.0
    positions[:, :, 2] = 10.0
    return positions


def identity_frame(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
    """The test's 'WGS84' is the show frame itself: lat = x, lon = y, alt = z."""
    return np.column_stack([lat, lon, alt])


def fleet_reporting(plan: np.ndarray, measured_at_s: list[float], received_s: list[float]) -> tuple[FleetState, list]:
    """Two drones in SHOW whose last positions are exactly their plan at ``measured_at_s`` (show time),
    received at station times ``received_s``."""
    fleet, drones = FleetState(), [DroneId("127.0.0.1", 14600 + k, k + 1) for k in range(2)]
    for k, drone in enumerate(drones):
        state = fleet.record(drone)
        state.lat_deg, state.lon_deg, state.alt_m = plan[round(measured_at_s[k] / DT_S), k]
        state.position_received_s = state.last_seen_s = received_s[k]
        state.stage = ShowStage.SHOW
        state.fix_type = 6
        state.battery_pct = 90.0
    return fleet, drones


def test_a_drone_on_its_plan_but_reported_late_is_not_off_plan_and_pairs_are_compared_at_one_time():
    plan = head_on_plan()
    now_s, t_s = 100.0, 4.0
    # drone 0's last position is 0.4 s old (1.2 m behind its plan now), drone 1's is fresh
    fleet, drones = fleet_reporting(plan, measured_at_s=[3.6, 4.0], received_s=[now_s - 0.4, now_s])
    monitor = ShowMonitor(fleet, drones, np.arange(2), plan, DT_S, identity_frame)
    sample = monitor.sample(t_s, now_s)
    assert np.all(sample.deviation_m < 0.05)  # judged against the plan at 3.6 s and 4.0 s
    assert abs(sample.min_separation_m - 4.0) < 0.05  # not the 4.17 m of the stale pair
    assert not monitor.alerts


def test_a_drone_really_behind_its_plan_is_still_outside_its_bubble():
    plan = head_on_plan()
    now_s, t_s = 100.0, 4.0
    # both positions fresh, drone 0 really 1 s (3 m) behind its plan
    fleet, drones = fleet_reporting(plan, measured_at_s=[3.0, 4.0], received_s=[now_s, now_s])
    monitor = ShowMonitor(fleet, drones, np.arange(2), plan, DT_S, identity_frame)
    sample = monitor.sample(t_s, now_s)
    assert sample.deviation_m[0] > 2.9 and sample.deviation_m[1] < 0.05
    assert any("outside its bubble" in line for line in monitor.alerts)
