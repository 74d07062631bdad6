"""What PX4 and ArduPilot Copter share on one simulated drone: the MAVLink endpoint and the vehicle state.

``StockVehicle`` has the socket (through the drone's ``LinkShaper``), the stream schedule, the
parameter protocol, the command dispatch, GPS_RTCM_DATA into the GNSS receiver, TIMESYNC,
SET_POSITION_TARGET_LOCAL_NED, the battery, the fault plan and the arming bookkeeping. The
autopilot models (``sitl.stock.px4``, ``sitl.stock.ardupilot``) add their modes, commands,
refusals and failsafes on top.

The local NED frame is the world frame (ENU metres around the fleet origin) turned to
north-east-down: the fleet origin is every drone's EKF origin (GPS_GLOBAL_ORIGIN).
"""

from __future__ import annotations

import asyncio
import fcntl
import logging
import math
import struct
import time
from collections.abc import Callable

import numpy as np

from fleet.drone.autopilot import Activity, FixType
from fleet.drone.telemetry import statustext
from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, MAVLinkMessage, MavCodec, mavlink2
from fleet.mavlink.commands import ARM_FORCE_MAGIC, CommandRequest, MavCmd, MavResult, command_ack
from fleet.mavlink.rtcm import RtcmReassembler, RtcmStreamParser
from fleet.mavlink.signing import enable_signing
from fleet.mavlink.timesync import Timesync
from fleet.stage import ShowStage
from sitl.autopilot import SimAutopilot
from sitl.faults import DroneFaults
from sitl.link_shaper import LinkShaper
from sitl.stock import telemetry
from sitl.stock.flight import Flight
from sitl.stock.params import StockParam, StockParams
from sitl.stock.setpoint import Setpoint, read_setpoint

log = logging.getLogger(__name__)

Address = tuple[str, int]

PEER_MEMORY_S = 10.0
"""A peer silent this long gets no more streams (the ground station always does)."""
MAX_PEERS = 8
GET_HOME_POSITION = mavlink2.MAV_CMD_GET_HOME_POSITION  # 410, deprecated for REQUEST_MESSAGE(242)
COMMON_CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)  # fmt: skip
"""AUTOPILOT_VERSION capabilities that PX4 and ArduPilot both report."""
SIOCGSTAMPNS = 0x8907
"""Linux ioctl: when the kernel received the last datagram read from a socket (a timespec of the real-time clock)."""
_TIMESPEC = struct.Struct("@qq")


class Fence:
    """Whether the drone is outside its geofence; a breach is acted on once, when it begins."""

    def __init__(self) -> None:
        self.outside = False
        self.breaches = 0

    def breached_now(self, outside: bool) -> bool:
        """Note whether the drone is outside now; True only on the step it crosses out."""
        crossed = outside and not self.outside
        self.outside = outside
        self.breaches += crossed
        return crossed


