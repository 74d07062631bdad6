"""Ground truth of a simulated fleet: true positions, GPS times and stages at every physics step."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class TruthRecorder:
    """Collects samples; ``save`` writes an npz with

    positions (k, n, 3) float32, metres, world ENU around ``origin`` (no rotation);
    gps_time_s (k,) float64, the true GPS second each state belongs to (samples are as far apart
    as the steps really were: ``dt_s`` when the simulator keeps its rate, more when it is starved);
    stages (k, n) uint8 (``fleet.stage.ShowStage``); origin (3,) lat deg, lon deg, alt m;
    dt_s, the nominal step (s).
    """

    def __init__(self, origin: tuple[float, float, float], dt_s: float) -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.dt_s = dt_s
        self._positions: list[np.ndarray] = []
        self._times: list[float] = []
        self._stages: list[np.ndarray] = []
        self.extra: dict[str, np.ndarray] = {}
        """More arrays for the record, by name (e.g. ``sitl.stock.setpoint_arrivals``)."""

    def __len__(self) -> int:
        return len(self._times)

    def sample(self, gps_time_s: float, positions: np.ndarray, stages: np.ndarray) -> None:
        self._times.append(gps_time_s)
        self._positions.append(positions.astype(np.float32))
        self._stages.append(np.asarray(stages, dtype=np.uint8))

    def arrays(self) -> dict[str, np.ndarray]:
        if not self._times:
            raise ValueError("no samples recorded")
        return {
            "positions": np.stack(self._positions),
            "gps_time_s": np.asarray(self._times),
            "stages": np.stack(self._stages),
            "origin": self.origin,
            "dt_s": np.float64(self.dt_s),
        } | self.extra

    def save(self, path: str | Path) -> None:
        np.savez(path, **self.arrays())


def merge_records(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One record of the drones of every part (shards sampled at their own instants).

    The merged times are the first part's samples inside the span every part covers; other
    parts' positions are interpolated linearly onto them and their stages taken from the latest
    sample at or before each time.
    """
    start = max(float(p["gps_time_s"][0]) for p in parts)
    end = min(float(p["gps_time_s"][-1]) for p in parts)
    times = parts[0]["gps_time_s"]
    times = times[(times >= start) & (times <= end)]
    positions, stages = [], []
    for part in parts:
        t = part["gps_time_s"]
        right = np.clip(np.searchsorted(t, times, side="right"), 1, len(t) - 1)
        left = right - 1
        weight = ((times - t[left]) / np.maximum(t[right] - t[left], 1e-9)).clip(0.0, 1.0)[:, None, None]
        p = part["positions"].astype(np.float64)
        positions.append((1.0 - weight) * p[left] + weight * p[right])
        latest = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
        stages.append(part["stages"][latest])
    return {
        "positions": np.concatenate(positions, axis=1).astype(np.float32),
        "gps_time_s": times,
        "stages": np.concatenate(stages, axis=1),
        "origin": parts[0]["origin"],
        "dt_s": parts[0]["dt_s"],
    }
