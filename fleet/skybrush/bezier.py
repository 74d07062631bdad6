"""Piecewise Bezier paths, as Skybrush stores them: fitted to planned samples, evaluated at any time.

A path is a chain of segments. Each segment has a duration and, per axis, 1, 2, 4 or 8 Bezier
control points (constant, linear, cubic, 7th degree) whose first is the previous segment's
last. Files store control points as integers in units of a quantum (``quantum_m``), so
:func:`fit` checks every planned sample against the rounded control points, not the ideal ones.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

MAX_DEGREE = 7


def bezier_to_power(control: np.ndarray) -> np.ndarray:
    """Power-basis coefficients c_k (x = sum c_k tau^k, tau in [0, 1]) of Bezier ``control`` (d+1, ...)."""
    control = np.asarray(control, dtype=np.float64)
    d = control.shape[0] - 1
    matrix = np.array(
        [[math.comb(d, i) * math.comb(d - i, k - i) * (-1) ** (k - i) if k >= i else 0 for i in range(d + 1)] for k in range(d + 1)],
        dtype=np.float64,
    )
    return np.tensordot(matrix, control, axes=1)


class Path:
    """A piecewise polynomial path. ``start_s`` (m,), ``duration_s`` (m,) seconds; ``coeffs`` (m, 8, 3)
    power-basis coefficients in the segment's own tau in [0, 1], metres. Before the first segment
    the path rests at ``start`` (3,); after the last, at its end."""

    def __init__(self, start: np.ndarray, duration_s: np.ndarray, coeffs: np.ndarray) -> None:
        self.start = np.asarray(start, dtype=np.float64)
        self.duration_s = np.asarray(duration_s, dtype=np.float64)
        self.coeffs = np.asarray(coeffs, dtype=np.float64).reshape(-1, MAX_DEGREE + 1, 3)
        self.start_s = np.concatenate([[0.0], np.cumsum(self.duration_s)[:-1]])

    @classmethod
    def from_bezier(cls, start, segments: list[tuple[float, list[np.ndarray]]]) -> "Path":
        """``segments``: (duration_s, [x, y, z] control points of each axis, first = the start) in metres."""
        coeffs = np.zeros((len(segments), MAX_DEGREE + 1, 3))
        for k, (_, axes) in enumerate(segments):
            for axis, control in enumerate(axes):
                power = bezier_to_power(control)
                coeffs[k, : power.size, axis] = power
        return cls(start, np.array([s[0] for s in segments], dtype=np.float64), coeffs)

    @property
    def total_s(self) -> float:
        return float(self.duration_s.sum())

    def position_at(self, t_s) -> np.ndarray:
        """Positions (N, 3) metres at times ``t_s`` (N,) seconds from the path's start."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if not len(self.duration_s):
            return np.broadcast_to(self.start, (t.size, 3)).copy()
        index = np.clip(np.searchsorted(self.start_s, t, side="right") - 1, 0, len(self.start_s) - 1)
        duration = self.duration_s[index]
        tau = np.where(duration > 0, np.clip((t - self.start_s[index]) / np.where(duration > 0, duration, 1.0), 0.0, 1.0), 1.0)
        coeffs = self.coeffs[index]
        result = coeffs[:, MAX_DEGREE]
        for k in range(MAX_DEGREE - 1, -1, -1):
            result = result * tau[:, None] + coeffs[:, k]
        return np.where((t < 0)[:, None], self.start, result)


@dataclass(frozen=True)
class FitSegment:
    """``samples`` sample intervals long; ``points`` (degree+1, 3) int64 control points in quanta."""

    samples: int
    points: np.ndarray


HOLD_QUANTA = 1
"""An axis whose control points in a span are all within this many quanta of the first is stored constant."""
INITIAL_SPAN_S = 4.0
"""The longest first guess of a segment between breaks; spans that miss the tolerance are halved."""


def fit(
    positions: np.ndarray,
    dt: float,
    degree: int,
    quantum_m: float,
    tolerance_m: float,
    max_samples: int,
    limit_quanta: int = 2**62,
) -> list[FitSegment]:
    """Bezier segments of ``degree`` through ``positions`` (steps, 3) metres sampled every ``dt`` s.

    The segments are the spans of one least-squares spline of that degree (scipy's
    ``make_lsq_spline``), so the path and its first ``degree - 1`` derivatives are continuous up to
    the rounding of the control points. Knots sit on samples, so every duration is a whole number
    of samples: first where the plan changes its ``degree``-th derivative (a jerk-limited plan is
    piecewise cubic, so a cubic spline with these knots nearly reproduces it), and at most
    INITIAL_SPAN_S apart; then a span whose rounded path misses a sample by more than
    ``tolerance_m``, or whose control points exceed +-``limit_quanta``, is halved until every span
    hits. A one-sample span that still misses (a kink in the path: a velocity step) becomes a
    straight segment between its two samples. Spans are at most ``max_samples`` long. ValueError if
    the path leaves +-``limit_quanta``.
    """
    positions = np.asarray(positions, dtype=np.float64)
    steps = positions.shape[0]
    if steps < 2:
        return []
    knots = _initial_knots(steps, _breaks(positions, dt, degree), max(1, min(max_samples, int(round(INITIAL_SPAN_S / dt)))))
    while True:
        points = _spline_spans(positions, knots, degree, quantum_m)
        bad = _bad_spans(positions, knots, points, quantum_m, tolerance_m, limit_quanta)
        splittable = bad & (np.diff(knots) > 1)
        if not splittable.any():
            break
        middles = (knots[:-1][splittable] + knots[1:][splittable]) // 2
        knots = np.unique(np.concatenate([knots, middles]))
    if bad.any():
        worst = int(knots[:-1][bad][0])
        raise ValueError(f"the path cannot be stored within {tolerance_m} m near sample {worst} (out of range or too sharp)")
    return [FitSegment(int(n), p) for n, p in zip(np.diff(knots), points)]


