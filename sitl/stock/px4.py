"""Stock PX4 (multicopter, v1.14-v1.15 behaviour) on one simulated drone.

Modelled from PX4's Commander (DO_SET_MODE, COMPONENT_ARM_DISARM, NAV_TAKEOFF/LAND/RETURN_TO_LAUNCH
answered ACCEPTED or TEMPORARILY_REJECTED; a mode change is always taken while disarmed), its
offboard mode (entered only while setpoints arrive, left on their loss after COM_OF_LOSS_T: Hold
for COM_FAIL_ACT_T, then COM_OBL_RC_ACT), its auto modes (Takeoff to MIS_TAKEOFF_ALT, Hold, Land,
Return at RTL_RETURN_ALT then down to RTL_DESCEND_ALT and land), auto-disarm
(COM_DISARM_PRFLT, COM_DISARM_LAND) and its simple geofence (GF_MAX_HOR_DIST, GF_MAX_VER_DIST,
GF_ACTION). See docs/autopilots.md for what is and is not modelled.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.mavlink.commands import MavResult
from fleet.stage import ShowStage
from sitl.stock.endpoint import COMMON_CAPABILITIES, StockVehicle
from sitl.stock.params import StockParam
from sitl.stock.setpoint import Setpoint

TEMPORARILY_REJECTED = MavResult.TEMPORARILY_REJECTED


class Px4Mode(Enum):
    """PX4's (main mode, sub mode) pairs, as in its px4_custom_mode.h."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO_LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: main mode in byte 2, sub mode in byte 3."""
        main, sub = self.value
        return (main << 16) | (sub << 24)


FLOWN_MODES = (Px4Mode.TAKEOFF, Px4Mode.HOLD, Px4Mode.RTL, Px4Mode.LAND, Px4Mode.OFFBOARD)
"""The modes this model flies; the manual ones need an RC, which the simulation has none of."""

PREVENTS_ARMING = (Px4Mode.LAND, Px4Mode.RTL)
NOT_AFTER_DISARM = (Px4Mode.TAKEOFF, *PREVENTS_ARMING)
"""Modes PX4 does not return to on disarm (Takeoff can be armed in, and takes off then)."""
OFFBOARD_LOSS_MODES = {3: Px4Mode.RTL, 4: Px4Mode.LAND}
"""COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual (without an RC: Hold), 3 Return, 4 Land, 5 Hold,
6 Terminate, 7 Disarm (6 and 7 stop the motors)."""
GEOFENCE_MODES = {2: Px4Mode.HOLD, 3: Px4Mode.RTL, 5: Px4Mode.LAND}
"""GF_ACTION: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land."""

PARAMS = (
    StockParam("COM_OF_LOSS_T", P.REAL32, 1.0, 0.0, 60.0),
    StockParam("COM_OBL_RC_ACT", P.INT32, 0, 0, 7),
    StockParam("COM_FAIL_ACT_T", P.REAL32, 5.0, 0.0, 25.0),
    StockParam("COM_DISARM_LAND", P.REAL32, 2.0, -1.0, 20.0),
    StockParam("COM_DISARM_PRFLT", P.REAL32, 10.0, -1.0, 20.0),
    StockParam("MIS_TAKEOFF_ALT", P.REAL32, 2.5, 0.0, 1000.0),
    StockParam("MPC_TKO_SPEED", P.REAL32, 1.5, 1.0, 5.0),
    StockParam("MPC_XY_CRUISE", P.REAL32, 5.0, 3.0, 20.0),
    StockParam("MPC_Z_V_AUTO_UP", P.REAL32, 3.0, 0.5, 8.0),
    StockParam("MPC_Z_V_AUTO_DN", P.REAL32, 1.5, 0.5, 4.0),
    StockParam("RTL_RETURN_ALT", P.REAL32, 60.0, 0.0, 150.0),
    StockParam("RTL_DESCEND_ALT", P.REAL32, 30.0, 2.0, 100.0),
    StockParam("GF_ACTION", P.INT32, 2, 0, 5),
    StockParam("GF_MAX_HOR_DIST", P.REAL32, 0.0, 0.0, 10000.0),
    StockParam("GF_MAX_VER_DIST", P.REAL32, 0.0, 0.0, 10000.0),
)


