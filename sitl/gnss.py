"""A simulated GNSS receiver: fix state driven by RTCM corrections, position noise, clock offset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet.drone.autopilot import FixType


@dataclass(frozen=True)
class GnssConfig:
    """Timing (s) of the RTK state machine and noise (1-sigma, m) per fix type."""

    float_after_s: float = 0.5  # of continuous corrections before RTK float
    fixed_after_s: float = 2.0  # of continuous corrections before RTK fixed
    silence_s: float = 5.0
    """Correction age (s) at which the fix falls back to 3D: the receiver's DGNSS timeout.

    A u-blox F9P keeps its RTK solution until CFG-NAVSPG-CONSTR_DGNSSTO (1-255 s, default 60 s)
    with slowly degrading accuracy (a few cm per minute). 5 s models a show drone configured to
    give up early, and still rides out the loss of a replay period or two on a lossy link: 3 s
    with a 2.5 s replay lost RTK fixed on ~2 of 100 drones per minute at 20 % loss, 5 s on none."""
    noise_h_m: tuple[float, float, float] = (1.5, 0.3, 0.01)  # 3D, float, fixed
    noise_v_m: tuple[float, float, float] = (2.5, 0.5, 0.02)
    satellites: tuple[int, int, int] = (12, 16, 18)


_LEVEL = {FixType.FIX_3D: 0, FixType.RTK_FLOAT: 1, FixType.RTK_FIXED: 2}


class GnssReceiver:
    """One drone's receiver. Times are the simulation's true GPS seconds."""

    def __init__(self, config: GnssConfig = GnssConfig(), clock_offset_s: float = 0.0) -> None:
        self.config = config
        self.clock_offset_s = clock_offset_s
        self._streak_start_s: float | None = None
        self._last_rtcm_s: float | None = None
        self.longest_gap_s = 0.0
        """The longest time (s) between two valid RTCM frames so far."""
        self.outages = 0
        """Gaps between valid frames longer than ``config.silence_s`` (each one lost the RTK fix)."""

    def gps_time(self, true_gps_s: float) -> float:
        """The receiver's GPS time (s), including its clock offset."""
        return true_gps_s + self.clock_offset_s

    def feed_rtcm(self, true_gps_s: float) -> None:
        """Note one valid (CRC-checked) RTCM3 frame arriving at ``true_gps_s``."""
        gap_s = true_gps_s - self._last_rtcm_s if self._last_rtcm_s is not None else None
        if gap_s is None or gap_s > self.config.silence_s:
            self._streak_start_s = true_gps_s
        if gap_s is not None:
            self.longest_gap_s = max(self.longest_gap_s, gap_s)
            self.outages += gap_s > self.config.silence_s
        self._last_rtcm_s = true_gps_s

    def fix_type(self, true_gps_s: float) -> FixType:
        """The fix at ``true_gps_s``: RTK while corrections keep arriving, else 3D."""
        cfg = self.config
        if self._last_rtcm_s is None or true_gps_s - self._last_rtcm_s > cfg.silence_s:
            return FixType.FIX_3D
        streak_s = true_gps_s - self._streak_start_s
        if streak_s >= cfg.fixed_after_s:
            return FixType.RTK_FIXED
        if streak_s >= cfg.float_after_s:
            return FixType.RTK_FLOAT
        return FixType.FIX_3D

    def accuracy_m(self, fix: FixType) -> tuple[float, float]:
        """(horizontal, vertical) 1-sigma accuracy in metres for ``fix``."""
        level = _LEVEL[fix]
        return self.config.noise_h_m[level], self.config.noise_v_m[level]

    def satellites(self, fix: FixType) -> int:
        return self.config.satellites[_LEVEL[fix]]



class PositionNoise:
    """Correlated GNSS position errors of n receivers: first-order Gauss-Markov, metres, world ENU."""

    def __init__(self, n: int, time_constant_s: float = 10.0, seed: int = 0) -> None:
        self.time_constant_s = time_constant_s
        self.error = np.zeros((n, 3))
        self._rng = np.random.default_rng(seed)
        self._unit = self._rng.standard_normal((n, 3))  # unit-variance state, scaled by sigma on output

    def step(self, sigma_m: np.ndarray, dt_s: float) -> np.ndarray:
        """Advance by ``dt_s``; ``sigma_m`` (n, 3) is each receiver's 1-sigma now. Returns ``error``."""
        decay = np.exp(-dt_s / self.time_constant_s)
        kick = self._rng.standard_normal(self._unit.shape)
        self._unit = decay * self._unit + np.sqrt(1.0 - decay**2) * kick
        self.error = self._unit * sigma_m
        return self.error
