"""Report figures recovered from synthetic ground truth with known injected shifts."""

from __future__ import annotations

import numpy as np

from gcs.flown import max_deviation_m, min_separation_m, plan_at, start_shifts_s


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


def test_physics_times_undo_late_step_labels():
    dt = 0.04
    scheduled = 1000.0 + dt * np.arange(300)
    wall = scheduled.copy()
    wall[100:104] += np.array([0.09, 0.06, 0.03, 0.005])  # a 90 ms stall, then catch-up steps back to back
    from gcs.flown import physics_times_s

    rebuilt = physics_times_s({"gps_time_s": wall, "dt_s": np.float64(dt)})
    assert np.max(np.abs(rebuilt - scheduled)) < 1e-9
