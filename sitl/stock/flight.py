"""The position controller a stock autopilot runs on the simulated autopilot (``sitl.autopilot.SimAutopilot``).

Holding, flying to a point at a speed, following an external setpoint, landing and cutting the
motors: the primitives that PX4's and ArduPilot's modes are built from here. Setpoints go into
the fleet physics through ``SimAutopilot.track``.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.drone.autopilot import Activity
from sitl.autopilot import SimAutopilot
from sitl.stock.setpoint import Setpoint

GOTO_ACCEL_MPS2 = 2.0
"""How fast a ``goto`` speeds up and slows down (both autopilots' default horizontal and vertical
acceleration limits for auto modes are 2-3 m/s^2)."""
ON_GROUND_M = 0.05
"""Height below which a slow drone whose setpoint does not climb counts as landed (a land detector)."""
ARRIVED_M = 0.3
"""Distance from a ``goto`` target at which it counts as reached (the autopilots' acceptance radii are larger)."""
MAX_SETPOINT_AGE_S = 0.5
"""A setpoint is carried forward along its velocity and acceleration for at most this long."""
_STILL = (0.0, 0.0, 0.0)


class Flight:
    """The controller of one drone on ``autopilot``; ``position`` / ``velocity`` are the true state (3,), ENU."""

    def __init__(self, autopilot: SimAutopilot) -> None:
        self.autopilot = autopilot
        self._carrot: np.ndarray | None = None  # where a goto's moving setpoint is now
        self._carrot_speed = 0.0
        self._goto_target: np.ndarray | None = None

    @property
    def position(self) -> np.ndarray:
        return self.autopilot.position

    @property
    def velocity(self) -> np.ndarray:
        return self.autopilot.velocity

    @property
    def activity(self) -> Activity:
        return self.autopilot.activity

    @property
    def airborne(self) -> bool:
        return self.autopilot.activity != Activity.GROUND

    @property
    def height_m(self) -> float:
        """Height above the ground under the drone."""
        return float(self.position[2]) - self.autopilot.ground_z

    def hold(self, point: np.ndarray) -> None:
        """Hold still at ``point`` (3,)."""
        self._goto_target = None
        self.autopilot.track(point, _STILL, _STILL)

    def goto(self, target: np.ndarray, speed_mps: float, dt_s: float) -> bool:
        """Fly a straight line to ``target`` (3,) at up to ``speed_mps``, speeding up and slowing down at
        GOTO_ACCEL_MPS2 (call every step); True once there."""
        target = np.asarray(target, dtype=np.float64)
        if self._goto_target is None or not np.array_equal(target, self._goto_target):
            self._goto_target = target.copy()
            self._carrot = self.position.copy()
            self._carrot_speed = 0.0
        offset = target - self._carrot
        distance = float(np.linalg.norm(offset))
        braking_mps = (2.0 * GOTO_ACCEL_MPS2 * distance) ** 0.5
        self._carrot_speed = min(speed_mps, self._carrot_speed + GOTO_ACCEL_MPS2 * dt_s, braking_mps)
        step = self._carrot_speed * dt_s
        if distance <= max(step, 1e-3):
            self._carrot = target.copy()
            velocity = np.zeros(3)
        else:
            direction = offset / distance
            self._carrot = self._carrot + direction * step
            velocity = direction * self._carrot_speed
        self.autopilot.track(self._carrot, velocity, _STILL)
        return distance <= step and float(np.linalg.norm(self.position - target)) < ARRIVED_M

    def follow(self, setpoint: Setpoint, now_s: float) -> bool:
        """Track ``setpoint`` axis by axis: a position with its velocity and acceleration as feed-forward,
        a velocity alone (no position error), or an acceleration alone.

        The setpoint is carried from its arrival to ``now_s`` along its velocity and acceleration:
        the physics steps at 25 Hz, where an autopilot's controller runs at 100 Hz or more on the
        latest setpoint, so without this the simulated drone would trail by up to one step.

        A drone on the ground stays there until the setpoint climbs; one that comes down onto the
        ground under a setpoint that does not climb is set down (True: it landed now)."""
        self._goto_target = None
        age = min(max(0.0, now_s - setpoint.received_s), MAX_SETPOINT_AGE_S)
        here, moving = self.position.tolist(), self.velocity.tolist()
        position, velocity, acceleration = [0.0] * 3, [0.0] * 3, [0.0] * 3
        # per axis, in plain floats: this runs for every drone at every physics step
        for axis, (p, v, a) in enumerate(zip(setpoint.position.tolist(), setpoint.velocity.tolist(), setpoint.acceleration.tolist())):
            has_a = not math.isnan(a)
            acc = a if has_a else 0.0
            vel_ff = (v if not math.isnan(v) else 0.0) + acc * age
            acceleration[axis] = acc
            velocity[axis] = vel_ff if not math.isnan(v) else (moving[axis] if has_a else 0.0)
            position[axis] = p + vel_ff * age - acc * age * age / 2 if not math.isnan(p) else here[axis]
        climbs = position[2] > self.autopilot.ground_z + ON_GROUND_M or velocity[2] > 0.0 or acceleration[2] > 0.0
        if not self.airborne and not climbs:
            return False
        if self.airborne and not climbs and self.height_m < ON_GROUND_M and math.hypot(*moving) < 0.1:
            self.autopilot.stop_motors()  # that close to the ground it stays where it is
            return True
        self.autopilot.track(position, velocity, acceleration)
        return False

    def land(self) -> None:
        """Descend vertically at the airframe's landing speed until touchdown."""
        self._goto_target = None
        self.autopilot.land()

    def cut_motors(self) -> None:
        """No thrust: a drone in the air falls."""
        self._goto_target = None
        self.autopilot.stop_motors()
