"""Stock ArduPilot Copter (4.5 behaviour) on one simulated drone.

Modelled from ArduCopter's GCS_Mavlink and modes: DO_SET_MODE / SET_MODE with the Copter mode
number (ACCEPTED, or FAILED when the mode cannot be entered), arming refused with FAILED and a
"PreArm:"/"Arm:" STATUSTEXT, NAV_TAKEOFF only in GUIDED, armed and landed (climb at
WPNAV_SPEED_UP to param7 m above home), SET_POSITION_TARGET_LOCAL_NED taken in GUIDED only and
flown once airborne (velocity and acceleration zeroed after GUID_TIMEOUT without an update, the
position kept), LOITER/BRAKE hold, LAND, RTL (up to RTL_ALT, over home at WPNAV_SPEED, loiter
RTL_LOIT_TIME, land), auto-disarm (DISARM_DELAY), the circular/altitude fence (FENCE_*), the GCS
failsafe (FS_GCS_ENABLE: no HEARTBEAT from SYSID_MYGCS for FS_GCS_TIMEOUT, which is how a companion
computer's death is caught: a GUIDED position target is otherwise held for ever) and SYSID_ENFORCE
(nothing heard from systems other than its own and SYSID_MYGCS).
See docs/autopilots.md for what is and is not modelled.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.mavlink.commands import MavResult
from fleet.stage import ShowStage
from sitl.stock.endpoint import COMMON_CAPABILITIES, StockVehicle
from sitl.stock.params import StockParam
from sitl.stock.setpoint import Setpoint

FAILED = MavResult.FAILED


class CopterMode(IntEnum):
    """ArduCopter's mode numbers (HEARTBEAT.custom_mode)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21


FLOWN_MODES = (CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE)
"""The modes this model flies (STABILIZE on the ground only: flying it needs an RC)."""
POSITION_MODES = (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE)
"""Modes that need a position estimate."""
TAKEOFF_MODES = (CopterMode.GUIDED, CopterMode.LOITER)
"""Modes with a user takeoff that navigates (ALT_HOLD, POSHOLD and others have one too, flown with an RC)."""
NOT_ARMABLE = (CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE)
FENCE_MODES = {1: CopterMode.RTL, 2: CopterMode.LAND, 3: CopterMode.RTL, 4: CopterMode.BRAKE, 5: CopterMode.RTL}
"""FENCE_ACTION: 0 report only, 1 RTL or Land, 2 Land, 3 SmartRTL or RTL, 4 Brake or Land, 5 SmartRTL or Land."""
FENCE_ALT_MAX_BIT, FENCE_CIRCLE_BIT = 1, 2
FS_GCS_MODES = {1: CopterMode.RTL, 2: CopterMode.RTL, 3: CopterMode.RTL, 4: CopterMode.LAND, 5: CopterMode.LAND,
                6: CopterMode.RTL, 7: CopterMode.LAND}  # fmt: skip
"""FS_GCS_ENABLE: 1 RTL, 2 RTL (the old "continue mission in AUTO"), 3 SmartRTL or RTL, 4 SmartRTL or Land,
5 Land, 6 AUTO's DO_LAND_START or RTL, 7 Brake or Land (no SmartRTL, missions or Brake-then-Land modelled)."""
FS_OPTION_CONTINUE_IF_LANDING = 8
"""FS_OPTIONS bit 3: a landing goes on whatever the failsafe's action (the only bit that applies to GUIDED's GCS failsafe)."""

PARAMS = (
    StockParam("GUID_TIMEOUT", P.REAL32, 3.0, 0.1, 5.0),
    StockParam("DISARM_DELAY", P.INT8, 10, 0, 127),
    StockParam("WPNAV_SPEED", P.REAL32, 500.0, 20.0, 2000.0),
    StockParam("WPNAV_SPEED_UP", P.REAL32, 250.0, 10.0, 1000.0),
    StockParam("WPNAV_SPEED_DN", P.REAL32, 150.0, 10.0, 500.0),
    StockParam("RTL_ALT", P.INT32, 1500, 200, 300000),
    StockParam("RTL_LOIT_TIME", P.INT32, 5000, 0, 60000),
    StockParam("FENCE_ENABLE", P.INT8, 0, 0, 1),
    StockParam("FENCE_TYPE", P.INT8, 7, 0, 15),
    StockParam("FENCE_ACTION", P.INT8, 1, 0, 5),
    StockParam("FENCE_ALT_MAX", P.REAL32, 100.0, 10.0, 1000.0),
    StockParam("FENCE_RADIUS", P.REAL32, 300.0, 30.0, 10000.0),
    StockParam("FS_GCS_ENABLE", P.INT8, 0, 0, 7),
    StockParam("FS_GCS_TIMEOUT", P.REAL32, 5.0, 2.0, 120.0),
    StockParam("FS_OPTIONS", P.INT32, 0, 0, 63),
    StockParam("SYSID_MYGCS", P.INT16, 255, 1, 255),
    StockParam("SYSID_ENFORCE", P.INT8, 0, 0, 1),
)


