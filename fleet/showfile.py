"""The per-drone show file: header, trajectory as quintic Bezier segments, light program, CRC32.

The byte layout is specified in ``docs/showfile.md``. :func:`fit_show` turns planned 25 Hz samples
into compact segments, each verified against every sample it covers; :func:`encode` and
:func:`decode` write and read the file, and decoding refuses anything truncated, corrupt or of
another version with a :class:`ShowFileError` that says what is wrong.
"""

from __future__ import annotations

import bisect
import functools
import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from planner.errors import InputError

MAGIC = b"DSHW"
VERSION = 1
DEGREE = 5
MAX_SEGMENT_SAMPLES = 0xFFFF

HEADER = struct.Struct("<4sHHIHHIIiifffII6f")
"""magic, version, header_size, crc32, slot, flags, show_id, dt_us, origin_lat_e7, origin_lon_e7,
origin_alt_m, heading_deg, max_error_m, segment_count, keyframe_count, and the first segment's
P0 and P1 (2 x 3 x float32, metres)."""
CRC_OFFSET = 8
"""The integrity CRC32 sits in the header, not at the end: a file that ends in its own CRC has the
same MAVFTP CRC32 as every other file of its length, so ``SHOW_CRC`` could not tell files apart."""
SEGMENT = struct.Struct("<H12f")
"""samples (uint16, duration in dt steps), control points P2..P5 (4 x 3 x float32, metres).
P0 and P1 follow from the previous segment (:func:`_continued_p1`), so the path is C1 exactly."""
KEYFRAME = struct.Struct("<H3B")
"""samples since the previous keyframe (uint16), r, g, b (uint8)."""
CRC = struct.Struct("<I")


def integrity_crc(data: bytes) -> int:
    """zlib CRC32 of the file with its CRC field left out."""
    return zlib.crc32(data[CRC_OFFSET + CRC.size :], zlib.crc32(data[:CRC_OFFSET]))


def with_integrity_crc(data: bytes) -> bytes:
    """``data`` with its header CRC field recomputed (for tools and tests that edit a file)."""
    return data[:CRC_OFFSET] + CRC.pack(integrity_crc(data)) + data[CRC_OFFSET + CRC.size :]


class ShowFileError(InputError):
    """A show file that must not be flown: truncated, corrupt, of another version, or inconsistent."""


@dataclass(frozen=True)
class ShowHeader:
    """What a drone needs to know besides its path: who it is, the time base and the show frame."""

    slot: int
    show_id: int
    dt_s: float
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    heading_deg: float
    max_error_m: float
    version: int = VERSION

    @property
    def origin(self) -> tuple[float, float, float]:
        return (self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)


def _bernstein(tau: np.ndarray, degree: int) -> np.ndarray:
    """(len(tau), degree+1) Bernstein basis values at ``tau`` in [0, 1]."""
    i = np.arange(degree + 1)
    coeff = np.array([math.comb(degree, k) for k in i], dtype=np.float64)
    tau = tau[:, None]
    return coeff * tau**i * (1.0 - tau) ** (degree - i)


# position = sum_k tau^k (M @ P)_k for Bezier control points P: M[k, i] = C(n,i) C(n-i,k-i) (-1)^(k-i)
_BEZIER_TO_POWER = np.array(
    [[math.comb(DEGREE, i) * math.comb(DEGREE - i, k - i) * (-1) ** (k - i) if k >= i else 0 for i in range(DEGREE + 1)] for k in range(DEGREE + 1)],
    dtype=np.float64,
)
_POWERS = np.arange(DEGREE + 1)
# d^r/dtau^r tau^k = k!/(k-r)! tau^(k-r): factors and exponents for r = 0, 1, 2
_FALLING = np.array([[math.perm(k, r) for k in _POWERS] for r in range(3)], dtype=np.float64)
_EXPONENTS = np.array([np.maximum(_POWERS - r, 0) for r in range(3)])
_RATE_POWERS = np.arange(3)


def _power_rows(tau: np.ndarray, order: int, duration_s: np.ndarray) -> np.ndarray:
    """(order+1, N, 6): rows that turn power-basis coefficients into d^r/dt^r position, r = 0..order."""
    rows = _FALLING[: order + 1, None, :] * tau[None, :, None] ** _EXPONENTS[: order + 1, None, :]
    return rows / duration_s[None, :, None] ** _RATE_POWERS[: order + 1, None, None]