class Px4Vehicle(StockVehicle):
    """A PX4 multicopter; boots in Hold (AUTO_LOITER) on the ground."""

    AUTOPILOT = mavlink2.MAV_AUTOPILOT_PX4
    CAPABILITIES = (
        COMMON_CAPABILITIES | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    )
    FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (4 << 8) | 255  # 1.15.4 official
    PARAMS = PARAMS
    PARAM_BYTEWISE = True
    PREFLIGHT_DISARM_PARAM = "COM_DISARM_PRFLT"
    DISARM_IN_AIR_RESULT = TEMPORARILY_REJECTED

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.mode = Px4Mode.HOLD
        """The mode the user selected (PX4's user intention)."""
        self._mode_after_disarm = Px4Mode.HOLD
        """The last selected mode that allows arming (not Takeoff, Land or Return): PX4 returns to it on disarm."""
        self.failsafe_since_s: float | None = None
        """Loop time the offboard signal was lost while in offboard (Hold until COM_FAIL_ACT_T, then the action)."""
        self._rtl_phase = "climb"
        self._landed_at_s: float | None = None
        self._target: np.ndarray | None = None
        """Where the current mode holds or flies to (3,), world ENU; fixed when the mode starts flying."""
        self._takeoff_altitude_m: float | None = None  # world z that NAV_TAKEOFF's param7 asked for

    # ---- what it reports ------------------------------------------------------------------------
    def heartbeat(self) -> MAVLinkMessage:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.nav_mode in (Px4Mode.TAKEOFF, Px4Mode.HOLD, Px4Mode.RTL, Px4Mode.LAND, Px4Mode.MISSION):
            base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        status = self.system_status(failsafe=self.failsafe_since_s is not None)
        return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, self.AUTOPILOT, base, self.nav_mode.custom_mode, status, 3)

    @property
    def nav_mode(self) -> Px4Mode:
        """The mode flown now: the selected one, or Hold while a failsafe waits out COM_FAIL_ACT_T."""
        return Px4Mode.HOLD if self.failsafe_since_s is not None else self.mode

    @property
    def stage(self) -> ShowStage:
        if self.motor_failed:
            return ShowStage.ERROR
        if not self.airborne:
            return ShowStage.IDLE
        return {Px4Mode.TAKEOFF: ShowStage.TAKEOFF, Px4Mode.OFFBOARD: ShowStage.SHOW, Px4Mode.LAND: ShowStage.LANDING,
                Px4Mode.RTL: ShowStage.RTL}.get(self.nav_mode, ShowStage.HOLD)  # fmt: skip

    def offboard_signal(self) -> bool:
        """Setpoints keep arriving: the latest is younger than COM_OF_LOSS_T."""
        sp = self.setpoint
        return sp is not None and self.world.loop_time() - sp.received_s < self.params["COM_OF_LOSS_T"]

    # ---- commands -----------------------------------------------------------------------------
    def arming_refusal(self) -> tuple[MavResult, str] | None:
        if self.motor_failed:
            return TEMPORARILY_REJECTED, "Arming denied: motor failure"
        if self.airborne:
            return TEMPORARILY_REJECTED, "Arming denied: not landed"
        if not self.has_position:
            return TEMPORARILY_REJECTED, "Arming denied: no valid global position"
        if self.mode in PREVENTS_ARMING:
            return TEMPORARILY_REJECTED, f"Arming denied: {self.mode.name} mode not armable"
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_signal():
            return TEMPORARILY_REJECTED, "Arming denied: no offboard signal"
        return None

    def decode_custom_mode(self, custom_mode: int) -> tuple[int, int]:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

    def set_mode(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> MavResult:
        """DO_SET_MODE with the custom-mode flag: param2 main mode, param3 sub mode (AUTO only)."""
        if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return TEMPORARILY_REJECTED
        sub = custom_sub_mode if custom_mode == 4 else 0
        try:
            mode = Px4Mode((custom_mode, sub))
        except ValueError:
            return TEMPORARILY_REJECTED
        return self._change_mode(mode)

    def _change_mode(self, mode: Px4Mode) -> MavResult:
        """Any flown mode while disarmed (PX4 keeps it as the intention); armed, only one that can run now."""
        if mode not in FLOWN_MODES:
            return TEMPORARILY_REJECTED
        if self.armed:
            if not self.has_position:
                return TEMPORARILY_REJECTED
            if mode == Px4Mode.OFFBOARD and not self.offboard_signal():
                return TEMPORARILY_REJECTED
        self._enter(mode)
        if mode not in NOT_AFTER_DISARM:
            self._mode_after_disarm = mode
        return MavResult.ACCEPTED

    def _enter(self, mode: Px4Mode) -> None:
        self.failsafe_since_s = None
        self._target = None
        self.mode = mode
        self._rtl_phase = "climb"
        if mode == Px4Mode.LAND:
            self.flight.land()

    def takeoff(self, p) -> MavResult:
        """NAV_TAKEOFF: switch to Takeoff; param7, when set, is the altitude AMSL, else MIS_TAKEOFF_ALT above home."""
        result = self._change_mode(Px4Mode.TAKEOFF)
        if result == MavResult.ACCEPTED:
            self._takeoff_altitude_m = float(p[6]) - self.world.origin[2] if np.isfinite(p[6]) else None
        return result

    def land(self) -> MavResult:
        return self._change_mode(Px4Mode.LAND)

    def return_to_launch(self) -> MavResult:
        return self._change_mode(Px4Mode.RTL)

    def on_setpoint(self, setpoint: Setpoint) -> None:
        """Every setpoint that sets something is an offboard signal, whatever the mode."""
        if not setpoint.is_empty:
            self.setpoint = setpoint

    def _taking_off(self) -> bool:
        """Takeoff leaves the ground at once; in Offboard on the ground COM_DISARM_PRFLT runs, as on PX4."""
        return self.mode == Px4Mode.TAKEOFF

    def on_disarmed(self) -> None:
        self._enter(self._mode_after_disarm)

    def on_landed(self) -> None:
        """Disarm COM_DISARM_LAND seconds after touchdown (never when it is -1)."""
        self._landed_at_s = self.world.loop_time()
        if self.params["COM_DISARM_LAND"] == 0:
            self.disarm()

    # ---- flying -------------------------------------------------------------------------------
    def fly(self, dt_s: float, now_s: float) -> None:
        if not self.armed:
            return
        if self.airborne:
            self._landed_at_s = None
        else:
            delay_s = self.params["COM_DISARM_LAND"]
            if self._landed_at_s is not None and delay_s >= 0 and now_s - self._landed_at_s >= delay_s:
                self.disarm()
                return
            if self.mode not in (Px4Mode.TAKEOFF, Px4Mode.OFFBOARD):
                return
        self._check_offboard_loss(now_s)
        self._check_geofence()
        mode = self.mode
        if mode == Px4Mode.OFFBOARD:
            if self.failsafe_since_s is not None:
                if self.airborne:
                    self._hold()
            elif self.flight.follow(self.setpoint, now_s):
                self.on_landed()
        elif mode == Px4Mode.TAKEOFF:
            if self._target is None:  # straight up from where it stands
                altitude = self._takeoff_altitude_m
                if altitude is None:
                    altitude = float(self.home[2]) + self.params["MIS_TAKEOFF_ALT"]
                self._target = np.array([self.position[0], self.position[1], altitude])
            if self.flight.goto(self._target, self.params["MPC_TKO_SPEED"], dt_s):
                self._enter(Px4Mode.HOLD)
        elif mode == Px4Mode.HOLD:
            self._hold()
        elif mode == Px4Mode.RTL:
            self._return(dt_s)

    def _hold(self) -> None:
        if self._target is None:
            self._target = self.position.copy()
        self.flight.hold(self._target)

    def _check_offboard_loss(self, now_s: float) -> None:
        """In offboard, setpoints older than COM_OF_LOSS_T: Hold for COM_FAIL_ACT_T, then COM_OBL_RC_ACT.
        Setpoints back within the hold end the failsafe."""
        if self.mode != Px4Mode.OFFBOARD:
            return
        if self.offboard_signal():
            if self.failsafe_since_s is not None:
                self.failsafe_since_s = None
                self._target = None
            return
        if self.failsafe_since_s is None:
            self.failsafe_since_s = now_s
            self.say("Failsafe: no offboard, holding")
            return
        if now_s - self.failsafe_since_s < self.params["COM_FAIL_ACT_T"]:
            return
        action = int(self.params["COM_OBL_RC_ACT"])
        if action in (6, 7):
            self.say("Failsafe: no offboard, motors off", mavlink2.MAV_SEVERITY_EMERGENCY)
            self.disarm()
            return
        self.say(f"Failsafe: no offboard, {OFFBOARD_LOSS_MODES.get(action, Px4Mode.HOLD).name}")
        self._enter(OFFBOARD_LOSS_MODES.get(action, Px4Mode.HOLD))

    def _check_geofence(self) -> None:
        """The cylinder around home (GF_MAX_HOR_DIST, GF_MAX_VER_DIST; 0 disables): GF_ACTION once per breach."""
        horizontal, vertical = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        if horizontal <= 0 and vertical <= 0:
            return
        offset = self.position - self.home
        breached = (horizontal > 0 and float(np.hypot(offset[0], offset[1])) > horizontal) or (vertical > 0 and float(offset[2]) > vertical)
        if not self.fence.breached_now(breached):
            return
        action = int(self.params["GF_ACTION"])
        if action == 0:
            return
        self.say("Geofence breached")
        if action == 4:
            self.disarm()
        elif action in GEOFENCE_MODES:
            self._enter(GEOFENCE_MODES[action])

    def _return(self, dt_s: float) -> None:
        """Climb to RTL_RETURN_ALT above home (if lower), fly over home, descend to RTL_DESCEND_ALT, land."""
        p = self.params
        home = self.home
        if self._target is None:
            cruise_z = max(float(self.position[2]), float(home[2]) + p["RTL_RETURN_ALT"])
            self._target = np.array([self.position[0], self.position[1], cruise_z])
        cruise_z = float(self._target[2])
        if self._rtl_phase == "climb" and self.flight.goto(self._target, p["MPC_Z_V_AUTO_UP"], dt_s):
            self._rtl_phase = "return"
        elif self._rtl_phase == "return" and self.flight.goto(np.array([home[0], home[1], cruise_z]), p["MPC_XY_CRUISE"], dt_s):
            self._rtl_phase = "descend"
        elif self._rtl_phase == "descend":
            descend_z = min(cruise_z, float(home[2]) + p["RTL_DESCEND_ALT"])
            if self.flight.goto(np.array([home[0], home[1], descend_z]), p["MPC_Z_V_AUTO_DN"], dt_s):
                self._rtl_phase = "land"
                self.flight.land()
