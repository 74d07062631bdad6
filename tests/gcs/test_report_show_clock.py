"""The rehearsal report compares the flown positions with the plan at the show time, pauses included."""

import numpy as np

from fleet.geo import show_to_enu
from fleet.show_clock import ShowClock
from gcs.flown import plan_at
from gcs.report import show_report

DT = 0.04


def _report(truth_show_time_s: np.ndarray, clock: ShowClock | None):
    steps = 401  # 16 s: two drones 3 m apart fly east at 1 m/s after a 1 s wait
    t = np.arange(steps) * DT
    takeoff = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    planned = np.repeat(takeoff[None], steps, axis=0)
    planned[:, :, 0] += np.clip(t - 1.0, 0.0, None)[:, None]
    elapsed = np.arange(0.0, 20.0, DT)
    flown = plan_at(planned, DT, truth_show_time_s(elapsed)[:, None], np.arange(2)[None, :])
    truth = {"positions": show_to_enu(flown, 0.0), "gps_time_s": 1000.0 + elapsed, "dt_s": DT}
    return show_report(name="t", n_slots=2, planned=planned, dt=DT, takeoff=takeoff, heading_deg=0.0, start_gps_s=1000.0,
                       flown_slots=[0, 1], landed=2, upload_s=0.1, rtk_fixed_fraction=1.0, failures={}, alerts=0,
                       truth=truth, show_clock=clock)


def test_a_paused_and_continued_show_is_on_plan_at_the_clocks_show_time():
    clock = ShowClock()
    clock.change_rate(4.0, 0.0)
    clock.change_rate(9.0, 1.0)
    paused = _report(clock.show_time, clock)
    assert paused.max_deviation_m < 1e-6
    # against the elapsed time the same flight is metres off: the figure would blame the pause on the drones
    assert _report(clock.show_time, None).max_deviation_m > 3.0


def test_a_show_paused_for_most_of_its_record_still_gets_its_start_figures():
    """A planned landing stays paused to the end (or a long pause): most samples share one show time. The
    start shifts are fitted where show time runs with elapsed time, before the pause (a zero step between
    samples used to stop the report with ZeroDivisionError)."""
    clock = ShowClock()
    clock.change_rate(3.0, 0.0)  # paused at 3 s of a 20 s record, never continued
    report = _report(clock.show_time, clock)
    assert report.max_deviation_m < 1e-6
    assert abs(report.start_spread_ms) < 1.0
