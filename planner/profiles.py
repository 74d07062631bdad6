"""Time-optimal rest-to-rest motion along a straight line under speed, acceleration and jerk limits.

The rest-to-rest minimum-time profile under symmetric bounds is the symmetric "S-curve":
jerk at +-j, acceleration capped at a, speed capped at v. Half of it (rest to peak speed
``v_peak``) takes ``T_a(v_peak)`` seconds and covers ``v_peak * T_a / 2`` metres, so the
whole move covers ``v_peak * T_a``; the cruise, if any, fills the rest at ``v``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _accel_time(v_peak: np.ndarray, amax: float, jmax: float | None) -> np.ndarray:
    """Seconds to go from rest to ``v_peak`` (and, by symmetry, back)."""
    if jmax is None:
        return v_peak / amax
    reaches_amax = v_peak >= amax * amax / jmax
    return np.where(reaches_amax, v_peak / amax + amax / jmax, 2.0 * np.sqrt(v_peak / jmax))


def rest_to_rest_time(distance_m, vmax: float, amax: float, jmax: float | None = None):
    """Minimum time (s) to move ``distance_m`` (scalar or array, metres) from rest to rest."""
    d = np.abs(np.asarray(distance_m, dtype=np.float64))
    ta_full = _accel_time(np.float64(vmax), amax, jmax)
    cruise = d >= vmax * ta_full
    # speed peak when vmax is not reached: solve v * T_a(v) = d in closed form
    if jmax is None:
        v_peak = np.sqrt(d * amax)
    else:
        v_corner = amax * amax / jmax  # below this speed the acceleration never reaches amax
        v_low = np.cbrt(d * d * jmax / 4.0)
        k = amax / jmax
        v_high = 0.5 * amax * (-k + np.sqrt(k * k + 4.0 * d / amax))
        v_peak = np.where(v_low < v_corner, v_low, v_high)
    t = np.where(cruise, ta_full + d / vmax, 2.0 * _accel_time(np.minimum(v_peak, vmax), amax, jmax))
    return float(t) if t.ndim == 0 else t


def _phase_times(distance_m: np.ndarray, vmax: float, amax: float, jmax: float | None):
    """Per leg: jerk time, constant-acceleration time, cruise time (s) and peak speed, peak acceleration."""
    d = np.abs(np.asarray(distance_m, dtype=np.float64))
    total = np.asarray(rest_to_rest_time(d, vmax, amax, jmax), dtype=np.float64)
    # peak speed from the time: v_peak * (T - t_cruise) ... solved per case below
    ta_full = _accel_time(np.float64(vmax), amax, jmax)
    cruise = d >= vmax * ta_full
    half = np.where(cruise, ta_full, total / 2.0)  # rest-to-peak time
    if jmax is None:
        t_jerk = np.zeros_like(d)
        v_peak = np.where(cruise, vmax, amax * half)
        a_peak = np.full_like(d, amax)
    else:
        t_jerk = np.where(half >= 2.0 * amax / jmax, amax / jmax, half / 2.0)
        a_peak = jmax * t_jerk
        v_peak = np.where(cruise, vmax, a_peak * (half - t_jerk))
    t_const = half - 2.0 * t_jerk
    t_cruise = np.where(cruise, total - 2.0 * half, 0.0)
    return t_jerk, t_const, t_cruise, v_peak, a_peak, total


def _accelerating(tau, t_jerk, t_const, v_peak, a_peak):
    """Distance (m), speed and acceleration ``tau`` seconds into the rest-to-``v_peak`` half (tau in [0, half])."""
    jerk = np.divide(a_peak, t_jerk, out=np.zeros_like(a_peak * tau), where=t_jerk > 0)
    half = 2.0 * t_jerk + t_const
    # phase 1: jerk up
    s1 = jerk * tau**3 / 6.0
    v1 = 0.5 * jerk * tau**2
    a1 = jerk * tau
    # phase 2: constant acceleration
    tj_dist = jerk * t_jerk**3 / 6.0
    tj_speed = 0.5 * a_peak * t_jerk
    t2 = tau - t_jerk
    s2 = tj_dist + tj_speed * t2 + 0.5 * a_peak * t2**2
    v2 = tj_speed + a_peak * t2
    # phase 3: jerk down, the mirror image of phase 1 about the peak speed
    sigma = half - tau
    s3 = 0.5 * v_peak * half - (v_peak * sigma - jerk * sigma**3 / 6.0)
    v3 = v_peak - 0.5 * jerk * sigma**2
    a3 = jerk * sigma
    in1 = tau <= t_jerk
    in3 = tau >= t_jerk + t_const
    s = np.where(in1, s1, np.where(in3, s3, s2))
    v = np.where(in1, v1, np.where(in3, v3, v2))
    a = np.where(in1, a1, np.where(in3, a3, a_peak))
    return s, v, a


def sample_rest_to_rest(distance_m, t_s, vmax: float, amax: float, jmax: float | None = None):
    """Distance along the leg (m), speed (m/s) and acceleration (m/s^2) of the time-optimal move.

    distance_m: (n,) leg lengths; t_s: times (s) broadcastable against (n, 1), e.g. (k,) or (n, k).
    Returns three (n, k) arrays. Before t=0 the drone rests at 0; after its arrival it rests at the
    leg's end. Acceleration is signed along the leg (negative while braking).
    """
    d = np.abs(np.asarray(distance_m, dtype=np.float64)).reshape(-1, 1)
    t_jerk, t_const, t_cruise, v_peak, a_peak, total = _phase_times(d, vmax, amax, jmax)
    t = np.clip(np.broadcast_to(np.asarray(t_s, dtype=np.float64), np.broadcast_shapes(d.shape, np.shape(t_s))), 0.0, total)
    half = 2.0 * t_jerk + t_const
    s_up, v_up, a_up = _accelerating(np.minimum(t, half), t_jerk, t_const, v_peak, a_peak)
    s_down, v_down, a_down = _accelerating(np.clip(total - t, 0.0, half), t_jerk, t_const, v_peak, a_peak)
    braking = t >= total - half
    accelerating = t < half
    s = np.where(accelerating, s_up, np.where(braking, d - s_down, s_up + v_peak * (t - half)))
    v = np.where(accelerating, v_up, np.where(braking, v_down, v_peak))
    a = np.where(accelerating, a_up, np.where(braking, -a_down, 0.0))
    return s, v, a


STRETCH_ROUNDS = 8  # at most this many stretches of a shared profile to bring the sampled limits in


def shared_profile(positions_of: Callable[[np.ndarray], np.ndarray], reach_m: float, limits, dt: float) -> np.ndarray:
    """(steps, n, 3) ``positions_of(s)`` sampled every dt on one rest-to-rest S-curve s(t) from 0 to 1.

    positions_of maps (k,) values of s to (k, n, 3) positions. s(t) is the time-optimal profile of
    reach_m metres (the longest drone path, a first guess) divided by reach_m, stretched in time
    until the sampled speed, acceleration and jerk of every drone (finite differences, as
    planner.verify takes them) are within ``limits``. The last sample is at s = 1.
    """
    if reach_m <= 0:
        return positions_of(np.zeros(1))
    stretch = 1.0
    for _ in range(STRETCH_ROUNDS):
        total = float(rest_to_rest_time(reach_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)) * stretch
        t = np.arange(int(np.ceil(total / dt - 1e-9)) + 1) * dt
        along, _, _ = sample_rest_to_rest([reach_m], np.minimum(t / stretch, total / stretch),
                                          limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)
        s = np.minimum(along[0] / reach_m, 1.0)
        s[-1] = 1.0
        positions = positions_of(s)
        over = limit_excess(positions, dt, limits)
        if over <= 1.0:
            return positions
        stretch *= over * 1.002
    raise ValueError("shared_profile: the sampled limits did not converge")  # not reached: excess falls as stretch^-1..3


def limit_excess(positions: np.ndarray, dt: float, limits) -> float:
    """The time stretch that would bring the worst sampled speed, acceleration or jerk within the limits (<= 1: within)."""
    padded = np.concatenate([positions[:1], positions[:1], positions, positions[-1:], positions[-1:]])
    excess = 0.0
    derivative = padded
    for order, limit in ((1, limits.vmax_mps), (2, limits.amax_mps2), (3, limits.jmax_mps3)):
        derivative = np.diff(derivative, axis=0) / dt
        if limit is not None:
            peak = float(np.linalg.norm(derivative, axis=2).max(initial=0.0))
            excess = max(excess, (peak / limit) ** (1.0 / order))
    return excess
