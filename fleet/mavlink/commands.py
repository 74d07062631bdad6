"""COMMAND_LONG / COMMAND_INT requests, COMMAND_ACK answers, and the commands droneshow uses."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.stage import ShowStage

ARM_FORCE_MAGIC = 21196
"""``param2`` of COMPONENT_ARM_DISARM that forces arming/disarming past the checks."""


class MavCmd(IntEnum):
    """The MAV_CMD values droneshow sends or serves."""

    NAV_RETURN_TO_LAUNCH = mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
    NAV_LAND = mavlink2.MAV_CMD_NAV_LAND  # 21
    NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF  # 22
    DO_PAUSE_CONTINUE = mavlink2.MAV_CMD_DO_PAUSE_CONTINUE  # 193
    DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE  # 176
    COMPONENT_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM  # 400
    GET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL  # 510 (deprecated for REQUEST_MESSAGE(244, id))
    SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
    REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE  # 512
    REQUEST_AUTOPILOT_CAPABILITIES = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520
    ACTIVATE_LANDING = mavlink2.MAV_CMD_USER_1  # 31010, droneshow's (user range): fly the landing file


class MavResult(IntEnum):
    """MAV_RESULT of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8
    COMMAND_UNSUPPORTED_MAV_FRAME = 9


def command_name(command: int) -> str:
    """``COMPONENT_ARM_DISARM`` for 400, the dialect's name for others, else the number."""
    try:
        return MavCmd(command).name
    except ValueError:
        entry = mavlink2.enums["MAV_CMD"].get(command)
        return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def result_name(result: int) -> str:
    try:
        return MavResult(result).name
    except ValueError:
        return str(result)


class CommandRejected(Exception):
    """A command answered with anything but ACCEPTED, e.g. ``COMPONENT_ARM_DISARM rejected: DENIED``."""

    def __init__(self, command: int, result: int, detail: str = "") -> None:
        self.command = command
        self.result = result
        text = f"{command_name(command)} rejected: {result_name(result)}"
        super().__init__(f"{text} ({detail})" if detail else text)


@dataclass(frozen=True)
class CommandRequest:
    """A received COMMAND_LONG or COMMAND_INT, seen the same way: ``params`` are param1..param7.

    For COMMAND_INT, param5/param6 are the int32 ``x``/``y`` (degE7 for global frames) and
    param7 is ``z``; ``frame`` is its MAV_FRAME (None for COMMAND_LONG).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    target_system: int
    target_component: int
    confirmation: int = 0
    frame: int | None = None

    @classmethod
    def from_message(cls, msg: MAVLinkMessage) -> "CommandRequest":
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return cls(msg.command, params, msg.target_system, msg.target_component, 0, msg.frame)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(msg.command, params, msg.target_system, msg.target_component, msg.confirmation)


def command_long(target_system: int, target_component: int, command: int, *params: float, confirmation: int = 0) -> MAVLinkMessage:
    """A COMMAND_LONG with up to seven params (missing ones are 0)."""
    if len(params) > 7:
        raise ValueError(f"{command_name(command)}: at most 7 params, got {len(params)}")
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(target_system, target_component, command, confirmation, *p)


def command_int(
    target_system: int,
    target_component: int,
    command: int,
    frame: int,
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    x: int = 0,
    y: int = 0,
    z: float = 0.0,
) -> MAVLinkMessage:
    """A COMMAND_INT: ``x``/``y`` are int32 (degE7 for global frames), ``z`` float (m)."""
    return mavlink2.MAVLink_command_int_message(target_system, target_component, frame, command, 0, 0, *params, x, y, z)


def command_ack(
    request: CommandRequest, result: int, *, requester_system: int, requester_component: int, progress: int = 0, result_param2: int = 0
) -> MAVLinkMessage:
    """The COMMAND_ACK that answers ``request`` with ``result``, addressed to the requester.

    ``result_param2`` is command-specific (DO_PAUSE_CONTINUE: how late the drone applied it, ms)."""
    return mavlink2.MAVLink_command_ack_message(
        request.command, int(result), progress, int(result_param2), requester_system, requester_component
    )


def raise_for_ack(ack: MAVLinkMessage) -> None:
    """Raise CommandRejected unless the COMMAND_ACK says ACCEPTED."""
    if ack.result != MavResult.ACCEPTED:
        raise CommandRejected(ack.command, ack.result)


def arm_disarm(target_system: int, target_component: int, arm: bool, *, force: bool = False) -> MAVLinkMessage:
    """COMPONENT_ARM_DISARM (400): param1 1 arms, 0 disarms; ``force`` adds the 21196 magic."""
    return command_long(target_system, target_component, MavCmd.COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0)


def set_stage(target_system: int, target_component: int, stage: ShowStage) -> MAVLinkMessage:
    """DO_SET_MODE (176) with the custom-mode flag and ``param2 = stage`` (HOLD holds this one drone in place, at once)."""
    return command_long(target_system, target_component, MavCmd.DO_SET_MODE, float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(stage))


def pause_continue(target_system: int, target_component: int, resume: bool, at_s: float) -> MAVLinkMessage:
    """DO_PAUSE_CONTINUE (193): param1 0 pauses the show's time, 1 continues it (``fleet.show_clock``).

    param2, reserved in common.xml, is droneshow's: the elapsed time since the GPS start time (s,
    float32: under 0.25 ms steps for shows under an hour) at which the ramp begins on every drone.
    0 or NaN, as a standard peer sends it, means at once."""
    return command_long(target_system, target_component, MavCmd.DO_PAUSE_CONTINUE, 1.0 if resume else 0.0, at_s)


LANDING_FILE_PATH = "/show/landing.bin"
"""Where the station writes a drone's landing trajectory (a show file) while it flies; ACTIVATE_LANDING flies it."""
LANDING_BUNDLE_PATH = "/show/landings.bin"
"""Where the station writes, with the show, every stored landing of the drone's slot (``fleet.landing_bundle``):
ACTIVATE_LANDING naming one of them flies it without a landing file."""


def activate_landing_params(show_id: int, at_s: float) -> tuple[float, float, float]:
    """ACTIVATE_LANDING's params: the landing files' show id (their header's, the same on every drone) as
    two 16-bit halves (low, high: float32 holds each exactly), and the elapsed time since the GPS start
    time (s, float32) from which the drones fly it."""
    return float(show_id & 0xFFFF), float(show_id >> 16), float(at_s)


def activation_of(params: Sequence[float]) -> tuple[int, float] | None:
    """(show id, instant s) of ACTIVATE_LANDING's params, or None when they are not two 16-bit halves."""
    low, high = params[0], params[1]
    if not all(math.isfinite(v) and v == int(v) and 0 <= v <= 0xFFFF for v in (low, high)):
        return None
    return int(low) | int(high) << 16, float(params[2])


def request_message(target_system: int, target_component: int, message_id: int, *params: float) -> MAVLinkMessage:
    """REQUEST_MESSAGE (512): send ``message_id`` once; ``params`` are param2.. (e.g. the stream id for MESSAGE_INTERVAL)."""
    return command_long(target_system, target_component, MavCmd.REQUEST_MESSAGE, message_id, *params)


def set_message_interval(target_system: int, target_component: int, message_id: int, interval_us: int) -> MAVLinkMessage:
    """SET_MESSAGE_INTERVAL (511): ``interval_us`` > 0 sets the period, -1 stops it, 0 restores the default."""
    return command_long(target_system, target_component, MavCmd.SET_MESSAGE_INTERVAL, float(message_id), float(interval_us))