class ShowTrajectory:
    """One drone's decoded show: a C1-continuous chain of quintic Bezier segments and a light program.

    ``segment_samples`` (m,) int: duration of each segment in ``header.dt_s`` steps.
    ``control_points`` (m, 6, 3) float64 metres, show frame; P0 of a segment is P5 of the previous
    and P1 continues its end velocity (:func:`_continued_p1`).
    ``keyframe_samples`` (k,) int: absolute sample index of each colour keyframe (the first is 0).
    ``keyframe_colors`` (k, 3) uint8; colours fade linearly between keyframes.
    Time arguments are seconds since the show start, scalars or arrays; they are clamped to
    [0, duration_s].
    """

    def __init__(self, header: ShowHeader, segment_samples, control_points, keyframe_samples, keyframe_colors) -> None:
        self.header = header
        self.segment_samples = np.asarray(segment_samples, dtype=np.int64)
        self.control_points = np.asarray(control_points, dtype=np.float64)
        self.keyframe_samples = np.asarray(keyframe_samples, dtype=np.int64)
        self.keyframe_colors = np.asarray(keyframe_colors, dtype=np.uint8)
        self._durations_s = self.segment_samples * header.dt_s
        self._starts_s = np.concatenate([[0.0], np.cumsum(self._durations_s)[:-1]])
        self._starts_list, self._durations_list = self._starts_s.tolist(), self._durations_s.tolist()
        self._power = np.einsum("kj,mjx->mkx", _BEZIER_TO_POWER, self.control_points)  # (m, 6, 3) in tau
        self._key_times_s = self.keyframe_samples * header.dt_s

    @property
    def duration_s(self) -> float:
        return float(self.segment_samples.sum() * self.header.dt_s)

    def _evaluate(self, t_s, order: int) -> np.ndarray:
        """Rows of ``order`` + 1 arrays: position and its time derivatives up to ``order`` at ``t_s``."""
        t = np.clip(np.asarray(t_s, dtype=np.float64), 0.0, self.duration_s)
        if t.ndim == 0:  # the drone's control loop asks one time at a time: keep it cheap
            index = max(bisect.bisect_right(self._starts_list, float(t)) - 1, 0)
            duration = self._durations_list[index]
            tau = min(max((float(t) - self._starts_list[index]) / duration, 0.0), 1.0)
            return _power_rows(np.array([tau]), order, np.array([duration]))[:, 0] @ self._power[index]
        index = np.clip(np.searchsorted(self._starts_s, t, side="right") - 1, 0, len(self._starts_s) - 1)
        duration = self._durations_s[index]
        tau = np.clip((t - self._starts_s[index]) / duration, 0.0, 1.0)
        return np.einsum("onk,nkj->onj", _power_rows(tau.ravel(), order, duration.ravel()), self._power[index.ravel()]).reshape(
            (order + 1, *t.shape, 3)
        )

    def position_at(self, t_s) -> np.ndarray:
        """Position (3,) or (N, 3) in metres, show frame."""
        return self._evaluate(t_s, 0)[0]

    def velocity_at(self, t_s) -> np.ndarray:
        """Velocity (3,) or (N, 3) in m/s, show frame."""
        return self._evaluate(t_s, 1)[1]

    def acceleration_at(self, t_s) -> np.ndarray:
        """Acceleration (3,) or (N, 3) in m/s^2, show frame."""
        return self._evaluate(t_s, 2)[2]

    def setpoint_at(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position m, velocity m/s, acceleration m/s^2) at ``t_s``, cheaper than three calls."""
        position, velocity, acceleration = self._evaluate(t_s, 2)
        return position, velocity, acceleration

    def color_at(self, t_s) -> np.ndarray:
        """Colour (3,) or (N, 3) uint8 RGB, fading linearly between keyframes."""
        t = np.clip(np.asarray(t_s, dtype=np.float64), 0.0, self.duration_s)
        channels = [np.interp(t, self._key_times_s, self.keyframe_colors[:, c].astype(np.float64)) for c in range(3)]
        return np.rint(np.stack(channels, axis=-1)).astype(np.uint8)


# ---------------------------------------------------------------- fitting


def _continued_p1(p4_prev, p5_prev, samples_prev, samples):
    """P1 that continues the previous segment's end velocity into a segment of ``samples`` steps.

    The end velocity is 5 (P5' - P4') / T' and the start velocity 5 (P1 - P0) / T with P0 = P5',
    so P1 = P5' + (P5' - P4') T / T'. Encoder and decoder both use this expression, so the
    decoded path is exactly the verified one. Works on scalars and on arrays of segments.
    """
    p5_prev = np.asarray(p5_prev, dtype=np.float64)
    ratio = np.asarray(samples, dtype=np.float64) / np.asarray(samples_prev, dtype=np.float64)
    return p5_prev + (p5_prev - np.asarray(p4_prev, dtype=np.float64)) * np.expand_dims(ratio, -1)


@dataclass(frozen=True)
class _Target:
    """The planned samples of k drones fitted together, and how closely the fit must follow them.

    positions (steps, k, 3) m; velocities (steps, k, 3) m per sample, central differences (NaN at
    the two ends); max_position_m a 3D distance; max_velocity a 3D speed error in m per sample.
    """

    positions: np.ndarray
    velocities: np.ndarray
    max_position_m: float
    max_velocity: float

    @classmethod
    def of(cls, positions: np.ndarray, dt: float, max_error_m: float, max_speed_error_mps: float) -> "_Target":
        velocities = np.full_like(positions, np.nan)
        velocities[1:-1] = (positions[2:] - positions[:-2]) / 2.0
        return cls(positions, velocities, max_error_m, max_speed_error_mps * dt)


@functools.lru_cache(maxsize=4096)
def _segment_bases(count: int) -> tuple[np.ndarray, np.ndarray]:
    """(position basis (count+1, 6), velocity basis in metres per sample (count+1, 6)) of a segment of ``count`` steps.

    They depend only on the length, and the fit tries the same lengths for every drone: cached,
    a show's files encode about a third faster.
    """
    tau = np.arange(count + 1) / count
    position_basis = _bernstein(tau, DEGREE)
    velocity_basis = _bernstein(tau, DEGREE - 1) @ np.diff(np.eye(DEGREE + 1), axis=0) * (DEGREE / count)
    position_basis.flags.writeable = velocity_basis.flags.writeable = False
    return position_basis, velocity_basis


def _fit_segment(target: _Target, i: int, count: int, p0: np.ndarray, previous):
    """Control points (6, k, 3) covering samples i..i+count from ``p0`` (k, 3), or None if one misses the bounds.

    ``previous`` is (P4 (k, 3), samples) of the segment before, whose P5 is ``p0``; then P1 is fixed by
    :func:`_continued_p1` (C1). For the first segment it is None and P1 is fitted too. The free
    control points are least-squares fitted to positions and velocities (each row scaled by its
    bound), rounded to float32 as the file stores them, and the rounded curve is checked against
    every sample's position and velocity.
    """
    samples = target.positions[i : i + count + 1]
    velocities = target.velocities[i : i + count + 1]
    k = samples.shape[1]
    position_basis, velocity_basis = _segment_bases(count)
    known = ~np.isnan(velocities[:, 0, 0])
    basis = np.vstack([position_basis / target.max_position_m, velocity_basis[known] / target.max_velocity])
    values = np.vstack([samples / target.max_position_m, velocities[known] / target.max_velocity]).reshape(-1, 3 * k)
    fixed = [p0] if previous is None else [p0, _continued_p1(previous[0], p0, previous[1], count)]
    first_free = len(fixed)
    fixed_rows = np.array(fixed).reshape(first_free, 3 * k)  # one least-squares problem, 3 k right-hand sides
    rhs = values - basis[:, :first_free] @ fixed_rows
    free, *_ = np.linalg.lstsq(basis[:, first_free:], rhs, rcond=None)
    points = np.vstack([fixed_rows, free.astype(np.float32).astype(np.float64)])
    if previous is None:
        points[1] = points[1].astype(np.float32)  # the first P1 is stored in the header
    # a hair inside the bounds, as the decoder evaluates in another (power) basis at float times
    position_error = np.linalg.norm((position_basis @ points).reshape(samples.shape) - samples, axis=2)
    if position_error.max() > target.max_position_m - 1e-9:
        return None
    speed_error = np.linalg.norm((velocity_basis[known] @ points).reshape(velocities[known].shape) - velocities[known], axis=2)
    return None if speed_error.max(initial=0.0) > target.max_velocity - 1e-12 else points.reshape(DEGREE + 1, k, 3)


def _longest_fit(target: _Target, i: int, p0, previous):
    """(samples, control points) of the longest verified segment from sample ``i``.

    Grows the length geometrically to the first miss, then bisects; every accepted segment was
    checked against all its samples, so the result is always within the bounds.
    """
    remaining = min(len(target.positions) - 1 - i, MAX_SEGMENT_SAMPLES)
    best_n, best = 1, _fit_segment(target, i, 1, p0, previous)
    if best is None:
        raise ValueError(f"sample {i + 1} cannot be reached within the error bounds")
    n, miss = 2, remaining + 1
    while n <= remaining:
        fit = _fit_segment(target, i, n, p0, previous)
        if fit is None:
            miss = n
            break
        best_n, best = n, fit
        n = remaining + 1 if n == remaining else min(2 * n, remaining)
    lo, hi = best_n, miss
    while hi - lo > 1:
        mid = (lo + hi) // 2
        fit = _fit_segment(target, i, mid, p0, previous)
        if fit is None:
            hi = mid
        else:
            lo, best_n, best = mid, mid, fit
    return best_n, best


def _fit_trajectory(target: _Target) -> tuple[np.ndarray, np.ndarray]:
    """Greedy C1 chain of the longest segments verified for every drone: (samples (m,), control points (m, 6, k, 3))."""
    start = target.positions[0].astype(np.float32).astype(np.float64)
    if len(target.positions) == 1:
        return np.array([1]), np.repeat(start[None], DEGREE + 1, axis=0)[None]
    lengths, segments = [], []
    i, p0, previous = 0, start, None
    while i < len(target.positions) - 1:
        n, points = _longest_fit(target, i, p0, previous)
        lengths.append(n)
        segments.append(points)
        i += n
        p0, previous = points[-1], (points[-2], n)
    return np.array(lengths), np.array(segments)


def _fit_lights(colors: np.ndarray, max_color_error: int) -> tuple[np.ndarray, np.ndarray]:
    """Keyframes (sample indices (k,), colours (k, 3) uint8) whose linear fades stay within the error.

    The unrounded fade is held within ``max_color_error - 0.5`` of every sample, so whichever way
    the decoder's rounding goes at a tie (x.5) the colour is within ``max_color_error``.
    """
    values = colors.astype(np.float64)
    last = len(colors) - 1
    bound = max(max_color_error - 0.5, 0.0) + 1e-9

    def fits(i: int, j: int) -> bool:
        frac = (np.arange(i, j + 1) - i)[:, None] / max(j - i, 1)
        line = values[i] + (values[j] - values[i]) * frac
        return bool(np.abs(line - values[i : j + 1]).max() <= bound)

    keys = [0]
    i = 0
    while i < last:
        limit = min(last, i + MAX_SEGMENT_SAMPLES)
        good, step = i + 1, 1
        while good < limit and fits(i, min(good + step, limit)):
            good = min(good + step, limit)
            step *= 2
        hi = min(good + step, limit + 1)
        while hi - good > 1:
            mid = (good + hi) // 2
            if fits(i, mid):
                good = mid
            else:
                hi = mid
        keys.append(good)
        i = good
    keys_array = np.array(keys)
    return keys_array, colors[keys_array].astype(np.uint8)


def fit_show(
    positions,
    colors,
    dt: float,
    slot: int,
    show_id: int,
    origin: Sequence[float],
    heading_deg: float,
    max_error_m: float = 0.02,
    max_speed_error_mps: float = 0.1,
    max_color_error: int = 2,
) -> ShowTrajectory:
    """Fit one drone's planned samples into a :class:`ShowTrajectory`.

    positions: (steps, 3) float64 metres, show frame, sampled every ``dt`` seconds from the start.
    colors: (steps, 3) uint8 RGB. ``origin``: (lat_deg, lon_deg, alt_m). Every sample is within
    ``max_error_m`` (3D distance) of the fitted path, the fitted velocity is within
    ``max_speed_error_mps`` of the samples' central differences (so a drone's feed-forward is
    sound), and every colour is within ``max_color_error`` levels per channel of the fitted
    light program. ValueError on inconsistent input.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise ValueError(f"positions must be (steps, 3), got {positions.shape}")
    if np.shape(colors) != positions.shape:
        raise ValueError(f"colors must be {positions.shape}, got {np.shape(colors)}")
    return fit_shows(positions[:, None], np.asarray(colors)[:, None], dt, [slot], show_id, origin, heading_deg,
                     max_error_m, max_speed_error_mps, max_color_error)[0]


