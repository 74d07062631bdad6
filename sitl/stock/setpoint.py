"""SET_POSITION_TARGET_LOCAL_NED read the way PX4 and ArduPilot read it.

``type_mask`` (POSITION_TARGET_TYPEMASK) has one "ignore" bit per field: bits 0-2 position x/y/z,
3-5 velocity, 6-8 acceleration, 10 yaw, 11 yaw rate. A setpoint keeps, per axis, the fields not
ignored; NaN marks an ignored (or NaN-valued) field. Vectors are turned from the message's NED
into the world frame's ENU here, so that nothing downstream handles NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.mavlink.codec import MAVLinkMessage, mavlink2

POSITION_IGNORE = 0b000_000_111
VELOCITY_IGNORE = 0b000_111_000
ACCELERATION_IGNORE = 0b111_000_000
YAW_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
FORCE_SET = mavlink2.POSITION_TARGET_TYPEMASK_FORCE_SET
LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED


def ned_to_enu(ned: np.ndarray) -> np.ndarray:
    """(3,) north-east-down into east-north-up."""
    return np.array([ned[1], ned[0], -ned[2]])


def enu_to_ned(enu: np.ndarray) -> np.ndarray:
    """(3,) east-north-up into north-east-down."""
    return np.array([enu[1], enu[0], -enu[2]])


@dataclass(frozen=True)
class Setpoint:
    """Position (m), velocity (m/s) and acceleration (m/s^2), each (3,) world ENU with NaN for an
    ignored axis; ``yaw_rad`` NaN when ignored; ``received_s`` the loop time it arrived."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw_rad: float
    received_s: float

    @property
    def has_position(self) -> bool:
        return bool(np.isfinite(self.position).any())

    @property
    def has_velocity_or_acceleration(self) -> bool:
        return bool(np.isfinite(self.velocity).any() or np.isfinite(self.acceleration).any())

    @property
    def is_empty(self) -> bool:
        """Every field ignored."""
        return not (self.has_position or self.has_velocity_or_acceleration)

    def whole_groups(self) -> "Setpoint":
        """Position, velocity and acceleration each kept only when given on all three axes
        (ArduPilot ignores a group with any of its axes ignored; PX4 takes single axes)."""

        def whole(vector: np.ndarray) -> np.ndarray:
            return vector if np.isfinite(vector).all() else np.full(3, np.nan)

        return Setpoint(whole(self.position), whole(self.velocity), whole(self.acceleration), self.yaw_rad, self.received_s)

    def without_feedforward(self) -> "Setpoint":
        """The position alone (what ArduPilot keeps once GUID_TIMEOUT passes without an update)."""
        nan = np.full(3, np.nan)
        return Setpoint(self.position, nan, nan, self.yaw_rad, self.received_s)


def read_setpoint(message: MAVLinkMessage, received_s: float) -> Setpoint | None:
    """The setpoint in a SET_POSITION_TARGET_LOCAL_NED (perhaps with every field ignored), or None
    for what this model does not fly: another frame than MAV_FRAME_LOCAL_NED, or the FORCE_SET bit."""
    mask = message.type_mask
    if message.coordinate_frame != LOCAL_NED or mask & FORCE_SET:
        return None

    m = message  # plain floats: this runs for every setpoint of every drone
    fields = (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz)  # one ignore bit each, in this order
    ned = [math.nan if mask >> bit & 1 or not math.isfinite(value) else value for bit, value in enumerate(fields)]
    position, velocity, acceleration = (np.array((ned[i + 1], ned[i], -ned[i + 2])) for i in (0, 3, 6))
    yaw = float(message.yaw) if not mask & YAW_IGNORE else float("nan")
    return Setpoint(position, velocity, acceleration, yaw, received_s)