BREAK_MPS = 0.5
"""A change of the sampled highest derivative (m/s^degree) above this between samples marks a knot."""


def _breaks(positions: np.ndarray, dt: float, degree: int) -> np.ndarray:
    """Samples where the planned path changes its ``degree``-th derivative: knots the spline needs.

    A jump of that derivative between two samples shows in ``degree`` + 1 consecutive finite
    differences of order ``degree`` + 1; each run of such samples gives one knot, at its middle."""
    if positions.shape[0] < degree + 3:
        return np.zeros(0, dtype=np.int64)
    change = np.linalg.norm(np.diff(positions, degree + 1, axis=0), axis=1) / dt**degree
    flagged = np.flatnonzero(change > BREAK_MPS)
    if flagged.size == 0:
        return flagged
    runs = np.split(flagged, np.flatnonzero(np.diff(flagged) > 1) + 1)
    return np.array([int(round(run.mean())) + (degree + 1) // 2 for run in runs], dtype=np.int64).clip(0, positions.shape[0] - 1)


MIN_SPAN_SAMPLES = 3
"""Breaks closer than this are merged: the rounding of a short span's control points moves its
acceleration by about 18 quanta / T^2 (0.07 m/s^2 for 1 mm at 0.5 s, 1.2 m/s^2 at 3 samples of 25 Hz)."""


def _initial_knots(steps: int, breaks: np.ndarray, span: int) -> np.ndarray:
    """The path's ends and its breaks (dropped when closer than MIN_SPAN_SAMPLES to the previous
    knot), with gaps longer than ``span`` samples divided evenly."""
    knots = [0]
    for b in np.unique(breaks):
        if b - knots[-1] >= MIN_SPAN_SAMPLES and steps - 1 - b >= 1:
            knots.append(int(b))
    knots.append(steps - 1)
    filled = [knots[0]]
    for a, b in zip(knots[:-1], knots[1:]):
        parts = -(-(b - a) // span)
        filled.extend(int(round(a + (b - a) * i / parts)) for i in range(1, parts + 1))
    return np.unique(filled)


def _bernstein(tau: np.ndarray, degree: int) -> np.ndarray:
    k = np.arange(degree + 1)
    binomial = np.array([math.comb(degree, i) for i in k], dtype=np.float64)
    return binomial * tau[:, None] ** k * (1.0 - tau[:, None]) ** (degree - k)


def _spline_spans(positions: np.ndarray, knots: np.ndarray, degree: int, quantum_m: float) -> list[np.ndarray]:
    """Rounded Bezier control points (degree+1, 3) of each span of the least-squares spline."""
    from scipy.interpolate import make_lsq_spline

    steps = positions.shape[0]
    x = np.arange(steps, dtype=np.float64)
    k = min(degree, len(knots))  # a short path cannot carry a spline of full degree
    t = np.concatenate([np.full(k, knots[0]), knots, np.full(k, knots[-1])]).astype(np.float64)
    spline = make_lsq_spline(x, positions, t, k=k)
    nodes = np.linspace(0.0, 1.0, degree + 1)
    lengths = np.diff(knots).astype(np.float64)
    times = knots[:-1, None] + nodes[None, :] * lengths[:, None]  # (spans, degree+1) in samples
    values = spline(times.ravel()).reshape(len(lengths), degree + 1, 3)
    control = np.einsum("ij,sjx->six", np.linalg.inv(_bernstein(nodes, degree)), values)
    quanta = np.rint(control / quantum_m).astype(np.int64)
    return list(quanta)


def _bad_spans(positions, knots, points, quantum_m, tolerance_m, limit_quanta) -> np.ndarray:
    """(spans,) bool: the span misses a sample by more than the tolerance or leaves the range.

    In place, each span is made to start where the previous one ends, and holds are made constant."""
    bad = np.zeros(len(points), dtype=bool)
    degree = points[0].shape[0] - 1
    for s, (a, b) in enumerate(zip(knots[:-1], knots[1:])):
        window = positions[a : b + 1]
        control = points[s]
        if s:
            control[0] = points[s - 1][-1]
        held = np.abs(control - control[0]).max(axis=0) <= HOLD_QUANTA
        control[:, held] = control[0, held]
        if np.abs(control).max() > limit_quanta:
            bad[s] = True
            continue
        error = _basis(int(b - a), degree) @ (control * quantum_m) - window
        bad[s] = np.linalg.norm(error, axis=1).max() > tolerance_m
        if bad[s] and b - a == 1:  # a kink the spline cannot follow: a straight segment between the samples
            control[:] = control[0] + np.outer(np.arange(degree + 1) / degree, np.rint(window[-1] / quantum_m) - control[0])
            control[:] = np.rint(control)
            error = _basis(1, degree) @ (control * quantum_m) - window
            bad[s] = np.abs(control).max() > limit_quanta or np.linalg.norm(error, axis=1).max() > tolerance_m
    return bad


@functools.lru_cache(maxsize=512)
def _basis(samples: int, degree: int) -> np.ndarray:
    """Bernstein basis (samples+1, degree+1) at a span's samples."""
    return _bernstein(np.arange(samples + 1) / samples, degree)