def fit_shows(
    positions,
    colors,
    dt: float,
    slots: Sequence[int],
    show_id: int,
    origin: Sequence[float],
    heading_deg: float,
    max_error_m: float = 0.02,
    max_speed_error_mps: float = 0.1,
    max_color_error: int = 2,
) -> list[ShowTrajectory]:
    """Fit k drones' samples (positions (steps, k, 3), colors (steps, k, 3)) on one shared chain of segments,
    one :class:`ShowTrajectory` per drone (slot ``slots[j]``), with :func:`fit_show`'s bounds.

    Each trial segment is one least-squares problem for all k drones, so k drones fit in about the
    time of one; a segment ends where the first of them needs it to, so the files are longer.
    """
    positions = np.asarray(positions, dtype=np.float64)
    colors = np.asarray(colors)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) == 0 or positions.shape[1] != len(slots):
        raise ValueError(f"positions must be (steps, {len(slots)}, 3), got {positions.shape}")
    if colors.shape != positions.shape:
        raise ValueError(f"colors must be {positions.shape}, got {colors.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions contain NaN or infinity")
    if colors.dtype != np.uint8 and (colors.min() < 0 or colors.max() > 255):
        raise ValueError("colors must be 0..255")
    if not 1e-6 <= dt <= 60.0:
        raise ValueError(f"dt {dt} s is outside 1 us .. 60 s")
    dt_us = round(dt * 1e6)
    if abs(dt_us / 1e6 - dt) > 1e-9:
        raise ValueError(f"dt {dt} s is not a whole number of microseconds")
    lat, lon, alt = (float(v) for v in origin)
    headers = [ShowHeader(int(slot), int(show_id), dt_us / 1e6, lat, lon, alt, float(heading_deg), float(max_error_m))
               for slot in slots]
    for header in headers:
        _check_header(header)
    lengths, points = _fit_trajectory(_Target.of(positions, dt_us / 1e6, max_error_m, max_speed_error_mps))
    trajectories = []
    for j, header in enumerate(headers):
        key_samples, key_colors = _fit_lights(colors[:, j].astype(np.uint8), max_color_error)
        trajectories.append(ShowTrajectory(header, lengths, points[:, :, j], key_samples, key_colors))
    return trajectories


