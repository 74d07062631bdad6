"""The judge of every plan: limits, continuous separation, arrival, and how close to the physical bound.

Kinematics use finite differences of the samples. Before the first and after the last sample the
drones are taken to hover (the samples are padded with two copies of the first and of the last
position), so a plan that starts or stops abruptly is caught:
    v_k = (x_{k+1} - x_k) / dt,  a_k = (x_{k+1} - 2 x_k + x_{k-1}) / dt^2,
    j_k = (x_{k+2} - 3 x_{k+1} + 3 x_k - x_{k-1}) / dt^3.

Separation is CONTINUOUS: between consecutive samples every drone flies a straight segment, so
the closest approach of each pair is the minimum of |p + s q| over s in [0, 1] (p relative position,
q relative displacement). Candidate pairs come from a cKDTree per time chunk; a chunk spans at
most ``_CHUNK_TRAVEL_M`` of travel by the fastest drone, and a pair is a candidate when it starts
the chunk within max(min_separation_m, d) + 2 x that travel, d being the closest approach found
so far (at first the closest pair of the first or the last sample, both part of the plan): the
overall minimum is at most d, so the minimum found, and every pair under the separation, is exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from planner.assignment import bottleneck_matching, min_sum_assignment
from planner.errors import InputError
from planner.limits import Limits
from planner.profiles import rest_to_rest_time

ARRIVAL_TOLERANCE_M = 0.01
_SLACK = 1e-9  # relative slack on limits, for floating-point rounding only
_CHUNK_TRAVEL_M = 0.5
_MAX_CHUNK_STEPS = 128
_KINEMATIC_CHUNK_STEPS = 256


@dataclass
class VerifyReport:
    """ok is True when ``violations`` is empty; ``figures`` holds the measured numbers (SI units).

    min_distance_m: (steps - 1,) closest approach in each sample interval (exact where it is
    below the chunk's candidate radius, which includes every interval under the separation).
    """

    ok: bool
    violations: list[str]
    figures: dict
    min_distance_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))


@dataclass
class _Peak:
    value: float = 0.0
    step: int = 0
    drone: int = 0
    axis_values: np.ndarray = field(default_factory=lambda: np.zeros(3))


# finite-difference stencils over the padded samples; the exponent of dt is len(stencil) - 1
_STENCILS = {
    "speed": np.array([-1.0, 1.0]),
    "accel": np.array([1.0, -2.0, 1.0]),
    "jerk": np.array([-1.0, 3.0, -3.0, 1.0]),
}


def _kinematic_peaks(positions: np.ndarray, dt: float) -> dict[str, _Peak]:
    """3D-norm and per-axis maxima of speed, acceleration and jerk, chunked over time.

    The padded sequence is Y[m] = positions[clip(m - 2, 0, steps - 1)], m = 0 .. steps + 3; a
    peak's step is the sample at (or starting) the centre of its stencil.
    """
    steps = positions.shape[0]
    padded_length = steps + 4
    peaks = {name: _Peak() for name in _STENCILS}
    for m0 in range(0, padded_length - 1, _KINEMATIC_CHUNK_STEPS):
        m = np.arange(m0, min(m0 + _KINEMATIC_CHUNK_STEPS + 3, padded_length))
        window = positions[np.clip(m - 2, 0, steps - 1)]
        for name, stencil in _STENCILS.items():
            count = min(_KINEMATIC_CHUNK_STEPS, window.shape[0] - stencil.size + 1)
            if count <= 0:
                continue
            diff = sum(c * window[i : i + count] for i, c in enumerate(stencil)) / dt ** (stencil.size - 1)
            norm = np.linalg.norm(diff, axis=2)
            step, drone = np.unravel_index(int(np.argmax(norm)), norm.shape)
            peak = peaks[name]
            peak.axis_values = np.maximum(peak.axis_values, np.abs(diff).max(axis=(0, 1)))
            if norm[step, drone] > peak.value:
                peak.value, peak.step, peak.drone = float(norm[step, drone]), int(m0 + step - 2 + (stencil.size - 1) // 2), int(drone)
    return peaks


def _step_length_blocks(positions: np.ndarray):
    """Per-drone distance (m) of each sample interval, (L, n) blocks in time order, to bound memory."""
    for k0 in range(0, positions.shape[0] - 1, _KINEMATIC_CHUNK_STEPS):
        yield np.linalg.norm(np.diff(positions[k0 : k0 + _KINEMATIC_CHUNK_STEPS + 1], axis=0), axis=2)


def _chunks_by_travel(positions: np.ndarray) -> list[tuple[int, int]]:
    """Sample ranges [k0, k1] in which the fastest drone travels at most _CHUNK_TRAVEL_M."""
    step_max = np.concatenate([np.zeros(0)] + [lengths.max(axis=1) for lengths in _step_length_blocks(positions)])
    chunks, k0, travel = [], 0, 0.0
    for k, length in enumerate(step_max):
        if k > k0 and (travel + length > _CHUNK_TRAVEL_M or k - k0 >= _MAX_CHUNK_STEPS):
            chunks.append((k0, k))
            k0, travel = k, 0.0
        travel += length
    if step_max.size:
        chunks.append((k0, step_max.size))
    return chunks


def _segment_closest(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p: (L+1, P, 3) relative positions -> (L, P) closest distance and parameter s in [0, 1]."""
    a, q = p[:-1], np.diff(p, axis=0)
    qq = np.einsum("lpk,lpk->lp", q, q)
    s = np.where(qq > 0, np.clip(-np.einsum("lpk,lpk->lp", a, q) / np.where(qq > 0, qq, 1.0), 0.0, 1.0), 0.0)
    return np.linalg.norm(a + s[..., None] * q, axis=2), s


def _nearest_neighbour_m(points: np.ndarray) -> float:
    """The smallest distance between two of points (k, 3); inf for fewer than two."""
    return float(cKDTree(points).query(points, k=2)[0][:, 1].min()) if len(points) > 1 else np.inf


def _continuous_separation(positions: np.ndarray, min_separation_m: float):
    """Per-interval minimum distance (steps-1,), the overall closest approach, and how many pairs break the limit."""
    steps, n, _ = positions.shape
    per_interval = np.full(max(steps - 1, 0), np.inf)
    best = {"distance_m": np.inf, "pair": (0, 0), "time_index": 0.0}
    violating_codes = []  # pair (i, j) as i * n + j
    # the closest approach so far bounds the overall one from above (first and last sample included),
    # so pairs starting a chunk farther than it + 2 x travel cannot hold the minimum or a violation
    closest_m = min(_nearest_neighbour_m(positions[0]), _nearest_neighbour_m(positions[-1]))
    for k0, k1 in _chunks_by_travel(positions):
        window = positions[k0 : k1 + 1]
        travel = np.linalg.norm(window - window[0], axis=2).max()
        tree = cKDTree(window[0])
        radius = max(min_separation_m, min(closest_m, best["distance_m"])) + 2.0 * travel
        pairs = tree.query_pairs(radius, output_type="ndarray")
        if pairs.size == 0:
            continue
        distance, s = _segment_closest(window[:, pairs[:, 0]] - window[:, pairs[:, 1]])
        per_interval[k0:k1] = np.minimum(per_interval[k0:k1], distance.min(axis=1))
        seg, pair = np.unravel_index(int(np.argmin(distance)), distance.shape)
        if distance[seg, pair] < best["distance_m"]:
            best = {"distance_m": float(distance[seg, pair]), "pair": tuple(int(v) for v in pairs[pair]),
                    "time_index": float(k0 + seg + s[seg, pair])}
        under = (distance < min_separation_m * (1 - _SLACK)).any(axis=0)
        violating_codes.append(pairs[under, 0].astype(np.int64) * n + pairs[under, 1])
    pairs_under = np.unique(np.concatenate(violating_codes)).size if violating_codes else 0
    return per_interval, best, pairs_under


def _position_at(positions: np.ndarray, drone: int, time_index: float) -> np.ndarray:
    k = min(int(time_index), positions.shape[0] - 1)
    k_next = min(k + 1, positions.shape[0] - 1)
    s = time_index - k
    return (1 - s) * positions[k, drone] + s * positions[k_next, drone]


def _fmt_point(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ")"


def verify_plan(
    positions: np.ndarray,
    dt: float,
    start: np.ndarray,
    end: np.ndarray,
    limits: Limits,
    *,
    path_ratio: bool = True,
    bottleneck_m: float | None = None,
) -> VerifyReport:
    """Check a plan against the limits and measure it.

    positions: (steps, n, 3) float64, metres, ENU, every ``dt`` s; start, end: (n, 3); drone i
    starts at start[i] and must end, at rest, on a distinct row of ``end``.
    path_ratio=False skips the exact min-sum assignment (the slowest figure: 6 s at 5,000 drones
    sphere -> helix, more on harder pairs), which only feeds ``path_over_min_sum``.
    bottleneck_m: the bottleneck assignment's longest leg (metres) when the caller already has it
    (planner.assignment.bottleneck_matching of start and end); computed here otherwise.
    """
    positions = np.asarray(positions, dtype=np.float64)
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[0] < 1:
        raise InputError(f"plan: positions must have shape (steps, n, 3), got {positions.shape}")
    steps, n, _ = positions.shape
    if start.shape != (n, 3) or end.shape != (n, 3):
        raise InputError(f"plan has {n} drones but start has {start.shape[0]} and end {end.shape[0]} points")
    if not dt > 0:
        raise InputError(f"plan: dt must be positive, got {dt}")
    violations: list[str] = []
    duration_s = (steps - 1) * dt

    peaks = _kinematic_peaks(positions, dt)
    limit_of = {"speed": (limits.vmax_mps, "m/s"), "accel": (limits.amax_mps2, "m/s^2"), "jerk": (limits.jmax_mps3, "m/s^3")}
    for name, (limit, unit) in limit_of.items():
        peak = peaks[name]
        if limit is not None and peak.value > limit * (1 + _SLACK):
            k = min(max(peak.step, 0), steps - 1)
            violations.append(
                f"{name}: drone {peak.drone} reaches {peak.value:.2f} {unit} (limit {limit:.2f}) "
                f"at t={k * dt:.2f} s near {_fmt_point(positions[k, peak.drone])}"
            )

    per_interval, closest, pairs_under = _continuous_separation(positions, limits.min_separation_m)
    min_separation_m = closest["distance_m"] if n > 1 and steps > 1 else float("inf")
    if n > 1 and steps == 1:
        min_separation_m = float(cKDTree(positions[0]).query(positions[0], k=2)[0][:, 1].min())
    if pairs_under:
        i, j = closest["pair"]
        violations.append(
            f"separation: drones {i} and {j} come {min_separation_m:.2f} m apart (limit {limits.min_separation_m:.2f}) "
            f"at t={closest['time_index'] * dt:.2f} s near {_fmt_point(_position_at(positions, i, closest['time_index']))}"
            f"; {pairs_under} pair(s) under the limit"
        )

    start_error_m = float(np.linalg.norm(positions[0] - start, axis=1).max())
    if start_error_m > ARRIVAL_TOLERANCE_M:
        drone = int(np.argmax(np.linalg.norm(positions[0] - start, axis=1)))
        violations.append(f"start: drone {drone} starts {start_error_m:.3f} m from its start point")

    target_distance, target = cKDTree(end).query(positions[-1], k=1)
    arrival_error_m = float(target_distance.max())
    if arrival_error_m > ARRIVAL_TOLERANCE_M:
        drone = int(np.argmax(target_distance))
        violations.append(
            f"arrival: drone {drone} ends {arrival_error_m:.3f} m from the nearest target, at {_fmt_point(positions[-1, drone])}"
        )
    unused_targets = n - np.unique(target).size
    if unused_targets:
        violations.append(f"targets: {unused_targets} target(s) unused; several drones end on the same target")
    final_speed_mps = float(np.linalg.norm(positions[-1] - positions[-2], axis=1).max() / dt) if steps > 1 else 0.0
    if final_speed_mps > limits.amax_mps2 * dt * (1 + _SLACK):
        violations.append(f"at rest: the plan ends with a drone moving at {final_speed_mps:.2f} m/s")

    if bottleneck_m is None:
        bottleneck_m = bottleneck_matching(cdist(start, end))[1]
    lower_bound_s = float(rest_to_rest_time(bottleneck_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
    path_length_m = float(sum(lengths.sum() for lengths in _step_length_blocks(positions)))
    min_sum_m = float(min_sum_assignment(start, end)[1].sum()) if path_ratio else float("nan")

    figures = {
        "drones": n,
        "steps": steps,
        "dt_s": dt,
        "duration_s": duration_s,
        "max_speed_mps": peaks["speed"].value,
        "max_speed_axis_mps": peaks["speed"].axis_values.tolist(),
        "max_accel_mps2": peaks["accel"].value,
        "max_accel_axis_mps2": peaks["accel"].axis_values.tolist(),
        "max_jerk_mps3": peaks["jerk"].value,
        "jerk_checked": limits.jmax_mps3 is not None,
        "min_separation_m": min_separation_m,
        "min_separation_pair": list(closest["pair"]),
        "min_separation_time_s": closest["time_index"] * dt,
        "pairs_under_separation": pairs_under,
        "start_error_m": start_error_m,
        "arrival_error_m": arrival_error_m,
        "final_speed_mps": final_speed_mps,
        "targets_one_to_one": unused_targets == 0,
        "bottleneck_leg_m": bottleneck_m,
        "lower_bound_s": lower_bound_s,
        "duration_over_bound": duration_s / lower_bound_s if lower_bound_s > 0 else float("inf"),
        "path_length_m": path_length_m,
        "min_sum_length_m": min_sum_m,
        "path_over_min_sum": path_length_m / min_sum_m if min_sum_m > 0 else float("nan"),
    }
    return VerifyReport(ok=not violations, violations=violations, figures=figures, min_distance_m=per_interval)
