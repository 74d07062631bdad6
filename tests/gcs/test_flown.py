"""Report figures recovered from synthetic ground truth with known injected shifts."""

from __future__ import annotations

import numpy as np

from gcs.flown import max_deviation_m, min_separation_m, plan_at, simulator_timing, start_shifts_s


def _plan(n: int, dt: float = 0.04, duration_s: float = 12.0) -> np.ndarray:
    t = np.arange(0, duration_s + dt / 2, dt)
    takeoff_s = 1.0 + 0.5 * np.arange(n)  # staggered takeoffs, like a takeoff order
    climb = np.clip(t[:, None] - takeoff_s[None, :], 0, None)
    z = np.minimum(0.5 * climb**2, 6.0)  # accelerate upward, then hold
    positions = np.zeros((t.size, n, 3))
    positions[:, :, 0] = 3.0 * np.arange(n)[None, :]
    positions[:, :, 2] = z
    return positions


def test_injected_start_shifts_are_recovered_to_a_millisecond():
    dt = 0.04
    positions = _plan(5, dt)
    injected_s = np.array([0.0, 0.002, -0.003, 0.2, 0.0])
    truth_t = np.arange(-1.0, 12.0, 0.02)
    n = positions.shape[1]
    truth = plan_at(positions, dt, truth_t[:, None] - injected_s[None, :], np.arange(n)[None, :])
    shifts = start_shifts_s(positions, dt, truth_t, truth)
    assert np.all(np.abs(shifts - injected_s) < 0.001)
    spread_ms = 1000 * (shifts.max() - shifts.min())
    assert abs(spread_ms - 203.0) < 2.0


def test_deviation_and_separation_of_a_known_offset():
    dt = 0.04
    positions = _plan(3, dt)
    truth_t = np.arange(0.0, 12.0, 0.04)
    truth = plan_at(positions, dt, truth_t[:, None], np.arange(3)[None, :]).copy()
    truth[250, 1, 0] -= 0.7  # at t = 10 s all hover at 6 m; drone 1 strays 0.7 m toward drone 0 (3 m away)
    assert abs(max_deviation_m(positions, dt, truth_t, truth) - 0.7) < 1e-9
    assert abs(min_separation_m(truth) - 2.3) < 1e-9


def test_shifts_are_recovered_from_a_record_whose_steps_came_late_and_uneven():
    """A starved simulator records fewer, uneven samples (here 40-240 ms apart); each one's time is true."""
    dt = 0.04
    positions = _plan(4, dt)
    injected_s = np.array([0.0, 0.004, -0.002, 0.05])
    gaps_s = np.random.default_rng(1).choice([0.04, 0.06, 0.1, 0.24], size=200)
    truth_t = -1.0 + np.concatenate([[0.0], np.cumsum(gaps_s)])
    truth_t = truth_t[truth_t < 12.0]
    truth = plan_at(positions, dt, truth_t[:, None] - injected_s[None, :], np.arange(4)[None, :])
    shifts = start_shifts_s(positions, dt, truth_t, truth)
    assert np.all(np.abs(shifts - injected_s) < 0.001)


def test_simulator_timing_counts_steps_over_twice_the_nominal_step():
    times = np.cumsum([0.0] + [0.04] * 10 + [0.09, 0.05, 0.2] + [0.04] * 5)
    timing = simulator_timing({"gps_time_s": 1000.0 + times, "dt_s": np.float64(0.04)})
    assert timing["sim_late_steps"] == 2  # the 90 ms and the 200 ms steps; 50 ms is merely late
    assert timing["sim_max_step_gap_ms"] == 200.0
    assert timing["sim_mean_step_ms"] == round(1000 * times[-1] / (len(times) - 1), 1)
