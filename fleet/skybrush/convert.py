"""Between droneshow's planned samples and Skybrush's frame, units and segments.

droneshow's show frame has +y along the show heading, +x to its right and +z up; Skybrush's has
+X along its orientation (degrees clockwise from north), +Y to the left and +Z up. With the
orientation equal to the heading, X = y, Y = -x, Z = z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleet.skybrush import bezier, lights, skyb

TOLERANCE_M = 0.005
"""Largest distance between a planned 25 Hz sample and the stored path (the contract is 2 cm; half
of it leaves room for the firmware's single-precision arithmetic and keeps the sampled speed and
acceleration near the plan's)."""
OVERSHOOT_M = 1.0
"""Room for control points beyond the samples' extent when choosing a file's scale."""
SEGMENT_DEGREE = 3
"""Cubic segments: the plan is jerk-limited, so piecewise cubic, and .skyc carries cubic at most."""


def to_skybrush(points: np.ndarray) -> np.ndarray:
    """(..., 3) metres in droneshow's show frame -> Skybrush's."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([points[..., 1], -points[..., 0], points[..., 2]], axis=-1)


def from_skybrush(points: np.ndarray) -> np.ndarray:
    """(..., 3) metres in Skybrush's frame -> droneshow's show frame."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([-points[..., 1], points[..., 0], points[..., 2]], axis=-1)


def fit_path(positions_sb: np.ndarray, dt: float, quantum_m: float, limit_quanta: int = 2**62) -> list[bezier.FitSegment]:
    """Cubic segments of ``positions_sb`` (steps, 3), Skybrush frame, in quanta: within TOLERANCE_M of
    every sample, or within one quantum where that is coarser (a .skyb reaching beyond 131 m from its
    origin stores 5 mm units or coarser; rounding alone moves a point by up to 0.87 quantum)."""
    max_samples = int(skyb.MAX_SEGMENT_MS // round(dt * 1000))
    return bezier.fit(positions_sb, dt, SEGMENT_DEGREE, quantum_m, max(TOLERANCE_M, quantum_m), max_samples, limit_quanta)


def drone_skyb(positions: np.ndarray, colors: np.ndarray, dt: float) -> bytes:
    """One drone's ``.skyb`` from its planned ``positions`` (steps, 3) m, show frame, and ``colors`` (steps, 3)."""
    positions_sb = to_skybrush(positions)
    scale = skyb.scale_for(float(np.abs(positions_sb).max()) + OVERSHOOT_M)
    segments = fit_path(positions_sb, dt, scale / 1000.0, limit_quanta=32767)
    start = segments[0].points[0] if segments else np.rint(positions_sb[0] * 1000.0 / scale).astype(np.int64)
    return skyb.encode(skyb.encode_trajectory(start, segments, dt, scale), lights.encode(colors, dt))


@dataclass
class ForeignShow:
    """A show read from Skybrush's files. ``paths`` in Skybrush's frame, metres, on the show's clock;
    ``programs`` light bytecode (None: no light program); ``origin`` (lat_deg, lon_deg, alt_m) and
    ``heading_deg`` when the files carry them; ``notes``: what the reader had to interpret."""

    name: str
    paths: list[bezier.Path]
    programs: list[bytes | None]
    origin: tuple[float, float, float] | None = None
    heading_deg: float | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return max((p.total_s for p in self.paths), default=0.0)

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """positions (steps, n, 3) m in droneshow's show frame and colors (steps, n, 3) uint8 every
        ``dt`` s, from 0 to the longest path's end; a drone rests where its path ends, and a drone
        without a light program is dark."""
        steps = int(np.ceil(self.duration_s / dt - 1e-9)) + 1
        t = np.arange(steps) * dt
        horizon_ms = int(np.ceil(t[-1] * 1000)) + lights.UNIT_MS
        positions = np.stack([from_skybrush(path.position_at(t)) for path in self.paths], axis=1)
        colors = np.zeros((steps, len(self.paths), 3), dtype=np.uint8)
        for k, program in enumerate(self.programs):
            if program is None:
                continue
            played = lights.Program(program, horizon_ms)
            if played.stopped:
                self.notes.append(f"drone {k}: light program stops at {played.stopped} (the firmware stops there too)")
            colors[:, k] = played.color_at(t)
        return positions, colors


def from_skyb_files(files: list[tuple[str, bytes]], name: str) -> ForeignShow:
    """A show of one drone per ``.skyb`` file, given as (file name, contents), in that order."""
    decoded = [skyb.decode(data, file_name) for file_name, data in files]
    return ForeignShow(name=name, paths=[d.path for d in decoded], programs=[d.lights for d in decoded])
