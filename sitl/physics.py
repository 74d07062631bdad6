"""Point-mass dynamics of a whole simulated fleet, stepped at once with numpy.

Every array is (n, 3) float64 in the fleet's world frame (ENU metres around the fleet
origin). Each drone is in one ``FlightMode``; airborne drones follow a setpoint
(position, velocity and acceleration feed-forward) with a PD tracking controller under
the airframe's speed and acceleration limits, plus optional wind gusts. ``advance`` moves the
fleet through any stretch of real time, so a simulator that falls behind its step rate still
flies in real time (a late step covers the time it missed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

GRAVITY_MPS2 = 9.81
SETPOINT_JERK_LIMIT_MPS3 = 10.0
"""Bound of the jerk estimated between setpoints (twice the planner's 5 m/s^3), so that a jump (a hold) stays a jump."""


class FlightMode(IntEnum):
    """What the physics does with a drone."""

    GROUND = 0  # resting on the ground, motors idle
    TRACK = 1  # following the setpoint arrays
    LAND = 2  # descending vertically at the landing speed
    FALL = 3  # no thrust: free fall until it hits the ground


@dataclass(frozen=True)
class Airframe:
    """Limits and controller gains of the simulated airframe (SI units)."""

    max_speed_mps: float = 6.0
    max_accel_mps2: float = 6.0
    land_speed_mps: float = 1.0
    natural_freq_radps: float = 3.0  # of the critically damped position loop
    gust_std_mps2: float = 0.0  # wind gust disturbance; 0 = calm air
    gust_time_constant_s: float = 2.0


class FleetPhysics:
    """True state of n drones: ``position``, ``velocity`` (n, 3), ``mode`` (n,).

    Before each ``step`` (or ``advance``) the owner writes the setpoints of TRACK drones into
    ``setpoint_pos`` / ``setpoint_vel`` / ``setpoint_acc`` (n, 3); ``advance`` estimates
    ``setpoint_jerk`` from the change of ``setpoint_acc`` since the previous advance.
    """

    def __init__(self, ground: np.ndarray, airframe: Airframe = Airframe(), seed: int = 0) -> None:
        ground = np.asarray(ground, dtype=np.float64)
        if ground.ndim != 2 or ground.shape[1] != 3:
            raise ValueError(f"ground spots must be (n, 3), got {ground.shape}")
        n = ground.shape[0]
        self.airframe = airframe
        self.home = ground.copy()  # takeoff spots, where RTL returns
        self.ground_z = ground[:, 2].copy()
        self.position = ground.copy()
        self.velocity = np.zeros((n, 3))
        self.mode = np.full(n, FlightMode.GROUND, dtype=np.int8)
        self.setpoint_pos = ground.copy()
        self.setpoint_vel = np.zeros((n, 3))
        self.setpoint_acc = np.zeros((n, 3))
        self.setpoint_jerk = np.zeros((n, 3))
        self._previous_setpoint_acc = self.setpoint_acc.copy()
        self._previous_duration_s = 0.0
        self._gust = np.zeros((n, 3))
        self._rng = np.random.default_rng(seed)

    @property
    def n(self) -> int:
        return self.position.shape[0]

    def on_ground(self) -> np.ndarray:
        """(n,) bool: resting on the ground."""
        return self.mode == FlightMode.GROUND

    def advance(self, duration_s: float, max_step_s: float) -> np.ndarray:
        """Advance every drone by ``duration_s`` seconds in equal steps of at most ``max_step_s``,
        each following the setpoints (given at the start of ``duration_s``, as often as the owner
        manages) carried forward along their velocity, acceleration and estimated jerk;
        returns (n,) bool of drones that touched down.

        The jerk is what keeps a late step on time: with the acceleration held over a 110 ms
        step a drone leads its path by about 3 ms, with the jerk by about 1 ms, as at 40 ms."""
        if self._previous_duration_s > 0.0:
            jerk = (self.setpoint_acc - self._previous_setpoint_acc) / self._previous_duration_s
            self.setpoint_jerk = _clip_norm(jerk, SETPOINT_JERK_LIMIT_MPS3)
        self._previous_setpoint_acc = self.setpoint_acc.copy()
        self._previous_duration_s = duration_s
        steps = max(1, math.ceil(duration_s / max_step_s - 1e-9))
        step_s = duration_s / steps
        touched = np.zeros(self.n, dtype=bool)
        for k in range(steps):
            touched |= self.step(step_s, setpoint_age_s=k * step_s)
        return touched

    def step(self, dt_s: float, setpoint_age_s: float = 0.0) -> np.ndarray:
        """Advance every drone by ``dt_s`` seconds, ``setpoint_age_s`` after the setpoints were given;
        returns (n,) bool of drones that touched down now."""
        af = self.airframe
        mode = self.mode
        track = mode == FlightMode.TRACK
        land = mode == FlightMode.LAND
        fall = mode == FlightMode.FALL
        powered = track | land

        kp = af.natural_freq_radps**2
        kd = 2.0 * af.natural_freq_radps
        age = setpoint_age_s
        sp_pos = self.setpoint_pos + age * self.setpoint_vel + age**2 / 2 * self.setpoint_acc + age**3 / 6 * self.setpoint_jerk
        sp_vel = self.setpoint_vel + age * self.setpoint_acc + age**2 / 2 * self.setpoint_jerk
        sp_acc = self.setpoint_acc + age * self.setpoint_jerk
        ref_pos = np.where(land[:, None], self.position, sp_pos)
        ref_vel = np.where(land[:, None], 0.0, sp_vel)
        ref_vel[land, 2] = -af.land_speed_mps
        ref_acc = np.where(land[:, None], 0.0, sp_acc)
        accel = ref_acc + kp * (ref_pos - self.position) + kd * (ref_vel - self.velocity)
        accel = _clip_norm(accel, af.max_accel_mps2)
        accel[~powered] = 0.0
        accel[fall, 2] = -GRAVITY_MPS2
        if af.gust_std_mps2 > 0.0:
            accel[powered] += self._step_gusts(dt_s)[powered]

        moving = powered | fall
        velocity = self.velocity + accel * dt_s
        velocity[powered] = _clip_norm(velocity[powered], af.max_speed_mps)
        velocity[~moving] = 0.0
        self.position += 0.5 * (self.velocity + velocity) * dt_s
        self.velocity = velocity

        below = self.position[:, 2] <= self.ground_z
        self.position[:, 2] = np.maximum(self.position[:, 2], self.ground_z)
        self.velocity[below & (self.velocity[:, 2] < 0.0), 2] = 0.0
        touched = below & (land | fall)
        self.velocity[touched] = 0.0
        self.mode[touched] = FlightMode.GROUND
        return touched

    def _step_gusts(self, dt_s: float) -> np.ndarray:
        """Ornstein-Uhlenbeck gust acceleration (n, 3), stationary std ``gust_std_mps2``."""
        af = self.airframe
        decay = np.exp(-dt_s / af.gust_time_constant_s)
        kick = af.gust_std_mps2 * np.sqrt(1.0 - decay**2)
        self._gust = decay * self._gust + kick * self._rng.standard_normal(self._gust.shape)
        return self._gust


def _clip_norm(vectors: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of ``vectors`` (m, 3) down to at most ``limit`` in Euclidean norm."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    scale = np.minimum(1.0, limit / np.maximum(norm, 1e-12))
    return vectors * scale
