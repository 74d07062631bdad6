"""When the station calls a drone LOST (``fleet.state``): within 2 s of it falling silent while the others
are heard, never by chance on a lossy link, never for a silence that was the station's own (a stalled loop)."""

from __future__ import annotations

import numpy as np

from fleet.state import LINK_LOST_S, DroneId, FleetState

RATE_HZ = 13.0  # a droneshow drone's datagrams a second (fleet.drone.streams.DEFAULT_RATES_HZ)
MONITOR_PERIOD_S = 0.2  # the station's monitor samples at 5 Hz (gcs.workflow.WorkflowOptions.monitor_rate_hz)


def arrivals(n: int, duration_s: float, loss: float, seed: int, rate_hz: float = RATE_HZ) -> list[tuple[float, int]]:
    """(arrival s, drone) of n drones' datagrams over ``duration_s``: ``loss`` lost, 20-80 ms latency, time order."""
    rng = np.random.default_rng(seed)
    events = []
    for drone in range(n):
        sent = np.arange(rng.random() / rate_hz, duration_s, 1.0 / rate_hz)
        kept = sent[rng.random(sent.size) >= loss]
        events += [(float(t), drone) for t in kept + 0.02 + 0.06 * rng.random(kept.size)]
    return sorted(events)


def fly(events: list[tuple[float, int]], n: int, end_s: float) -> tuple[FleetState, list[DroneId], list[tuple[float, int]]]:
    """Feed ``events`` to a fleet record in time order, sampling LOST every monitor period; (fleet, ids, [(t, drone) LOST])."""
    fleet = FleetState()
    ids = [DroneId("127.0.0.1", 14600 + k, k + 1) for k in range(n)]
    lost: list[tuple[float, int]] = []
    sample_s, k = MONITOR_PERIOD_S, 0
    while sample_s < end_s:
        while k < len(events) and events[k][0] <= sample_s:
            fleet.record(ids[events[k][1]]).heard(events[k][0])
            k += 1
        lost += [(sample_s, d) for d in range(n) if ids[d] in fleet and fleet[ids[d]].lost(sample_s)]
        sample_s += MONITOR_PERIOD_S
    return fleet, ids, lost


def test_a_drone_that_falls_silent_mid_show_is_lost_within_2_s_on_a_lossy_link():
    n, dead, dies_s = 10, 3, 30.0
    events = [(t, d) for t, d in arrivals(n, 40.0, 0.3, seed=1) if d != dead or t < dies_s]
    _, _, lost = fly(events, n, 40.0)
    last_heard_s = max(t for t, d in events if d == dead)
    first_lost_s = min(t for t, d in lost if d == dead)
    assert first_lost_s - dies_s < 2.0  # 3 s (LINK_LOST_S) before the silence was judged against the drone's rate
    assert first_lost_s - last_heard_s > 1.0  # not at the first missing datagrams
    assert {d for _, d in lost} == {dead}


def test_30_percent_loss_makes_no_drone_lost_in_a_10_minute_show_of_20():
    _, _, lost = fly(arrivals(20, 600.0, 0.3, seed=2), 20, 600.0)
    assert lost == []


def test_a_drone_heard_once_a_second_is_not_lost_before_link_lost_s():
    events = sorted(arrivals(5, 60.0, 0.0, seed=3) + [(t, 5) for t, _ in arrivals(1, 60.0, 0.3, seed=4, rate_hz=1.0)])
    _, _, lost = fly(events, 6, 60.0)
    assert lost == []  # its silences of 2-3 s (two or three beats lost) are its usual gaps times a few


def test_a_stalled_station_loop_makes_no_drone_lost_when_it_reads_its_queued_datagrams_one_a_turn():
    n = 10
    fleet, ids, _ = fly(arrivals(n, 20.0, 0.0, seed=5), n, 20.0)
    stall_end_s = 20.0 + 2.0  # the loop was stuck 2 s: nothing read, then one datagram per loop turn
    fleet[ids[0]].heard(stall_end_s)
    assert not any(fleet[d].lost(stall_end_s + 0.001) for d in ids)
    assert all(fleet[d].lost(20.0 + LINK_LOST_S + 0.1) for d in ids[1:])  # silent drones are LOST all the same