def _check_header(header: ShowHeader) -> None:
    if not 0 <= header.slot <= 0xFFFF:
        raise ValueError(f"slot {header.slot} is outside 0..65535")
    if not 0 <= header.show_id <= 0xFFFFFFFF:
        raise ValueError(f"show_id {header.show_id} is outside uint32")
    if not (-90 <= header.origin_lat_deg <= 90 and -180 <= header.origin_lon_deg <= 180):
        raise ValueError(f"origin ({header.origin_lat_deg}, {header.origin_lon_deg}) is not a latitude/longitude")
    if not (math.isfinite(header.origin_alt_m) and math.isfinite(header.heading_deg)):
        raise ValueError("origin altitude and heading must be finite")
    if not 0 < header.max_error_m < 1:
        raise ValueError(f"max_error_m {header.max_error_m} is outside (0, 1) m")


# ---------------------------------------------------------------- encoding


def encode(trajectory: ShowTrajectory) -> bytes:
    """The show file bytes of ``trajectory`` (layout in docs/showfile.md)."""
    h = trajectory.header
    points = trajectory.control_points
    start = np.concatenate([points[0, 0], points[0, 1]])
    parts = [
        HEADER.pack(
            MAGIC, VERSION, HEADER.size, 0, h.slot, 0, h.show_id, round(h.dt_s * 1e6),
            round(h.origin_lat_deg * 1e7), round(h.origin_lon_deg * 1e7), h.origin_alt_m, h.heading_deg, h.max_error_m,
            len(trajectory.segment_samples), len(trajectory.keyframe_samples), *start,
        )
    ]  # fmt: skip
    for n, segment in zip(trajectory.segment_samples, points):
        parts.append(SEGMENT.pack(int(n), *segment[2:].ravel()))
    previous = 0
    for sample, color in zip(trajectory.keyframe_samples, trajectory.keyframe_colors):
        parts.append(KEYFRAME.pack(int(sample - previous), *(int(c) for c in color)))
        previous = int(sample)
    return with_integrity_crc(b"".join(parts))