class StockVehicle(asyncio.DatagramProtocol):
    """Row ``index`` of a simulated fleet (``world``), drone ``number`` of the show, system id ``number % 250 + 1``;
    ``gcs`` None: no ground station on this link, the streams go to the peers that talk to it (e.g. an onboard agent).

    Subclasses set the class constants and implement the hooks marked "autopilot model".
    """

    AUTOPILOT: int = mavlink2.MAV_AUTOPILOT_GENERIC
    CAPABILITIES: int = 0
    FLIGHT_SW_VERSION: int = 0
    PARAMS: tuple[StockParam, ...] = ()
    PARAM_BYTEWISE: bool = True
    SET_MODE_ACK_COMMAND: int = MavCmd.DO_SET_MODE
    """The command id a SET_MODE message is acknowledged with."""
    PREFLIGHT_DISARM_PARAM: str = ""
    """Seconds armed on the ground without taking off (``_grounded_since_s``) before the autopilot disarms by itself."""

    def __init__(
        self, index: int, world, gcs: Address | None, faults: DroneFaults = DroneFaults(), signing_key: bytes | None = None,
        number: int | None = None,
    ) -> None:  # fmt: skip
        self.index = index
        self.number = index if number is None else number
        self.world = world
        self.gcs = gcs
        self.faults = faults
        self.system_id = self.number % 250 + 1
        self.codec = MavCodec(self.system_id, AUTOPILOT_COMPONENT_ID)
        if signing_key is not None:
            enable_signing(self.codec.mav, signing_key)
        self.shaper = LinkShaper(faults.link, seed=self.number)
        self.rtcm_reassembler = RtcmReassembler()
        self.rtcm_parser = RtcmStreamParser()
        self.params = StockParams(self.PARAMS, self.PARAM_BYTEWISE)
        self.autopilot = SimAutopilot(index, world, faults.clock_offset_s, faults.battery_drain_pct_per_min)
        """Row ``index`` of the physics with its GNSS receiver and battery (what the telemetry builders read)."""
        self.flight = Flight(self.autopilot)
        self.fence = Fence()
        self.transport: asyncio.DatagramTransport | None = None
        self._fd = -1  # the socket's file descriptor, for its arrival time stamps
        self.port = 0
        self.alive = True
        self.armed = False
        self.motor_failed = False
        self.gps_time_s = world.clock.true_gps_s()
        self.home = world.physics.home[index].copy()
        self.setpoint: Setpoint | None = None
        """The latest SET_POSITION_TARGET_LOCAL_NED the model took (PX4: any; ArduPilot: in GUIDED)."""
        self.yaw_rad = 0.0
        self.unusable = 0
        self.refused = 0
        """Well-formed messages not heard because of their sender (``accepts``)."""
        self.setpoint_arrivals_unix_s: list[float] = []
        """The UNIX time (s, the fleet's true clock) at which each SET_POSITION_TARGET_LOCAL_NED for this drone reached its socket."""
        self.setpoint_repeats: list[bool] = []
        """For each of those: whether it repeated the one before it field for field (MAVSDK resends the last setpoint
        50 ms after it, until its autopilot's heartbeat shows another mode than offboard or GUIDED)."""
        self._last_setpoint_fields: tuple | None = None
        self._grounded_since_s: float | None = None
        """Loop time it armed (or the model restarted the count after a landing): PREFLIGHT_DISARM_PARAM
        counts from it; None once it has flown."""
        self._boot_s = world.loop_time()
        self._peers: dict[Address, float] = {}
        self._stream_frames: list[bytes] = []
        self._handlers: dict[str, Callable[[MAVLinkMessage, Address], None]] = {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "GPS_RTCM_DATA": self._on_rtcm,
            "TIMESYNC": self._on_timesync,
        }

    # ---- autopilot model ----------------------------------------------------------------------
    def heartbeat(self) -> MAVLinkMessage:
        raise NotImplementedError

    @property
    def stage(self) -> ShowStage:
        """What the drone does, in the show stages the truth recorder keeps."""
        raise NotImplementedError

    def arming_refusal(self) -> tuple[MavResult, str] | None:
        """(result, STATUSTEXT) why arming is refused now, or None."""
        raise NotImplementedError

    def set_mode(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> MavResult:
        """DO_SET_MODE's param1..3 (a SET_MODE message's custom_mode is split the same way by the model)."""
        raise NotImplementedError

    def decode_custom_mode(self, custom_mode: int) -> tuple[int, int]:
        """(param2, param3) of DO_SET_MODE that a HEARTBEAT/SET_MODE ``custom_mode`` stands for."""
        raise NotImplementedError

    def takeoff(self, p) -> MavResult:
        raise NotImplementedError

    def land(self) -> MavResult:
        raise NotImplementedError

    def return_to_launch(self) -> MavResult:
        raise NotImplementedError

    def on_setpoint(self, setpoint: Setpoint) -> None:
        raise NotImplementedError

    def fly(self, dt_s: float, now_s: float) -> None:
        """One physics step of the modes (before physics moves)."""
        raise NotImplementedError

    def on_disarmed(self) -> None:
        """The autopilot's own state after a disarm (e.g. its mode on the ground)."""

    def accepts(self, message: MAVLinkMessage) -> bool:
        """Autopilot model: whether a message from its sender is heard at all (default: from anyone)."""
        return True

    DISARM_IN_AIR_RESULT: MavResult = MavResult.DENIED

    # ---- state --------------------------------------------------------------------------------
    @property
    def airborne(self) -> bool:
        return self.flight.airborne

    @property
    def position(self) -> np.ndarray:
        return self.flight.position

    @property
    def gnss(self):
        """The simulated GNSS receiver (``sitl.gnss.GnssReceiver``)."""
        return self.autopilot.gnss

    @property
    def fix_type(self) -> FixType:
        return self.autopilot.fix_type

    @property
    def battery_pct(self) -> float:
        return self.autopilot.battery_pct

    @property
    def time_boot_ms(self) -> int:
        return int((self.world.loop_time() - self._boot_s) * 1000)

    @property
    def rejected(self) -> int:
        """Rejected pieces of datagrams, unusable messages and bad RTCM frames."""
        return self.codec.rejected + self.unusable + self.rtcm_parser.bad_frames

    @property
    def has_position(self) -> bool:
        """A 3D fix or better: a global position estimate and an EKF origin."""
        return self.fix_type >= FixType.FIX_3D

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state: on the ground, taking off, landing or in the air."""
        activity = self.flight.activity
        if activity == Activity.GROUND:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if activity == Activity.LANDING:
            return mavlink2.MAV_LANDED_STATE_LANDING
        return mavlink2.MAV_LANDED_STATE_TAKEOFF if self.stage == ShowStage.TAKEOFF else mavlink2.MAV_LANDED_STATE_IN_AIR

    def system_status(self, failsafe: bool = False) -> int:
        """HEARTBEAT.system_status: CRITICAL in a failsafe or after a motor failure, ACTIVE armed, else STANDBY."""
        if self.motor_failed or failsafe:
            return mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY

    def say(self, text: str, severity: int = mavlink2.MAV_SEVERITY_CRITICAL) -> None:
        log.info("drone %d: %s", self.number, text)
        self.send(statustext(text, severity))

    def arm(self, force: bool) -> tuple[MavResult, str | None]:
        if self.armed:
            return MavResult.ACCEPTED, None
        refusal = None if force else self.arming_refusal()
        if refusal is not None:
            return refusal
        self.armed = True
        self._grounded_since_s = self.world.loop_time()
        self.home = self.position.copy()
        return MavResult.ACCEPTED, None

    @property
    def home(self) -> np.ndarray:
        """Home (3,), world ENU: the takeoff spot, moved to where the drone arms (``home_geodetic``:
        latitude, longitude in degrees and altitude in metres, for HOME_POSITION)."""
        return self._home

    @home.setter
    def home(self, point: np.ndarray) -> None:
        self._home = point
        self.home_geodetic = tuple(self.world.to_geodetic(point[None, :])[0].tolist())

    def disarm(self) -> None:
        """Disarm now; in the air the motors stop and it falls."""
        self.armed = False
        if self.airborne:
            self.flight.cut_motors()
        self.on_disarmed()

    def on_touchdown(self) -> None:
        """Physics saw the drone reach the ground while landing or falling."""
        if not self.alive or self.motor_failed:
            self.armed = False
            return
        self.on_landed()

    def on_landed(self) -> None:
        """Autopilot model: after touchdown of a landing (default: disarm at once)."""
        self.disarm()

    # ---- the physics step -----------------------------------------------------------------------
    def advance(self, true_gps_s: float, sim_time_s: float, dt_s: float) -> None:
        """Faults, GNSS, battery, auto-disarm, then the autopilot's modes (before physics moves)."""
        if not self.alive:
            return
        f = self.faults
        if f.die_at_s is not None and sim_time_s >= f.die_at_s:
            log.warning("drone %d: dies (fault plan)", self.number)
            self.alive = False
            self.flight.cut_motors()
            return
        if f.motor_failure_at_s is not None and sim_time_s >= f.motor_failure_at_s and not self.motor_failed:
            self._fail_motor("motor failure")
        self.gps_time_s = self.gnss.gps_time(true_gps_s)
        self.autopilot.update(true_gps_s, dt_s)  # the GNSS fix and the battery
        if self.battery_pct <= 0.0 and self.airborne and not self.motor_failed:
            self._fail_motor("battery empty")
        if self.motor_failed:
            return
        now_s = self.world.loop_time()
        if self.airborne:
            self._grounded_since_s = None
        elif self.armed and self._grounded_since_s is not None and self.PREFLIGHT_DISARM_PARAM:
            timeout_s = self.params[self.PREFLIGHT_DISARM_PARAM]
            if timeout_s > 0 and now_s - self._grounded_since_s > timeout_s and not self._taking_off():
                self.say("Disarmed: no takeoff", mavlink2.MAV_SEVERITY_INFO)
                self.disarm()
        self.fly(dt_s, now_s)

    def _taking_off(self) -> bool:
        """Autopilot model: a takeoff has been commanded and not flown yet (no auto-disarm then)."""
        return False

    def _fail_motor(self, reason: str) -> None:
        self.motor_failed = True
        self.say(reason, mavlink2.MAV_SEVERITY_EMERGENCY)
        if self.airborne:
            self.flight.cut_motors()
        else:
            self.armed = False

    # ---- asyncio protocol ---------------------------------------------------------------------
    def connection_made(self, transport) -> None:
        self.transport = transport
        self.port = transport.get_extra_info("sockname")[1]
        self._fd = transport.get_extra_info("socket").fileno()
        self._kernel_arrival_unix_s()  # the first ask turns the socket's time stamps on

    def _kernel_arrival_unix_s(self) -> float:
        """UNIX time (s) at which the kernel received the datagram being handled, when it is handled as it is
        read (no link faults delaying it): what a real autopilot, reading its port far more often than this
        simulator's event loop gets to, would take as its arrival. Otherwise (or without the stamp) now."""
        if not self.shaper.active:
            try:
                seconds, nanoseconds = _TIMESPEC.unpack(fcntl.ioctl(self._fd, SIOCGSTAMPNS, bytes(_TIMESPEC.size)))
                return seconds + 1e-9 * nanoseconds
            except OSError:  # no datagram stamped yet
                pass
        return time.time()

    def datagram_received(self, data: bytes, addr: Address) -> None:
        if self.alive:
            self.shaper.incoming(data, lambda d: self._handle_datagram(d, addr))

    def error_received(self, exc: Exception) -> None:
        log.debug("drone %d: socket error %s", self.number, exc)

    def _handle_datagram(self, data: bytes, addr: Address) -> None:
        if not self.alive:
            return
        for message in self.codec.parse_datagram(data):
            if not self.accepts(message):
                self.refused += 1
                continue
            self._peers[addr] = time.monotonic()
            if len(self._peers) > MAX_PEERS:
                del self._peers[min(self._peers, key=self._peers.get)]
            handler = self._handlers.get(message.get_type())
            if handler is None:
                continue
            try:
                handler(message, addr)
            except (ValueError, TypeError, OverflowError, IndexError) as exc:  # hostile field values
                self.unusable += 1
                log.warning("drone %d: unusable %s: %s", self.number, message.get_type(), exc)

    def send(self, message: MAVLinkMessage, to: Address | None = None) -> None:
        self.send_frame(self.codec.encode(message), to)

    def send_frame(self, frame: bytes, to: Address | None = None) -> None:
        """Send to ``to``, or to the ground station (if any) and every peer heard in the last PEER_MEMORY_S."""
        if self.transport is None or not self.alive or self.transport.is_closing():
            return
        if to is not None:
            targets = [to]
        else:
            now = time.monotonic()
            targets = [a for a, seen in self._peers.items() if a != self.gcs and now - seen <= PEER_MEMORY_S]
            if self.gcs is not None:
                targets.append(self.gcs)
        for address in targets:
            self.shaper.outgoing(frame, lambda d, a=address: self._sendto(d, a))

    def _sendto(self, data: bytes, address: Address) -> None:
        if not self.transport.is_closing():  # a delayed datagram may outlive the fleet
            self.transport.sendto(data, address)

    def send_stream(self, msg_id: int) -> None:
        """The streams due in one telemetry tick leave in one datagram, as PX4's and ArduPilot's UDP links send
        what one loop iteration wrote (a datagram lost by a link fault loses them all)."""
        self._stream_frames.append(self.codec.encode(telemetry.BUILDERS[msg_id](self)))
        if len(self._stream_frames) == 1:
            asyncio.get_running_loop().call_soon(self._send_stream_frames)

    def _send_stream_frames(self) -> None:
        frames, self._stream_frames = self._stream_frames, []
        self.send_frame(b"".join(frames))

    def _for_me(self, message: MAVLinkMessage) -> bool:
        return getattr(message, "target_system", 0) in (0, self.system_id) and getattr(
            message, "target_component", 0
        ) in (0, AUTOPILOT_COMPONENT_ID)

    # ---- commands -----------------------------------------------------------------------------
    def _on_command(self, m: MAVLinkMessage, addr: Address) -> None:
        if not self._for_me(m):
            return
        request = CommandRequest.from_message(m)
        p = request.params
        after: Callable[[Address], None] | None = None
        if request.command == MavCmd.COMPONENT_ARM_DISARM:
            result = self._cmd_arm(p)
        elif request.command == MavCmd.DO_SET_MODE:
            result = self.set_mode(_whole(p[0]) or 0, _whole(p[1]) or 0, _whole(p[2]) or 0)
        elif request.command == MavCmd.NAV_TAKEOFF:
            result = self.takeoff(p)
        elif request.command == MavCmd.NAV_LAND:
            result = self.land()
        elif request.command == MavCmd.NAV_RETURN_TO_LAUNCH:
            result = self.return_to_launch()
        elif request.command == MavCmd.SET_MESSAGE_INTERVAL:
            result = self._cmd_message_interval(p)
        elif request.command in (MavCmd.REQUEST_MESSAGE, MavCmd.GET_MESSAGE_INTERVAL, MavCmd.REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION):
            result, after = self._cmd_request(request.command, p)
        else:
            result = MavResult.UNSUPPORTED
        self.send(command_ack(request, result, requester_system=m.get_srcSystem(), requester_component=m.get_srcComponent()), addr)
        if after is not None:
            after(addr)

    def _cmd_arm(self, p) -> MavResult:
        """COMPONENT_ARM_DISARM: a refused arming also goes out as a STATUSTEXT with its reason."""
        force = _whole(p[1]) == ARM_FORCE_MAGIC
        if p[0] >= 0.5:
            result, reason = self.arm(force)
            if reason is not None:
                self.say(reason)
            return result
        if self.airborne and not force:
            return self.DISARM_IN_AIR_RESULT
        if self.armed:
            self.disarm()
        return MavResult.ACCEPTED

    def _cmd_message_interval(self, p) -> MavResult:
        msg_id, interval_us = _whole(p[0]), _whole(p[1])
        now = self.world.loop_time()
        if msg_id is None or interval_us is None or not self.world.scheduler.set_interval(self.index, msg_id, interval_us, now):
            return MavResult.DENIED
        return MavResult.ACCEPTED

    def _cmd_request(self, command: int, p) -> tuple[MavResult, Callable[[Address], None] | None]:
        """REQUEST_MESSAGE (and the older GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES,
        GET_HOME_POSITION): the message follows the ACCEPTED ack."""
        if command == MavCmd.REQUEST_AUTOPILOT_CAPABILITIES:
            msg_id = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif command == GET_HOME_POSITION:
            msg_id = mavlink2.MAVLINK_MSG_ID_HOME_POSITION
        elif command == MavCmd.GET_MESSAGE_INTERVAL:
            msg_id, p = mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL, (0.0, p[0])
        else:
            msg_id = _whole(p[0])
        if msg_id == mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            stream = _whole(p[1])
            if stream is None or not 0 <= stream <= 0xFFFF:
                return MavResult.DENIED, None
            interval = self.world.scheduler.interval_us(self.index, stream)
            return MavResult.ACCEPTED, lambda a: self.send(mavlink2.MAVLink_message_interval_message(stream, interval), a)
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None:
            return MavResult.UNSUPPORTED, None
        return MavResult.ACCEPTED, lambda a: self.send(builder(self), a)

    def _on_set_mode(self, m: MAVLinkMessage, addr: Address) -> None:
        """The SET_MODE message (deprecated for DO_SET_MODE, still sent by pymavlink's ``set_mode``)."""
        if m.target_system != self.system_id:
            return
        custom, sub = self.decode_custom_mode(m.custom_mode)
        result = self.set_mode(m.base_mode, custom, sub)
        ack = mavlink2.MAVLink_command_ack_message(self.SET_MODE_ACK_COMMAND, int(result), 0, 0, m.get_srcSystem(), m.get_srcComponent())
        self.send(ack, addr)

    # ---- parameters ---------------------------------------------------------------------------
    def _on_param_request_list(self, m, addr: Address) -> None:
        if self._for_me(m):
            for index in range(len(self.params)):
                self.send_frame(self.params.encode_value(self.codec, index), addr)

    def _on_param_request_read(self, m, addr: Address) -> None:
        if not self._for_me(m):
            return
        if m.param_index >= 0:
            index = m.param_index if m.param_index < len(self.params) else None
        else:
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
            index = self.params.index_of(name)
        if index is not None:
            self.send_frame(self.params.encode_value(self.codec, index), addr)

    def _on_param_set(self, m, addr: Address) -> None:
        """An unknown name is ignored; a refused value is answered with the value kept."""
        if not self._for_me(m):
            return
        name, value = self.params.decode_set(m)
        index = self.params.index_of(name)
        if index is None:
            return
        if not self.params.write(name, value):
            self.say(f"{name}: {value:g} out of range", mavlink2.MAV_SEVERITY_WARNING)
        self.send_frame(self.params.encode_value(self.codec, index), addr)

    # ---- setpoints, RTCM, time ------------------------------------------------------------------
    def _on_position_target(self, m, addr: Address) -> None:
        if not self._for_me(m):
            return
        arrived_unix_s = self._kernel_arrival_unix_s()
        self.setpoint_arrivals_unix_s.append(arrived_unix_s)  # the fleet's true clock (sitl.world); GPS time on saving
        fields = (m.type_mask, m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate)
        self.setpoint_repeats.append(fields == self._last_setpoint_fields)
        self._last_setpoint_fields = fields
        setpoint = read_setpoint(m, self.world.loop_time() - (time.time() - arrived_unix_s))
        if setpoint is None:
            self.unusable += 1
            return
        if math.isfinite(setpoint.yaw_rad):
            self.yaw_rad = setpoint.yaw_rad
        self.on_setpoint(setpoint)

    def _on_rtcm(self, m, addr: Address) -> None:
        if self.faults.rtk_outage_at(self.world.sim_time_s()):
            return
        data = self.rtcm_reassembler.push_message(m)
        if data is None:
            return
        for frame in self.rtcm_parser.feed(data):  # only CRC-24Q-valid frames count as corrections
            self.autopilot.feed_rtcm(frame.raw)

    def _on_timesync(self, m, addr: Address) -> None:
        request = Timesync.decode(m)
        if request.is_request and request.target_system in (0, self.system_id):
            clock_ns = int((self.world.loop_time() - self._boot_s) * 1e9)
            self.send_frame(request.answer(clock_ns, m.get_srcSystem(), m.get_srcComponent()).encode(self.codec), addr)


def _whole(value: float) -> int | None:
    """A command parameter as an integer, None when it is NaN or infinite."""
    return round(value) if math.isfinite(value) else None