class ArduCopterVehicle(StockVehicle):
    """An ArduPilot Copter; boots in STABILIZE on the ground."""

    AUTOPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    CAPABILITIES = (
        COMMON_CAPABILITIES | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    )  # fmt: skip
    FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official
    PARAMS = PARAMS
    PARAM_BYTEWISE = False
    SET_MODE_ACK_COMMAND = mavlink2.MAVLINK_MSG_ID_SET_MODE  # ArduPilot acks SET_MODE with the message id
    PREFLIGHT_DISARM_PARAM = "DISARM_DELAY"
    DISARM_IN_AIR_RESULT = FAILED

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.mode = CopterMode.STABILIZE
        self.guided_target: Setpoint | None = None
        """The GUIDED target being flown (None: hold where GUIDED began)."""
        self._target: np.ndarray | None = None
        """Where the current mode holds or flies to (3,), world ENU."""
        self._takeoff_z: float | None = None
        self._rtl_phase = "climb"
        self._loiter_since_s: float | None = None
        self.gcs_seen_s: float | None = None
        """Loop time of the last HEARTBEAT from SYSID_MYGCS (None: never, and then no GCS failsafe)."""
        self.gcs_failsafe = False
        self._handlers["HEARTBEAT"] = self._on_heartbeat

    def _on_heartbeat(self, m: MAVLinkMessage, addr) -> None:
        """GCS_MAVLINK::handle_heartbeat: a HEARTBEAT from system SYSID_MYGCS, any component, feeds the GCS failsafe."""
        if m.get_srcSystem() == self.params["SYSID_MYGCS"]:
            self.gcs_seen_s = self.world.loop_time()

    def accepts(self, message: MAVLinkMessage) -> bool:
        """GCS_MAVLINK::accept_packet: with SYSID_ENFORCE 1 only its own system (its components, e.g. a companion
        computer with its system id), SYSID_MYGCS and radios (RADIO, RADIO_STATUS) are heard."""
        sender = message.get_srcSystem()
        return (self.params["SYSID_ENFORCE"] != 1 or sender in (self.system_id, self.params["SYSID_MYGCS"])
                or message.get_type() in ("RADIO", "RADIO_STATUS"))  # fmt: skip

    # ---- what it reports ------------------------------------------------------------------------
    def heartbeat(self) -> MAVLinkMessage:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (CopterMode.GUIDED, CopterMode.RTL, CopterMode.AUTO, CopterMode.LOITER):
            base |= mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode in (CopterMode.AUTO, CopterMode.RTL, CopterMode.LAND):
            base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, self.AUTOPILOT, base, int(self.mode), self.system_status(), 3)

    @property
    def stage(self) -> ShowStage:
        if self.motor_failed:
            return ShowStage.ERROR
        if not self.airborne:
            return ShowStage.IDLE
        if self._takeoff_z is not None:
            return ShowStage.TAKEOFF
        return {CopterMode.GUIDED: ShowStage.SHOW, CopterMode.LAND: ShowStage.LANDING, CopterMode.RTL: ShowStage.RTL}.get(
            self.mode, ShowStage.HOLD
        )

    # ---- commands -----------------------------------------------------------------------------
    def arming_refusal(self) -> tuple[MavResult, str] | None:
        if self.motor_failed:
            return FAILED, "PreArm: Motors: check failed"
        if self.airborne:
            return FAILED, "Arm: Vehicle flying"
        if self.mode in POSITION_MODES and not self.has_position:
            return FAILED, "PreArm: Need Position Estimate"
        if self.mode in NOT_ARMABLE:
            return FAILED, "Arm: Mode not armable"
        return None

    def decode_custom_mode(self, custom_mode: int) -> tuple[int, int]:
        return custom_mode, 0

    def set_mode(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> MavResult:
        """The Copter mode number in param2 (with the custom-mode flag in param1)."""
        if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.UNSUPPORTED
        try:
            mode = CopterMode(custom_mode)
        except ValueError:
            return FAILED
        return self._change_mode(mode)

    def _change_mode(self, mode: CopterMode) -> MavResult:
        if mode not in FLOWN_MODES or (mode == CopterMode.STABILIZE and self.airborne):
            self.say(f"Mode change to {mode.name} failed: not in this simulation", mavlink2.MAV_SEVERITY_WARNING)
            return FAILED
        if mode in POSITION_MODES and not self.has_position:
            self.say(f"Mode change to {mode.name} failed: requires position", mavlink2.MAV_SEVERITY_WARNING)
            return FAILED
        if mode != self.mode:
            self._enter(mode)
        return MavResult.ACCEPTED

    def _enter(self, mode: CopterMode) -> None:
        self.mode = mode
        self.guided_target = None
        self._target = None
        self._takeoff_z = None
        self._rtl_phase = "climb"
        self._loiter_since_s = None
        if mode == CopterMode.LAND:
            self.flight.land()

    def takeoff(self, p) -> MavResult:
        """NAV_TAKEOFF in a mode with a user takeoff (GUIDED, LOITER), armed and landed: climb to
        param7 metres above home."""
        altitude_m = float(p[6])
        if self.mode not in TAKEOFF_MODES or not self.armed or self.airborne or not altitude_m > 0:
            return FAILED
        self._takeoff_z = float(self.home[2]) + altitude_m
        self._target = np.array([self.position[0], self.position[1], self._takeoff_z])
        return MavResult.ACCEPTED

    def land(self) -> MavResult:
        return self._change_mode(CopterMode.LAND)

    def return_to_launch(self) -> MavResult:
        return self._change_mode(CopterMode.RTL)

    def on_setpoint(self, setpoint: Setpoint) -> None:
        """Taken in GUIDED only. A group with an axis ignored is ignored; position + velocity
        (+ acceleration), velocity (+ acceleration), acceleration or position alone is flown once
        airborne (a target ends a takeoff in progress); any other combination stops the drone. A
        position beyond the enabled fence is refused."""
        if self.mode != CopterMode.GUIDED:
            return
        setpoint = setpoint.whole_groups()
        has_p, has_v, has_a = (bool(np.isfinite(v).all()) for v in (setpoint.position, setpoint.velocity, setpoint.acceleration))
        if (has_p and has_a and not has_v) or setpoint.is_empty:
            self.guided_target = None  # "input is not valid so stop"
            self._target = None
            return
        if has_p and self._outside_fence(setpoint.position):
            return  # a destination beyond the fence is refused
        self.setpoint = setpoint
        if self.airborne:
            self.guided_target = setpoint
            self._takeoff_z = None

    def _taking_off(self) -> bool:
        return self._takeoff_z is not None

    def on_landed(self) -> None:
        """LAND and RTL disarm on touchdown; brought down by GUIDED targets, it disarms DISARM_DELAY later."""
        if self.mode in (CopterMode.LAND, CopterMode.RTL):
            self.disarm()
        else:
            self._grounded_since_s = self.world.loop_time()

    def on_disarmed(self) -> None:
        """The mode stays (after a landing: LAND or RTL, which refuse arming until changed)."""
        self.guided_target = None
        self._takeoff_z = None

    # ---- flying -------------------------------------------------------------------------------
    def fly(self, dt_s: float, now_s: float) -> None:
        if self.armed:
            self._check_gcs_failsafe(now_s)
        if not self.armed or (not self.airborne and self._takeoff_z is None):
            return
        self._check_fence()
        mode = self.mode
        if mode == CopterMode.GUIDED:
            self._guided(dt_s, now_s)
        elif mode in (CopterMode.LOITER, CopterMode.BRAKE):
            self._hold()
        elif mode == CopterMode.RTL:
            self._return(dt_s, now_s)

    def _guided(self, dt_s: float, now_s: float) -> None:
        p = self.params
        if self._takeoff_z is not None:
            if self.flight.goto(self._target, p["WPNAV_SPEED_UP"] / 100, dt_s):
                self._takeoff_z = None
            return
        target = self.guided_target
        if target is None:
            self._hold()
            return
        if target.has_velocity_or_acceleration and now_s - target.received_s > p["GUID_TIMEOUT"]:
            if target.has_position:
                self.guided_target = target = target.without_feedforward()
            else:
                self.guided_target = None
                self._target = None
                self._hold()
                return
        if target.has_velocity_or_acceleration:
            if self.flight.follow(target, now_s):
                self.on_landed()
        else:
            self.flight.goto(target.position, self._waypoint_speed(target.position), dt_s)

    def _waypoint_speed(self, destination: np.ndarray) -> float:
        """The speed along the line to ``destination`` within WPNAV_SPEED horizontally and
        WPNAV_SPEED_UP / WPNAV_SPEED_DN vertically (how GUIDED flies a position target alone)."""
        p = self.params
        offset = destination - self.position
        distance = float(np.linalg.norm(offset))
        if distance < 1e-6:
            return p["WPNAV_SPEED"] / 100
        vertical = abs(float(offset[2])) / distance
        horizontal = float(np.hypot(offset[0], offset[1])) / distance
        vertical_limit = (p["WPNAV_SPEED_UP"] if offset[2] > 0 else p["WPNAV_SPEED_DN"]) / 100
        limits = [p["WPNAV_SPEED"] / 100 / horizontal if horizontal > 1e-6 else np.inf, vertical_limit / vertical if vertical > 1e-6 else np.inf]
        return float(min(limits))

    def _hold(self) -> None:
        if self._target is None:
            self._target = self.position.copy()
        self.flight.hold(self._target)

    def _return(self, dt_s: float, now_s: float) -> None:
        """Up to RTL_ALT above home (if lower), over home at WPNAV_SPEED, loiter RTL_LOIT_TIME, land."""
        p = self.params
        home = self.home
        if self._target is None:
            cruise_z = max(float(self.position[2]), float(home[2]) + p["RTL_ALT"] / 100)
            self._target = np.array([self.position[0], self.position[1], cruise_z])
        above_home = np.array([home[0], home[1], self._target[2]])
        if self._rtl_phase == "climb" and self.flight.goto(self._target, p["WPNAV_SPEED_UP"] / 100, dt_s):
            self._rtl_phase = "return"
        elif self._rtl_phase == "return" and self.flight.goto(above_home, p["WPNAV_SPEED"] / 100, dt_s):
            self._rtl_phase = "loiter"
            self._loiter_since_s = now_s
        elif self._rtl_phase == "loiter":
            self.flight.hold(above_home)
            if now_s - self._loiter_since_s >= p["RTL_LOIT_TIME"] / 1000:
                self._rtl_phase = "land"
                self.flight.land()

    def _check_gcs_failsafe(self, now_s: float) -> None:
        """Copter's failsafe_gcs_check: once SYSID_MYGCS was heard, FS_GCS_TIMEOUT without its HEARTBEAT starts the
        failsafe once (FS_GCS_ENABLE's action; on the ground a disarm); heard again, it ends (the mode stays)."""
        p = self.params
        if p["FS_GCS_ENABLE"] == 0 or self.gcs_seen_s is None:
            return
        silent = now_s - self.gcs_seen_s > p["FS_GCS_TIMEOUT"]
        if silent == self.gcs_failsafe:
            return
        self.gcs_failsafe = silent
        if not silent:
            self.say("GCS Failsafe Cleared", mavlink2.MAV_SEVERITY_INFO)
            return
        if not self.airborne:
            self.say("GCS Failsafe - Disarming", mavlink2.MAV_SEVERITY_WARNING)
            self.disarm()
            return
        self.say("GCS Failsafe", mavlink2.MAV_SEVERITY_WARNING)
        if self.mode == CopterMode.LAND and int(p["FS_OPTIONS"]) & FS_OPTION_CONTINUE_IF_LANDING:
            return
        action = FS_GCS_MODES[int(p["FS_GCS_ENABLE"])]
        if action != self.mode:
            self._enter(action)

    def _outside_fence(self, point: np.ndarray) -> bool:
        """``point`` (3,) is beyond the enabled fence: FENCE_TYPE's altitude ceiling or circle around home."""
        p = self.params
        if p["FENCE_ENABLE"] != 1:
            return False
        fence_type = int(p["FENCE_TYPE"])
        offset = point - self.home
        above = bool(fence_type & FENCE_ALT_MAX_BIT) and float(offset[2]) > p["FENCE_ALT_MAX"]
        return above or (bool(fence_type & FENCE_CIRCLE_BIT) and float(np.hypot(offset[0], offset[1])) > p["FENCE_RADIUS"])

    def _check_fence(self) -> None:
        """FENCE_ACTION once per breach of the fence."""
        if not self.fence.breached_now(self._outside_fence(self.position)):
            return
        self.say("Fence breached")
        action = FENCE_MODES.get(int(self.params["FENCE_ACTION"]))
        if action is not None and self.mode != CopterMode.LAND:
            self._enter(action)