def decode(data: bytes, source: str = "show file") -> ShowTrajectory:
    """The trajectory in ``data``; ShowFileError naming ``source`` and the fault if it is not flyable."""
    data = bytes(data)
    if len(data) < HEADER.size:
        raise ShowFileError(f"{source}: truncated: {len(data)} bytes, a header alone needs {HEADER.size}")
    (magic, version, header_size, stored_crc, slot, _flags, show_id, dt_us, lat_e7, lon_e7, alt_m, heading_deg, max_error_m,
     segment_count, keyframe_count, *start) = HEADER.unpack_from(data)  # fmt: skip
    if magic != MAGIC:
        raise ShowFileError(f"{source}: not a droneshow file (magic {magic!r}, expected {MAGIC!r})")
    if version != VERSION:
        raise ShowFileError(f"{source}: version {version} is not supported (this build reads version {VERSION})")
    if header_size != HEADER.size:
        raise ShowFileError(f"{source}: header_size {header_size} does not match version {VERSION} ({HEADER.size})")
    expected = HEADER.size + segment_count * SEGMENT.size + keyframe_count * KEYFRAME.size
    if len(data) != expected:
        what = "truncated" if len(data) < expected else "has trailing bytes"
        raise ShowFileError(
            f"{source}: {what}: {len(data)} bytes, but {segment_count} segments and {keyframe_count} keyframes need {expected}"
        )
    if integrity_crc(data) != stored_crc:
        raise ShowFileError(f"{source}: corrupt: CRC32 mismatch (stored 0x{stored_crc:08x})")
    if segment_count == 0 or keyframe_count == 0:
        raise ShowFileError(f"{source}: segment_count and keyframe_count must be at least 1")
    if dt_us == 0:
        raise ShowFileError(f"{source}: dt_us must be positive")
    header = ShowHeader(slot, show_id, dt_us / 1e6, lat_e7 / 1e7, lon_e7 / 1e7, alt_m, heading_deg, max_error_m, version)
    try:
        _check_header(header)
    except ValueError as exc:
        raise ShowFileError(f"{source}: header: {exc}") from None

    segments = np.frombuffer(data, dtype=np.dtype([("n", "<u2"), ("p", "<f4", (4, 3))]), count=segment_count, offset=HEADER.size)
    keys = np.frombuffer(
        data, dtype=np.dtype([("dn", "<u2"), ("rgb", "u1", (3,))]), count=keyframe_count, offset=HEADER.size + segment_count * SEGMENT.size
    )
    if np.any(segments["n"] == 0):
        raise ShowFileError(f"{source}: segment {int(np.argmax(segments['n'] == 0))} has zero duration")
    samples = segments["n"].astype(np.int64)
    points = np.empty((segment_count, DEGREE + 1, 3))
    points[:, 2:] = segments["p"]
    points[0, 0], points[0, 1] = start[:3], start[3:]
    points[1:, 0] = points[:-1, -1]
    points[1:, 1] = _continued_p1(points[:-1, -2], points[:-1, -1], samples[:-1], samples[1:])
    if not np.all(np.isfinite(points)):
        raise ShowFileError(f"{source}: control points contain NaN or infinity")
    key_samples = np.cumsum(keys["dn"].astype(np.int64))
    if keys["dn"][0] != 0 or np.any(keys["dn"][1:] == 0):
        raise ShowFileError(f"{source}: keyframes must start at sample 0 and strictly increase")
    total = int(segments["n"].astype(np.int64).sum())
    if key_samples[-1] > total:
        raise ShowFileError(f"{source}: last keyframe at sample {key_samples[-1]} is after the end ({total})")
    return ShowTrajectory(header, segments["n"], points, key_samples, keys["rgb"])


def read_show_file(path: str | Path) -> ShowTrajectory:
    """:func:`decode` the file at ``path``; errors name the path."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ShowFileError(f"{path}: cannot read: {exc.strerror}") from None
    return decode(data, source=str(path))
